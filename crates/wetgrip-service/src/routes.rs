//! The HTTP API: OGC API - Processes Part 1 for the wet-grip process, and
//! the profile and material resources it runs on.

use super::error::AppError;
use super::queue::{load_material, load_profile, parse_inputs};
use super::{store, AppState, BUILTIN_MATERIAL, PROCESS_ID};
use axum::body::Bytes;
use axum::extract::{FromRequest, Path, RawQuery, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use wetgrip_core::Material;
use wetgrip_core::{analyze, read_profile, Format, ReadOptions, TextureSettings, Unit};
use wetgrip_core::{material_sha256, JobInputs};

type Shared = State<Arc<AppState>>;

/// Largest job (ERE x arm x step units over all velocities) answered
/// synchronously under `Prefer: respond-sync`; about ten seconds of solver.
const SYNC_WORK_LIMIT: f64 = 5e9;

/// The body as bytes, with axum's rejections turned into problem details.
pub struct Body(pub Bytes);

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

#[derive(Clone, Copy)]
struct BodyLimit(usize);

fn json_response(status: StatusCode, v: Value) -> Response {
    (
        status,
        [(header::CONTENT_TYPE, "application/json")],
        v.to_string(),
    )
        .into_response()
}

fn percent_decode(s: &str) -> Result<String, AppError> {
    let s = s.replace('+', " ");
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let byte = b
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| {
                    AppError::BadRequest(format!("bad percent-escape in the query: '{s}'"))
                })?;
            out.push(byte);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| AppError::BadRequest("the query is not UTF-8".into()))
}

fn query_map(q: Option<String>) -> Result<HashMap<String, String>, AppError> {
    let mut m = HashMap::new();
    for pair in q.unwrap_or_default().split('&').filter(|s| !s.is_empty()) {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        m.insert(percent_decode(k)?, percent_decode(v)?);
    }
    Ok(m)
}

fn query_f64(q: &HashMap<String, String>, key: &str) -> Result<Option<f64>, AppError> {
    match q.get(key) {
        None => Ok(None),
        Some(v) => v
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .map(Some)
            .ok_or_else(|| AppError::Invalid {
                field: key.into(),
                detail: format!("'{v}' is not a finite number"),
            }),
    }
}

/// The routes.
pub fn router(state: Arc<AppState>) -> Router {
    let limit = state.config.body_limit;
    Router::new()
        .route("/", get(landing))
        .route("/dashboard.js", get(dashboard_js))
        .route("/dashboard.css", get(dashboard_css))
        .route("/conformance", get(conformance))
        .route("/openapi.yaml", get(openapi))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/processes", get(processes))
        .route("/processes/{id}", get(process))
        .route("/processes/{id}/execution", axum::routing::post(execute))
        .route("/jobs", get(list_jobs))
        .route("/jobs/{id}", get(job_status).delete(dismiss))
        .route("/jobs/{id}/results", get(job_results))
        .route("/jobs/{id}/results.csv", get(job_results_csv))
        .route("/jobs/{id}/events", get(job_events))
        .route("/jobs/{id}/plots/{plot}", get(job_plot))
        .route("/profiles/{id}/plots/{plot}", get(profile_plot))
        .route("/materials/{id}/plots/{plot}", get(material_plot))
        .route("/profiles", get(list_profiles).post(upload_profile))
        .route("/profiles/{id}", get(profile).delete(delete_profile))
        .route("/profiles/{id}/data", get(profile_data))
        .route("/profiles/{id}/psd", get(profile_psd))
        .route("/materials", get(list_materials).post(upload_material))
        .route("/materials/{id}", get(material))
        .route("/materials/{id}/master-curve", get(master_curve))
        .fallback(|| async { AppError::NotFound("no such route".into()) })
        .method_not_allowed_fallback(|| async {
            let mut r =
                AppError::BadRequest("method not allowed on this route".into()).into_response();
            *r.status_mut() = StatusCode::METHOD_NOT_ALLOWED;
            r
        })
        .layer(axum::extract::DefaultBodyLimit::max(limit))
        .layer(axum::Extension(BodyLimit(limit)))
        .layer(
            // One line per request at info level.
            tower_http::trace::TraceLayer::new_for_http()
                .make_span_with(
                    tower_http::trace::DefaultMakeSpan::new().level(tracing::Level::INFO),
                )
                .on_response(
                    tower_http::trace::DefaultOnResponse::new().level(tracing::Level::INFO),
                ),
        )
        .with_state(state)
}

