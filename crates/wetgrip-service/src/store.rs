//! SQLite through sqlx: profiles, materials, jobs and results. Every write
//! that acknowledges something to a client is committed before the reply.
//! The store knows rows, not HTTP: its errors are [`StoreError`], which the
//! HTTP layer maps to problem details.

use serde::{Deserialize, Serialize};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::types::Json;
use sqlx::SqlitePool;
use std::str::FromStr;
use std::time::Duration;

/// The store layer's one error type.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// No row with that id.
    #[error("{0} not found")]
    NotFound(String),
    /// A profile that queued or running jobs still use.
    #[error("profile '{id}' is used by {jobs} queued or running job(s); dismiss them first")]
    ProfileInUse {
        /// The profile.
        id: String,
        /// How many jobs use it.
        jobs: i64,
    },
    /// `max_queue` jobs already wait.
    #[error("the job queue is full ({0} jobs waiting); retry later")]
    QueueFull(i64),
    /// The database failed.
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
}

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

/// Where a job is in its life (OGC API - Processes statusCode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum JobStatus {
    /// Queued.
    Accepted,
    /// Claimed by a worker.
    Running,
    /// Finished with a result.
    Successful,
    /// Finished without one; the message says why.
    Failed,
    /// Stopped by its owner.
    Dismissed,
}

impl JobStatus {
    /// Every status, in the order of a job's life.
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Accepted,
        JobStatus::Running,
        JobStatus::Successful,
        JobStatus::Failed,
        JobStatus::Dismissed,
    ];

    /// The status as the API and the database spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Accepted => "accepted",
            JobStatus::Running => "running",
            JobStatus::Successful => "successful",
            JobStatus::Failed => "failed",
            JobStatus::Dismissed => "dismissed",
        }
    }

    /// The status spelled `s`, if it is one.
    pub fn parse(s: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|st| st.as_str() == s)
    }

    /// True once the job can change no more.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Successful | JobStatus::Failed | JobStatus::Dismissed
        )
    }
}

impl std::fmt::Display for JobStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A stored profile's metadata (not its raw bytes nor its samples).
#[derive(Debug, Clone, Serialize, sqlx::FromRow)]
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
    /// The texture report.
    pub metrics: Json<serde_json::Value>,
    /// Creation time.
    pub created: String,
}

/// What an upload is prepared into once, for jobs, plots and data routes.
#[derive(Debug, Clone)]
pub struct PreparedRow {
    /// The prepared samples, x and h in m interleaved as little-endian f64.
    pub samples: Vec<u8>,
    /// Dropouts interpolated.
    pub dropouts: i64,
    /// SHA-256 of the cropped samples (the result's `profile_sha256`).
    pub cropped_sha256: String,
    /// The binned spectrum and its Hurst fit, the PSD route's JSON document
    /// as served, or null when the profile has none.
    pub spectrum: Option<String>,
    /// Why there is no spectrum.
    pub spectrum_error: Option<String>,
}

const PROFILE_COLUMNS: &str =
    "id, name, format, unit, spacing_mm, crop_start_mm, crop_end_mm, sha256, metrics, created";

/// Stores a profile with its raw upload and what it was prepared into.
pub async fn insert_profile(
    db: &SqlitePool,
    p: &ProfileRow,
    raw: &[u8],
    prepared: &PreparedRow,
) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO profiles (id, name, format, unit, spacing_mm, crop_start_mm, crop_end_mm, raw, sha256, metrics, created,
                               samples, dropouts, cropped_sha256, spectrum, spectrum_error)
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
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
    .bind(&p.metrics)
    .bind(&p.created)
    .bind(&prepared.samples)
    .bind(prepared.dropouts)
    .bind(&prepared.cropped_sha256)
    .bind(&prepared.spectrum)
    .bind(&prepared.spectrum_error)
    .execute(db)
    .await?;
    Ok(())
}

/// A profile's metadata.
pub async fn get_profile(db: &SqlitePool, id: &str) -> Result<ProfileRow, StoreError> {
    sqlx::query_as(&format!(
        "SELECT {PROFILE_COLUMNS} FROM profiles WHERE id = ?"
    ))
    .bind(id)
    .fetch_optional(db)
    .await?
    .ok_or_else(|| StoreError::NotFound(format!("profile '{id}'")))
}

