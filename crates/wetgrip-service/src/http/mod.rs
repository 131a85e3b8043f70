//! The HTTP API, one file per resource: OGC API - Processes Part 1 for the
//! wet-grip process (`ogc`, `jobs`), the profiles and materials it runs on,
//! their plots, operations and the dashboard. Each file offers a `router()`;
//! this one merges them and adds the layers every route shares.

pub mod auth;
mod dashboard;
pub mod error;
pub mod extract;
pub mod guard;
mod jobs;
mod materials;
mod ogc;
mod ops;
mod plots;
mod profiles;

use crate::state::AppState;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Router;
use error::AppError;
use extract::BodyLimit;
use serde_json::Value;
use std::sync::Arc;

type Shared = axum::extract::State<Arc<AppState>>;

/// Every route of the API, behind the layers every route shares (outermost
/// first): the request log, the panic guard, the request guard (URI length,
/// Host and Origin, time limit, security headers), authentication, the
/// body limit.
pub fn router(state: Arc<AppState>) -> Router {
    let limit = state.config.body_limit;
    Router::new()
        .merge(auth::router())
        .merge(dashboard::router())
        .merge(ogc::router())
        .merge(ops::router())
        .merge(jobs::router())
        .merge(profiles::router())
        .merge(materials::router())
        .merge(plots::router())
        .fallback(|| async { AppError::NotFound("no such route".into()) })
        .method_not_allowed_fallback(|| async { AppError::MethodNotAllowed })
        .layer(axum::extract::DefaultBodyLimit::max(limit))
        .layer(axum::Extension(BodyLimit(limit)))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::authenticate,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            guard::guard,
        ))
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(
            guard::panicked,
        ))
        .layer(
            // One line per request at info level.
            tower_http::trace::TraceLayer::new_for_http()
                .make_span_with(
                    tower_http::trace::DefaultMakeSpan::new().level(tracing::Level::INFO),
                )
                .on_response(
                    tower_http::trace::DefaultOnResponse::new().level(tracing::Level::INFO),
                ),
        )
        .with_state(state)
}

/// A JSON body with its status.
fn json_response(status: StatusCode, v: Value) -> Response {
    (
        status,
        [(header::CONTENT_TYPE, "application/json")],
        v.to_string(),
    )
        .into_response()
}

/// A response with a body of its own media type.
fn typed(content_type: &'static str, body: impl IntoResponse) -> Response {
    (StatusCode::OK, [(header::CONTENT_TYPE, content_type)], body).into_response()
}

/// `resp` with a `Location` header.
fn located(mut resp: Response, href: &str) -> Response {
    if let Ok(v) = HeaderValue::from_str(href) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    resp
}

/// The request's media type, lower case ("" when absent).
fn content_type(headers: &axum::http::HeaderMap) -> String {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase()
}
