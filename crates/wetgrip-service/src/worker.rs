//! The worker pool: claims queued jobs, runs the solver on blocking threads
//! under a panic guard and a time budget, renews its lease with each
//! progress report, and stores results and failures, every write
//! conditional on its claim (the fencing token). The lease sweep returns
//! jobs whose worker stopped renewing to the queue.

use crate::catalog::{self, parse_inputs, CatalogError};
use crate::state::AppState;
use crate::store::{self, JobRow, StoreError};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use wetgrip_core::{run_job, Control, Progress, ResultDocument};

/// One worker: claim, run, store, until shutdown.
pub async fn worker(state: Arc<AppState>, index: usize) {
    state.workers_alive.fetch_add(1, Ordering::SeqCst);
    tracing::info!(worker = index, "worker started");
    while !state.shutting_down.load(Ordering::SeqCst) {
        match store::claim_job(&state.db, state.config.lease_s).await {
            Ok(Some(job)) => {
                tracing::info!(job = %job.id, attempt = job.attempts, claim = job.claim, "job running");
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

/// The lease sweep: every third of a lease, jobs whose lease expired go
/// back to the queue (or fail after their attempts).
pub async fn sweep(state: Arc<AppState>) {
    let every = Duration::from_secs_f64((state.config.lease_s as f64 / 3.0).max(0.5));
    loop {
        tokio::time::sleep(every).await;
        match store::sweep_expired(&state.db, state.config.max_attempts).await {
            Ok(ids) => {
                for id in &ids {
                    tracing::warn!(job = %id, "lease expired: the job is queued again");
                    state.events.changed(id);
                }
                if !ids.is_empty() {
                    state.wake.notify_waiters();
                }
            }
            Err(e) => tracing::error!(error = %e, "the lease sweep failed"),
        }
    }
}

/// Why a run was stopped before its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stop {
    /// Not ours any more: dismissed, or the lease was reclaimed.
    Lost,
    /// The server is shutting down.
    Shutdown,
    /// The time budget ran out.
    Budget,
}

/// What the blocking run returned.
enum Outcome {
    Done(Box<ResultDocument>),
    Failed(wetgrip_core::JobError),
    Panicked(String),
}

/// Retries `write` (a store write of the job) `attempts` times with a
/// doubling backoff; `Ok(false)` means the job is not ours any more.
async fn with_retries<F, Fut>(
    state: &AppState,
    id: &str,
    what: &str,
    mut write: F,
) -> Result<bool, StoreError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<bool, StoreError>>,
{
    let mut wait = state.config.write_backoff;
    let attempts = state.config.write_attempts.max(1);
    let mut k = 1;
    loop {
        match write().await {
            Ok(ours) => return Ok(ours),
            Err(e) if k >= attempts => return Err(e),
            Err(e) => {
                tracing::warn!(job = %id, attempt = k, error = %e, "{what} failed; retrying in {wait:?}");
                tokio::time::sleep(wait).await;
                wait *= 2;
                k += 1;
            }
        }
    }
}

/// Fails the job under its claim, retrying (the doubling backoff capped
/// at 2 s) for as long as its lease would last; when even that cannot be
/// written the lease runs out and the sweep takes the job back.
async fn fail(state: &AppState, job: &JobRow, reason: &str) {
    let lease = Duration::from_secs(state.config.lease_s.max(1) as u64);
    let t = Instant::now();
    let mut wait = state.config.write_backoff;
    loop {
        match store::fail_job(&state.db, &job.id, job.claim, reason).await {
            Ok(true) => {
                tracing::info!(job = %job.id, reason, "job failed");
                state.events.changed(&job.id);
                return;
            }
            Ok(false) => {
                tracing::info!(job = %job.id, "job no longer ours; its failure is not recorded");
                return;
            }
            Err(e) if t.elapsed() + wait >= lease => {
                tracing::error!(job = %job.id, error = %e, "recording the failure failed; the lease sweep will take the job back");
                return;
            }
            Err(e) => {
                tracing::warn!(job = %job.id, error = %e, "recording the failure failed; retrying in {wait:?}");
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(2));
            }
        }
    }
}

async fn run_one(state: &Arc<AppState>, job: JobRow) {
    let id = job.id.clone();
    let prepared = async {
        let stored = parse_inputs(&job.inputs.0)?;
        let profile = catalog::load_profile(&state.db, &state.cpu, None, &stored.profile).await?;
        let material = catalog::load_material(&state.db, None, &stored.material).await?;
        Ok::<_, CatalogError>((profile, material, stored.inputs))
    }
    .await;
    let (profile, material, inputs) = match prepared {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!(job = %id, error = %e, "job failed before running");
            fail(state, &job, &e.to_string()).await;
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
    let budget = state.config.budget(job.work);
    let started = Instant::now();
    let handle = {
        let (cancel, progress, stage) = (cancel.clone(), progress.clone(), stage.clone());
        tokio::task::spawn_blocking(move || {
            crate::state::background_priority();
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
            // The panic guard: a panic in the solver fails this job, with
            // its message, and nothing else.
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run_job(&profile, &material, &inputs, threads, &control)
            })) {
                Ok(Ok(doc)) => Outcome::Done(Box::new(doc)),
                Ok(Err(e)) => Outcome::Failed(e),
                Err(panic) => Outcome::Panicked(
                    panic
                        .downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "a panic without a message".into()),
                ),
            }
        })
    };
    tokio::pin!(handle);
    let mut shutdown_deadline: Option<Instant> = None;
    let mut stop: Option<Stop> = None;
    let mut renewed = Instant::now();
    let lease = Duration::from_secs(state.config.lease_s.max(1) as u64);
    let outcome = loop {
        tokio::select! {
            r = &mut handle => break r,
            _ = tokio::time::sleep(Duration::from_secs(1)) => {
                let frac = f64::from_bits(progress.load(Ordering::Relaxed));
                let msg = stage.lock().map(|s| s.clone()).unwrap_or_default();
                let pct = ((frac * 100.0).floor() as i64).clamp(0, 99);
                match store::heartbeat(&state.db, &id, job.claim, pct, &msg, state.config.lease_s).await {
                    Ok(true) => {
                        renewed = Instant::now();
                        state.events.changed(&id);
                    }
                    // Dismissed, or reclaimed by the sweep: stop now.
                    Ok(false) => stop = stop.or(Some(Stop::Lost)),
                    Err(e) => {
                        tracing::error!(job = %id, error = %e, "the heartbeat failed");
                        // Without a renewal for a whole lease the job may
                        // already run elsewhere: stop; fencing discards
                        // whatever this run would write.
                        if renewed.elapsed() >= lease {
                            stop = stop.or(Some(Stop::Lost));
                        }
                    }
                }
                if started.elapsed() >= budget {
                    stop = stop.or(Some(Stop::Budget));
                }
                if state.shutting_down.load(Ordering::SeqCst) {
                    let deadline = *shutdown_deadline.get_or_insert_with(|| Instant::now() + state.config.grace);
                    if Instant::now() >= deadline {
                        stop = stop.or(Some(Stop::Shutdown));
                    }
                }
                if stop.is_some() {
                    cancel.store(true, Ordering::SeqCst);
                }
            }
        }
    };
    state.running.lock().expect("running map").remove(&id);
    let elapsed = started.elapsed().as_secs_f64();
    state.add_solver_seconds(elapsed);
    let outcome = match outcome {
        Ok(o) => o,
        Err(join) => Outcome::Panicked(join.to_string()),
    };
    match outcome {
        Outcome::Done(doc) => {
            let text = match serde_json::to_string(&doc) {
                Ok(t) => t,
                Err(e) => {
                    return fail(
                        state,
                        &job,
                        &format!("the result could not be written as JSON: {e}"),
                    )
                    .await
                }
            };
            let r = with_retries(state, &id, "storing the result", || {
                store::finish_job(&state.db, &id, job.claim, &text)
            })
            .await;
            match r {
                Ok(true) => {
                    tracing::info!(job = %id, seconds = elapsed, "job successful");
                    state.events.changed(&id);
                }
                Ok(false) => {
                    tracing::info!(job = %id, "job no longer ours (dismissed or reclaimed); its result is discarded")
                }
                Err(e) => {
                    let why = format!(
                        "storing the result failed after {} attempts: {e}",
                        state.config.write_attempts
                    );
                    fail(state, &job, &why).await;
                }
            }
        }
        Outcome::Failed(e) if e.is_cancelled() => match stop {
            Some(Stop::Budget) => {
                let why = format!(
                    "stopped after its time budget of {:.0} s (the server's limit for {:.3e} ERE x arm x steps)",
                    budget.as_secs_f64(),
                    job.work
                );
                fail(state, &job, &why).await;
            }
            Some(Stop::Shutdown) => {
                let r = with_retries(state, &id, "returning the job to the queue", || {
                    store::requeue_job(
                        &state.db,
                        &id,
                        job.claim,
                        state.config.max_attempts,
                        "the server shut down",
                    )
                })
                .await;
                match r {
                    Ok(_) => {
                        tracing::info!(job = %id, "job returned to the queue at shutdown");
                        state.events.changed(&id);
                    }
                    Err(e) => {
                        tracing::error!(job = %id, error = %e, "returning the job failed; it is queued again at the next start")
                    }
                }
            }
            Some(Stop::Lost) | None => {
                tracing::info!(job = %id, "job stopped: dismissed or no longer ours");
                state.events.changed(&id);
            }
        },
        Outcome::Failed(e) => fail(state, &job, &e.to_string()).await,
        Outcome::Panicked(msg) => {
            tracing::error!(job = %id, panic = %msg, "the solver panicked");
            fail(state, &job, &format!("the solver panicked: {msg}")).await;
        }
    }
}
