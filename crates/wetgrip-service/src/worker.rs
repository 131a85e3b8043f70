//! The worker pool: claims queued jobs atomically, runs the solver on
//! blocking threads, reports progress at most once a second with a lease
//! heartbeat, and stores results and failures. Every change it writes is
//! published to the job's followers.

use crate::catalog::{self, parse_inputs, CatalogError};
use crate::state::AppState;
use crate::store::{self, JobRow, JobStatus, StoreError};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use wetgrip_core::{run_job, Control, Progress};

/// Seconds a claimed job's lease lasts without a heartbeat.
pub const LEASE_S: i64 = 30;

/// One worker: claim, run, store, until shutdown.
pub async fn worker(state: Arc<AppState>, index: usize) {
    state.workers_alive.fetch_add(1, Ordering::SeqCst);
    tracing::info!(worker = index, "worker started");
    while !state.shutting_down.load(Ordering::SeqCst) {
        match store::claim_job(&state.db, LEASE_S).await {
            Ok(Some(job)) => {
                tracing::info!(job = %job.id, attempt = job.attempts, "job running");
                state.events.changed(&job.id);
                run_one(&state, job).await;
            }
            Ok(None) => {
                tokio::select! {
                    _ = state.wake.notified() => {}
                    _ = tokio::time::sleep(Duration::from_millis(500)) => {}
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "claiming a job failed");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
    state.workers_alive.fetch_sub(1, Ordering::SeqCst);
    tracing::info!(worker = index, "worker stopped");
}

/// Publishes a store write of job `id` to its followers, or logs why it failed.
fn written(state: &AppState, id: &str, what: &str, r: Result<(), StoreError>) {
    match r {
        Ok(()) => state.events.changed(id),
        Err(e) => tracing::error!(job = %id, error = %e, "{what} failed"),
    }
}

async fn run_one(state: &Arc<AppState>, job: JobRow) {
    let id = job.id.clone();
    let prepared = async {
        let stored = parse_inputs(&job.inputs.0)?;
        let profile = catalog::load_profile(&state.db, &stored.profile).await?;
        let material = catalog::load_material(&state.db, &stored.material).await?;
        Ok::<_, CatalogError>((profile, material, stored.inputs))
    }
    .await;
    let (profile, material, inputs) = match prepared {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!(job = %id, error = %e, "job failed before running");
            let r = store::end_job(&state.db, &id, JobStatus::Failed, &e.to_string()).await;
            written(state, &id, "recording the failure", r);
            return;
        }
    };
    let cancel = Arc::new(AtomicBool::new(false));
    state
        .running
        .lock()
        .expect("running map")
        .insert(id.clone(), cancel.clone());
    let progress = Arc::new(AtomicU64::new(0f64.to_bits()));
    let stage = Arc::new(std::sync::Mutex::new(String::from("penetration")));
    let threads = state.config.solver_threads;
    let started = Instant::now();
    let handle = {
        let (cancel, progress, stage) = (cancel.clone(), progress.clone(), stage.clone());
        tokio::task::spawn_blocking(move || {
            let report = |p: Progress| {
                progress.store(p.fraction.to_bits(), Ordering::Relaxed);
                if let Ok(mut s) = stage.try_lock() {
                    *s = format!("{} at {} m/s", p.stage, p.velocity_m_s);
                }
            };
            let control = Control {
                cancel: Some(&cancel),
                progress: Some(&report),
            };
            run_job(&profile, &material, &inputs, threads, &control)
        })
    };
    tokio::pin!(handle);
    let mut shutdown_deadline: Option<Instant> = None;
    let outcome = loop {
        tokio::select! {
            r = &mut handle => break r,
            _ = tokio::time::sleep(Duration::from_secs(1)) => {
                let frac = f64::from_bits(progress.load(Ordering::Relaxed));
                let msg = stage.lock().map(|s| s.clone()).unwrap_or_default();
                let pct = ((frac * 100.0).floor() as i64).clamp(0, 99);
                let r = store::heartbeat(&state.db, &id, pct, &msg, LEASE_S).await;
                written(state, &id, "the heartbeat", r);
                // A dismissal from another process reaches us through the database.
                match store::cancel_requested(&state.db, &id).await {
                    Ok(true) => cancel.store(true, Ordering::SeqCst),
                    Ok(false) => {}
                    Err(e) => tracing::error!(job = %id, error = %e, "reading the dismissal flag failed"),
                }
                if state.shutting_down.load(Ordering::SeqCst) {
                    let deadline = *shutdown_deadline.get_or_insert_with(|| Instant::now() + state.config.grace);
                    if Instant::now() >= deadline {
                        cancel.store(true, Ordering::SeqCst);
                    }
                }
            }
        }
    };
    state.running.lock().expect("running map").remove(&id);
    let elapsed = started.elapsed().as_secs_f64();
    state.add_solver_seconds(elapsed);
    match outcome {
        Ok(Ok(doc)) => {
            let text = serde_json::to_string(&doc).unwrap_or_default();
            let r = store::finish_job(&state.db, &id, &text).await;
            if r.is_ok() {
                tracing::info!(job = %id, seconds = elapsed, "job successful");
            }
            written(state, &id, "storing the result", r);
        }
        Ok(Err(e)) if e.is_cancelled() => {
            if store::cancel_requested(&state.db, &id)
                .await
                .unwrap_or(false)
            {
                let r = store::end_job(
                    &state.db,
                    &id,
                    JobStatus::Dismissed,
                    "dismissed while running",
                )
                .await;
                tracing::info!(job = %id, "job dismissed");
                written(state, &id, "recording the dismissal", r);
            } else {
                // Stopped by shutdown: back to the queue for the next start.
                let r = store::requeue_job(
                    &state.db,
                    &id,
                    state.config.max_attempts,
                    "the server shut down",
                )
                .await;
                tracing::info!(job = %id, "job returned to the queue at shutdown");
                written(state, &id, "returning the job to the queue", r);
            }
        }
        Ok(Err(e)) => {
            let r = store::end_job(&state.db, &id, JobStatus::Failed, &e.to_string()).await;
            tracing::info!(job = %id, error = %e, "job failed");
            written(state, &id, "recording the failure", r);
        }
        Err(join) => {
            let r = store::end_job(
                &state.db,
                &id,
                JobStatus::Failed,
                &format!("the solver panicked: {join}"),
            )
            .await;
            tracing::error!(job = %id, "solver panicked");
            written(state, &id, "recording the panic", r);
        }
    }
}
