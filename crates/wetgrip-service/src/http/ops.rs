//! Operations: liveness, readiness and Prometheus metrics.

use super::error::AppError;
use super::{json_response, typed, Shared};
use crate::state::AppState;
use crate::store::{self, JobStatus};
use axum::http::StatusCode;
use axum::response::Response;
use axum::routing::get;
use axum::Router;
use serde_json::json;
use std::fmt::Write as _;
use std::sync::atomic::Ordering;
use std::sync::Arc;

pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
}

async fn healthz() -> Response {
    json_response(StatusCode::OK, json!({"status": "ok"}))
}

/// How long `/readyz` waits for the database's probe write.
const READY_WITHIN: std::time::Duration = std::time::Duration::from_secs(2);

/// Ready when the database takes a write now and is still the file this
/// process opened (a deleted or replaced file would take uploads and lose
/// them), workers are alive (or none were asked for) and the server is not
/// stopping.
async fn readyz(axum::extract::State(s): Shared) -> Response {
    // An orchestrator's probe gives up after a second or two: a database
    // that cannot take a write in 2 s (PostgreSQL down: the pool would
    // wait 5 s for a connection) is not ready, and the answer says so in time.
    let writable = match tokio::time::timeout(READY_WITHIN, store::probe_write(&s.db)).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(e.to_string()),
        Err(_) => Err(format!("no write within {} s", READY_WITHIN.as_secs_f64())),
    };
    let same_file = s.db_identity.is_none()
        || s.db_identity == crate::state::database_identity(&s.config.database);
    let workers = s.workers_alive.load(Ordering::SeqCst);
    let workers_ok = workers > 0 || s.config.workers == 0;
    let ready =
        writable.is_ok() && same_file && workers_ok && !s.shutting_down.load(Ordering::SeqCst);
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    if let Err(e) = &writable {
        tracing::warn!(error = %e, "readiness: the database does not take writes");
    }
    json_response(
        status,
        json!({
            "database_writable": writable.is_ok(),
            "database_same_file": same_file,
            "workers_alive": workers,
            "ready": ready
        }),
    )
}

async fn metrics(axum::extract::State(s): Shared) -> Result<Response, AppError> {
    let counts = store::job_counts(&s.db).await?;
    let count = |st: JobStatus| counts.iter().find(|(k, _)| *k == st).map_or(0, |c| c.1);
    let mut out = String::from("# HELP wetgrip_jobs Jobs by status.\n# TYPE wetgrip_jobs gauge\n");
    for st in JobStatus::ALL {
        let _ = writeln!(out, "wetgrip_jobs{{status=\"{st}\"}} {}", count(st));
    }
    let _ = write!(
        out,
        "# HELP wetgrip_queue_depth Jobs waiting.\n# TYPE wetgrip_queue_depth gauge\nwetgrip_queue_depth {}\n",
        count(JobStatus::Accepted)
    );
    let _ = write!(
        out,
        "# HELP wetgrip_solver_seconds_total Wall time spent in the solver.\n# TYPE wetgrip_solver_seconds_total counter\nwetgrip_solver_seconds_total {}\n",
        s.solver_seconds()
    );
    let _ = write!(
        out,
        "# HELP wetgrip_workers_alive Worker tasks alive.\n# TYPE wetgrip_workers_alive gauge\nwetgrip_workers_alive {}\n",
        s.workers_alive.load(Ordering::SeqCst)
    );
    Ok(typed("text/plain; version=0.0.4", out))
}
