//! SQLite through sqlx: profiles, materials, jobs and results. Every write
//! that acknowledges something to a client is committed before the reply.

use super::error::AppError;
use serde::Serialize;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
use std::str::FromStr;
use std::time::Duration;

/// Opens (creating if needed) the database at `path` and runs the migrations.
pub async fn open(path: &str) -> Result<SqlitePool, sqlx::Error> {
    let opts = SqliteConnectOptions::from_str(&format!("sqlite://{path}"))?
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Full)
        .busy_timeout(Duration::from_secs(10))
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(8)
        .connect_with(opts)
        .await?;
    sqlx::migrate!("../../migrations").run(&pool).await?;
    Ok(pool)
}

/// Now as RFC 3339 UTC.
pub fn now() -> String {
    time::OffsetDateTime::now_utc()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_default()
}

/// Seconds since the Unix epoch.
pub fn epoch_s() -> i64 {
    time::OffsetDateTime::now_utc().unix_timestamp()
}

/// A stored profile's metadata (not its raw bytes).
#[derive(Debug, Clone, Serialize)]
pub struct ProfileRow {
    /// Id.
    pub id: String,
    /// Name.
    pub name: String,
    /// Format the upload was read as.
    pub format: String,
    /// Unit given with the upload.
    pub unit: Option<String>,
    /// Spacing given with the upload, mm.
    pub spacing_mm: Option<f64>,
    /// Crop start, mm.
    pub crop_start_mm: Option<f64>,
    /// Crop end, mm.
    pub crop_end_mm: Option<f64>,
    /// SHA-256 of the raw upload.
    pub sha256: String,
    /// The texture report (JSON).
    pub metrics: serde_json::Value,
    /// Creation time.
    pub created: String,
}

fn profile_row(r: &sqlx::sqlite::SqliteRow) -> ProfileRow {
    ProfileRow {
        id: r.get("id"),
        name: r.get("name"),
        format: r.get("format"),
        unit: r.get("unit"),
        spacing_mm: r.get("spacing_mm"),
        crop_start_mm: r.get("crop_start_mm"),
        crop_end_mm: r.get("crop_end_mm"),
        sha256: r.get("sha256"),
        metrics: serde_json::from_str(r.get::<&str, _>("metrics"))
            .unwrap_or(serde_json::Value::Null),
        created: r.get("created"),
    }
}

/// Stores a profile.
pub async fn insert_profile(db: &SqlitePool, p: &ProfileRow, raw: &[u8]) -> Result<(), AppError> {
    sqlx::query(
        "INSERT INTO profiles (id, name, format, unit, spacing_mm, crop_start_mm, crop_end_mm, raw, sha256, metrics, created)
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(&p.id)
    .bind(&p.name)
    .bind(&p.format)
    .bind(&p.unit)
    .bind(p.spacing_mm)
    .bind(p.crop_start_mm)
    .bind(p.crop_end_mm)
    .bind(raw)
    .bind(&p.sha256)
    .bind(p.metrics.to_string())
    .bind(&p.created)
    .execute(db)
    .await?;
    Ok(())
}

const PROFILE_COLUMNS: &str =
    "id, name, format, unit, spacing_mm, crop_start_mm, crop_end_mm, sha256, metrics, created";

/// A profile's metadata.
pub async fn get_profile(db: &SqlitePool, id: &str) -> Result<ProfileRow, AppError> {
    let row = sqlx::query(&format!(
        "SELECT {PROFILE_COLUMNS} FROM profiles WHERE id = ?"
    ))
    .bind(id)
    .fetch_optional(db)
    .await?
    .ok_or_else(|| AppError::NotFound(format!("profile '{id}'")))?;
    Ok(profile_row(&row))
}

/// A profile's raw upload.
pub async fn get_profile_raw(db: &SqlitePool, id: &str) -> Result<Vec<u8>, AppError> {
    sqlx::query("SELECT raw FROM profiles WHERE id = ?")
        .bind(id)
        .fetch_optional(db)
        .await?
        .map(|r| r.get::<Vec<u8>, _>("raw"))
        .ok_or_else(|| AppError::NotFound(format!("profile '{id}'")))
}

/// Every profile, newest first.
pub async fn list_profiles(db: &SqlitePool) -> Result<Vec<ProfileRow>, AppError> {
    let rows = sqlx::query(&format!(
        "SELECT {PROFILE_COLUMNS} FROM profiles ORDER BY created DESC, id"
    ))
    .fetch_all(db)
    .await?;
    Ok(rows.iter().map(profile_row).collect())
}

/// Deletes a profile unless a queued or running job uses it.
///
/// Read-then-write, so the transaction starts with `BEGIN IMMEDIATE`: a
/// deferred one that upgrades its read lock fails at once with "database is
/// locked" under concurrent writers instead of waiting out the busy timeout.
pub async fn delete_profile(db: &SqlitePool, id: &str) -> Result<(), AppError> {
    let mut conn = db.acquire().await?;
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let result = async {
        let busy: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM jobs WHERE profile_id = ? AND status IN ('accepted', 'running')",
        )
        .bind(id)
        .fetch_one(&mut *conn)
        .await?;
        if busy > 0 {
            return Err(AppError::Conflict {
                kind: "profile-in-use",
                detail: format!(
                    "profile '{id}' is used by {busy} queued or running job(s); dismiss them first"
                ),
            });
        }
        // Finished jobs keep their results; the foreign key lets go of the profile.
        let r = sqlx::query("DELETE FROM profiles WHERE id = ?")
            .bind(id)
            .execute(&mut *conn)
            .await?;
        if r.rows_affected() == 0 {
            return Err(AppError::NotFound(format!("profile '{id}'")));
        }
        Ok(())
    }
    .await;
    match result {
        Ok(()) => {
            sqlx::query("COMMIT").execute(&mut *conn).await?;
            Ok(())
        }
        Err(e) => {
            sqlx::query("ROLLBACK").execute(&mut *conn).await?;
            Err(e)
        }
    }
}

