//! The store: profiles, materials, jobs, units and results, on SQLite (the
//! embedded default) or PostgreSQL (shared by many nodes), both through
//! sqlx's `Any` driver so that every query is written once. Every write
//! that acknowledges something to a client is committed before the reply.
//! The store knows rows, not HTTP: its errors are [`StoreError`], which the
//! HTTP layer maps to problem details.
//!
//! The SQL is the dialect both engines share: `$N` parameters, `CASE`
//! rather than SQLite's two-argument `MAX`/`MIN`, explicit casts where
//! PostgreSQL would widen a sum to `numeric`. What differs is said by
//! [`Backend`]: how a write transaction starts, the row locks PostgreSQL
//! needs where SQLite has one writer, and the claim of a unit
//! (`FOR UPDATE SKIP LOCKED` on PostgreSQL).

use serde::{Deserialize, Serialize};
use sqlx::any::{Any, AnyPoolOptions, AnyTypeInfo, AnyValueRef};
use sqlx::AnyConnection;
use sqlx::{AnyPool, Executor};
use std::time::Duration;

#[cfg(test)]
mod tests;
mod units;
pub use units::*;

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
    /// A tenant's quota would be exceeded.
    #[error("{what}: {used} {unit} used of {limit} {unit}, and this request needs {asked} {unit} more; {hint}")]
    QuotaExceeded {
        /// Which quota.
        what: &'static str,
        /// Used now.
        used: f64,
        /// Asked for.
        asked: f64,
        /// The limit.
        limit: f64,
        /// Its unit.
        unit: &'static str,
        /// What frees it.
        hint: &'static str,
    },
    /// A built-in row, which no tenant may delete.
    #[error("{0} is built in and cannot be changed or deleted")]
    BuiltIn(String),
    /// The request's state change lost against another (the job moved on).
    #[error("job '{id}' is {status}; {detail}")]
    Conflict {
        /// The job.
        id: String,
        /// Its status now.
        status: JobStatus,
        /// What could not be done.
        detail: String,
    },
    /// Stored bytes do not add up to what their row says (a damaged
    /// database).
    #[error("stored data is damaged: {0}")]
    Damaged(String),
    /// The database failed.
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
}

/// How long a statement waits for another writer's lock before it fails
/// (SQLite), and how long a request waits for a connection (both).
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

/// The database engine behind a [`Db`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// One file, one server process (it holds the file's lock).
    Sqlite,
    /// A server shared by any number of API and worker nodes.
    Postgres,
}

/// Where the database is, from `--database`: `postgres://...` (or
/// `postgresql://...`), `sqlite://PATH`, `sqlite:PATH`, or a bare file
/// path (SQLite).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// A SQLite file.
    Sqlite(String),
    /// A PostgreSQL connection URL.
    Postgres(String),
}

impl Location {
    /// Reads a `--database` value.
    pub fn parse(s: &str) -> Location {
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            Location::Postgres(s.to_string())
        } else {
            let path = s
                .strip_prefix("sqlite://")
                .or_else(|| s.strip_prefix("sqlite:"))
                .unwrap_or(s);
            Location::Sqlite(path.to_string())
        }
    }

    /// The file, for SQLite.
    pub fn sqlite_path(&self) -> Option<&str> {
        match self {
            Location::Sqlite(p) => Some(p),
            Location::Postgres(_) => None,
        }
    }

    /// The engine.
    pub fn backend(&self) -> Backend {
        match self {
            Location::Sqlite(_) => Backend::Sqlite,
            Location::Postgres(_) => Backend::Postgres,
        }
    }

    /// The location without a password, for logs and errors.
    pub fn redacted(&self) -> String {
        match self {
            Location::Sqlite(p) => p.clone(),
            Location::Postgres(url) => redact_url(url),
        }
    }
}

/// `url` with the password of its user info and of a `password` query
/// parameter replaced by `***`. The user info ends at the last `@` before
/// the query, so a password with an unencoded `/` or `#` is masked too.
fn redact_url(url: &str) -> String {
    let Some(scheme_end) = url.find("://").map(|i| i + 3) else {
        return url.to_string();
    };
    let (before_query, query) = match url[scheme_end..].find('?') {
        Some(q) => url.split_at(scheme_end + q),
        None => (url, ""),
    };
    let mut out = url[..scheme_end].to_string();
    let rest = &before_query[scheme_end..];
    match rest.rfind('@') {
        Some(at) => {
            let userinfo = &rest[..at];
            match userinfo.split_once(':') {
                Some((user, _)) => out.push_str(&format!("{user}:***")),
                None => out.push_str(userinfo),
            }
            out.push_str(&rest[at..]);
        }
        None => out.push_str(rest),
    }
    if let Some(q) = query.strip_prefix('?') {
        let pairs: Vec<String> = q
            .split('&')
            .map(|kv| match kv.split_once('=') {
                Some((k, _)) if k.eq_ignore_ascii_case("password") => format!("{k}=***"),
                _ => kv.to_string(),
            })
            .collect();
        out.push('?');
        out.push_str(&pairs.join("&"));
    }
    out
}

/// A connection pool on one of the [`Backend`]s: what every store
/// function takes.
#[derive(Debug, Clone)]
pub struct Db {
    pool: AnyPool,
    backend: Backend,
}

impl Db {
    /// The engine.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The pool, for tests and maintenance that issue their own SQL.
    pub fn pool(&self) -> &AnyPool {
        &self.pool
    }

    /// Closes every connection.
    pub async fn close(&self) {
        self.pool.close().await
    }

