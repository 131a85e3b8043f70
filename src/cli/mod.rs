//! The `wetgrip` command line: one file per command, as ripgrep's flags are,
//! each with its arguments and its run function. Commands write their output
//! to a `String` the binary prints once, so a closed pipe cannot interrupt
//! them halfway.

mod keys;
mod material;
mod persson;
mod profile_args;
mod serve;
mod simulate;
mod synth;
mod texture;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use std::path::Path;
use wetgrip_core::Material;

/// Appends a line to a command's output (writing to a String cannot fail).
macro_rules! out {
    ($o:expr) => {{
        $o.push('\n');
    }};
    ($o:expr, $($arg:tt)*) => {{
        let _ = writeln!($o, $($arg)*);
    }};
}
pub(crate) use out;

/// Default contact length N dx of MODEL.md 7 (30,000 x 3.3 um), m: sets
/// Persson's lowest wavenumber 2 pi / L.
const DEFAULT_CONTACT_LENGTH_M: f64 = 30_000.0 * 3.3e-6;

/// The command line.
#[derive(Parser)]
#[command(
    name = "wetgrip",
    version,
    about = "Wet-grip (hysteresis friction) potential of road pavements from texture profiles"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Texture metrics of a profile: MPD, ETD, rms height and slope, Hurst exponent.
    Texture(texture::TextureArgs),
    /// Validate a rubber material (default: the built-in one) and print its master curve.
    Material(material::MaterialArgs),
    /// Persson's hysteresis friction for a profile or a measured 2D spectrum.
    Persson(persson::PerssonArgs),
    /// Run a whole job (penetration then friction per velocity, and Persson) without the server.
    Simulate(Box<simulate::SimulateArgs>),
    /// A seeded synthetic self-affine survey line as CSV (distance_mm, height_mm).
    Synth(synth::SynthArgs),
    /// Run the HTTP service (OGC API - Processes jobs, SQLite, worker pool).
    Serve(Box<serve::ServeArgs>),
    /// Workers only, no HTTP: claim and run units of work from a database
    /// shared with API nodes (`serve --workers 0`), e.g. PostgreSQL.
    Worker(Box<serve::WorkerArgs>),
    /// API keys of a database: create, list, revoke.
    Keys(keys::KeysArgs),
}

impl Cli {
    /// Runs the command, appending what it prints to `out`.
    pub fn run(self, out: &mut String) -> anyhow::Result<()> {
        match self.command {
            Command::Texture(a) => texture::run(a, out),
            Command::Material(a) => material::run(a, out),
            Command::Persson(a) => persson::run(a, out),
            Command::Simulate(a) => simulate::run(*a, out),
            Command::Synth(a) => synth::run(a, out),
            Command::Serve(a) => serve::run(*a),
            Command::Worker(a) => serve::run_worker(*a),
            Command::Keys(a) => keys::run(a, out),
        }
    }
}

fn read_file(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| path.display().to_string())
}

fn to_json<T: serde::Serialize>(v: &T) -> anyhow::Result<String> {
    Ok(serde_json::to_string_pretty(v)?)
}

/// The material document at `path`, or the built-in material.
fn load_material(path: Option<&Path>) -> anyhow::Result<Material> {
    match path {
        None => Ok(Material::builtin()),
        Some(p) => {
            let bytes = read_file(p)?;
            let text = String::from_utf8(bytes)
                .map_err(|_| anyhow::anyhow!("{}: not UTF-8 text", p.display()))?;
            Material::from_json_str(&text).with_context(|| p.display().to_string())
        }
    }
}
