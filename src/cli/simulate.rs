//! `wetgrip simulate`: a whole job (penetration then friction per velocity,
//! and Persson) without the server.

use super::out;
use super::profile_args::ProfileArgs;
use super::{load_material, to_json};
use anyhow::{anyhow, bail, Context as _};
use clap::Args;
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;
use wetgrip_core::{run_job, Control, JobInputs, JobProfile, Progress};
use wetgrip_service::catalog::BUILTIN_MATERIAL;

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
    /// Patches sampled per segment (MODEL.md 7.1) [default: 8, fewer when
    /// they would overlap; 1 is a single patch].
    #[arg(long)]
    pub patches: Option<usize>,
    /// Most patches the precision target may add up to [default: 32].
    #[arg(long)]
    pub max_patches: Option<usize>,
    /// Precision target: patches are added until the 95 % interval's
    /// half-width is at most this fraction of mean mu [default: none].
    #[arg(long)]
    pub ci_target_rel: Option<f64>,
    /// Survey segment length, m: the profile is a survey line reported per
    /// segment [default: none].
    #[arg(long)]
    pub segment_m: Option<f64>,
    /// Chainage of the profile's start, m [default: 0].
    #[arg(long, allow_negative_numbers = true)]
    pub start_chainage_m: Option<f64>,
    /// Flag segments (or the job) whose mean mu falls below this.
    #[arg(long)]
    pub mu_threshold: Option<f64>,
    /// Also write the results table (a row per segment or job and
    /// velocity) as CSV to this file.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Also write every patch's figures as CSV to this file.
    #[arg(long, value_name = "FILE")]
    pub patches_csv: Option<PathBuf>,
    /// A survey line's alignment: CSV rows chainage_m,longitude,latitude
    /// (WGS 84 degrees, in the chainage of --start-chainage-m), for --geojson.
    #[arg(long, value_name = "FILE", requires = "geojson")]
    pub alignment: Option<PathBuf>,
    /// Write the result over the alignment as GeoJSON (RFC 7946), a
    /// LineString per segment with its figures, to this file.
    #[arg(long, value_name = "FILE", requires = "alignment")]
    pub geojson: Option<PathBuf>,
    /// Write the plots the service draws (convergence, friction,
    /// penetration, shape, spread and, for a survey, road) as SVG into this
    /// directory.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Worker threads for the units of work [default: the number of cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// A job document (JSON): the service's execution request or its
    /// `inputs` object; flags given override it.
    #[arg(long)]
    pub inputs: Option<PathBuf>,
    /// Set any job input by name, its value as JSON (`--set windows=48`,
    /// `--set rim=displacement`); repeatable, applied last.
    #[arg(long, value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Print the job result document (JSON) instead of a table.
    #[arg(long)]
    pub json: bool,
}