    /// A transaction that writes after it reads. SQLite takes its one
    /// write lock at once (a deferred transaction that upgrades its read
    /// lock fails at once with "database is locked" under concurrent
    /// writers instead of waiting out the busy timeout); PostgreSQL's
    /// callers lock the rows they decide on ([`Db::for_update`]).
    async fn write(&self) -> Result<sqlx::Transaction<'static, Any>, sqlx::Error> {
        match self.backend {
            Backend::Sqlite => self.pool.begin_with("BEGIN IMMEDIATE").await,
            Backend::Postgres => self.pool.begin().await,
        }
    }

    /// A read-only transaction that sees one snapshot: SQLite's always
    /// does; PostgreSQL's default (read committed) gives each statement
    /// its own, so a row and its chunks could come from before and after a
    /// concurrent write.
    async fn snapshot(&self) -> Result<sqlx::Transaction<'static, Any>, sqlx::Error> {
        match self.backend {
            Backend::Sqlite => self.pool.begin().await,
            Backend::Postgres => {
                self.pool
                    .begin_with("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY")
                    .await
            }
        }
    }

    /// The clause that locks the rows a read-then-write transaction
    /// decides on: nothing on SQLite, whose write transaction holds the
    /// whole database already.
    fn for_update(&self) -> &'static str {
        match self.backend {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE",
        }
    }

    /// On PostgreSQL, serializes the transactions that check and then use
    /// one tenant's quota `kind` (SQLite's write lock does it for all).
    async fn lock_quota(
        &self,
        tx: &mut AnyConnection,
        kind: i32,
        tenant: &str,
    ) -> Result<(), sqlx::Error> {
        if self.backend == Backend::Postgres {
            sqlx::query("SELECT pg_advisory_xact_lock($1, hashtext($2))")
                .bind(kind)
                .bind(tenant)
                .execute(&mut *tx)
                .await?;
        }
        Ok(())
    }
}

/// Seconds since the Unix epoch by the database's clock, as SQL: leases
/// are compared on one clock however many nodes write them.
fn epoch_sql(backend: Backend) -> &'static str {
    match backend {
        Backend::Sqlite => "CAST(strftime('%s', 'now') AS INTEGER)",
        Backend::Postgres => "CAST(EXTRACT(EPOCH FROM clock_timestamp()) AS BIGINT)",
    }
}

/// Opens (creating if needed) the database at `location` and runs its
/// migrations.
pub async fn open(location: &str) -> Result<Db, sqlx::Error> {
    open_with(location, BUSY_TIMEOUT, CONNECTIONS).await
}

/// Connections a node's pool opens at most, by default.
pub const CONNECTIONS: u32 = 8;

/// [`open`] with a busy timeout (tests of lock contention) and a pool of
/// at most `connections` of its own (a PostgreSQL server serves every
/// node's pool from its `max_connections`).
pub async fn open_with(
    location: &str,
    busy_timeout: Duration,
    connections: u32,
) -> Result<Db, sqlx::Error> {
    let connections = connections.max(1);
    sqlx::any::install_default_drivers();
    match Location::parse(location) {
        Location::Sqlite(path) => {
            // Absolute, so that the URL has no host part and its `..` are
            // the file system's (the URL parser folds them).
            let path = std::path::absolute(&path).map_err(sqlx::Error::Io)?;
            let url = format!("sqlite://{}?mode=rwc", url_path(&path.to_string_lossy()));
            let ms = busy_timeout.as_millis();
            let pool = AnyPoolOptions::new()
                .max_connections(connections)
                .after_connect(move |conn, _| {
                    Box::pin(async move {
                        // WAL: readers never wait for the writer;
                        // synchronous FULL: a commit survives power loss.
                        conn.execute(&*format!(
                            "PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL; \
                             PRAGMA foreign_keys = ON; PRAGMA busy_timeout = {ms};"
                        ))
                        .await?;
                        Ok(())
                    })
                })
                .connect(&url)
                .await?;
            sqlx::migrate!("../../migrations/sqlite").run(&pool).await?;
            Ok(Db {
                pool,
                backend: Backend::Sqlite,
            })
        }
        Location::Postgres(url) => {
            // No prepared-statement cache: sqlx 0.8's Any driver sends a
            // NULL f64 as float4, and PostgreSQL's cached statement would
            // keep that type for the next, non-NULL, value (a failed
            // unit's mu, then a done one's). Parsing each statement costs
            // well under a millisecond; a unit of work takes hundreds.
            let url = if url.contains("statement-cache-capacity=") {
                url
            } else {
                format!(
                    "{url}{}statement-cache-capacity=0",
                    if url.contains('?') { '&' } else { '?' }
                )
            };
            let pool = AnyPoolOptions::new()
                .max_connections(connections)
                // A request, a heartbeat or /readyz that cannot get a
                // connection (the server is down) fails in this time
                // instead of the pool's default 30 s.
                .acquire_timeout(busy_timeout.min(Duration::from_secs(5)))
                .connect(&url)
                .await?;
            // The migrator holds an advisory lock: nodes that start
            // together migrate once.
            sqlx::migrate!("../../migrations/postgres")
                .run(&pool)
                .await?;
            Ok(Db {
                pool,
                backend: Backend::Postgres,
            })
        }
    }
}

