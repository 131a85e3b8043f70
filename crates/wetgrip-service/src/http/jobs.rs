//! Jobs (OGC API - Processes): execution, status, the job list, results and
//! their CSV, dismissal, and each job's event stream.

use super::auth::Tenant;
use super::error::AppError;
use super::extract::{integer_text, Body, Page, Query};
use super::{content_type, json_response, located, typed, Shared};
use crate::catalog::{self, parse_inputs};
use crate::state::{AppState, PROCESS_ID};
use crate::store::{self, JobRow, JobStatus};
use axum::extract::{Extension, Path};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::Response;
use axum::routing::{get, post};
use axum::Router;
use serde::Deserialize;
use serde_json::{json, Value};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use wetgrip_core::ResultDocument;

/// Largest job (ERE x arm x step units over all velocities) answered
/// synchronously under `Prefer: respond-sync`; about ten seconds of solver.
const SYNC_WORK_LIMIT: f64 = 5e9;

pub fn router() -> Router<Arc<AppState>> {
    Router::new()
        .route("/processes/{id}/execution", post(execute))
        .route("/jobs", get(list_jobs))
        .route("/jobs/{id}", get(job_status).delete(dismiss))
        .route("/jobs/{id}/results", get(job_results))
        .route("/jobs/{id}/results.csv", get(job_results_csv))
        .route("/jobs/{id}/patches.csv", get(job_patches_csv))
        .route("/jobs/{id}/results.geojson", get(job_results_geojson))
        .route("/jobs/{id}/events", get(job_events))
}

