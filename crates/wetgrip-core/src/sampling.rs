//! A pavement, not a patch (MODEL.md 7.1): where a job's patches start on
//! a profile (or on each segment of a survey line), whether they overlap,
//! and the statistics of their values with Student's t interval. Pure
//! functions of lengths and numbers; the runs themselves are the chain's.
//!
//! Every rule of 7.1 that is a function of lengths and values is here,
//! with its tests; the job's units of work (`job::units`) apply them.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// The sampling layer's one error type.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SamplingError {
    /// A setting out of its range; `field` names it as the API spells it.
    #[error("{field}: {message}")]
    Invalid {
        /// The setting.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The profile is shorter than offset + N dx + S (MODEL.md 5's length error).
    #[error("the profile is {available_mm:.3} mm long; a patch needs {needed_mm:.3} mm (offset + contact length + sliding distance), or set periodic")]
    TooShort {
        /// Length needed, mm.
        needed_mm: f64,
        /// Length available, mm.
        available_mm: f64,
    },
}

/// Patches a job samples when it does not say (MODEL.md 7.1).
pub const DEFAULT_PATCHES: usize = 8;

/// The base-2 van der Corput sequence: 0, 1/2, 1/4, 3/4, 1/8, 5/8, 3/8,
/// 7/8, ... (the bits of `k` mirrored behind the binary point).
pub fn van_der_corput(k: u64) -> f64 {
    // reverse_bits puts bit 0 of k at 2^-1; the division by 2^64 is exact.
    k.reverse_bits() as f64 / 18_446_744_073_709_551_616.0
}

/// Where a job's patches start, and what the plan had to give up.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchPlan {
    /// Patch k's start on the profile, m (its road is `[start, start + window)`).
    pub starts_m: Vec<f64>,
    /// The usable length U over which starts spread, m.
    pub usable_m: f64,
    /// Pairs of patches whose roads overlap (0 when none do).
    pub overlapping_pairs: usize,
    /// The default patch count this plan lowered to avoid overlap, if it did.
    pub lowered_from: Option<usize>,
}

/// Plans `requested` patches (or the default, lowered to the largest count
/// without overlap) of `window_m` = N dx + S each on a profile of
/// `profile_m` whose contact window starts at `offset_m` (all m). Patch k
/// starts at offset + U phi(k), U = profile - offset - window (periodic:
/// U = profile, the period, starts wrapped modulo it).
pub fn plan_patches(
    profile_m: f64,
    offset_m: f64,
    window_m: f64,
    periodic: bool,
    requested: Option<usize>,
) -> Result<PatchPlan, SamplingError> {
    for (field, v) in [
        ("profile", profile_m),
        ("profile_offset_mm", offset_m),
        ("window", window_m),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(SamplingError::Invalid {
                field: field.into(),
                message: format!("must be a length >= 0, got {} mm", v * 1e3),
            });
        }
    }
    if let Some(k) = requested {
        if !(1..=MAX_PATCHES).contains(&k) {
            return Err(SamplingError::Invalid {
                field: "patches".into(),
                message: format!("must be 1 to {MAX_PATCHES}, got {k}"),
            });
        }
    }
    let usable_m = if periodic {
        profile_m
    } else {
        let u = profile_m - offset_m - window_m;
        if u < -1e-12 * profile_m.max(1e-3) {
            return Err(SamplingError::TooShort {
                needed_mm: (offset_m + window_m) * 1e3,
                available_mm: profile_m * 1e3,
            });
        }
        u.max(0.0)
    };
    let starts = |k: usize| -> Vec<f64> {
        (0..k as u64)
            .map(|i| {
                let x = offset_m + usable_m * van_der_corput(i);
                if periodic && profile_m > 0.0 {
                    x.rem_euclid(profile_m)
                } else {
                    x
                }
            })
            .collect()
    };
    let (k, lowered_from) = match requested {
        Some(k) => (k, None),
        None => {
            let k = (1..=DEFAULT_PATCHES)
                .rev()
                .find(|&k| !overlaps(usable_m, k, window_m))
                .unwrap_or(1);
            (k, (k < DEFAULT_PATCHES).then_some(DEFAULT_PATCHES))
        }
    };
    let starts_m = starts(k);
    let overlapping_pairs = if overlaps(usable_m, k, window_m) {
        count_overlaps(&starts_m, window_m, periodic.then_some(profile_m))
    } else {
        0
    };
    Ok(PatchPlan {
        starts_m,
        usable_m,
        overlapping_pairs,
        lowered_from,
    })
}

/// Most patches a job may ask for.
pub const MAX_PATCHES: usize = 1024;

/// MODEL.md 7.1's rule: K >= 2 patches overlap when U / 2^ceil(log2 K) <
/// window (the closest two of the first K van der Corput points are
/// 1 / 2^ceil(log2 K) apart).
pub fn overlaps(usable_m: f64, k: usize, window_m: f64) -> bool {
    if k < 2 {
        return false;
    }
    let levels = k.next_power_of_two() as f64;
    usable_m / levels < window_m
}

