//! The HTTP layer's one error type, answered as RFC 9457 problem details.

use crate::catalog::CatalogError;
use crate::store::StoreError;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde_json::json;

/// Everything an HTTP request can fail with.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The request could not be read (malformed JSON, bad query).
    #[error("{0}")]
    BadRequest(String),
    /// A value out of its allowed range; `field` names it.
    #[error("{field}: {detail}")]
    Invalid {
        /// The offending field, as a JSON pointer-like path.
        field: String,
        /// What is wrong and what is allowed.
        detail: String,
    },
    /// No such resource.
    #[error("{0} not found")]
    NotFound(String),
    /// The job has no result (yet, or any more).
    #[error("{0}")]
    ResultNotReady(String),
    /// The resource is in a state that forbids the request.
    #[error("{detail}")]
    Conflict {
        /// Problem type suffix (`profile-in-use`...).
        kind: &'static str,
        /// Human text.
        detail: String,
    },
    /// The body is over the configured limit.
    #[error("the request body is larger than the limit of {limit} bytes")]
    PayloadTooLarge {
        /// The limit, bytes.
        limit: usize,
    },
    /// The body's media type is not one the route takes.
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// The queue is full; retry later.
    #[error("the job queue is full ({0} jobs waiting); retry later")]
    QueueFull(i64),
    /// Something on our side failed.
    #[error("internal error: {0}")]
    Internal(String),
}

impl From<StoreError> for AppError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound(what) => AppError::NotFound(what),
            e @ StoreError::ProfileInUse { .. } => AppError::Conflict {
                kind: "profile-in-use",
                detail: e.to_string(),
            },
            StoreError::QueueFull(n) => AppError::QueueFull(n),
            e @ StoreError::Database(_) => AppError::Internal(e.to_string()),
        }
    }
}

impl From<CatalogError> for AppError {
    fn from(e: CatalogError) -> Self {
        match e {
            CatalogError::Invalid { field, detail } => AppError::Invalid { field, detail },
            e @ CatalogError::Corrupt { .. } => AppError::Internal(e.to_string()),
            CatalogError::Store(e) => e.into(),
        }
    }
}

impl AppError {
    fn parts(&self) -> (StatusCode, &'static str, &'static str) {
        match self {
            AppError::BadRequest(_) => {
                (StatusCode::BAD_REQUEST, "bad-request", "Malformed request")
            }
            AppError::Invalid { .. } => (
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid-value",
                "Invalid value",
            ),
            AppError::NotFound(_) => (StatusCode::NOT_FOUND, "not-found", "Not found"),
            AppError::ResultNotReady(_) => (
                StatusCode::NOT_FOUND,
                "result-not-ready",
                "Result not ready",
            ),
            AppError::Conflict { kind, .. } => (StatusCode::CONFLICT, kind, "Conflict"),
            AppError::PayloadTooLarge { .. } => (
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                "Payload too large",
            ),
            AppError::UnsupportedMediaType(_) => (
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "Unsupported media type",
            ),
            AppError::QueueFull(_) => (StatusCode::SERVICE_UNAVAILABLE, "queue-full", "Queue full"),
            AppError::Internal(_) => (
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                "Internal error",
            ),
        }
    }
}

/// The `type` URI of a problem kind.
pub fn problem_type(kind: &str) -> String {
    format!("https://wetgrip.dev/problems/{kind}")
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let (status, kind, title) = self.parts();
        if status.is_server_error() {
            tracing::error!(error = %self, "request failed");
        }
        let title = match &self {
            AppError::Conflict {
                kind: "profile-in-use",
                ..
            } => "Profile in use",
            _ => title,
        };
        let mut body = json!({
            "type": problem_type(kind),
            "title": title,
            "status": status.as_u16(),
            "detail": self.to_string(),
        });
        if let AppError::Invalid { field, .. } = &self {
            body["field"] = json!(field);
        }
        let mut resp = (status, body.to_string()).into_response();
        resp.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if let AppError::QueueFull(_) = self {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("30"));
        }
        resp
    }
}
