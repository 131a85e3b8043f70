-- The PostgreSQL schema: the same tables and columns as SQLite's five
-- migrations (migrations/sqlite) leave, in PostgreSQL's types. A new
-- engine has no rows from before, so it starts at the current schema; a
-- change from here on is a migration in both folders.
--
-- Times shown to clients are RFC 3339 text written by the node; leases
-- (`lease_until`) are seconds since the epoch by the database's clock, so
-- nodes with skewed clocks agree on when a lease ends.

CREATE TABLE profiles (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    format TEXT NOT NULL,
    unit TEXT,
    spacing_mm DOUBLE PRECISION,
    crop_start_mm DOUBLE PRECISION,
    crop_end_mm DOUBLE PRECISION,
    sha256 TEXT NOT NULL,
    metrics TEXT NOT NULL,
    created TEXT NOT NULL,
    -- Prepared once at upload (NULL: prepare again at start).
    samples_bytes BIGINT,
    dropouts BIGINT NOT NULL DEFAULT 0,
    cropped_sha256 TEXT NOT NULL DEFAULT '',
    spectrum TEXT,
    spectrum_error TEXT,
    origin_mm DOUBLE PRECISION,
    dropout_index BYTEA,
    msd TEXT,
    alignment TEXT,
    -- NULL for a built-in.
    tenant TEXT DEFAULT 'local',
    bytes BIGINT NOT NULL DEFAULT 0
);

CREATE INDEX profiles_by_tenant ON profiles (tenant, created);

-- The upload as sent and the prepared samples, in chunks of 1 MiB.
CREATE TABLE profile_chunks (
    profile_id TEXT NOT NULL REFERENCES profiles (id) ON DELETE CASCADE,
    kind TEXT NOT NULL CHECK (kind IN ('raw', 'samples')),
    seq BIGINT NOT NULL,
    data BYTEA NOT NULL,
    PRIMARY KEY (profile_id, kind, seq)
);

CREATE TABLE materials (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    document TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    builtin BOOLEAN NOT NULL DEFAULT FALSE,
    created TEXT NOT NULL,
    tenant TEXT DEFAULT 'local'
);

CREATE INDEX materials_by_tenant ON materials (tenant, created);

CREATE TABLE jobs (
    id TEXT PRIMARY KEY,
    process_id TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('accepted', 'running', 'successful', 'failed', 'dismissed')),
    message TEXT,
    progress BIGINT NOT NULL DEFAULT 0,
    inputs TEXT NOT NULL,
    -- A finished job outlives its profile; its inputs keep the id, its result the hash.
    profile_id TEXT REFERENCES profiles (id) ON DELETE SET NULL,
    material_id TEXT NOT NULL REFERENCES materials (id),
    created TEXT NOT NULL,
    started TEXT,
    finished TEXT,
    updated TEXT NOT NULL,
    attempts BIGINT NOT NULL DEFAULT 0,
    -- The assembly's lease and fencing token (units carry their own).
    lease_until BIGINT,
    claim BIGINT NOT NULL DEFAULT 0,
    work DOUBLE PRECISION NOT NULL DEFAULT 0,
    tenant TEXT NOT NULL DEFAULT 'local'
);

CREATE INDEX jobs_by_status ON jobs (status, created);
CREATE INDEX jobs_by_tenant ON jobs (tenant, status);

CREATE TABLE results (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    document TEXT NOT NULL
);

-- A unit of work (MODEL.md 7.1): see migrations/sqlite/0004_units_of_work.sql.
CREATE TABLE units (
    job_id TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    idx BIGINT NOT NULL,
    segment BIGINT NOT NULL,
    patch BIGINT NOT NULL,
    velocity BIGINT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('held', 'queued', 'running', 'done', 'failed', 'skipped', 'dismissed')),
    claim BIGINT NOT NULL DEFAULT 0,
    attempts BIGINT NOT NULL DEFAULT 0,
    lease_until BIGINT,
    progress DOUBLE PRECISION NOT NULL DEFAULT 0,
    mu DOUBLE PRECISION,
    result TEXT,
    error TEXT,
    PRIMARY KEY (job_id, idx)
);

CREATE INDEX units_by_status ON units (status, job_id);
CREATE INDEX units_by_job ON units (job_id, status);

CREATE TABLE api_keys (
    id TEXT PRIMARY KEY,
    tenant TEXT NOT NULL,
    sha256 TEXT NOT NULL UNIQUE,
    prefix TEXT NOT NULL,
    created TEXT NOT NULL,
    revoked TEXT
);

CREATE TABLE probe (
    id BIGINT PRIMARY KEY CHECK (id = 1),
    at TEXT NOT NULL
);