/// A stored material.
#[derive(Debug, Clone, Serialize)]
pub struct MaterialRow {
    /// Id.
    pub id: String,
    /// Name.
    pub name: String,
    /// The material document.
    pub document: serde_json::Value,
    /// SHA-256 of the canonical document.
    pub sha256: String,
    /// Whether it is the built-in one.
    pub builtin: bool,
    /// Creation time.
    pub created: String,
}

fn material_row(r: &sqlx::sqlite::SqliteRow) -> MaterialRow {
    MaterialRow {
        id: r.get("id"),
        name: r.get("name"),
        document: serde_json::from_str(r.get::<&str, _>("document"))
            .unwrap_or(serde_json::Value::Null),
        sha256: r.get("sha256"),
        builtin: r.get::<i64, _>("builtin") != 0,
        created: r.get("created"),
    }
}

/// Stores a material (or keeps the existing row for the same id).
pub async fn insert_material(db: &SqlitePool, m: &MaterialRow) -> Result<(), AppError> {
    sqlx::query(
        "INSERT INTO materials (id, name, document, sha256, builtin, created) VALUES (?, ?, ?, ?, ?, ?)
         ON CONFLICT (id) DO NOTHING",
    )
    .bind(&m.id)
    .bind(&m.name)
    .bind(m.document.to_string())
    .bind(&m.sha256)
    .bind(m.builtin as i64)
    .bind(&m.created)
    .execute(db)
    .await?;
    Ok(())
}

/// A material.
pub async fn get_material(db: &SqlitePool, id: &str) -> Result<MaterialRow, AppError> {
    let row = sqlx::query(
        "SELECT id, name, document, sha256, builtin, created FROM materials WHERE id = ?",
    )
    .bind(id)
    .fetch_optional(db)
    .await?
    .ok_or_else(|| AppError::NotFound(format!("material '{id}'")))?;
    Ok(material_row(&row))
}

/// Every material, the built-in first.
pub async fn list_materials(db: &SqlitePool) -> Result<Vec<MaterialRow>, AppError> {
    let rows = sqlx::query("SELECT id, name, document, sha256, builtin, created FROM materials ORDER BY builtin DESC, created, id")
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(material_row).collect())
}

/// A job row.
#[derive(Debug, Clone)]
pub struct JobRow {
    /// Id.
    pub id: String,
    /// Process.
    pub process_id: String,
    /// accepted / running / successful / failed / dismissed.
    pub status: String,
    /// Message.
    pub message: Option<String>,
    /// 0-100.
    pub progress: i64,
    /// The execution inputs (JSON).
    pub inputs: serde_json::Value,
    /// Profile id.
    pub profile_id: String,
    /// Material id.
    pub material_id: String,
    /// Times.
    pub created: String,
    /// Start time.
    pub started: Option<String>,
    /// End time.
    pub finished: Option<String>,
    /// Last change.
    pub updated: String,
    /// Attempts made.
    pub attempts: i64,
}

const JOB_COLUMNS: &str =
    "id, process_id, status, message, progress, inputs, profile_id, material_id, created, started, finished, updated, attempts";

