//! The worker pool over units of work (MODEL.md 7.1): each worker claims
//! one unit (segment x patch x velocity) at a time, from the live job with
//! the fewest running units, runs it on a blocking thread under a panic
//! guard and a time budget, renews its lease with each progress report and
//! stores its outcome under its claim (the fencing token). The worker that
//! stores a job's last unit assembles the job's result. The lease sweep
//! returns units whose worker stopped renewing to the queue.

use crate::catalog::{self, parse_inputs, CatalogError};
use crate::state::AppState;
use crate::store::{self, ClaimedUnit, Finish, Finished, StoreError, UnitState};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};
use wetgrip_core::{
    assemble, next_round, run_unit, Control, JobError, JobInputs, JobPlan, JobProfile, Material,
    PreparedProfile, Stage, UnitResult, WorkUnit,
};

/// How many jobs' contexts a process keeps (each holds its profile).
const CONTEXTS_KEPT: usize = 4;

/// What the workers of a process know of a job: its profile, material,
/// inputs and plan, parsed once, and its segments' profiles as first needed.
pub struct JobContext {
    profile: JobProfile,
    material: Material,
    inputs: JobInputs,
    plan: JobPlan,
    units: Vec<WorkUnit>,
    segments: Vec<OnceLock<Result<Arc<PreparedProfile>, String>>>,
}

impl JobContext {
    fn segment(&self, s: usize) -> Result<Arc<PreparedProfile>, String> {
        self.segments[s]
            .get_or_init(|| {
                self.plan
                    .segment_profile(&self.profile, s)
                    .map(|p| Arc::new(p.into_owned()))
                    .map_err(|e| e.to_string())
            })
            .clone()
    }

    /// The held units the precision target releases, given the job's unit
    /// states.
    fn release(&self, states: &[UnitState]) -> Vec<i64> {
        let mut finished = vec![None; self.units.len()];
        for s in states {
            let Some(f) = finished.get_mut(s.idx as usize) else {
                continue;
            };
            *f = match s.status.as_str() {
                "done" => Some(s.mu),
                "failed" => Some(None),
                _ => None,
            };
        }
        next_round(&self.plan, &self.units, &finished)
            .into_iter()
            .map(|i| i as i64)
            .collect()
    }
}

async fn context(state: &AppState, job_id: &str) -> Result<Arc<JobContext>, CatalogError> {
    if let Some(c) = state.jobs.lock().expect("jobs map").get(job_id) {
        return Ok(c.clone());
    }
    let job = store::get_job_any(&state.db, job_id).await?;
    let stored = parse_inputs(&job.inputs.0)?;
    let profile = catalog::load_profile(&state.db, &state.cpu, None, &stored.profile).await?;
    let material = catalog::load_material(&state.db, None, &stored.material).await?;
    let plan = JobPlan::new(&profile, &stored.inputs).map_err(|e| CatalogError::Corrupt {
        what: format!("job '{job_id}'"),
        detail: format!("its plan: {e}"),
    })?;
    let units = plan.units();
    let c = Arc::new(JobContext {
        segments: (0..plan.segments.len()).map(|_| OnceLock::new()).collect(),
        profile,
        material,
        inputs: stored.inputs,
        plan,
        units,
    });
    let mut jobs = state.jobs.lock().expect("jobs map");
    if jobs.len() >= CONTEXTS_KEPT {
        let other = jobs.keys().find(|k| *k != job_id).cloned();
        if let Some(k) = other {
            jobs.remove(&k);
        }
    }
    Ok(jobs.entry(job_id.to_string()).or_insert(c).clone())
}

fn forget(state: &AppState, job_id: &str) {
    state.jobs.lock().expect("jobs map").remove(job_id);
}