/// A file path as the path of a `sqlite://` URL: every byte but
/// unreserved characters and `/` percent-encoded (sqlx decodes it).
fn url_path(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    for b in path.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~/".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// Now as RFC 3339 UTC.
pub fn now() -> String {
    time::OffsetDateTime::now_utc()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_default()
}

/// A JSON document stored as text (both engines; PostgreSQL's `jsonb`
/// would reorder keys and the store never queries inside documents).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Json<T>(pub T);

impl<T> sqlx::Type<Any> for Json<T> {
    fn type_info() -> AnyTypeInfo {
        <String as sqlx::Type<Any>>::type_info()
    }
    fn compatible(ty: &AnyTypeInfo) -> bool {
        <String as sqlx::Type<Any>>::compatible(ty)
    }
}

impl<'q, T: Serialize> sqlx::Encode<'q, Any> for Json<T> {
    fn encode_by_ref(
        &self,
        buf: &mut <Any as sqlx::Database>::ArgumentBuffer<'q>,
    ) -> Result<sqlx::encode::IsNull, sqlx::error::BoxDynError> {
        let text = serde_json::to_string(&self.0)?;
        <String as sqlx::Encode<'q, Any>>::encode(text, buf)
    }
}

impl<'r, T: serde::de::DeserializeOwned> sqlx::Decode<'r, Any> for Json<T> {
    fn decode(value: AnyValueRef<'r>) -> Result<Self, sqlx::error::BoxDynError> {
        let text = <&str as sqlx::Decode<'r, Any>>::decode(value)?;
        Ok(Json(serde_json::from_str(text)?))
    }
}

/// A boolean column: PostgreSQL's `boolean`, SQLite's 0 or 1.
#[derive(Debug, Clone, Copy)]
struct Flag(bool);

impl sqlx::Type<Any> for Flag {
    fn type_info() -> AnyTypeInfo {
        <bool as sqlx::Type<Any>>::type_info()
    }
    fn compatible(ty: &AnyTypeInfo) -> bool {
        <bool as sqlx::Type<Any>>::compatible(ty) || <i64 as sqlx::Type<Any>>::compatible(ty)
    }
}

impl<'r> sqlx::Decode<'r, Any> for Flag {
    fn decode(value: AnyValueRef<'r>) -> Result<Self, sqlx::error::BoxDynError> {
        match <bool as sqlx::Decode<'r, Any>>::decode(value.clone()) {
            Ok(b) => Ok(Flag(b)),
            Err(_) => Ok(Flag(<i64 as sqlx::Decode<'r, Any>>::decode(value)? != 0)),
        }
    }
}

impl From<Flag> for bool {
    fn from(f: Flag) -> bool {
        f.0
    }
}

/// Where a job is in its life (OGC API - Processes statusCode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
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

impl sqlx::Type<Any> for JobStatus {
    fn type_info() -> AnyTypeInfo {
        <String as sqlx::Type<Any>>::type_info()
    }
    fn compatible(ty: &AnyTypeInfo) -> bool {
        <String as sqlx::Type<Any>>::compatible(ty)
    }
}

impl<'q> sqlx::Encode<'q, Any> for JobStatus {
    fn encode_by_ref(
        &self,
        buf: &mut <Any as sqlx::Database>::ArgumentBuffer<'q>,
    ) -> Result<sqlx::encode::IsNull, sqlx::error::BoxDynError> {
        <&str as sqlx::Encode<'q, Any>>::encode(self.as_str(), buf)
    }
}

impl<'r> sqlx::Decode<'r, Any> for JobStatus {
    fn decode(value: AnyValueRef<'r>) -> Result<Self, sqlx::error::BoxDynError> {
        let s = <&str as sqlx::Decode<'r, Any>>::decode(value)?;
        JobStatus::parse(s).ok_or_else(|| format!("unknown job status '{s}'").into())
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
    /// The owning tenant; `None` for a built-in.
    #[serde(skip)]
    pub tenant: Option<String>,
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
    /// Where chainages start, mm in the file's distances.
    pub origin_mm: f64,
    /// Indices of the samples that were dropouts, little-endian u32.
    pub dropout_index: Vec<u8>,
    /// The MPD procedure's 100 mm segments as JSON `[[start_m, msd_m|null]]`.
    pub msd: String,
}

const PROFILE_COLUMNS: &str =
    "id, name, format, unit, spacing_mm, crop_start_mm, crop_end_mm, sha256, metrics, created, tenant";

/// Rows the tenant bound as parameter `$n` may read: its own and the
/// built-ins.
fn visible(n: usize) -> String {
    format!("(tenant = ${n} OR tenant IS NULL)")
}

/// Stores a profile with its raw upload and what it was prepared into,
/// unless the tenant's storage would pass `max_bytes`. A built-in (tenant
/// `None`) is not counted.
pub async fn insert_profile(
    db: &Db,
    p: &ProfileRow,
    raw: &[u8],
    prepared: &PreparedRow,
    max_bytes: i64,
) -> Result<(), StoreError> {
    let bytes = (raw.len() + prepared.samples.len()) as i64;
    let mut tx = db.write().await?;
    if let Some(tenant) = &p.tenant {
        db.lock_quota(&mut tx, QUOTA_STORAGE, tenant).await?;
        let used: i64 = sqlx::query_scalar(
            "SELECT CAST(COALESCE(SUM(bytes), 0) AS BIGINT) FROM profiles WHERE tenant = $1",
        )
        .bind(tenant)
        .fetch_one(&mut *tx)
        .await?;
        if used + bytes > max_bytes {
            return Err(StoreError::QuotaExceeded {
                what: "storage",
                used: used as f64,
                asked: bytes as f64,
                limit: max_bytes as f64,
                unit: "bytes",
                hint: "delete profiles you no longer need",
            });
        }
    }
    sqlx::query(
        "INSERT INTO profiles (id, name, format, unit, spacing_mm, crop_start_mm, crop_end_mm, sha256, metrics, created,
                               samples_bytes, dropouts, cropped_sha256, spectrum, spectrum_error, tenant, bytes,
                               origin_mm, dropout_index, msd)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20)",
    )
    .bind(&p.id)
    .bind(&p.name)
    .bind(&p.format)
    .bind(&p.unit)
    .bind(p.spacing_mm)
    .bind(p.crop_start_mm)
    .bind(p.crop_end_mm)
    .bind(&p.sha256)
    .bind(&p.metrics)
    .bind(&p.created)
    .bind(prepared.samples.len() as i64)
    .bind(prepared.dropouts)
    .bind(&prepared.cropped_sha256)
    .bind(&prepared.spectrum)
    .bind(&prepared.spectrum_error)
    .bind(&p.tenant)
    .bind(bytes)
    .bind(prepared.origin_mm)
    .bind(&prepared.dropout_index)
    .bind(&prepared.msd)
    .execute(&mut *tx)
    .await?;
    insert_chunks(&mut tx, &p.id, ChunkKind::Raw, raw).await?;
    insert_chunks(&mut tx, &p.id, ChunkKind::Samples, &prepared.samples).await?;
    tx.commit().await?;
    Ok(())
}

/// The advisory-lock namespaces of [`Db::lock_quota`].
const QUOTA_STORAGE: i32 = 1;
const QUOTA_WORK: i32 = 2;

/// Bytes per row of `profile_chunks` (migration 0005: SQLite holds about
/// two copies of a statement's blob while it stores it).
const CHUNK_BYTES: usize = 1 << 20;

/// What a profile's chunks hold.
#[derive(Debug, Clone, Copy)]
enum ChunkKind {
    /// The upload as sent.
    Raw,
    /// The prepared samples (see [`PreparedRow::samples`]).
    Samples,
}

impl ChunkKind {
    fn as_str(self) -> &'static str {
        match self {
            ChunkKind::Raw => "raw",
            ChunkKind::Samples => "samples",
        }
    }
}

