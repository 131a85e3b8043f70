//! Units of work (MODEL.md 7.1): one row per (segment, patch, velocity) of
//! a job, claimed, leased and stored on its own under the rules of the
//! job claims: a fencing token per unit (`claim`), a lease renewed while
//! it runs, every write conditional on both and on its job still running.
//!
//! A job's life over its units: `accepted` until its first unit is
//! claimed, then `running`; when none is held, queued or running any more,
//! one worker claims the job's assembly (the job's own `claim` and
//! `lease_until`, which are otherwise unset while units run) and writes the
//! result under that claim.

use super::{epoch_sql, now, Backend, Db, StoreError};
use sqlx::AnyConnection;

/// A unit as planned at submission.
#[derive(Debug, Clone, Copy)]
pub struct NewUnit {
    /// Its index in the job's plan.
    pub idx: i64,
    /// Survey segment (0 for a single profile).
    pub segment: i64,
    /// Patch within the segment.
    pub patch: i64,
    /// Index of its velocity in the job's inputs.
    pub velocity: i64,
    /// Waiting for the precision target to ask for it.
    pub held: bool,
}

/// A unit a worker claimed.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct ClaimedUnit {
    /// Its job.
    pub job_id: String,
    /// Its index in the job's plan.
    pub idx: i64,
    /// Its fencing token.
    pub claim: i64,
    /// Attempts made, this one included.
    pub attempts: i64,
}

/// Where a unit is, for the precision target and the assembly.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct UnitState {
    /// Its index in the job's plan.
    pub idx: i64,
    /// `held`, `queued`, `running`, `done`, `failed`, `skipped` or `dismissed`.
    pub status: String,
    /// Its mu when done.
    pub mu: Option<f64>,
}

/// A unit's stored outcome, for the assembly.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct UnitOutcome {
    /// Its index in the job's plan.
    pub idx: i64,
    /// `done` or `failed` (the rest were not run).
    pub status: String,
    /// The unit's result document when done.
    pub result: Option<String>,
    /// Why it failed.
    pub error: Option<String>,
}

