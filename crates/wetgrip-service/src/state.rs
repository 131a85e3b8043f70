//! What the handlers and workers share, and how the service is configured.

use crate::events::JobEvents;
use crate::store::Db;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Notify, Semaphore};
use wetgrip_core::JobLimits;

/// The one process this service offers.
pub const PROCESS_ID: &str = "wet-grip";

/// The tenant of every request when the server runs open (loopback, no
/// API key configured), and the owner of rows stored before tenants.
pub const OPEN_TENANT: &str = "local";

/// How the service runs. [`Config::new`] gives every default; each field
/// is a `wetgrip serve` flag and a `WETGRIP_*` variable.
#[derive(Debug, Clone)]
pub struct Config {
    /// Address to listen on.
    pub bind: SocketAddr,
    /// The database: a SQLite file (a path or `sqlite://PATH`) or a
    /// PostgreSQL URL (`postgres://...`), shared by any number of nodes.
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
    /// The limits on one job (elements, velocities, work, memory).
    pub limits: JobLimits,
    /// Most queued and running work per tenant, ERE x arm x steps.
    pub tenant_max_work: f64,
    /// Most stored profile bytes per tenant.
    pub tenant_max_storage_bytes: i64,
    /// Seconds a claimed job's lease lasts without a heartbeat; the sweep
    /// returns a job whose lease expired to the queue.
    pub lease_s: i64,
    /// Attempts at storing a result (or a failure) before giving up.
    pub write_attempts: u32,
    /// Wait before the second attempt; doubled for each one after.
    pub write_backoff: Duration,
    /// How long a statement waits for another writer's lock.
    pub busy_timeout: Duration,
    /// Most database connections this node holds.
    pub db_connections: u32,
    /// A job's time budget: this much per unit of estimated work
    /// (ERE x arm x step), plus [`Config::budget_floor`], at most
    /// [`Config::budget_max`].
    pub budget_per_work: Duration,
    /// The budget every job gets beyond its work's share.
    pub budget_floor: Duration,
    /// The longest any job may run.
    pub budget_max: Duration,
    /// How long a client may take to send a request's headers.
    pub header_timeout: Duration,
    /// How long a request (its body and its answer's headers) may take.
    pub request_timeout: Duration,
    /// Most open connections; more wait in the kernel's backlog.
    pub max_connections: usize,
    /// Threads for CPU-heavy request work (parsing, spectra, plots, CSV).
    pub request_threads: usize,
    /// Host names (with or without port) requests may address besides the
    /// bind address (and, on loopback, `localhost`).
    pub allowed_hosts: Vec<String>,
}

impl Config {
    /// The defaults, on `bind` with the database file `database`.
    pub fn new(bind: SocketAddr, database: impl Into<String>) -> Config {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Config {
            bind,
            database: database.into(),
            workers: cores,
            solver_threads: 1,
            max_queue: 1000,
            body_limit: 64 * 1024 * 1024,
            max_attempts: 3,
            grace: Duration::from_secs(10),
            limits: JobLimits::default(),
            tenant_max_work: 2e13,
            tenant_max_storage_bytes: 2 * 1024 * 1024 * 1024,
            lease_s: 30,
            write_attempts: 5,
            write_backoff: Duration::from_millis(500),
            busy_timeout: crate::store::BUSY_TIMEOUT,
            db_connections: crate::store::CONNECTIONS,
            // About 20x the solver's measured 1 ns per unit: a run this
            // slow is stuck, not busy.
            budget_per_work: Duration::from_nanos(20),
            budget_floor: Duration::from_secs(120),
            budget_max: Duration::from_secs(24 * 3600),
            header_timeout: Duration::from_secs(10),
            request_timeout: Duration::from_secs(120),
            max_connections: 1024,
            request_threads: cores,
            allowed_hosts: Vec::new(),
        }
    }

    /// The time budget of a job of `work` units.
    pub fn budget(&self, work: f64) -> Duration {
        let share = self.budget_per_work.as_secs_f64() * work.max(0.0);
        Duration::from_secs_f64(
            (self.budget_floor.as_secs_f64() + share).min(self.budget_max.as_secs_f64()),
        )
    }
}

