//! Binding, serving and stopping: the server's life. The accept loop is
//! hyper's own (not `axum::serve`) because it must bound what a client can
//! hold: a header-read timeout, a cap on open connections, accept errors
//! (EMFILE) survived.

use crate::catalog::{self, CatalogError};
use crate::state::{Access, AppState, Config};
use crate::{http, store, worker};
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::service::TowerToHyperService;
use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::Semaphore;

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
    /// Another process owns the database.
    #[error("database {path} is in use by another wetgrip process (its lock {lock} is held); stop that one first, or give this one another --database")]
    Locked {
        /// The database file.
        path: String,
        /// The lock file.
        lock: String,
    },
    /// The lock file could not be opened.
    #[error("cannot open the lock file {lock}: {source}")]
    Lock {
        /// The lock file.
        lock: String,
        /// Why.
        source: std::io::Error,
    },
    /// Bound beyond loopback without a key.
    #[error("refusing to listen on {addr} without API keys: anyone who can reach it could read, run and delete everything. Create a key first (`wetgrip keys create --tenant NAME --database {database}`) or bind to 127.0.0.1")]
    NeedsKeys {
        /// The address.
        addr: SocketAddr,
        /// The database.
        database: String,
    },
    /// Bound to every interface without a host name to answer to.
    #[error("listening on {0} needs the host names clients will use (--allowed-host NAME, repeatable): requests are checked against them")]
    NeedsHosts(SocketAddr),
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
    /// The built-in data could not be stored, or older rows not prepared.
    #[error("preparing the store: {0}")]
    Catalog(#[from] CatalogError),
}

/// A bound, ready server: its address and the future that runs it.
pub struct Server {
    /// The address it listens on (useful with port 0).
    pub addr: SocketAddr,
    state: Arc<AppState>,
    listener: tokio::net::TcpListener,
    // Held for the process's life: a SQLite database's one owner.
    _lock: Option<std::fs::File>,
}

/// Takes the database's lock file (`<database>.lock`), exclusively and
/// without waiting: one server process owns a SQLite database.
fn lock_database(database: &str) -> Result<std::fs::File, ServiceError> {
    let lock = format!("{database}.lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock)
        .map_err(|source| ServiceError::Lock {
            lock: lock.clone(),
            source,
        })?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(ServiceError::Locked {
            path: database.to_string(),
            lock,
        }),
        Err(std::fs::TryLockError::Error(source)) => Err(ServiceError::Lock { lock, source }),
    }
}

/// Takes a SQLite file's lock (its one owner; PostgreSQL is shared by
/// design) and opens the store, migrations run.
async fn open_store(
    config: &Config,
) -> Result<(store::Location, Option<std::fs::File>, store::Db), ServiceError> {
    let location = store::Location::parse(&config.database);
    let lock = match location.sqlite_path() {
        Some(path) => Some(lock_database(path)?),
        None => None,
    };
    let db = store::open_with(&config.database, config.busy_timeout, config.db_connections)
        .await
        .map_err(|source| ServiceError::Database {
            path: location.redacted(),
            source,
        })?;
    Ok((location, lock, db))
}

impl Server {
    /// Takes the database's lock, opens it (migrations), binds the address,
    /// and only then returns interrupted jobs to the queue and stores the
    /// built-in data: a second start that cannot lock or bind changes
    /// nothing.
    pub async fn bind(config: Config) -> Result<Server, ServiceError> {
        if config.bind.ip().is_unspecified() && config.allowed_hosts.is_empty() {
            return Err(ServiceError::NeedsHosts(config.bind));
        }
        let (location, lock, db) = open_store(&config).await?;
        let keys = store::active_keys(&db).await.map_err(CatalogError::from)?;
        let access = if keys > 0 {
            Access::Keys
        } else if config.bind.ip().is_loopback() {
            tracing::warn!(
                "no API key is configured: the server runs open on loopback, every request acts as tenant '{}'",
                crate::state::OPEN_TENANT
            );
            Access::Open
        } else {
            return Err(ServiceError::NeedsKeys {
                addr: config.bind,
                database: location.redacted(),
            });
        };
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .map_err(|source| ServiceError::Bind {
                addr: config.bind,
                source,
            })?;
        let addr = listener.local_addr().map_err(ServiceError::Serve)?;
        recover(&db, config.max_attempts).await?;
        catalog::preload(&db).await?;
        let backfilled = catalog::backfill(&db).await?;
        if backfilled > 0 {
            tracing::info!(
                profiles = backfilled,
                "profiles stored before samples were kept are prepared"
            );
        }
        let planned = catalog::plan_unplanned_jobs(&db).await?;
        if planned > 0 {
            tracing::info!(
                jobs = planned,
                "jobs queued before units of work existed are planned"
            );
        }
        let config = Config {
            bind: addr,
            ..config
        };
        let state = Arc::new(AppState::new(db, config, access));
        Ok(Server {
            addr,
            state,
            listener,
            _lock: lock,
        })
    }

    /// Who may call this server.
    pub fn access(&self) -> Access {
        self.state.access
    }

