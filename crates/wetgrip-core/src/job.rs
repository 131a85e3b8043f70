//! A job: one profile, one material, conditions and model settings, to the
//! result document (MODEL.md 7). Shared by the CLI and the service, so both
//! return the same numbers for the same inputs.

use crate::chain::{self, ChainError, ChainSettings, Control, RimControl, VelocityResult};
use crate::material::{Material, MaterialError};
use crate::persson::{self, PerssonError, PerssonSettings};
use crate::texture::{self, PreparedProfile, Profile, TextureError, TextureSettings};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Celsius to kelvin offset.
const KELVIN: f64 = 273.15;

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
}

impl JobError {
    /// True when the job was cancelled (not a failure of the inputs).
    pub fn is_cancelled(&self) -> bool {
        matches!(self, JobError::Chain(ChainError::Cancelled))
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
            _ => None,
        }
    }
}

fn default_velocities() -> Vec<f64> {
    vec![0.1, 1.0, 3.0, 10.0, 30.0]
}

/// The job inputs in API units, every one with its MODEL.md default; the
/// names are the `wetgrip simulate` flags with underscores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JobInputs {
    /// Sliding velocities, m/s.
    pub velocities_m_s: Vec<f64>,
    /// Rubber start temperature, degC.
    pub temperature_c: f64,
    /// Nominal contact pressure, MPa.
    pub pressure_mpa: f64,
    /// Number of EREs N.
    pub elements: usize,
    /// ERE spacing, um.
    pub spacing_um: f64,
    /// Tread height L0, mm.
    pub tread_height_mm: f64,
    /// Coupling length l_c, mm.
    pub coupling_length_mm: f64,
    /// Road modulus, GPa.
    pub road_modulus_gpa: f64,
    /// Sliding distance S, mm.
    pub slide_mm: f64,
    /// Report windows.
    pub windows: usize,
    /// Penetration load steps.
    pub penetration_steps: usize,
    /// Friction steps per ERE spacing.
    pub substeps: usize,
    /// Contact window offset from the crop start, mm.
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
    pub rho_inf: f64,
    /// Rim control: load or displacement.
    pub rim: RimControl,
    /// Wrap the profile periodically.
    pub periodic: bool,
    /// Cap on Persson's upper wavenumber, rad/m.
    pub persson_q1_max_per_m: f64,
    /// Velocities of Persson's dense sweep per decade.
    pub persson_points_per_decade: usize,
    /// Store the deformed shape at full resolution instead of <= 2,000 points.
    pub full_shape: bool,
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
        }
    }
}

impl JobInputs {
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
}

impl JobProfile {
    /// Crops and prepares a raw profile (MODEL.md 1).
    pub fn new(
        name: &str,
        raw: &Profile,
        crop_start_m: Option<f64>,
        crop_end_m: Option<f64>,
    ) -> Result<JobProfile, JobError> {
        let cropped = raw.crop(crop_start_m, crop_end_m)?;
        let prepared =
            PreparedProfile::new(&cropped, TextureSettings::default().max_dropout_fraction)?;
        let mut hash = Sha256::new();
        for (x, h) in cropped.x_m.iter().zip(&cropped.h_m) {
            hash.update(x.to_le_bytes());
            hash.update(h.to_le_bytes());
        }
        Ok(JobProfile {
            name: name.to_string(),
            prepared,
            crop_start_m,
            crop_end_m,
            sha256: hex(&hash.finalize()),
        })
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a material's canonical JSON document.
pub fn material_sha256(m: &Material) -> String {
    let json = serde_json::to_string(m.doc()).unwrap_or_default();
    hex(&Sha256::digest(json.as_bytes()))
}

/// The result document of a job (API units in every name).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultDocument {
    /// One entry per velocity, in the order asked.
    pub results: Vec<VelocityDocument>,
    /// Persson's dense sweep.
    pub persson: PerssonCurve,
    /// Things the user should know.
    pub warnings: Vec<String>,
    /// Every input with defaults filled, as used.
    pub settings: JobInputs,
    /// What produced the numbers.
    pub provenance: Provenance,
}

/// Provenance of a result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// wetgrip version.
    pub wetgrip_version: String,
    /// Profile name.
    pub profile: String,
    /// SHA-256 of the cropped profile samples.
    pub profile_sha256: String,
    /// Crop start, mm (null: from the first sample).
    pub crop_start_mm: Option<f64>,
    /// Crop end, mm (null: to the last sample).
    pub crop_end_mm: Option<f64>,
    /// Cropped profile length, mm.
    pub profile_length_mm: f64,
    /// Mean sampling interval of the profile, mm.
    pub profile_spacing_mm: f64,
    /// Material name.
    pub material: String,
    /// SHA-256 of the material's canonical JSON.
    pub material_sha256: String,
    /// What the chain does with the Kraus loss factor.
    pub strain_model: String,
}