async fn insert_chunks(
    tx: &mut AnyConnection,
    id: &str,
    kind: ChunkKind,
    bytes: &[u8],
) -> Result<(), StoreError> {
    sqlx::query("DELETE FROM profile_chunks WHERE profile_id = $1 AND kind = $2")
        .bind(id)
        .bind(kind.as_str())
        .execute(&mut *tx)
        .await?;
    for (seq, chunk) in bytes.chunks(CHUNK_BYTES).enumerate() {
        sqlx::query(
            "INSERT INTO profile_chunks (profile_id, kind, seq, data) VALUES ($1, $2, $3, $4)",
        )
        .bind(id)
        .bind(kind.as_str())
        .bind(seq as i64)
        .bind(chunk)
        .execute(&mut *tx)
        .await?;
    }
    Ok(())
}

/// A profile's chunks of `kind` concatenated, streamed a chunk at a time
/// into one buffer of their total size, inside the caller's transaction
/// (the row that names the chunks and the chunks are one snapshot).
async fn read_chunks(
    tx: &mut AnyConnection,
    id: &str,
    kind: ChunkKind,
) -> Result<Vec<u8>, StoreError> {
    use futures_util::TryStreamExt;
    let total: i64 = sqlx::query_scalar(
        "SELECT CAST(COALESCE(SUM(length(data)), 0) AS BIGINT) FROM profile_chunks WHERE profile_id = $1 AND kind = $2",
    )
    .bind(id)
    .bind(kind.as_str())
    .fetch_one(&mut *tx)
    .await?;
    let mut out = Vec::with_capacity(total.max(0) as usize);
    let mut rows = sqlx::query_scalar::<_, Vec<u8>>(
        "SELECT data FROM profile_chunks WHERE profile_id = $1 AND kind = $2 ORDER BY seq",
    )
    .bind(id)
    .bind(kind.as_str())
    .fetch(&mut *tx);
    while let Some(chunk) = rows.try_next().await? {
        out.extend_from_slice(&chunk);
    }
    Ok(out)
}

fn profile_not_found(id: &str) -> StoreError {
    StoreError::NotFound(format!("profile '{id}'"))
}

/// A profile's metadata, if `tenant` may read it.
pub async fn get_profile(db: &Db, tenant: &str, id: &str) -> Result<ProfileRow, StoreError> {
    sqlx::query_as(&format!(
        "SELECT {PROFILE_COLUMNS} FROM profiles WHERE id = $1 AND {}",
        visible(2)
    ))
    .bind(id)
    .bind(tenant)
    .fetch_optional(&db.pool)
    .await?
    .ok_or_else(|| profile_not_found(id))
}

/// A profile's metadata, whoever owns it (the worker and start-up).
pub async fn get_profile_any(db: &Db, id: &str) -> Result<ProfileRow, StoreError> {
    sqlx::query_as(&format!(
        "SELECT {PROFILE_COLUMNS} FROM profiles WHERE id = $1"
    ))
    .bind(id)
    .fetch_optional(&db.pool)
    .await?
    .ok_or_else(|| profile_not_found(id))
}