    /// Serves until `shutdown` resolves, then stops claiming jobs, lets
    /// running ones finish within the grace period (or returns them to the
    /// queue) and closes.
    pub async fn run(
        self,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServiceError> {
        let state = self.state.clone();
        let pool = WorkerPool::start(&state);
        let app = http::router(state.clone());
        let database = store::Location::parse(&state.config.database).redacted();
        tracing::info!(addr = %self.addr, %database, workers = state.config.workers, access = ?state.access, "wetgrip serving");
        let graceful = hyper_util::server::graceful::GracefulShutdown::new();
        let connections = Arc::new(Semaphore::new(state.config.max_connections.max(1)));
        let mut builder = auto::Builder::new(TokioExecutor::new());
        builder
            .http1()
            .timer(TokioTimer::new())
            .header_read_timeout(state.config.header_timeout)
            .keep_alive(true);
        builder.http2().timer(TokioTimer::new());
        let mut shutdown = std::pin::pin!(shutdown);
        loop {
            // At the cap, stop accepting: new clients wait in the backlog
            // instead of taking file descriptors the server needs.
            let permit = tokio::select! {
                p = connections.clone().acquire_owned() => p.expect("the semaphore is never closed"),
                _ = &mut shutdown => break,
            };
            let (stream, peer) = tokio::select! {
                r = self.listener.accept() => match r {
                    Ok(c) => c,
                    Err(e) => {
                        accept_error(e).await;
                        continue;
                    }
                },
                _ = &mut shutdown => break,
            };
            let _ = stream.set_nodelay(true);
            let svc = TowerToHyperService::new(app.clone());
            let conn = builder
                .serve_connection_with_upgrades(TokioIo::new(stream), svc)
                .into_owned();
            let conn = graceful.watch(conn);
            tokio::spawn(async move {
                if let Err(e) = conn.await {
                    tracing::debug!(%peer, error = %e, "connection ended with an error");
                }
                drop(permit);
            });
        }
        tracing::info!("shutting down: no new connections, no new jobs are claimed");
        drop(self.listener);
        state.shutting_down.store(true, Ordering::SeqCst);
        state.wake.notify_waiters();
        // Open connections end after their current request (SSE streams
        // end at shutdown); a client that holds one longer is cut.
        let grace = state.config.grace + Duration::from_secs(5);
        if tokio::time::timeout(grace, graceful.shutdown())
            .await
            .is_err()
        {
            tracing::warn!("connections still open after the grace period were closed");
        }
        pool.stop(&state).await;
        Ok(())
    }
}

/// A node's workers and its lease sweep.
struct WorkerPool {
    workers: Vec<tokio::task::JoinHandle<()>>,
    sweeper: tokio::task::JoinHandle<()>,
}

impl WorkerPool {
    fn start(state: &Arc<AppState>) -> WorkerPool {
        WorkerPool {
            workers: (0..state.config.workers)
                .map(|i| tokio::spawn(worker::worker(state.clone(), i)))
                .collect(),
            sweeper: tokio::spawn(worker::sweep(state.clone())),
        }
    }

    /// Stops claiming, lets running units finish within the grace period
    /// (or returns them to the queue), and closes the store.
    async fn stop(self, state: &AppState) {
        state.shutting_down.store(true, Ordering::SeqCst);
        state.wake.notify_waiters();
        for w in self.workers {
            let _ = w.await;
        }
        self.sweeper.abort();
        state.db.close().await;
    }
}

/// A worker node: `config.workers` workers and the lease sweep on
/// `config.database`, without HTTP, until `shutdown` resolves. Any number
/// of them share a PostgreSQL database with the API nodes (`wetgrip serve
/// --workers 0`); on SQLite a worker node is the file's one owner, like a
/// server.
pub async fn work(
    config: Config,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<(), ServiceError> {
    let (location, _lock, db) = open_store(&config).await?;
    recover(&db, config.max_attempts).await?;
    // No HTTP: the access mode only matters to requests, which never come.
    let state = Arc::new(AppState::new(db, config, Access::Keys));
    let pool = WorkerPool::start(&state);
    tracing::info!(database = %location.redacted(), workers = state.config.workers, "wetgrip worker node running");
    shutdown.await;
    tracing::info!("shutting down: no new units are claimed");
    pool.stop(&state).await;
    Ok(())
}

/// At the start of a SQLite server (which holds the file's lock, so no
/// other process runs its units), units left running by an earlier
/// process go back to the queue at once. A PostgreSQL node re-queues
/// nothing: other nodes may be running those units, which return to the
/// queue only when their lease expires (the sweep).
pub(crate) async fn recover(db: &store::Db, max_attempts: i64) -> Result<(), CatalogError> {
    if db.backend() != store::Backend::Sqlite {
        return Ok(());
    }
    let recovered = store::recover_units(db, max_attempts).await?;
    if recovered > 0 {
        tracing::warn!(
            units = recovered,
            "units left running by an earlier process were queued again (or failed after their attempts)"
        );
    }
    Ok(())
}

/// An accept error: a client that hung up is nothing; anything else (EMFILE
/// when descriptors run out) is logged and waited out, never fatal.
async fn accept_error(e: std::io::Error) {
    use std::io::ErrorKind::*;
    if matches!(
        e.kind(),
        ConnectionRefused | ConnectionAborted | ConnectionReset
    ) {
        return;
    }
    tracing::error!(error = %e, "accept failed; retrying in 100 ms");
    tokio::time::sleep(Duration::from_millis(100)).await;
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
