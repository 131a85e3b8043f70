//! Binding, serving and stopping: the server's life.

use crate::catalog::{self, CatalogError};
use crate::state::{AppState, Config};
use crate::{http, store, worker};
use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::sync::Arc;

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
            .map_err(CatalogError::from)?;
        if recovered > 0 {
            tracing::warn!(
                jobs = recovered,
                "jobs left running by an earlier process were queued again"
            );
        }
        catalog::preload(&db).await?;
        let backfilled = catalog::backfill(&db).await?;
        if backfilled > 0 {
            tracing::info!(
                profiles = backfilled,
                "profiles stored before samples were kept are prepared"
            );
        }
        let listener = tokio::net::TcpListener::bind(config.bind)
            .await
            .map_err(|source| ServiceError::Bind {
                addr: config.bind,
                source,
            })?;
        let addr = listener.local_addr().map_err(ServiceError::Serve)?;
        let state = Arc::new(AppState::new(db, config));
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
            .map(|i| tokio::spawn(worker::worker(state.clone(), i)))
            .collect();
        let app = http::router(state.clone());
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