const DASHBOARD_HTML: &str = include_str!("dashboard/index.html");
const DASHBOARD_JS: &str = include_str!("dashboard/dashboard.js");
const DASHBOARD_CSS: &str = include_str!("dashboard/dashboard.css");

async fn dashboard_js() -> Response {
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        DASHBOARD_JS,
    )
        .into_response()
}

async fn dashboard_css() -> Response {
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
        DASHBOARD_CSS,
    )
        .into_response()
}

/// The landing page: the dashboard for browsers (`Accept: text/html`), the
/// OGC landing document for API clients.
async fn landing(headers: HeaderMap) -> Response {
    let accept = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if accept.contains("text/html") {
        return (
            StatusCode::OK,
            [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
            DASHBOARD_HTML,
        )
            .into_response();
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
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/yaml")],
        include_str!("../../../openapi.yaml"),
    )
        .into_response()
}

async fn healthz() -> Response {
    json_response(StatusCode::OK, json!({"status": "ok"}))
}

async fn readyz(State(s): Shared) -> Response {
    let db_ok = sqlx::query("SELECT 1").execute(&s.db).await.is_ok();
    let workers = s.workers_alive.load(Ordering::SeqCst);
    let ready = db_ok && workers > 0 && !s.shutting_down.load(Ordering::SeqCst);
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    json_response(
        status,
        json!({"database": db_ok, "workers_alive": workers, "ready": ready}),
    )
}

async fn metrics(State(s): Shared) -> Result<Response, AppError> {
    let counts = store::job_counts(&s.db).await?;
    let mut out = String::from("# HELP wetgrip_jobs Jobs by status.\n# TYPE wetgrip_jobs gauge\n");
    for status in ["accepted", "running", "successful", "failed", "dismissed"] {
        let n = counts.iter().find(|(k, _)| k == status).map_or(0, |c| c.1);
        out.push_str(&format!("wetgrip_jobs{{status=\"{status}\"}} {n}\n"));
    }
    let queued = counts
        .iter()
        .find(|(k, _)| k == "accepted")
        .map_or(0, |c| c.1);
    out.push_str(&format!("# HELP wetgrip_queue_depth Jobs waiting.\n# TYPE wetgrip_queue_depth gauge\nwetgrip_queue_depth {queued}\n"));
    out.push_str(&format!(
        "# HELP wetgrip_solver_seconds_total Wall time spent in the solver.\n# TYPE wetgrip_solver_seconds_total counter\nwetgrip_solver_seconds_total {}\n",
        s.solver_seconds()
    ));
    out.push_str(&format!(
        "# HELP wetgrip_workers_alive Worker tasks alive.\n# TYPE wetgrip_workers_alive gauge\nwetgrip_workers_alive {}\n",
        s.workers_alive.load(Ordering::SeqCst)
    ));
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        out,
    )
        .into_response())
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

fn status_info(j: &store::JobRow) -> Value {
    let mut links =
        vec![json!({"href": format!("/jobs/{}", j.id), "rel": "self", "type": "application/json"})];
    if j.status == "successful" {
        links.push(json!({"href": format!("/jobs/{}/results", j.id), "rel": "http://www.opengis.net/def/rel/ogc/1.0/results", "type": "application/json"}));
    }
    json!({
        "jobID": j.id,
        "processID": j.process_id,
        "type": "process",
        "status": j.status,
        "message": j.message,
        "progress": j.progress,
        "created": j.created,
        "started": j.started,
        "finished": j.finished,
        "updated": j.updated,
        "attempts": j.attempts,
        "links": links
    })
}