fn job_row(r: &sqlx::sqlite::SqliteRow) -> JobRow {
    JobRow {
        id: r.get("id"),
        process_id: r.get("process_id"),
        status: r.get("status"),
        message: r.get("message"),
        progress: r.get("progress"),
        inputs: serde_json::from_str(r.get::<&str, _>("inputs")).unwrap_or(serde_json::Value::Null),
        profile_id: r.get::<Option<String>, _>("profile_id").unwrap_or_default(),
        material_id: r.get("material_id"),
        created: r.get("created"),
        started: r.get("started"),
        finished: r.get("finished"),
        updated: r.get("updated"),
        attempts: r.get("attempts"),
    }
}

/// Queues a job unless `max_queue` jobs already wait.
pub async fn insert_job(db: &SqlitePool, j: &JobRow, max_queue: i64) -> Result<(), AppError> {
    let mut conn = db.acquire().await?;
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let result = async {
        let waiting: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'accepted'")
            .fetch_one(&mut *conn)
            .await?;
        if waiting >= max_queue {
            return Err(AppError::QueueFull(waiting));
        }
        sqlx::query(
            "INSERT INTO jobs (id, process_id, status, progress, inputs, profile_id, material_id, created, updated)
             VALUES (?, ?, 'accepted', 0, ?, ?, ?, ?, ?)",
        )
        .bind(&j.id)
        .bind(&j.process_id)
        .bind(j.inputs.to_string())
        .bind(&j.profile_id)
        .bind(&j.material_id)
        .bind(&j.created)
        .bind(&j.updated)
        .execute(&mut *conn)
        .await?;
        Ok(())
    }
    .await;
    match result {
        Ok(()) => {
            sqlx::query("COMMIT").execute(&mut *conn).await?;
            Ok(())
        }
        Err(e) => {
            sqlx::query("ROLLBACK").execute(&mut *conn).await?;
            Err(e)
        }
    }
}

/// A job.
pub async fn get_job(db: &SqlitePool, id: &str) -> Result<JobRow, AppError> {
    let row = sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
        .bind(id)
        .fetch_optional(db)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("job '{id}'")))?;
    Ok(job_row(&row))
}

/// Jobs, newest first, optionally of some statuses; `limit` from `offset`.
pub async fn list_jobs(
    db: &SqlitePool,
    statuses: &[String],
    limit: i64,
    offset: i64,
) -> Result<Vec<JobRow>, AppError> {
    let filter = if statuses.is_empty() {
        String::new()
    } else {
        format!("WHERE status IN ({})", vec!["?"; statuses.len()].join(", "))
    };
    let sql = format!(
        "SELECT {JOB_COLUMNS} FROM jobs {filter} ORDER BY created DESC, id LIMIT ? OFFSET ?"
    );
    let mut q = sqlx::query(&sql);
    for s in statuses {
        q = q.bind(s);
    }
    let rows = q.bind(limit).bind(offset).fetch_all(db).await?;
    Ok(rows.iter().map(job_row).collect())
}

/// Counts of jobs by status.
pub async fn job_counts(db: &SqlitePool) -> Result<Vec<(String, i64)>, AppError> {
    let rows = sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
        .fetch_all(db)
        .await?;
    Ok(rows.iter().map(|r| (r.get("status"), r.get("n"))).collect())
}

/// Claims the oldest accepted job atomically (BEGIN IMMEDIATE), marking it
/// running with a lease of `lease_s` seconds.
pub async fn claim_job(db: &SqlitePool, lease_s: i64) -> Result<Option<JobRow>, AppError> {
    let mut conn = db.acquire().await?;
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let claimed = async {
        let id: Option<String> =
            sqlx::query_scalar("SELECT id FROM jobs WHERE status = 'accepted' ORDER BY created, id LIMIT 1")
                .fetch_optional(&mut *conn)
                .await?;
        let Some(id) = id else { return Ok::<_, sqlx::Error>(None) };
        let t = now();
        sqlx::query(
            "UPDATE jobs SET status = 'running', started = ?, updated = ?, attempts = attempts + 1, lease_until = ?, message = 'running'
             WHERE id = ?",
        )
        .bind(&t)
        .bind(&t)
        .bind(epoch_s() + lease_s)
        .bind(&id)
        .execute(&mut *conn)
        .await?;
        Ok(Some(id))
    }
    .await;
    match claimed {
        Ok(id) => {
            sqlx::query("COMMIT").execute(&mut *conn).await?;
            match id {
                Some(id) => Ok(Some(get_job(db, &id).await?)),
                None => Ok(None),
            }
        }
        Err(e) => {
            sqlx::query("ROLLBACK").execute(&mut *conn).await.ok();
            Err(e.into())
        }
    }
}

