use super::*;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use std::str::FromStr;

/// A fresh database file in the system's temporary folder, removed on drop.
struct TempDb(std::path::PathBuf);

impl TempDb {
    fn new() -> TempDb {
        TempDb(std::env::temp_dir().join(format!("wetgrip-store-{}.db", uuid::Uuid::new_v4())))
    }
    fn path(&self) -> &str {
        self.0.to_str().unwrap()
    }
}

impl Drop for TempDb {
    fn drop(&mut self) {
        for suffix in ["", "-wal", "-shm"] {
            let _ = std::fs::remove_file(format!("{}{suffix}", self.path()));
        }
    }
}

fn profile_row(id: &str, tenant: Option<&str>) -> ProfileRow {
    ProfileRow {
        id: id.into(),
        name: "line".into(),
        format: "csv".into(),
        unit: None,
        spacing_mm: None,
        crop_start_mm: None,
        crop_end_mm: None,
        sha256: "00".into(),
        metrics: Json(serde_json::json!({})),
        created: now(),
        tenant: tenant.map(str::to_string),
    }
}

fn prepared_row(samples: Vec<u8>) -> PreparedRow {
    PreparedRow {
        samples,
        dropouts: 0,
        cropped_sha256: "11".into(),
        spectrum: None,
        spectrum_error: None,
        origin_mm: 0.0,
        dropout_index: Vec::new(),
        msd: "[]".into(),
    }
}

/// Bytes that differ from chunk to chunk, so that a chunk read out of
/// order or twice shows.
fn pattern(len: usize, seed: u64) -> Vec<u8> {
    let mut s = seed;
    (0..len)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 56) as u8
        })
        .collect()
}

async fn chunk_count(db: &Db, id: &str, kind: &str) -> i64 {
    sqlx::query_scalar("SELECT COUNT(*) FROM profile_chunks WHERE profile_id = $1 AND kind = $2")
        .bind(id)
        .bind(kind)
        .fetch_one(db.pool())
        .await
        .unwrap()
}

#[tokio::test]
async fn a_large_profile_is_stored_in_chunks_and_reads_back_bytewise() {
    let tmp = TempDb::new();
    let db = open(tmp.path()).await.unwrap();
    // 2.5 chunks of upload, just over 3 of samples.
    let raw = pattern(CHUNK_BYTES * 5 / 2, 1);
    let samples = pattern(CHUNK_BYTES * 3 + 16, 2);
    insert_profile(
        &db,
        &profile_row("p1", Some("t")),
        &raw,
        &prepared_row(samples.clone()),
        i64::MAX,
    )
    .await
    .unwrap();
    assert_eq!(chunk_count(&db, "p1", "raw").await, 3);
    assert_eq!(chunk_count(&db, "p1", "samples").await, 4);
    assert!(get_profile_raw(&db, "p1").await.unwrap() == raw);
    let back = get_prepared(&db, "p1").await.unwrap().unwrap();
    assert!(back.samples == samples);
    // The quota counts both, as before chunks.
    let bytes: i64 = sqlx::query_scalar("SELECT bytes FROM profiles WHERE id = 'p1'")
        .fetch_one(db.pool())
        .await
        .unwrap();
    assert_eq!(bytes as usize, raw.len() + samples.len());
    // Preparing again replaces the samples' chunks, not adds to them.
    let again = pattern(10, 3);
    set_prepared(&db, "p1", &prepared_row(again.clone()))
        .await
        .unwrap();
    assert_eq!(chunk_count(&db, "p1", "samples").await, 1);
    assert!(get_prepared(&db, "p1").await.unwrap().unwrap().samples == again);
    let bytes: i64 = sqlx::query_scalar("SELECT bytes FROM profiles WHERE id = 'p1'")
        .fetch_one(db.pool())
        .await
        .unwrap();
    assert_eq!(bytes as usize, raw.len() + again.len());
    // A missing chunk is damage, not shorter samples.
    sqlx::query("DELETE FROM profile_chunks WHERE profile_id = 'p1' AND kind = 'samples'")
        .execute(db.pool())
        .await
        .unwrap();
    assert!(matches!(
        get_prepared(&db, "p1").await,
        Err(StoreError::Damaged(_))
    ));
    set_prepared(&db, "p1", &prepared_row(again.clone()))
        .await
        .unwrap();
    // Deleting the profile deletes its chunks.
    delete_profile(&db, "t", "p1").await.unwrap();
    let left: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM profile_chunks")
        .fetch_one(db.pool())
        .await
        .unwrap();
    assert_eq!(left, 0);
    assert!(matches!(
        get_profile_raw(&db, "p1").await,
        Err(StoreError::NotFound(_))
    ));
}

