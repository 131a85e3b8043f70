//! The result document of a job (MODEL.md 4, 5, 7): every figure in API
//! units named in its field, built from the chain's SI results.

use super::JobInputs;
use crate::chain::{Balance, VelocityResult};
use crate::sampling::PatchStats;
use serde::{Deserialize, Serialize};

/// The result document of a job (API units in every name).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultDocument {
    /// The document's layout version: 2 since the energy balance is
    /// relative to the turnover and the penetration reports its own; 3
    /// since a job samples patches (and segments) and the per-velocity
    /// figures are their means (MODEL.md 7.1).
    pub schema_version: u32,
    /// One entry per velocity, in the order asked: the means over the
    /// patches (of every segment, for a survey) in the fields clients read
    /// for one patch, the patches and their statistics in `sampling`.
    pub results: Vec<VelocityDocument>,
    /// How the job sampled its profile.
    #[serde(default)]
    pub sampling: SamplingDocument,
    /// A survey line's segments (empty without `segment_m`).
    #[serde(default)]
    pub segments: Vec<SegmentDocument>,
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
    /// The measured part of the profile's spectrum: its first and last bin
    /// centres, rad/m.
    pub q_measured_per_m: [f64; 2],
    /// The parts of [q0, q1] outside it, rad/m: below, the fitted power law
    /// continued from the first bin; above, from the last (MODEL.md 1.2).
    pub q_extrapolated_per_m: Vec<[f64; 2]>,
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
    /// The patches and their statistics (MODEL.md 7.1). The fields above
    /// that they cover (mu, mu_work, depth, mean separation, contact ratio,
    /// temperature rises) hold the means; the windows, shape, history and
    /// the rest are patch 0's (of segment 0), or of the first patch that
    /// did not fail.
    #[serde(default)]
    pub sampling: SampleDocument,
}

/// How a job sampled its profile (MODEL.md 7.1).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SamplingDocument {
    /// Patches per segment (or per job) the job started from: as asked, or
    /// the default lowered to avoid overlap.
    pub patches: usize,
    /// The default this was lowered from, when it was.
    pub lowered_from: Option<usize>,
    /// Most patches the precision target could use.
    pub max_patches: usize,
    /// The precision target on mu (half-width of the 95 % interval over
    /// |mean|), when set.
    pub ci_target_rel: Option<f64>,
    /// Whether every (segment,) velocity reached it (null without a target).
    pub target_reached: Option<bool>,
    /// The usable length the patches' starts spread over, mm (the job's;
    /// each segment has its own).
    pub usable_mm: f64,
    /// Pairs of overlapping patches (over every segment).
    pub overlapping_pairs: usize,
    /// Units of work (segment x patch x velocity) the plan holds, with the
    /// target's held ones.
    pub units: usize,
    /// Units the result counts.
    pub units_used: usize,
    /// Units that failed (their patch is reported with the reason).
    pub units_failed: usize,
}

/// One patch's figures at one velocity.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PatchDocument {
    /// Segment index (0 without segments).
    pub segment: usize,
    /// Patch index within its segment.
    pub patch: usize,
    /// Where the patch's contact window starts, mm from the crop start.
    pub start_mm: f64,
    /// Its chainage, m (the start chainage + the crop start + start_mm).
    pub chainage_m: f64,
    /// Equilibrium mu (energy).
    pub mu: Option<f64>,
    /// mu from the road's work.
    pub mu_work: Option<f64>,
    /// Penetration depth, mm.
    pub depth_mm: Option<f64>,
    /// Mean separation, mm.
    pub mean_separation_mm: Option<f64>,
    /// Contact ratio after penetration.
    pub contact_ratio: Option<f64>,
    /// Highest temperature rise, degC.
    pub temperature_rise_max_c: Option<f64>,
    /// Mean temperature rise, degC.
    pub temperature_rise_mean_c: Option<f64>,
    /// |load work| over the dissipation of the windows mu is taken from:
    /// above 0.05 the rim is still settling (a warning says so).
    pub load_work_share: Option<f64>,
    /// Why the patch has no figures.
    pub error: Option<String>,
}