/// A profile's prepared samples and spectrum; `None` for a row stored
/// before they were kept (see [`profiles_without_samples`]).
pub async fn get_prepared(db: &SqlitePool, id: &str) -> Result<Option<PreparedRow>, StoreError> {
    type Row = (Option<Vec<u8>>, i64, String, Option<String>, Option<String>);
    let row: Option<Row> = sqlx::query_as(
        "SELECT samples, dropouts, cropped_sha256, spectrum, spectrum_error FROM profiles WHERE id = ?",
    )
    .bind(id)
    .fetch_optional(db)
    .await?;
    let (samples, dropouts, cropped_sha256, spectrum, spectrum_error) =
        row.ok_or_else(|| StoreError::NotFound(format!("profile '{id}'")))?;
    Ok(samples.map(|samples| PreparedRow {
        samples,
        dropouts,
        cropped_sha256,
        spectrum,
        spectrum_error,
    }))
}

/// A profile's spectrum document and the reason it has none, without its
/// samples (the PSD routes need not read a large profile); `None` for a row
/// stored before they were kept.
pub async fn get_spectrum(
    db: &SqlitePool,
    id: &str,
) -> Result<Option<(Option<String>, Option<String>)>, StoreError> {
    let row: Option<(bool, Option<String>, Option<String>)> = sqlx::query_as(
        "SELECT samples IS NOT NULL, spectrum, spectrum_error FROM profiles WHERE id = ?",
    )
    .bind(id)
    .fetch_optional(db)
    .await?;
    let (prepared, spectrum, error) =
        row.ok_or_else(|| StoreError::NotFound(format!("profile '{id}'")))?;
    Ok(prepared.then_some((spectrum, error)))
}

/// Ids of profiles stored before their samples were kept.
pub async fn profiles_without_samples(db: &SqlitePool) -> Result<Vec<String>, StoreError> {
    Ok(
        sqlx::query_scalar("SELECT id FROM profiles WHERE samples IS NULL ORDER BY id")
            .fetch_all(db)
            .await?,
    )
}

/// Fills in an older row's prepared samples and spectrum.
pub async fn set_prepared(db: &SqlitePool, id: &str, p: &PreparedRow) -> Result<(), StoreError> {
    sqlx::query(
        "UPDATE profiles SET samples = ?, dropouts = ?, cropped_sha256 = ?, spectrum = ?, spectrum_error = ? WHERE id = ?",
    )
    .bind(&p.samples)
    .bind(p.dropouts)
    .bind(&p.cropped_sha256)
    .bind(&p.spectrum)
    .bind(&p.spectrum_error)
    .bind(id)
    .execute(db)
    .await?;
    Ok(())
}

/// A profile's raw upload.
pub async fn get_profile_raw(db: &SqlitePool, id: &str) -> Result<Vec<u8>, StoreError> {
    sqlx::query_scalar("SELECT raw FROM profiles WHERE id = ?")
        .bind(id)
        .fetch_optional(db)
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("profile '{id}'")))
}

/// Every profile, newest first.
pub async fn list_profiles(db: &SqlitePool) -> Result<Vec<ProfileRow>, StoreError> {
    Ok(sqlx::query_as(&format!(
        "SELECT {PROFILE_COLUMNS} FROM profiles ORDER BY created DESC, id"
    ))
    .fetch_all(db)
    .await?)
}

/// Deletes a profile unless a queued or running job uses it.
///
/// Read-then-write, so the transaction starts with `BEGIN IMMEDIATE`: a
/// deferred one that upgrades its read lock fails at once with "database is
/// locked" under concurrent writers instead of waiting out the busy timeout.
pub async fn delete_profile(db: &SqlitePool, id: &str) -> Result<(), StoreError> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    let busy: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM jobs WHERE profile_id = ? AND status IN ('accepted', 'running')",
    )
    .bind(id)
    .fetch_one(&mut *tx)
    .await?;
    if busy > 0 {
        return Err(StoreError::ProfileInUse {
            id: id.to_string(),
            jobs: busy,
        });
    }
    // Finished jobs keep their results; the foreign key lets go of the profile.
    let r = sqlx::query("DELETE FROM profiles WHERE id = ?")
        .bind(id)
        .execute(&mut *tx)
        .await?;
    if r.rows_affected() == 0 {
        return Err(StoreError::NotFound(format!("profile '{id}'")));
    }
    tx.commit().await?;
    Ok(())
}

