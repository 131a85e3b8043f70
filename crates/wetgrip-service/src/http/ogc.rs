//! The OGC API - Processes documents: landing page, conformance, the API
//! definition, and the one process with its inputs.

use super::error::AppError;
use super::{json_response, typed};
use crate::catalog::BUILTIN_MATERIAL;
use crate::state::{AppState, PROCESS_ID};
use axum::extract::Path;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::Response;
use axum::routing::get;
use axum::Router;
use serde_json::{json, Value};
use std::sync::Arc;
use wetgrip_core::JobInputs;

/// The API definition, served as committed.
pub const OPENAPI: &str = include_str!("../../../../openapi.yaml");

pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/", get(landing))
        .route("/conformance", get(conformance))
        .route("/openapi.yaml", get(openapi))
        .route("/processes", get(processes))
        .route("/processes/{id}", get(process))
}

/// The landing page: the dashboard for browsers (`Accept: text/html`), the
/// OGC landing document for API clients.
async fn landing(headers: HeaderMap) -> Response {
    let accept = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if accept.contains("text/html") {
        return super::dashboard::page();
    }
    json_response(
        StatusCode::OK,
        json!({
            "title": "wetgrip",
            "description": "Wet-grip (hysteresis friction) potential of road pavements from texture profiles",
            "links": [
                {"href": "/", "rel": "self", "type": "application/json", "title": "this document"},
                {"href": "/openapi.yaml", "rel": "service-desc", "type": "application/vnd.oai.openapi", "title": "the API definition"},
                {"href": "/conformance", "rel": "http://www.opengis.net/def/rel/ogc/1.0/conformance", "type": "application/json", "title": "conformance classes"},
                {"href": "/processes", "rel": "http://www.opengis.net/def/rel/ogc/1.0/processes", "type": "application/json", "title": "processes"},
                {"href": "/jobs", "rel": "http://www.opengis.net/def/rel/ogc/1.0/job-list", "type": "application/json", "title": "jobs"}
            ]
        }),
    )
}

async fn conformance() -> Response {
    json_response(
        StatusCode::OK,
        json!({"conformsTo": [
            "http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf/core",
            "http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf/json",
            "http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf/ogc-process-description",
            "http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf/job-list",
            "http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf/dismiss"
        ]}),
    )
}

async fn openapi() -> Response {
    typed("application/yaml", OPENAPI)
}

fn process_summary() -> Value {
    json!({
        "id": PROCESS_ID,
        "title": "Wet-grip friction of a pavement texture",
        "description": "Penetration then friction of an ERE chain per velocity (Chen, Steinauer & Ueckermann 2011), with Persson's theory beside it",
        "version": wetgrip_core::VERSION,
        "jobControlOptions": ["async-execute", "sync-execute", "dismiss"],
        "outputTransmission": ["value"],
        "links": [{"href": format!("/processes/{PROCESS_ID}"), "rel": "self", "type": "application/json"}]
    })
}

async fn processes() -> Response {
    json_response(
        StatusCode::OK,
        json!({"processes": [process_summary()], "links": [{"href": "/processes", "rel": "self", "type": "application/json"}]}),
    )
}

fn input_descriptions() -> Value {
    let d = JobInputs::default();
    let num = |title: &str, v: Value| json!({"title": title, "schema": {"type": "number", "default": v}, "minOccurs": 0});
    let int = |title: &str, v: Value| json!({"title": title, "schema": {"type": "integer", "default": v}, "minOccurs": 0});
    let boolean = |title: &str, v: bool| json!({"title": title, "schema": {"type": "boolean", "default": v}, "minOccurs": 0});
    json!({
        "profile": {"title": "profile id (POST /profiles)", "schema": {"type": "string"}, "minOccurs": 1},
        "material": {"title": "material id (POST /materials)", "schema": {"type": "string", "default": BUILTIN_MATERIAL}, "minOccurs": 0},
        "velocities_m_s": {"title": "sliding velocities, m/s", "schema": {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0}, "default": d.velocities_m_s}, "minOccurs": 0},
        "temperature_c": num("rubber start temperature, degC", json!(d.temperature_c)),
        "pressure_mpa": num("nominal pressure, MPa", json!(d.pressure_mpa)),
        "elements": int("number of EREs", json!(d.elements)),
        "spacing_um": num("ERE spacing, um", json!(d.spacing_um)),
        "tread_height_mm": num("tread height, mm", json!(d.tread_height_mm)),
        "coupling_length_mm": num("coupling length, mm", json!(d.coupling_length_mm)),
        "road_modulus_gpa": num("road modulus, GPa", json!(d.road_modulus_gpa)),
        "slide_mm": num("sliding distance, mm", json!(d.slide_mm)),
        "windows": int("report windows", json!(d.windows)),
        "penetration_steps": int("penetration load steps", json!(d.penetration_steps)),
        "substeps": int("friction steps per spacing", json!(d.substeps)),
        "profile_offset_mm": num("contact window offset from the crop start, mm", json!(d.profile_offset_mm)),
        "loading_time_s": {"title": "loading time, s (default contact length / velocity)", "schema": {"type": ["number", "null"]}, "minOccurs": 0},
        "thermal": boolean("per-ERE temperature", d.thermal),
        "thermal_layer_mm": {"title": "flash layer, mm (default diffusion length)", "schema": {"type": ["number", "null"]}, "minOccurs": 0},
        "strain": boolean("Kraus strain softening", d.strain),
        "inertia": boolean("node masses (off: quasi-static)", d.inertia),
        "mass_scale": num("factor on the node mass", json!(d.mass_scale)),
        "rho_inf": num("generalized-alpha spectral radius", json!(d.rho_inf)),
        "rim": {"title": "rim control", "schema": {"type": "string", "enum": ["load", "displacement"], "default": "load"}, "minOccurs": 0},
        "periodic": boolean("wrap the profile", d.periodic),
        "persson_q1_max_per_m": num("cap on Persson's q1, rad/m", json!(d.persson_q1_max_per_m)),
        "persson_points_per_decade": int("Persson sweep points per decade", json!(d.persson_points_per_decade)),
        "full_shape": boolean("keep the deformed shape at full resolution", d.full_shape)
    })
}

async fn process(Path(id): Path<String>) -> Result<Response, AppError> {
    if id != PROCESS_ID {
        return Err(AppError::NotFound(format!("process '{id}'")));
    }
    let mut p = process_summary();
    p["inputs"] = input_descriptions();
    p["outputs"] =
        json!({"result": {"title": "the job result document", "schema": {"type": "object"}}});
    Ok(json_response(StatusCode::OK, p))
}