/// The patches of one velocity (of a job or of a segment) and their
/// statistics: the mean, sample std, standard error and the 95 % interval
/// of the mean (Student t; null for one patch or when every patch failed).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SampleDocument {
    /// The patches counted, in order (failed ones with their reason).
    pub patches: Vec<PatchDocument>,
    /// mu's statistics.
    pub mu: Option<PatchStats>,
    /// mu_work's.
    pub mu_work: Option<PatchStats>,
    /// Penetration depth's, mm.
    pub depth_mm: Option<PatchStats>,
    /// Mean separation's, mm.
    pub mean_separation_mm: Option<PatchStats>,
    /// Contact ratio's.
    pub contact_ratio: Option<PatchStats>,
    /// Highest temperature rise's, degC.
    pub temperature_rise_max_c: Option<PatchStats>,
    /// Mean temperature rise's, degC.
    pub temperature_rise_mean_c: Option<PatchStats>,
    /// Whether the precision target was reached (null without one).
    pub target_reached: Option<bool>,
    /// Patches that failed.
    pub failed_patches: usize,
    /// Mean mu below `mu_threshold` (null without a threshold).
    pub flagged: Option<bool>,
    /// The interval's upper bound below it too: certainly below.
    pub flagged_certain: Option<bool>,
}

/// One velocity of a survey segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentVelocityDocument {
    /// Velocity, m/s.
    pub velocity_m_s: f64,
    /// The segment's patches and their statistics.
    pub sampling: SampleDocument,
    /// Persson's mu from the segment's own spectrum.
    pub persson_mu: Option<f64>,
}

/// One segment of a survey line (MODEL.md 7.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentDocument {
    /// Index along the line.
    pub index: usize,
    /// Start chainage, m.
    pub start_chainage_m: f64,
    /// End chainage, m.
    pub end_chainage_m: f64,
    /// Mean profile depth: the mean of the line's valid 100 mm segment
    /// depths starting inside it, mm (null when fewer than half are valid).
    pub mpd_mm: Option<f64>,
    /// Patches it started from.
    pub patches: usize,
    /// Overlapping pairs among them.
    pub overlapping_pairs: usize,
    /// Per velocity.
    pub results: Vec<SegmentVelocityDocument>,
    /// Why the segment has no figures (too many dropouts, every patch failed...).
    pub error: Option<String>,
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
    /// The module's energy balance over the loading.
    pub balance: BalanceDocument,
}

/// An energy balance, J per m of width: road work + load work = dissipation
/// + change of stored energy + softening + residual (MODEL.md 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BalanceDocument {
    /// Road work, J/m.
    pub road_work_j_per_m: f64,
    /// Load work, J/m.
    pub load_work_j_per_m: f64,
    /// Dissipation, J/m.
    pub dissipation_j_per_m: f64,
    /// Change of stored energy, J/m.
    pub stored_change_j_per_m: f64,
    /// Kraus softening work, J/m.
    pub softening_j_per_m: f64,
    /// Residual, J/m.
    pub residual_j_per_m: f64,
    /// Energy turnover, J/m.
    pub turnover_j_per_m: f64,
    /// Residual over turnover.
    pub residual_rel: f64,
}

impl From<&Balance> for BalanceDocument {
    fn from(b: &Balance) -> Self {
        BalanceDocument {
            road_work_j_per_m: b.road_work_j,
            load_work_j_per_m: b.load_work_j,
            dissipation_j_per_m: b.dissipation_j,
            stored_change_j_per_m: b.stored_change_j,
            softening_j_per_m: b.softening_j,
            residual_j_per_m: b.residual_j,
            turnover_j_per_m: b.turnover_j,
            residual_rel: b.residual_rel,
        }
    }
}

/// The deformed rubber over the texture, mm.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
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
    /// Largest |energy residual| of a window over its turnover.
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
    /// Residual, J/m.
    pub residual_j_per_m: f64,
    /// Energy turnover, J/m.
    pub turnover_j_per_m: f64,
    /// Residual over turnover.
    pub residual_rel: f64,
    /// Residual in friction units, R / (F_N v t_window).
    pub residual_mu: f64,
    /// Highest temperature rise at the window's end, degC.
    pub temperature_rise_max_c: f64,
}

fn mm(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x * 1e3).collect()
}

/// The statistics of a quantity over the patches that have it.
pub(super) fn stats_of(values: impl Iterator<Item = Option<f64>>) -> Option<PatchStats> {
    let v: Vec<f64> = values.flatten().collect();
    (!v.is_empty()).then(|| PatchStats::of(&v))
}

pub(super) fn velocity_document(r: &VelocityResult, persson: (f64, f64)) -> VelocityDocument {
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
            balance: (&p.balance).into(),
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
                    residual_j_per_m: w.residual_j,
                    turnover_j_per_m: w.turnover_j,
                    residual_rel: w.residual_rel,
                    residual_mu: w.residual_mu,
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
        sampling: SampleDocument::default(),
    }
}
