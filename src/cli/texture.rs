//! `wetgrip texture`: texture metrics of a profile (MODEL.md 1).

use super::out;
use super::profile_args::ProfileArgs;
use super::to_json;
use anyhow::Context as _;
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;
use wetgrip_core::JobProfile;

/// The arguments.
#[derive(Args)]
pub struct TextureArgs {
    /// The profile file (CSV, JSON, CAPTIF profilometer text, ERD); default:
    /// the built-in example (CAPTIF station 0, plates cropped, spike alpha 6).
    pub file: Option<PathBuf>,
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Print the JSON document instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: TextureArgs, o: &mut String) -> anyhow::Result<()> {
    let (p, s, label) = a.profile.load(a.file.as_deref())?;
    // The one-pass analysis the service's upload uses: a long line is
    // cropped and prepared in its own buffers.
    let (_, m) = JobProfile::analyzed(&label, p, &s).with_context(|| label.clone())?;
    let r = m.report(&s);
    if a.json {
        out!(o, "{}", to_json(&r)?);
        return Ok(());
    }
    let mm = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4} mm"));
    out!(o, "profile      {label}");
    out!(
        o,
        "samples      {} over {:.3} mm at {:.4} mm ({} dropouts interpolated)",
        r.samples,
        r.length_mm,
        r.spacing_mm,
        r.dropouts
    );
    out!(
        o,
        "MPD          {} ({} of {} segments valid)",
        mm(r.mpd_mm),
        r.valid_segments,
        r.segments.len()
    );
    out!(o, "ETD          {}", mm(r.etd_mm));
    out!(o, "MSD std      {}", mm(r.msd_std_mm));
    out!(o, "rms height   {:.4} mm", r.rms_mm);
    out!(o, "rms slope    {:.4}", r.rms_slope);
    match r.hurst {
        Some(h) => out!(
            o,
            "Hurst H      {h:.3} (wavelengths {} to {} mm)",
            r.hurst_band_mm[0],
            r.hurst_band_mm[1]
        ),
        None => out!(o, "Hurst H      -"),
    }
    out!(o, "valid        {}", if r.valid { "yes" } else { "NO" });
    for reason in &r.reasons {
        out!(o, "  reason     {reason}");
    }
    for w in &r.warnings {
        out!(o, "warning      {w}");
    }
    out!(o);
    out!(
        o,
        "{:>10} {:>10} {:>10} {:>10} {:>6}",
        "start_mm",
        "msd_mm",
        "dropout_%",
        "spike_%",
        "valid"
    );
    for g in &r.segments {
        out!(
            o,
            "{:>10.1} {:>10.4} {:>10.2} {:>10.2} {:>6}",
            g.start_mm,
            g.msd_mm,
            100.0 * g.dropout_fraction,
            100.0 * g.spike_fraction,
            if g.valid { "yes" } else { "no" }
        );
    }
    Ok(())
}