/// Persson's sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerssonCurve {
    /// Velocities, m/s.
    pub velocities_m_s: Vec<f64>,
    /// Friction coefficients.
    pub mu: Vec<f64>,
    /// Contact area ratios P(q1).
    pub contact_ratio: Vec<f64>,
    /// Lower wavenumber, rad/m.
    pub q0_per_m: f64,
    /// Upper wavenumber, rad/m.
    pub q1_per_m: f64,
}

/// One velocity of the result document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VelocityDocument {
    /// Velocity, m/s.
    pub velocity_m_s: f64,
    /// Penetration module.
    pub penetration: PenetrationDocument,
    /// Friction module.
    pub friction: FrictionDocument,
    /// Persson's mu at this velocity.
    pub persson_mu: f64,
    /// Persson's contact ratio at this velocity.
    pub persson_contact_ratio: f64,
}

/// The penetration module's figures, mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PenetrationDocument {
    /// How deep the rubber reaches below the highest peak, mm.
    pub depth_mm: f64,
    /// Mean rubber-road separation, mm.
    pub mean_separation_mm: f64,
    /// Fraction of EREs in contact.
    pub contact_ratio: f64,
    /// Mean column compression, mm.
    pub mean_compression_mm: f64,
    /// Loading time, s.
    pub loading_time_s: f64,
    /// Load steps.
    pub steps: usize,
    /// Deformed shape at the end of penetration.
    pub shape: ShapeDocument,
    /// Depth over the loading.
    pub history: Vec<DepthPoint>,
}

/// The deformed rubber over the texture, mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeDocument {
    /// Position from the contact window's start, mm.
    pub x_mm: Vec<f64>,
    /// Rubber (node) heights, mm.
    pub rubber_mm: Vec<f64>,
    /// Texture heights, mm.
    pub texture_mm: Vec<f64>,
}

/// One point of the depth history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthPoint {
    /// Time, s.
    pub t_s: f64,
    /// Load over F_N.
    pub load_fraction: f64,
    /// Depth, mm.
    pub depth_mm: f64,
}

/// The friction module's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrictionDocument {
    /// Equilibrium mu (energy), mean over the second half of the windows.
    pub mu: f64,
    /// Its sample standard deviation.
    pub mu_std: f64,
    /// Smallest window mu of the second half.
    pub mu_min: f64,
    /// Largest window mu of the second half.
    pub mu_max: f64,
    /// Mean mu_work (horizontal force) over the second half.
    pub mu_work: f64,
    /// Per report window.
    pub windows: Vec<WindowDocument>,
    /// Dissipated energy over the slide, J per m of width.
    pub dissipated_energy_j_per_m: f64,
    /// Highest temperature rise, degC.
    pub temperature_rise_max_c: f64,
    /// Mean temperature rise, degC.
    pub temperature_rise_mean_c: f64,
    /// Mean dynamic strain amplitude (last window).
    pub strain_amplitude_mean: f64,
    /// Largest dynamic strain amplitude (last window).
    pub strain_amplitude_max: f64,
    /// Mean Kraus storage factor at the end.
    pub storage_factor_mean: f64,
    /// Largest |energy residual| of a window over its input.
    pub energy_residual_max_rel: f64,
    /// Friction steps.
    pub steps: usize,
    /// Step, s.
    pub dt_s: f64,
    /// Mean contact active-set iterations per friction step.
    pub active_set_iterations_mean: f64,
    /// Most active-set iterations in a friction step.
    pub active_set_iterations_max: usize,
}

