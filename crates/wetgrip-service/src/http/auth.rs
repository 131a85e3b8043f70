//! Who is calling: API keys (`Authorization: Bearer`, or the dashboard's
//! session cookie), each key a tenant; open on loopback when no key exists.
//! A request's tenant reaches the handlers as the [`Tenant`] extension.

use super::error::AppError;
use super::extract::Body;
use super::{content_type, json_response, Shared};
use crate::state::{Access, AppState, OPEN_TENANT};
use crate::store;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use serde_json::json;
use std::sync::Arc;
use wetgrip_core::sha256_hex;

/// The tenant a request acts as.
#[derive(Debug, Clone)]
pub struct Tenant(pub String);

/// The dashboard's cookie: the key itself, HttpOnly and SameSite=Strict so
/// that no script and no other site can use it.
const COOKIE: &str = "wetgrip_key";

pub fn router() -> Router<Arc<AppState>> {
    Router::new().route("/session", get(session).post(login).delete(logout))
}

/// Routes anyone may call: the landing page and its assets, the API
/// description, health, and the session route that takes a key.
fn is_public(method: &Method, path: &str) -> bool {
    let read = method == Method::GET || method == Method::HEAD;
    matches!(path, "/session")
        || (read
            && matches!(
                path,
                "/" | "/conformance"
                    | "/openapi.yaml"
                    | "/healthz"
                    | "/readyz"
                    | "/dashboard.js"
                    | "/dashboard.css"
                    | "/processes"
                    | "/processes/wet-grip"
            ))
}

fn bearer(headers: &HeaderMap) -> Option<&str> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, key) = v.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| key.trim())
}

fn cookie(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|c| c.trim().split_once('='))
        .find(|(name, _)| *name == COOKIE)
        .map(|(_, v)| v)
}

/// The tenant of a key, if it is an active one.
async fn tenant_of(s: &AppState, key: &str) -> Result<Option<String>, AppError> {
    if key.is_empty() || key.len() > 256 {
        return Ok(None);
    }
    Ok(store::key_tenant(&s.db, &sha256_hex(key.as_bytes())).await?)
}

/// Who may call now: a server that started open turns to keys as soon as
/// one is created (`wetgrip keys create` beside it), without a restart.
/// The database is asked at most once a second.
async fn access(s: &AppState) -> Result<Access, AppError> {
    if s.access == Access::Keys {
        return Ok(Access::Keys);
    }
    let fresh = {
        let seen = s.keys_seen.lock().expect("keys_seen");
        seen.filter(|(at, _)| at.elapsed() < std::time::Duration::from_secs(1))
            .map(|(_, keys)| keys)
    };
    let keys = match fresh {
        Some(k) => k,
        None => {
            let k = store::active_keys(&s.db).await? > 0;
            *s.keys_seen.lock().expect("keys_seen") = Some((std::time::Instant::now(), k));
            k
        }
    };
    Ok(if keys { Access::Keys } else { Access::Open })
}

/// The request's tenant, if it has one.
async fn identify(s: &AppState, headers: &HeaderMap) -> Result<Option<String>, AppError> {
    match access(s).await? {
        Access::Open => Ok(Some(OPEN_TENANT.into())),
        Access::Keys => match bearer(headers).or_else(|| cookie(headers)) {
            Some(key) => tenant_of(s, key).await,
            None => Ok(None),
        },
    }
}

/// The middleware: every route but the public ones needs a tenant.
pub async fn authenticate(
    State(s): State<Arc<AppState>>,
    mut req: Request,
    next: Next,
) -> Result<Response, AppError> {
    let tenant = identify(&s, req.headers()).await?;
    if let Some(t) = tenant {
        req.extensions_mut().insert(Tenant(t));
    } else if !is_public(req.method(), req.uri().path()) {
        let has_key = bearer(req.headers()).is_some() || cookie(req.headers()).is_some();
        return Err(AppError::Unauthorized(if has_key {
            "the API key is not valid (unknown or revoked)".into()
        } else {
            "this server needs an API key: send it as Authorization: Bearer <key> (the dashboard asks for it)".into()
        }));
    }
    Ok(next.run(req).await)
}

/// `GET /session`: how this server authenticates, and as whom this request acts.
async fn session(State(s): Shared, headers: HeaderMap) -> Result<Response, AppError> {
    let tenant = identify(&s, &headers).await?;
    Ok(json_response(
        StatusCode::OK,
        json!({
            "access": match access(&s).await? { Access::Open => "open", Access::Keys => "keys" },
            "authenticated": tenant.is_some(),
            "tenant": tenant,
        }),
    ))
}

/// `POST /session` `{"key": "..."}`: checks the key and keeps it in the
/// dashboard's cookie.
async fn login(
    State(s): Shared,
    headers: HeaderMap,
    Body(body): Body,
) -> Result<Response, AppError> {
    let ct = content_type(&headers);
    if !ct.starts_with("application/json") {
        return Err(AppError::UnsupportedMediaType(format!(
            "a session request is application/json, got '{ct}'"
        )));
    }
    let v: serde_json::Value = serde_json::from_slice(&body)
        .map_err(|e| AppError::BadRequest(format!("the body is not JSON: {e}")))?;
    let key = v
        .get("key")
        .and_then(|k| k.as_str())
        .ok_or_else(|| AppError::Invalid {
            field: "key".into(),
            detail: "the API key, as a string".into(),
        })?;
    if access(&s).await? == Access::Open {
        return Ok(json_response(
            StatusCode::OK,
            json!({"access": "open", "tenant": OPEN_TENANT}),
        ));
    }
    let tenant = tenant_of(&s, key).await?.ok_or_else(|| {
        AppError::Unauthorized("the API key is not valid (unknown or revoked)".into())
    })?;
    if !key
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return Err(AppError::Unauthorized("the API key is not valid".into()));
    }
    let mut resp = json_response(StatusCode::OK, json!({"access": "keys", "tenant": tenant}));
    let c = format!("{COOKIE}={key}; HttpOnly; SameSite=Strict; Path=/; Max-Age=2592000");
    if let Ok(v) = HeaderValue::from_str(&c) {
        resp.headers_mut().insert(header::SET_COOKIE, v);
    }
    Ok(resp)
}

/// `DELETE /session`: forgets the dashboard's key.
async fn logout() -> Response {
    let mut resp = StatusCode::NO_CONTENT.into_response();
    resp.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static("wetgrip_key=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"),
    );
    resp
}
