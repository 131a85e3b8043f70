//! `wetgrip simulate`: a whole job (penetration then friction per velocity,
//! and Persson) without the server.

use super::out;
use super::profile_args::ProfileArgs;
use super::{load_material, to_json};
use anyhow::bail;
use clap::Args;
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;
use wetgrip_core::{run_job, Control, JobInputs, JobProfile, Progress, RimControl};

/// The arguments.
#[derive(Args)]
pub struct SimulateArgs {
    /// The texture profile (default: the built-in example).
    #[arg(long)]
    pub profile: Option<PathBuf>,
    #[command(flatten)]
    pub profile_args: ProfileArgs,
    /// A material document (JSON); default: the built-in one.
    #[arg(long)]
    pub material: Option<PathBuf>,
    /// Sliding velocities, m/s, comma-separated [default: 0.1,1,3,10,30].
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub velocity: Option<Vec<f64>>,
    /// Rubber start temperature, degC [default: 20].
    #[arg(long, allow_negative_numbers = true)]
    pub temperature_c: Option<f64>,
    /// Nominal contact pressure, MPa [default: 0.2].
    #[arg(long)]
    pub pressure_mpa: Option<f64>,
    /// Number of elementary rubber elements N [default: 30000].
    #[arg(long)]
    pub elements: Option<usize>,
    /// ERE spacing dx, um [default: 3.3].
    #[arg(long)]
    pub spacing_um: Option<f64>,
    /// Tread height L0, mm [default: 10].
    #[arg(long)]
    pub tread_height_mm: Option<f64>,
    /// Coupling length l_c, mm [default: 0.1].
    #[arg(long)]
    pub coupling_length_mm: Option<f64>,
    /// Road (stone) modulus, GPa [default: 30].
    #[arg(long)]
    pub road_modulus_gpa: Option<f64>,
    /// Sliding distance S, mm [default: 10].
    #[arg(long)]
    pub slide_mm: Option<f64>,
    /// Report windows [default: 24].
    #[arg(long)]
    pub windows: Option<usize>,
    /// Penetration load steps [default: 200].
    #[arg(long)]
    pub penetration_steps: Option<usize>,
    /// Friction steps per ERE spacing [default: 2].
    #[arg(long)]
    pub substeps: Option<usize>,
    /// Contact window offset from the crop start, mm [default: 0].
    #[arg(long)]
    pub profile_offset_mm: Option<f64>,
    /// Penetration loading time, s [default: contact length / velocity].
    #[arg(long)]
    pub loading_time_s: Option<f64>,
    /// Flash-layer thickness, mm [default: the thermal diffusion length].
    #[arg(long)]
    pub thermal_layer_mm: Option<f64>,
    /// Node masses with generalized-alpha integration (MODEL.md default: off).
    #[arg(long, conflicts_with = "no_inertia")]
    pub inertia: bool,
    /// The quasi-static limit m = 0 (the default; accepted for explicitness).
    #[arg(long)]
    pub no_inertia: bool,
    /// Factor on the node mass [default: 1].
    #[arg(long)]
    pub mass_scale: Option<f64>,
    /// Generalized-alpha spectral radius [default: 0.8].
    #[arg(long)]
    pub rho_inf: Option<f64>,
    /// No per-ERE temperature (isothermal rubber).
    #[arg(long)]
    pub no_thermal: bool,
    /// No Kraus strain softening.
    #[arg(long)]
    pub no_strain: bool,
    /// Rim control: load or displacement [default: load].
    #[arg(long)]
    pub rim: Option<String>,
    /// Wrap the profile periodically.
    #[arg(long)]
    pub periodic: bool,
    /// Cap on Persson's upper wavenumber, rad/m [default: 1e7].
    #[arg(long)]
    persson_q1_max_per_m: Option<f64>,
    /// Keep the deformed shape at full resolution.
    #[arg(long)]
    pub full_shape: bool,
    /// Worker threads for the velocities [default: the number of cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print the job result document (JSON) instead of a table.
    #[arg(long)]
    pub json: bool,
}