/// A profile's prepared samples and spectrum; `None` for a row stored
/// before they were kept (see [`profiles_without_samples`]).
pub async fn get_prepared(db: &Db, id: &str) -> Result<Option<PreparedRow>, StoreError> {
    type Row = (
        Option<i64>,
        i64,
        String,
        Option<String>,
        Option<String>,
        Option<f64>,
        Option<Vec<u8>>,
        Option<String>,
    );
    // One snapshot: a profile deleted between the row and its chunks
    // reads as not found, never as empty samples.
    let mut tx = db.snapshot().await?;
    let row: Option<Row> = sqlx::query_as(
        "SELECT samples_bytes, dropouts, cropped_sha256, spectrum, spectrum_error, origin_mm, dropout_index, msd
         FROM profiles WHERE id = $1",
    )
    .bind(id)
    .fetch_optional(&mut *tx)
    .await?;
    let (prepared, dropouts, cropped_sha256, spectrum, spectrum_error, origin, index, msd) =
        row.ok_or_else(|| profile_not_found(id))?;
    // A row without its survey columns is prepared again at start.
    Ok(match (prepared, origin, index, msd) {
        (Some(bytes), Some(origin_mm), Some(dropout_index), Some(msd)) => Some(PreparedRow {
            samples: {
                let samples = read_chunks(&mut tx, id, ChunkKind::Samples).await?;
                if samples.len() as i64 != bytes {
                    return Err(StoreError::Damaged(format!(
                        "profile '{id}' holds {} bytes of prepared samples, its row says {bytes}",
                        samples.len()
                    )));
                }
                samples
            },
            dropouts,
            cropped_sha256,
            spectrum,
            spectrum_error,
            origin_mm,
            dropout_index,
            msd,
        }),
        _ => None,
    })
}

/// A profile's spectrum document and the reason it has none, without its
/// samples (the PSD routes need not read a large profile); `None` for a row
/// stored before they were kept.
pub async fn get_spectrum(
    db: &Db,
    tenant: &str,
    id: &str,
) -> Result<Option<(Option<String>, Option<String>)>, StoreError> {
    let row: Option<(Option<i64>, Option<String>, Option<String>)> = sqlx::query_as(&format!(
        "SELECT samples_bytes, spectrum, spectrum_error FROM profiles WHERE id = $1 AND {}",
        visible(2)
    ))
    .bind(id)
    .bind(tenant)
    .fetch_optional(&db.pool)
    .await?;
    let (prepared, spectrum, error) = row.ok_or_else(|| profile_not_found(id))?;
    Ok(prepared.map(|_| (spectrum, error)))
}

/// Ids of profiles stored before their samples were kept.
pub async fn profiles_without_samples(db: &Db) -> Result<Vec<String>, StoreError> {
    Ok(
        sqlx::query_scalar(
            "SELECT id FROM profiles WHERE samples_bytes IS NULL OR msd IS NULL OR dropout_index IS NULL OR origin_mm IS NULL ORDER BY id",
        )
            .fetch_all(&db.pool)
            .await?,
    )
}

/// Fills in an older row's prepared samples and spectrum.
pub async fn set_prepared(db: &Db, id: &str, p: &PreparedRow) -> Result<(), StoreError> {
    let mut tx = db.write().await?;
    insert_chunks(&mut tx, id, ChunkKind::Samples, &p.samples).await?;
    sqlx::query(
        "UPDATE profiles SET samples_bytes = $1, dropouts = $2, cropped_sha256 = $3, spectrum = $4, spectrum_error = $5,
                             origin_mm = $6, dropout_index = $7, msd = $8,
                             bytes = (SELECT CAST(COALESCE(SUM(length(data)), 0) AS BIGINT) FROM profile_chunks
                                      WHERE profile_id = profiles.id)
         WHERE id = $9",
    )
    .bind(p.samples.len() as i64)
    .bind(p.dropouts)
    .bind(&p.cropped_sha256)
    .bind(&p.spectrum)
    .bind(&p.spectrum_error)
    .bind(p.origin_mm)
    .bind(&p.dropout_index)
    .bind(&p.msd)
    .bind(id)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(())
}

/// Fails unless profile `id` is `tenant`'s own: not found when `tenant`
/// may not read it, [`StoreError::BuiltIn`] for a built-in.
async fn check_own_profile(
    db: &Db,
    tx: &mut AnyConnection,
    tenant: &str,
    id: &str,
) -> Result<(), StoreError> {
    let owner: Option<Option<String>> = sqlx::query_scalar(&format!(
        "SELECT tenant FROM profiles WHERE id = $1 AND {}{}",
        visible(2),
        db.for_update()
    ))
    .bind(id)
    .bind(tenant)
    .fetch_optional(&mut *tx)
    .await?;
    match owner {
        None => Err(profile_not_found(id)),
        Some(None) => Err(StoreError::BuiltIn(format!("profile '{id}'"))),
        Some(Some(_)) => Ok(()),
    }
}

/// Sets (or with `None` removes) the alignment of a profile of `tenant`.
pub async fn set_alignment(
    db: &Db,
    tenant: &str,
    id: &str,
    alignment: Option<&str>,
) -> Result<(), StoreError> {
    let mut tx = db.write().await?;
    check_own_profile(db, &mut tx, tenant, id).await?;
    sqlx::query("UPDATE profiles SET alignment = $1 WHERE id = $2 AND tenant = $3")
        .bind(alignment)
        .bind(id)
        .bind(tenant)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(())
}

/// A profile's alignment (JSON `[[chainage_m, lon, lat]]`), if it has one
/// and `tenant` may read it.
pub async fn get_alignment(db: &Db, tenant: &str, id: &str) -> Result<Option<String>, StoreError> {
    let row: Option<Option<String>> = sqlx::query_scalar(&format!(
        "SELECT alignment FROM profiles WHERE id = $1 AND {}",
        visible(2)
    ))
    .bind(id)
    .bind(tenant)
    .fetch_optional(&db.pool)
    .await?;
    row.ok_or_else(|| profile_not_found(id))
}

/// A profile's raw upload.
pub async fn get_profile_raw(db: &Db, id: &str) -> Result<Vec<u8>, StoreError> {
    let mut tx = db.snapshot().await?;
    let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM profiles WHERE id = $1")
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?;
    if exists.is_none() {
        return Err(profile_not_found(id));
    }
    read_chunks(&mut tx, id, ChunkKind::Raw).await
}

