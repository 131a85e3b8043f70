//! `wetgrip persson`: Persson's hysteresis friction (MODEL.md 6).

use super::out;
use super::profile_args::ProfileArgs;
use super::{load_material, read_file, to_json, DEFAULT_CONTACT_LENGTH_M};
use anyhow::Context as _;
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;
use wetgrip_core::{
    persson_mu, read_psd_csv, IsotropicSpectrum, PerssonSettings, PreparedProfile, KELVIN_OFFSET,
};

/// The arguments.
#[derive(Args)]
pub struct PerssonArgs {
    /// A texture profile to take the spectrum from (default: the built-in example).
    #[arg(long, conflicts_with = "psd")]
    pub profile: Option<PathBuf>,
    /// A measured isotropic 2D spectrum: CSV of q_per_m,c2d_m4.
    #[arg(long)]
    pub psd: Option<PathBuf>,
    #[command(flatten)]
    pub profile_args: ProfileArgs,
    /// A material document (JSON); default: the built-in one.
    #[arg(long)]
    pub material: Option<PathBuf>,
    /// Sliding velocities, m/s, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_value = "0.01,0.1,1,10"
    )]
    pub velocity: Vec<f64>,
    /// Rubber temperature, degC.
    #[arg(long, default_value_t = 20.0)]
    pub temperature_c: f64,
    /// Nominal contact pressure, MPa.
    #[arg(long, default_value_t = 0.2)]
    pub pressure_mpa: f64,
    /// Lowest wavenumber, rad/m (default: 2 pi / contact length for a profile; the table's start for --psd).
    #[arg(long)]
    q0_per_m: Option<f64>,
    /// Highest wavenumber, rad/m (default: pi / sampling interval for a profile; the table's end for --psd).
    #[arg(long)]
    q1_per_m: Option<f64>,
    /// Wavenumber grid points per decade.
    #[arg(long, default_value_t = wetgrip_core::DEFAULT_Q_POINTS_PER_DECADE)]
    pub q_points_per_decade: usize,
    /// Gauss-Legendre points of the angular integral on [0, pi/2].
    #[arg(long, default_value_t = wetgrip_core::DEFAULT_PHI_POINTS)]
    pub phi_points: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: PerssonArgs, o: &mut String) -> anyhow::Result<()> {
    let material = load_material(a.material.as_deref())?;
    let mut warnings = Vec::new();
    let (spectrum, q0, q1): (Box<dyn IsotropicSpectrum>, f64, f64) = if let Some(path) = &a.psd {
        let t = read_psd_csv(&read_file(path)?).with_context(|| path.display().to_string())?;
        let (lo, hi) = t.q_range().unwrap_or((1.0, 1.0));
        (
            Box::new(t),
            a.q0_per_m.unwrap_or(lo),
            a.q1_per_m.unwrap_or(hi),
        )
    } else {
        let (raw, s, _) = a.profile_args.load(a.profile.as_deref())?;
        let cropped = raw.crop(s.crop_start_m, s.crop_end_m)?;
        let prepared = PreparedProfile::new(&cropped, s.max_dropout_fraction)?;
        let q1 = a
            .q1_per_m
            .unwrap_or(std::f64::consts::PI / prepared.mean_spacing_m());
        let (spec, w) = wetgrip_core::isotropic_spectrum(&prepared, &s, q1)?;
        warnings.extend(w);
        let q0 = a
            .q0_per_m
            .unwrap_or(2.0 * std::f64::consts::PI / DEFAULT_CONTACT_LENGTH_M);
        (Box::new(spec), q0, q1)
    };
    let mut settings = PerssonSettings::new(
        a.temperature_c + KELVIN_OFFSET,
        a.pressure_mpa * 1e6,
        q0,
        q1,
    );
    settings.q_points_per_decade = a.q_points_per_decade;
    settings.phi_points = a.phi_points;
    let points = persson_mu(spectrum.as_ref(), &material, &settings, &a.velocity)?;
    if a.json {
        let doc = serde_json::json!({
            "results": points,
            "settings": {
                "material": material.name(),
                "temperature_c": a.temperature_c,
                "pressure_mpa": a.pressure_mpa,
                "q0_per_m": q0,
                "q1_per_m": q1,
                "q_points_per_decade": settings.q_points_per_decade,
                "phi_points": settings.phi_points,
            },
            "warnings": warnings,
            "wetgrip_version": wetgrip_core::VERSION,
        });
        out!(o, "{}", to_json(&doc)?);
        return Ok(());
    }
    out!(
        o,
        "Persson hysteresis friction, {} at {} degC, {} MPa, q {:.4e} to {:.4e} rad/m",
        material.name(),
        a.temperature_c,
        a.pressure_mpa,
        q0,
        q1
    );
    out!(o, "{:>12} {:>10} {:>14}", "v_m_s", "mu", "contact_ratio");
    for p in &points {
        out!(
            o,
            "{:>12.4} {:>10.4} {:>14.5}",
            p.velocity_m_s,
            p.mu,
            p.contact_ratio
        );
    }
    for w in &warnings {
        out!(o, "warning: {w}");
    }
    Ok(())
}