async fn execute(
    State(s): Shared,
    Path(id): Path<String>,
    headers: HeaderMap,
    Body(body): Body,
) -> Result<Response, AppError> {
    if id != PROCESS_ID {
        return Err(AppError::NotFound(format!("process '{id}'")));
    }
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if !ct.is_empty() && !ct.starts_with("application/json") {
        return Err(AppError::UnsupportedMediaType(format!(
            "execution requests are application/json, got '{ct}'"
        )));
    }
    let doc: Value = serde_json::from_slice(&body).map_err(|e| {
        AppError::BadRequest(format!(
            "the body is not JSON: {e} (expected {{\"inputs\": {{...}}}})"
        ))
    })?;
    let inputs = doc.get("inputs").ok_or_else(|| AppError::Invalid {
        field: "inputs".into(),
        detail: "an execute request needs an \"inputs\" object".into(),
    })?;
    let stored = parse_inputs(inputs).map_err(|e| {
        let (field, detail) = e.split_once(": ").unwrap_or(("inputs", e.as_str()));
        AppError::Invalid {
            field: field.to_string(),
            detail: detail.to_string(),
        }
    })?;
    // Everything the solver would refuse is refused now, before queueing.
    // An unknown id is an invalid input of this request, not a missing route.
    let as_input = |field: &str| {
        let field = field.to_string();
        move |e: AppError| match e {
            AppError::NotFound(what) => AppError::Invalid {
                field,
                detail: format!("{what} not found"),
            },
            other => other,
        }
    };
    let profile = load_profile(&s, &stored.profile)
        .await
        .map_err(as_input("inputs.profile"))?;
    let material = load_material(&s, &stored.material)
        .await
        .map_err(as_input("inputs.material"))?;
    wetgrip_core::validate(&profile, &material, &stored.inputs).map_err(|e| AppError::Invalid {
        field: format!("inputs.{}", e.field().unwrap_or_default())
            .trim_end_matches('.')
            .to_string(),
        detail: e.to_string(),
    })?;
    let mut canonical =
        serde_json::to_value(&stored.inputs).map_err(|e| AppError::Internal(e.to_string()))?;
    canonical["profile"] = json!(stored.profile);
    canonical["material"] = json!(stored.material);
    let now = store::now();
    let row = store::JobRow {
        id: uuid::Uuid::new_v4().to_string(),
        process_id: PROCESS_ID.into(),
        status: "accepted".into(),
        message: None,
        progress: 0,
        inputs: canonical,
        profile_id: stored.profile.clone(),
        material_id: stored.material.clone(),
        created: now.clone(),
        started: None,
        finished: None,
        updated: now,
        attempts: 0,
    };
    store::insert_job(&s.db, &row, s.config.max_queue).await?;
    s.wake.notify_one();
    tracing::info!(job = %row.id, profile = %stored.profile, "job accepted");
    let prefer = headers
        .get("prefer")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    // Synchronous execution only for small jobs: a big one would hold the
    // connection for minutes, so it is answered asynchronously instead.
    let chain = stored.inputs.chain_settings();
    let work = (chain.elements
        * material.terms().len()
        * (chain.penetration_steps + chain.friction_steps())) as f64
        * stored.inputs.velocities_m_s.len() as f64;
    if prefer.contains("respond-sync") && work <= SYNC_WORK_LIMIT {
        // Wait for the job (the solver is the worker pool's; this only waits).
        loop {
            let j = store::get_job(&s.db, &row.id).await?;
            if matches!(j.status.as_str(), "successful" | "failed" | "dismissed") {
                let mut resp = if j.status == "successful" {
                    let doc = store::get_result(&s.db, &j.id).await?.unwrap_or_default();
                    (
                        StatusCode::OK,
                        [(header::CONTENT_TYPE, "application/json")],
                        doc,
                    )
                        .into_response()
                } else {
                    json_response(StatusCode::OK, status_info(&j))
                };
                resp.headers_mut().insert(
                    "preference-applied",
                    HeaderValue::from_static("respond-sync"),
                );
                resp.headers_mut().insert(
                    header::LOCATION,
                    HeaderValue::from_str(&format!("/jobs/{}", j.id)).unwrap(),
                );
                return Ok(resp);
            }
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
    }
    let j = store::get_job(&s.db, &row.id).await?;
    let mut resp = json_response(StatusCode::CREATED, status_info(&j));
    resp.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&format!("/jobs/{}", j.id)).unwrap(),
    );
    if prefer.contains("respond-async") {
        resp.headers_mut().insert(
            "preference-applied",
            HeaderValue::from_static("respond-async"),
        );
    }
    Ok(resp)
}

