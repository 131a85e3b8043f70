//! Texture profiles: upload (read, checked and prepared once by the
//! catalog), list, metadata, deletion, the prepared samples and the spectrum.

use super::auth::Tenant;
use super::error::AppError;
use super::extract::{finite, integer_text, Body, Page, Query};
use super::{content_type, json_response, located, typed, Shared};
use crate::catalog::{self, UploadOptions};
use crate::state::AppState;
use crate::store::{self, ProfileRow};
use axum::extract::{Extension, FromRequest, Path, Request};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use serde::Deserialize;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::sync::Arc;
use wetgrip_core::{Format, Unit};

pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/profiles", get(list_profiles).post(upload_profile))
        .route("/profiles/{id}", get(profile).delete(delete_profile))
        .route("/profiles/{id}/data", get(profile_data))
        .route("/profiles/{id}/psd", get(profile_psd))
        .route(
            "/profiles/{id}/alignment",
            get(get_alignment)
                .put(put_alignment)
                .delete(delete_alignment),
        )
}

fn profile_doc(p: &ProfileRow) -> Value {
    let mut v = serde_json::to_value(p).unwrap_or_default();
    v["builtin"] = json!(p.tenant.is_none());
    v["links"] = json!([
        {"href": format!("/profiles/{}", p.id), "rel": "self", "type": "application/json"},
        {"href": format!("/profiles/{}/data", p.id), "rel": "data", "type": "text/csv"},
        {"href": format!("/profiles/{}/psd", p.id), "rel": "psd", "type": "application/json"}
    ]);
    v
}

/// `POST /profiles` query: how to read the upload.
#[derive(Deserialize)]
struct UploadQuery {
    name: Option<String>,
    unit: Option<String>,
    format: Option<String>,
    #[serde(default, deserialize_with = "finite")]
    spacing_mm: Option<f64>,
    #[serde(default, deserialize_with = "finite")]
    crop_start_mm: Option<f64>,
    #[serde(default, deserialize_with = "finite")]
    crop_end_mm: Option<f64>,
    #[serde(default, deserialize_with = "finite")]
    spike_alpha: Option<f64>,
}

async fn upload_profile(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Query(q): Query<UploadQuery>,
    req: Request,
) -> Result<Response, AppError> {
    let ct = content_type(req.headers());
    let (bytes, filename) = if ct.starts_with("multipart/form-data") {
        multipart_file(req, &s).await?
    } else if ct.is_empty()
        || ct.starts_with("text/csv")
        || ct.starts_with("application/json")
        || ct.starts_with("text/plain")
        || ct.starts_with("application/octet-stream")
    {
        let Body(body) = Body::from_request(req, &s).await?;
        (body, None)
    } else {
        return Err(AppError::UnsupportedMediaType(format!(
            "profiles are text/csv, application/json, text/plain (CAPTIF, ERD) or multipart/form-data; got '{ct}'"
        )));
    };
    if let Some(u) = &q.unit {
        if Unit::parse(u).is_none() {
            return Err(AppError::Invalid {
                field: "unit".into(),
                detail: format!("'{u}' is not one of {}", Unit::ALLOWED),
            });
        }
    }
    let format = match &q.format {
        Some(f) => Some(Format::parse(f).ok_or_else(|| AppError::Invalid {
            field: "format".into(),
            detail: format!("'{f}' is not one of csv, json, captif, erd"),
        })?),
        None if ct.starts_with("text/csv") => Some(Format::Csv),
        None if ct.starts_with("application/json") => Some(Format::Json),
        None => None,
    };
    let options = UploadOptions {
        name: q.name.or(filename),
        format,
        unit: q.unit,
        spacing_mm: q.spacing_mm,
        crop_start_mm: q.crop_start_mm,
        crop_end_mm: q.crop_end_mm,
        spike_alpha: q.spike_alpha,
    };
    // Reading, analysing and preparing a profile is CPU work, and storing
    // it copies its bytes twice more (into the statement, into SQLite):
    // all of it in the bounded pool, so that the runtime's threads only
    // move the body. Large buffers are freed there too.
    let db = s.db.clone();
    let quota = s.config.tenant_max_storage_bytes;
    let runtime = tokio::runtime::Handle::current();
    let ingested = s
        .cpu
        .run(move || {
            let id = uuid::Uuid::new_v4().to_string();
            let mut ingested = catalog::ingest_profile(id, &bytes, &options, store::now())?;
            ingested.row.tenant = Some(tenant);
            runtime.block_on(catalog::store_profile(&db, &ingested, &bytes, quota))?;
            Ok::<_, catalog::CatalogError>((ingested.row, ingested.samples))
        })
        .await
        .map_err(|e| AppError::Internal(format!("reading the profile: {e}")))??;
    let (row, samples) = ingested;
    tracing::info!(profile = %row.id, samples, "profile stored");
    Ok(located(
        json_response(StatusCode::CREATED, profile_doc(&row)),
        &format!("/profiles/{}", row.id),
    ))
}

