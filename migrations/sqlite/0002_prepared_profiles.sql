-- A profile is read and prepared once, at upload: its prepared samples
-- (x, h in m as little-endian f64 pairs), the hash of its cropped samples and
-- its spectrum document are kept beside the raw upload. Rows from before
-- have NULL samples and are prepared once at start.
ALTER TABLE profiles ADD COLUMN samples BLOB;
ALTER TABLE profiles ADD COLUMN dropouts INTEGER NOT NULL DEFAULT 0;
ALTER TABLE profiles ADD COLUMN cropped_sha256 TEXT NOT NULL DEFAULT '';
ALTER TABLE profiles ADD COLUMN spectrum TEXT;
ALTER TABLE profiles ADD COLUMN spectrum_error TEXT;