impl SimulateArgs {
    pub fn inputs(&self) -> anyhow::Result<JobInputs> {
        let d = JobInputs::default();
        let rim = match self.rim.as_deref() {
            None => d.rim,
            Some("load") => RimControl::Load,
            Some("displacement") => RimControl::Displacement,
            Some(other) => {
                bail!("--rim: '{other}' is not one of load, displacement")
            }
        };
        Ok(JobInputs {
            velocities_m_s: self.velocity.clone().unwrap_or(d.velocities_m_s),
            temperature_c: self.temperature_c.unwrap_or(d.temperature_c),
            pressure_mpa: self.pressure_mpa.unwrap_or(d.pressure_mpa),
            elements: self.elements.unwrap_or(d.elements),
            spacing_um: self.spacing_um.unwrap_or(d.spacing_um),
            tread_height_mm: self.tread_height_mm.unwrap_or(d.tread_height_mm),
            coupling_length_mm: self.coupling_length_mm.unwrap_or(d.coupling_length_mm),
            road_modulus_gpa: self.road_modulus_gpa.unwrap_or(d.road_modulus_gpa),
            slide_mm: self.slide_mm.unwrap_or(d.slide_mm),
            windows: self.windows.unwrap_or(d.windows),
            penetration_steps: self.penetration_steps.unwrap_or(d.penetration_steps),
            substeps: self.substeps.unwrap_or(d.substeps),
            profile_offset_mm: self.profile_offset_mm.unwrap_or(d.profile_offset_mm),
            loading_time_s: self.loading_time_s.or(d.loading_time_s),
            thermal: !self.no_thermal && d.thermal,
            thermal_layer_mm: self.thermal_layer_mm.or(d.thermal_layer_mm),
            strain: !self.no_strain && d.strain,
            inertia: self.inertia || (d.inertia && !self.no_inertia),
            mass_scale: self.mass_scale.unwrap_or(d.mass_scale),
            rho_inf: self.rho_inf.unwrap_or(d.rho_inf),
            rim,
            periodic: self.periodic || d.periodic,
            persson_q1_max_per_m: self.persson_q1_max_per_m.unwrap_or(d.persson_q1_max_per_m),
            persson_points_per_decade: d.persson_points_per_decade,
            full_shape: self.full_shape,
        })
    }
}

/// A one-line progress bar on stderr, redrawn at most five times a second.
struct ProgressBar {
    last: Mutex<Option<Instant>>,
}

impl ProgressBar {
    fn draw(&self, p: Progress) {
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if last.is_some_and(|t| t.elapsed().as_millis() < 200) {
            return;
        }
        *last = Some(Instant::now());
        let width = 30;
        let filled = ((p.fraction * width as f64).round() as usize).min(width);
        eprint!(
            "\r[{}{}] {:5.1} %  {} at {} m/s   ",
            "#".repeat(filled),
            " ".repeat(width - filled),
            100.0 * p.fraction,
            p.stage,
            p.velocity_m_s
        );
    }
}

pub fn run(a: SimulateArgs, o: &mut String) -> anyhow::Result<()> {
    let material = load_material(a.material.as_deref())?;
    let (raw, s, label) = a.profile_args.load(a.profile.as_deref())?;
    let profile = JobProfile::new(&label, &raw, s.crop_start_m, s.crop_end_m)?;
    let inputs = a.inputs()?;
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = ProgressBar {
        last: Mutex::new(None),
    };
    let draw = |p: Progress| bar.draw(p);
    let interactive = std::io::stderr().is_terminal();
    let control = Control {
        cancel: None,
        progress: if interactive { Some(&draw) } else { None },
    };
    let doc = run_job(&profile, &material, &inputs, threads, &control);
    if interactive {
        eprint!("\r{}\r", " ".repeat(72));
    }
    let doc = doc?;
    if a.json {
        out!(o, "{}", to_json(&doc)?);
        return Ok(());
    }
    out!(
        o,
        "profile {} ({:.1} mm, sha256 {}), material {}, {} degC, {} MPa, N = {}, dx = {} um",
        doc.provenance.profile,
        doc.provenance.profile_length_mm,
        &doc.provenance.profile_sha256[..12],
        doc.provenance.material,
        inputs.temperature_c,
        inputs.pressure_mpa,
        inputs.elements,
        inputs.spacing_um
    );
    out!(
        o,
        "{:>8} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8}",
        "v_m_s",
        "depth_mm",
        "sep_mm",
        "contact",
        "mu",
        "mu_std",
        "mu_work",
        "dT_c",
        "residual",
        "persson"
    );
    for r in &doc.results {
        out!(
            o,
            "{:>8} {:>9.4} {:>9.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.2} {:>8.2}% {:>8.4}",
            r.velocity_m_s,
            r.penetration.depth_mm,
            r.penetration.mean_separation_mm,
            r.penetration.contact_ratio,
            r.friction.mu,
            r.friction.mu_std,
            r.friction.mu_work,
            r.friction.temperature_rise_max_c,
            100.0 * r.friction.energy_residual_max_rel,
            r.persson_mu
        );
    }
    for w in &doc.warnings {
        out!(o, "warning: {w}");
    }
    Ok(())
}
