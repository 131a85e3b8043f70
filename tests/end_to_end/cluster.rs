//! Issue 17: a cluster on loopback, real processes on one PostgreSQL of
//! the test's own: an API node (`serve --workers 0`) and two worker nodes
//! (`wetgrip worker`). A worker killed mid-job, then the API node killed
//! and restarted: each survey job still finishes with every unit exactly
//! once. A dismissal reaches the worker on the other node within 2 s.

use super::support::postgres::Postgres;
use super::support::*;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::io::BufRead;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A node process and its log lines as they came, with their time.
struct Node {
    child: std::process::Child,
    base: String,
    log: Arc<Mutex<Vec<(Instant, String)>>>,
}

impl Node {
    fn start(args: &[&str], api: bool, log_filter: &str) -> Node {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_wetgrip"))
            .args(args)
            .env("RUST_LOG", log_filter)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = child.stderr.take().unwrap();
        let log: Arc<Mutex<Vec<(Instant, String)>>> = Arc::default();
        let (tx, rx) = std::sync::mpsc::channel();
        {
            let log = log.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(stderr).lines() {
                    let Ok(line) = line else { break };
                    if let Some(addr) = line.strip_prefix("wetgrip listening on ") {
                        let _ = tx.send(addr.trim().to_string());
                    }
                    log.lock().unwrap().push((Instant::now(), line));
                }
            });
        }
        let mut node = Node {
            child,
            base: String::new(),
            log,
        };
        if api {
            // On a timeout the panic drops `node`, which kills the process.
            node.base = rx
                .recv_timeout(Duration::from_secs(30))
                .expect("the API node printed its address");
        }
        node
    }

    fn api(url: &str) -> Node {
        Node::start(
            &[
                "serve",
                "--bind",
                "127.0.0.1:0",
                "--workers",
                "0",
                "--lease-s",
                "3",
                "--database",
                url,
            ],
            true,
            "info,sqlx=warn",
        )
    }

    /// A worker node that logs each unit it claims.
    fn chatty_worker(url: &str) -> Node {
        Node::worker_logging(url, "info,wetgrip_service::worker=debug")
    }

    fn worker(url: &str) -> Node {
        Node::worker_logging(url, "info,sqlx=warn")
    }

    fn worker_logging(url: &str, filter: &str) -> Node {
        Node::start(
            &[
                "worker",
                "--workers",
                "1",
                "--lease-s",
                "3",
                "--database",
                url,
            ],
            false,
            filter,
        )
    }

    fn kill(&mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// When the log first said `what` at or after `since`.
    fn said(&self, what: &str, since: Instant) -> Option<Instant> {
        self.log
            .lock()
            .unwrap()
            .iter()
            .find(|(t, l)| *t >= since && l.contains(what))
            .map(|(t, _)| *t)
    }
}

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The example line as 3 survey segments of 7 patches at 2 velocities:
/// 42 units of work.
fn survey() -> Value {
    json!({"inputs": {"profile": "captif-station-0", "elements": 2000, "spacing_um": 5.0,
        "slide_mm": 1.0, "velocities_m_s": [1.0, 10.0], "segment_m": 0.6, "patches": 7}})
}

