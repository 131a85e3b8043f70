//! `wetgrip serve`: the HTTP service (API and workers) in this process.

use anyhow::{bail, Context as _};

use clap::Args;

/// The arguments.
#[derive(Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "WETGRIP_BIND", default_value = "127.0.0.1:8080")]
    pub bind: std::net::SocketAddr,
    /// SQLite database file (created with its schema if absent).
    #[arg(long, env = "WETGRIP_DATABASE", default_value = "./wetgrip.db")]
    pub database: String,
    /// Worker pool size [default: the number of cores].
    #[arg(long, env = "WETGRIP_WORKERS")]
    pub workers: Option<usize>,
    /// Most queued jobs before new ones get 503.
    #[arg(long, env = "WETGRIP_MAX_QUEUE", default_value_t = 1000)]
    pub max_queue: i64,
    /// Largest request body, bytes.
    #[arg(long, env = "WETGRIP_BODY_LIMIT", default_value_t = 64 * 1024 * 1024)]
    pub body_limit: usize,
    /// Attempts before a job that keeps being interrupted fails.
    #[arg(long, env = "WETGRIP_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: i64,
    /// Seconds running jobs may take to finish at shutdown before they return to the queue.
    #[arg(long, env = "WETGRIP_GRACE_S", default_value_t = 10)]
    pub grace_s: u64,
    /// Log format: text or json.
    #[arg(long, env = "WETGRIP_LOG_FORMAT", default_value = "text")]
    pub log_format: String,
}

pub fn run(a: ServeArgs) -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| "info,sqlx=warn".into());
    match a.log_format.as_str() {
        "json" => tracing_subscriber::fmt()
            .json()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .init(),
        "text" => tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .init(),
        other => bail!("--log-format: '{other}' is not one of text, json"),
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = a.workers.unwrap_or(cores).max(1);
    let config = wetgrip_service::Config {
        bind: a.bind,
        database: a.database,
        workers,
        solver_threads: (cores / workers).max(1),
        max_queue: a.max_queue,
        body_limit: a.body_limit,
        max_attempts: a.max_attempts,
        grace: std::time::Duration::from_secs(a.grace_s),
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        let server = wetgrip_service::Server::bind(config).await?;
        eprintln!("wetgrip listening on http://{}", server.addr);
        server.run(wetgrip_service::shutdown_signal()).await?;
        Ok(())
    })
}