/// The first file part (or the part named `file`) of a multipart/form-data body.
async fn multipart_file(
    req: Request,
    s: &Arc<AppState>,
) -> Result<(axum::body::Bytes, Option<String>), AppError> {
    let limit = s.config.body_limit;
    let mut form = axum::extract::Multipart::from_request(req, s)
        .await
        .map_err(|e| AppError::BadRequest(format!("multipart/form-data: {e}")))?;
    let too_large = |e: axum::extract::multipart::MultipartError| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            AppError::PayloadTooLarge { limit }
        } else {
            AppError::BadRequest(format!("multipart/form-data: {e}"))
        }
    };
    while let Some(field) = form.next_field().await.map_err(too_large)? {
        let filename = field.file_name().map(str::to_string);
        if filename.is_some() || field.name() == Some("file") {
            let data = field.bytes().await.map_err(too_large)?;
            return Ok((data, filename));
        }
    }
    Err(AppError::Invalid {
        field: "file".into(),
        detail: "the multipart body has no file part".into(),
    })
}

/// A list's page query.
#[derive(Deserialize)]
pub(super) struct PageQuery {
    #[serde(default, deserialize_with = "integer_text")]
    limit: Option<String>,
    #[serde(default, deserialize_with = "integer_text")]
    offset: Option<String>,
}

impl PageQuery {
    /// The page, `default` items long unless asked otherwise.
    pub(super) fn page(&self, default: i64) -> Result<Page, AppError> {
        Page::parse(self.limit.as_deref(), self.offset.as_deref(), default)
    }
}

async fn list_profiles(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Query(q): Query<PageQuery>,
) -> Result<Response, AppError> {
    let page = q.page(100)?;
    let rows = store::list_profiles(&s.db, &tenant, page.limit + 1, page.offset).await?;
    let more = rows.len() as i64 > page.limit;
    let list: Vec<Value> = rows
        .iter()
        .take(page.limit as usize)
        .map(profile_doc)
        .collect();
    Ok(json_response(
        StatusCode::OK,
        json!({"profiles": list, "links": page.links("/profiles", "", more)}),
    ))
}

async fn profile(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    Ok(json_response(
        StatusCode::OK,
        profile_doc(&store::get_profile(&s.db, &tenant, &id).await?),
    ))
}

async fn delete_profile(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    store::delete_profile(&s.db, &tenant, &id).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn profile_data(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let p = catalog::load_profile(&s.db, &s.cpu, Some(&tenant), &id).await?;
    // Formatting millions of samples is CPU work: off the runtime.
    let csv = s
        .cpu
        .run(move || {
            let mut csv = String::from("distance_mm,height_mm\n");
            for (x, h) in p.prepared.x_m.iter().zip(&p.prepared.h_m) {
                let _ = writeln!(csv, "{},{}", x * 1e3, h * 1e3);
            }
            csv
        })
        .await
        .map_err(|e| AppError::Internal(format!("writing the profile: {e}")))?;
    Ok((StatusCode::OK, [(header::CONTENT_TYPE, "text/csv")], csv).into_response())
}

async fn profile_psd(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    match catalog::load_spectrum(&s.db, &tenant, &id).await? {
        Ok(doc) => Ok(typed("application/json", doc)),
        Err(why) => Err(AppError::Invalid {
            field: "profile".into(),
            detail: why,
        }),
    }
}

/// `PUT /profiles/{id}/alignment`: a survey line's alignment as
/// `text/csv` rows `chainage_m,longitude,latitude` (WGS 84 degrees, the
/// chainage of the job's `start_chainage_m` frame, increasing), for
/// `GET /jobs/{id}/results.geojson`.
async fn put_alignment(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
    headers: axum::http::HeaderMap,
    Body(body): Body,
) -> Result<Response, AppError> {
    let ct = content_type(&headers);
    if !(ct.starts_with("text/csv") || ct.starts_with("text/plain")) {
        return Err(AppError::UnsupportedMediaType(format!(
            "an alignment is text/csv rows chainage_m,longitude,latitude, got '{ct}'"
        )));
    }
    let parsed = s
        .cpu
        .run(move || {
            let text = std::str::from_utf8(&body).map_err(|e| format!("not UTF-8 text: {e}"))?;
            wetgrip_core::plots::Alignment::from_csv(text)
        })
        .await
        .map_err(|e| AppError::Internal(format!("reading the alignment: {e}")))?
        .map_err(|detail| AppError::Invalid {
            field: "body".into(),
            detail,
        })?;
    let json =
        serde_json::to_string(&parsed.points).map_err(|e| AppError::Internal(e.to_string()))?;
    store::set_alignment(&s.db, &tenant, &id, Some(&json)).await?;
    let (first, last) = (parsed.points[0].0, parsed.points[parsed.points.len() - 1].0);
    Ok(json_response(
        StatusCode::OK,
        json!({"profile": id, "points": parsed.points.len(), "chainage_m": [first, last]}),
    ))
}

/// `GET /profiles/{id}/alignment`: the alignment as CSV.
async fn get_alignment(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let text = store::get_alignment(&s.db, &tenant, &id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("an alignment of profile '{id}'")))?;
    let points: Vec<(f64, f64, f64)> = serde_json::from_str(&text)
        .map_err(|e| AppError::Internal(format!("stored alignment of '{id}': {e}")))?;
    let mut csv = String::from("chainage_m,longitude,latitude\n");
    for (c, lon, lat) in points {
        let _ = writeln!(csv, "{c},{lon},{lat}");
    }
    Ok(typed("text/csv", csv))
}

/// `DELETE /profiles/{id}/alignment`.
async fn delete_alignment(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    store::set_alignment(&s.db, &tenant, &id, None).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}