async fn list_jobs(State(s): Shared, RawQuery(q): RawQuery) -> Result<Response, AppError> {
    let q = query_map(q)?;
    let statuses: Vec<String> = q
        .get("status")
        .map(|v| v.split(',').map(str::to_string).collect())
        .unwrap_or_default();
    for st in &statuses {
        if !["accepted", "running", "successful", "failed", "dismissed"].contains(&st.as_str()) {
            return Err(AppError::Invalid {
                field: "status".into(),
                detail: format!(
                    "'{st}' is not one of accepted, running, successful, failed, dismissed"
                ),
            });
        }
    }
    let parse_int = |k: &str, d: i64, max: i64| -> Result<i64, AppError> {
        match q.get(k) {
            None => Ok(d),
            Some(v) => v
                .parse::<i64>()
                .ok()
                .filter(|n| (0..=max).contains(n))
                .ok_or_else(|| AppError::Invalid {
                    field: k.into(),
                    detail: format!("must be an integer from 0 to {max}, got '{v}'"),
                }),
        }
    };
    let limit = parse_int("limit", 10, 10_000)?.max(1);
    let offset = parse_int("offset", 0, i64::MAX)?;
    let jobs = store::list_jobs(&s.db, &statuses, limit + 1, offset).await?;
    let more = jobs.len() as i64 > limit;
    let status_q = if statuses.is_empty() {
        String::new()
    } else {
        format!("&status={}", statuses.join(","))
    };
    let mut links = vec![
        json!({"href": format!("/jobs?limit={limit}&offset={offset}{status_q}"), "rel": "self", "type": "application/json"}),
    ];
    if more {
        links.push(json!({"href": format!("/jobs?limit={limit}&offset={}{status_q}", offset + limit), "rel": "next", "type": "application/json"}));
    }
    let list: Vec<Value> = jobs.iter().take(limit as usize).map(status_info).collect();
    Ok(json_response(
        StatusCode::OK,
        json!({"jobs": list, "links": links}),
    ))
}

async fn job_status(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    let j = store::get_job(&s.db, &id).await?;
    Ok(json_response(StatusCode::OK, status_info(&j)))
}

async fn job_results(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    let j = store::get_job(&s.db, &id).await?;
    if j.status != "successful" {
        return Err(AppError::ResultNotReady(format!(
            "job '{id}' is {}; results exist once it is successful",
            j.status
        )));
    }
    let doc = store::get_result(&s.db, &id)
        .await?
        .ok_or_else(|| AppError::ResultNotReady(format!("job '{id}' has no stored result")))?;
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        doc,
    )
        .into_response())
}

