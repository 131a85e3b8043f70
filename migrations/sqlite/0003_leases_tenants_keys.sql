-- Claims with a fencing token, tenants and their quotas, API keys.
--
-- `claim` counts a job's claims; a worker writes progress or a result only
-- while the row still carries its claim and status 'running' (a dismissal
-- or a reclaimed lease makes its late writes no-ops).
ALTER TABLE jobs ADD COLUMN claim INTEGER NOT NULL DEFAULT 0;
-- The job's estimated work (ERE x arm x steps), for the tenant's quota.
ALTER TABLE jobs ADD COLUMN work REAL NOT NULL DEFAULT 0;
-- The tenant owning a row; NULL marks the built-ins, readable by all and
-- deletable by none. Rows from before tenants belong to 'local', the tenant
-- of a server running open on loopback.
ALTER TABLE jobs ADD COLUMN tenant TEXT NOT NULL DEFAULT 'local';
ALTER TABLE profiles ADD COLUMN tenant TEXT DEFAULT 'local';
ALTER TABLE materials ADD COLUMN tenant TEXT DEFAULT 'local';
UPDATE profiles SET tenant = NULL WHERE id = 'captif-station-0';
UPDATE materials SET tenant = NULL WHERE builtin = 1;
-- Bytes a profile holds (upload and prepared samples), for the storage quota.
ALTER TABLE profiles ADD COLUMN bytes INTEGER NOT NULL DEFAULT 0;
UPDATE profiles SET bytes = length(raw) + coalesce(length(samples), 0);

CREATE INDEX jobs_by_tenant ON jobs (tenant, status);
CREATE INDEX profiles_by_tenant ON profiles (tenant, created);
CREATE INDEX materials_by_tenant ON materials (tenant, created);

-- API keys: only the SHA-256 of a key is kept (a key is 256 random bits,
-- so a plain hash is enough); `prefix` is its first characters, for people.
CREATE TABLE api_keys (
    id TEXT PRIMARY KEY,
    tenant TEXT NOT NULL,
    sha256 TEXT NOT NULL UNIQUE,
    prefix TEXT NOT NULL,
    created TEXT NOT NULL,
    revoked TEXT
);

-- What /readyz writes to prove the database takes writes.
CREATE TABLE probe (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    at TEXT NOT NULL
);