/// A stored material.
#[derive(Debug, Clone, Serialize, sqlx::FromRow)]
pub struct MaterialRow {
    /// Id.
    pub id: String,
    /// Name.
    pub name: String,
    /// The material document.
    pub document: Json<serde_json::Value>,
    /// SHA-256 of the canonical document.
    pub sha256: String,
    /// Whether it is the built-in one.
    pub builtin: bool,
    /// Creation time.
    pub created: String,
}

const MATERIAL_COLUMNS: &str = "id, name, document, sha256, builtin, created";

/// Stores a material (or keeps the existing row for the same id).
pub async fn insert_material(db: &SqlitePool, m: &MaterialRow) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO materials (id, name, document, sha256, builtin, created) VALUES (?, ?, ?, ?, ?, ?)
         ON CONFLICT (id) DO NOTHING",
    )
    .bind(&m.id)
    .bind(&m.name)
    .bind(&m.document)
    .bind(&m.sha256)
    .bind(m.builtin)
    .bind(&m.created)
    .execute(db)
    .await?;
    Ok(())
}

/// A material.
pub async fn get_material(db: &SqlitePool, id: &str) -> Result<MaterialRow, StoreError> {
    sqlx::query_as(&format!(
        "SELECT {MATERIAL_COLUMNS} FROM materials WHERE id = ?"
    ))
    .bind(id)
    .fetch_optional(db)
    .await?
    .ok_or_else(|| StoreError::NotFound(format!("material '{id}'")))
}

/// Every material, the built-in first.
pub async fn list_materials(db: &SqlitePool) -> Result<Vec<MaterialRow>, StoreError> {
    Ok(sqlx::query_as(&format!(
        "SELECT {MATERIAL_COLUMNS} FROM materials ORDER BY builtin DESC, created, id"
    ))
    .fetch_all(db)
    .await?)
}

/// A job row.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct JobRow {
    /// Id.
    pub id: String,
    /// Process.
    pub process_id: String,
    /// Where the job is.
    pub status: JobStatus,
    /// Message.
    pub message: Option<String>,
    /// 0-100.
    pub progress: i64,
    /// The execution inputs.
    pub inputs: Json<serde_json::Value>,
    /// Profile id (null once the profile of a finished job is deleted).
    pub profile_id: Option<String>,
    /// Material id.
    pub material_id: String,
    /// Creation time.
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

/// Queues a job unless `max_queue` jobs already wait.
pub async fn insert_job(db: &SqlitePool, j: &JobRow, max_queue: i64) -> Result<(), StoreError> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    let waiting: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = ?")
        .bind(JobStatus::Accepted)
        .fetch_one(&mut *tx)
        .await?;
    if waiting >= max_queue {
        return Err(StoreError::QueueFull(waiting));
    }
    sqlx::query(
        "INSERT INTO jobs (id, process_id, status, progress, inputs, profile_id, material_id, created, updated)
         VALUES (?, ?, ?, 0, ?, ?, ?, ?, ?)",
    )
    .bind(&j.id)
    .bind(&j.process_id)
    .bind(JobStatus::Accepted)
    .bind(&j.inputs)
    .bind(&j.profile_id)
    .bind(&j.material_id)
    .bind(&j.created)
    .bind(&j.updated)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(())
}

/// A job.
pub async fn get_job(db: &SqlitePool, id: &str) -> Result<JobRow, StoreError> {
    sqlx::query_as(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?"))
        .bind(id)
        .fetch_optional(db)
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("job '{id}'")))
}

/// Jobs, newest first, optionally of some statuses; `limit` from `offset`.
pub async fn list_jobs(
    db: &SqlitePool,
    statuses: &[JobStatus],
    limit: i64,
    offset: i64,
) -> Result<Vec<JobRow>, StoreError> {
    let filter = if statuses.is_empty() {
        String::new()
    } else {
        format!("WHERE status IN ({})", vec!["?"; statuses.len()].join(", "))
    };
    let sql = format!(
        "SELECT {JOB_COLUMNS} FROM jobs {filter} ORDER BY created DESC, id LIMIT ? OFFSET ?"
    );
    let mut q = sqlx::query_as(&sql);
    for s in statuses {
        q = q.bind(*s);
    }
    Ok(q.bind(limit).bind(offset).fetch_all(db).await?)
}

