//! A job: one profile, one material, conditions and model settings, to the
//! result document (MODEL.md 7). Shared by the CLI and the service, so both
//! return the same numbers for the same inputs.

use crate::chain::{self, ChainError, ChainSettings, Control, Progress, RimControl};
use crate::material::{Material, MaterialError, KELVIN_OFFSET};
use crate::persson::PerssonError;
use crate::texture::{
    self, PreparedProfile, Profile, TextureError, TextureMetrics, TextureSettings,
};
use serde::{Deserialize, Serialize};

mod assemble;
mod document;
mod units;
pub use assemble::assemble;
pub use document::{
    BalanceDocument, DepthPoint, FrictionDocument, PatchDocument, PenetrationDocument,
    PerssonCurve, Provenance, ResultDocument, SampleDocument, SamplingDocument, SegmentDocument,
    SegmentVelocityDocument, ShapeDocument, VelocityDocument, WindowDocument,
};
use sha2::{Digest, Sha256};
pub use units::{run_unit, JobPlan, PlannedSegment, UnitResult, WorkUnit, DEFAULT_MAX_PATCHES};

/// The job layer's one error type.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JobError {
    /// An input out of range; `field` is its name in the job inputs.
    #[error("{field}: {message}")]
    Invalid {
        /// The input's name.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The profile is unusable.
    #[error("profile: {0}")]
    Texture(#[from] TextureError),
    /// The material is unusable.
    #[error("material: {0}")]
    Material(#[from] MaterialError),
    /// The chain solver refused or failed.
    #[error(transparent)]
    Chain(#[from] ChainError),
    /// Persson's theory refused the inputs.
    #[error("persson: {0}")]
    Persson(#[from] PerssonError),
    /// A unit of work failed elsewhere (a worker), with its message.
    #[error("{0}")]
    Unit(String),
}

impl JobError {
    /// True when the job was cancelled (not a failure of the inputs).
    pub fn is_cancelled(&self) -> bool {
        matches!(self, JobError::Chain(ChainError::Cancelled))
    }

    /// The message without the field name the display starts with (for
    /// callers that carry the field separately).
    pub fn message(&self) -> String {
        match self {
            JobError::Invalid { message, .. }
            | JobError::Chain(ChainError::Invalid { message, .. })
            | JobError::Persson(PerssonError::Invalid { message, .. })
            | JobError::Material(MaterialError::Invalid { message, .. }) => message.clone(),
            JobError::Chain(ChainError::Material(e)) | JobError::Material(e) => match e {
                MaterialError::TemperatureBelowWlfLimit { field, .. }
                | MaterialError::TemperatureOutOfRange { field, .. } => e
                    .to_string()
                    .trim_start_matches(field.as_str())
                    .trim_start_matches(": ")
                    .to_string(),
                other => other.to_string(),
            },
            other => other.to_string(),
        }
    }

    /// The input field a validation error names, if any.
    pub fn field(&self) -> Option<String> {
        match self {
            JobError::Invalid { field, .. } => Some(field.clone()),
            JobError::Chain(ChainError::Invalid { field, .. }) => Some(field.clone()),
            JobError::Persson(PerssonError::Invalid { field, .. }) => Some(field.clone()),
            JobError::Material(MaterialError::Invalid { field, .. }) => {
                Some(format!("material.{field}"))
            }
            JobError::Chain(ChainError::Material(
                MaterialError::TemperatureBelowWlfLimit { .. }
                | MaterialError::TemperatureOutOfRange { .. },
            )) => Some("temperature_c".into()),
            _ => None,
        }
    }
}

fn default_velocities() -> Vec<f64> {
    vec![0.1, 1.0, 3.0, 10.0, 30.0]
}

/// The job inputs in API units, every one with its MODEL.md default; the
/// names are the `wetgrip simulate` flags with underscores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct JobInputs {
    /// Sliding velocities, m/s.
    #[schemars(length(min = 1, max = 100))]
    pub velocities_m_s: Vec<f64>,
    /// Rubber start temperature, degC (within the material's
    /// `temperature_range_c`, by default -50 to 300).
    pub temperature_c: f64,
    /// Nominal contact pressure, MPa.
    #[schemars(range(min = 0.001, max = 2.0))]
    pub pressure_mpa: f64,
    /// Number of EREs N.
    #[schemars(range(min = 1, max = 10_000_000))]
    pub elements: usize,
    /// ERE spacing, um.
    #[schemars(range(min = 0.1, max = 1000.0))]
    pub spacing_um: f64,
    /// Tread height L0, mm.
    #[schemars(range(min = 0.01, max = 100.0))]
    pub tread_height_mm: f64,
    /// Coupling length l_c, mm.
    #[schemars(range(min = 0.0, max = 100.0))]
    pub coupling_length_mm: f64,
    /// Road modulus, GPa.
    #[schemars(range(min = 0.001, max = 1000.0))]
    pub road_modulus_gpa: f64,
    /// Sliding distance S, mm.
    #[schemars(range(min = 0.0001, max = 10000.0))]
    pub slide_mm: f64,
    /// Report windows.
    #[schemars(range(min = 1))]
    pub windows: usize,
    /// Penetration load steps.
    #[schemars(range(min = 1, max = 1_000_000))]
    pub penetration_steps: usize,
    /// Friction steps per ERE spacing.
    #[schemars(range(min = 1, max = 1000))]
    pub substeps: usize,
    /// Contact window offset from the crop start, mm.
    #[schemars(range(min = 0.0, max = 100000000.0))]
    pub profile_offset_mm: f64,
    /// Penetration loading time, s (null: contact length / velocity).
    pub loading_time_s: Option<f64>,
    /// Per-ERE temperature (flash layer).
    pub thermal: bool,
    /// Flash layer thickness, mm (null: the thermal diffusion length).
    pub thermal_layer_mm: Option<f64>,
    /// Kraus strain softening (when the material has Kraus parameters).
    pub strain: bool,
    /// Node masses (generalized-alpha); off is the quasi-static limit m = 0.
    pub inertia: bool,
    /// Factor on the node mass.
    pub mass_scale: f64,
    /// Generalized-alpha spectral radius.
    #[schemars(range(min = 0.0, max = 1.0))]
    pub rho_inf: f64,
    /// Rim control: load or displacement.
    pub rim: RimControl,
    /// Wrap the profile periodically.
    pub periodic: bool,
    /// Cap on Persson's upper wavenumber, rad/m.
    pub persson_q1_max_per_m: f64,
    /// Velocities of Persson's dense sweep per decade.
    #[schemars(range(min = 1, max = 100))]
    pub persson_points_per_decade: usize,
    /// Store the deformed shape at full resolution instead of <= 2,000 points.
    pub full_shape: bool,
    /// Patches sampled per job or segment (MODEL.md 7.1; null: 8, lowered
    /// to the most that do not overlap; 1 is the single patch at the offset).
    #[schemars(range(min = 1, max = 1024))]
    pub patches: Option<usize>,
    /// Most patches the precision target may use (null: 32, or `patches`
    /// when that is more).
    #[schemars(range(min = 1, max = 1024))]
    pub max_patches: Option<usize>,
    /// Precision target on mu: patches are added one at a time until the
    /// 95 % interval's half-width is at most this times |mean mu| (null:
    /// no target).
    #[schemars(range(min = 0.0001, max = 1.0))]
    pub ci_target_rel: Option<f64>,
    /// Survey line segment length, m: a multiple of 0.1 m, at least a
    /// patch's road (null: the profile is one pavement). Needs
    /// `profile_offset_mm` 0 and `periodic` off.
    #[schemars(range(min = 0.1, max = 100000.0))]
    pub segment_m: Option<f64>,
    /// Chainage of the profile's first distance, m (segments report start
    /// chainage + the crop start in the file's distances + i segment_m).
    #[schemars(range(min = -10000000.0, max = 10000000.0))]
    pub start_chainage_m: f64,
    /// Flag a job or segment whose mean mu is below this (and flag it
    /// certain when its interval's upper bound is too); null: no flag.
    #[schemars(range(min = 0.0, max = 10.0))]
    pub mu_threshold: Option<f64>,
}

impl Default for JobInputs {
    fn default() -> Self {
        let c = ChainSettings::default();
        JobInputs {
            velocities_m_s: default_velocities(),
            temperature_c: 20.0,
            pressure_mpa: 0.2,
            // The MODEL.md 7 defaults in API units, written out so they echo
            // exactly (3.3, not 3.3000000000000003).
            elements: c.elements,
            spacing_um: 3.3,
            tread_height_mm: 10.0,
            coupling_length_mm: 0.1,
            road_modulus_gpa: 30.0,
            slide_mm: 10.0,
            windows: c.windows,
            penetration_steps: c.penetration_steps,
            substeps: c.substeps,
            profile_offset_mm: 0.0,
            loading_time_s: c.loading_time_s,
            thermal: c.thermal,
            thermal_layer_mm: None,
            strain: c.strain,
            inertia: c.inertia,
            mass_scale: c.mass_scale,
            rho_inf: c.rho_inf,
            rim: c.rim,
            periodic: c.periodic,
            persson_q1_max_per_m: 1e7,
            persson_points_per_decade: 10,
            full_shape: false,
            patches: None,
            max_patches: None,
            ci_target_rel: None,
            segment_m: None,
            start_chainage_m: 0.0,
            mu_threshold: None,
        }
    }
}

impl JobInputs {
    /// The precision target's maximum patch count with its default filled.
    pub fn effective_max_patches(&self) -> usize {
        let first = self.patches.unwrap_or(crate::sampling::DEFAULT_PATCHES);
        match self.max_patches {
            Some(m) => m,
            None if self.ci_target_rel.is_some() => DEFAULT_MAX_PATCHES.max(first),
            None => first,
        }
    }

    /// The chain settings in SI units.
    pub fn chain_settings(&self) -> ChainSettings {
        ChainSettings {
            elements: self.elements,
            // Divisions give the correctly rounded SI value of a decimal input
            // (3.3 um -> 3.3e-6 m exactly as written).
            spacing_m: self.spacing_um / 1e6,
            tread_height_m: self.tread_height_mm / 1e3,
            coupling_length_m: self.coupling_length_mm / 1e3,
            road_modulus_pa: self.road_modulus_gpa * 1e9,
            slide_m: self.slide_mm / 1e3,
            windows: self.windows,
            penetration_steps: self.penetration_steps,
            substeps: self.substeps,
            offset_m: self.profile_offset_mm / 1e3,
            loading_time_s: self.loading_time_s,
            thermal: self.thermal,
            thermal_layer_m: self.thermal_layer_mm.map(|d| d / 1e3),
            strain: self.strain,
            inertia: self.inertia,
            mass_scale: self.mass_scale,
            rho_inf: self.rho_inf,
            rim: self.rim,
            periodic: self.periodic,
            shape_points: if self.full_shape {
                usize::MAX
            } else {
                chain::run::SHAPE_POINTS
            },
            ..ChainSettings::default()
        }
    }
}

/// The JSON Schema of [`JobInputs`] in OpenAPI 3.0's dialect, subschemas
/// inline: every input's description (its doc comment), type, range and
/// default. The service's process description and `openapi.yaml` are
/// derived from it.
pub fn job_inputs_schema() -> serde_json::Value {
    let mut settings = schemars::generate::SchemaSettings::openapi3();
    settings.inline_subschemas = true;
    let mut v = settings
        .into_generator()
        .into_root_schema_for::<JobInputs>()
        .to_value();
    if let Some(o) = v.as_object_mut() {
        o.remove("$schema");
        o.remove("title");
        // schemars marks unsigned integers "uint", a format OpenAPI 3.0 does
        // not define; the minimum says it.
        if let Some(props) = o.get_mut("properties").and_then(|p| p.as_object_mut()) {
            for p in props.values_mut().filter_map(|p| p.as_object_mut()) {
                if p.get("format").is_some_and(|f| f != "double") {
                    p.remove("format");
                }
            }
        }
    }
    v
}

/// The profile of a job: cropped and prepared, with what identifies it.
#[derive(Debug, Clone, PartialEq)]
pub struct JobProfile {
    /// A name for people.
    pub name: String,
    /// The prepared (cropped, dropout-filled, detrended) profile.
    pub prepared: PreparedProfile,
    /// Crop start in the file's distances, m.
    pub crop_start_m: Option<f64>,
    /// Crop end, m.
    pub crop_end_m: Option<f64>,
    /// SHA-256 of the cropped samples (x and h as little-endian f64, NaN kept).
    pub sha256: String,
    /// The crop start in the file's distances, m (the first sample's
    /// distance when not cropped; 0 for height-only uploads): where
    /// chainages start.
    pub origin_m: f64,
    /// Indices of the samples that were dropouts (interpolated), ascending:
    /// a survey segment counts its own.
    pub dropout_at: Vec<usize>,
    /// The MPD procedure's 100 mm segments: start from the crop start, m,
    /// and the mean segment depth, m, of the valid ones (MODEL.md 1.1).
    pub msd: Vec<(f64, Option<f64>)>,
}

impl JobProfile {
    /// Crops and prepares a raw profile (MODEL.md 1) with the default
    /// texture settings.
    pub fn new(
        name: &str,
        raw: &Profile,
        crop_start_m: Option<f64>,
        crop_end_m: Option<f64>,
    ) -> Result<JobProfile, JobError> {
        let settings = TextureSettings {
            crop_start_m,
            crop_end_m,
            ..TextureSettings::default()
        };
        JobProfile::with_settings(name, raw, &settings)
    }

    /// Crops and prepares a raw profile (MODEL.md 1) with `settings`' crop,
    /// dropout limit and MPD procedure (its spike threshold: a survey
    /// segment's MPD comes from these segment depths).
    pub fn with_settings(
        name: &str,
        raw: &Profile,
        settings: &TextureSettings,
    ) -> Result<JobProfile, JobError> {
        Ok(JobProfile::prepare(name, raw.clone(), settings)?.0)
    }

    /// [`JobProfile::with_settings`] and the profile's [`TextureMetrics`]
    /// (as [`texture::analyze`] gives them) in one pass over the raw
    /// profile, which it takes: an upload of a long survey line is cropped,
    /// prepared and analysed in its own buffers, not copied for each.
    pub fn analyzed(
        name: &str,
        raw: Profile,
        settings: &TextureSettings,
    ) -> Result<(JobProfile, TextureMetrics), TextureError> {
        let (profile, mpd) = JobProfile::prepare(name, raw, settings)?;
        let metrics = TextureMetrics::of_prepared(&profile.prepared, mpd, settings)?;
        Ok((profile, metrics))
    }

    fn prepare(
        name: &str,
        raw: Profile,
        settings: &TextureSettings,
    ) -> Result<(JobProfile, texture::MpdResult), TextureError> {
        let (crop_start_m, crop_end_m) = (settings.crop_start_m, settings.crop_end_m);
        let origin_m = crop_start_m.unwrap_or(raw.x_m[0]);
        let cropped = raw.into_cropped(crop_start_m, crop_end_m)?;
        // The dropout limit is refused before the MPD is worked out, as
        // preparing first would.
        cropped.check_dropouts(settings.max_dropout_fraction)?;
        let mpd = texture::mean_profile_depth(&cropped, &settings.mpd)?;
        let msd = mpd
            .segments
            .iter()
            .map(|g| (g.start_m, g.valid.then_some(g.msd_m)))
            .collect();
        let mut hash = Sha256::new();
        for (x, h) in cropped.x_m.iter().zip(&cropped.h_m) {
            hash.update(x.to_le_bytes());
            hash.update(h.to_le_bytes());
        }
        let dropout_at = cropped
            .h_m
            .iter()
            .enumerate()
            .filter(|(_, h)| !h.is_finite())
            .map(|(i, _)| i)
            .collect();
        let prepared = PreparedProfile::from_cropped(cropped, settings.max_dropout_fraction)?;
        Ok((
            JobProfile {
                name: name.to_string(),
                prepared,
                crop_start_m,
                crop_end_m,
                sha256: hex(&hash.finalize()),
                origin_m,
                dropout_at,
                msd,
            },
            mpd,
        ))
    }
}

/// SHA-256 of `bytes` as lower-case hex: the content hashes results echo.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a material's canonical JSON document.
pub fn material_sha256(m: &Material) -> String {
    let json = serde_json::to_string(m.doc()).unwrap_or_default();
    sha256_hex(json.as_bytes())
}

/// The result document's layout version (see [`ResultDocument::schema_version`]).
pub const RESULT_SCHEMA_VERSION: u32 = 3;

/// What the chain does with the rubber's strain dependence (MODEL.md 2.3),
/// for the result's provenance.
fn strain_model(s: &ChainSettings, material: &Material) -> String {
    match (s.strain, material.kraus().is_some()) {
        (true, true) => "Kraus storage factor s'(eps) only: it scales every column and link spring and damper (tau unchanged), ramped over each report window; the loss maximum p does not enter the chain (MODEL.md 2.3)".into(),
        (true, false) => "none: strain is on but the material has no Kraus parameters".into(),
        (false, _) => "none: strain is off".into(),
    }
}

/// The operator's limits on one job, checked at submission by
/// [`check_limits`] (the physical ranges are [`validate`]'s and hold for
/// everyone). The defaults admit a 1 km survey line at the paper defaults
/// (about 2,000 runs of 4e9 ERE x arm x steps each) and refuse what would
/// take one client weeks of CPU.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JobLimits {
    /// Most EREs N (default 1,000,000; the paper's is 30,000).
    pub max_elements: usize,
    /// Most velocities (default 20; MODEL.md's default is 5).
    pub max_velocities: usize,
    /// Most work, ERE x arm x steps over the whole job (default 1e13, about
    /// 3 core-hours at 1 ns each).
    pub max_work: f64,
    /// Most memory the job's runs may need at once, bytes (default 4 GiB;
    /// see [`JobEstimate::memory_bytes`]).
    pub max_memory_bytes: f64,
}

impl Default for JobLimits {
    fn default() -> Self {
        JobLimits {
            max_elements: 1_000_000,
            max_velocities: 20,
            max_work: 1e13,
            max_memory_bytes: 4.0 * 1024.0 * 1024.0 * 1024.0,
        }
    }
}

/// What a job will cost, estimated before it runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JobEstimate {
    /// ERE x arm x steps over every run (about 1 ns each on one core).
    pub work: f64,
    /// Independent runs: units of work (segments x patches x velocities, with
    /// every patch the precision target may add).
    pub runs: usize,
    /// Peak memory of the runs that may be in flight at once on `threads`
    /// threads, bytes: per run about 1.2 kB per ERE at 21 + 21 arms (measured
    /// 0.9 kB: 24 MB at N = 1e4, 365 MB at 4e5), the road under the chain
    /// over the slide at the friction step ((N + S / dx) x substeps heights)
    /// and a full-resolution shape when asked for; plus the profile.
    pub memory_bytes: f64,
}

/// Bytes per ERE and arm of one run's state and scratch (column and link
/// arms, two copies for the step's trial), and per ERE without arms; an
/// upper bound on the measured 0.9 kB per ERE of the default material.
const BYTES_PER_ERE_ARM: f64 = 16.0;
const BYTES_PER_ERE: f64 = 480.0;

/// Estimates a validated job's work and memory on `threads` threads.
pub fn estimate(
    profile: &JobProfile,
    material: &Material,
    inputs: &JobInputs,
    threads: usize,
) -> JobEstimate {
    let s = inputs.chain_settings();
    // Segments x patches, counting the precision target's most.
    let pieces = match inputs.segment_m {
        Some(seg) if seg > 0.0 => (profile.prepared.length_m() / seg).ceil().max(1.0),
        _ => 1.0,
    };
    let patches = inputs.effective_max_patches() as f64;
    let work = pieces * patches * chain::run::work(material, &s, &inputs.velocities_m_s);
    let arms = 2.0 * material.terms().len() as f64;
    let n = s.elements as f64;
    // The road under the chain over the whole slide, sampled at the
    // friction step: (L + S) / (S / steps) heights, at the velocity that
    // needs the most steps (the inertia limit raises them).
    let steps = inputs
        .velocities_m_s
        .iter()
        .map(|&v| chain::run::step_counts_f64(material, &s, v).1)
        .fold(1.0, f64::max);
    let road = (s.contact_length_m() + s.slide_m) / (s.slide_m / steps) * 8.0;
    let shape = if inputs.full_shape {
        n * 8.0 * 4.0
    } else {
        0.0
    };
    let per_run = n * (arms * BYTES_PER_ERE_ARM + BYTES_PER_ERE) + road + shape;
    let runs = (pieces * patches) as usize * inputs.velocities_m_s.len();
    let in_flight = runs.min(threads.max(1)) as f64;
    let profile_bytes = profile.prepared.x_m.len() as f64 * 16.0;
    JobEstimate {
        work,
        runs,
        memory_bytes: per_run * in_flight + profile_bytes * 2.0,
    }
}

/// Checks an estimate against the operator's limits; the error names the
/// input to change and the limit.
pub fn check_limits(
    inputs: &JobInputs,
    e: &JobEstimate,
    limits: &JobLimits,
) -> Result<(), JobError> {
    let over = |field: &str, message: String| {
        Err(JobError::Invalid {
            field: field.into(),
            message,
        })
    };
    if inputs.elements > limits.max_elements {
        return over(
            "elements",
            format!(
                "must be at most {} on this server (the operator's limit), got {}",
                limits.max_elements, inputs.elements
            ),
        );
    }
    if inputs.velocities_m_s.len() > limits.max_velocities {
        return over(
            "velocities_m_s",
            format!(
                "at most {} velocities on this server (the operator's limit), got {}",
                limits.max_velocities,
                inputs.velocities_m_s.len()
            ),
        );
    }
    if e.work > limits.max_work {
        return over(
            "elements",
            format!(
                "the job needs {:.3e} ERE x arm x steps (elements x arms x steps, summed over velocities), above this server's limit of {:.3e}; use fewer elements or velocities, a coarser spacing or a shorter slide",
                e.work, limits.max_work
            ),
        );
    }
    if e.memory_bytes > limits.max_memory_bytes {
        return over(
            "elements",
            format!(
                "the job would need about {:.0} MiB of memory, above this server's limit of {:.0} MiB; use fewer elements",
                e.memory_bytes / 1048576.0,
                limits.max_memory_bytes / 1048576.0
            ),
        );
    }
    Ok(())
}

/// Checks a job before any work: everything the chain and Persson will
/// refuse, with the physical ranges of [`chain::run::ranges`] and the
/// material's temperature range. The operator's limits are
/// [`check_limits`]'s.
pub fn validate(
    profile: &JobProfile,
    material: &Material,
    inputs: &JobInputs,
) -> Result<(), JobError> {
    if !(inputs.temperature_c.is_finite()) {
        return Err(JobError::Invalid {
            field: "temperature_c".into(),
            message: "must be a finite number".into(),
        });
    }
    if !(inputs.persson_q1_max_per_m.is_finite()
        && inputs.persson_q1_max_per_m > 0.0
        && inputs.persson_q1_max_per_m <= 1e12)
    {
        return Err(JobError::Invalid {
            field: "persson_q1_max_per_m".into(),
            message: format!(
                "must be > 0 and at most 1e12 rad/m, got {} rad/m",
                inputs.persson_q1_max_per_m
            ),
        });
    }
    if !(1..=100).contains(&inputs.persson_points_per_decade) {
        return Err(JobError::Invalid {
            field: "persson_points_per_decade".into(),
            message: format!("must be 1 to 100, got {}", inputs.persson_points_per_decade),
        });
    }
    if inputs.velocities_m_s.len() > 100 {
        return Err(JobError::Invalid {
            field: "velocities_m_s".into(),
            message: format!(
                "at most 100 velocities, got {}",
                inputs.velocities_m_s.len()
            ),
        });
    }
    validate_sampling(inputs)?;
    let s = inputs.chain_settings();
    chain::run::validate(
        &profile.prepared,
        material,
        &s,
        inputs.temperature_c + KELVIN_OFFSET,
        inputs.pressure_mpa * 1e6,
        &inputs.velocities_m_s,
    )?;
    // The patches and segments fit the profile.
    JobPlan::new(profile, inputs)?;
    Ok(())
}

/// What every result of these inputs should say (a spacing finer than the
/// profile's sampling, strain without Kraus parameters, inertia).
fn base_warnings(profile: &JobProfile, material: &Material, inputs: &JobInputs) -> Vec<String> {
    let s = inputs.chain_settings();
    let mut warnings = Vec::new();
    let sampling = profile.prepared.mean_spacing_m();
    if s.spacing_m < sampling {
        warnings.push(format!(
            "the ERE spacing ({:.3} um) is finer than the profile's sampling ({:.3} um): the texture between samples is linear interpolation, not information",
            s.spacing_m * 1e6,
            sampling * 1e6
        ));
    }
    if s.strain && material.kraus().is_none() {
        warnings.push("strain is on but the material has no Kraus parameters: the rubber is strain-independent".into());
    }
    if s.inertia {
        warnings.push("inertia is on: where nodes snap off asperities the dynamic results do not tend to the quasi-static ones as the mass shrinks (the released spring energy rings down and is dissipated)".into());
    }
    warnings
}

/// The sampling inputs of MODEL.md 7.1 in their ranges.
fn validate_sampling(inputs: &JobInputs) -> Result<(), JobError> {
    let bad = |field: &str, message: String| {
        Err(JobError::Invalid {
            field: field.into(),
            message,
        })
    };
    let max = crate::sampling::MAX_PATCHES;
    if let Some(k) = inputs.patches {
        if !(1..=max).contains(&k) {
            return bad("patches", format!("must be 1 to {max}, got {k}"));
        }
    }
    if let Some(m) = inputs.max_patches {
        let first = inputs.patches.unwrap_or(crate::sampling::DEFAULT_PATCHES);
        if !(1..=max).contains(&m) || m < first {
            return bad(
                "max_patches",
                format!("must be from patches ({first}) to {max}, got {m}"),
            );
        }
    }
    if let Some(t) = inputs.ci_target_rel {
        if !(t.is_finite() && (1e-4..=1.0).contains(&t)) {
            return bad(
                "ci_target_rel",
                format!("must be from 0.0001 to 1, got {t}"),
            );
        }
    }
    if let Some(seg) = inputs.segment_m {
        if !(seg.is_finite() && (0.1..=1e5).contains(&seg)) {
            return bad(
                "segment_m",
                format!("must be from 0.1 to 100000 m, got {seg} m"),
            );
        }
        if inputs.profile_offset_mm != 0.0 {
            return bad(
                "profile_offset_mm",
                format!(
                    "must be 0 for a survey line (segment_m set): segments start at the crop start, got {} mm",
                    inputs.profile_offset_mm
                ),
            );
        }
        if inputs.periodic {
            return bad(
                "periodic",
                "must be false for a survey line (segment_m set)".into(),
            );
        }
    }
    if !(inputs.start_chainage_m.is_finite() && inputs.start_chainage_m.abs() <= 1e7) {
        return bad(
            "start_chainage_m",
            format!(
                "must be from -1e7 to 1e7 m, got {} m",
                inputs.start_chainage_m
            ),
        );
    }
    if let Some(t) = inputs.mu_threshold {
        if !(t.is_finite() && (0.0..=10.0).contains(&t)) {
            return bad("mu_threshold", format!("must be from 0 to 10, got {t}"));
        }
    }
    Ok(())
}

/// Runs a whole job on `threads` threads: its units of work (segment x
/// patch x velocity, MODEL.md 7.1), the precision target's extra patches
/// one round at a time, then the assembly with Persson's reference. The
/// numbers do not depend on `threads`: every unit is computed alone and
/// the target counts patches in order.
pub fn run_job(
    profile: &JobProfile,
    material: &Material,
    inputs: &JobInputs,
    threads: usize,
    control: &Control<'_>,
) -> Result<ResultDocument, JobError> {
    validate(profile, material, inputs)?;
    let plan = JobPlan::new(profile, inputs)?;
    let units = plan.units();
    let mut outcomes: Vec<Option<Result<UnitResult, JobError>>> = vec![None; units.len()];
    let mut batch: Vec<usize> = units.iter().filter(|u| !u.held).map(|u| u.index).collect();
    let segment_profiles: Vec<
        std::sync::OnceLock<Result<std::borrow::Cow<'_, PreparedProfile>, JobError>>,
    > = (0..plan.segments.len())
        .map(|_| Default::default())
        .collect();
    let mut known = batch.len();
    let mut done = 0;
    while !batch.is_empty() {
        let results = run_units(
            &plan,
            profile,
            material,
            inputs,
            &units,
            &batch,
            &segment_profiles,
            threads,
            control,
            (done, known),
        );
        done += batch.len();
        for (i, r) in batch.iter().zip(results) {
            if matches!(r, Err(JobError::Chain(ChainError::Cancelled))) {
                return Err(JobError::Chain(ChainError::Cancelled));
            }
            outcomes[*i] = Some(r);
        }
        // The target's next round: one more patch for every (segment,
        // velocity) that needs it.
        let finished: Vec<Option<Option<f64>>> = outcomes
            .iter()
            .map(|o| {
                o.as_ref()
                    .map(|r| r.as_ref().ok().map(|u| u.velocity.friction.mu))
            })
            .collect();
        batch = next_round(&plan, &units, &finished);
        known += batch.len();
    }
    assemble(profile, material, inputs, &plan, &outcomes)
}

/// The held units the precision target asks for next: per (segment,
/// velocity), the first not yet run when every earlier patch is finished
/// and the target needs more. `finished[i]` is unit `i`'s state: `None`
/// not finished, `Some(None)` failed, `Some(Some(mu))` done.
pub fn next_round(
    plan: &JobPlan,
    units: &[WorkUnit],
    finished: &[Option<Option<f64>>],
) -> Vec<usize> {
    let nv = plan.velocities_m_s.len();
    let mut out = Vec::new();
    for seg in 0..plan.segments.len() {
        for v in 0..nv {
            let group: Vec<&WorkUnit> = units
                .iter()
                .filter(|u| u.segment == seg && u.velocity == v)
                .collect();
            let mu: Vec<Option<f64>> = group.iter().map_while(|u| finished[u.index]).collect();
            if mu.len() < group.len() && plan.needs_more(seg, &mu) {
                out.push(group[mu.len()].index);
            }
        }
    }
    out
}

/// Runs `batch` (unit indices) on `threads` threads in
/// [`chain::run::start_order`] of their work,
/// returning the outcomes in the batch's order. Progress is reported over
/// `(done, known)` units of the whole job.
#[allow(clippy::too_many_arguments)]
fn run_units<'p>(
    plan: &JobPlan,
    profile: &'p JobProfile,
    material: &Material,
    inputs: &JobInputs,
    units: &[WorkUnit],
    batch: &[usize],
    segment_profiles: &[std::sync::OnceLock<
        Result<std::borrow::Cow<'p, PreparedProfile>, JobError>,
    >],
    threads: usize,
    control: &Control<'_>,
    (done_before, known): (usize, usize),
) -> Vec<Result<UnitResult, JobError>> {
    use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
    let n = batch.len();
    let cost: Vec<f64> = batch
        .iter()
        .map(|&i| plan.unit_work(material, inputs, units[i].velocity))
        .collect();
    let order = chain::run::start_order(
        &cost,
        |i| plan.velocities_m_s[units[batch[i]].velocity],
        inputs.thermal,
    );
    let next = AtomicUsize::new(0);
    let results: std::sync::Mutex<Vec<Option<Result<UnitResult, JobError>>>> =
        std::sync::Mutex::new(vec![None; n]);
    // Each running unit's fraction, as f64 bits.
    let fractions: Vec<AtomicU64> = (0..n).map(|_| AtomicU64::new(0)).collect();
    let finished = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let threads = threads.max(1);
    let workers = threads.min(n);
    let cores = chain::run::Cores::new(threads - workers);
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= n || stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let slot = order[k];
                    let unit = units[batch[slot]];
                    let v = plan.velocities_m_s[unit.velocity];
                    let r = match segment_profiles[unit.segment]
                        .get_or_init(|| plan.segment_profile(profile, unit.segment))
                    {
                        Err(e) => Err(e.clone()),
                        Ok(p) => {
                            let mut on_step = |stage: chain::Stage, k: usize, total: usize| {
                                if !k.is_multiple_of(Control::CHECK_EVERY) {
                                    return;
                                }
                                fractions[slot].store(
                                    (k as f64 / total.max(1) as f64 * 0.5
                                        + if stage == chain::Stage::Friction {
                                            0.5
                                        } else {
                                            0.0
                                        })
                                    .to_bits(),
                                    Ordering::Relaxed,
                                );
                                if let Some(report) = control.progress {
                                    let running: f64 = fractions
                                        .iter()
                                        .map(|f| f64::from_bits(f.load(Ordering::Relaxed)))
                                        .sum();
                                    report(Progress {
                                        fraction: (done_before as f64 + running)
                                            / known.max(1) as f64,
                                        stage,
                                        velocity_m_s: v,
                                    });
                                }
                            };
                            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                                run_unit(
                                    plan,
                                    p,
                                    material,
                                    inputs,
                                    unit,
                                    control,
                                    &mut on_step,
                                    &cores,
                                )
                            }))
                            .unwrap_or_else(|panic| {
                                Err(JobError::Unit(format!(
                                    "the solver panicked: {}",
                                    panic
                                        .downcast_ref::<&str>()
                                        .map(|s| s.to_string())
                                        .or_else(|| panic.downcast_ref::<String>().cloned())
                                        .unwrap_or_else(|| "a panic without a message".into())
                                )))
                            })
                        }
                    };
                    fractions[slot].store(1f64.to_bits(), Ordering::Relaxed);
                    finished.fetch_add(1, Ordering::Relaxed);
                    if matches!(r, Err(JobError::Chain(ChainError::Cancelled))) {
                        stop.store(true, Ordering::Relaxed);
                    }
                    results.lock().unwrap_or_else(|e| e.into_inner())[slot] = Some(r);
                }
                // Out of units: lend this core to the ones still running.
                cores.release();
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.unwrap_or(Err(JobError::Chain(ChainError::Cancelled))))
        .collect()
}

#[cfg(test)]
mod tests;
