//! Issue 16's defects, each driven over HTTP (or at the server's start)
//! against the real server on a random port with a temporary database:
//! every test here failed before its fix.

mod support;

use serde_json::{json, Value};
use std::time::{Duration, Instant};
use support::*;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use wetgrip_service::{Server, ServiceError};

async fn problem(r: reqwest::Response, status: u16) -> Value {
    assert_eq!(r.status().as_u16(), status, "{:?}", r.headers());
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let v: Value = r.json().await.unwrap();
    assert_problem(&v, status);
    v
}

async fn execute(c: &reqwest::Client, base: &str, inputs: Value) -> reqwest::Response {
    c.post(format!("{base}/processes/wet-grip/execution"))
        .json(&json!({ "inputs": inputs }))
        .send()
        .await
        .unwrap()
}

// Defect 1: a 5.6 KB CSV whose last distance is 1e12 mm aborted the process.
async fn a_stray_distance_is_a_422_and_the_server_lives() {
    let srv = start_with("stray", |c| c.workers = 0).await;
    let c = client();
    let mut csv = String::from("distance_mm,height_mm\n");
    for i in 0..400 {
        csv.push_str(&format!("{},{}\n", i as f64 * 0.5, (i % 7) as f64 * 0.1));
    }
    for last in ["1e12", "1e308"] {
        let body = format!("{csv}{last},0.3\n");
        let r = c
            .post(format!("{}/profiles", srv.base))
            .header("content-type", "text/csv")
            .body(body)
            .send()
            .await
            .unwrap();
        let v = problem(r, 422).await;
        assert!(v["detail"].as_str().unwrap().contains("segments"), "{v}");
    }
    assert_eq!(
        c.get(format!("{}/healthz", srv.base))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    srv.shutdown().await;
}

// Defects 2, 3 and 10 (units, prefixes): physical ranges and the work
// limits at submission, in the API's units, with the field named once.
async fn out_of_range_and_oversized_jobs_are_refused_at_submission() {
    let srv = start_with("ranges", |c| {
        c.workers = 0;
        c.tenant_max_work = 5e10;
    })
    .await;
    let c = client();
    let base = &srv.base;
    let p = "captif-station-0";
    let cases = [
        (
            json!({"profile": p, "pressure_mpa": 1e6}),
            "inputs.pressure_mpa",
            "0.001 to 2 MPa",
        ),
        (
            json!({"profile": p, "pressure_mpa": 100}),
            "inputs.pressure_mpa",
            "got 100 MPa",
        ),
        (
            json!({"profile": p, "temperature_c": 1e6}),
            "inputs.temperature_c",
            "-50 to 300 degC",
        ),
        (
            json!({"profile": p, "slide_mm": 9.2e15, "periodic": true}),
            "inputs.slide_mm",
            "got 9200000000000000 mm",
        ),
        (
            json!({"profile": p, "slide_mm": -0.001}),
            "inputs.slide_mm",
            "got -0.001 mm",
        ),
        (
            json!({"profile": p, "elements": 10_000_000, "periodic": true}),
            "inputs.elements",
            "operator's limit",
        ),
        (
            json!({"profile": p, "velocities_m_s": (1..=100).collect::<Vec<i32>>()}),
            "inputs.velocities_m_s",
            "operator's limit",
        ),
        (
            json!({"profile": p, "elements": 0}),
            "inputs.elements",
            "got 0",
        ),
    ];
    for (inputs, field, text) in cases {
        let v = problem(execute(&c, base, inputs.clone()).await, 422).await;
        assert_eq!(v["field"], field, "{inputs}: {v}");
        let detail = v["detail"].as_str().unwrap();
        assert!(detail.contains(text), "{inputs}: {detail}");
        let bare = field.trim_start_matches("inputs.");
        assert!(
            !detail.starts_with(bare),
            "the field once, not as a prefix: {detail}"
        );
    }
    // The tenant's quota on queued work: the paper-default single-patch job
    // (2e10) fits twice in 5e10, the third is a 429 with Retry-After.
    for _ in 0..2 {
        let r = execute(&c, base, json!({"profile": p, "patches": 1})).await;
        assert_eq!(r.status(), 201);
    }
    let r = execute(&c, base, json!({"profile": p, "patches": 1})).await;
    assert!(r.headers().contains_key("retry-after"));
    let v = problem(r, 429).await;
    assert!(v["detail"].as_str().unwrap().contains("queued work"), "{v}");
    srv.shutdown().await;
}

// Defect 4: submit then DELETE at once; 4 of 30 dismissals answered
// "dismissed" and the job later ended "successful".
async fn a_dismissed_job_never_ends_successful() {
    let srv = start_with("race", |c| c.workers = 2).await;
    let c = client();
    let base = &srv.base;
    let tiny = json!({"inputs": {"profile": "captif-station-0", "elements": 100, "spacing_um": 10.0, "slide_mm": 0.1, "windows": 4, "velocities_m_s": [10.0], "profile_offset_mm": 200.0}});
    let mut ids = Vec::new();
    for _ in 0..30 {
        let id = submit(&c, base, &tiny).await;
        let r = c.delete(format!("{base}/jobs/{id}")).send().await.unwrap();
        assert_eq!(r.status(), 200);
        let v: Value = r.json().await.unwrap();
        // A job that finished before the DELETE arrived is deleted instead.
        if v["message"] != "deleted with its result" {
            assert_eq!(v["status"], "dismissed", "{v}");
            ids.push(id);
        }
    }
    // Give every worker time to finish what it had claimed.
    tokio::time::sleep(Duration::from_secs(2)).await;
    for id in &ids {
        let v: Value = get_json(&c, &format!("{base}/jobs/{id}")).await;
        assert_eq!(v["status"], "dismissed", "{v}");
        let r = c
            .get(format!("{base}/jobs/{id}/results"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 404, "a dismissed job has no result");
    }
    eprintln!(
        "{} of 30 dismissed before finishing; all stayed dismissed",
        ids.len()
    );
    srv.shutdown().await;
}

// Defect 5: a second `wetgrip serve` on the same database took over the
// running job, even when it failed to bind its port.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_server_on_the_database_refuses_and_changes_nothing() {
    let srv = start_with("lock", |c| c.workers = 1).await;
    let c = client();
    let long = json!({"inputs": {"profile": "captif-station-0", "elements": 30000, "slide_mm": 20.0, "velocities_m_s": [1.0]}});
    let job = submit(&c, &srv.base, &long).await;
    let before = wait_for(&c, &srv.base, &job, &["running"]).await;
    let mut second = wetgrip_service::Config::new("127.0.0.1:0".parse().unwrap(), srv.db.clone());
    second.workers = 1;
    match Server::bind(second).await {
        Err(ServiceError::Locked { .. }) => {}
        Err(e) => panic!("expected the lock to refuse: {e}"),
        Ok(_) => panic!("a second server started on a locked database"),
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let after: Value = get_json(&c, &format!("{}/jobs/{job}", srv.base)).await;
    assert_eq!(after["status"], "running", "{after}");
    assert_eq!(after["attempts"], before["attempts"], "not claimed again");
    c.delete(format!("{}/jobs/{job}", srv.base))
        .send()
        .await
        .unwrap();
    srv.shutdown().await;
}

// Defect 5: leases were written but never used. A running job whose lease
// expired (its worker gone) is returned to the queue by the sweep.
async fn the_sweep_reclaims_an_expired_lease() {
    let srv = start_with("sweep", |c| {
        c.workers = 0;
        c.lease_s = 1;
    })
    .await;
    let c = client();
    let job = submit(&c, &srv.base, &small_job("captif-station-0")).await;
    // A worker elsewhere claimed unit 0 and died: running, lease in the past.
    let db = wetgrip_service::store::open(&srv.db).await.unwrap();
    sqlx::query("UPDATE jobs SET status = 'running' WHERE id = $1")
        .bind(&job)
        .execute(db.pool())
        .await
        .unwrap();
    let claim = |attempts: i64| {
        sqlx::query("UPDATE units SET status = 'running', claim = claim + 1, attempts = $1, lease_until = 0 WHERE job_id = $2 AND idx = 0")
            .bind(attempts)
            .bind(&job)
            .execute(db.pool())
    };
    let unit = || {
        sqlx::query_as::<_, (String, Option<String>)>(
            "SELECT status, error FROM units WHERE job_id = $1 AND idx = 0",
        )
        .bind(&job)
        .fetch_one(db.pool())
    };
    let until = |want: &'static str| async move {
        let t = Instant::now();
        loop {
            let (status, error) = unit().await.unwrap();
            if status == want {
                return error;
            }
            assert!(t.elapsed() < Duration::from_secs(20), "unit 0 is {status}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    claim(1).await.unwrap();
    assert_eq!(until("queued").await, None, "queued again, no error");
    // Past its attempts, it fails instead of running forever.
    claim(3).await.unwrap();
    let error = until("failed").await.unwrap();
    assert!(
        error.contains("lease expired on each of its 3 attempts"),
        "{error}"
    );
    db.close().await;
    srv.shutdown().await;
}

// Defect 6: with the database refusing writes as a job finished, "storing
// the result failed" left the job running forever, and /readyz said ready.
// With units of work (issue 14) the unit whose result cannot be stored is
// not lost: its lease runs out, the sweep queues it again and it is
// computed once more; the job then succeeds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_unit_whose_result_cannot_be_stored_runs_again_after_its_lease() {
    let srv = start_with("writes", |c| {
        c.workers = 1;
        c.busy_timeout = Duration::from_millis(100);
        c.write_attempts = 3;
        c.write_backoff = Duration::from_millis(100);
    })
    .await;
    let c = client();
    // A job of a few seconds (about 1e9 ERE x arm x steps), so that the
    // lock below is taken before it ends.
    let job = submit(&c, &srv.base, &json!({"inputs": {"profile": "captif-station-0", "elements": 30000, "slide_mm": 3.0, "velocities_m_s": [3.0], "patches": 1}})).await;
    wait_for(&c, &srv.base, &job, &["running"]).await;
    // Another connection holds the write lock: every write of the server
    // fails (after its 100 ms busy timeout).
    let opts = sqlx::sqlite::SqliteConnectOptions::new().filename(&srv.db);
    let mut other = sqlx::ConnectOptions::connect(&opts).await.unwrap();
    sqlx::query("BEGIN EXCLUSIVE")
        .execute(&mut other)
        .await
        .unwrap();
    let r = c.get(format!("{}/readyz", srv.base)).send().await.unwrap();
    assert_eq!(r.status(), 503, "not ready while writes fail");
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["database_writable"], false, "{v}");
    // The run ends meanwhile (its heartbeats fail, its lease of 30 s holds):
    // the solver time in /metrics, counted before the result is written,
    // says when. The result write then fails three times (under a second);
    // the failure is retried until the lock goes.
    let t = Instant::now();
    loop {
        let m = get_text(&c, &format!("{}/metrics", srv.base)).await;
        let solver: f64 = m
            .lines()
            .find_map(|l| l.strip_prefix("wetgrip_solver_seconds_total "))
            .and_then(|v| v.parse().ok())
            .unwrap();
        if solver > 0.0 {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(25),
            "the run did not end under the lock"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_secs(3)).await;
    sqlx::query("ROLLBACK").execute(&mut other).await.unwrap();
    let v = wait_for(&c, &srv.base, &job, &["failed", "successful"]).await;
    assert_eq!(v["status"], "successful", "{v}");
    assert_eq!(v["attempts"], 2, "computed again after its lease: {v}");
    let r = c.get(format!("{}/readyz", srv.base)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    srv.shutdown().await;
}

// Defect 6: with the database files deleted, uploads answered 201 and were
// lost while /readyz said ready.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readyz_fails_when_the_database_file_is_gone() {
    let srv = start_with("gone", |c| c.workers = 0).await;
    let c = client();
    assert_eq!(
        c.get(format!("{}/readyz", srv.base))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    std::fs::remove_file(&srv.db).unwrap();
    let r = c.get(format!("{}/readyz", srv.base)).send().await.unwrap();
    assert_eq!(r.status(), 503);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["database_same_file"], false, "{v}");
    srv.shutdown().await;
}

// Issue 17: /readyz fails while PostgreSQL is unreachable and recovers
// when it returns; what was stored before is there, and jobs run again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs PostgreSQL"]
async fn readyz_fails_while_postgres_is_down_and_recovers() {
    let mut srv = on(Backend::Postgres, start_with("pgdown", |c| c.workers = 1)).await;
    let c = client();
    let base = srv.base.clone();
    let ready = || async {
        c.get(format!("{base}/readyz"))
            .send()
            .await
            .unwrap()
            .status()
    };
    assert_eq!(ready().await, 200);
    let before = upload_example(&c, &srv.base).await;
    srv.postgres().unwrap().stop();
    let t = Instant::now();
    assert_eq!(ready().await, 503, "not ready while the database is down");
    let took = t.elapsed();
    println!("readyz answered 503 in {took:?} with PostgreSQL down");
    // Its 2 s bound, with room for a loaded machine.
    assert!(took < Duration::from_secs(4), "readyz took {took:?}");
    srv.postgres().unwrap().start_again();
    let t = Instant::now();
    while ready().await != 200 {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "readyz did not recover"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    println!(
        "readyz ready again {:?} after PostgreSQL started",
        t.elapsed()
    );
    let r = c
        .get(format!("{}/profiles/{before}", srv.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "the upload from before is kept");
    let job = submit(&c, &srv.base, &small_job(&before)).await;
    let v = wait_for(&c, &srv.base, &job, &["successful", "failed"]).await;
    assert_eq!(v["status"], "successful", "{v}");
    srv.shutdown().await;
}

// Defect 8: half-open connections were held indefinitely.
async fn a_client_that_never_finishes_its_headers_is_cut() {
    let srv = start_with("slowloris", |c| {
        c.workers = 0;
        c.header_timeout = Duration::from_secs(1);
    })
    .await;
    let addr = srv.base.trim_start_matches("http://").to_string();
    let mut s = tokio::net::TcpStream::connect(&addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: ")
        .await
        .unwrap();
    let t = Instant::now();
    let mut buf = Vec::new();
    let n = tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut buf))
        .await
        .expect("the server closes the connection");
    let took = t.elapsed();
    eprintln!(
        "a half-sent request was cut after {took:?} ({n:?}, {} bytes)",
        buf.len()
    );
    assert!(took < Duration::from_secs(5), "{took:?}");
    srv.shutdown().await;
}

// Defect 8: no connection cap (about 20,000 connections exhausted the
// descriptors and /healthz stopped answering). At the cap, new
// connections wait; one freed lets the next in.
async fn connections_beyond_the_cap_wait_for_a_free_one() {
    let srv = start_with("cap", |c| {
        c.workers = 0;
        c.max_connections = 4;
        c.header_timeout = Duration::from_secs(2);
    })
    .await;
    let addr = srv.base.trim_start_matches("http://").to_string();
    let mut idle = Vec::new();
    for _ in 0..4 {
        idle.push(tokio::net::TcpStream::connect(&addr).await.unwrap());
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let c = client();
    let t = Instant::now();
    let r = c.get(format!("{}/healthz", srv.base)).send().await.unwrap();
    let waited = t.elapsed();
    assert_eq!(r.status(), 200);
    // The idle ones are cut by the header timeout (2 s), then it is served.
    eprintln!("the fifth connection was served after {waited:?}");
    assert!(
        waited >= Duration::from_millis(1000),
        "{waited:?}: the cap did not hold"
    );
    drop(idle);
    srv.shutdown().await;
}

// Defect 9: no authentication or tenancy; anyone listed and deleted
// everything, built-ins included.
async fn tenants_see_only_their_own_and_the_builtins() {
    let (srv, keys) = start_with_keys("tenants", &["acme", "other"], |c| c.workers = 1).await;
    let base = &srv.base;
    let anon = client();
    let a = client_with_key(&keys[0]);
    let b = client_with_key(&keys[1]);
    // No key, a wrong key: 401 with WWW-Authenticate; public routes stay open.
    for r in [
        anon.get(format!("{base}/jobs")).send().await.unwrap(),
        client_with_key("wg_not_a_key")
            .get(format!("{base}/profiles"))
            .send()
            .await
            .unwrap(),
    ] {
        assert!(r.headers()["www-authenticate"]
            .to_str()
            .unwrap()
            .starts_with("Bearer"));
        problem(r, 401).await;
    }
    assert_eq!(
        anon.get(format!("{base}/healthz"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let session: Value = get_json(&anon, &format!("{base}/session")).await;
    assert_eq!(session["access"], "keys");
    assert_eq!(session["authenticated"], false);
    // Tenant a's profile and job: b gets 404 for both, and lists neither.
    let own = upload_example(&a, base).await;
    let job = submit(&a, base, &small_job(&own)).await;
    for path in [
        format!("/profiles/{own}"),
        format!("/jobs/{job}"),
        format!("/profiles/{own}/psd"),
    ] {
        let r = b.get(format!("{base}{path}")).send().await.unwrap();
        problem(r, 404).await;
    }
    let r = execute(&b, base, json!({"profile": own})).await;
    let v = problem(r, 422).await;
    assert_eq!(v["field"], "inputs.profile");
    let listed: Value = get_json(&b, &format!("{base}/profiles")).await;
    let ids: Vec<&str> = listed["profiles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["captif-station-0"], "only the built-in");
    let jobs: Value = get_json(&b, &format!("{base}/jobs")).await;
    assert!(jobs["jobs"].as_array().unwrap().is_empty());
    problem(
        b.delete(format!("{base}/jobs/{job}")).send().await.unwrap(),
        404,
    )
    .await;
    // Built-ins: readable by all, deletable by none.
    assert_eq!(
        b.get(format!("{base}/materials/tread-default"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    problem(
        a.delete(format!("{base}/profiles/captif-station-0"))
            .send()
            .await
            .unwrap(),
        403,
    )
    .await;
    let v = wait_for(&a, base, &job, &["successful", "failed"]).await;
    assert_eq!(v["status"], "successful", "{v}");
    // The dashboard's session: the key in an HttpOnly, SameSite=Strict cookie.
    let r = anon
        .post(format!("{base}/session"))
        .json(&json!({"key": keys[0]}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let cookie = r.headers()["set-cookie"].to_str().unwrap().to_string();
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let r = anon
        .get(format!("{base}/jobs/{job}"))
        .header("cookie", cookie.split(';').next().unwrap())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    // A revoked key is a 401 at once.
    let db = wetgrip_service::store::open(&srv.db).await.unwrap();
    let id = wetgrip_service::keys::list(&db).await.unwrap()[1]
        .id
        .clone();
    assert!(wetgrip_service::keys::revoke(&db, &id).await.unwrap());
    db.close().await;
    problem(b.get(format!("{base}/jobs")).send().await.unwrap(), 401).await;
    srv.shutdown().await;
}

// Defect 9: a server bound beyond loopback started without keys.
async fn beyond_loopback_the_server_refuses_to_start_without_keys() {
    let mut dir = TempDir::new("nokeys");
    let db = database(&mut dir);
    let mut c = wetgrip_service::Config::new("0.0.0.0:0".parse().unwrap(), db.clone());
    match Server::bind(c.clone()).await {
        Err(ServiceError::NeedsHosts(_)) => {}
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("started on every interface without host names"),
    }
    c.allowed_hosts = vec!["wetgrip.example".into()];
    match Server::bind(c).await {
        Err(e @ ServiceError::NeedsKeys { .. }) => {
            assert!(e.to_string().contains("wetgrip keys create"), "{e}")
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("started beyond loopback without keys"),
    }
}

// Defect 9: a page on another origin queued a job (no content type, no
// Origin or Host check), and no page carried CSP, nosniff or frame headers.
async fn cross_site_requests_are_refused_and_pages_carry_security_headers() {
    let srv = start_with("xsite", |c| c.workers = 0).await;
    let c = client();
    let base = &srv.base;
    let body = json!({"inputs": {"profile": "captif-station-0"}}).to_string();
    let execute_with = |headers: &[(&str, &str)]| {
        let mut r = c
            .post(format!("{base}/processes/wet-grip/execution"))
            .body(body.clone());
        for (k, v) in headers {
            r = r.header(*k, *v);
        }
        r.send()
    };
    // What fetch(..., {mode: "no-cors"}) sends: text/plain, or no type.
    problem(execute_with(&[]).await.unwrap(), 415).await;
    problem(
        execute_with(&[("content-type", "text/plain")])
            .await
            .unwrap(),
        415,
    )
    .await;
    // Another origin, another Host (DNS rebinding).
    let evil = [
        ("content-type", "application/json"),
        ("origin", "http://evil.example"),
    ];
    problem(execute_with(&evil).await.unwrap(), 403).await;
    let r = c
        .get(format!("{base}/jobs"))
        .header("host", "evil.example:80")
        .send()
        .await
        .unwrap();
    problem(r, 403).await;
    // The same origin is fine.
    let same = [
        ("content-type", "application/json"),
        ("origin", base.as_str()),
    ];
    let r = execute_with(&same).await.unwrap();
    assert_eq!(r.status(), 201);
    for path in [
        "/",
        "/dashboard.js",
        "/jobs",
        "/no/such/route",
        "/profiles/captif-station-0/plots/profile.svg",
    ] {
        let r = c
            .get(format!("{base}{path}"))
            .header("accept", "text/html")
            .send()
            .await
            .unwrap();
        let h = r.headers();
        assert!(
            h["content-security-policy"]
                .to_str()
                .unwrap()
                .contains("frame-ancestors 'none'"),
            "{path}"
        );
        assert_eq!(h["x-content-type-options"], "nosniff", "{path}");
        assert_eq!(h["x-frame-options"], "DENY", "{path}");
    }
    srv.shutdown().await;
}

// Defect 10: /profiles ignored limit (9.1 MB for 5,510 profiles); names had
// no limit; a long URI answered 414 with an empty body; 500s carried SQL.
async fn lists_page_names_are_bounded_and_errors_say_no_sql() {
    let srv = start_with("pages", |c| c.workers = 0).await;
    let c = client();
    let base = &srv.base;
    for _ in 0..3 {
        upload_example(&c, base).await;
    }
    let page: Value = get_json(&c, &format!("{base}/profiles?limit=2")).await;
    assert_eq!(page["profiles"].as_array().unwrap().len(), 2);
    let next = page["links"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["rel"] == "next")
        .expect("a next link");
    let rest: Value = get_json(&c, &format!("{base}{}", next["href"].as_str().unwrap())).await;
    assert_eq!(
        rest["profiles"].as_array().unwrap().len(),
        2,
        "3 uploads and the built-in"
    );
    assert!(!rest["links"]
        .as_array()
        .unwrap()
        .iter()
        .any(|l| l["rel"] == "next"));
    let v = problem(
        c.get(format!("{base}/materials?limit=0"))
            .send()
            .await
            .unwrap(),
        422,
    )
    .await;
    assert_eq!(v["field"], "limit");
    // The status filter, one status and several, with a page after it.
    let mut queued = Vec::new();
    for _ in 0..3 {
        queued.push(submit(&c, base, &small_job("captif-station-0")).await);
    }
    let jobs = |q: &'static str| {
        let c = c.clone();
        async move {
            let v: Value = get_json(&c, &format!("{base}/jobs?{q}")).await;
            v["jobs"]
                .as_array()
                .unwrap_or_else(|| panic!("{q}: {v}"))
                .iter()
                .map(|j| j["jobID"].as_str().unwrap().to_string())
                .collect::<Vec<_>>()
        }
    };
    let mut accepted = jobs("status=accepted").await;
    accepted.sort();
    queued.sort();
    assert_eq!(accepted, queued, "every queued job is accepted");
    assert_eq!(jobs("status=accepted,running&limit=2").await.len(), 2);
    assert_eq!(
        jobs("status=accepted,running&limit=2&offset=2").await.len(),
        1
    );
    assert!(jobs("status=successful,failed,dismissed").await.is_empty());
    // Names: length and control characters.
    let bytes = wetgrip_core::example::BYTES.to_vec();
    for (name, text) in [
        ("x".repeat(201), "1 to 200 characters"),
        ("a%00b".into(), "control characters"),
    ] {
        let r = c
            .post(format!("{base}/profiles?format=captif&unit=mm&name={name}"))
            .header("content-type", "text/plain")
            .body(bytes.clone())
            .send()
            .await
            .unwrap();
        let v = problem(r, 422).await;
        assert_eq!(v["field"], "name");
        assert!(v["detail"].as_str().unwrap().contains(text), "{v}");
    }
    let mut m: Value =
        serde_json::from_str(include_str!("../../../data/materials/tread-default.json")).unwrap();
    m["name"] = json!("y".repeat(100_000));
    let r = c
        .post(format!("{base}/materials"))
        .json(&m)
        .send()
        .await
        .unwrap();
    let v = problem(r, 422).await;
    assert_eq!(v["field"], "name", "{v}");
    // A long URI: 414 as problem+json.
    let r = c
        .get(format!("{base}/jobs?status={}", "a".repeat(9000)))
        .send()
        .await
        .unwrap();
    problem(r, 414).await;
    // A 500 carries an error id, never the database's text.
    let db = wetgrip_service::store::open(&srv.db).await.unwrap();
    sqlx::query("DROP TABLE probe")
        .execute(db.pool())
        .await
        .unwrap();
    let r = c.get(format!("{base}/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 503);
    sqlx::query("ALTER TABLE materials RENAME TO materials_gone")
        .execute(db.pool())
        .await
        .unwrap();
    let v = problem(
        c.get(format!("{base}/materials")).send().await.unwrap(),
        500,
    )
    .await;
    let detail = v["detail"].as_str().unwrap();
    assert!(detail.contains("error id"), "{detail}");
    assert!(
        !detail.contains("materials") && !detail.to_lowercase().contains("sql"),
        "{detail}"
    );
    db.close().await;
    srv.shutdown().await;
}

// What must hold: each job runs under a time budget and a memory estimate
// checked at submission (422 naming the limit).
async fn a_job_over_its_time_budget_fails_and_memory_is_estimated_at_submission() {
    let srv = start_with("budget", |c| {
        c.workers = 1;
        c.budget_floor = Duration::from_secs(1);
        c.budget_per_work = Duration::ZERO;
        c.limits.max_memory_bytes = 64.0 * 1024.0 * 1024.0;
    })
    .await;
    let c = client();
    let base = &srv.base;
    let v = problem(
        execute(&c, base, json!({"profile": "captif-station-0", "elements": 200_000, "periodic": true, "velocities_m_s": [1.0]})).await,
        422,
    )
    .await;
    let detail = v["detail"].as_str().unwrap();
    assert!(
        detail.contains("MiB of memory") && detail.contains("limit of 64 MiB"),
        "{detail}"
    );
    let long = json!({"inputs": {"profile": "captif-station-0", "elements": 30000, "slide_mm": 50.0, "velocities_m_s": [1.0], "patches": 1}});
    let job = submit(&c, base, &long).await;
    let t = Instant::now();
    let st = wait_for(&c, base, &job, &["failed", "successful"]).await;
    assert_eq!(st["status"], "failed", "{st}");
    assert!(
        st["message"]
            .as_str()
            .unwrap()
            .contains("time budget of 1 s"),
        "{st}"
    );
    eprintln!("a job over its 1 s budget failed after {:?}", t.elapsed());
    assert!(t.elapsed() < Duration::from_secs(10));
    srv.shutdown().await;
}

// Per-tenant quota on storage: 429 with Retry-After, naming the quota.
async fn a_tenant_over_its_storage_quota_gets_429() {
    // The example upload holds about 2 MB (1.3 MB raw, 0.8 MB prepared).
    let srv = start_with("storage", |c| {
        c.workers = 0;
        c.tenant_max_storage_bytes = 3_000_000;
    })
    .await;
    let c = client();
    upload_example(&c, &srv.base).await;
    let r = post_example(&c, &srv.base).await;
    assert!(r.headers().contains_key("retry-after"));
    let v = problem(r, 429).await;
    assert!(v["detail"].as_str().unwrap().contains("storage"), "{v}");
    srv.shutdown().await;
}

on_both_backends!(
    a_stray_distance_is_a_422_and_the_server_lives,
    out_of_range_and_oversized_jobs_are_refused_at_submission,
    a_dismissed_job_never_ends_successful,
    the_sweep_reclaims_an_expired_lease,
    a_client_that_never_finishes_its_headers_is_cut,
    connections_beyond_the_cap_wait_for_a_free_one,
    tenants_see_only_their_own_and_the_builtins,
    beyond_loopback_the_server_refuses_to_start_without_keys,
    cross_site_requests_are_refused_and_pages_carry_security_headers,
    lists_page_names_are_bounded_and_errors_say_no_sql,
    a_job_over_its_time_budget_fails_and_memory_is_estimated_at_submission,
    a_tenant_over_its_storage_quota_gets_429,
);
