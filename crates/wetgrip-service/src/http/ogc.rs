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
use wetgrip_core::job_inputs_schema;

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

/// The execution request's `inputs` object: the profile and material ids
/// and every [`JobInputs`] field, from the struct's derived schema. The
/// `ExecuteInputs` schema of `openapi.yaml` is this (a test keeps it so).
pub fn execute_inputs_schema() -> Value {
    let mut schema = job_inputs_schema();
    let props = schema["properties"]
        .as_object_mut()
        .expect("an object schema");
    props.insert(
        "profile".into(),
        json!({"type": "string", "description": "Profile id (POST /profiles)."}),
    );
    props.insert(
        "material".into(),
        json!({"type": "string", "default": BUILTIN_MATERIAL, "description": "Material id (POST /materials)."}),
    );
    schema["required"] = json!(["profile"]);
    schema
}

/// The OGC process description's inputs: one per property of
/// [`execute_inputs_schema`], titled by its description.
fn input_descriptions() -> Value {
    let schema = execute_inputs_schema();
    let required = &schema["required"];
    let inputs = schema["properties"]
        .as_object()
        .expect("an object schema")
        .iter()
        .map(|(name, prop)| {
            let mut prop = prop.clone();
            let title = prop
                .as_object_mut()
                .and_then(|p| p.remove("description"))
                .unwrap_or_default();
            let needed = required
                .as_array()
                .is_some_and(|r| r.iter().any(|n| n == name));
            (
                name.clone(),
                json!({"title": title, "schema": prop, "minOccurs": if needed { 1 } else { 0 }}),
            )
        })
        .collect();
    Value::Object(inputs)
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

#[cfg(test)]
mod tests;
