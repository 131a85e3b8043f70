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
    let long = json!({"inputs": {"profile": "captif-station-0", "elements": 30000, "slide_mm": 3.0, "velocities_m_s": [10.0]}});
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