impl SimulateArgs {
    /// The job inputs: the `--inputs` document (an execution request, or its
    /// `inputs` object), then each flag given, then each `--set`, read by
    /// the service's own rules (unknown names and bad values are errors
    /// naming the field). The ids `profile` and `material` of a document
    /// name the built-ins here; files come with `--profile`, `--material`.
    pub fn inputs(&self) -> anyhow::Result<JobInputs> {
        let mut map = match &self.inputs {
            Some(path) => inputs_document(path)?,
            None => serde_json::Map::new(),
        };
        for id in ["profile", "material"] {
            if let Some(v) = map.remove(id) {
                let builtin = match id {
                    "profile" => wetgrip_core::example::NAME,
                    _ => BUILTIN_MATERIAL,
                };
                if v != builtin {
                    bail!("{id}: {v} is a service id; give the file with --{id} (the built-in is '{builtin}')");
                }
            }
        }
        let given: [(&str, Option<serde_json::Value>); 30] = [
            ("patches", self.patches.map(Into::into)),
            ("max_patches", self.max_patches.map(Into::into)),
            ("ci_target_rel", self.ci_target_rel.map(Into::into)),
            ("segment_m", self.segment_m.map(Into::into)),
            ("start_chainage_m", self.start_chainage_m.map(Into::into)),
            ("mu_threshold", self.mu_threshold.map(Into::into)),
            ("velocities_m_s", self.velocity.clone().map(Into::into)),
            ("temperature_c", self.temperature_c.map(Into::into)),
            ("pressure_mpa", self.pressure_mpa.map(Into::into)),
            ("elements", self.elements.map(Into::into)),
            ("spacing_um", self.spacing_um.map(Into::into)),
            ("tread_height_mm", self.tread_height_mm.map(Into::into)),
            (
                "coupling_length_mm",
                self.coupling_length_mm.map(Into::into),
            ),
            ("road_modulus_gpa", self.road_modulus_gpa.map(Into::into)),
            ("slide_mm", self.slide_mm.map(Into::into)),
            ("windows", self.windows.map(Into::into)),
            ("penetration_steps", self.penetration_steps.map(Into::into)),
            ("substeps", self.substeps.map(Into::into)),
            ("profile_offset_mm", self.profile_offset_mm.map(Into::into)),
            ("loading_time_s", self.loading_time_s.map(Into::into)),
            ("thermal_layer_mm", self.thermal_layer_mm.map(Into::into)),
            ("mass_scale", self.mass_scale.map(Into::into)),
            ("rho_inf", self.rho_inf.map(Into::into)),
            ("rim", self.rim.clone().map(Into::into)),
            (
                "persson_q1_max_per_m",
                self.persson_q1_max_per_m.map(Into::into),
            ),
            ("thermal", self.no_thermal.then_some(false.into())),
            ("strain", self.no_strain.then_some(false.into())),
            (
                "inertia",
                (self.inertia || self.no_inertia).then_some(self.inertia.into()),
            ),
            ("periodic", self.periodic.then_some(true.into())),
            ("full_shape", self.full_shape.then_some(true.into())),
        ];
        for (name, value) in given {
            if let Some(v) = value {
                // serde_json writes a non-finite number as null.
                let non_finite =
                    v.is_null() || v.as_array().is_some_and(|a| a.iter().any(|x| x.is_null()));
                if non_finite {
                    bail!("{name}: must be a finite number");
                }
                map.insert(name.into(), v);
            }
        }
        for set in &self.set {
            let (name, value) = set
                .split_once('=')
                .ok_or_else(|| anyhow!("--set {set}: expected NAME=VALUE"))?;
            // A value that is not JSON is a string (rim=load).
            let value = serde_json::from_str(value).unwrap_or_else(|_| value.into());
            map.insert(name.trim().into(), value);
        }
        serde_path_to_error::deserialize(serde_json::Value::Object(map)).map_err(|e| {
            let path = e.path().to_string();
            anyhow!("{path}: {}", e.into_inner())
        })
    }
}

