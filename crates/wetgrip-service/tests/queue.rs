//! The queue under contention, on both backends: two workers, each with
//! its own connection pool (as two processes would have), race for 1,000
//! tiny units of one job through the store's claim, heartbeat and finish.
//! No unit may be claimed twice, none may be left behind, the assembly is
//! claimed once, and a write under a stale fencing token is refused.

mod support;

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use support::*;
use wetgrip_service::store::{self, ClaimedUnit, Finish, Finished, JobRow, NewUnit};
use wetgrip_service::{catalog, PROCESS_ID};

const UNITS: i64 = 1000;

/// A queued job `id` of the example profile and the built-in material.
fn job_row(id: &str) -> JobRow {
    let t = store::now();
    JobRow {
        id: id.into(),
        process_id: PROCESS_ID.into(),
        status: store::JobStatus::Accepted,
        message: None,
        progress: 0,
        inputs: store::Json(serde_json::json!({})),
        profile_id: Some(catalog::EXAMPLE_PROFILE.into()),
        material_id: catalog::BUILTIN_MATERIAL.into(),
        created: t.clone(),
        started: None,
        finished: None,
        updated: t,
        attempts: 0,
        claim: 0,
        work: 1.0,
        tenant: "local".into(),
    }
}

async fn two_workers_race_for_a_thousand_units() {
    let mut dir = TempDir::new("race");
    let url = database(&mut dir);
    let setup = store::open(&url).await.unwrap();
    catalog::preload(&setup).await.unwrap();
    let job = job_row("race");
    let units: Vec<NewUnit> = (0..UNITS)
        .map(|idx| NewUnit {
            idx,
            segment: 0,
            patch: idx / 2,
            velocity: idx % 2,
            held: false,
        })
        .collect();
    store::insert_job(&setup, &job, &units, 10, 1e9)
        .await
        .unwrap();

    // Every claim either worker got, and every assembly claim.
    let claims: Arc<Mutex<Vec<(usize, ClaimedUnit)>>> = Arc::default();
    let assemblies: Arc<Mutex<Vec<i64>>> = Arc::default();
    let mut workers = Vec::new();
    for w in 0..2 {
        let db = store::open(&url).await.unwrap();
        let (claims, assemblies) = (claims.clone(), assemblies.clone());
        workers.push(tokio::spawn(async move {
            let mut mine = 0;
            while let Some(u) = store::claim_unit(&db, 30).await.unwrap() {
                assert!(store::unit_heartbeat(&db, &u, 0.5, 30).await.unwrap());
                let doc = format!("{{\"idx\":{}}}", u.idx);
                match store::finish_unit(&db, &u, Finished::Done(&doc, 0.5), |_| Vec::new(), 30)
                    .await
                    .unwrap()
                {
                    Finish::Lost => panic!("worker {w} lost unit {} it held", u.idx),
                    Finish::Stored => {}
                    Finish::Assemble(claim) => assemblies.lock().unwrap().push(claim),
                }
                claims.lock().unwrap().push((w, u));
                mine += 1;
            }
            db.close().await;
            mine
        }));
    }
    let mut per_worker = Vec::new();
    for w in workers {
        per_worker.push(w.await.unwrap());
    }
    let claims = claims.lock().unwrap().clone();
    let mut by_unit: BTreeMap<i64, Vec<i64>> = BTreeMap::new();
    for (_, u) in &claims {
        by_unit.entry(u.idx).or_default().push(u.claim);
    }
    assert_eq!(claims.len() as i64, UNITS, "claims: {per_worker:?}");
    assert_eq!(by_unit.len() as i64, UNITS, "every unit claimed");
    assert!(
        by_unit.values().all(|c| c == &vec![1]),
        "each unit claimed once, under fencing token 1"
    );
    assert!(
        per_worker.iter().all(|&n| n > 0),
        "both workers got units: {per_worker:?}"
    );
    assert_eq!(
        assemblies.lock().unwrap().len(),
        1,
        "the assembly is claimed once"
    );
    let outcomes = store::unit_outcomes(&setup, "race").await.unwrap();
    assert_eq!(outcomes.len() as i64, UNITS, "none left behind");
    assert!(outcomes.iter().all(|o| o.status == "done"
        && o.result.as_deref() == Some(format!("{{\"idx\":{}}}", o.idx).as_str())));

    // Fencing: a worker whose claim is stale writes nothing. Unit 0 is
    // claimed again (its lease expired, say) under token 2; the holder of
    // token 1 can neither renew nor finish it.
    sqlx::query("UPDATE units SET status = 'queued' WHERE job_id = 'race' AND idx = 0")
        .execute(setup.pool())
        .await
        .unwrap();
    sqlx::query("UPDATE jobs SET lease_until = NULL WHERE id = 'race'")
        .execute(setup.pool())
        .await
        .unwrap();
    let stale = claims.iter().find(|(_, u)| u.idx == 0).unwrap().1.clone();
    let fresh = store::claim_unit(&setup, 30).await.unwrap().unwrap();
    assert_eq!((fresh.idx, fresh.claim), (0, 2));
    assert!(!store::unit_heartbeat(&setup, &stale, 0.9, 30)
        .await
        .unwrap());
    let late = store::finish_unit(
        &setup,
        &stale,
        Finished::Done("{\"late\":true}", 9.0),
        |_| Vec::new(),
        30,
    )
    .await
    .unwrap();
    assert_eq!(late, Finish::Lost, "a stale token writes nothing");
    assert!(store::unit_heartbeat(&setup, &fresh, 0.9, 30)
        .await
        .unwrap());
    println!(
        "{:?}: 1,000 units, worker shares {per_worker:?}, each claimed once",
        backend()
    );
    setup.close().await;
}

