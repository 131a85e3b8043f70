//! What every request passes before its route: the URI's length, the Host
//! and Origin it claims (against DNS rebinding and cross-site requests), a
//! time limit, and the security headers every answer carries; a panic in a
//! handler answers problem+json.

use super::error::AppError;
use crate::state::AppState;
use axum::extract::{Request, State};
use axum::http::{header, HeaderValue, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::collections::HashSet;
use std::net::SocketAddr;
use std::sync::Arc;

/// Longest request URI answered (longer gets 414 as problem+json; hyper
/// itself answers 414 with an empty body beyond 65,534 bytes).
pub const MAX_URI_BYTES: usize = 8192;

/// The Host values requests may carry: the bound address, `localhost` and
/// the loopback literals when bound to loopback, and the configured names.
pub fn allowed_hosts(bound: SocketAddr, configured: &[String]) -> HashSet<String> {
    let port = bound.port();
    let mut set = HashSet::new();
    set.insert(bound.to_string());
    if bound.ip().is_loopback() {
        for h in ["localhost", "127.0.0.1", "[::1]"] {
            set.insert(format!("{h}:{port}"));
        }
    }
    for h in configured {
        let h = h.to_ascii_lowercase();
        if h.contains(':') && !h.ends_with(']') {
            set.insert(h);
        } else {
            set.insert(format!("{h}:{port}"));
            // A proxy in front may present the name without a port.
            set.insert(h);
        }
    }
    set
}

fn host_ok(s: &AppState, host: &str) -> bool {
    s.hosts.contains(&host.to_ascii_lowercase())
}

/// The guard middleware.
pub async fn guard(State(s): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    match check(&s, &req) {
        Ok(()) => {}
        Err(e) => return secure(e.into_response()),
    }
    let limit = s.config.request_timeout;
    let resp = match tokio::time::timeout(limit, next.run(req)).await {
        Ok(r) => r,
        Err(_) => AppError::Timeout(limit.as_secs()).into_response(),
    };
    secure(resp)
}

fn check(s: &AppState, req: &Request) -> Result<(), AppError> {
    let len = req.uri().to_string().len();
    if len > MAX_URI_BYTES {
        return Err(AppError::UriTooLong {
            len,
            limit: MAX_URI_BYTES,
        });
    }
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .or_else(|| req.uri().authority().map(|a| a.to_string()));
    if let Some(host) = &host {
        if !host_ok(s, host) {
            return Err(AppError::Forbidden(format!(
                "Host '{host}' is not one this server answers to (the bind address, or a name given with --allowed-host)"
            )));
        }
    }
    if let Some(origin) = req.headers().get(header::ORIGIN) {
        let origin = origin.to_str().unwrap_or("");
        let authority = origin
            .strip_prefix("http://")
            .or_else(|| origin.strip_prefix("https://"));
        if !authority.is_some_and(|a| host_ok(s, a)) {
            return Err(AppError::Forbidden(format!(
                "cross-origin requests are not accepted (Origin '{origin}')"
            )));
        }
    } else if req.method() != Method::GET && req.method() != Method::HEAD {
        // A browser sends Origin with every unsafe request; Sec-Fetch-Site
        // tells a cross-site one where an old browser does not.
        let site = req
            .headers()
            .get("sec-fetch-site")
            .and_then(|v| v.to_str().ok());
        if site.is_some_and(|v| v == "cross-site" || v == "same-site") {
            return Err(AppError::Forbidden(
                "cross-site requests are not accepted".into(),
            ));
        }
    }
    Ok(())
}

/// The headers every answer carries.
fn secure(mut resp: Response) -> Response {
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; img-src 'self' data:; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'",
        ),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(
        "cross-origin-resource-policy",
        HeaderValue::from_static("same-origin"),
    );
    resp
}

/// A panic in a handler: logged with an id, answered as problem+json.
pub fn panicked(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let msg = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    secure(AppError::Internal(format!("a handler panicked: {msg}")).into_response())
}

#[cfg(test)]
mod tests;
