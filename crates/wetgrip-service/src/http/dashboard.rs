//! The dashboard: one page with its script and style, served from the binary.
//! The page itself is the landing route's answer to browsers (`ogc`).

use super::typed;
use crate::state::AppState;
use axum::response::Response;
use axum::routing::get;
use axum::Router;
use std::sync::Arc;

/// The page.
pub const HTML: &str = include_str!("../dashboard/index.html");
const JS: &str = include_str!("../dashboard/dashboard.js");
const CSS: &str = include_str!("../dashboard/dashboard.css");

pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/dashboard.js", get(script))
        .route("/dashboard.css", get(style))
}

async fn script() -> Response {
    typed("text/javascript; charset=utf-8", JS)
}

async fn style() -> Response {
    typed("text/css; charset=utf-8", CSS)
}

/// The page, for the landing route.
pub fn page() -> Response {
    typed("text/html; charset=utf-8", HTML)
}