/// A NULL float and then a value in the same statement on one connection:
/// sqlx 0.8's Any driver types a NULL f64 as float4, which a cached
/// PostgreSQL statement would keep for the value after it.
async fn nulls_then_values_store_on_one_connection() {
    let mut dir = TempDir::new("nulls");
    let url = database(&mut dir);
    // One connection: every statement runs on the connection that ran it
    // before (with a pool, the alternation can hide a cached type).
    let db = store::open_with(&url, store::BUSY_TIMEOUT, 1)
        .await
        .unwrap();
    catalog::preload(&db).await.unwrap();
    let job = job_row("nulls");
    let units: Vec<NewUnit> = (0..40)
        .map(|idx| NewUnit {
            idx,
            segment: 0,
            patch: idx,
            velocity: 0,
            held: false,
        })
        .collect();
    store::insert_job(&db, &job, &units, 10, 1e9).await.unwrap();
    for i in 0..40 {
        let u = store::claim_unit(&db, 30).await.unwrap().unwrap();
        // Failed (mu NULL), then done (mu a value), and so on: each of the
        // pool's connections sees both.
        let outcome = if i % 2 == 0 {
            Finished::Failed("no figures")
        } else {
            Finished::Done("{}", 0.25 * i as f64)
        };
        let f = store::finish_unit(&db, &u, outcome, |_| Vec::new(), 30)
            .await
            .unwrap_or_else(|e| panic!("unit {i}: {e}"));
        assert_ne!(f, Finish::Lost);
    }
    let mus: Vec<Option<f64>> =
        sqlx::query_scalar("SELECT mu FROM units WHERE job_id = 'nulls' ORDER BY idx")
            .fetch_all(db.pool())
            .await
            .unwrap();
    let want: Vec<Option<f64>> = (0..40)
        .map(|i| (i % 2 == 1).then_some(0.25 * i as f64))
        .collect();
    assert_eq!(mus, want);
    db.close().await;
}

on_both_backends!(
    two_workers_race_for_a_thousand_units,
    nulls_then_values_store_on_one_connection,
);
