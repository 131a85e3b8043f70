//! `wetgrip serve`: the HTTP service (API and workers) in this process;
//! `wetgrip worker`: workers only, no HTTP, on a database shared with API
//! nodes (`serve --workers 0`).

use anyhow::{bail, Context as _};
use clap::Args;
use std::time::Duration;

/// What API and worker nodes share: every one also a `WETGRIP_*` variable.
#[derive(Args)]
pub struct NodeArgs {
    /// The database: a SQLite file (created with its schema if absent; one
    /// process owns it) or a PostgreSQL URL, postgres://USER:PASSWORD@HOST/DB,
    /// shared by any number of API and worker nodes.
    #[arg(long, env = "WETGRIP_DATABASE", default_value = "./wetgrip.db")]
    pub database: String,
    /// Worker pool size [default: the number of cores].
    #[arg(long, env = "WETGRIP_WORKERS")]
    pub workers: Option<usize>,
    /// Attempts before a unit of work that keeps being interrupted fails.
    #[arg(long, env = "WETGRIP_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: i64,
    /// Seconds running units may take to finish at shutdown before they return to the queue.
    #[arg(long, env = "WETGRIP_GRACE_S", default_value_t = 10)]
    pub grace_s: u64,
    /// Longest any job may run, s (each also gets a budget from its work).
    #[arg(long, env = "WETGRIP_JOB_TIME_LIMIT_S", default_value_t = 86_400)]
    pub job_time_limit_s: u64,
    /// Seconds a unit's lease lasts without a heartbeat (one a second); a
    /// unit whose lease ran out is queued again for any node.
    #[arg(long, env = "WETGRIP_LEASE_S", default_value_t = 30)]
    pub lease_s: i64,
    /// Most database connections this node holds (PostgreSQL serves every
    /// node's from its max_connections, 100 by default).
    #[arg(long, env = "WETGRIP_DB_CONNECTIONS", default_value_t = wetgrip_service::store::CONNECTIONS)]
    pub db_connections: u32,
    /// Log format: text or json.
    #[arg(long, env = "WETGRIP_LOG_FORMAT", default_value = "text")]
    pub log_format: String,
}

/// `wetgrip worker`'s arguments.
#[derive(Args)]
pub struct WorkerArgs {
    #[command(flatten)]
    pub node: NodeArgs,
}

/// The arguments: every one also a `WETGRIP_*` variable.
#[derive(Args)]
pub struct ServeArgs {
    /// Address to listen on. Beyond loopback the server needs API keys (`wetgrip keys create`).
    #[arg(long, env = "WETGRIP_BIND", default_value = "127.0.0.1:8080")]
    pub bind: std::net::SocketAddr,
    #[command(flatten)]
    pub node: NodeArgs,
    /// Most queued jobs before new ones get 503.
    #[arg(long, env = "WETGRIP_MAX_QUEUE", default_value_t = 1000)]
    pub max_queue: i64,
    /// Largest request body, bytes.
    #[arg(long, env = "WETGRIP_BODY_LIMIT", default_value_t = 64 * 1024 * 1024)]
    pub body_limit: usize,
    /// Most EREs per job.
    #[arg(long, env = "WETGRIP_MAX_ELEMENTS", default_value_t = 1_000_000)]
    pub max_elements: usize,
    /// Most velocities per job.
    #[arg(long, env = "WETGRIP_MAX_VELOCITIES", default_value_t = 20)]
    pub max_velocities: usize,
    /// Most work per job, ERE x arm x steps (about 1 ns each on one core).
    #[arg(long, env = "WETGRIP_MAX_JOB_WORK", default_value_t = 1e13)]
    pub max_job_work: f64,
    /// Most memory a job may need, MiB (estimated at submission).
    #[arg(long, env = "WETGRIP_MAX_JOB_MEMORY_MIB", default_value_t = 4096.0)]
    pub max_job_memory_mib: f64,
    /// Most queued and running work per tenant, ERE x arm x steps.
    #[arg(long, env = "WETGRIP_TENANT_MAX_WORK", default_value_t = 2e13)]
    pub tenant_max_work: f64,
    /// Most stored profile bytes per tenant, MiB.
    #[arg(long, env = "WETGRIP_TENANT_MAX_STORAGE_MIB", default_value_t = 2048)]
    pub tenant_max_storage_mib: i64,
    /// Seconds a client may take to send a request's headers.
    #[arg(long, env = "WETGRIP_HEADER_TIMEOUT_S", default_value_t = 10)]
    pub header_timeout_s: u64,
    /// Seconds a request may take (its body and its answer's headers).
    #[arg(long, env = "WETGRIP_REQUEST_TIMEOUT_S", default_value_t = 120)]
    pub request_timeout_s: u64,
    /// Most open connections (more wait in the backlog).
    #[arg(long, env = "WETGRIP_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// A host name clients use for this server (repeatable, or comma-separated in the variable).
    #[arg(
        long = "allowed-host",
        env = "WETGRIP_ALLOWED_HOSTS",
        value_delimiter = ','
    )]
    pub allowed_hosts: Vec<String>,
}

