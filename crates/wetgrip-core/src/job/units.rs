//! A job's units of work (MODEL.md 7.1): every (segment, patch, velocity)
//! run is independent, so the CLI spreads them over threads and the service
//! over workers, and the numbers do not depend on how many there are.

use super::document::{velocity_document, VelocityDocument};
use super::{JobError, JobInputs, JobProfile};
use crate::chain::run::Cores;
use crate::chain::{self, Conditions, Control, Stage};
use crate::material::{Material, KELVIN_OFFSET};
use crate::sampling::{self, PatchPlan, PatchStats, SamplingError, DEFAULT_PATCHES};
use crate::texture::{profile::detrend, PreparedProfile, TextureError, TextureSettings};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// Patches the precision target may add when the job does not say.
pub const DEFAULT_MAX_PATCHES: usize = 32;

/// One piece of the job's profile sampled as a pavement: the whole cropped
/// profile, or one segment of a survey line.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedSegment {
    /// Index in the job (0 for a job without segments).
    pub index: usize,
    /// First and one-past-last sample of the job's prepared profile.
    pub samples: (usize, usize),
    /// Start and end from the crop start, m (`[i s, (i + 1) s)`).
    pub range_m: (f64, f64),
    /// Its patches, or why it has none (a segment shorter than a patch).
    pub patches: Result<PatchPlan, String>,
}

/// The plan of a job: its segments, their patches and the units of work.
#[derive(Debug, Clone, PartialEq)]
pub struct JobPlan {
    /// Whether the job samples a survey line by segment.
    pub survey: bool,
    /// The segments (one for a job without `segment_m`).
    pub segments: Vec<PlannedSegment>,
    /// Patches per segment the precision target starts from (and the only
    /// ones without a target), before lowering to avoid overlap.
    pub patches: usize,
    /// Most patches a segment may use (the precision target's maximum;
    /// `patches` without a target).
    pub max_patches: usize,
    /// The precision target on mu, relative.
    pub ci_target_rel: Option<f64>,
    /// Velocities, m/s.
    pub velocities_m_s: Vec<f64>,
    /// What planning had to tell the user (a dropped last piece).
    pub warnings: Vec<String>,
}

/// One unit of work: patch `patch` of segment `segment` at velocity index
/// `velocity`. `held` units run only when the precision target asks for
/// them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkUnit {
    /// Position in the job's unit list.
    pub index: usize,
    /// Segment index.
    pub segment: usize,
    /// Patch index within the segment.
    pub patch: usize,
    /// Index into the job's velocities.
    pub velocity: usize,
    /// Beyond the patches asked for: run only if the target needs it.
    pub held: bool,
}

/// What one unit returns: its velocity's document (shape and history only
/// for patch 0 of segment 0, the one the plots draw) and the load work's
/// share of the dissipation over the second half of the windows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnitResult {
    /// The run's figures.
    pub velocity: VelocityDocument,
    /// |load work| / dissipation over the windows mu is taken from.
    pub load_work_share: f64,
}

fn sampling_error(e: SamplingError) -> JobError {
    match e {
        SamplingError::Invalid { field, message } => JobError::Invalid { field, message },
        SamplingError::TooShort {
            needed_mm,
            available_mm,
        } => JobError::Chain(chain::ChainError::ProfileTooShort {
            needed_mm,
            available_mm,
        }),
    }
}

