//! The HTTP layer's one error type, answered as RFC 9457 problem details.
//! A 5xx never shows its cause: the cause is logged with an error id and
//! the client gets the id.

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
    #[error("{detail}")]
    Invalid {
        /// The offending field, as a JSON pointer-like path.
        field: String,
        /// What is wrong and what is allowed, in the API's units.
        detail: String,
    },
    /// No key, or not a valid one.
    #[error("{0}")]
    Unauthorized(String),
    /// Not allowed for anyone (a built-in), or a request from elsewhere.
    #[error("{0}")]
    Forbidden(String),
    /// No such resource (or one of another tenant).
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
    /// The method is not one the route has.
    #[error("method not allowed on this route")]
    MethodNotAllowed,
    /// The body is over the configured limit.
    #[error("the request body is larger than the limit of {limit} bytes")]
    PayloadTooLarge {
        /// The limit, bytes.
        limit: usize,
    },
    /// The URI is over the limit.
    #[error("the request URI is {len} bytes, above the limit of {limit}")]
    UriTooLong {
        /// Its length.
        len: usize,
        /// The limit.
        limit: usize,
    },
    /// The body's media type is not one the route takes.
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// The request took longer than the server allows.
    #[error("the request took longer than {0} s")]
    Timeout(u64),
    /// The queue is full; retry later.
    #[error("the job queue is full ({0} jobs waiting); retry later")]
    QueueFull(i64),
    /// A tenant's quota would be exceeded; retry later.
    #[error("{0}")]
    Quota(String),
    /// Something on our side failed; the cause is logged, never sent.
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
            e @ StoreError::Conflict { .. } => AppError::Conflict {
                kind: "job-state",
                detail: e.to_string(),
            },
            StoreError::QueueFull(n) => AppError::QueueFull(n),
            e @ StoreError::QuotaExceeded { .. } => AppError::Quota(e.to_string()),
            e @ StoreError::BuiltIn(_) => AppError::Forbidden(e.to_string()),
            e @ (StoreError::Database(_) | StoreError::Damaged(_)) => {
                AppError::Internal(e.to_string())
            }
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
            AppError::Unauthorized(_) => {
                (StatusCode::UNAUTHORIZED, "unauthorized", "API key required")
            }
            AppError::Forbidden(_) => (StatusCode::FORBIDDEN, "forbidden", "Forbidden"),
            AppError::NotFound(_) => (StatusCode::NOT_FOUND, "not-found", "Not found"),
            AppError::ResultNotReady(_) => (
                StatusCode::NOT_FOUND,
                "result-not-ready",
                "Result not ready",
            ),
            AppError::Conflict {
                kind: "profile-in-use",
                ..
            } => (StatusCode::CONFLICT, "profile-in-use", "Profile in use"),
            AppError::Conflict { kind, .. } => (StatusCode::CONFLICT, kind, "Conflict"),
            AppError::MethodNotAllowed => (
                StatusCode::METHOD_NOT_ALLOWED,
                "method-not-allowed",
                "Method not allowed",
            ),
            AppError::PayloadTooLarge { .. } => (
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                "Payload too large",
            ),
            AppError::UriTooLong { .. } => {
                (StatusCode::URI_TOO_LONG, "uri-too-long", "URI too long")
            }
            AppError::UnsupportedMediaType(_) => (
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "Unsupported media type",
            ),
            AppError::Timeout(_) => (
                StatusCode::REQUEST_TIMEOUT,
                "request-timeout",
                "Request timeout",
            ),
            AppError::QueueFull(_) => (StatusCode::SERVICE_UNAVAILABLE, "queue-full", "Queue full"),
            AppError::Quota(_) => (
                StatusCode::TOO_MANY_REQUESTS,
                "quota-exceeded",
                "Quota exceeded",
            ),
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
        let detail = if status.is_server_error() && !matches!(self, AppError::QueueFull(_)) {
            // The cause (SQL text, table names, paths) stays in the log.
            let id = uuid::Uuid::new_v4();
            tracing::error!(error_id = %id, error = %self, "request failed");
            format!("an internal error occurred; quote error id {id} to the operator")
        } else {
            self.to_string()
        };
        let mut body = json!({
            "type": problem_type(kind),
            "title": title,
            "status": status.as_u16(),
            "detail": detail,
        });
        if let AppError::Invalid { field, .. } = &self {
            body["field"] = json!(field);
        }
        let mut resp = (status, body.to_string()).into_response();
        let h = resp.headers_mut();
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        match self {
            AppError::QueueFull(_) | AppError::Quota(_) => {
                h.insert(header::RETRY_AFTER, HeaderValue::from_static("30"));
            }
            AppError::Unauthorized(_) => {
                h.insert(
                    header::WWW_AUTHENTICATE,
                    HeaderValue::from_static("Bearer realm=\"wetgrip\""),
                );
            }
            _ => {}
        }
        resp
    }
}