async fn dismiss(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    let before = store::request_dismiss(&s.db, &id).await?;
    match before.as_str() {
        "running" => {
            if let Some(flag) = s.running.lock().expect("running map").get(&id) {
                flag.store(true, Ordering::SeqCst);
            }
            // The worker stops the solver at its next check (a few hundred
            // steps) and records the dismissal; wait for it briefly.
            for _ in 0..50 {
                let j = store::get_job(&s.db, &id).await?;
                if j.status != "running" {
                    break;
                }
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
        }
        "accepted" => {}
        _ => store::delete_job(&s.db, &id).await?,
    }
    match store::get_job(&s.db, &id).await {
        Ok(j) => Ok(json_response(StatusCode::OK, status_info(&j))),
        Err(AppError::NotFound(_)) => Ok(json_response(
            StatusCode::OK,
            json!({"jobID": id, "processID": PROCESS_ID, "type": "process", "status": "dismissed", "message": "deleted with its result", "links": []}),
        )),
        Err(e) => Err(e),
    }
}

fn profile_doc(p: &store::ProfileRow) -> Value {
    let mut v = serde_json::to_value(p).unwrap_or_default();
    v["links"] = json!([
        {"href": format!("/profiles/{}", p.id), "rel": "self", "type": "application/json"},
        {"href": format!("/profiles/{}/data", p.id), "rel": "data", "type": "text/csv"},
        {"href": format!("/profiles/{}/psd", p.id), "rel": "psd", "type": "application/json"}
    ]);
    v
}

async fn upload_profile(State(s): Shared, req: Request) -> Result<Response, AppError> {
    let q = query_map(req.uri().query().map(str::to_string))?;
    let ct = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase();
    let (bytes, filename) = if ct.starts_with("multipart/form-data") {
        multipart_file(req, &s).await?
    } else if ct.is_empty()
        || ct.starts_with("text/csv")
        || ct.starts_with("application/json")
        || ct.starts_with("text/plain")
        || ct.starts_with("application/octet-stream")
    {
        let Body(body) = Body::from_request(req, &s).await?;
        (body.to_vec(), None)
    } else {
        return Err(AppError::UnsupportedMediaType(format!(
            "profiles are text/csv, application/json, text/plain (CAPTIF, ERD) or multipart/form-data; got '{ct}'"
        )));
    };
    let unit = match q.get("unit") {
        Some(u) => Some(Unit::parse(u).ok_or_else(|| AppError::Invalid {
            field: "unit".into(),
            detail: format!("'{u}' is not one of {}", Unit::ALLOWED),
        })?),
        None => None,
    };
    let format = match q.get("format") {
        Some(f) => Some(Format::parse(f).ok_or_else(|| AppError::Invalid {
            field: "format".into(),
            detail: format!("'{f}' is not one of csv, json, captif, erd"),
        })?),
        None if ct.starts_with("text/csv") => Some(Format::Csv),
        None if ct.starts_with("application/json") => Some(Format::Json),
        None => None,
    };
    let spacing_mm = query_f64(&q, "spacing_mm")?;
    let crop_start_mm = query_f64(&q, "crop_start_mm")?;
    let crop_end_mm = query_f64(&q, "crop_end_mm")?;
    let opts = ReadOptions {
        format,
        unit,
        spacing_m: spacing_mm.map(|v| v / 1e3),
        channel: None,
    };
    let profile = read_profile(&bytes, &opts).map_err(|e| AppError::Invalid {
        field: "body".into(),
        detail: e.to_string(),
    })?;
    let text = std::str::from_utf8(&bytes).unwrap_or("");
    let detected = format.unwrap_or_else(|| wetgrip_core::detect_format(text));
    let mut settings = TextureSettings {
        crop_start_m: crop_start_mm.map(|v| v / 1e3),
        crop_end_m: crop_end_mm.map(|v| v / 1e3),
        ..Default::default()
    };
    if let Some(a) = query_f64(&q, "spike_alpha")? {
        settings.mpd.spike_alpha = a;
    }
    let metrics = analyze(&profile, &settings).map_err(|e| {
        let field = match &e {
            wetgrip_core::TextureError::Invalid { field, .. } => field.clone(),
            _ => "body".into(),
        };
        AppError::Invalid {
            field,
            detail: e.to_string(),
        }
    })?;
    let report = metrics.report(&settings);
    let name = q
        .get("name")
        .cloned()
        .or(filename)
        .unwrap_or_else(|| "profile".into());
    let row = store::ProfileRow {
        id: uuid::Uuid::new_v4().to_string(),
        name,
        format: serde_json::to_value(detected)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default(),
        unit: q.get("unit").cloned(),
        spacing_mm,
        crop_start_mm,
        crop_end_mm,
        sha256: Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect(),
        metrics: serde_json::to_value(report).map_err(|e| AppError::Internal(e.to_string()))?,
        created: store::now(),
    };
    store::insert_profile(&s.db, &row, &bytes).await?;
    tracing::info!(profile = %row.id, samples = profile.len(), "profile stored");
    let mut resp = json_response(StatusCode::CREATED, profile_doc(&row));
    resp.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&format!("/profiles/{}", row.id)).unwrap(),
    );
    Ok(resp)
}