/// The profiles `tenant` may read, newest first: `limit` from `offset`.
pub async fn list_profiles(
    db: &Db,
    tenant: &str,
    limit: i64,
    offset: i64,
) -> Result<Vec<ProfileRow>, StoreError> {
    Ok(sqlx::query_as(&format!(
        "SELECT {PROFILE_COLUMNS} FROM profiles WHERE {} ORDER BY created DESC, id LIMIT $2 OFFSET $3",
        visible(1)
    ))
    .bind(tenant)
    .bind(limit)
    .bind(offset)
    .fetch_all(&db.pool)
    .await?)
}

/// Deletes a profile of `tenant` unless a queued or running job uses it.
///
/// Read-then-write, so the transaction starts with `BEGIN IMMEDIATE`: a
/// deferred one that upgrades its read lock fails at once with "database is
/// locked" under concurrent writers instead of waiting out the busy timeout.
pub async fn delete_profile(db: &Db, tenant: &str, id: &str) -> Result<(), StoreError> {
    let mut tx = db.write().await?;
    check_own_profile(db, &mut tx, tenant, id).await?;
    let busy: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM jobs WHERE profile_id = $1 AND status IN ('accepted', 'running')",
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
    sqlx::query("DELETE FROM profiles WHERE id = $1 AND tenant = $2")
        .bind(id)
        .bind(tenant)
        .execute(&mut *tx)
        .await?;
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
    #[sqlx(try_from = "Flag")]
    pub builtin: bool,
    /// Creation time.
    pub created: String,
    /// The owning tenant; `None` for a built-in.
    #[serde(skip)]
    pub tenant: Option<String>,
}

const MATERIAL_COLUMNS: &str = "id, name, document, sha256, builtin, created, tenant";

fn material_not_found(id: &str) -> StoreError {
    StoreError::NotFound(format!("material '{id}'"))
}

/// Stores a material (or keeps the existing row for the same id).
pub async fn insert_material(db: &Db, m: &MaterialRow) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO materials (id, name, document, sha256, builtin, created, tenant) VALUES ($1, $2, $3, $4, $5, $6, $7)
         ON CONFLICT (id) DO NOTHING",
    )
    .bind(&m.id)
    .bind(&m.name)
    .bind(&m.document)
    .bind(&m.sha256)
    .bind(m.builtin)
    .bind(&m.created)
    .bind(&m.tenant)
    .execute(&db.pool)
    .await?;
    Ok(())
}

/// A material, if `tenant` may read it.
pub async fn get_material(db: &Db, tenant: &str, id: &str) -> Result<MaterialRow, StoreError> {
    sqlx::query_as(&format!(
        "SELECT {MATERIAL_COLUMNS} FROM materials WHERE id = $1 AND {}",
        visible(2)
    ))
    .bind(id)
    .bind(tenant)
    .fetch_optional(&db.pool)
    .await?
    .ok_or_else(|| material_not_found(id))
}

/// A material, whoever owns it (the worker).
pub async fn get_material_any(db: &Db, id: &str) -> Result<MaterialRow, StoreError> {
    sqlx::query_as(&format!(
        "SELECT {MATERIAL_COLUMNS} FROM materials WHERE id = $1"
    ))
    .bind(id)
    .fetch_optional(&db.pool)
    .await?
    .ok_or_else(|| material_not_found(id))
}

