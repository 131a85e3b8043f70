//! The HTTP service, started in this process on a random port with a
//! temporary SQLite file, driven over HTTP.

mod support;

use serde_json::{json, Value};
use std::time::{Duration, Instant};
use support::*;

async fn bad_input_gets_problem_details() {
    // No workers: jobs stay queued, so "in use" and "queue full" can be seen.
    let srv = start_with("bad", |c| {
        c.workers = 0;
        c.max_queue = 1;
    })
    .await;
    let c = client();
    let base = &srv.base;
    let check = |r: reqwest::Response, status: u16| async move {
        assert_eq!(r.status().as_u16(), status);
        assert_eq!(r.headers()["content-type"], "application/problem+json");
        let v: Value = r.json().await.unwrap();
        assert_problem(&v, status);
        v
    };
    // 400: malformed JSON.
    let r = c
        .post(format!("{base}/processes/wet-grip/execution"))
        .header("content-type", "application/json")
        .body("{nope")
        .send()
        .await
        .unwrap();
    check(r, 400).await;
    // 404: unknown job, route.
    check(
        c.get(format!("{base}/jobs/none")).send().await.unwrap(),
        404,
    )
    .await;
    check(
        c.get(format!("{base}/no/such/route")).send().await.unwrap(),
        404,
    )
    .await;
    // 415: an image as a profile.
    let r = c
        .post(format!("{base}/profiles"))
        .header("content-type", "image/png")
        .body(vec![0u8; 10])
        .send()
        .await
        .unwrap();
    check(r, 415).await;
    // 422 with the field: a negative velocity, an unknown input, a bad cell.
    let r = c
        .post(format!("{base}/processes/wet-grip/execution"))
        .json(&json!({"inputs": {"profile": "captif-station-0", "velocities_m_s": [1.0, -2.0]}}))
        .send()
        .await
        .unwrap();
    let v = check(r, 422).await;
    assert_eq!(v["field"], "inputs.velocities_m_s[1]", "{v}");
    let r = c
        .post(format!("{base}/processes/wet-grip/execution"))
        .json(&json!({"inputs": {"profile": "captif-station-0", "spacing_nm": 3}}))
        .send()
        .await
        .unwrap();
    let v = check(r, 422).await;
    assert!(v["detail"].as_str().unwrap().contains("spacing_nm"), "{v}");
    let r = c
        .post(format!("{base}/profiles?spacing_mm=0.5"))
        .header("content-type", "text/csv")
        .body("1\n2\nx\n")
        .send()
        .await
        .unwrap();
    let v = check(r, 422).await;
    assert!(v["detail"].as_str().unwrap().contains("line 3"), "{v}");
    // 409: the profile is used by a queued job; 503 once the queue is full.
    let own = upload_example(&c, base).await;
    submit(&c, base, &small_job(&own)).await;
    check(
        c.delete(format!("{base}/profiles/{own}"))
            .send()
            .await
            .unwrap(),
        409,
    )
    .await;
    // 403: a built-in is deletable by none (it answered 204).
    check(
        c.delete(format!("{base}/profiles/captif-station-0"))
            .send()
            .await
            .unwrap(),
        403,
    )
    .await;
    let r = c
        .post(format!("{base}/processes/wet-grip/execution"))
        .json(&small_job("captif-station-0"))
        .send()
        .await
        .unwrap();
    assert!(r.headers().contains_key("retry-after"));
    check(r, 503).await;
    // 413: 100 MB upload, and the server stays up.
    let big = vec![b'1'; 100 * 1024 * 1024];
    let r = c
        .post(format!("{base}/profiles?spacing_mm=0.5"))
        .header("content-type", "text/csv")
        .body(big)
        .send()
        .await;
    match r {
        Ok(r) => {
            check(r, 413).await;
        }
        // The server may close the connection before the client finished sending.
        Err(e) => assert!(
            e.is_request() || e.is_body() || e.is_connect() || e.to_string().contains("connection"),
            "{e}"
        ),
    }
    let h = c.get(format!("{base}/healthz")).send().await.unwrap();
    assert_eq!(h.status(), 200);
    srv.shutdown().await;
}