/// Who may call the API.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// No key configured, bound to loopback: every request is
    /// [`OPEN_TENANT`].
    Open,
    /// Every API request needs a key; the key names its tenant.
    Keys,
}

/// What the handlers and workers share.
pub struct AppState {
    /// The store.
    pub db: Db,
    /// The configuration.
    pub config: Config,
    /// Who may call.
    pub access: Access,
    /// Wakes idle workers when a job is queued.
    pub wake: Notify,
    /// Job changes, for the streams that follow them.
    pub events: JobEvents,
    /// Cancellation flags of the units running here, by job id.
    pub running: Mutex<HashMap<String, Vec<Arc<AtomicBool>>>>,
    /// What the workers know of the jobs whose units they run (parsed
    /// once per job, not per unit), by job id.
    pub jobs: Mutex<HashMap<String, Arc<crate::worker::JobContext>>>,
    /// Set when the server is stopping: workers claim nothing more.
    pub shutting_down: AtomicBool,
    /// Workers alive.
    pub workers_alive: AtomicUsize,
    /// The bounded pool for CPU-heavy request work.
    pub cpu: CpuPool,
    /// The database file as opened (device, inode), for `/readyz`.
    pub db_identity: Option<(u64, u64)>,
    /// Whether keys existed when last asked, and when (a server that
    /// started open turns to keys once one exists).
    pub keys_seen: Mutex<Option<(std::time::Instant, bool)>>,
    /// The Host values requests may carry.
    pub hosts: std::collections::HashSet<String>,
    /// Cores that idle workers lend to the units running here: a running
    /// unit borrows one, step after step, to update its links on a helper
    /// thread, so
    /// the last unit of a job does not run on one core while the others
    /// wait (the numbers do not depend on it).
    pub cores: Arc<wetgrip_core::Cores>,
    solver_ms: AtomicU64,
}

impl AppState {
    /// The state of a server on `db`.
    pub fn new(db: Db, config: Config, access: Access) -> AppState {
        AppState {
            db,
            access,
            wake: Notify::new(),
            events: JobEvents::default(),
            running: Mutex::new(HashMap::new()),
            jobs: Mutex::new(HashMap::new()),
            shutting_down: AtomicBool::new(false),
            workers_alive: AtomicUsize::new(0),
            cpu: CpuPool::new(config.request_threads),
            db_identity: database_identity(&config.database),
            keys_seen: Mutex::new(None),
            hosts: crate::http::guard::allowed_hosts(config.bind, &config.allowed_hosts),
            config,
            cores: Arc::new(wetgrip_core::Cores::new(0)),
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

/// CPU-heavy request work (parsing, decoding, spectra, plots, large CSV):
/// on tokio's blocking threads, at most `Config::request_threads` at once,
/// so that no request stalls the async runtime and no burst of them takes
/// every core from the solver.
pub struct CpuPool(Semaphore);

impl CpuPool {
    /// A pool of `n` permits.
    pub fn new(n: usize) -> CpuPool {
        CpuPool(Semaphore::new(n.max(1)))
    }

    /// Runs `f` when a permit is free, at [`background_priority`].
    pub async fn run<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, tokio::task::JoinError> {
        let _permit = self
            .0
            .acquire()
            .await
            .expect("the semaphore is never closed");
        tokio::task::spawn_blocking(move || {
            background_priority();
            f()
        })
        .await
    }
}

/// Lowers the calling thread's scheduling priority (nice 10) for CPU work
/// beside the server (the solver, the request pool), so that the async
/// runtime's threads win a busy machine's cores at once: /healthz had a p99
/// of 88 ms under uploads and solving without it. Linux's nice is per
/// thread; elsewhere this does nothing.
pub fn background_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority touches no memory; `who = 0` is the calling thread.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, 10);
    }
}

/// The (device, inode) of the SQLite file `database` names now; `None` for
/// PostgreSQL (or where the platform has no such identity).
pub fn database_identity(database: &str) -> Option<(u64, u64)> {
    crate::store::Location::parse(database)
        .sqlite_path()
        .and_then(file_identity)
}

/// The (device, inode) of a file, where the platform has them.
fn file_identity(path: &str) -> Option<(u64, u64)> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        None
    }
}
