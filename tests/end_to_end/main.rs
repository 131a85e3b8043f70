//! The end-to-end suite, one test binary: the `wetgrip` binary as users run
//! it, from the command line and as a server.

#[path = "../../crates/wetgrip-service/tests/support/mod.rs"]
mod support;

mod cli;
mod cluster;
mod service;
