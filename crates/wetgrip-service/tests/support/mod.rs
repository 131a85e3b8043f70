//! What the HTTP tests share: a temporary directory, an HTTP client and the
//! job helpers. Included by the service crate's `tests/api.rs` and by the
//! end-to-end suite (`tests/end_to_end`), which drives the real binary.
#![allow(dead_code)]

use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!(
            "wetgrip-{tag}-{}-{}",
            std::process::id(),
            uuid_like()
        ));
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn uuid_like() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos()
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .unwrap()
}

pub fn small_job(profile: &str) -> Value {
    json!({"inputs": {"profile": profile, "elements": 300, "spacing_um": 10.0, "slide_mm": 0.5, "velocities_m_s": [1.0, 10.0], "profile_offset_mm": 200.0}})
}

pub async fn wait_for(c: &reqwest::Client, base: &str, job: &str, want: &[&str]) -> Value {
    let t = Instant::now();
    loop {
        let s: Value = c
            .get(format!("{base}/jobs/{job}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if want.contains(&s["status"].as_str().unwrap_or("")) {
            return s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "job {job} stuck: {s}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

pub async fn submit(c: &reqwest::Client, base: &str, body: &Value) -> String {
    let r = c
        .post(format!("{base}/processes/wet-grip/execution"))
        .json(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let loc = r.headers()["location"].to_str().unwrap().to_string();
    loc.trim_start_matches("/jobs/").to_string()
}

pub fn assert_problem(v: &Value, status: u16) {
    assert_eq!(v["status"], status, "{v}");
    assert!(v["type"].as_str().unwrap().starts_with("https://"), "{v}");
    assert!(v["title"].is_string() && v["detail"].is_string(), "{v}");
}
