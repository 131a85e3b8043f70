//! The worker pool: claims queued jobs atomically, runs the solver on
//! blocking threads, reports progress at most once a second with a lease
//! heartbeat, and stores results and failures.

use super::error::AppError;
use super::store;
use super::AppState;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use wetgrip_core::{read_profile, Format, ReadOptions, Unit};
use wetgrip_core::{run_job, JobInputs, JobProfile};
use wetgrip_core::{Control, Progress};
use wetgrip_core::{Material, MaterialDoc};

/// Seconds a claimed job's lease lasts without a heartbeat.
pub const LEASE_S: i64 = 30;

/// The execution inputs as stored: the profile and material ids and the rest.
pub struct StoredInputs {
    /// Profile id.
    pub profile: String,
    /// Material id.
    pub material: String,
    /// Model inputs.
    pub inputs: JobInputs,
}

/// Splits the stored inputs document into ids and model inputs.
pub fn parse_inputs(v: &serde_json::Value) -> Result<StoredInputs, String> {
    let mut map = v.as_object().cloned().ok_or("inputs must be an object")?;
    let profile = map
        .remove("profile")
        .and_then(|p| p.as_str().map(str::to_string))
        .ok_or("inputs.profile: a profile id is required")?;
    let material = match map.remove("material") {
        None | Some(serde_json::Value::Null) => super::BUILTIN_MATERIAL.to_string(),
        Some(serde_json::Value::String(s)) => s,
        Some(_) => return Err("inputs.material: must be a material id".into()),
    };
    let de = serde_json::Value::Object(map);
    let inputs: JobInputs = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        format!("inputs.{path}: {}", e.into_inner())
    })?;
    Ok(StoredInputs {
        profile,
        material,
        inputs,
    })
}

/// Loads a stored profile as a job profile (its crop applied). A missing
/// profile is `NotFound`; a stored one that no longer reads is internal.
pub async fn load_profile(state: &AppState, id: &str) -> Result<JobProfile, AppError> {
    let row = store::get_profile(&state.db, id).await?;
    let raw = store::get_profile_raw(&state.db, id).await?;
    let opts = ReadOptions {
        format: Format::parse(&row.format),
        unit: row.unit.as_deref().and_then(Unit::parse),
        spacing_m: row.spacing_mm.map(|s| s / 1e3),
        channel: None,
    };
    let internal =
        |e: &dyn std::fmt::Display| AppError::Internal(format!("stored profile '{id}': {e}"));
    let p = read_profile(&raw, &opts).map_err(|e| internal(&e))?;
    JobProfile::new(
        &row.name,
        &p,
        row.crop_start_mm.map(|v| v / 1e3),
        row.crop_end_mm.map(|v| v / 1e3),
    )
    .map_err(|e| internal(&e))
}

/// Loads a stored material.
pub async fn load_material(state: &AppState, id: &str) -> Result<Material, AppError> {
    let row = store::get_material(&state.db, id).await?;
    let internal =
        |e: &dyn std::fmt::Display| AppError::Internal(format!("stored material '{id}': {e}"));
    let doc: MaterialDoc = serde_json::from_value(row.document).map_err(|e| internal(&e))?;
    Material::from_doc(doc).map_err(|e| internal(&e))
}

/// One worker: claim, run, store, until shutdown.
pub async fn worker(state: Arc<AppState>, index: usize) {
    state.workers_alive.fetch_add(1, Ordering::SeqCst);
    tracing::info!(worker = index, "worker started");
    while !state.shutting_down.load(Ordering::SeqCst) {
        match store::claim_job(&state.db, LEASE_S).await {
            Ok(Some(job)) => {
                tracing::info!(job = %job.id, attempt = job.attempts, "job running");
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

async fn run_one(state: &Arc<AppState>, job: store::JobRow) {
    let id = job.id.clone();
    let prepared = async {
        let stored = parse_inputs(&job.inputs)?;
        let profile = load_profile(state, &stored.profile)
            .await
            .map_err(|e| e.to_string())?;
        let material = load_material(state, &stored.material)
            .await
            .map_err(|e| e.to_string())?;
        Ok::<_, String>((profile, material, stored.inputs))
    }
    .await;
    let (profile, material, inputs) = match prepared {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!(job = %id, error = %e, "job failed before running");
            let _ = store::end_job(&state.db, &id, "failed", &e).await;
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
                let _ = store::heartbeat(&state.db, &id, pct, &msg, LEASE_S).await;
                // A dismissal from another process reaches us through the database.
                if let Ok(true) = cancel_requested(state, &id).await {
                    cancel.store(true, Ordering::SeqCst);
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
            match store::finish_job(&state.db, &id, &text).await {
                Ok(()) => tracing::info!(job = %id, seconds = elapsed, "job successful"),
                Err(e) => tracing::error!(job = %id, error = %e, "storing the result failed"),
            }
        }
        Ok(Err(e)) if e.is_cancelled() => {
            if cancel_requested(state, &id).await.unwrap_or(false) {
                let _ =
                    store::end_job(&state.db, &id, "dismissed", "dismissed while running").await;
                tracing::info!(job = %id, "job dismissed");
            } else {
                // Stopped by shutdown: back to the queue for the next start.
                let _ = store::requeue_job(
                    &state.db,
                    &id,
                    state.config.max_attempts,
                    "the server shut down",
                )
                .await;
                tracing::info!(job = %id, "job returned to the queue at shutdown");
            }
        }
        Ok(Err(e)) => {
            let _ = store::end_job(&state.db, &id, "failed", &e.to_string()).await;
            tracing::info!(job = %id, error = %e, "job failed");
        }
        Err(join) => {
            let _ = store::end_job(
                &state.db,
                &id,
                "failed",
                &format!("the solver panicked: {join}"),
            )
            .await;
            tracing::error!(job = %id, "solver panicked");
        }
    }
}

async fn cancel_requested(state: &AppState, id: &str) -> Result<bool, sqlx::Error> {
    let v: Option<i64> = sqlx::query_scalar("SELECT cancel_requested FROM jobs WHERE id = ?")
        .bind(id)
        .fetch_optional(&state.db)
        .await?;
    Ok(v.unwrap_or(1) != 0)
}