async fn progress(c: &reqwest::Client, base: &str, job: &str) -> Value {
    c.get(format!("{base}/jobs/{job}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

/// Waits until `job` has at least `percent` progress.
async fn until_progress(c: &reqwest::Client, base: &str, job: &str, percent: i64) {
    let t = Instant::now();
    loop {
        let st = progress(c, base, job).await;
        if st["progress"].as_i64().unwrap_or(0) >= percent {
            return;
        }
        assert!(t.elapsed() < Duration::from_secs(120), "no progress: {st}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Every unit of `job` exactly once in its result (count and identity, from
/// patches.csv) and once in the store; returns the units run more than once.
async fn every_unit_once(c: &reqwest::Client, base: &str, url: &str, job: &str) -> i64 {
    let csv = get_text(c, &format!("{base}/jobs/{job}/patches.csv")).await;
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    let ids: BTreeSet<(String, String, String)> = rows
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].into(), f[1].into(), f[2].into())
        })
        .collect();
    assert_eq!(rows.len(), 42, "42 patch values in the result:\n{csv}");
    assert_eq!(
        ids.len(),
        42,
        "each (segment, patch, velocity) once:\n{csv}"
    );
    let expected: BTreeSet<(String, String, String)> = (0..3)
        .flat_map(|s| {
            (0..7).flat_map(move |p| {
                ["1", "10"].map(|v| (s.to_string(), p.to_string(), v.to_string()))
            })
        })
        .collect();
    assert_eq!(ids, expected, "the planned units, no other");
    assert!(
        rows.iter().all(|l| l.ends_with(",\"\"")),
        "no unit failed:\n{csv}"
    );
    let db = wetgrip_service::store::open(url).await.unwrap();
    let (done, rerun): (i64, i64) = sqlx::query_as(
        "SELECT CAST(SUM(CASE WHEN status = 'done' THEN 1 ELSE 0 END) AS BIGINT),
                CAST(SUM(CASE WHEN attempts > 1 THEN 1 ELSE 0 END) AS BIGINT)
         FROM units WHERE job_id = $1",
    )
    .bind(job)
    .fetch_one(db.pool())
    .await
    .unwrap();
    db.close().await;
    assert_eq!(done, 42, "every unit done once in the store");
    rerun
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL"]
async fn a_cluster_loses_no_unit_when_a_worker_or_the_api_node_is_killed() {
    let pg = Postgres::start("cluster");
    let url = pg.database("wetgrip");
    let mut api = Node::api(&url);
    let mut w1 = Node::worker(&url);
    let w2 = Node::worker(&url);
    let c = client();

    // A worker killed mid-job: its unit returns when its lease expires
    // and the other worker finishes the job.
    let t = Instant::now();
    let job = submit(&c, &api.base, &survey()).await;
    // The API node's event stream follows what the worker nodes write.
    let stream = {
        let (c, url) = (c.clone(), format!("{}/jobs/{job}/events", api.base));
        tokio::spawn(async move {
            let mut resp = c.get(url).send().await.unwrap();
            let mut text = String::new();
            while let Some(chunk) = resp.chunk().await.unwrap() {
                text.push_str(&String::from_utf8_lossy(&chunk));
            }
            text
        })
    };
    until_progress(&c, &api.base, &job, 30).await;
    w1.kill();
    let st = wait_for(&c, &api.base, &job, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    let text = tokio::time::timeout(Duration::from_secs(30), stream)
        .await
        .expect("the stream ends at the terminal status")
        .unwrap();
    let events: Vec<Value> = text
        .lines()
        .filter_map(|l| l.strip_prefix("data: "))
        .map(|d| serde_json::from_str(d).unwrap())
        .collect();
    let progress: BTreeSet<i64> = events
        .iter()
        .filter_map(|e| e["progress"].as_i64())
        .collect();
    assert_eq!(events.last().unwrap()["status"], "successful", "{text}");
    assert!(
        progress.len() >= 5,
        "progress written by the worker nodes reached the stream: {progress:?}"
    );
    let rerun = every_unit_once(&c, &api.base, &url, &job).await;
    assert!(
        rerun <= 1,
        "only the killed worker's unit ran again: {rerun}"
    );
    println!(
        "worker killed at 30 %: the job finished in {:.1} s on the other worker, 42 units once each, {rerun} run again",
        t.elapsed().as_secs_f64()
    );

    // The API node killed and restarted: the workers go on meanwhile.
    let w1 = Node::worker(&url);
    let job = submit(&c, &api.base, &survey()).await;
    until_progress(&c, &api.base, &job, 30).await;
    api.kill();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let api = Node::api(&url);
    let st = wait_for(&c, &api.base, &job, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    let rerun = every_unit_once(&c, &api.base, &url, &job).await;
    assert_eq!(rerun, 0, "no unit ran twice: the workers never stopped");
    println!("API node killed and restarted at 30 %: 42 units once each");

    // A dismissal reaches the worker running the unit, on another node.
    let long = json!({"inputs": {"profile": "captif-station-0", "elements": 30000,
        "slide_mm": 10.0, "velocities_m_s": [3.0], "patches": 1}});
    let job = submit(&c, &api.base, &long).await;
    wait_for(&c, &api.base, &job, &["running"]).await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let t = Instant::now();
    let r = c
        .delete(format!("{}/jobs/{job}", api.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{:?}", r.text().await);
    let stopped = loop {
        if let Some(at) = [&w1, &w2]
            .iter()
            .find_map(|w| w.said("unit stopped: dismissed", t))
        {
            break at;
        }
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the unit did not stop"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let took = stopped.saturating_duration_since(t);
    println!("dismissal reached the worker node in {took:?}");
    assert!(took < Duration::from_secs(2), "dismissal took {took:?}");
    drop((api, w1, w2));
}

/// Two worker processes race for 1,000 tiny units of one job: no unit is
/// claimed twice (each row's fencing token is 1 and its attempts 1: a
/// second claim would have raised both), none is left behind, both
/// workers got units, and the result has each unit once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL"]
async fn two_worker_processes_race_for_a_thousand_units() {
    let pg = Postgres::start("race");
    let url = pg.database("wetgrip");
    let api = Node::api(&url);
    let (w1, w2) = (Node::chatty_worker(&url), Node::chatty_worker(&url));
    let c = client();
    let tiny = json!({"inputs": {"profile": "captif-station-0", "elements": 50, "spacing_um": 10.0,
        "slide_mm": 0.2, "windows": 4, "velocities_m_s": [1.0, 10.0], "patches": 500}});
    let t = Instant::now();
    let job = submit(&c, &api.base, &tiny).await;
    let st = wait_for(&c, &api.base, &job, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    let took = t.elapsed();
    let csv = get_text(&c, &format!("{}/jobs/{job}/patches.csv", api.base)).await;
    let ids: BTreeSet<(String, String)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[1].to_string(), f[2].to_string())
        })
        .collect();
    assert_eq!(csv.lines().count() - 1, 1000, "1,000 patch values");
    assert_eq!(ids.len(), 1000, "each (patch, velocity) once");
    let db = wetgrip_service::store::open(&url).await.unwrap();
    let (units, done, once): (i64, i64, i64) = sqlx::query_as(
        "SELECT COUNT(*),
                CAST(SUM(CASE WHEN status = 'done' THEN 1 ELSE 0 END) AS BIGINT),
                CAST(SUM(CASE WHEN claim = 1 AND attempts = 1 THEN 1 ELSE 0 END) AS BIGINT)
         FROM units WHERE job_id = $1",
    )
    .bind(&job)
    .fetch_one(db.pool())
    .await
    .unwrap();
    db.close().await;
    assert_eq!(
        (units, done, once),
        (1000, 1000, 1000),
        "claimed once each, none left"
    );
    let claimed = |w: &Node| {
        w.log
            .lock()
            .unwrap()
            .iter()
            .filter(|(_, l)| l.contains("unit running"))
            .count()
    };
    let (a, b) = (claimed(&w1), claimed(&w2));
    assert_eq!(a + b, 1000, "the workers' logs name 1,000 claims");
    assert!(a > 0 && b > 0, "both workers claimed units: {a} and {b}");
    println!(
        "1,000 units on two worker processes in {:.1} s ({a} and {b}), each claimed once",
        took.as_secs_f64()
    );
    drop((api, w1, w2));
}