/// The materials `tenant` may read, the built-in first: `limit` from `offset`.
pub async fn list_materials(
    db: &Db,
    tenant: &str,
    limit: i64,
    offset: i64,
) -> Result<Vec<MaterialRow>, StoreError> {
    Ok(sqlx::query_as(&format!(
        "SELECT {MATERIAL_COLUMNS} FROM materials WHERE {} ORDER BY builtin DESC, created, id LIMIT $2 OFFSET $3",
        visible(1)
    ))
    .bind(tenant)
    .bind(limit)
    .bind(offset)
    .fetch_all(&db.pool)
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
    /// The fencing token of the latest claim (0 before any).
    pub claim: i64,
    /// Estimated work, ERE x arm x steps.
    pub work: f64,
    /// The owning tenant.
    pub tenant: String,
}

const JOB_COLUMNS: &str = "id, process_id, status, message, progress, inputs, profile_id, material_id, created, started, finished, updated, attempts, claim, work, tenant";

fn job_not_found(id: &str) -> StoreError {
    StoreError::NotFound(format!("job '{id}'"))
}

/// Queues a job with its units of work unless `max_queue` jobs already
/// wait, or its tenant's queued and running work would pass
/// `max_tenant_work`.
pub async fn insert_job(
    db: &Db,
    j: &JobRow,
    units: &[NewUnit],
    max_queue: i64,
    max_tenant_work: f64,
) -> Result<(), StoreError> {
    let mut tx = db.write().await?;
    db.lock_quota(&mut tx, QUOTA_WORK, &j.tenant).await?;
    if let (Backend::Postgres, Some(profile)) = (db.backend, &j.profile_id) {
        // A deletion of the profile waits for this job, and then sees it.
        sqlx::query("SELECT id FROM profiles WHERE id = $1 FOR SHARE")
            .bind(profile)
            .execute(&mut *tx)
            .await?;
    }
    let waiting: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = $1")
        .bind(JobStatus::Accepted)
        .fetch_one(&mut *tx)
        .await?;
    if waiting >= max_queue {
        return Err(StoreError::QueueFull(waiting));
    }
    let queued: f64 = sqlx::query_scalar(
        "SELECT CAST(COALESCE(SUM(work), 0.0) AS DOUBLE PRECISION) FROM jobs WHERE tenant = $1 AND status IN ('accepted', 'running')",
    )
    .bind(&j.tenant)
    .fetch_one(&mut *tx)
    .await?;
    if queued + j.work > max_tenant_work {
        return Err(StoreError::QuotaExceeded {
            what: "queued work",
            used: queued,
            asked: j.work,
            limit: max_tenant_work,
            unit: "ERE x arm x steps",
            hint: "wait for your queued jobs to finish, or dismiss some",
        });
    }
    sqlx::query(
        "INSERT INTO jobs (id, process_id, status, progress, inputs, profile_id, material_id, created, updated, work, tenant)
         VALUES ($1, $2, $3, 0, $4, $5, $6, $7, $8, $9, $10)",
    )
    .bind(&j.id)
    .bind(&j.process_id)
    .bind(JobStatus::Accepted)
    .bind(&j.inputs)
    .bind(&j.profile_id)
    .bind(&j.material_id)
    .bind(&j.created)
    .bind(&j.updated)
    .bind(j.work)
    .bind(&j.tenant)
    .execute(&mut *tx)
    .await?;
    units::insert_units(&mut tx, &j.id, units).await?;
    tx.commit().await?;
    Ok(())
}

/// A job of `tenant`.
pub async fn get_job(db: &Db, tenant: &str, id: &str) -> Result<JobRow, StoreError> {
    sqlx::query_as(&format!(
        "SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1 AND tenant = $2"
    ))
    .bind(id)
    .bind(tenant)
    .fetch_optional(&db.pool)
    .await?
    .ok_or_else(|| job_not_found(id))
}

/// A job, whoever owns it (the worker).
pub async fn get_job_any(db: &Db, id: &str) -> Result<JobRow, StoreError> {
    sqlx::query_as(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1"))
        .bind(id)
        .fetch_optional(&db.pool)
        .await?
        .ok_or_else(|| job_not_found(id))
}

/// Jobs of `tenant`, newest first, optionally of some statuses; `limit` from `offset`.
pub async fn list_jobs(
    db: &Db,
    tenant: &str,
    statuses: &[JobStatus],
    limit: i64,
    offset: i64,
) -> Result<Vec<JobRow>, StoreError> {
    let filter = if statuses.is_empty() {
        String::new()
    } else {
        let marks: Vec<String> = (0..statuses.len()).map(|i| format!("${}", i + 2)).collect();
        format!("AND status IN ({})", marks.join(", "))
    };
    let (l, o) = (statuses.len() + 2, statuses.len() + 3);
    let sql = format!(
        "SELECT {JOB_COLUMNS} FROM jobs WHERE tenant = $1 {filter} ORDER BY created DESC, id LIMIT ${l} OFFSET ${o}"
    );
    let mut q = sqlx::query_as(&sql).bind(tenant);
    for s in statuses {
        q = q.bind(*s);
    }
    Ok(q.bind(limit).bind(offset).fetch_all(&db.pool).await?)
}

/// Counts of jobs by status (every tenant: the operator's metrics).
pub async fn job_counts(db: &Db) -> Result<Vec<(JobStatus, i64)>, StoreError> {
    Ok(
        sqlx::query_as("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            .fetch_all(&db.pool)
            .await?,
    )
}

/// Stores the result and marks the job successful, in one transaction, if
/// it still runs under `claim`; returns false (and stores nothing) when
/// not: a dismissed or reclaimed job never ends successful.
pub async fn finish_job(db: &Db, id: &str, claim: i64, document: &str) -> Result<bool, StoreError> {
    let mut tx = db.write().await?;
    let t = now();
    let r = sqlx::query(
        "UPDATE jobs SET status = 'successful', progress = 100, message = 'done', finished = $1, updated = $2, lease_until = NULL
         WHERE id = $3 AND claim = $4 AND status = 'running'",
    )
    .bind(&t)
    .bind(&t)
    .bind(id)
    .bind(claim)
    .execute(&mut *tx)
    .await?;
    if r.rows_affected() != 1 {
        return Ok(false);
    }
    sqlx::query(
        "INSERT INTO results (job_id, document) VALUES ($1, $2)
         ON CONFLICT (job_id) DO UPDATE SET document = excluded.document",
    )
    .bind(id)
    .bind(document)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(true)
}

/// Fails a job running under `claim` with the reason; false when it no
/// longer runs under that claim.
pub async fn fail_job(db: &Db, id: &str, claim: i64, message: &str) -> Result<bool, StoreError> {
    let t = now();
    let r = sqlx::query(
        "UPDATE jobs SET status = 'failed', message = $1, finished = $2, updated = $3, lease_until = NULL
         WHERE id = $4 AND claim = $5 AND status = 'running'",
    )
    .bind(message)
    .bind(&t)
    .bind(&t)
    .bind(id)
    .bind(claim)
    .execute(&db.pool)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Fails a queued or running job outside any claim (one that cannot even
/// be planned at start).
pub async fn fail_unplanned(db: &Db, id: &str, message: &str) -> Result<(), StoreError> {
    let mut tx = db.write().await?;
    let t = now();
    sqlx::query(
        "UPDATE jobs SET status = 'failed', message = $1, finished = $2, updated = $3, lease_until = NULL
         WHERE id = $4 AND status IN ('accepted', 'running')",
    )
    .bind(message)
    .bind(&t)
    .bind(&t)
    .bind(id)
    .execute(&mut *tx)
    .await?;
    void_units(&mut tx, id).await?;
    tx.commit().await?;
    Ok(())
}

/// Marks a stopped job's unfinished units dismissed: their heartbeats and
/// results become no-ops, and no worker claims them.
async fn void_units(tx: &mut AnyConnection, id: &str) -> Result<(), StoreError> {
    sqlx::query(
        "UPDATE units SET status = 'dismissed', lease_until = NULL
         WHERE job_id = $1 AND status IN ('held', 'queued', 'running')",
    )
    .bind(id)
    .execute(&mut *tx)
    .await?;
    Ok(())
}

/// Dismisses a job of `tenant` that is accepted or running, in one
/// transaction: it is `dismissed` when this returns, and its worker's
/// claim is void (its heartbeat and result writes become no-ops). Returns
/// the status before; a finished job is left as it is.
pub async fn dismiss(db: &Db, tenant: &str, id: &str) -> Result<JobStatus, StoreError> {
    let mut tx = db.write().await?;
    let before: Option<JobStatus> = sqlx::query_scalar(&format!(
        "SELECT status FROM jobs WHERE id = $1 AND tenant = $2{}",
        db.for_update()
    ))
    .bind(id)
    .bind(tenant)
    .fetch_optional(&mut *tx)
    .await?;
    let before = before.ok_or_else(|| job_not_found(id))?;
    if !before.is_terminal() {
        let t = now();
        let message = if before == JobStatus::Running {
            "dismissed while running"
        } else {
            "dismissed before it started"
        };
        sqlx::query(
            "UPDATE jobs SET status = 'dismissed', message = $1, finished = $2, updated = $3, lease_until = NULL
             WHERE id = $4 AND status IN ('accepted', 'running')",
        )
        .bind(message)
        .bind(&t)
        .bind(&t)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        void_units(&mut tx, id).await?;
    }
    tx.commit().await?;
    Ok(before)
}

/// Deletes a finished job of `tenant` and its result.
pub async fn delete_job(db: &Db, tenant: &str, id: &str) -> Result<(), StoreError> {
    let r = sqlx::query(
        "DELETE FROM jobs WHERE id = $1 AND tenant = $2 AND status IN ('successful', 'failed', 'dismissed')",
    )
    .bind(id)
    .bind(tenant)
    .execute(&db.pool)
    .await?;
    if r.rows_affected() == 0 {
        let j = get_job(db, tenant, id).await?;
        return Err(StoreError::Conflict {
            id: id.into(),
            status: j.status,
            detail: "only a finished job can be deleted".into(),
        });
    }
    Ok(())
}

/// A job's result document.
pub async fn get_result(db: &Db, id: &str) -> Result<Option<String>, StoreError> {
    Ok(
        sqlx::query_scalar("SELECT document FROM results WHERE job_id = $1")
            .bind(id)
            .fetch_optional(&db.pool)
            .await?,
    )
}

/// An API key as listed (never the key itself).
#[derive(Debug, Clone, Serialize, sqlx::FromRow)]
pub struct KeyRow {
    /// Id.
    pub id: String,
    /// The tenant it authenticates as.
    pub tenant: String,
    /// The key's first characters.
    pub prefix: String,
    /// Creation time.
    pub created: String,
    /// Revocation time.
    pub revoked: Option<String>,
}

/// Stores a new key's hash for `tenant`.
pub async fn insert_key(
    db: &Db,
    id: &str,
    tenant: &str,
    sha256: &str,
    prefix: &str,
) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO api_keys (id, tenant, sha256, prefix, created) VALUES ($1, $2, $3, $4, $5)",
    )
    .bind(id)
    .bind(tenant)
    .bind(sha256)
    .bind(prefix)
    .bind(now())
    .execute(&db.pool)
    .await?;
    Ok(())
}

/// Every key, oldest first.
pub async fn list_keys(db: &Db) -> Result<Vec<KeyRow>, StoreError> {
    Ok(sqlx::query_as(
        "SELECT id, tenant, prefix, created, revoked FROM api_keys ORDER BY created, id",
    )
    .fetch_all(&db.pool)
    .await?)
}

/// Revokes a key; false when there is no such active key.
pub async fn revoke_key(db: &Db, id: &str) -> Result<bool, StoreError> {
    let r = sqlx::query("UPDATE api_keys SET revoked = $1 WHERE id = $2 AND revoked IS NULL")
        .bind(now())
        .bind(id)
        .execute(&db.pool)
        .await?;
    Ok(r.rows_affected() == 1)
}

/// The tenant of the active key whose hash is `sha256`.
pub async fn key_tenant(db: &Db, sha256: &str) -> Result<Option<String>, StoreError> {
    Ok(
        sqlx::query_scalar("SELECT tenant FROM api_keys WHERE sha256 = $1 AND revoked IS NULL")
            .bind(sha256)
            .fetch_optional(&db.pool)
            .await?,
    )
}

/// The tenant and revocation time of the key whose hash is `sha256`,
/// revoked or not.
pub async fn key_by_hash(
    db: &Db,
    sha256: &str,
) -> Result<Option<(String, Option<String>)>, StoreError> {
    Ok(
        sqlx::query_as("SELECT tenant, revoked FROM api_keys WHERE sha256 = $1")
            .bind(sha256)
            .fetch_optional(&db.pool)
            .await?,
    )
}

/// How many keys are active.
pub async fn active_keys(db: &Db) -> Result<i64, StoreError> {
    Ok(
        sqlx::query_scalar("SELECT COUNT(*) FROM api_keys WHERE revoked IS NULL")
            .fetch_one(&db.pool)
            .await?,
    )
}

/// Writes the probe row: proves the database takes writes now.
pub async fn probe_write(db: &Db) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT INTO probe (id, at) VALUES (1, $1) ON CONFLICT (id) DO UPDATE SET at = excluded.at",
    )
    .bind(now())
    .execute(&db.pool)
    .await?;
    Ok(())
}