impl JobPlan {
    /// Plans a validated job: its segments and where their patches start.
    /// Cheap (lengths and binary searches): it prepares no segment.
    pub fn new(profile: &JobProfile, inputs: &JobInputs) -> Result<JobPlan, JobError> {
        let s = inputs.chain_settings();
        let window = s.contact_length_m() + s.slide_m;
        let x = &profile.prepared.x_m;
        let max_patches = inputs.effective_max_patches();
        let patches = inputs.patches.unwrap_or(DEFAULT_PATCHES);
        let mut warnings = Vec::new();
        let segments = match inputs.segment_m {
            None => {
                let plan = sampling::plan_patches(
                    profile.prepared.length_m(),
                    s.offset_m,
                    window,
                    s.periodic,
                    inputs.patches,
                )
                .map_err(sampling_error)?;
                vec![PlannedSegment {
                    index: 0,
                    samples: (0, x.len()),
                    range_m: (0.0, profile.prepared.length_m()),
                    patches: Ok(plan),
                }]
            }
            Some(seg) => {
                let line = profile.prepared.length_m();
                let plan = sampling::plan_segments(line, seg, window).map_err(sampling_error)?;
                if let Some(d) = plan.dropped_m {
                    warnings.push(format!(
                        "the last {:.3} m of the line are shorter than a patch's road ({:.3} m) and are not sampled",
                        d, window
                    ));
                }
                plan.segments
                    .iter()
                    .enumerate()
                    .map(|(i, &(a, b))| {
                        let first = x.partition_point(|&v| v < a);
                        // The last segment keeps the line's last sample.
                        let last = if i + 1 == plan.segments.len() && b >= line {
                            x.len()
                        } else {
                            x.partition_point(|&v| v < b)
                        };
                        let patches = if last < first + 2 {
                            Err(format!(
                                "the segment holds {} sample(s)",
                                last.saturating_sub(first)
                            ))
                        } else {
                            let len = x[last - 1] - x[first];
                            sampling::plan_patches(len, 0.0, window, false, inputs.patches)
                                .map_err(|e| e.to_string())
                        };
                        PlannedSegment {
                            index: i,
                            samples: (first, last),
                            range_m: (a, b),
                            patches,
                        }
                    })
                    .collect()
            }
        };
        Ok(JobPlan {
            survey: inputs.segment_m.is_some(),
            segments,
            patches,
            max_patches,
            ci_target_rel: inputs.ci_target_rel,
            velocities_m_s: inputs.velocities_m_s.clone(),
            warnings,
        })
    }

    /// Patches segment `segment` starts with (after lowering), 0 when it
    /// has none.
    pub fn first_patches(&self, segment: usize) -> usize {
        self.segments[segment]
            .patches
            .as_ref()
            .map_or(0, |p| p.starts_m.len())
    }

    /// Patches segment `segment` may use at most.
    pub fn most_patches(&self, segment: usize) -> usize {
        let first = self.first_patches(segment);
        if first == 0 {
            0
        } else if self.ci_target_rel.is_some() {
            self.max_patches.max(first)
        } else {
            first
        }
    }

    /// Where patch `patch` of segment `segment` starts on that segment's
    /// profile, m. Beyond the planned starts (the precision target's extra
    /// patches) the van der Corput sequence goes on over the same length.
    pub fn patch_start_m(&self, segment: usize, patch: usize, inputs: &JobInputs) -> f64 {
        let seg = &self.segments[segment];
        let plan = seg.patches.as_ref().expect("a segment with patches");
        if let Some(&x) = plan.starts_m.get(patch) {
            return x;
        }
        let offset = if self.survey {
            0.0
        } else {
            inputs.profile_offset_mm / 1e3
        };
        let x = offset + plan.usable_m * sampling::van_der_corput(patch as u64);
        if inputs.periodic {
            let period = seg.range_m.1 - seg.range_m.0;
            if period > 0.0 {
                return x.rem_euclid(period);
            }
        }
        x
    }

    /// Every unit, segment by segment, then patch, then velocity: the ones
    /// a job without a target runs, then the held ones the target may add.
    pub fn units(&self) -> Vec<WorkUnit> {
        let nv = self.velocities_m_s.len();
        let mut out = Vec::new();
        for seg in 0..self.segments.len() {
            for patch in 0..self.most_patches(seg) {
                for velocity in 0..nv {
                    out.push(WorkUnit {
                        index: out.len(),
                        segment: seg,
                        patch,
                        velocity,
                        held: patch >= self.first_patches(seg),
                    });
                }
            }
        }
        out
    }