/// The first file part (or the part named `file`) of a multipart/form-data body.
async fn multipart_file(
    req: Request,
    s: &Arc<AppState>,
) -> Result<(Vec<u8>, Option<String>), AppError> {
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
            return Ok((data.to_vec(), filename));
        }
    }
    Err(AppError::Invalid {
        field: "file".into(),
        detail: "the multipart body has no file part".into(),
    })
}

async fn list_profiles(State(s): Shared) -> Result<Response, AppError> {
    let list: Vec<Value> = store::list_profiles(&s.db)
        .await?
        .iter()
        .map(profile_doc)
        .collect();
    Ok(json_response(StatusCode::OK, json!({"profiles": list})))
}

async fn profile(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    Ok(json_response(
        StatusCode::OK,
        profile_doc(&store::get_profile(&s.db, &id).await?),
    ))
}

async fn delete_profile(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    store::delete_profile(&s.db, &id).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn profile_data(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    let p = load_profile(&s, &id).await?;
    let mut csv = String::from("distance_mm,height_mm\n");
    for (x, h) in p.prepared.x_m.iter().zip(&p.prepared.h_m) {
        csv.push_str(&format!("{},{}\n", x * 1e3, h * 1e3));
    }
    Ok((StatusCode::OK, [(header::CONTENT_TYPE, "text/csv")], csv).into_response())
}

async fn profile_psd(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    let p = load_profile(&s, &id).await?;
    let b = wetgrip_core::binned_spectrum(&p.prepared, 10).map_err(|e| AppError::Invalid {
        field: "profile".into(),
        detail: e.to_string(),
    })?;
    let fit = wetgrip_core::fit_hurst(&b, 0.5e-3, 50e-3).ok();
    Ok(json_response(
        StatusCode::OK,
        json!({"q_per_m": b.q_per_m, "c1d_m3": b.c1d_m3, "counts": b.counts, "hurst": fit.as_ref().map(|f| f.hurst), "hurst_fit": fit}),
    ))
}

fn material_doc(m: &store::MaterialRow) -> Value {
    let mut v = serde_json::to_value(m).unwrap_or_default();
    v["links"] = json!([
        {"href": format!("/materials/{}", m.id), "rel": "self", "type": "application/json"},
        {"href": format!("/materials/{}/master-curve", m.id), "rel": "master-curve", "type": "application/json"}
    ]);
    v
}

async fn upload_material(
    State(s): Shared,
    headers: HeaderMap,
    Body(body): Body,
) -> Result<Response, AppError> {
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if !ct.is_empty() && !ct.starts_with("application/json") {
        return Err(AppError::UnsupportedMediaType(format!(
            "materials are application/json, got '{ct}'"
        )));
    }
    let text = std::str::from_utf8(&body)
        .map_err(|_| AppError::BadRequest("the body is not UTF-8".into()))?;
    let m = Material::from_json_str(text).map_err(|e| match e {
        wetgrip_core::MaterialError::Invalid { field, message } => AppError::Invalid {
            field,
            detail: message,
        },
        wetgrip_core::MaterialError::Json { .. } => AppError::BadRequest(e.to_string()),
        other => AppError::Invalid {
            field: "body".into(),
            detail: other.to_string(),
        },
    })?;
    let row = store::MaterialRow {
        id: uuid::Uuid::new_v4().to_string(),
        name: m.name().into(),
        document: serde_json::to_value(m.doc()).map_err(|e| AppError::Internal(e.to_string()))?,
        sha256: material_sha256(&m),
        builtin: false,
        created: store::now(),
    };
    store::insert_material(&s.db, &row).await?;
    let mut resp = json_response(StatusCode::CREATED, material_doc(&row));
    resp.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&format!("/materials/{}", row.id)).unwrap(),
    );
    Ok(resp)
}

