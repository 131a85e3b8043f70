//! Server-rendered SVG plots of jobs, profiles and materials (drawn by the
//! core's report module, off the async runtime).

use super::auth::Tenant;
use super::error::AppError;
use super::extract::{finite, Query};
use super::jobs::result_document;
use super::materials::{curve, CurveQuery};
use super::{typed, Shared};
use crate::catalog::{self, SpectrumDoc};
use crate::state::AppState;
use axum::extract::{Extension, Path};
use axum::response::Response;
use axum::routing::get;
use axum::Router;
use serde::Deserialize;
use std::sync::Arc;
use wetgrip_core::plots::{self, PlotError};

pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/jobs/{id}/plots/{plot}", get(job_plot))
        .route("/profiles/{id}/plots/{plot}", get(profile_plot))
        .route("/materials/{id}/plots/{plot}", get(material_plot))
}

/// Draws off the runtime, in the bounded pool (a plot of a long profile is
/// real work).
async fn draw(
    s: &AppState,
    f: impl FnOnce() -> Result<String, PlotError> + Send + 'static,
) -> Result<Response, AppError> {
    let svg = s
        .cpu
        .run(f)
        .await
        .map_err(|e| AppError::Internal(format!("drawing: {e}")))?
        .map_err(|e| AppError::Internal(e.to_string()))?;
    Ok(typed("image/svg+xml", svg))
}

/// A job plot's query: the velocity of the shape plot, m/s.
#[derive(Deserialize)]
struct ShapeQuery {
    #[serde(default, deserialize_with = "finite")]
    velocity: Option<f64>,
}

async fn job_plot(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path((id, plot)): Path<(String, String)>,
    Query(q): Query<ShapeQuery>,
) -> Result<Response, AppError> {
    let known = [
        "convergence.svg",
        "friction.svg",
        "penetration.svg",
        "shape.svg",
        "road.svg",
        "spread.svg",
    ];
    if !known.contains(&plot.as_str()) {
        return Err(AppError::NotFound(format!(
            "plot '{plot}' (there are {})",
            known.join(", ")
        )));
    }
    let doc = result_document(&s, &tenant, &id, "plots").await?;
    if plot == "road.svg" && doc.segments.is_empty() {
        return Err(AppError::NotFound(format!(
            "plot 'road.svg' of job '{id}': it is drawn for survey jobs (with segment_m)"
        )));
    }
    draw(&s, move || match plot.as_str() {
        "road.svg" => plots::road(&doc, doc.settings.mu_threshold),
        "spread.svg" => plots::spread(&doc),
        "convergence.svg" => plots::convergence(&doc),
        "friction.svg" => plots::friction(&doc),
        "penetration.svg" => plots::penetration(&doc),
        _ => {
            let v = q
                .velocity
                .or_else(|| doc.results.first().map(|r| r.velocity_m_s))
                .unwrap_or(1.0);
            plots::shape(&doc, v)
        }
    })
    .await
}

async fn profile_plot(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path((id, plot)): Path<(String, String)>,
) -> Result<Response, AppError> {
    match plot.as_str() {
        "profile.svg" => {
            let p = catalog::load_profile(&s.db, &s.cpu, Some(&tenant), &id).await?;
            draw(&s, move || {
                let x: Vec<f64> = p.prepared.x_m.iter().map(|v| v * 1e3).collect();
                let h: Vec<f64> = p.prepared.h_m.iter().map(|v| v * 1e3).collect();
                plots::profile(&x, &h, &p.name)
            })
            .await
        }
        "psd.svg" => {
            let text = catalog::load_spectrum(&s.db, &tenant, &id)
                .await?
                .map_err(|why| AppError::Invalid {
                    field: "profile".into(),
                    detail: why,
                })?;
            let doc: SpectrumDoc = serde_json::from_str(&text)
                .map_err(|e| AppError::Internal(format!("stored spectrum of '{id}': {e}")))?;
            draw(&s, move || plots::psd(&doc.binned, doc.hurst_fit.as_ref())).await
        }
        _ => Err(AppError::NotFound(format!(
            "plot '{plot}' (there are profile.svg, psd.svg)"
        ))),
    }
}

async fn material_plot(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path((id, plot)): Path<(String, String)>,
    Query(q): Query<CurveQuery>,
) -> Result<Response, AppError> {
    if plot != "master-curve.svg" {
        return Err(AppError::NotFound(format!(
            "plot '{plot}' (there is master-curve.svg)"
        )));
    }
    let t_c = q.temperature_c();
    let m = catalog::load_material(&s.db, Some(&tenant), &id).await?;
    let points = curve(&m, t_c)?;
    draw(&s, move || plots::master_curve(&points, m.name(), t_c)).await
}
