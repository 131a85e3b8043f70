//! The HTTP service around the core: OGC API - Processes jobs over the chain
//! solver, profile and material uploads, SQLite storage and a worker pool.
//!
//! - [`routes`]: the HTTP API;
//! - [`queue`]: the worker pool;
//! - [`store`]: the SQLite store;
//! - [`plots`]: server-rendered SVG plots;
//! - [`error`]: problem+json errors.

pub mod error;

pub mod queue;
pub mod routes;
pub mod store;

use sha2::{Digest, Sha256};
use sqlx::SqlitePool;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::Notify;
use wetgrip_core::material_sha256;
use wetgrip_core::Material;
use wetgrip_core::{analyze, example, read_profile, ReadOptions, TextureSettings};

/// The id of the built-in material, always present.
pub const BUILTIN_MATERIAL: &str = "tread-default";
/// The id of the example profile preloaded at start.
pub const EXAMPLE_PROFILE: &str = "captif-station-0";
/// The one process this service offers.
pub const PROCESS_ID: &str = "wet-grip";

/// How the service runs.
#[derive(Debug, Clone)]
pub struct Config {
    /// Address to listen on.
    pub bind: SocketAddr,
    /// SQLite database file.
    pub database: String,
    /// Worker pool size (0 queues jobs without running them: for tests and maintenance).
    pub workers: usize,
    /// Solver threads per job.
    pub solver_threads: usize,
    /// Most queued jobs before 503.
    pub max_queue: i64,
    /// Largest request body, bytes.
    pub body_limit: usize,
    /// Attempts before a job that keeps being interrupted fails.
    pub max_attempts: i64,
    /// How long running jobs may finish at shutdown before they are returned to the queue.
    pub grace: Duration,
}

/// What the handlers and workers share.
pub struct AppState {
    /// The store.
    pub db: SqlitePool,
    /// The configuration.
    pub config: Config,
    /// Wakes idle workers when a job is queued.
    pub wake: Notify,
    /// Cancellation flags of running jobs, by id.
    pub running: Mutex<HashMap<String, Arc<AtomicBool>>>,
    /// Set when the server is stopping: workers claim nothing more.
    pub shutting_down: AtomicBool,
    /// Workers alive.
    pub workers_alive: AtomicUsize,
    solver_ms: std::sync::atomic::AtomicU64,
}

impl AppState {
    /// Adds solver wall time to the metrics.
    pub fn add_solver_seconds(&self, s: f64) {
        self.solver_ms
            .fetch_add((s * 1e3) as u64, Ordering::Relaxed);
    }

    /// Solver wall time so far, s.
    pub fn solver_seconds(&self) -> f64 {
        self.solver_ms.load(Ordering::Relaxed) as f64 / 1e3
    }
}

/// The service's start-up and run errors.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The database could not be opened or migrated.
    #[error("database {path}: {source}")]
    Database {
        /// The file.
        path: String,
        /// Why.
        source: sqlx::Error,
    },
    /// The address could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// Serving failed.
    #[error("server: {0}")]
    Serve(std::io::Error),
    /// The built-in data could not be stored.
    #[error("preloading the built-in data: {0}")]
    Preload(String),
}

/// Stores the built-in material and the example profile if absent.
async fn preload(db: &SqlitePool) -> Result<(), ServiceError> {
    let m = Material::builtin();
    store::insert_material(
        db,
        &store::MaterialRow {
            id: BUILTIN_MATERIAL.into(),
            name: m.name().into(),
            document: serde_json::to_value(m.doc())
                .map_err(|e| ServiceError::Preload(e.to_string()))?,
            sha256: material_sha256(&m),
            builtin: true,
            created: store::now(),
        },
    )
    .await
    .map_err(|e| ServiceError::Preload(e.to_string()))?;
    if store::get_profile(db, EXAMPLE_PROFILE).await.is_err() {
        let raw = example::BYTES;
        let p = read_profile(raw, &ReadOptions::default())
            .map_err(|e| ServiceError::Preload(e.to_string()))?;
        let s = TextureSettings {
            crop_start_m: Some(example::CROP_M.0),
            crop_end_m: Some(example::CROP_M.1),
            mpd: wetgrip_core::MpdSettings {
                spike_alpha: example::SPIKE_ALPHA,
                ..Default::default()
            },
            ..Default::default()
        };
        let metrics = analyze(&p, &s)
            .map_err(|e| ServiceError::Preload(e.to_string()))?
            .report(&s);
        let row = store::ProfileRow {
            id: EXAMPLE_PROFILE.into(),
            name: "CAPTIF station 0 (example)".into(),
            format: "captif".into(),
            unit: Some("mm".into()),
            spacing_mm: None,
            crop_start_mm: Some(example::CROP_M.0 * 1e3),
            crop_end_mm: Some(example::CROP_M.1 * 1e3),
            sha256: Sha256::digest(raw)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect(),
            metrics: serde_json::to_value(metrics).unwrap_or_default(),
            created: store::now(),
        };
        store::insert_profile(db, &row, raw)
            .await
            .map_err(|e| ServiceError::Preload(e.to_string()))?;
    }
    Ok(())
}

/// A bound, ready server: its address and the future that runs it.
pub struct Server {
    /// The address it listens on (useful with port 0).
    pub addr: SocketAddr,
    state: Arc<AppState>,
    listener: tokio::net::TcpListener,
}

impl Server {
    /// Opens the database (migrations, recovery of interrupted jobs, built-in
    /// data) and binds the address.
    pub async fn bind(config: Config) -> Result<Server, ServiceError> {
        let db = store::open(&config.database)
            .await
            .map_err(|source| ServiceError::Database {
                path: config.database.clone(),
                source,
            })?;
        let recovered = store::recover_running(&db, config.max_attempts)
            .await
            .map_err(|e| ServiceError::Preload(e.to_string()))?;
        if recovered > 0 {
            tracing::warn!(
                jobs = recovered,
                "jobs left running by an earlier process were queued again"
            );
        }
        preload(&db).await?;
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .map_err(|source| ServiceError::Bind {
                addr: config.bind,
                source,
            })?;
        let addr = listener.local_addr().map_err(ServiceError::Serve)?;
        let state = Arc::new(AppState {
            db,
            config,
            wake: Notify::new(),
            running: Mutex::new(HashMap::new()),
            shutting_down: AtomicBool::new(false),
            workers_alive: AtomicUsize::new(0),
            solver_ms: Default::default(),
        });
        Ok(Server {
            addr,
            state,
            listener,
        })
    }

    /// Serves until `shutdown` resolves, then stops claiming jobs, lets
    /// running ones finish within the grace period (or returns them to the
    /// queue) and closes.
    pub async fn run(
        self,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServiceError> {
        let state = self.state.clone();
        let workers: Vec<_> = (0..state.config.workers)
            .map(|i| tokio::spawn(queue::worker(state.clone(), i)))
            .collect();
        let app = routes::router(state.clone());
        let stop = state.clone();
        tracing::info!(addr = %self.addr, database = %state.config.database, workers = state.config.workers, "wetgrip serving");
        let served = axum::serve(self.listener, app)
            .with_graceful_shutdown(async move {
                shutdown.await;
                tracing::info!("shutting down: no new jobs are claimed");
                stop.shutting_down.store(true, Ordering::SeqCst);
                stop.wake.notify_waiters();
            })
            .await
            .map_err(ServiceError::Serve);
        for w in workers {
            let _ = w.await;
        }
        state.db.close().await;
        served
    }
}

/// Resolves on SIGTERM or ctrl-c.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