async fn dismissing_a_running_job_stops_it_and_the_worker_moves_on() {
    let srv = start_with("cancel", |c| c.workers = 1).await;
    let c = client();
    let base = &srv.base;
    // A long job: the paper's N at a long slide.
    let long = json!({"inputs": {"profile": "captif-station-0", "elements": 30000, "slide_mm": 50.0, "velocities_m_s": [1.0]}});
    let job = submit(&c, base, &long).await;
    let next = submit(&c, base, &small_job("captif-station-0")).await;
    wait_for(&c, base, &job, &["running"]).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let t = Instant::now();
    let r = c.delete(format!("{base}/jobs/{job}")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let st = wait_for(&c, base, &job, &["dismissed"]).await;
    let took = t.elapsed();
    eprintln!("dismissed a running job in {took:?}");
    assert!(took < Duration::from_secs(2), "{took:?}");
    assert_eq!(st["status"], "dismissed");
    let st = wait_for(&c, base, &next, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful");
    srv.shutdown().await;
}

async fn twenty_jobs_on_two_workers_all_finish_and_polls_stay_fast() {
    let srv = start_with("many", |c| c.workers = 2).await;
    let c = client();
    let base = srv.base.clone();
    // Jobs of about half a second each, so the workers stay busy for seconds.
    let medium = json!({"inputs": {"profile": "captif-station-0", "elements": 2000, "spacing_um": 10.0, "slide_mm": 2.0, "velocities_m_s": [3.0], "profile_offset_mm": 100.0}});
    let mut jobs = Vec::new();
    for _ in 0..20 {
        jobs.push(submit(&c, &base, &medium).await);
    }
    let mut worst = Duration::ZERO;
    let mut polls = 0;
    let t = Instant::now();
    loop {
        let mut done = 0;
        for j in &jobs {
            let p = Instant::now();
            let s: Value = get_json(&c, &format!("{base}/jobs/{j}")).await;
            worst = worst.max(p.elapsed());
            polls += 1;
            if s["status"] == "successful" {
                done += 1;
            } else {
                assert!(s["status"] != "failed", "{s}");
            }
        }
        if done == jobs.len() {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(300));
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    eprintln!(
        "20 jobs done in {:?}; slowest of {polls} status polls {worst:?}",
        t.elapsed()
    );
    assert!(worst < Duration::from_millis(100), "{worst:?}");
    // The operator's metrics count them from the store, on either engine.
    let m = get_text(&c, &format!("{}/metrics", srv.base)).await;
    let metric = |name: &str| -> f64 {
        m.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
            .unwrap_or_else(|| panic!("{name} in {m}"))
    };
    let finished: f64 = ["successful", "failed", "dismissed"]
        .iter()
        .map(|st| metric(&format!("wetgrip_jobs{{status=\"{st}\"}}")))
        .sum();
    assert_eq!(finished, jobs.len() as f64, "{m}");
    assert_eq!(metric("wetgrip_queue_depth"), 0.0, "{m}");
    assert!(metric("wetgrip_solver_seconds_total") > 0.0, "{m}");
    assert_eq!(metric("wetgrip_workers_alive"), 2.0, "{m}");
    srv.shutdown().await;
}

async fn events_stream_plots_and_dashboard() {
    let srv = start_with("events", |c| c.workers = 1).await;
    let c = client();
    let base = &srv.base;
    let job = submit(&c, base, &small_job("captif-station-0")).await;
    // The event stream: statusInfo events until a terminal status, then the end.
    let mut resp = c
        .get(format!("{base}/jobs/{job}/events"))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    assert!(resp.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/event-stream"));
    let mut text = String::new();
    while let Some(chunk) = tokio::time::timeout(Duration::from_secs(60), resp.chunk())
        .await
        .unwrap()
        .unwrap()
    {
        text.push_str(&String::from_utf8_lossy(&chunk));
    }
    let events: Vec<Value> = text
        .lines()
        .filter_map(|l| l.strip_prefix("data: "))
        .map(|d| serde_json::from_str(d).unwrap())
        .collect();
    assert!(!events.is_empty(), "{text}");
    assert_eq!(events.last().unwrap()["status"], "successful", "{text}");
    let ids: Vec<&str> = text
        .lines()
        .filter_map(|l| l.strip_prefix("id: "))
        .collect();
    assert_eq!(ids.len(), events.len());
    // Resuming from the last id sends nothing new and ends.
    let resp = c
        .get(format!("{base}/jobs/{job}/events"))
        .header("last-event-id", *ids.last().unwrap())
        .send()
        .await
        .unwrap();
    let rest = resp.text().await.unwrap();
    assert!(!rest.contains("data: "), "{rest}");

    // Plots, CSV and the dashboard.
    for plot in [
        "convergence.svg",
        "friction.svg",
        "penetration.svg",
        "shape.svg?velocity=10",
    ] {
        let r = c
            .get(format!("{base}/jobs/{job}/plots/{plot}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{plot}");
        assert_eq!(r.headers()["content-type"], "image/svg+xml");
        assert!(r.text().await.unwrap().contains("<svg"));
    }
    for url in [
        "/profiles/captif-station-0/plots/profile.svg",
        "/profiles/captif-station-0/plots/psd.svg",
        "/materials/tread-default/plots/master-curve.svg?temperature_c=0",
    ] {
        let r = c.get(format!("{base}{url}")).send().await.unwrap();
        assert_eq!(r.status(), 200, "{url}");
        assert_eq!(r.headers()["content-type"], "image/svg+xml");
    }
    let csv = get_text(&c, &format!("{base}/jobs/{job}/results.csv")).await;
    assert_eq!(csv.lines().count(), 3);
    let html = c
        .get(format!("{base}/"))
        .header("accept", "text/html")
        .send()
        .await
        .unwrap();
    assert!(html.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/html"));
    assert!(html.text().await.unwrap().contains("dashboard.js"));
    let json_landing = c
        .get(format!("{base}/"))
        .header("accept", "application/json")
        .send()
        .await
        .unwrap();
    assert_eq!(json_landing.headers()["content-type"], "application/json");
    srv.shutdown().await;
}

/// Issue 14: a small survey job over HTTP. The built-in profile (1.808 m
/// after its crop) as a survey line of 0.6 m segments, 3 patches each (the
/// last piece, 8 mm, is longer than a patch's 3.5 mm road, so MODEL.md 7.1
/// keeps it as a short fourth segment): every unit spreads
/// over both workers, and each segment's statistics and interval are
/// those of the patch values the result returns (Student's t from the
/// printed table, t(0.975, 2) = 4.303).
async fn a_survey_job_reports_segments_whose_intervals_match_their_patches() {
    let srv = start_with("survey", |c| c.workers = 2).await;
    let c = client();
    let base = &srv.base;
    // The example as an upload of this tenant's, so that it may carry an
    // alignment: 100 m to 102 m of chainage due east along 47 N.
    let profile = upload_example(&c, base).await;
    let r = c
        .put(format!("{base}/profiles/captif-station-0/alignment"))
        .header("content-type", "text/csv")
        .body("0,8,47\n1000,9,47\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403, "a built-in is not changed");
    let r = c
        .put(format!("{base}/profiles/{profile}/alignment"))
        .header("content-type", "text/csv")
        .body("chainage_m,longitude,latitude\n100,8.0,47\n100,8.1,47\n")
        .send()
        .await
        .unwrap();
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["field"], "body", "{v}");
    assert!(
        v["detail"]
            .as_str()
            .unwrap()
            .contains("line 3: chainage must increase"),
        "{v}"
    );
    let r = c
        .put(format!("{base}/profiles/{profile}/alignment"))
        .header("content-type", "text/csv")
        .body("chainage_m,longitude,latitude\n99,8.0,47\n103,8.004,47\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{:?}", r.text().await);
    let body = json!({"inputs": {"profile": profile, "elements": 300, "spacing_um": 10.0,
        "slide_mm": 0.5, "velocities_m_s": [1.0], "segment_m": 0.6, "patches": 3,
        "start_chainage_m": 100.0, "mu_threshold": 0.5}});
    let job = submit(&c, base, &body).await;
    let st = wait_for(&c, base, &job, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    let doc: Value = get_json(&c, &format!("{base}/jobs/{job}/results")).await;
    assert_eq!(doc["schema_version"], 3);
    assert_eq!(doc["settings"]["segment_m"], 0.6, "the settings echo it");
    let segments = doc["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 4, "1.808 m in 0.6 m segments");
    let mut all = Vec::new();
    for (k, g) in segments.iter().enumerate() {
        let start = g["start_chainage_m"].as_f64().unwrap();
        let end = g["end_chainage_m"].as_f64().unwrap();
        if k < 3 {
            assert!((end - start - 0.6).abs() < 1e-9, "{g}");
        } else {
            // The rest of the line, longer than a patch's 3.5 mm road.
            let rest = end - start;
            assert!(rest > 0.0035 && rest < 0.0081, "the short last piece: {g}");
        }
        assert!(start >= 100.0, "chainage from the start chainage: {start}");
        if k > 0 {
            let prev = segments[k - 1]["end_chainage_m"].as_f64().unwrap();
            assert!((start - prev).abs() < 1e-9, "contiguous");
        }
        let s = &g["results"][0]["sampling"];
        let mu: Vec<f64> = s["patches"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["mu"].as_f64().unwrap())
            .collect();
        assert_eq!(mu.len(), 3, "{s}");
        let n = mu.len() as f64;
        let mean = mu.iter().sum::<f64>() / n;
        let sd = (mu.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let half = 4.303 * sd / n.sqrt();
        let st = &s["mu"];
        assert!((st["mean"].as_f64().unwrap() - mean).abs() < 1e-12 * mean.abs().max(1.0));
        assert!((st["std"].as_f64().unwrap() - sd).abs() < 1e-9 * sd.max(1e-12));
        let ci = st["ci95"].as_array().unwrap();
        let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
        // The printed t has 4 digits: 1e-4 relative on the half-width.
        assert!(
            ((hi - lo) / 2.0 - half).abs() <= 1e-4 * half,
            "{st} vs {half}"
        );
        assert!((((hi + lo) / 2.0) - mean).abs() < 1e-12);
        // The flag of 7.1: below the threshold, and certainly so when the
        // interval's top is too.
        assert_eq!(s["flagged"], json!(mean < 0.5));
        assert_eq!(s["flagged_certain"], json!(hi < 0.5));
        if k < 3 {
            assert!(g["mpd_mm"].as_f64().is_some(), "{g}");
        }
        all.extend(mu);
    }
    // The job's figures pool the segments' patches.
    let pooled = all.iter().sum::<f64>() / all.len() as f64;
    let top = doc["results"][0]["friction"]["mu"].as_f64().unwrap();
    assert!((top - pooled).abs() < 1e-12, "{top} vs {pooled}");
    assert_eq!(doc["sampling"]["units_used"], 12);
    // The CSVs: a row per segment and velocity, a row per patch.
    let csv = get_text(&c, &format!("{base}/jobs/{job}/results.csv")).await;
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 5, "{csv}");
    assert!(
        rows[0].starts_with("segment,start_chainage_m,end_chainage_m,mpd_mm,velocity_m_s,patches")
    );
    let patches = get_text(&c, &format!("{base}/jobs/{job}/patches.csv")).await;
    assert_eq!(patches.lines().count(), 13, "{patches}");
    // GeoJSON: a LineString per segment, its ends where the alignment puts
    // the segment's chainages (1e-3 degrees of longitude per metre).
    let r = c
        .get(format!("{base}/jobs/{job}/results.geojson"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["content-type"], "application/geo+json");
    let geo: Value = r.json().await.unwrap();
    let features = geo["features"].as_array().unwrap();
    assert_eq!(features.len(), segments.len());
    for (f, g) in features.iter().zip(segments) {
        let line = f["geometry"]["coordinates"].as_array().unwrap();
        let lon = |p: &Value| p[0].as_f64().unwrap();
        let start = g["start_chainage_m"].as_f64().unwrap();
        let end = g["end_chainage_m"].as_f64().unwrap();
        assert!(
            (lon(&line[0]) - (8.0 + 1e-3 * (start - 99.0))).abs() < 1e-9,
            "{f}"
        );
        assert!((lon(&line[line.len() - 1]) - (8.0 + 1e-3 * (end - 99.0))).abs() < 1e-9);
        assert_eq!(
            f["properties"]["results"][0]["mu"],
            g["results"][0]["sampling"]["mu"]
        );
    }
    srv.shutdown().await;
}

/// Issue 14: a 1 km survey line sampled every 0.5 mm (two million points,
/// built here from a seed rather than shipped) uploads under the default
/// body limit, is stored, and a survey job over it (10 segments of 100 m,
/// one tiny patch each) runs to the end. The profile's metadata counts every
/// sample; the storage quota counts its bytes.
async fn a_kilometre_line_of_two_million_points_uploads_and_runs_by_segment() {
    let srv = start_with("kilometre", |c| c.workers = 2).await;
    let c = client();
    let base = &srv.base;
    let n = 2_000_001;
    let h = wetgrip_core::SelfAffine {
        n,
        dx_m: 0.5e-3,
        hurst: 0.8,
        rolloff_wavelength_m: 5e-3,
        rms_m: 0.4e-3,
        seed: 14,
    }
    .generate();
    let mut csv = String::with_capacity(n * 10);
    for v in &h {
        use std::fmt::Write as _;
        let _ = writeln!(csv, "{:.4}", v * 1e3);
    }
    let bytes = csv.len();
    assert!(bytes > 10_000_000, "{bytes} bytes");
    let r = c
        .post(format!(
            "{base}/profiles?spacing_mm=0.5&unit=mm&name=kilometre"
        ))
        .header("content-type", "text/csv")
        .body(csv)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let p: Value = r.json().await.unwrap();
    let id = p["id"].as_str().unwrap().to_string();
    assert_eq!(p["metrics"]["samples"], n, "{}", p["metrics"]);
    // A 10 mm contact: Persson needs 2 pi / (N dx) below the sampling's pi / 0.5 mm.
    let body = json!({"inputs": {"profile": id, "elements": 1000, "spacing_um": 10.0, "slide_mm": 0.2,
        "windows": 2, "velocities_m_s": [1.0], "segment_m": 100.0, "patches": 1, "thermal": false}});
    let job = submit(&c, base, &body).await;
    let st = wait_for(&c, base, &job, &["successful", "failed"]).await;
    assert_eq!(st["status"], "successful", "{st}");
    let doc: Value = get_json(&c, &format!("{base}/jobs/{job}/results")).await;
    let segments = doc["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 10, "1 km in 100 m segments");
    for g in segments {
        assert!(g["error"].is_null(), "{g}");
        assert!(g["mpd_mm"].as_f64().unwrap() > 0.0, "{g}");
    }
    eprintln!("a 1 km line of {n} points ({bytes} bytes of CSV) uploaded and run in 10 segments");
    srv.shutdown().await;
}

on_both_backends!(
    bad_input_gets_problem_details,
    dismissing_a_running_job_stops_it_and_the_worker_moves_on,
    twenty_jobs_on_two_workers_all_finish_and_polls_stay_fast,
    events_stream_plots_and_dashboard,
    a_survey_job_reports_segments_whose_intervals_match_their_patches,
    a_kilometre_line_of_two_million_points_uploads_and_runs_by_segment,
);