async fn list_materials(State(s): Shared) -> Result<Response, AppError> {
    let list: Vec<Value> = store::list_materials(&s.db)
        .await?
        .iter()
        .map(material_doc)
        .collect();
    Ok(json_response(StatusCode::OK, json!({"materials": list})))
}

async fn material(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    Ok(json_response(
        StatusCode::OK,
        material_doc(&store::get_material(&s.db, &id).await?),
    ))
}

async fn master_curve(
    State(s): Shared,
    Path(id): Path<String>,
    RawQuery(q): RawQuery,
) -> Result<Response, AppError> {
    let q = query_map(q)?;
    let t_c = query_f64(&q, "temperature_c")?.unwrap_or(20.0);
    let m = load_material(&s, &id).await?;
    let curve = m
        .master_curve(t_c + 273.15, 1e-2, 1e10, 4)
        .map_err(|e| AppError::Invalid {
            field: "temperature_c".into(),
            detail: e.to_string(),
        })?;
    Ok(json_response(
        StatusCode::OK,
        json!({"material": id, "temperature_c": t_c, "points": curve}),
    ))
}

async fn result_document(s: &AppState, id: &str) -> Result<wetgrip_core::ResultDocument, AppError> {
    let j = store::get_job(&s.db, id).await?;
    if j.status != "successful" {
        return Err(AppError::ResultNotReady(format!(
            "job '{id}' is {}; plots exist once it is successful",
            j.status
        )));
    }
    let text = store::get_result(&s.db, id)
        .await?
        .ok_or_else(|| AppError::ResultNotReady(format!("job '{id}' has no stored result")))?;
    serde_json::from_str(&text)
        .map_err(|e| AppError::Internal(format!("stored result of job '{id}': {e}")))
}

fn svg(body: String) -> Response {
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "image/svg+xml")],
        body,
    )
        .into_response()
}

fn plot_error(e: wetgrip_core::plots::PlotError) -> AppError {
    AppError::Internal(e.to_string())
}

async fn job_results_csv(State(s): Shared, Path(id): Path<String>) -> Result<Response, AppError> {
    let doc = result_document(&s, &id).await?;
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/csv")],
        wetgrip_core::plots::results_csv(&doc),
    )
        .into_response())
}

async fn job_plot(
    State(s): Shared,
    Path((id, plot)): Path<(String, String)>,
    RawQuery(q): RawQuery,
) -> Result<Response, AppError> {
    let q = query_map(q)?;
    let known = [
        "convergence.svg",
        "friction.svg",
        "penetration.svg",
        "shape.svg",
    ];
    if !known.contains(&plot.as_str()) {
        return Err(AppError::NotFound(format!(
            "plot '{plot}' (there are {})",
            known.join(", ")
        )));
    }
    let doc = result_document(&s, &id).await?;
    let out = match plot.as_str() {
        "convergence.svg" => wetgrip_core::plots::convergence(&doc),
        "friction.svg" => wetgrip_core::plots::friction(&doc),
        "penetration.svg" => wetgrip_core::plots::penetration(&doc),
        _ => {
            let v = query_f64(&q, "velocity")?
                .or_else(|| doc.results.first().map(|r| r.velocity_m_s))
                .unwrap_or(1.0);
            wetgrip_core::plots::shape(&doc, v)
        }
    };
    Ok(svg(out.map_err(plot_error)?))
}