/// Inserts a job's units, in the caller's transaction.
pub(super) async fn insert_units(
    tx: &mut AnyConnection,
    job_id: &str,
    units: &[NewUnit],
) -> Result<(), StoreError> {
    for u in units {
        sqlx::query(
            "INSERT INTO units (job_id, idx, segment, patch, velocity, status) VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(job_id)
        .bind(u.idx)
        .bind(u.segment)
        .bind(u.patch)
        .bind(u.velocity)
        .bind(if u.held { "held" } else { "queued" })
        .execute(&mut *tx)
        .await?;
    }
    Ok(())
}

/// Plans units for a job stored before units existed (at start).
pub async fn add_units(db: &Db, job_id: &str, units: &[NewUnit]) -> Result<(), StoreError> {
    let mut tx = db.write().await?;
    let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM units WHERE job_id = $1")
        .bind(job_id)
        .fetch_one(&mut *tx)
        .await?;
    if n == 0 {
        insert_units(&mut tx, job_id, units).await?;
    }
    tx.commit().await?;
    Ok(())
}

/// Queued or running jobs without units (stored before units existed).
pub async fn jobs_without_units(db: &Db) -> Result<Vec<String>, StoreError> {
    Ok(sqlx::query_scalar(
        "SELECT id FROM jobs WHERE status IN ('accepted', 'running')
           AND NOT EXISTS (SELECT 1 FROM units WHERE job_id = jobs.id) ORDER BY created, id",
    )
    .fetch_all(&db.pool)
    .await?)
}

/// Claims one queued unit with a lease of `lease_s` seconds and a new
/// fencing token, and marks its job running. Fair across jobs: the unit
/// comes from the live job with the fewest running units (the oldest of
/// those), so one big job takes every idle worker and a small job queued
/// behind it still gets the next free one.
///
/// On PostgreSQL the unit is picked `FOR UPDATE SKIP LOCKED`, as queues
/// on it do: claimers on any number of nodes never wait for each other and
/// never get the same unit (its `status = 'queued'` and the fencing token
/// decide). The job is marked in a statement of its own, so a claim holds
/// one row lock at a time and cannot deadlock with a dismissal, which
/// locks the job and then its units.
pub async fn claim_unit(db: &Db, lease_s: i64) -> Result<Option<ClaimedUnit>, StoreError> {
    let claim = format!(
        "UPDATE units SET status = 'running', claim = claim + 1, attempts = attempts + 1,
                          lease_until = {} + $1, progress = 0",
        epoch_sql(db.backend)
    );
    // The engines differ only in how the one row is picked.
    let unit: Option<ClaimedUnit> = match db.backend {
        Backend::Sqlite => {
            sqlx::query_as(&format!(
                "{claim}
                 WHERE rowid = (
                     SELECT u.rowid FROM units u
                     WHERE u.status = 'queued' AND u.job_id = (
                         SELECT j.id FROM jobs j
                         WHERE j.status IN ('accepted', 'running')
                           AND EXISTS (SELECT 1 FROM units q WHERE q.job_id = j.id AND q.status = 'queued')
                         ORDER BY (SELECT COUNT(*) FROM units r WHERE r.job_id = j.id AND r.status = 'running'),
                                  j.created, j.id
                         LIMIT 1)
                     ORDER BY u.idx LIMIT 1)
                   AND status = 'queued'
                 RETURNING job_id, idx, claim, attempts"
            ))
            .bind(lease_s)
            .fetch_optional(&db.pool)
            .await?
        }
        Backend::Postgres => {
            sqlx::query_as(&format!(
                "{claim}
                 FROM (SELECT u.job_id, u.idx FROM units u JOIN jobs j ON j.id = u.job_id
                       WHERE u.status = 'queued' AND j.status IN ('accepted', 'running')
                       ORDER BY (SELECT COUNT(*) FROM units r WHERE r.job_id = u.job_id AND r.status = 'running'),
                                j.created, j.id, u.idx
                       LIMIT 1
                       FOR UPDATE OF u SKIP LOCKED) AS pick
                 WHERE units.job_id = pick.job_id AND units.idx = pick.idx AND units.status = 'queued'
                 RETURNING units.job_id, units.idx, units.claim, units.attempts"
            ))
            .bind(lease_s)
            .fetch_optional(&db.pool)
            .await?
        }
    };
    if let Some(u) = &unit {
        let t = now();
        let marked = sqlx::query(
            "UPDATE jobs SET status = 'running', started = COALESCE(started, $1), updated = $2,
                             attempts = CASE WHEN attempts > $3 THEN attempts ELSE $3 END
             WHERE id = $4 AND status IN ('accepted', 'running')",
        )
        .bind(&t)
        .bind(&t)
        .bind(u.attempts)
        .bind(&u.job_id)
        .execute(&db.pool)
        .await;
        if let Err(e) = marked {
            // Not run unless its job is running: give the unit back now,
            // with the attempt it did not make (or, if this fails too,
            // when its lease expires).
            let _ = sqlx::query(
                "UPDATE units SET status = 'queued', attempts = attempts - 1, progress = 0, lease_until = NULL
                 WHERE job_id = $1 AND idx = $2 AND claim = $3 AND status = 'running'",
            )
            .bind(&u.job_id)
            .bind(u.idx)
            .bind(u.claim)
            .execute(&db.pool)
            .await;
            return Err(e.into());
        }
    }
    Ok(unit)
}

/// Records a unit's progress (0-1) and renews its lease, if it still runs
/// under `claim` and its job still runs; false tells the worker to stop
/// (dismissed, or its lease was reclaimed) and write nothing more. The
/// job's progress is brought up to date with it.
pub async fn unit_heartbeat(
    db: &Db,
    u: &ClaimedUnit,
    progress: f64,
    lease_s: i64,
) -> Result<bool, StoreError> {
    let r = sqlx::query(&format!(
        "UPDATE units SET progress = $1, lease_until = {} + $2
         WHERE job_id = $3 AND idx = $4 AND claim = $5 AND status = 'running'
           AND EXISTS (SELECT 1 FROM jobs WHERE id = $6 AND status = 'running')",
        epoch_sql(db.backend)
    ))
    .bind(progress.clamp(0.0, 1.0))
    .bind(lease_s)
    .bind(&u.job_id)
    .bind(u.idx)
    .bind(u.claim)
    .bind(&u.job_id)
    .execute(&db.pool)
    .await?;
    if r.rows_affected() != 1 {
        return Ok(false);
    }
    let mut conn = db.pool.acquire().await?;
    refresh_progress(&mut conn, &u.job_id).await?;
    Ok(true)
}

/// Sets a running job's progress to its units done plus the running ones'
/// fractions, over the units it may still run (0-99: 100 is the result's).
async fn refresh_progress(conn: &mut AnyConnection, job_id: &str) -> Result<(), StoreError> {
    type Counts = (i64, i64, i64, i64, f64);
    let (finished, failed, running, counted, fractions): Counts = sqlx::query_as(
        "SELECT CAST(COALESCE(SUM(CASE WHEN status IN ('done', 'failed') THEN 1 ELSE 0 END), 0) AS BIGINT),
                CAST(COALESCE(SUM(CASE WHEN status = 'failed' THEN 1 ELSE 0 END), 0) AS BIGINT),
                CAST(COALESCE(SUM(CASE WHEN status = 'running' THEN 1 ELSE 0 END), 0) AS BIGINT),
                CAST(COALESCE(SUM(CASE WHEN status IN ('skipped', 'dismissed') THEN 0 ELSE 1 END), 0) AS BIGINT),
                CAST(COALESCE(SUM(CASE WHEN status = 'running' THEN progress ELSE 0.0 END), 0.0) AS DOUBLE PRECISION)
         FROM units WHERE job_id = $1",
    )
    .bind(job_id)
    .fetch_one(&mut *conn)
    .await?;
    let (progress, message) = progress_of(finished, failed, running, counted, fractions);
    sqlx::query(
        "UPDATE jobs SET progress = $1, message = $2, updated = $3 WHERE id = $4 AND status = 'running'",
    )
    .bind(progress)
    .bind(message)
    .bind(now())
    .bind(job_id)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

/// A job's progress, 0-99 (100 is the result's), and its message, from its
/// units: `finished` (done or failed, `failed` of them), `running` with
/// their `fractions` summed, over the `counted` it may still run.
pub(super) fn progress_of(
    finished: i64,
    failed: i64,
    running: i64,
    counted: i64,
    fractions: f64,
) -> (i64, String) {
    let share = (finished as f64 + fractions) / counted.max(1) as f64;
    let progress = ((100.0 * share) as i64).clamp(0, 99);
    let mut message = format!("units: {finished} of {counted} finished, {running} running");
    if failed > 0 {
        message.push_str(&format!(", {failed} failed"));
    }
    (progress, message)
}

/// What a finished unit left: its result document and mu, or its failure.
#[derive(Debug, Clone, Copy)]
pub enum Finished<'a> {
    /// Done: the unit's JSON result and its mu.
    Done(&'a str, f64),
    /// Failed with the reason.
    Failed(&'a str),
}

/// What [`finish_unit`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finish {
    /// The unit was not ours any more (dismissed or reclaimed): nothing stored.
    Lost,
    /// Stored; the job has units left.
    Stored,
    /// Stored, and it was the job's last: the caller holds the job's
    /// assembly under this claim.
    Assemble(i64),
}

/// Stores a unit's outcome under its claim and, in the same transaction,
/// releases the held units `release` names (the precision target, from
/// the job's unit states after this one) or, when nothing is left to run,
/// skips the held ones and claims the job's assembly with a lease of
/// `lease_s`. One transaction, so a crash never leaves a job whose units
/// are all finished but unassembled and unclaimable.
pub async fn finish_unit(
    db: &Db,
    u: &ClaimedUnit,
    outcome: Finished<'_>,
    release: impl FnOnce(&[UnitState]) -> Vec<i64>,
    lease_s: i64,
) -> Result<Finish, StoreError> {
    let mut tx = db.write().await?;
    lock_job(db, &mut tx, &u.job_id).await?;
    let (status, result, mu, error) = match outcome {
        Finished::Done(doc, mu) => ("done", Some(doc), Some(mu), None),
        Finished::Failed(why) => ("failed", None, None, Some(why)),
    };
    let r = sqlx::query(
        "UPDATE units SET status = $1, result = $2, mu = $3, error = $4, progress = 1, lease_until = NULL
         WHERE job_id = $5 AND idx = $6 AND claim = $7 AND status = 'running'
           AND EXISTS (SELECT 1 FROM jobs WHERE id = $8 AND status = 'running')",
    )
    .bind(status)
    .bind(result)
    .bind(mu)
    .bind(error)
    .bind(&u.job_id)
    .bind(u.idx)
    .bind(u.claim)
    .bind(&u.job_id)
    .execute(&mut *tx)
    .await?;
    if r.rows_affected() != 1 {
        return Ok(Finish::Lost);
    }
    let finish = advance(db, &mut tx, &u.job_id, release, lease_s).await?;
    refresh_progress(&mut tx, &u.job_id).await?;
    tx.commit().await?;
    Ok(finish)
}

/// On PostgreSQL, locks job `id`'s row for the rest of the transaction:
/// whoever finishes, settles or dismisses a job decides on its units one
/// at a time (SQLite's write transaction does this for every job).
async fn lock_job(db: &Db, tx: &mut AnyConnection, id: &str) -> Result<(), StoreError> {
    if db.backend == Backend::Postgres {
        sqlx::query("SELECT id FROM jobs WHERE id = $1 FOR UPDATE")
            .bind(id)
            .execute(&mut *tx)
            .await?;
    }
    Ok(())
}

async fn advance(
    db: &Db,
    tx: &mut AnyConnection,
    job_id: &str,
    release: impl FnOnce(&[UnitState]) -> Vec<i64>,
    lease_s: i64,
) -> Result<Finish, StoreError> {
    let states: Vec<UnitState> =
        sqlx::query_as("SELECT idx, status, mu FROM units WHERE job_id = $1 ORDER BY idx")
            .bind(job_id)
            .fetch_all(&mut *tx)
            .await?;
    let mut released = 0;
    for idx in release(&states) {
        released += sqlx::query(
            "UPDATE units SET status = 'queued' WHERE job_id = $1 AND idx = $2 AND status = 'held'",
        )
        .bind(job_id)
        .bind(idx)
        .execute(&mut *tx)
        .await?
        .rows_affected();
    }
    let busy = states
        .iter()
        .any(|s| s.status == "queued" || s.status == "running");
    if released > 0 || busy {
        return Ok(Finish::Stored);
    }
    sqlx::query("UPDATE units SET status = 'skipped' WHERE job_id = $1 AND status = 'held'")
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
    Ok(claim_assembly(db, tx, job_id, lease_s)
        .await?
        .map_or(Finish::Stored, Finish::Assemble))
}

/// Claims the assembly of `job_id` if all its units are finished and no
/// one holds it: a new job claim (the fencing token of the result write)
/// with a lease of `lease_s`.
async fn claim_assembly(
    db: &Db,
    tx: &mut AnyConnection,
    job_id: &str,
    lease_s: i64,
) -> Result<Option<i64>, StoreError> {
    Ok(sqlx::query_scalar(&format!(
        "UPDATE jobs SET claim = claim + 1, lease_until = {} + $1, updated = $2, message = 'assembling the result',
                         status = 'running', started = COALESCE(started, $2)
         WHERE id = $3 AND status IN ('accepted', 'running') AND lease_until IS NULL
           AND NOT EXISTS (SELECT 1 FROM units WHERE job_id = jobs.id AND status IN ('held', 'queued', 'running'))
         RETURNING claim",
        epoch_sql(db.backend)
    ))
    .bind(lease_s)
    .bind(now())
    .bind(job_id)
    .fetch_optional(&mut *tx)
    .await?)
}

/// A job whose units are all finished or held, with nothing queued or
/// running and no one holding its assembly: one a worker left between its
/// last unit and the assembly, or whose assembly lease expired (or one
/// still `accepted` because the claim that would have marked it running
/// failed, whose units then failed after their attempts). The caller
/// settles it with [`release_or_claim`].
pub async fn unsettled_job(db: &Db) -> Result<Option<String>, StoreError> {
    Ok(sqlx::query_scalar(
        "SELECT id FROM jobs WHERE status IN ('accepted', 'running') AND lease_until IS NULL
           AND EXISTS (SELECT 1 FROM units WHERE job_id = jobs.id)
           AND NOT EXISTS (SELECT 1 FROM units WHERE job_id = jobs.id AND status IN ('queued', 'running'))
         ORDER BY created, id LIMIT 1",
    )
    .fetch_optional(&db.pool)
    .await?)
}

/// For a job with nothing queued or running: releases the held units
/// `release` names or, if none, skips the held units and claims the
/// assembly (what [`finish_unit`] does after a unit).
pub async fn release_or_claim(
    db: &Db,
    job_id: &str,
    release: impl FnOnce(&[UnitState]) -> Vec<i64>,
    lease_s: i64,
) -> Result<Finish, StoreError> {
    let mut tx = db.write().await?;
    lock_job(db, &mut tx, job_id).await?;
    let finish = advance(db, &mut tx, job_id, release, lease_s).await?;
    tx.commit().await?;
    Ok(finish)
}

/// Every finished unit's outcome, for the assembly.
pub async fn unit_outcomes(db: &Db, job_id: &str) -> Result<Vec<UnitOutcome>, StoreError> {
    Ok(sqlx::query_as(
        "SELECT idx, status, result, error FROM units WHERE job_id = $1 AND status IN ('done', 'failed') ORDER BY idx",
    )
    .bind(job_id)
    .fetch_all(&db.pool)
    .await?)
}

/// The SET clause returning running units to the queue, or failing those
/// that used their attempts: $1 max attempts, $2 the failure's message.
const UNIT_REQUEUE_SET: &str = "status = CASE WHEN attempts >= $1 THEN 'failed' ELSE 'queued' END,
     error = CASE WHEN attempts >= $1 THEN $2 ELSE NULL END,
     progress = 0, lease_until = NULL";

/// Returns a unit running under `claim` to the queue (shutdown), or fails
/// it when it has used its attempts.
pub async fn requeue_unit(
    db: &Db,
    u: &ClaimedUnit,
    max_attempts: i64,
    why: &str,
) -> Result<bool, StoreError> {
    let r = sqlx::query(&format!(
        "UPDATE units SET {UNIT_REQUEUE_SET} WHERE job_id = $3 AND idx = $4 AND claim = $5 AND status = 'running'"
    ))
    .bind(max_attempts)
    .bind(format!("failed after {max_attempts} attempts; last: {why}"))
    .bind(&u.job_id)
    .bind(u.idx)
    .bind(u.claim)
    .execute(&db.pool)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// Units and assemblies left running by a process that is gone (at the
/// start of a SQLite server, which holds the database's lock, so nothing
/// else can be running them): units back to the queue (or failed after
/// their attempts: a unit that crashed the server on each attempt is not
/// retried forever), assemblies free to be claimed again. Returns the
/// units moved. A PostgreSQL node never calls it: other nodes may be
/// running those units, which return only when their lease expires.
pub async fn recover_units(db: &Db, max_attempts: i64) -> Result<u64, StoreError> {
    let mut tx = db.write().await?;
    let r = sqlx::query(&format!(
        "UPDATE units SET {UNIT_REQUEUE_SET} WHERE status = 'running'"
    ))
    .bind(max_attempts)
    .bind(format!(
        "failed: the server stopped during each of its {max_attempts} attempts"
    ))
    .execute(&mut *tx)
    .await?;
    sqlx::query("UPDATE jobs SET lease_until = NULL WHERE status = 'running'")
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(r.rows_affected())
}

/// Units whose lease expired go back to the queue (or fail after their
/// attempts) and expired assemblies become claimable again. Returns the
/// jobs concerned. Any number of nodes may sweep at once: on PostgreSQL
/// a unit another transaction holds is skipped (swept next time), so a
/// sweep never waits on a row lock and never deadlocks.
pub async fn sweep_units(db: &Db, max_attempts: i64) -> Result<Vec<String>, StoreError> {
    let epoch = epoch_sql(db.backend);
    let expired = match db.backend {
        Backend::Sqlite => format!("status = 'running' AND lease_until < {epoch}"),
        Backend::Postgres => format!(
            "(job_id, idx) IN (SELECT job_id, idx FROM units
                               WHERE status = 'running' AND lease_until < {epoch}
                               FOR UPDATE SKIP LOCKED)"
        ),
    };
    let mut ids: Vec<String> = sqlx::query_scalar(&format!(
        "UPDATE units SET {UNIT_REQUEUE_SET} WHERE {expired} RETURNING job_id"
    ))
    .bind(max_attempts)
    .bind(format!(
        "failed: its lease expired on each of its {max_attempts} attempts"
    ))
    .fetch_all(&db.pool)
    .await?;
    let expired_jobs = match db.backend {
        Backend::Sqlite => format!("status = 'running' AND lease_until < {epoch}"),
        Backend::Postgres => format!(
            "id IN (SELECT id FROM jobs WHERE status = 'running' AND lease_until < {epoch}
                    FOR UPDATE SKIP LOCKED)"
        ),
    };
    let jobs: Vec<String> = sqlx::query_scalar(&format!(
        "UPDATE jobs SET lease_until = NULL WHERE {expired_jobs} RETURNING id"
    ))
    .fetch_all(&db.pool)
    .await?;
    ids.extend(jobs);
    ids.sort();
    ids.dedup();
    Ok(ids)
}
