//! Rubber materials: upload (checked by the core), list, the document and
//! its master curve.

use super::auth::Tenant;
use super::error::AppError;
use super::extract::{finite, Body, Query};
use super::profiles::PageQuery;
use super::{content_type, json_response, located, Shared};
use crate::catalog;
use crate::state::AppState;
use crate::store::{self, MaterialRow};
use axum::extract::{Extension, Path};
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;
use axum::routing::get;
use axum::Router;
use serde::Deserialize;
use serde_json::{json, Value};
use std::sync::Arc;
use wetgrip_core::{MasterCurvePoint, Material, MaterialError, KELVIN_OFFSET};

pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/materials", get(list_materials).post(upload_material))
        .route("/materials/{id}", get(material))
        .route("/materials/{id}/master-curve", get(master_curve))
}

fn material_doc(m: &MaterialRow) -> Value {
    let mut v = serde_json::to_value(m).unwrap_or_default();
    v["links"] = json!([
        {"href": format!("/materials/{}", m.id), "rel": "self", "type": "application/json"},
        {"href": format!("/materials/{}/master-curve", m.id), "rel": "master-curve", "type": "application/json"}
    ]);
    v
}

async fn upload_material(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    headers: HeaderMap,
    Body(body): Body,
) -> Result<Response, AppError> {
    let ct = content_type(&headers);
    if !ct.starts_with("application/json") {
        return Err(AppError::UnsupportedMediaType(format!(
            "materials are application/json, got '{ct}'"
        )));
    }
    let text = std::str::from_utf8(&body)
        .map_err(|_| AppError::BadRequest("the body is not UTF-8".into()))?;
    let m = Material::from_json_str(text).map_err(|e| match e {
        MaterialError::Invalid { field, message } => AppError::Invalid {
            field,
            detail: message,
        },
        MaterialError::Json { .. } => AppError::BadRequest(e.to_string()),
        other => AppError::Invalid {
            field: "body".into(),
            detail: other.to_string(),
        },
    })?;
    let row = catalog::material_row(
        uuid::Uuid::new_v4().to_string(),
        &m,
        Some(tenant),
        store::now(),
    );
    store::insert_material(&s.db, &row).await?;
    Ok(located(
        json_response(StatusCode::CREATED, material_doc(&row)),
        &format!("/materials/{}", row.id),
    ))
}

async fn list_materials(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Query(q): Query<PageQuery>,
) -> Result<Response, AppError> {
    let page = q.page(100)?;
    let rows = store::list_materials(&s.db, &tenant, page.limit + 1, page.offset).await?;
    let more = rows.len() as i64 > page.limit;
    let list: Vec<Value> = rows
        .iter()
        .take(page.limit as usize)
        .map(material_doc)
        .collect();
    Ok(json_response(
        StatusCode::OK,
        json!({"materials": list, "links": page.links("/materials", "", more)}),
    ))
}

async fn material(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    Ok(json_response(
        StatusCode::OK,
        material_doc(&store::get_material(&s.db, &tenant, &id).await?),
    ))
}

/// A master-curve query: the temperature, degC (default 20).
#[derive(Deserialize)]
pub(super) struct CurveQuery {
    #[serde(default, deserialize_with = "finite")]
    temperature_c: Option<f64>,
}

impl CurveQuery {
    /// The temperature, degC.
    pub(super) fn temperature_c(&self) -> f64 {
        self.temperature_c.unwrap_or(20.0)
    }
}

/// A material's master curve at `t_c` from 1e-2 to 1e10 Hz, 4 points a decade.
pub(super) fn curve(m: &Material, t_c: f64) -> Result<Vec<MasterCurvePoint>, AppError> {
    m.master_curve(t_c + KELVIN_OFFSET, 1e-2, 1e10, 4)
        .map_err(|e| AppError::Invalid {
            field: "temperature_c".into(),
            detail: e.to_string(),
        })
}

async fn master_curve(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
    Query(q): Query<CurveQuery>,
) -> Result<Response, AppError> {
    let t_c = q.temperature_c();
    let m = catalog::load_material(&s.db, Some(&tenant), &id).await?;
    let points = curve(&m, t_c)?;
    Ok(json_response(
        StatusCode::OK,
        json!({"material": id, "temperature_c": t_c, "points": points}),
    ))
}