/// The inputs object of a job document: `{"inputs": {...}}` as the service
/// takes it, or the inputs object itself.
fn inputs_document(
    path: &std::path::Path,
) -> anyhow::Result<serde_json::Map<String, serde_json::Value>> {
    let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
    let doc: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let inputs = match doc.get("inputs") {
        Some(inner) => inner.clone(),
        None => doc,
    };
    match inputs {
        serde_json::Value::Object(map) => Ok(map),
        _ => bail!("{}: the inputs must be a JSON object", path.display()),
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
            "\r[{}{}] {:5.1} % of the units  {} at {} m/s   ",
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
    let profile = JobProfile::with_settings(&label, &raw, &s)?;
    let inputs = a.inputs()?;
    // Read before the run, so a bad alignment does not waste it.
    let alignment = match &a.alignment {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
            let al = wetgrip_core::plots::Alignment::from_csv(&text)
                .map_err(|e| anyhow!("{}: {e}", path.display()))?;
            Some((path.clone(), al))
        }
        None => None,
    };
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
    if let Some(path) = &a.csv {
        std::fs::write(path, wetgrip_core::plots::results_csv(&doc))
            .with_context(|| path.display().to_string())?;
    }
    if let Some(path) = &a.patches_csv {
        std::fs::write(path, wetgrip_core::plots::patches_csv(&doc))
            .with_context(|| path.display().to_string())?;
    }
    if let (Some((path, al)), Some(out_path)) = (&alignment, &a.geojson) {
        let geo = wetgrip_core::plots::geojson(&doc, al)
            .map_err(|e| anyhow!("{}: {e}", path.display()))?;
        std::fs::write(out_path, geo).with_context(|| out_path.display().to_string())?;
    }
    if let Some(dir) = &a.plots {
        use wetgrip_core::plots as p;
        std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
        let v = doc.results.first().map_or(1.0, |r| r.velocity_m_s);
        let mut svgs = vec![
            ("convergence.svg", p::convergence(&doc)),
            ("friction.svg", p::friction(&doc)),
            ("penetration.svg", p::penetration(&doc)),
            ("shape.svg", p::shape(&doc, v)),
            ("spread.svg", p::spread(&doc)),
        ];
        if !doc.segments.is_empty() {
            svgs.push(("road.svg", p::road(&doc, doc.settings.mu_threshold)));
        }
        for (name, svg) in svgs {
            let path = dir.join(name);
            std::fs::write(&path, svg?).with_context(|| path.display().to_string())?;
        }
    }
    let s = &doc.sampling;
    out!(
        o,
        "{} patch(es) per segment{}, {} unit(s) run, {} failed",
        s.patches,
        s.lowered_from
            .map(|k| format!(" (lowered from {k}: more would overlap)"))
            .unwrap_or_default(),
        s.units_used,
        s.units_failed
    );
    out!(
        o,
        "{:>8} {:>7} {:>8} {:>19} {:>8} {:>9} {:>8} {:>8} {:>9} {:>8}",
        "v_m_s",
        "patches",
        "mu",
        "mu_ci95",
        "mu_work",
        "depth_mm",
        "contact",
        "dT_c",
        "residual",
        "persson"
    );
    let interval = |st: &Option<wetgrip_core::PatchStats>| {
        st.as_ref().and_then(|x| x.ci95).map_or_else(
            || "-".to_string(),
            |c| format!("[{:.4}, {:.4}]", c[0], c[1]),
        )
    };
    for r in &doc.results {
        out!(
            o,
            "{:>8} {:>7} {:>8.4} {:>19} {:>8.4} {:>9.4} {:>8.4} {:>8.2} {:>8.2}% {:>8.4}",
            r.velocity_m_s,
            r.sampling.mu.as_ref().map_or(0, |x| x.n),
            r.friction.mu,
            interval(&r.sampling.mu),
            r.friction.mu_work,
            r.penetration.depth_mm,
            r.penetration.contact_ratio,
            r.friction.temperature_rise_max_c,
            100.0 * r.friction.energy_residual_max_rel,
            r.persson_mu
        );
    }
    if !doc.segments.is_empty() {
        out!(
            o,
            "{:>4} {:>10} {:>10} {:>7} {:>8} {:>7} {:>8} {:>19} {:>8} {:>5}",
            "seg",
            "from_m",
            "to_m",
            "mpd_mm",
            "v_m_s",
            "patches",
            "mu",
            "mu_ci95",
            "persson",
            "flag"
        );
        for g in &doc.segments {
            if let Some(e) = &g.error {
                out!(
                    o,
                    "{:>4} {:>10.2} {:>10.2}  failed: {e}",
                    g.index,
                    g.start_chainage_m,
                    g.end_chainage_m
                );
                continue;
            }
            for r in &g.results {
                let st = &r.sampling;
                out!(
                    o,
                    "{:>4} {:>10.2} {:>10.2} {:>7} {:>8} {:>7} {:>8} {:>19} {:>8} {:>5}",
                    g.index,
                    g.start_chainage_m,
                    g.end_chainage_m,
                    g.mpd_mm.map_or_else(|| "-".into(), |m| format!("{m:.3}")),
                    r.velocity_m_s,
                    st.mu.as_ref().map_or(0, |x| x.n),
                    st.mu
                        .as_ref()
                        .map_or_else(|| "-".into(), |x| format!("{:.4}", x.mean)),
                    interval(&st.mu),
                    r.persson_mu
                        .map_or_else(|| "-".into(), |m| format!("{m:.4}")),
                    match (st.flagged_certain, st.flagged) {
                        (Some(true), _) => "low!",
                        (_, Some(true)) => "low?",
                        _ => "",
                    }
                );
            }
        }
    }
    for w in &doc.warnings {
        out!(o, "warning: {w}");
    }
    Ok(())
}