/// Logs to stderr in `format`.
fn init_logs(format: &str) -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| "info,sqlx=warn".into());
    match format {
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
    Ok(())
}

/// The configuration of a node from what every node takes.
fn node_config(bind: std::net::SocketAddr, a: NodeArgs) -> wetgrip_service::Config {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = a.workers.unwrap_or(cores);
    let mut config = wetgrip_service::Config::new(bind, a.database);
    config.workers = workers;
    config.solver_threads = (cores / workers.max(1)).max(1);
    config.max_attempts = a.max_attempts;
    config.grace = Duration::from_secs(a.grace_s);
    config.budget_max = Duration::from_secs(a.job_time_limit_s);
    config.lease_s = a.lease_s.max(1);
    config.db_connections = a.db_connections.max(1);
    config
}

pub fn run(a: ServeArgs) -> anyhow::Result<()> {
    init_logs(&a.node.log_format)?;
    let mut config = node_config(a.bind, a.node);
    config.max_queue = a.max_queue;
    config.body_limit = a.body_limit;
    config.limits = wetgrip_core::JobLimits {
        max_elements: a.max_elements,
        max_velocities: a.max_velocities,
        max_work: a.max_job_work,
        max_memory_bytes: a.max_job_memory_mib * 1024.0 * 1024.0,
    };
    config.tenant_max_work = a.tenant_max_work;
    config.tenant_max_storage_bytes = a.tenant_max_storage_mib.saturating_mul(1024 * 1024);
    config.header_timeout = Duration::from_secs(a.header_timeout_s.max(1));
    config.request_timeout = Duration::from_secs(a.request_timeout_s.max(1));
    config.max_connections = a.max_connections.max(1);
    config.allowed_hosts = a.allowed_hosts;
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        let server = wetgrip_service::Server::bind(config).await?;
        if server.access() == wetgrip_service::Access::Open {
            eprintln!(
                "wetgrip: no API key configured; open to this machine only (every request is tenant '{}')",
                wetgrip_service::OPEN_TENANT
            );
        }
        eprintln!("wetgrip listening on http://{}", server.addr);
        server.run(wetgrip_service::shutdown_signal()).await?;
        Ok(())
    })
}

/// `wetgrip worker`: claims and runs units of work until SIGTERM or ctrl-c.
pub fn run_worker(a: WorkerArgs) -> anyhow::Result<()> {
    init_logs(&a.node.log_format)?;
    // Never bound: a worker node serves no HTTP.
    let config = node_config(([127, 0, 0, 1], 0).into(), a.node);
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        eprintln!("wetgrip worker running {} worker(s)", config.workers);
        wetgrip_service::work(config, wetgrip_service::shutdown_signal()).await?;
        Ok(())
    })
}