/// One report window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowDocument {
    /// End time from the friction start, s.
    pub t_end_s: f64,
    /// mu from dissipation.
    pub mu_energy: f64,
    /// mu from the road's work.
    pub mu_work: f64,
    /// Dissipation, J/m.
    pub dissipation_j_per_m: f64,
    /// Road work, J/m.
    pub road_work_j_per_m: f64,
    /// Load work, J/m.
    pub load_work_j_per_m: f64,
    /// Stored energy change, J/m.
    pub stored_change_j_per_m: f64,
    /// Kraus softening, J/m.
    pub softening_j_per_m: f64,
    /// Residual over input.
    pub residual_rel: f64,
    /// Highest temperature rise at the window's end, degC.
    pub temperature_rise_max_c: f64,
}

fn mm(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x * 1e3).collect()
}

fn velocity_document(r: &VelocityResult, persson: (f64, f64)) -> VelocityDocument {
    let p = &r.penetration;
    let f = &r.friction;
    VelocityDocument {
        velocity_m_s: r.velocity_m_s,
        penetration: PenetrationDocument {
            depth_mm: p.depth_m * 1e3,
            mean_separation_mm: p.mean_separation_m * 1e3,
            contact_ratio: p.contact_ratio,
            mean_compression_mm: p.mean_compression_m * 1e3,
            loading_time_s: p.loading_time_s,
            steps: p.steps,
            shape: ShapeDocument {
                x_mm: mm(&p.shape_x_m),
                rubber_mm: mm(&p.shape_y_m),
                texture_mm: mm(&p.shape_w_m),
            },
            history: p
                .history
                .iter()
                .map(|&(t_s, load_fraction, d)| DepthPoint {
                    t_s,
                    load_fraction,
                    depth_mm: d * 1e3,
                })
                .collect(),
        },
        friction: FrictionDocument {
            mu: f.mu,
            mu_std: f.mu_std,
            mu_min: f.mu_min,
            mu_max: f.mu_max,
            mu_work: f.mu_work,
            windows: f
                .windows
                .iter()
                .map(|w| WindowDocument {
                    t_end_s: w.t_end_s,
                    mu_energy: w.mu_energy,
                    mu_work: w.mu_work,
                    dissipation_j_per_m: w.dissipation_j,
                    road_work_j_per_m: w.road_work_j,
                    load_work_j_per_m: w.load_work_j,
                    stored_change_j_per_m: w.stored_change_j,
                    softening_j_per_m: w.softening_j,
                    residual_rel: w.residual_rel,
                    temperature_rise_max_c: w.temperature_rise_max_k,
                })
                .collect(),
            dissipated_energy_j_per_m: f.dissipated_energy_j,
            temperature_rise_max_c: f.temperature_rise_max_k,
            temperature_rise_mean_c: f.temperature_rise_mean_k,
            strain_amplitude_mean: f.strain_amplitude_mean,
            strain_amplitude_max: f.strain_amplitude_max,
            storage_factor_mean: f.storage_factor_mean,
            energy_residual_max_rel: f.energy_residual_max_rel,
            steps: f.steps,
            dt_s: f.dt_s,
            active_set_iterations_mean: f.mean_iterations,
            active_set_iterations_max: f.max_iterations,
        },
        persson_mu: persson.0,
        persson_contact_ratio: persson.1,
    }
}

/// Checks a job before any work: everything the chain and Persson will refuse.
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
    if !(inputs.persson_q1_max_per_m.is_finite() && inputs.persson_q1_max_per_m > 0.0) {
        return Err(JobError::Invalid {
            field: "persson_q1_max_per_m".into(),
            message: "must be > 0".into(),
        });
    }
    if !(1..=100).contains(&inputs.persson_points_per_decade) {
        return Err(JobError::Invalid {
            field: "persson_points_per_decade".into(),
            message: "must be 1 to 100".into(),
        });
    }
    if inputs.velocities_m_s.len() > 100 {
        return Err(JobError::Invalid {
            field: "velocities_m_s".into(),
            message: "at most 100 velocities".into(),
        });
    }
    let s = inputs.chain_settings();
    chain::run::validate(
        &profile.prepared,
        material,
        &s,
        inputs.temperature_c + KELVIN,
        inputs.pressure_mpa * 1e6,
        &inputs.velocities_m_s,
    )?;
    Ok(())
}

