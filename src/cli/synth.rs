//! `wetgrip synth`: a seeded synthetic self-affine survey line as CSV
//! (distance_mm, height_mm), for trying survey jobs without a measured one
//! and for the tests of long uploads (a line is built, not shipped).

use super::out;
use clap::Args;
use std::fmt::Write as _;
use wetgrip_core::SelfAffine;

/// The arguments.
#[derive(Args)]
pub struct SynthArgs {
    /// Line length, m.
    #[arg(long, default_value_t = 10.0)]
    pub length_m: f64,
    /// Sample spacing, mm (MODEL.md 1.1's 0.5 mm bins need 0.5 mm or finer).
    #[arg(long, default_value_t = 0.5)]
    pub spacing_mm: f64,
    /// Hurst exponent.
    #[arg(long, default_value_t = 0.8)]
    pub hurst: f64,
    /// Roll-off wavelength, mm.
    #[arg(long, default_value_t = 5.0)]
    pub rolloff_mm: f64,
    /// rms height, mm.
    #[arg(long, default_value_t = 0.4)]
    pub rms_mm: f64,
    /// Random seed: the same seed gives the same line.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(a: SynthArgs, o: &mut String) -> anyhow::Result<()> {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    if !(ok(a.length_m) && ok(a.spacing_mm) && ok(a.rolloff_mm) && ok(a.rms_mm)) {
        anyhow::bail!("length, spacing, roll-off and rms must be positive numbers");
    }
    if !(0.0..=1.0).contains(&a.hurst) {
        anyhow::bail!("--hurst must be from 0 to 1, got {}", a.hurst);
    }
    let n = (a.length_m * 1e3 / a.spacing_mm).round() as usize + 1;
    if n > 20_000_000 {
        anyhow::bail!(
            "{n} samples: at most 20,000,000 (a longer line or a finer spacing than that)"
        );
    }
    let h = SelfAffine {
        n,
        dx_m: a.spacing_mm / 1e3,
        hurst: a.hurst,
        rolloff_wavelength_m: a.rolloff_mm / 1e3,
        rms_m: a.rms_mm / 1e3,
        seed: a.seed,
    }
    .generate();
    o.reserve(n * 24);
    out!(o, "distance_mm,height_mm");
    for (i, v) in h.iter().enumerate() {
        out!(o, "{:.4},{:.5}", i as f64 * a.spacing_mm, v * 1e3);
    }
    Ok(())
}
