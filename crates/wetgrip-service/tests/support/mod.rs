//! What the HTTP tests share: a temporary directory, an HTTP client and the
//! job helpers. Included by the service crate's `tests/api.rs` and by the
//! end-to-end suite (`tests/end_to_end`), which drives the real binary.
#![allow(dead_code)]

use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use wetgrip_service::{Config, Server};

pub mod postgres;

/// A temporary folder, and the PostgreSQL server of a test on that
/// backend; both go when it is dropped.
pub struct TempDir(pub PathBuf, pub Option<postgres::Postgres>);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!(
            "wetgrip-{tag}-{}-{}",
            std::process::id(),
            uuid_like()
        ));
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p, None)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn uuid_like() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos()
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .unwrap()
}

/// The body of `GET url` as text (any status).
pub async fn get_text(c: &reqwest::Client, url: &str) -> String {
    c.get(url).send().await.unwrap().text().await.unwrap()
}

/// The body of `GET url` as JSON (any status).
pub async fn get_json(c: &reqwest::Client, url: &str) -> Value {
    c.get(url).send().await.unwrap().json().await.unwrap()
}

pub fn small_job(profile: &str) -> Value {
    json!({"inputs": {"profile": profile, "elements": 300, "spacing_um": 10.0, "slide_mm": 0.5, "velocities_m_s": [1.0, 10.0], "profile_offset_mm": 200.0}})
}

pub async fn wait_for(c: &reqwest::Client, base: &str, job: &str, want: &[&str]) -> Value {
    let t = Instant::now();
    loop {
        let s: Value = c
            .get(format!("{base}/jobs/{job}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if want.contains(&s["status"].as_str().unwrap_or("")) {
            return s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "job {job} stuck: {s}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

pub async fn submit(c: &reqwest::Client, base: &str, body: &Value) -> String {
    let r = c
        .post(format!("{base}/processes/wet-grip/execution"))
        .json(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let loc = r.headers()["location"].to_str().unwrap().to_string();
    loc.trim_start_matches("/jobs/").to_string()
}

pub fn assert_problem(v: &Value, status: u16) {
    assert_eq!(v["status"], status, "{v}");
    assert!(v["type"].as_str().unwrap().starts_with("https://"), "{v}");
    assert!(v["title"].is_string() && v["detail"].is_string(), "{v}");
}

/// Posts the built-in example's file as an upload of the caller's own
/// (cropped as the example is).
pub async fn post_example(c: &reqwest::Client, base: &str) -> reqwest::Response {
    let (a, b) = wetgrip_core::example::CROP_M;
    c.post(format!(
        "{base}/profiles?format=captif&unit=mm&crop_start_mm={}&crop_end_mm={}&spike_alpha=6&name=own",
        a * 1e3,
        b * 1e3
    ))
    .header("content-type", "text/plain")
    .body(wetgrip_core::example::BYTES.to_vec())
    .send()
    .await
    .unwrap()
}

/// Uploads the example as the caller's own profile; returns its id.
pub async fn upload_example(c: &reqwest::Client, base: &str) -> String {
    let r = post_example(c, base).await;
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    let v: Value = r.json().await.unwrap();
    v["id"].as_str().unwrap().to_string()
}

/// A server of this process on a random loopback port and a temporary database.
pub struct Running {
    pub base: String,
    pub db: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
    _dir: TempDir,
}

/// The store a test runs on: the integration suite runs every test that
/// is not about one engine on both (see [`on_both_backends`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

tokio::task_local! {
    static BACKEND: Backend;
}

/// Runs a test body with the servers it starts on `backend`.
pub async fn on<F: std::future::Future>(backend: Backend, body: F) -> F::Output {
    BACKEND.scope(backend, body).await
}

/// The backend of the running test (SQLite outside [`on`]).
pub fn backend() -> Backend {
    BACKEND.try_with(|b| *b).unwrap_or(Backend::Sqlite)
}

/// Each named `async fn` as two tests, `sqlite::NAME` and
/// `postgres::NAME`, the second `#[ignore = "needs PostgreSQL"]` so that
/// a machine without it shows it ignored, never passed (`.ci/run` runs it).
#[macro_export]
macro_rules! on_both_backends {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $name() {
                    super::support::on(super::support::Backend::Sqlite, super::$name()).await
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                #[ignore = "needs PostgreSQL"]
                async fn $name() {
                    super::support::on(super::support::Backend::Postgres, super::$name()).await
                }
            )*
        }
    };
}

/// Where a test's server keeps its data: a file in `dir`, or a database
/// on a PostgreSQL server of its own (kept in `dir`).
pub fn database(dir: &mut TempDir) -> String {
    match backend() {
        Backend::Sqlite => dir.0.join("wetgrip.db").to_string_lossy().into_owned(),
        Backend::Postgres => {
            let pg = dir
                .1
                .get_or_insert_with(|| postgres::Postgres::start("suite"));
            pg.database("wetgrip")
        }
    }
}

pub fn config(dir: &mut TempDir, workers: usize) -> Config {
    let mut c = Config::new("127.0.0.1:0".parse().unwrap(), database(dir));
    c.workers = workers;
    c.solver_threads = 1;
    c.grace = Duration::from_secs(2);
    c
}

pub async fn start_with(tag: &str, f: impl FnOnce(&mut Config)) -> Running {
    let mut dir = TempDir::new(tag);
    let mut c = config(&mut dir, 2);
    f(&mut c);
    serve(c, dir).await
}

/// Binds `c` and runs it in a task until [`Running::shutdown`].
async fn serve(c: Config, dir: TempDir) -> Running {
    let db = c.database.clone();
    let server = Server::bind(c).await.unwrap();
    let base = format!("http://{}", server.addr);
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        server
            .run(async move {
                let _ = rx.await;
            })
            .await
            .unwrap();
    });
    Running {
        base,
        db,
        stop: Some(tx),
        task: Some(task),
        _dir: dir,
    }
}

impl Running {
    /// The PostgreSQL server of a test on that backend.
    pub fn postgres(&mut self) -> Option<&mut postgres::Postgres> {
        self._dir.1.as_mut()
    }

    pub async fn shutdown(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            let _ = tokio::time::timeout(Duration::from_secs(20), t).await;
        }
    }
}

/// A server that needs keys: one key per tenant, made before it starts.
pub async fn start_with_keys(
    tag: &str,
    tenants: &[&str],
    f: impl FnOnce(&mut Config),
) -> (Running, Vec<String>) {
    let mut dir = TempDir::new(tag);
    let mut c = config(&mut dir, 1);
    f(&mut c);
    let db = wetgrip_service::store::open(&c.database).await.unwrap();
    let mut keys = Vec::new();
    for t in tenants {
        keys.push(wetgrip_service::keys::create(&db, t).await.unwrap().1);
    }
    db.close().await;
    let srv = serve(c, dir).await;
    let session: Value = client()
        .get(format!("{}/session", srv.base))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(session["access"], "keys");
    (srv, keys)
}

/// A client that sends `key` with every request.
pub fn client_with_key(key: &str) -> reqwest::Client {
    let mut h = reqwest::header::HeaderMap::new();
    h.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {key}").parse().unwrap(),
    );
    reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .default_headers(h)
        .build()
        .unwrap()
}
