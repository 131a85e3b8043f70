-- A pavement, not a patch (MODEL.md 7.1): a job is split into units of work,
-- one per (segment, patch, velocity), each claimed, leased and stored on its own.

-- What a survey segment needs of its profile, kept at upload: where the
-- chainage starts, which prepared samples were dropouts (u32 little-endian
-- indices) and the MPD procedure's 100 mm segments (JSON [[start_m, msd_m|null]]).
-- Rows from before are prepared again from their raw upload at start.
ALTER TABLE profiles ADD COLUMN origin_mm REAL;
ALTER TABLE profiles ADD COLUMN dropout_index BLOB;
ALTER TABLE profiles ADD COLUMN msd TEXT;
-- A survey line's alignment, chainage -> WGS 84 longitude, latitude, as
-- JSON [[chainage_m, lon, lat]] (for results.geojson); NULL without one.
ALTER TABLE profiles ADD COLUMN alignment TEXT;

-- A unit: `held` waits for the precision target to ask for it, `skipped`
-- was never needed. `claim` is the unit's fencing token: a worker writes
-- its progress or result only while the row carries its claim and status
-- 'running'. `result` is the unit's JSON document (the core's UnitResult).
CREATE TABLE units (
    job_id TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    idx INTEGER NOT NULL,
    segment INTEGER NOT NULL,
    patch INTEGER NOT NULL,
    velocity INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('held', 'queued', 'running', 'done', 'failed', 'skipped', 'dismissed')),
    claim INTEGER NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    lease_until INTEGER,
    progress REAL NOT NULL DEFAULT 0,
    mu REAL,
    result TEXT,
    error TEXT,
    PRIMARY KEY (job_id, idx)
);

CREATE INDEX units_by_status ON units (status, job_id);
CREATE INDEX units_by_job ON units (job_id, status);
