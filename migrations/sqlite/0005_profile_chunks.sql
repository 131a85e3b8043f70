-- A profile's raw upload and prepared samples, in chunks of at most 1 MiB.
-- SQLite copies a bound value and then builds the row's record from it, so
-- a 40 MB survey line stored in one row cost twice its size again inside
-- SQLite at insert (and reading any column after it walked its overflow
-- pages); a chunk costs a chunk. A reader concatenates a kind's chunks in
-- `seq` order.
CREATE TABLE profile_chunks (
    profile_id TEXT NOT NULL REFERENCES profiles (id) ON DELETE CASCADE,
    kind TEXT NOT NULL CHECK (kind IN ('raw', 'samples')),
    seq INTEGER NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (profile_id, kind, seq)
);
INSERT INTO profile_chunks (profile_id, kind, seq, data)
    SELECT id, 'raw', 0, raw FROM profiles;
INSERT INTO profile_chunks (profile_id, kind, seq, data)
    SELECT id, 'samples', 0, samples FROM profiles WHERE samples IS NOT NULL;
-- Bytes of the prepared samples; NULL until the row is prepared.
ALTER TABLE profiles ADD COLUMN samples_bytes INTEGER;
UPDATE profiles SET samples_bytes = length(samples) WHERE samples IS NOT NULL;
ALTER TABLE profiles DROP COLUMN raw;
ALTER TABLE profiles DROP COLUMN samples;