/// Counts of jobs by status.
pub async fn job_counts(db: &SqlitePool) -> Result<Vec<(JobStatus, i64)>, StoreError> {
    Ok(
        sqlx::query_as("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            .fetch_all(db)
            .await?,
    )
}

/// Claims the oldest accepted job atomically (BEGIN IMMEDIATE), marking it
/// running with a lease of `lease_s` seconds.
pub async fn claim_job(db: &SqlitePool, lease_s: i64) -> Result<Option<JobRow>, StoreError> {
    let mut tx = db.begin_with("BEGIN IMMEDIATE").await?;
    let id: Option<String> =
        sqlx::query_scalar("SELECT id FROM jobs WHERE status = ? ORDER BY created, id LIMIT 1")
            .bind(JobStatus::Accepted)
            .fetch_optional(&mut *tx)
            .await?;
    let Some(id) = id else {
        tx.commit().await?;
        return Ok(None);
    };
    let t = now();
    sqlx::query(
        "UPDATE jobs SET status = ?, started = ?, updated = ?, attempts = attempts + 1, lease_until = ?, message = 'running'
         WHERE id = ?",
    )
    .bind(JobStatus::Running)
    .bind(&t)
    .bind(&t)
    .bind(epoch_s() + lease_s)
    .bind(&id)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(Some(get_job(db, &id).await?))
}

/// Records progress (0-100) and renews the lease.
pub async fn heartbeat(
    db: &SqlitePool,
    id: &str,
    progress: i64,
    message: &str,
    lease_s: i64,
) -> Result<(), StoreError> {
    sqlx::query("UPDATE jobs SET progress = ?, message = ?, updated = ?, lease_until = ? WHERE id = ? AND status = ?")
        .bind(progress)
        .bind(message)
        .bind(now())
        .bind(epoch_s() + lease_s)
        .bind(id)
        .bind(JobStatus::Running)
        .execute(db)
        .await?;
    Ok(())
}

/// Stores the result and marks the job successful, in one transaction.
pub async fn finish_job(db: &SqlitePool, id: &str, document: &str) -> Result<(), StoreError> {
    let mut tx = db.begin().await?;
    sqlx::query("INSERT OR REPLACE INTO results (job_id, document) VALUES (?, ?)")
        .bind(id)
        .bind(document)
        .execute(&mut *tx)
        .await?;
    let t = now();
    sqlx::query(
        "UPDATE jobs SET status = ?, progress = 100, message = 'done', finished = ?, updated = ?, lease_until = NULL WHERE id = ?",
    )
    .bind(JobStatus::Successful)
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
    status: JobStatus,
    message: &str,
) -> Result<(), StoreError> {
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
) -> Result<(), StoreError> {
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
pub async fn recover_running(db: &SqlitePool, max_attempts: i64) -> Result<u64, StoreError> {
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
pub async fn request_dismiss(db: &SqlitePool, id: &str) -> Result<JobStatus, StoreError> {
    let job = get_job(db, id).await?;
    match job.status {
        JobStatus::Accepted => {
            end_job(db, id, JobStatus::Dismissed, "dismissed before it started").await?
        }
        JobStatus::Running => {
            sqlx::query("UPDATE jobs SET cancel_requested = 1, updated = ? WHERE id = ?")
                .bind(now())
                .bind(id)
                .execute(db)
                .await?;
        }
        _ => {}
    }
    Ok(job.status)
}

/// Whether a job's dismissal was asked for (a job that is gone counts as asked).
pub async fn cancel_requested(db: &SqlitePool, id: &str) -> Result<bool, StoreError> {
    let v: Option<i64> = sqlx::query_scalar("SELECT cancel_requested FROM jobs WHERE id = ?")
        .bind(id)
        .fetch_optional(db)
        .await?;
    Ok(v.unwrap_or(1) != 0)
}

/// Deletes a finished job and its result.
pub async fn delete_job(db: &SqlitePool, id: &str) -> Result<(), StoreError> {
    sqlx::query("DELETE FROM jobs WHERE id = ?")
        .bind(id)
        .execute(db)
        .await?;
    Ok(())
}

/// A job's result document.
pub async fn get_result(db: &SqlitePool, id: &str) -> Result<Option<String>, StoreError> {
    Ok(
        sqlx::query_scalar("SELECT document FROM results WHERE job_id = ?")
            .bind(id)
            .fetch_optional(db)
            .await?,
    )
}