/// One worker: settle, claim, run, store, until shutdown.
pub async fn worker(state: Arc<AppState>, index: usize) {
    state.workers_alive.fetch_add(1, Ordering::SeqCst);
    tracing::info!(worker = index, "worker started");
    // Whether this worker's core is lent to the units running here (while
    // it has nothing to claim).
    let mut lent = false;
    while !state.shutting_down.load(Ordering::SeqCst) {
        // A job whose units are finished but whose assembly no one holds
        // (its worker stopped, or its lease expired) comes first.
        match store::unsettled_job(&state.db).await {
            Ok(Some(id)) => {
                // Assembling is CPU work too: the core comes back first.
                if lent {
                    take_back_core(&state).await;
                    lent = false;
                }
                settle(&state, &id).await;
                continue;
            }
            Ok(None) => {}
            Err(e) => {
                tracing::error!(error = %e, "looking for unassembled jobs failed");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        }
        match store::claim_unit(&state.db, state.config.lease_s).await {
            Ok(Some(unit)) => {
                if lent {
                    take_back_core(&state).await;
                    lent = false;
                }
                tracing::debug!(job = %unit.job_id, unit = unit.idx, attempt = unit.attempts, claim = unit.claim, "unit running");
                state.events.changed(&unit.job_id);
                run_one(&state, unit).await;
            }
            Ok(None) => {
                if !lent {
                    state.cores.release();
                    lent = true;
                }
                tokio::select! {
                    _ = state.wake.notified() => {}
                    _ = tokio::time::sleep(Duration::from_millis(500)) => {}
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "claiming a unit failed");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
    if lent {
        take_back_core(&state).await;
    }
    state.workers_alive.fetch_sub(1, Ordering::SeqCst);
    tracing::info!(worker = index, "worker stopped");
}

/// Takes back the core this worker lent, waiting for the velocity that
/// borrowed it (if any) to give it back: it does at its next step's start
/// (within about a step's time, 0.6-1.3 ms at the defaults) or at the end
/// of a module.
async fn take_back_core(state: &AppState) {
    let _waiting = state.cores.want_back();
    while !state.cores.withdraw() {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}

/// The lease sweep: every third of a lease, units whose lease expired go
/// back to the queue (or fail after their attempts), expired assemblies
/// become claimable again.
pub async fn sweep(state: Arc<AppState>) {
    let every = Duration::from_secs_f64((state.config.lease_s as f64 / 3.0).max(0.5));
    loop {
        tokio::time::sleep(every).await;
        match store::sweep_units(&state.db, state.config.max_attempts).await {
            Ok(ids) => {
                for id in &ids {
                    tracing::warn!(job = %id, "a lease expired: its unit is queued again");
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

/// Releases what the precision target asks for, or claims and runs the
/// assembly, of a job with nothing queued or running.
async fn settle(state: &Arc<AppState>, id: &str) {
    let ctx = match context(state, id).await {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(job = %id, error = %e, "the job cannot be read");
            if let Err(e) = store::fail_unplanned(&state.db, id, &e.to_string()).await {
                tracing::error!(job = %id, error = %e, "failing the job failed");
            }
            state.events.changed(id);
            return;
        }
    };
    let c = ctx.clone();
    match store::release_or_claim(&state.db, id, move |s| c.release(s), state.config.lease_s).await
    {
        Ok(Finish::Assemble(claim)) => assemble_job(state, id, claim, ctx).await,
        Ok(_) => state.wake.notify_waiters(),
        Err(e) => {
            tracing::error!(job = %id, error = %e, "settling the job failed");
            tokio::time::sleep(Duration::from_secs(1)).await;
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
    Done(Box<UnitResult>),
    Failed(JobError),
    Panicked(String),
}

/// Retries `write` (a store write) `attempts` times with a doubling
/// backoff.
async fn with_retries<T, F, Fut>(
    state: &AppState,
    id: &str,
    what: &str,
    mut write: F,
) -> Result<T, StoreError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, StoreError>>,
{
    let mut wait = state.config.write_backoff;
    let attempts = state.config.write_attempts.max(1);
    let mut k = 1;
    loop {
        match write().await {
            Ok(v) => return Ok(v),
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

/// Fails the job's assembly under its claim, retrying for as long as its
/// lease would last; when even that cannot be written the lease runs out
/// and another worker takes the assembly over.
async fn fail(state: &AppState, id: &str, claim: i64, reason: &str) {
    let lease = Duration::from_secs(state.config.lease_s.max(1) as u64);
    let t = Instant::now();
    let mut wait = state.config.write_backoff;
    loop {
        match store::fail_job(&state.db, id, claim, reason).await {
            Ok(true) => {
                tracing::info!(job = %id, reason, "job failed");
                state.events.changed(id);
                return;
            }
            Ok(false) => {
                tracing::info!(job = %id, "job no longer ours; its failure is not recorded");
                return;
            }
            Err(e) if t.elapsed() + wait >= lease => {
                tracing::error!(job = %id, error = %e, "recording the failure failed; the lease sweep will free the job");
                return;
            }
            Err(e) => {
                tracing::warn!(job = %id, error = %e, "recording the failure failed; retrying in {wait:?}");
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(2));
            }
        }
    }
}

/// Assembles a job whose units are all finished, under the assembly's
/// claim: the stored unit results, in the plan's order, into the result.
async fn assemble_job(state: &Arc<AppState>, id: &str, claim: i64, ctx: Arc<JobContext>) {
    let rows = match store::unit_outcomes(&state.db, id).await {
        Ok(r) => r,
        Err(e) => {
            tracing::error!(job = %id, error = %e, "reading the units failed; the lease sweep will free the assembly");
            return;
        }
    };
    let c = ctx.clone();
    // Thousands of unit documents are parsed off the async runtime.
    let built = tokio::task::spawn_blocking(move || {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let mut outcomes: Vec<Option<Result<UnitResult, JobError>>> = vec![None; c.units.len()];
            for r in rows {
                let Some(slot) = outcomes.get_mut(r.idx as usize) else {
                    continue;
                };
                *slot = Some(match (r.status.as_str(), r.result) {
                    ("done", Some(doc)) => serde_json::from_str(&doc).map_err(|e| {
                        JobError::Unit(format!("its stored result could not be read: {e}"))
                    }),
                    _ => Err(JobError::Unit(
                        r.error.unwrap_or_else(|| "failed without a reason".into()),
                    )),
                });
            }
            assemble(&c.profile, &c.material, &c.inputs, &c.plan, &outcomes)
                .map(|doc| serde_json::to_string(&doc).map_err(|e| e.to_string()))
        }))
    })
    .await;
    forget(state, id);
    let text = match built {
        Ok(Ok(Ok(Ok(text)))) => text,
        Ok(Ok(Ok(Err(e)))) => {
            return fail(
                state,
                id,
                claim,
                &format!("the result could not be written as JSON: {e}"),
            )
            .await
        }
        Ok(Ok(Err(e))) => return fail(state, id, claim, &e.to_string()).await,
        Ok(Err(panic)) => {
            let msg = panic_message(panic.as_ref());
            return fail(state, id, claim, &format!("the assembly panicked: {msg}")).await;
        }
        Err(join) => {
            return fail(state, id, claim, &format!("the assembly failed: {join}")).await;
        }
    };
    match with_retries(state, id, "storing the result", || {
        store::finish_job(&state.db, id, claim, &text)
    })
    .await
    {
        Ok(true) => {
            tracing::info!(job = %id, "job successful");
            state.events.changed(id);
        }
        Ok(false) => {
            tracing::info!(job = %id, "job no longer ours (dismissed or reclaimed); its result is discarded")
        }
        Err(e) => {
            let why = format!(
                "storing the result failed after {} attempts: {e}",
                state.config.write_attempts
            );
            fail(state, id, claim, &why).await;
        }
    }
}

fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Stores a unit's outcome under its claim (retried), then assembles the
/// job if it was the last.
async fn store_outcome(
    state: &Arc<AppState>,
    unit: &ClaimedUnit,
    ctx: &Arc<JobContext>,
    outcome: Finished<'_>,
) {
    let id = &unit.job_id;
    let r = with_retries(state, id, "storing the unit", || {
        let c = ctx.clone();
        store::finish_unit(
            &state.db,
            unit,
            outcome,
            move |s| c.release(s),
            state.config.lease_s,
        )
    })
    .await;
    match r {
        Ok(Finish::Lost) => {
            tracing::info!(job = %id, unit = unit.idx, "unit no longer ours (dismissed or reclaimed); its outcome is discarded")
        }
        Ok(Finish::Stored) => {
            state.events.changed(id);
            // The target may have released held units.
            state.wake.notify_waiters();
        }
        Ok(Finish::Assemble(claim)) => {
            state.events.changed(id);
            assemble_job(state, id, claim, ctx.clone()).await;
        }
        Err(e) => {
            // Its lease runs out and the unit is run again elsewhere.
            tracing::error!(job = %id, unit = unit.idx, error = %e, "storing the unit failed; the lease sweep will queue it again");
        }
    }
}

async fn run_one(state: &Arc<AppState>, unit: ClaimedUnit) {
    let id = unit.job_id.clone();
    let ctx = match context(state, &id).await {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(job = %id, error = %e, "the unit's job cannot be read");
            // Without its job the unit cannot run: its lease runs out and
            // it fails after its attempts, if the store is what failed.
            let why = e.to_string();
            if let Ok(Finish::Assemble(claim)) = store::finish_unit(
                &state.db,
                &unit,
                Finished::Failed(&why),
                |_| Vec::new(),
                state.config.lease_s,
            )
            .await
            {
                let _ = store::fail_job(&state.db, &id, claim, &why).await;
            }
            state.events.changed(&id);
            return;
        }
    };
    let Some(&work_unit) = ctx.units.get(unit.idx as usize) else {
        let why = format!("unit {} is not in the job's plan", unit.idx);
        store_outcome(state, &unit, &ctx, Finished::Failed(&why)).await;
        return;
    };
    let segment = match ctx.segment(work_unit.segment) {
        Ok(p) => p,
        Err(why) => {
            store_outcome(state, &unit, &ctx, Finished::Failed(&why)).await;
            return;
        }
    };
    let cancel = Arc::new(AtomicBool::new(false));
    state
        .running
        .lock()
        .expect("running map")
        .entry(id.clone())
        .or_default()
        .push(cancel.clone());
    let progress = Arc::new(AtomicU64::new(0f64.to_bits()));
    let budget = state.config.budget(ctx.plan.unit_work(
        &ctx.material,
        &ctx.inputs,
        work_unit.velocity,
    ));
    let started = Instant::now();
    let handle = {
        let (cancel, progress, ctx) = (cancel.clone(), progress.clone(), ctx.clone());
        let cores = state.cores.clone();
        tokio::task::spawn_blocking(move || {
            crate::state::background_priority();
            let control = Control {
                cancel: Some(&cancel),
                progress: None,
            };
            let mut on_step = |stage: Stage, k: usize, total: usize| {
                let f = k as f64 / total.max(1) as f64 * 0.5
                    + if stage == Stage::Friction { 0.5 } else { 0.0 };
                progress.store(f.to_bits(), Ordering::Relaxed);
            };
            // The panic guard: a panic in the solver fails this unit, with
            // its message, and nothing else.
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run_unit(
                    &ctx.plan,
                    &segment,
                    &ctx.material,
                    &ctx.inputs,
                    work_unit,
                    &control,
                    &mut on_step,
                    &cores,
                )
            })) {
                Ok(Ok(r)) => Outcome::Done(Box::new(r)),
                Ok(Err(e)) => Outcome::Failed(e),
                Err(panic) => Outcome::Panicked(panic_message(panic.as_ref())),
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
                match store::unit_heartbeat(&state.db, &unit, frac, state.config.lease_s).await {
                    Ok(true) => {
                        renewed = Instant::now();
                        state.events.changed(&id);
                    }
                    // Dismissed, or reclaimed by the sweep: stop now.
                    Ok(false) => stop = stop.or(Some(Stop::Lost)),
                    Err(e) => {
                        tracing::error!(job = %id, unit = unit.idx, error = %e, "the heartbeat failed");
                        // Without a renewal for a whole lease the unit may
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
    {
        let mut running = state.running.lock().expect("running map");
        if let Some(flags) = running.get_mut(&id) {
            flags.retain(|f| !Arc::ptr_eq(f, &cancel));
            if flags.is_empty() {
                running.remove(&id);
            }
        }
    }
    state.add_solver_seconds(started.elapsed().as_secs_f64());
    let outcome = match outcome {
        Ok(o) => o,
        Err(join) => Outcome::Panicked(join.to_string()),
    };
    match outcome {
        Outcome::Done(r) => match serde_json::to_string(&r) {
            Ok(text) => {
                let mu = r.velocity.friction.mu;
                store_outcome(state, &unit, &ctx, Finished::Done(&text, mu)).await
            }
            Err(e) => {
                let why = format!("the unit's result could not be written as JSON: {e}");
                store_outcome(state, &unit, &ctx, Finished::Failed(&why)).await
            }
        },
        Outcome::Failed(e) if e.is_cancelled() => match stop {
            Some(Stop::Budget) => {
                let why = format!(
                    "stopped after its time budget of {:.0} s (the server's limit for its work)",
                    budget.as_secs_f64(),
                );
                store_outcome(state, &unit, &ctx, Finished::Failed(&why)).await
            }
            Some(Stop::Shutdown) => {
                let r = with_retries(state, &id, "returning the unit to the queue", || {
                    store::requeue_unit(
                        &state.db,
                        &unit,
                        state.config.max_attempts,
                        "the server shut down",
                    )
                })
                .await;
                match r {
                    Ok(_) => {
                        tracing::info!(job = %id, unit = unit.idx, "unit returned to the queue at shutdown");
                        state.events.changed(&id);
                    }
                    Err(e) => {
                        tracing::error!(job = %id, error = %e, "returning the unit failed; it is queued again at the next start")
                    }
                }
            }
            Some(Stop::Lost) | None => {
                tracing::info!(job = %id, unit = unit.idx, "unit stopped: dismissed or no longer ours");
                forget(state, &id);
                state.events.changed(&id);
            }
        },
        Outcome::Failed(e) => {
            store_outcome(state, &unit, &ctx, Finished::Failed(&e.to_string())).await
        }
        Outcome::Panicked(msg) => {
            tracing::error!(job = %id, unit = unit.idx, panic = %msg, "the solver panicked");
            let why = format!("the solver panicked: {msg}");
            store_outcome(state, &unit, &ctx, Finished::Failed(&why)).await
        }
    }
}
