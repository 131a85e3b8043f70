//! From the units' results to the job's result document (MODEL.md 7.1):
//! patches counted per (segment, velocity) by the precision target, their
//! statistics, the segments' MPD and Persson's mu from each spectrum.

use super::document::{
    stats_of, PatchDocument, PerssonCurve, Provenance, ResultDocument, SampleDocument,
    SamplingDocument, SegmentDocument, SegmentVelocityDocument, VelocityDocument,
};
use super::units::{JobPlan, UnitResult};
use super::{
    material_sha256, strain_model, JobError, JobInputs, JobProfile, RESULT_SCHEMA_VERSION,
};
use crate::material::{Material, KELVIN_OFFSET};
use crate::persson::{self, PerssonSettings};
use crate::texture::{self, PreparedProfile, TextureSettings};

/// Above this share of the dissipation the load work says the rim is still
/// settling (MODEL.md 7.1).
const LOAD_WORK_SHARE_MAX: f64 = 0.05;

/// Persson's mu and contact ratio at `velocities` from `p`'s spectrum, with
/// the wavenumber band and the spectrum's warnings; the dense sweep when
/// `sweep` is given (points per decade).
struct PerssonRun {
    at_v: Vec<(f64, f64)>,
    curve: Option<PerssonCurve>,
    warnings: Vec<String>,
}

fn persson_run(
    p: &PreparedProfile,
    material: &Material,
    inputs: &JobInputs,
    sweep: bool,
) -> Result<PerssonRun, JobError> {
    let s = inputs.chain_settings();
    let sampling = p.mean_spacing_m();
    let q0 = 2.0 * std::f64::consts::PI / s.contact_length_m();
    let q1 = (std::f64::consts::PI / sampling).min(inputs.persson_q1_max_per_m);
    let (spectrum, warnings) = texture::isotropic_spectrum(p, &TextureSettings::default(), q1)?;
    let ps = PerssonSettings::new(
        inputs.temperature_c + KELVIN_OFFSET,
        inputs.pressure_mpa * 1e6,
        q0,
        q1,
    );
    let at_v = persson::persson_mu(&spectrum, material, &ps, &inputs.velocities_m_s)?
        .iter()
        .map(|p| (p.mu, p.contact_ratio))
        .collect();
    let curve = if sweep {
        let measured = spectrum.measured_q_per_m;
        let mut extrapolated = Vec::new();
        if q0 < measured.0 {
            extrapolated.push([q0, measured.0.min(q1)]);
        }
        if q1 > measured.1 {
            extrapolated.push([measured.1.max(q0), q1]);
        }
        let (v_lo, v_hi) = inputs
            .velocities_m_s
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        let sweep_v =
            persson::log_velocities(v_lo / 10.0, v_hi * 10.0, inputs.persson_points_per_decade)?;
        let sweep = persson::persson_mu(&spectrum, material, &ps, &sweep_v)?;
        Some(PerssonCurve {
            velocities_m_s: sweep.iter().map(|p| p.velocity_m_s).collect(),
            mu: sweep.iter().map(|p| p.mu).collect(),
            contact_ratio: sweep.iter().map(|p| p.contact_ratio).collect(),
            q0_per_m: q0,
            q1_per_m: q1,
            q_measured_per_m: [measured.0, measured.1],
            q_extrapolated_per_m: extrapolated,
        })
    } else {
        None
    };
    Ok(PerssonRun {
        at_v,
        curve,
        warnings,
    })
}

/// The sample of one (segment, velocity): its patch documents and
/// statistics, from the units' outcomes of its patches in order.
fn sample(
    plan: &JobPlan,
    inputs: &JobInputs,
    profile: &JobProfile,
    segment: usize,
    outcomes: &[Option<&Result<UnitResult, JobError>>],
) -> SampleDocument {
    let computed: Vec<&Result<UnitResult, JobError>> = outcomes.iter().map_while(|o| *o).collect();
    let mu: Vec<Option<f64>> = computed
        .iter()
        .map(|r| r.as_ref().ok().map(|u| u.velocity.friction.mu))
        .collect();
    let used = plan.patches_used(segment, &mu);
    let seg = &plan.segments[segment];
    // A survey segment's patch starts are from its first sample.
    let x0 = if plan.survey {
        profile.prepared.x_m[seg.samples.0]
    } else {
        0.0
    };
    let patches: Vec<PatchDocument> = computed[..used]
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let start_m = x0 + plan.patch_start_m(segment, k, inputs);
            let mut d = PatchDocument {
                segment,
                patch: k,
                start_mm: start_m * 1e3,
                chainage_m: inputs.start_chainage_m + profile.origin_m + start_m,
                ..Default::default()
            };
            match r {
                Ok(u) => {
                    let (p, f) = (&u.velocity.penetration, &u.velocity.friction);
                    d.mu = Some(f.mu);
                    d.mu_work = Some(f.mu_work);
                    d.depth_mm = Some(p.depth_mm);
                    d.mean_separation_mm = Some(p.mean_separation_mm);
                    d.contact_ratio = Some(p.contact_ratio);
                    d.temperature_rise_max_c = Some(f.temperature_rise_max_c);
                    d.temperature_rise_mean_c = Some(f.temperature_rise_mean_c);
                    d.load_work_share = Some(u.load_work_share);
                }
                Err(e) => d.error = Some(e.to_string()),
            }
            d
        })
        .collect();
    sample_of(patches, plan.ci_target_rel, inputs.mu_threshold)
}