/// Pairs of starts closer than `window_m` (on a circle of `period_m` when
/// periodic).
fn count_overlaps(starts: &[f64], window_m: f64, period_m: Option<f64>) -> usize {
    let mut n = 0;
    for (i, a) in starts.iter().enumerate() {
        for b in &starts[i + 1..] {
            let mut d = (a - b).abs();
            if let Some(p) = period_m {
                d = d.min(p - d);
            }
            if d < window_m {
                n += 1;
            }
        }
    }
    n
}

/// The statistics of one quantity over a job's patches (MODEL.md 7.1):
/// spread, standard error and the 95 % interval of the mean, all `None`
/// for a single patch.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PatchStats {
    /// Patches.
    pub n: usize,
    /// The mean.
    pub mean: f64,
    /// The sample standard deviation (n - 1).
    pub std: Option<f64>,
    /// The standard error of the mean, std / sqrt(n).
    pub std_error: Option<f64>,
    /// The 95 % confidence interval of the mean, mean +- t(0.975, n - 1) x
    /// std_error (Student's t).
    pub ci95: Option<[f64; 2]>,
}

impl PatchStats {
    /// The statistics of `values` (at least one).
    pub fn of(values: &[f64]) -> PatchStats {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        if n < 2 {
            return PatchStats {
                n,
                mean,
                std: None,
                std_error: None,
                ci95: None,
            };
        }
        let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
        let std = var.sqrt();
        let se = std / (n as f64).sqrt();
        let half = t975(n - 1) * se;
        PatchStats {
            n,
            mean,
            std: Some(std),
            std_error: Some(se),
            ci95: Some([mean - half, mean + half]),
        }
    }

    /// Half the interval's width (`None` for one patch).
    pub fn half_width(&self) -> Option<f64> {
        self.ci95.map(|[lo, hi]| 0.5 * (hi - lo))
    }

    /// Whether the interval's half-width is at most `target_rel` x |mean|.
    pub fn reaches(&self, target_rel: f64) -> bool {
        self.half_width()
            .is_some_and(|h| h <= target_rel * self.mean.abs())
    }
}

/// Student's t quantile t(0.975, df), df >= 1.
pub fn t975(df: usize) -> f64 {
    StudentsT::new(0.0, 1.0, df as f64)
        .map(|t| t.inverse_cdf(0.975))
        .unwrap_or(f64::NAN)
}

/// MODEL.md 7.1's precision target: given the values of patches 0, 1, 2,
/// ... in order (computed up to the maximum), the smallest K >= `k_min`
/// whose interval's half-width is at most `target_rel` x |mean|, and
/// whether it was reached (else every value counts). Values beyond K are
/// discarded, so the answer does not depend on how many were computed at
/// once.
pub fn patches_for_target(values: &[f64], k_min: usize, target_rel: f64) -> (usize, bool) {
    let start = k_min.max(2);
    for k in start..=values.len() {
        if PatchStats::of(&values[..k]).reaches(target_rel) {
            return (k, true);
        }
    }
    (values.len(), false)
}

/// A survey line's segments: each `(start, end)` from the crop start, m,
/// and the length of a last piece dropped as shorter than a patch, m.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentPlan {
    /// `[i s, (i + 1) s)`, the last one possibly shorter than `s`.
    pub segments: Vec<(f64, f64)>,
    /// A last piece shorter than a patch's road, dropped (warn).
    pub dropped_m: Option<f64>,
}

/// A survey line's segments (MODEL.md 7.1): `[i s, (i + 1) s)` from the
/// crop start over a line of `line_m`, each at least `window_m` long; a
/// last piece shorter than the window is dropped. `segment_m` must be a
/// multiple of 0.1 m and at least the window.
pub fn plan_segments(
    line_m: f64,
    segment_m: f64,
    window_m: f64,
) -> Result<SegmentPlan, SamplingError> {
    let tenths = segment_m * 10.0;
    if !(segment_m.is_finite() && segment_m > 0.0 && (tenths - tenths.round()).abs() < 1e-9) {
        return Err(SamplingError::Invalid {
            field: "segment_m".into(),
            message: format!("must be a positive multiple of 0.1 m, got {segment_m} m"),
        });
    }
    if segment_m < window_m {
        return Err(SamplingError::Invalid {
            field: "segment_m".into(),
            message: format!(
                "must be at least a patch's road, {} m (contact length + sliding distance), got {segment_m} m",
                window_m
            ),
        });
    }
    let whole = (line_m / segment_m + 1e-9).floor() as usize;
    let mut segments: Vec<(f64, f64)> = (0..whole)
        .map(|i| (i as f64 * segment_m, (i + 1) as f64 * segment_m))
        .collect();
    let rest = line_m - whole as f64 * segment_m;
    let mut dropped = None;
    if rest > 1e-9 {
        if rest >= window_m {
            segments.push((whole as f64 * segment_m, line_m));
        } else {
            dropped = Some(rest);
        }
    }
    Ok(SegmentPlan {
        segments,
        dropped_m: dropped,
    })
}

#[cfg(test)]
mod tests;