/// Runs a whole job: every velocity's penetration and friction (in parallel
/// on `threads`), Persson at the same velocities and a dense sweep.
pub fn run_job(
    profile: &JobProfile,
    material: &Material,
    inputs: &JobInputs,
    threads: usize,
    control: &Control<'_>,
) -> Result<ResultDocument, JobError> {
    validate(profile, material, inputs)?;
    let s = inputs.chain_settings();
    let mut warnings = Vec::new();
    let t_k = inputs.temperature_c + KELVIN;
    let sigma = inputs.pressure_mpa * 1e6;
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

    // Persson's reference over the same profile and conditions.
    let q0 = 2.0 * std::f64::consts::PI / s.contact_length_m();
    let q1 = (std::f64::consts::PI / sampling).min(inputs.persson_q1_max_per_m);
    let (spectrum, spec_warnings) =
        texture::isotropic_spectrum(&profile.prepared, &TextureSettings::default(), q1)?;
    warnings.extend(spec_warnings);
    let ps = PerssonSettings::new(t_k, sigma, q0, q1);
    let at_v = persson::persson_mu(&spectrum, material, &ps, &inputs.velocities_m_s)?;
    let (v_lo, v_hi) = inputs
        .velocities_m_s
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    let sweep_v =
        persson::log_velocities(v_lo / 10.0, v_hi * 10.0, inputs.persson_points_per_decade)?;
    let sweep = persson::persson_mu(&spectrum, material, &ps, &sweep_v)?;

    let mut chain_results = chain::run_velocities(
        &profile.prepared,
        material,
        &s,
        t_k,
        sigma,
        &inputs.velocities_m_s,
        threads,
        control,
    )?;
    for r in &chain_results {
        if r.friction.energy_residual_max_rel > 0.03 {
            warnings.push(format!(
                "at {} m/s a window's energy balance is off by {:.1} % of its input; more substeps reduce it",
                r.velocity_m_s,
                100.0 * r.friction.energy_residual_max_rel
            ));
        }
    }
    let results = chain_results
        .drain(..)
        .zip(&at_v)
        .map(|(r, p)| velocity_document(&r, (p.mu, p.contact_ratio)))
        .collect();
    Ok(ResultDocument {
        results,
        persson: PerssonCurve {
            velocities_m_s: sweep.iter().map(|p| p.velocity_m_s).collect(),
            mu: sweep.iter().map(|p| p.mu).collect(),
            contact_ratio: sweep.iter().map(|p| p.contact_ratio).collect(),
            q0_per_m: q0,
            q1_per_m: q1,
        },
        warnings,
        settings: inputs.clone(),
        provenance: Provenance {
            wetgrip_version: crate::VERSION.to_string(),
            profile: profile.name.clone(),
            profile_sha256: profile.sha256.clone(),
            crop_start_mm: profile.crop_start_m.map(|v| v * 1e3),
            crop_end_mm: profile.crop_end_m.map(|v| v * 1e3),
            profile_length_mm: profile.prepared.length_m() * 1e3,
            profile_spacing_mm: sampling * 1e3,
            material: material.name().to_string(),
            material_sha256: material_sha256(material),
            strain_model: "Kraus storage factor s'(eps) scales every column and link spring and damper; the loss maximum p does not enter the chain (MODEL.md 2.3)".into(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_the_chain_settings() {
        // The API-unit defaults convert to the SI defaults (to the last bit
        // or two: 3.3 um / 1e6 is one ulp from the literal 3.3e-6 m).
        let a = serde_json::to_value(JobInputs::default().chain_settings()).unwrap();
        let b = serde_json::to_value(ChainSettings::default()).unwrap();
        let (a, b) = (a.as_object().unwrap(), b.as_object().unwrap());
        assert_eq!(a.len(), b.len());
        for (k, va) in a {
            let vb = &b[k];
            match (va.as_f64(), vb.as_f64()) {
                (Some(x), Some(y)) => assert!((x - y).abs() <= 1e-15 * y.abs(), "{k}: {x} vs {y}"),
                _ => assert_eq!(va, vb, "{k}"),
            }
        }
    }
}