#[tokio::test]
async fn rows_stored_in_one_piece_before_chunks_keep_their_bytes() {
    let tmp = TempDb::new();
    // The database as migration 0004 left it, with a prepared row and a row
    // from before samples were kept.
    {
        let opts = SqliteConnectOptions::from_str(&format!("sqlite://{}", tmp.path()))
            .unwrap()
            .create_if_missing(true)
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new().connect_with(opts).await.unwrap();
        let all = sqlx::migrate!("../../migrations/sqlite");
        let before = sqlx::migrate::Migrator {
            migrations: std::borrow::Cow::Owned(
                all.migrations
                    .iter()
                    .filter(|m| m.version < 5)
                    .cloned()
                    .collect(),
            ),
            ..all
        };
        before.run(&pool).await.unwrap();
        for (id, samples) in [("old", Some(pattern(3000, 5))), ("older", None)] {
            sqlx::query(
                "INSERT INTO profiles (id, name, format, raw, sha256, metrics, created, samples, dropouts,
                                       cropped_sha256, bytes, origin_mm, dropout_index, msd)
                 VALUES (?, 'n', 'csv', ?, 's', '{}', 'c', ?, 0, 'h', 0, 0.0, x'', '[]')",
            )
            .bind(id)
            .bind(pattern(5000, 4))
            .bind(samples)
            .execute(&pool)
            .await
            .unwrap();
        }
        pool.close().await;
    }
    let db = open(tmp.path()).await.unwrap();
    assert!(get_profile_raw(&db, "old").await.unwrap() == pattern(5000, 4));
    assert!(get_prepared(&db, "old").await.unwrap().unwrap().samples == pattern(3000, 5));
    assert!(get_profile_raw(&db, "older").await.unwrap() == pattern(5000, 4));
    assert!(get_prepared(&db, "older").await.unwrap().is_none());
    assert_eq!(
        profiles_without_samples(&db).await.unwrap(),
        vec!["older".to_string()]
    );
}

#[test]
fn a_postgres_url_is_logged_without_its_passwords() {
    let r = |s: &str| Location::parse(s).redacted();
    assert_eq!(
        r("postgres://wetgrip:s3cret@db:5432/wetgrip"),
        "postgres://wetgrip:***@db:5432/wetgrip"
    );
    assert_eq!(
        r("postgresql://u:p@ss@db/x?sslmode=require&password=also"),
        "postgresql://u:***@db/x?sslmode=require&password=***"
    );
    assert_eq!(r("postgres://db/x"), "postgres://db/x");
    assert_eq!(
        r("postgres://u:ab/c#d@h:5432/db"),
        "postgres://u:***@h:5432/db"
    );
    assert_eq!(
        r("postgres://u:p%40x@h/db?host=/run/pg"),
        "postgres://u:***@h/db?host=/run/pg"
    );
    assert_eq!(
        r("postgres:///db?host=/run/pg"),
        "postgres:///db?host=/run/pg"
    );
    assert_eq!(r("postgres://u@db/x?a=1"), "postgres://u@db/x?a=1");
    assert_eq!(r("sqlite://./w.db"), "./w.db");
    assert_eq!(Location::parse("w.db").backend(), Backend::Sqlite);
    assert_eq!(
        Location::parse("postgresql://db/x").backend(),
        Backend::Postgres
    );
}

#[tokio::test]
async fn a_sqlite_path_opens_the_file_the_file_system_names() {
    let dir = std::env::temp_dir().join(format!("wetgrip-path-{}", uuid::Uuid::new_v4()));
    let sub = dir.join("a dir #1").join("sub");
    std::fs::create_dir_all(&sub).unwrap();
    // `..`, a space and a `#`: the URL sqlx is given must not fold or cut
    // them (the lock file and /readyz use the path as given).
    let given = format!("{}/../w.db", sub.display());
    let db = open(&given).await.unwrap();
    probe_write(&db).await.unwrap();
    db.close().await;
    assert!(dir.join("a dir #1").join("w.db").exists());
    assert!(!sub.join("w.db").exists() && !dir.join("w.db").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
