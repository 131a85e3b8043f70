//! Request extractors whose rejections are problem details: the body as
//! bytes under the configured limit, and typed queries through serde with
//! the offending parameter named.

use super::error::AppError;
use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::StatusCode;
use serde::de::{DeserializeOwned, Deserializer, Error as _};
use serde::Deserialize;

/// The body as bytes, with axum's rejections turned into problem details.
pub struct Body(pub Bytes);

/// The body limit, for the 413's message.
#[derive(Clone, Copy)]
pub struct BodyLimit(pub usize);

impl<S: Send + Sync> FromRequest<S> for Body {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let limit = req
            .extensions()
            .get::<BodyLimit>()
            .map(|l| l.0)
            .unwrap_or(usize::MAX);
        match Bytes::from_request(req, state).await {
            Ok(b) => Ok(Body(b)),
            Err(e) if e.status() == StatusCode::PAYLOAD_TOO_LARGE => {
                Err(AppError::PayloadTooLarge { limit })
            }
            Err(e) => Err(AppError::BadRequest(format!(
                "the request body could not be read: {e}"
            ))),
        }
    }
}

/// The query string deserialized into `T`; a bad value is a 422 naming its
/// parameter. Unknown parameters are ignored.
pub struct Query<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for Query<T> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        parse_query(parts.uri.query().unwrap_or("")).map(Query)
    }
}

/// Deserializes a query string (`a=1&b=x`, percent-decoded, `+` as space).
pub fn parse_query<T: DeserializeOwned>(query: &str) -> Result<T, AppError> {
    let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner().to_string();
        if field == "." {
            AppError::BadRequest(format!("the query could not be read: {inner}"))
        } else {
            AppError::Invalid {
                field,
                detail: inner,
            }
        }
    })
}

/// An optional finite number (`inf` and `NaN` parse as floats; they are no
/// input).
pub fn finite<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    let s = String::deserialize(d)?;
    s.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .map(Some)
        .ok_or_else(|| D::Error::custom(format!("'{s}' is not a finite number")))
}

/// An optional integer, as text (its range is the route's to check, with the
/// route's message).
pub fn integer_text<'de, D: Deserializer<'de>>(d: D) -> Result<Option<String>, D::Error> {
    Ok(Some(String::deserialize(d)?))
}

/// A page of a list: `limit` items from `offset` (OGC API's paging).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Page {
    /// Items per page.
    pub limit: i64,
    /// Items skipped.
    pub offset: i64,
}

/// Most items on one page of any list.
pub const MAX_PAGE: i64 = 1000;

impl Page {
    /// The page a query's `limit` and `offset` name (text, as the queries
    /// keep them), `default` items when no limit is given.
    pub fn parse(
        limit: Option<&str>,
        offset: Option<&str>,
        default: i64,
    ) -> Result<Page, AppError> {
        let int = |field: &str, v: &str, min: i64, max: i64| {
            v.parse::<i64>()
                .ok()
                .filter(|n| (min..=max).contains(n))
                .ok_or_else(|| AppError::Invalid {
                    field: field.into(),
                    detail: format!("must be an integer from {min} to {max}, got '{v}'"),
                })
        };
        Ok(Page {
            limit: limit.map_or(Ok(default), |v| int("limit", v, 1, MAX_PAGE))?,
            offset: offset.map_or(Ok(0), |v| int("offset", v, 0, i64::MAX / 2))?,
        })
    }

    /// The `self`, `prev` and `next` links of this page of `path` (with
    /// `extra` query parameters, `&`-prefixed), `more` when a next page has items.
    pub fn links(&self, path: &str, extra: &str, more: bool) -> Vec<serde_json::Value> {
        let href = |offset: i64| format!("{path}?limit={}&offset={offset}{extra}", self.limit);
        let link = |offset: i64, rel: &str| serde_json::json!({"href": href(offset), "rel": rel, "type": "application/json"});
        let mut links = vec![link(self.offset, "self")];
        if self.offset > 0 {
            links.push(link((self.offset - self.limit).max(0), "prev"));
        }
        if more {
            links.push(link(self.offset + self.limit, "next"));
        }
        links
    }
}

#[cfg(test)]
mod tests;