/// Statistics, target and flags of a list of patches.
fn sample_of(
    patches: Vec<PatchDocument>,
    target: Option<f64>,
    threshold: Option<f64>,
) -> SampleDocument {
    let st = |f: fn(&PatchDocument) -> Option<f64>| stats_of(patches.iter().map(f));
    let mu = st(|p| p.mu);
    let flagged = threshold.and_then(|t| mu.as_ref().map(|m| m.mean < t));
    let flagged_certain =
        threshold.and_then(|t| mu.as_ref().map(|m| m.ci95.is_some_and(|[_, hi]| hi < t)));
    SampleDocument {
        mu_work: st(|p| p.mu_work),
        depth_mm: st(|p| p.depth_mm),
        mean_separation_mm: st(|p| p.mean_separation_mm),
        contact_ratio: st(|p| p.contact_ratio),
        temperature_rise_max_c: st(|p| p.temperature_rise_max_c),
        temperature_rise_mean_c: st(|p| p.temperature_rise_mean_c),
        target_reached: target.map(|t| mu.as_ref().is_some_and(|m| m.reaches(t))),
        failed_patches: patches.iter().filter(|p| p.error.is_some()).count(),
        flagged,
        flagged_certain,
        mu,
        patches,
    }
}

/// A segment's MPD from the line's 100 mm segment depths starting in
/// `[a, b)` (m from the crop start): their mean when at least half are
/// valid.
fn segment_mpd_mm(profile: &JobProfile, a: f64, b: f64) -> Option<f64> {
    let inside: Vec<Option<f64>> = profile
        .msd
        .iter()
        .filter(|(start, _)| *start >= a - 1e-9 && *start < b - 1e-9)
        .map(|&(_, m)| m)
        .collect();
    let valid: Vec<f64> = inside.iter().flatten().copied().collect();
    if valid.is_empty() || 2 * valid.len() < inside.len() {
        return None;
    }
    Some(valid.iter().sum::<f64>() / valid.len() as f64 * 1e3)
}

