//! The service as its binary runs: uploads and jobs against the CLI's
//! numbers, and a server killed mid-job.

use super::support::*;
use serde_json::{json, Value};
use std::time::Duration;

/// Runs `wetgrip simulate --json` on the same inputs.
fn simulate_cli(args: &[&str]) -> Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wetgrip"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

struct Child {
    child: std::process::Child,
    base: String,
}

/// Starts `wetgrip serve` as a child process on a free port.
fn spawn_server(db: &std::path::Path, workers: &str) -> Child {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_wetgrip"))
        .args([
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--workers",
            workers,
            "--database",
        ])
        .arg(db)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = std::io::BufReader::new(stderr).lines();
    let base = loop {
        let line = lines
            .next()
            .expect("the server printed its address")
            .unwrap();
        if let Some(addr) = line.strip_prefix("wetgrip listening on ") {
            break addr.trim().to_string();
        }
    };
    // Keep draining the log so the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    Child { child, base }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn whole_flow_matches_the_cli() {
    let dir = TempDir::new("flow");
    let mut srv = spawn_server(&dir.0.join("wetgrip.db"), "2");
    let c = client();
    let base = &srv.base;
    // OGC documents.
    let landing: Value = c
        .get(format!("{base}/"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(landing["links"]
        .as_array()
        .unwrap()
        .iter()
        .any(|l| l["rel"] == "service-desc"));
    let conf: Value = c
        .get(format!("{base}/conformance"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(conf["conformsTo"].as_array().unwrap().len() >= 3);
    let proc_: Value = c
        .get(format!("{base}/processes/wet-grip"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(
        proc_["inputs"]["spacing_um"]["schema"]["default"]
            .as_f64()
            .unwrap()
            == 3.3
    );

    // The example profile is preloaded; run a small job on it.
    let job = submit(&c, base, &small_job("captif-station-0")).await;
    let st = wait_for(&c, base, &job, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    assert_eq!(st["progress"], 100);
    let doc: Value = c
        .get(format!("{base}/jobs/{job}/results"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let cli = simulate_cli(&[
        "simulate",
        "--elements",
        "300",
        "--spacing-um",
        "10",
        "--slide-mm",
        "0.5",
        "--velocity",
        "1,10",
        "--profile-offset-mm",
        "200",
        "--json",
    ]);
    assert_eq!(doc["results"], cli["results"], "service and CLI differ");
    assert_eq!(doc["persson"], cli["persson"]);
    assert_eq!(
        doc["provenance"]["profile_sha256"],
        cli["provenance"]["profile_sha256"]
    );
    assert_eq!(
        doc["provenance"]["material_sha256"],
        cli["provenance"]["material_sha256"]
    );
    assert_eq!(doc["settings"]["elements"], 300);
    // The same small job synchronously: 200 with the result document itself.
    let r = c
        .post(format!("{base}/processes/wet-grip/execution"))
        .header("prefer", "respond-sync")
        .json(&small_job("captif-station-0"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["preference-applied"], "respond-sync");
    let sync: Value = r.json().await.unwrap();
    assert_eq!(sync["results"], doc["results"]);

    // A multipart upload from a form, as a browser sends it.
    let csv = (0..4000)
        .map(|i| format!("{},{}\n", i as f64 * 0.05, 0.5 * (i as f64 * 0.05).sin()))
        .collect::<String>();
    let boundary = "XbOuNdArY";
    let body = format!(
        "--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"sine.csv\"\r\nContent-Type: text/csv\r\n\r\n{csv}\r\n--{boundary}--\r\n"
    );
    let r = c
        .post(format!("{base}/profiles?unit=mm"))
        .header(
            "content-type",
            format!("multipart/form-data; boundary={boundary}"),
        )
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["name"], "sine.csv");
    assert_eq!(p["metrics"]["samples"], 4000);

    // A real CAPTIF upload with its crop in the query.
    {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data/profiles/captif/20211011_aylesbury_dec_station_1.dat");
        let bytes = std::fs::read(&path).unwrap_or_else(|e| {
            panic!(
                "the vendored test profile {} is missing: {e}",
                path.display()
            )
        });
        let r = c
            .post(format!("{base}/profiles?name=station1&crop_start_mm=70.38&crop_end_mm=1878.711&spike_alpha=6"))
            .header("content-type", "text/plain")
            .body(bytes)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        let p: Value = r.json().await.unwrap();
        assert!(
            (p["metrics"]["mpd_mm"].as_f64().unwrap() / 3.03320 - 1.0).abs() < 0.005,
            "{}",
            p["metrics"]["mpd_mm"]
        );
        let id = p["id"].as_str().unwrap().to_string();
        let job = submit(&c, base, &small_job(&id)).await;
        let st = wait_for(&c, base, &job, &["successful", "failed"]).await;
        assert_eq!(st["status"], "successful", "{st}");
        let doc: Value = c
            .get(format!("{base}/jobs/{job}/results"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let path_s = path.to_string_lossy();
        let cli = simulate_cli(&[
            "simulate",
            "--profile",
            &path_s,
            "--crop-start-mm",
            "70.38",
            "--crop-end-mm",
            "1878.711",
            "--elements",
            "300",
            "--spacing-um",
            "10",
            "--slide-mm",
            "0.5",
            "--velocity",
            "1,10",
            "--profile-offset-mm",
            "200",
            "--json",
        ]);
        assert_eq!(
            doc["results"], cli["results"],
            "service and CLI differ on CAPTIF station 1"
        );
        // Delete the finished job, then the profile.
        let r = c.delete(format!("{base}/jobs/{job}")).send().await.unwrap();
        assert_eq!(r.status(), 200);
        let r = c
            .delete(format!("{base}/profiles/{id}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204);
    }
    srv.child.kill().unwrap();
    srv.child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_server_loses_nothing_and_finishes_the_job_after_restart() {
    let dir = TempDir::new("crash");
    let db = dir.0.join("wetgrip.db");
    let c = client();
    let mut first = spawn_server(&db, "1");
    let base = first.base.clone();
    let r = c
        .post(format!("{base}/profiles?spacing_mm=0.01&name=sine"))
        .header("content-type", "text/csv")
        .body(
            (0..20_000)
                .map(|i| {
                    format!(
                        "{}\n",
                        0.2 * (i as f64 * 0.01 * std::f64::consts::TAU).sin()
                    )
                })
                .collect::<String>(),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let profile: Value = r.json().await.unwrap();
    // A job of several seconds, and one queued behind it.
    let long = json!({"inputs": {"profile": "captif-station-0", "elements": 30000, "slide_mm": 3.0, "velocities_m_s": [10.0], "patches": 1}});
    let job = submit(&c, &base, &long).await;
    let queued = submit(&c, &base, &small_job("captif-station-0")).await;
    wait_for(&c, &base, &job, &["running"]).await;
    tokio::time::sleep(Duration::from_millis(800)).await;
    first.child.kill().unwrap();
    first.child.wait().unwrap();

    let mut second = spawn_server(&db, "1");
    let base = second.base.clone();
    let st = wait_for(&c, &base, &job, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    assert_eq!(st["attempts"], 2, "{st}");
    let st = wait_for(&c, &base, &queued, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    let p = c
        .get(format!(
            "{base}/profiles/{}",
            profile["id"].as_str().unwrap()
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(p.status(), 200, "the uploaded profile survived");
    let results = c
        .get(format!("{base}/jobs/{job}/results"))
        .send()
        .await
        .unwrap();
    assert_eq!(results.status(), 200);
    eprintln!(
        "killed while running, restarted: job finished on attempt {}",
        st["attempts"]
    );
    second.child.kill().unwrap();
    second.child.wait().unwrap();
}

/// Issue 16: SIGKILLs at random points (during uploads, claims, progress
/// and result writes) while clients upload and submit: every upload and
/// every job the server acknowledged is there after the restart, and once
/// the queue drains every job is terminal. The kill times are pseudo-random
/// from a fixed seed, so a failure repeats.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_kills_at_random_points_lose_nothing() {
    let dir = TempDir::new("kills");
    let db = dir.0.join("wetgrip.db");
    let c = client();
    let mut seed: u64 = 0x9e3779b97f4a7c15;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let csv: String = (0..4_000)
        .map(|i| {
            format!(
                "{}\n",
                0.3 * (i as f64 * 0.013).sin() + 0.1 * (i as f64 * 0.41).cos()
            )
        })
        .collect();
    let small = json!({"inputs": {"profile": "captif-station-0", "elements": 500, "spacing_um": 10.0, "slide_mm": 1.0, "velocities_m_s": [1.0, 10.0], "profile_offset_mm": 100.0}});
    let medium = json!({"inputs": {"profile": "captif-station-0", "elements": 4000, "spacing_um": 5.0, "slide_mm": 2.0, "velocities_m_s": [3.0]}});
    let (mut profiles, mut jobs) = (Vec::<String>::new(), Vec::<String>::new());
    for kill in 0..20 {
        let mut srv = spawn_server(&db, "2");
        let base = srv.base.clone();
        // Everything acknowledged before this start is still there.
        for p in &profiles {
            let r = c.get(format!("{base}/profiles/{p}")).send().await.unwrap();
            assert_eq!(r.status(), 200, "profile {p} lost before kill {kill}");
        }
        for j in &jobs {
            let r = c.get(format!("{base}/jobs/{j}")).send().await.unwrap();
            assert_eq!(r.status(), 200, "job {j} lost before kill {kill}");
        }
        let deadline = std::time::Instant::now() + Duration::from_millis(200 + next() % 1500);
        // Clients: an upload and two submissions in each life, then the
        // workers run until the kill; only what was acknowledged (201) counts.
        let mut k = 0u64;
        while std::time::Instant::now() < deadline {
            k += 1;
            if k > 3 {
                tokio::time::sleep(Duration::from_millis(20)).await;
                continue;
            }
            let r = match k % 3 {
                0 => {
                    c.post(format!(
                        "{base}/profiles?spacing_mm=0.05&name=kill-{kill}-{k}"
                    ))
                    .header("content-type", "text/csv")
                    .body(csv.clone())
                    .send()
                    .await
                }
                1 => {
                    c.post(format!("{base}/processes/wet-grip/execution"))
                        .json(&small)
                        .send()
                        .await
                }
                _ => {
                    c.post(format!("{base}/processes/wet-grip/execution"))
                        .json(&medium)
                        .send()
                        .await
                }
            };
            if let Ok(r) = r {
                if r.status() == 201 {
                    let v: Value = r.json().await.unwrap_or_default();
                    match (k % 3, v["id"].as_str(), v["jobID"].as_str()) {
                        (0, Some(id), _) => profiles.push(id.into()),
                        (_, _, Some(id)) => jobs.push(id.into()),
                        _ => {}
                    }
                }
            }
        }
        srv.child.kill().unwrap();
        srv.child.wait().unwrap();
    }
    // Drain: every job ends, none is lost.
    let mut srv = spawn_server(&db, "2");
    let base = srv.base.clone();
    let mut counts = std::collections::BTreeMap::new();
    for j in &jobs {
        let st = wait_for(&c, &base, j, &["successful", "failed", "dismissed"]).await;
        if st["status"] == "failed" {
            let msg = st["message"].as_str().unwrap_or("");
            assert!(
                msg.contains("attempts"),
                "only a job killed on each attempt may fail: {st}"
            );
        }
        *counts
            .entry(st["status"].as_str().unwrap().to_string())
            .or_insert(0) += 1;
    }
    for p in &profiles {
        let r = c.get(format!("{base}/profiles/{p}")).send().await.unwrap();
        assert_eq!(r.status(), 200, "profile {p} lost");
    }
    eprintln!(
        "20 SIGKILLs: {} uploads and {} jobs acknowledged, none lost; jobs ended {counts:?}",
        profiles.len(),
        jobs.len()
    );
    assert!(
        jobs.len() >= 30 && profiles.len() >= 15,
        "the clients got work in"
    );
    srv.child.kill().unwrap();
    srv.child.wait().unwrap();
}

/// Waits until `job` runs its unit's attempt `attempt`: a job stays running
/// over a restart, so its status alone does not say the new attempt began.
async fn running_attempt(c: &reqwest::Client, base: &str, job: &str, attempt: i64) {
    let t = std::time::Instant::now();
    loop {
        let st = wait_for(c, base, job, &["running"]).await;
        if st["attempts"] == attempt {
            return;
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "attempt {attempt}: {st}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Issue 16: a job that crashed the server on each attempt is failed, not
/// retried forever; a recovered job is dismissed within 2 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_killed_on_every_attempt_fails_and_a_recovered_one_dismisses() {
    let dir = TempDir::new("attempts");
    let db = dir.0.join("wetgrip.db");
    let c = client();
    // One patch: one unit, which the kills hit on each of its attempts.
    let long = json!({"inputs": {"profile": "captif-station-0", "elements": 30000, "slide_mm": 30.0, "velocities_m_s": [1.0], "patches": 1}});
    let mut job = String::new();
    for attempt in 1..=3 {
        let mut srv = spawn_server(&db, "1");
        if attempt == 1 {
            job = submit(&c, &srv.base, &long).await;
        }
        running_attempt(&c, &srv.base, &job, attempt).await;
        srv.child.kill().unwrap();
        srv.child.wait().unwrap();
    }
    let mut srv = spawn_server(&db, "1");
    let st = wait_for(&c, &srv.base, &job, &["failed", "successful"]).await;
    assert_eq!(st["status"], "failed", "{st}");
    assert!(
        st["message"]
            .as_str()
            .unwrap()
            .contains("each of its 3 attempts"),
        "{st}"
    );
    // A recovered job (running again after a kill) stops within 2 s of its
    // dismissal: the job queued behind it starts.
    let again = submit(&c, &srv.base, &long).await;
    wait_for(&c, &srv.base, &again, &["running"]).await;
    srv.child.kill().unwrap();
    srv.child.wait().unwrap();
    let mut srv = spawn_server(&db, "1");
    running_attempt(&c, &srv.base, &again, 2).await;
    let behind = submit(&c, &srv.base, &small_job("captif-station-0")).await;
    let t = std::time::Instant::now();
    let r = c
        .delete(format!("{}/jobs/{again}", srv.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["status"], "dismissed", "{v}");
    wait_for(&c, &srv.base, &behind, &["running", "successful"]).await;
    let took = t.elapsed();
    eprintln!("a recovered job's worker was free {took:?} after its dismissal");
    assert!(took < Duration::from_secs(2), "{took:?}");
    srv.child.kill().unwrap();
    srv.child.wait().unwrap();
}

/// Issue 16, defect 8: at about 20,000 held connections accept failed with
/// EMFILE and /healthz stopped answering. Under a descriptor limit of 64,
/// 100 idle connections make accept fail; the server logs it, waits, cuts
/// the idle ones at the header timeout and answers again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn accept_errors_are_survived_when_descriptors_run_out() {
    use std::io::BufRead;
    let dir = TempDir::new("emfile");
    let db = dir.0.join("wetgrip.db");
    let mut child = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -n 64 && exec {} serve --bind 127.0.0.1:0 --workers 0 --header-timeout-s 1 --database {}",
            env!("CARGO_BIN_EXE_wetgrip"),
            db.display()
        ))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    let base = loop {
        let line = lines
            .next()
            .expect("the server printed its address")
            .unwrap();
        if let Some(addr) = line.strip_prefix("wetgrip listening on ") {
            break addr.trim().to_string();
        }
    };
    let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let sink = log.clone();
    std::thread::spawn(move || {
        for l in lines.map_while(Result::ok) {
            sink.lock().unwrap().push_str(&l);
        }
    });
    let addr = base.trim_start_matches("http://").to_string();
    let mut idle = Vec::new();
    for _ in 0..100 {
        if let Ok(s) = tokio::net::TcpStream::connect(&addr).await {
            idle.push(s);
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(
        log.lock().unwrap().contains("accept failed"),
        "the descriptors ran out: {}",
        log.lock().unwrap()
    );
    // The idle connections are cut after the header timeout; then it answers.
    let c = client();
    let t = std::time::Instant::now();
    let r = tokio::time::timeout(
        Duration::from_secs(20),
        c.get(format!("{base}/healthz")).send(),
    )
    .await
    .expect("answered")
    .unwrap();
    assert_eq!(r.status(), 200);
    eprintln!(
        "with descriptors exhausted, /healthz answered after {:?}",
        t.elapsed()
    );
    assert!(child.try_wait().unwrap().is_none(), "the server lives");
    drop(idle);
    child.kill().unwrap();
    child.wait().unwrap();
}