/// Records progress (0-100) and renews the lease.
pub async fn heartbeat(
    db: &SqlitePool,
    id: &str,
    progress: i64,
    message: &str,
    lease_s: i64,
) -> Result<(), AppError> {
    sqlx::query("UPDATE jobs SET progress = ?, message = ?, updated = ?, lease_until = ? WHERE id = ? AND status = 'running'")
        .bind(progress)
        .bind(message)
        .bind(now())
        .bind(epoch_s() + lease_s)
        .bind(id)
        .execute(db)
        .await?;
    Ok(())
}

/// Stores the result and marks the job successful, in one transaction.
pub async fn finish_job(db: &SqlitePool, id: &str, document: &str) -> Result<(), AppError> {
    let mut tx = db.begin().await?;
    sqlx::query("INSERT OR REPLACE INTO results (job_id, document) VALUES (?, ?)")
        .bind(id)
        .bind(document)
        .execute(&mut *tx)
        .await?;
    let t = now();
    sqlx::query(
        "UPDATE jobs SET status = 'successful', progress = 100, message = 'done', finished = ?, updated = ?, lease_until = NULL WHERE id = ?",
    )
    .bind(&t)
    .bind(&t)
    .bind(id)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(())
}

/// Ends a job without a result: `failed` with the reason, or `dismissed`.
pub async fn end_job(
    db: &SqlitePool,
    id: &str,
    status: &str,
    message: &str,
) -> Result<(), AppError> {
    let t = now();
    sqlx::query("UPDATE jobs SET status = ?, message = ?, finished = ?, updated = ?, lease_until = NULL WHERE id = ?")
        .bind(status)
        .bind(message)
        .bind(&t)
        .bind(&t)
        .bind(id)
        .execute(db)
        .await?;
    Ok(())
}

/// Puts a running job back in the queue (shutdown), or fails it when it has
/// used its attempts.
pub async fn requeue_job(
    db: &SqlitePool,
    id: &str,
    max_attempts: i64,
    why: &str,
) -> Result<(), AppError> {
    sqlx::query(
        "UPDATE jobs SET status = CASE WHEN attempts >= ? THEN 'failed' ELSE 'accepted' END,
                         message = CASE WHEN attempts >= ? THEN ? ELSE 'queued again: ' || ? END,
                         progress = 0, updated = ?, lease_until = NULL
         WHERE id = ? AND status = 'running'",
    )
    .bind(max_attempts)
    .bind(max_attempts)
    .bind(format!("failed after {max_attempts} attempts; last: {why}"))
    .bind(why)
    .bind(now())
    .bind(id)
    .execute(db)
    .await?;
    Ok(())
}

/// Jobs left running by a crash or kill (called at start, when no worker of
/// this database is alive): back to the queue, or failed after their
/// attempts. Returns how many moved.
pub async fn recover_running(db: &SqlitePool, max_attempts: i64) -> Result<u64, AppError> {
    let r = sqlx::query(
        "UPDATE jobs SET status = CASE WHEN attempts >= ? THEN 'failed' ELSE 'accepted' END,
                         message = CASE WHEN attempts >= ? THEN 'failed: the worker stopped during every attempt' ELSE 'queued again after an interrupted run' END,
                         progress = 0, updated = ?, lease_until = NULL
         WHERE status = 'running'",
    )
    .bind(max_attempts)
    .bind(max_attempts)
    .bind(now())
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

/// Asks a job to stop: an accepted job is dismissed at once, a running one
/// is flagged (its worker stops it). Returns the status before.
pub async fn request_dismiss(db: &SqlitePool, id: &str) -> Result<String, AppError> {
    let job = get_job(db, id).await?;
    if job.status == "accepted" {
        end_job(db, id, "dismissed", "dismissed before it started").await?;
    } else if job.status == "running" {
        sqlx::query("UPDATE jobs SET cancel_requested = 1, updated = ? WHERE id = ?")
            .bind(now())
            .bind(id)
            .execute(db)
            .await?;
    }
    Ok(job.status)
}

/// Deletes a finished job and its result.
pub async fn delete_job(db: &SqlitePool, id: &str) -> Result<(), AppError> {
    sqlx::query("DELETE FROM jobs WHERE id = ?")
        .bind(id)
        .execute(db)
        .await?;
    Ok(())
}

/// A job's result document.
pub async fn get_result(db: &SqlitePool, id: &str) -> Result<Option<String>, AppError> {
    Ok(
        sqlx::query_scalar("SELECT document FROM results WHERE job_id = ?")
            .bind(id)
            .fetch_optional(db)
            .await?,
    )
}