    /// The profile segment `segment`'s patches run on: the job's prepared
    /// profile, or for a survey the segment's samples from 0 with its own
    /// detrend and its own dropout check (MODEL.md 7.1).
    pub fn segment_profile<'a>(
        &self,
        profile: &'a JobProfile,
        segment: usize,
    ) -> Result<Cow<'a, PreparedProfile>, JobError> {
        let seg = &self.segments[segment];
        if let Err(why) = &seg.patches {
            return Err(JobError::Invalid {
                field: "segment_m".into(),
                message: why.clone(),
            });
        }
        let p = &profile.prepared;
        if !self.survey {
            return Ok(Cow::Borrowed(p));
        }
        let (a, b) = seg.samples;
        let x0 = p.x_m[a];
        let x: Vec<f64> = p.x_m[a..b].iter().map(|v| v - x0).collect();
        let dropouts = profile.dropout_at[profile.dropout_at.partition_point(|&i| i < a)..]
            .iter()
            .take_while(|&&i| i < b)
            .count();
        let max = TextureSettings::default().max_dropout_fraction;
        if dropouts as f64 > max * (b - a) as f64 {
            return Err(JobError::Texture(TextureError::TooManyDropouts {
                count: dropouts,
                total: b - a,
                percent: 100.0 * dropouts as f64 / (b - a) as f64,
                limit_percent: 100.0 * max,
            }));
        }
        let h = detrend(&x, &p.h_m[a..b]);
        Ok(Cow::Owned(PreparedProfile {
            x_m: x,
            h_m: h,
            dropouts,
        }))
    }

    /// The precision target's verdict on one (segment, velocity) whose
    /// first `mu.len()` patches are finished (`None`: the patch failed):
    /// whether one more patch is needed. Without a target, or at the
    /// maximum, none is.
    pub fn needs_more(&self, segment: usize, mu: &[Option<f64>]) -> bool {
        let Some(target) = self.ci_target_rel else {
            return false;
        };
        if mu.len() < self.first_patches(segment) {
            return true;
        }
        if mu.len() >= self.most_patches(segment) {
            return false;
        }
        let ok: Vec<f64> = mu.iter().flatten().copied().collect();
        ok.len() < 2 || !PatchStats::of(&ok).reaches(target)
    }

    /// Patches the result counts for one (segment, velocity), given the mu
    /// of its patches in order as far as they were computed: the smallest
    /// count from which the target needs no more (so patches computed
    /// beyond it are discarded, whatever the worker count).
    pub fn patches_used(&self, segment: usize, mu: &[Option<f64>]) -> usize {
        let first = self.first_patches(segment).min(mu.len());
        (first..=mu.len())
            .find(|&k| !self.needs_more(segment, &mu[..k]))
            .unwrap_or(mu.len())
    }

    /// The work of one unit at `velocity` (ERE x arm x steps).
    pub fn unit_work(&self, material: &Material, inputs: &JobInputs, velocity: usize) -> f64 {
        chain::run::work(
            material,
            &inputs.chain_settings(),
            &[self.velocities_m_s[velocity]],
        )
    }
}

/// Runs one unit on `segment_profile` (from [`JobPlan::segment_profile`]),
/// borrowing idle `cores` for its arm updates. `on_step(stage, step,
/// total)` reports its progress.
#[allow(clippy::too_many_arguments)]
pub fn run_unit(
    plan: &JobPlan,
    segment_profile: &PreparedProfile,
    material: &Material,
    inputs: &JobInputs,
    unit: WorkUnit,
    control: &Control<'_>,
    on_step: &mut dyn FnMut(Stage, usize, usize),
    cores: &Cores,
) -> Result<UnitResult, JobError> {
    let mut s = inputs.chain_settings();
    s.offset_m = plan.patch_start_m(unit.segment, unit.patch, inputs);
    let full = unit.segment == 0 && unit.patch == 0;
    if !full {
        s.shape_points = 0;
    }
    let c = Conditions {
        velocity_m_s: plan.velocities_m_s[unit.velocity],
        temperature_k: inputs.temperature_c + KELVIN_OFFSET,
        pressure_pa: inputs.pressure_mpa * 1e6,
    };
    let r =
        chain::run::run_velocity_on(segment_profile, material, &s, &c, control, on_step, cores)?;
    let second: Vec<_> = r.friction.windows[r.friction.windows.len() / 2..].to_vec();
    let d: f64 = second.iter().map(|w| w.dissipation_j).sum();
    let load: f64 = second.iter().map(|w| w.load_work_j).sum();
    // Persson's figures are the assembly's (from the segment's spectrum).
    let mut velocity = velocity_document(&r, (0.0, 0.0));
    if !full {
        velocity.penetration.history.clear();
        velocity.penetration.shape = Default::default();
    }
    Ok(UnitResult {
        velocity,
        load_work_share: if d > 0.0 { load.abs() / d } else { 0.0 },
    })
}
