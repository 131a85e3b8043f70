//! `wetgrip material`: a material checked, with its master curve (MODEL.md 2).

use super::out;
use super::{load_material, to_json};
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;
use wetgrip_core::KELVIN_OFFSET;

/// The arguments.
#[derive(Args)]
pub struct MaterialArgs {
    /// A material document (JSON); default: the built-in tread compound.
    pub file: Option<PathBuf>,
    /// Temperature of the master curve, degC.
    #[arg(long, default_value_t = 20.0)]
    pub temperature_c: f64,
    /// Lowest frequency, Hz.
    #[arg(long, default_value_t = 1e-2)]
    pub f_min_hz: f64,
    /// Highest frequency, Hz.
    #[arg(long, default_value_t = 1e10)]
    pub f_max_hz: f64,
    /// Points per decade.
    #[arg(long, default_value_t = 2)]
    pub points_per_decade: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: MaterialArgs, o: &mut String) -> anyhow::Result<()> {
    let m = load_material(a.file.as_deref())?;
    let t_k = a.temperature_c + KELVIN_OFFSET;
    let curve = m.master_curve(t_k, a.f_min_hz, a.f_max_hz, a.points_per_decade)?;
    if a.json {
        let doc = serde_json::json!({
            "name": m.name(),
            "valid": true,
            "temperature_c": a.temperature_c,
            "wlf_shift": m.wlf_shift(t_k),
            "equilibrium_modulus_pa": m.equilibrium_modulus(),
            "glassy_modulus_pa": m.glassy_modulus(),
            "terms": m.terms().len(),
            "strain_dependent": m.kraus().is_some(),
            "master_curve": curve,
        });
        out!(o, "{}", to_json(&doc)?);
        return Ok(());
    }
    out!(
        o,
        "material     {} (valid, {} Prony terms)",
        m.name(),
        m.terms().len()
    );
    out!(
        o,
        "E0           {:.3} MPa (rubbery), glassy {:.1} MPa",
        m.equilibrium_modulus() / 1e6,
        m.glassy_modulus() / 1e6
    );
    out!(
        o,
        "WLF shift    a_T = {:.4e} at {} degC",
        m.wlf_shift(t_k),
        a.temperature_c
    );
    out!(
        o,
        "Kraus        {}",
        if m.kraus().is_some() {
            "yes (strain-dependent)"
        } else {
            "no"
        }
    );
    out!(o);
    out!(
        o,
        "{:>12} {:>14} {:>14} {:>10}",
        "f_hz",
        "E'_mpa",
        "E''_mpa",
        "tan_delta"
    );
    for p in &curve {
        out!(
            o,
            "{:>12.3e} {:>14.4} {:>14.4} {:>10.4}",
            p.frequency_hz,
            p.storage_pa / 1e6,
            p.loss_pa / 1e6,
            p.tan_delta
        );
    }
    Ok(())
}