/// Builds the result document from every unit's outcome (`outcomes[i]` is
/// unit i's, `None` when it did not run: a held unit the target did not
/// need). Fails only when a velocity has no patch left at all (with its
/// first patch's error); otherwise failed patches and segments are
/// reported in place.
pub fn assemble(
    profile: &JobProfile,
    material: &Material,
    inputs: &JobInputs,
    plan: &JobPlan,
    outcomes: &[Option<Result<UnitResult, JobError>>],
) -> Result<ResultDocument, JobError> {
    let units = plan.units();
    let nv = plan.velocities_m_s.len();
    let mut warnings = super::base_warnings(profile, material, inputs);
    warnings.extend(plan.warnings.iter().cloned());
    let whole = persson_run(&profile.prepared, material, inputs, true)?;
    warnings.extend(whole.warnings.iter().cloned());
    // outcome of (segment, patch, velocity), patches in order.
    type Outcome<'o> = Option<&'o Result<UnitResult, JobError>>;
    let mut grid: Vec<Vec<Vec<Outcome>>> = plan
        .segments
        .iter()
        .map(|s| vec![vec![None; plan.most_patches(s.index)]; nv])
        .collect();
    for u in &units {
        grid[u.segment][u.velocity][u.patch] = outcomes.get(u.index).and_then(|o| o.as_ref());
    }
    let samples: Vec<Vec<SampleDocument>> = plan
        .segments
        .iter()
        .map(|s| {
            (0..nv)
                .map(|v| sample(plan, inputs, profile, s.index, &grid[s.index][v]))
                .collect()
        })
        .collect();

    let mut segments = Vec::new();
    if plan.survey {
        let origin = inputs.start_chainage_m + profile.origin_m;
        for (s, seg_samples) in plan.segments.iter().zip(&samples) {
            let mut error = s.patches.as_ref().err().cloned();
            let mut persson_mu = vec![None; nv];
            if error.is_none() {
                match plan.segment_profile(profile, s.index) {
                    Ok(p) => match persson_run(&p, material, inputs, false) {
                        Ok(r) => persson_mu = r.at_v.iter().map(|&(m, _)| Some(m)).collect(),
                        Err(e) => warnings.push(format!("segment {}: no Persson mu: {e}", s.index)),
                    },
                    Err(e) => error = Some(e.to_string()),
                }
            }
            if error.is_none() && seg_samples.iter().all(|x| x.mu.is_none()) {
                error = seg_samples
                    .iter()
                    .flat_map(|x| &x.patches)
                    .find_map(|p| p.error.clone())
                    .map(|e| format!("every patch failed; the first: {e}"));
            }
            let plan_k = s.patches.as_ref().ok();
            segments.push(SegmentDocument {
                index: s.index,
                start_chainage_m: origin + s.range_m.0,
                end_chainage_m: origin + s.range_m.1,
                mpd_mm: segment_mpd_mm(profile, s.range_m.0, s.range_m.1),
                patches: plan_k.map_or(0, |p| p.starts_m.len()),
                overlapping_pairs: plan_k.map_or(0, |p| p.overlapping_pairs),
                results: (0..nv)
                    .map(|v| SegmentVelocityDocument {
                        velocity_m_s: plan.velocities_m_s[v],
                        sampling: seg_samples[v].clone(),
                        persson_mu: persson_mu[v],
                    })
                    .collect(),
                error,
            });
        }
        let failed: Vec<String> = segments
            .iter()
            .filter_map(|s| s.error.as_ref().map(|e| format!("{}: {e}", s.index)))
            .collect();
        if !failed.is_empty() {
            warnings.push(format!(
                "{} of {} segments have no figures ({})",
                failed.len(),
                segments.len(),
                failed.join("; ")
            ));
        }
    }

    let mut results = Vec::with_capacity(nv);
    for v in 0..nv {
        // Every counted patch of every segment at this velocity.
        let patches: Vec<PatchDocument> = samples
            .iter()
            .flat_map(|s| s[v].patches.iter().cloned())
            .collect();
        let pooled = if plan.survey {
            sample_of(patches, plan.ci_target_rel, inputs.mu_threshold)
        } else {
            samples[0][v].clone()
        };
        // The figures of patch 0 of segment 0, or of the first patch that
        // did not fail.
        let base = (0..plan.segments.len())
            .flat_map(|s| grid[s][v].iter().map(move |o| (s, o)))
            .find_map(|(_, o)| o.and_then(|r| r.as_ref().ok()));
        let Some(base) = base else {
            let first = (0..plan.segments.len())
                .flat_map(|s| grid[s][v].iter())
                .find_map(|o| o.and_then(|r| r.as_ref().err()));
            return Err(first.cloned().unwrap_or(JobError::Invalid {
                field: "segment_m".into(),
                message: "no segment of the line can be sampled".into(),
            }));
        };
        let Some(mu) = &pooled.mu else {
            return Err(JobError::Invalid {
                field: "velocities_m_s".into(),
                message: format!("no patch at {} m/s has figures", plan.velocities_m_s[v]),
            });
        };
        let mut doc: VelocityDocument = base.velocity.clone();
        let mean =
            |s: &Option<crate::sampling::PatchStats>, or: f64| s.as_ref().map_or(or, |s| s.mean);
        doc.friction.mu = mu.mean;
        doc.friction.mu_work = mean(&pooled.mu_work, doc.friction.mu_work);
        doc.penetration.depth_mm = mean(&pooled.depth_mm, doc.penetration.depth_mm);
        doc.penetration.mean_separation_mm = mean(
            &pooled.mean_separation_mm,
            doc.penetration.mean_separation_mm,
        );
        doc.penetration.contact_ratio = mean(&pooled.contact_ratio, doc.penetration.contact_ratio);
        doc.friction.temperature_rise_max_c = mean(
            &pooled.temperature_rise_max_c,
            doc.friction.temperature_rise_max_c,
        );
        doc.friction.temperature_rise_mean_c = mean(
            &pooled.temperature_rise_mean_c,
            doc.friction.temperature_rise_mean_c,
        );
        doc.persson_mu = whole.at_v[v].0;
        doc.persson_contact_ratio = whole.at_v[v].1;
        let velocity = plan.velocities_m_s[v];
        let residual_over = (0..plan.segments.len())
            .flat_map(|s| grid[s][v].iter())
            .filter_map(|o| o.and_then(|r| r.as_ref().ok()))
            .filter(|u| u.velocity.friction.energy_residual_max_rel > 0.03)
            .count();
        if residual_over > 0 {
            warnings.push(format!(
                "at {velocity} m/s a window's energy balance is off by more than 3 % of its turnover in {residual_over} patch(es); more substeps reduce it"
            ));
        }
        let settling: Vec<String> = pooled
            .patches
            .iter()
            .filter(|p| p.load_work_share.is_some_and(|s| s > LOAD_WORK_SHARE_MAX))
            .map(|p| format!("{}/{}", p.segment, p.patch))
            .collect();
        if !settling.is_empty() {
            warnings.push(format!(
                "at {velocity} m/s the load work is above {:.0} % of the dissipation in {} patch(es) (segment/patch {}): the rim is still settling and the slide is short for them",
                100.0 * LOAD_WORK_SHARE_MAX,
                settling.len(),
                settling.join(", ")
            ));
        }
        if pooled.failed_patches > 0 {
            let first = pooled.patches.iter().find_map(|p| p.error.clone());
            warnings.push(format!(
                "at {velocity} m/s {} patch(es) failed and are not in the statistics; the first: {}",
                pooled.failed_patches,
                first.unwrap_or_default()
            ));
        }
        doc.sampling = pooled;
        results.push(doc);
    }

    let overlapping: usize = plan
        .segments
        .iter()
        .filter_map(|s| s.patches.as_ref().ok())
        .map(|p| p.overlapping_pairs)
        .sum();
    if overlapping > 0 {
        warnings.push(format!(
            "{overlapping} pair(s) of patches overlap: they are not independent draws of the pavement, and the interval is too narrow"
        ));
    }
    let first_plan = plan.segments.iter().find_map(|s| s.patches.as_ref().ok());
    let lowered_from = first_plan.and_then(|p| p.lowered_from);
    let patches = first_plan.map_or(0, |p| p.starts_m.len());
    if let Some(from) = lowered_from {
        warnings.push(format!(
            "the default {from} patches would overlap on this profile; the job samples {patches} (set patches to choose)"
        ));
    }
    let target_reached = plan.ci_target_rel.map(|_| {
        samples
            .iter()
            .flatten()
            .filter(|s| s.mu.is_some())
            .all(|s| s.target_reached == Some(true))
    });
    if target_reached == Some(false) {
        warnings.push(format!(
            "the precision target ({} of |mean mu|) was not reached everywhere within {} patches",
            plan.ci_target_rel.unwrap_or_default(),
            plan.max_patches
        ));
    }
    let units_used: usize = samples.iter().flatten().map(|s| s.patches.len()).sum();
    let units_failed = outcomes.iter().flatten().filter(|o| o.is_err()).count();
    let s = inputs.chain_settings();
    Ok(ResultDocument {
        schema_version: RESULT_SCHEMA_VERSION,
        results,
        sampling: SamplingDocument {
            patches,
            lowered_from,
            max_patches: plan.max_patches,
            ci_target_rel: plan.ci_target_rel,
            target_reached,
            usable_mm: first_plan.map_or(0.0, |p| p.usable_m * 1e3),
            overlapping_pairs: overlapping,
            units: units.len(),
            units_used,
            units_failed,
        },
        segments,
        persson: whole.curve.expect("the whole profile's sweep"),
        warnings,
        settings: inputs.clone(),
        provenance: Provenance {
            wetgrip_version: crate::VERSION.to_string(),
            profile: profile.name.clone(),
            profile_sha256: profile.sha256.clone(),
            crop_start_mm: profile.crop_start_m.map(|v| v * 1e3),
            crop_end_mm: profile.crop_end_m.map(|v| v * 1e3),
            profile_length_mm: profile.prepared.length_m() * 1e3,
            profile_spacing_mm: profile.prepared.mean_spacing_m() * 1e3,
            material: material.name().to_string(),
            material_sha256: material_sha256(material),
            strain_model: strain_model(&s, material),
        },
    })
}
