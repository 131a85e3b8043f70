//! wetgrip-service: the HTTP service around the core. OGC API - Processes
//! jobs over the chain solver, profile and material uploads, SQLite storage
//! and a worker pool. The data flows one way: upload -> [`catalog`] (read and
//! prepared once) -> job -> [`worker`] -> result -> [`store`].
//!
//! - [`http`]: the API, one file per resource, and its problem+json errors;
//! - [`catalog`]: profiles and materials read, checked, prepared and loaded;
//! - [`store`]: the SQLite store, its rows and its errors;
//! - [`worker`]: the worker pool and the lease sweep;
//! - [`keys`]: API keys, each a tenant;
//! - [`events`]: how a job's changes reach the streams that follow it;
//! - [`state`], [`server`]: what handlers and workers share; bind and serve.

pub mod catalog;
pub mod events;
pub mod http;
pub mod keys;
pub mod server;
pub mod state;
pub mod store;
pub mod worker;

pub use server::{shutdown_signal, work, Server, ServiceError};
pub use state::{Access, AppState, Config, OPEN_TENANT, PROCESS_ID};