/// A job's OGC statusInfo document.
fn status_info(j: &JobRow) -> Value {
    let mut links =
        vec![json!({"href": format!("/jobs/{}", j.id), "rel": "self", "type": "application/json"})];
    if j.status == JobStatus::Successful {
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
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Body(body): Body,
) -> Result<Response, AppError> {
    if id != PROCESS_ID {
        return Err(AppError::NotFound(format!("process '{id}'")));
    }
    // A body without a media type is what a cross-site form or no-cors
    // fetch sends: refused.
    let ct = content_type(&headers);
    if !ct.starts_with("application/json") {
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
    let stored = parse_inputs(inputs)?;
    // Everything the solver would refuse is refused now, before queueing.
    // An unknown id is an invalid input of this request, not a missing route.
    let as_input = |field: &str| {
        let field = field.to_string();
        move |e: catalog::CatalogError| match AppError::from(e) {
            AppError::NotFound(what) => AppError::Invalid {
                field,
                detail: format!("{what} not found"),
            },
            other => other,
        }
    };
    let profile = catalog::load_profile(&s.db, &s.cpu, Some(&tenant), &stored.profile)
        .await
        .map_err(as_input("inputs.profile"))?;
    let material = catalog::load_material(&s.db, Some(&tenant), &stored.material)
        .await
        .map_err(as_input("inputs.material"))?;
    let (estimate, plan) = catalog::check_submission(
        &profile,
        &material,
        &stored.inputs,
        &s.config.limits,
        s.config.solver_threads,
    )?;
    let units = catalog::new_units(&plan);
    let mut canonical =
        serde_json::to_value(&stored.inputs).map_err(|e| AppError::Internal(e.to_string()))?;
    canonical["profile"] = json!(stored.profile);
    canonical["material"] = json!(stored.material);
    let now = store::now();
    let row = JobRow {
        id: uuid::Uuid::new_v4().to_string(),
        process_id: PROCESS_ID.into(),
        status: JobStatus::Accepted,
        message: None,
        progress: 0,
        inputs: crate::store::Json(canonical),
        profile_id: Some(stored.profile.clone()),
        material_id: stored.material.clone(),
        created: now.clone(),
        started: None,
        finished: None,
        updated: now,
        attempts: 0,
        claim: 0,
        work: estimate.work,
        tenant: tenant.clone(),
    };
    store::insert_job(
        &s.db,
        &row,
        &units,
        s.config.max_queue,
        s.config.tenant_max_work,
    )
    .await?;
    s.wake.notify_one();
    tracing::info!(job = %row.id, profile = %stored.profile, "job accepted");
    let prefer = headers
        .get("prefer")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    // Synchronous execution only for small jobs: a big one would hold the
    // connection for minutes, so it is answered asynchronously instead.
    if prefer.contains("respond-sync") && estimate.work <= SYNC_WORK_LIMIT {
        // Wait for the job (the solver is the worker pool's; this only
        // waits), short of the request's time limit: a job still queued
        // then is answered as an asynchronous one.
        let mut watch = s.events.subscribe();
        let deadline = tokio::time::Instant::now()
            + s.config
                .request_timeout
                .saturating_sub(Duration::from_secs(2));
        while tokio::time::Instant::now() < deadline {
            let j = store::get_job(&s.db, &tenant, &row.id).await?;
            if j.status.is_terminal() {
                let resp = if j.status == JobStatus::Successful {
                    let doc = store::get_result(&s.db, &j.id).await?.unwrap_or_default();
                    typed("application/json", doc)
                } else {
                    json_response(StatusCode::OK, status_info(&j))
                };
                let mut resp = located(resp, &format!("/jobs/{}", j.id));
                resp.headers_mut().insert(
                    "preference-applied",
                    HeaderValue::from_static("respond-sync"),
                );
                return Ok(resp);
            }
            watch.changed(&row.id, Duration::from_millis(500)).await;
        }
    }
    let j = store::get_job(&s.db, &tenant, &row.id).await?;
    let mut resp = located(
        json_response(StatusCode::CREATED, status_info(&j)),
        &format!("/jobs/{}", j.id),
    );
    if prefer.contains("respond-async") {
        resp.headers_mut().insert(
            "preference-applied",
            HeaderValue::from_static("respond-async"),
        );
    }
    Ok(resp)
}

/// `GET /jobs` query.
#[derive(Deserialize)]
struct ListQuery {
    status: Option<String>,
    #[serde(default, deserialize_with = "integer_text")]
    limit: Option<String>,
    #[serde(default, deserialize_with = "integer_text")]
    offset: Option<String>,
}

async fn list_jobs(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Query(q): Query<ListQuery>,
) -> Result<Response, AppError> {
    let statuses = q
        .status
        .as_deref()
        .map(|v| {
            v.split(',')
                .map(|st| {
                    JobStatus::parse(st).ok_or_else(|| AppError::Invalid {
                        field: "status".into(),
                        detail: format!(
                            "'{st}' is not one of accepted, running, successful, failed, dismissed"
                        ),
                    })
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .transpose()?
        .unwrap_or_default();
    let page = Page::parse(q.limit.as_deref(), q.offset.as_deref(), 10)?;
    let jobs = store::list_jobs(&s.db, &tenant, &statuses, page.limit + 1, page.offset).await?;
    let more = jobs.len() as i64 > page.limit;
    let status_q = if statuses.is_empty() {
        String::new()
    } else {
        let names: Vec<&str> = statuses.iter().map(|s| s.as_str()).collect();
        format!("&status={}", names.join(","))
    };
    let list: Vec<Value> = jobs
        .iter()
        .take(page.limit as usize)
        .map(status_info)
        .collect();
    Ok(json_response(
        StatusCode::OK,
        json!({"jobs": list, "links": page.links("/jobs", &status_q, more)}),
    ))
}

async fn job_status(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let j = store::get_job(&s.db, &tenant, &id).await?;
    Ok(json_response(StatusCode::OK, status_info(&j)))
}

/// A successful job's stored result document, as stored.
async fn result_text(s: &AppState, tenant: &str, id: &str, what: &str) -> Result<String, AppError> {
    let j = store::get_job(&s.db, tenant, id).await?;
    if j.status != JobStatus::Successful {
        return Err(AppError::ResultNotReady(format!(
            "job '{id}' is {}; {what} exist once it is successful",
            j.status
        )));
    }
    store::get_result(&s.db, id)
        .await?
        .ok_or_else(|| AppError::ResultNotReady(format!("job '{id}' has no stored result")))
}

/// A successful job's result document, parsed (for plots and CSV).
pub(super) async fn result_document(
    s: &AppState,
    tenant: &str,
    id: &str,
    what: &str,
) -> Result<ResultDocument, AppError> {
    let text = result_text(s, tenant, id, what).await?;
    let id = id.to_string();
    s.cpu
        .run(move || serde_json::from_str(&text))
        .await
        .map_err(|e| AppError::Internal(format!("reading the result of job '{id}': {e}")))?
        .map_err(|e| AppError::Internal(format!("stored result of job '{id}': {e}")))
}

async fn job_results(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    Ok(typed(
        "application/json",
        result_text(&s, &tenant, &id, "results").await?,
    ))
}

/// `GET /jobs/{id}/results.geojson`: the result over its profile's
/// alignment (RFC 7946), a LineString per segment with its figures.
async fn job_results_geojson(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let job = store::get_job(&s.db, &tenant, &id).await?;
    let profile = job.profile_id.clone().ok_or_else(|| {
        AppError::NotFound(format!(
            "the profile of job '{id}' (it was deleted, and its alignment with it)"
        ))
    })?;
    let text = store::get_alignment(&s.db, &tenant, &profile)
        .await?
        .ok_or_else(|| {
            AppError::NotFound(format!(
                "an alignment of profile '{profile}' (PUT /profiles/{profile}/alignment with chainage_m,longitude,latitude rows)"
            ))
        })?;
    let doc = result_document(&s, &tenant, &id, "results.geojson").await?;
    let geo = s
        .cpu
        .run(move || {
            let points: Vec<(f64, f64, f64)> =
                serde_json::from_str(&text).map_err(|e| e.to_string())?;
            wetgrip_core::plots::geojson(&doc, &wetgrip_core::plots::Alignment { points })
        })
        .await
        .map_err(|e| AppError::Internal(format!("writing the GeoJSON: {e}")))?
        .map_err(|detail| AppError::Invalid {
            field: "alignment".into(),
            detail,
        })?;
    Ok(typed("application/geo+json", geo))
}

/// `GET /jobs/{id}/patches.csv`: every patch the result counts.
async fn job_patches_csv(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let doc = result_document(&s, &tenant, &id, "patches").await?;
    let csv = s
        .cpu
        .run(move || wetgrip_core::plots::patches_csv(&doc))
        .await
        .map_err(|e| AppError::Internal(format!("writing the CSV: {e}")))?;
    Ok(typed("text/csv", csv))
}

async fn job_results_csv(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let doc = result_document(&s, &tenant, &id, "plots").await?;
    let csv = s
        .cpu
        .run(move || wetgrip_core::plots::results_csv(&doc))
        .await
        .map_err(|e| AppError::Internal(format!("writing the CSV: {e}")))?;
    Ok(typed("text/csv", csv))
}

/// `DELETE /jobs/{id}`: an accepted or running job is dismissed in one
/// transaction (its running units stop at their next step here, or at
/// their next heartbeat, within a second, on another worker: their claims
/// are void); a finished one is deleted with its result.
async fn dismiss(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let before = store::dismiss(&s.db, &tenant, &id).await?;
    s.events.changed(&id);
    match before {
        JobStatus::Running => {
            // Every unit of it running here stops at its next step.
            if let Some(flags) = s.running.lock().expect("running map").get(&id) {
                for flag in flags {
                    flag.store(true, Ordering::SeqCst);
                }
            }
        }
        JobStatus::Accepted => {}
        _ => {
            store::delete_job(&s.db, &tenant, &id).await?;
            return Ok(json_response(
                StatusCode::OK,
                json!({"jobID": id, "processID": PROCESS_ID, "type": "process", "status": JobStatus::Dismissed, "message": "deleted with its result", "links": []}),
            ));
        }
    }
    let j = store::get_job(&s.db, &tenant, &id).await?;
    Ok(json_response(StatusCode::OK, status_info(&j)))
}

/// Server-sent events of a job's status: the current statusInfo first, then
/// one per change, ending at a terminal status. Event ids are the job's
/// `updated` time, so `Last-Event-ID` resumes without a repeat. Changes
/// arrive through the state's [`crate::events::JobEvents`]; the stream reads
/// the job from the store, which stays the record.
async fn job_events(
    axum::extract::State(s): Shared,
    Extension(Tenant(tenant)): Extension<Tenant>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Sse<impl futures_util::Stream<Item = Result<Event, std::convert::Infallible>>>, AppError>
{
    store::get_job(&s.db, &tenant, &id).await?;
    let last_id = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    struct Cursor {
        state: Arc<AppState>,
        watch: crate::events::JobWatch,
        id: String,
        tenant: String,
        last_id: Option<String>,
        done: bool,
    }
    let start = Cursor {
        watch: s.events.subscribe(),
        state: s,
        id,
        tenant,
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
            let j = store::get_job(&c.state.db, &c.tenant, &c.id).await.ok()?;
            let terminal = j.status.is_terminal();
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
            // A change published by this process wakes the stream at once;
            // the timeout catches writes by any other (recovery at start).
            c.watch.changed(&c.id, Duration::from_millis(1000)).await;
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10))))
}
