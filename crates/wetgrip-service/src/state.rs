//! What the handlers and workers share.

use crate::events::JobEvents;
use sqlx::SqlitePool;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::Notify;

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
    /// Job changes, for the streams that follow them.
    pub events: JobEvents,
    /// Cancellation flags of running jobs, by id.
    pub running: Mutex<HashMap<String, Arc<AtomicBool>>>,
    /// Set when the server is stopping: workers claim nothing more.
    pub shutting_down: AtomicBool,
    /// Workers alive.
    pub workers_alive: AtomicUsize,
    solver_ms: AtomicU64,
}

impl AppState {
    /// The state of a server on `db`.
    pub fn new(db: SqlitePool, config: Config) -> AppState {
        AppState {
            db,
            config,
            wake: Notify::new(),
            events: JobEvents::default(),
            running: Mutex::new(HashMap::new()),
            shutting_down: AtomicBool::new(false),
            workers_alive: AtomicUsize::new(0),
            solver_ms: AtomicU64::new(0),
        }
    }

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
