//! The `wetgrip` binary: the core from the command line, and the service.

mod cli;

use clap::Parser;
use std::io::Write as _;
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut out = String::new();
    let outcome = cli::Cli::parse().run(&mut out);
    // A reader that closed the pipe early (`| head`) is not an error of ours.
    let _ = std::io::stdout().lock().write_all(out.as_bytes());
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wetgrip: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