async fn profile_plot(
    State(s): Shared,
    Path((id, plot)): Path<(String, String)>,
) -> Result<Response, AppError> {
    if plot != "profile.svg" && plot != "psd.svg" {
        return Err(AppError::NotFound(format!(
            "plot '{plot}' (there are profile.svg, psd.svg)"
        )));
    }
    let p = load_profile(&s, &id).await?;
    if plot == "profile.svg" {
        let x: Vec<f64> = p.prepared.x_m.iter().map(|v| v * 1e3).collect();
        let h: Vec<f64> = p.prepared.h_m.iter().map(|v| v * 1e3).collect();
        return Ok(svg(
            wetgrip_core::plots::profile(&x, &h, &p.name).map_err(plot_error)?
        ));
    }
    let b = wetgrip_core::binned_spectrum(&p.prepared, 10).map_err(|e| AppError::Invalid {
        field: "profile".into(),
        detail: e.to_string(),
    })?;
    let fit = wetgrip_core::fit_hurst(&b, 0.5e-3, 50e-3).ok();
    Ok(svg(
        wetgrip_core::plots::psd(&b, fit.as_ref()).map_err(plot_error)?
    ))
}

async fn material_plot(
    State(s): Shared,
    Path((id, plot)): Path<(String, String)>,
    RawQuery(q): RawQuery,
) -> Result<Response, AppError> {
    if plot != "master-curve.svg" {
        return Err(AppError::NotFound(format!(
            "plot '{plot}' (there is master-curve.svg)"
        )));
    }
    let q = query_map(q)?;
    let t_c = query_f64(&q, "temperature_c")?.unwrap_or(20.0);
    let m = load_material(&s, &id).await?;
    let curve = m
        .master_curve(t_c + 273.15, 1e-2, 1e10, 4)
        .map_err(|e| AppError::Invalid {
            field: "temperature_c".into(),
            detail: e.to_string(),
        })?;
    Ok(svg(wetgrip_core::plots::master_curve(
        &curve,
        m.name(),
        t_c,
    )
    .map_err(plot_error)?))
}

/// Server-sent events of a job's status: the current statusInfo first, then
/// one per change, ending at a terminal status. Event ids are the job's
/// `updated` time, so `Last-Event-ID` resumes without a repeat.
async fn job_events(
    State(s): Shared,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<
    axum::response::sse::Sse<
        impl futures_util::Stream<Item = Result<axum::response::sse::Event, std::convert::Infallible>>,
    >,
    AppError,
> {
    use axum::response::sse::{Event, KeepAlive, Sse};
    store::get_job(&s.db, &id).await?;
    let last_id = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    struct Cursor {
        state: Arc<AppState>,
        id: String,
        last_id: Option<String>,
        done: bool,
    }
    let start = Cursor {
        state: s.clone(),
        id,
        last_id,
        done: false,
    };
    let stream = futures_util::stream::unfold(start, |mut c| async move {
        if c.done {
            return None;
        }
        loop {
            if c.state.shutting_down.load(Ordering::SeqCst) {
                return None;
            }
            let j = store::get_job(&c.state.db, &c.id).await.ok()?;
            let terminal = matches!(j.status.as_str(), "successful" | "failed" | "dismissed");
            if c.last_id.as_deref() != Some(j.updated.as_str()) {
                c.last_id = Some(j.updated.clone());
                c.done = terminal;
                let ev = Event::default()
                    .id(j.updated.clone())
                    .event("status")
                    .data(status_info(&j).to_string());
                return Some((Ok(ev), c));
            }
            if terminal {
                return None;
            }
            tokio::time::sleep(std::time::Duration::from_millis(250)).await;
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(std::time::Duration::from_secs(10))))
}
