-- The service's store: uploaded profiles and materials, jobs and their results.
CREATE TABLE profiles (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    format TEXT NOT NULL,
    unit TEXT,
    spacing_mm REAL,
    crop_start_mm REAL,
    crop_end_mm REAL,
    raw BLOB NOT NULL,
    sha256 TEXT NOT NULL,
    metrics TEXT NOT NULL,
    created TEXT NOT NULL
);

CREATE TABLE materials (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    document TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    builtin INTEGER NOT NULL DEFAULT 0,
    created TEXT NOT NULL
);

CREATE TABLE jobs (
    id TEXT PRIMARY KEY,
    process_id TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('accepted', 'running', 'successful', 'failed', 'dismissed')),
    message TEXT,
    progress INTEGER NOT NULL DEFAULT 0,
    inputs TEXT NOT NULL,
    -- A finished job outlives its profile; its inputs keep the id, its result the hash.
    profile_id TEXT REFERENCES profiles (id) ON DELETE SET NULL,
    material_id TEXT NOT NULL REFERENCES materials (id),
    created TEXT NOT NULL,
    started TEXT,
    finished TEXT,
    updated TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    lease_until INTEGER,
    cancel_requested INTEGER NOT NULL DEFAULT 0
);

CREATE INDEX jobs_by_status ON jobs (status, created);

CREATE TABLE results (
    job_id TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    document TEXT NOT NULL
);
