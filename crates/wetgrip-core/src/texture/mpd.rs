//! Mean Profile Depth and Estimated Texture Depth (ISO 13473-1, as captif-slp
//! computes it; MODEL.md 1.1).

use super::profile::{fill_gaps, fill_gaps_in_place, fit_line, Profile};
use super::TextureError;

/// Settings of the MPD procedure. Lengths in m.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MpdSettings {
    /// Spike threshold factor: |h_k - h_(k-1)| >= alpha * resampled spacing marks a spike.
    pub spike_alpha: f64,
    /// Resampling interval, m (ISO: 0.5 mm).
    pub resample_m: f64,
    /// Segment length, m (ISO: 100 mm).
    pub segment_m: f64,
    /// Low-pass cutoff wavelength, m (ISO: 2.4 mm).
    pub lowpass_wavelength_m: f64,
    /// High-pass cutoff wavelength, m, for continuous measurements (ISO: 174.2 mm); off when `None`.
    pub highpass_wavelength_m: Option<f64>,
}

impl Default for MpdSettings {
    fn default() -> Self {
        MpdSettings {
            spike_alpha: 3.0,
            resample_m: 0.5e-3,
            segment_m: 0.1,
            lowpass_wavelength_m: 2.4e-3,
            highpass_wavelength_m: None,
        }
    }
}

/// One 100 mm segment of the MPD procedure.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Segment {
    /// Segment start, m from the crop start.
    pub start_m: f64,
    /// Mean segment depth, m.
    pub msd_m: f64,
    /// Dropout fraction of its raw samples.
    pub dropout_fraction: f64,
    /// Spike fraction of its resampled samples.
    pub spike_fraction: f64,
    /// Whether the segment counts toward MPD.
    pub valid: bool,
}

/// The MPD result of a profile.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MpdResult {
    /// Mean profile depth over valid segments, m (`None` when no segment is valid).
    pub mpd_m: Option<f64>,
    /// Estimated texture depth 0.2 mm + 0.8 MPD, m.
    pub etd_m: Option<f64>,
    /// Sample standard deviation (n-1) of the valid segments' depths, m.
    pub msd_std_m: Option<f64>,
    /// The segments that had enough samples to be evaluated.
    pub segments: Vec<Segment>,
    /// Count of valid segments.
    pub valid_segments: usize,
    /// True when at least half of the segments are valid.
    pub valid: bool,
    /// Why the result is invalid (empty when valid).
    pub reasons: Vec<String>,
    /// Spikes found on the resampled trace.
    pub spikes: usize,
}

/// Second-order Butterworth low-pass (bilinear transform, prewarped) as one
/// biquad: `(b, a)` with `a[0] = 1`. `wn` is the cutoff as a fraction of Nyquist.
fn butter2(wn: f64, highpass: bool) -> ([f64; 3], [f64; 3]) {
    let k = (std::f64::consts::PI * wn / 2.0).tan();
    let s2 = std::f64::consts::SQRT_2;
    let norm = 1.0 / (1.0 + s2 * k + k * k);
    let a = [
        1.0,
        2.0 * (k * k - 1.0) * norm,
        (1.0 - s2 * k + k * k) * norm,
    ];
    let b = if highpass {
        [norm, -2.0 * norm, norm]
    } else {
        let b0 = k * k * norm;
        [b0, 2.0 * b0, b0]
    };
    (b, a)
}

/// Direct form II transposed, as scipy's sosfilt, from initial state `z`.
fn biquad(b: &[f64; 3], a: &[f64; 3], x: &[f64], mut z: [f64; 2]) -> Vec<f64> {
    x.iter()
        .map(|&xi| {
            let y = b[0] * xi + z[0];
            z[0] = b[1] * xi - a[1] * y + z[1];
            z[1] = b[2] * xi - a[2] * y;
            y
        })
        .collect()
}

/// Zero-phase forward-backward filtering with odd padding of 3 x 3 samples and
/// steady-state initial conditions (scipy's `sosfiltfilt` for one section).
fn filtfilt(b: &[f64; 3], a: &[f64; 3], x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let pad = 9.min(n.saturating_sub(1));
    let mut ext = Vec::with_capacity(n + 2 * pad);
    for i in (1..=pad).rev() {
        ext.push(2.0 * x[0] - x[i]);
    }
    ext.extend_from_slice(x);
    for i in 1..=pad {
        ext.push(2.0 * x[n - 1] - x[n - 1 - i]);
    }
    // Steady state of the filter under a unit step.
    let gain = (b[0] + b[1] + b[2]) / (a[0] + a[1] + a[2]);
    let z1 = b[2] - a[2] * gain;
    let z0 = b[1] - a[1] * gain + z1;
    let zi = [z0, z1];
    let x0 = ext[0];
    let mut y = biquad(b, a, &ext, [zi[0] * x0, zi[1] * x0]);
    y.reverse();
    let y0 = y[0];
    let mut y = biquad(b, a, &y, [zi[0] * y0, zi[1] * y0]);
    y.reverse();
    y[pad..pad + n].to_vec()
}

/// Bin index of a distance for right-closed bins of width `w` whose first bin
/// also holds 0: (k-1) w < x <= k w gives k (k >= 1).
fn right_closed_bin(x: f64, w: f64) -> usize {
    // Rounding guards distances that are exact multiples in decimal but not in binary.
    let r = x / w;
    let k = (r - 1e-9).ceil();
    if k < 1.0 {
        1
    } else {
        k as usize
    }
}

/// Mean Profile Depth of a cropped profile (distances from the crop start).
pub fn mean_profile_depth(p: &Profile, s: &MpdSettings) -> Result<MpdResult, TextureError> {
    if !(s.spike_alpha.is_finite() && s.spike_alpha > 0.0) {
        return Err(TextureError::invalid(
            "spike_alpha",
            format!("must be > 0, got {}", s.spike_alpha),
        ));
    }
    let raw_drop = p.dropouts();
    if raw_drop.iter().all(|&d| d) {
        return Err(TextureError::TooFewSamples { got: 0, need: 2 });
    }
    let h = fill_gaps(&p.x_m, &p.h_m);

    // 2. Bin means at the resampling interval.
    let w = s.resample_m;
    let mut rx: Vec<f64> = Vec::new();
    let mut rh: Vec<f64> = Vec::new();
    let mut current = usize::MAX;
    let mut sum = 0.0;
    let mut count = 0usize;
    for (x, hv) in p.x_m.iter().zip(&h) {
        let k = right_closed_bin(*x, w);
        if k != current {
            if count > 0 {
                rx.push(current as f64 * w);
                rh.push(sum / count as f64);
            }
            current = k;
            sum = 0.0;
            count = 0;
        }
        sum += hv;
        count += 1;
    }
    if count > 0 {
        rx.push(current as f64 * w);
        rh.push(sum / count as f64);
    }
    if rx.len() < 16 {
        return Err(TextureError::TooFewSamples {
            got: rx.len(),
            need: 16,
        });
    }

    // 3. Spikes on the unfiltered resampled trace, then re-interpolated.
    let spacing = (rx[rx.len() - 1] - rx[0]) / (rx.len() - 1) as f64;
    let threshold = s.spike_alpha * spacing;
    let mut spike = vec![false; rx.len()];
    for k in 1..rx.len() {
        if (rh[k] - rh[k - 1]).abs() >= threshold * (1.0 - 1e-12) {
            spike[k] = true;
            spike[k - 1] = true;
        }
    }
    let spikes = spike.iter().filter(|&&b| b).count();
    if spikes > 0 {
        for (v, &sp) in rh.iter_mut().zip(&spike) {
            if sp {
                *v = f64::NAN;
            }
        }
        if spikes == rh.len() {
            return Ok(summarise(Vec::new(), 0, 0, spikes));
        }
        fill_gaps_in_place(&rx, &mut rh);
    }

    // 4. Filters (the ISO coefficients are defined for the resampling interval).
    let nyquist_per_m = 0.5 / w;
    if let Some(hp) = s.highpass_wavelength_m {
        let (b, a) = butter2((1.0 / hp) / nyquist_per_m, true);
        rh = filtfilt(&b, &a, &rh);
    }
    let wn = (1.0 / s.lowpass_wavelength_m) / nyquist_per_m;
    if !(wn > 0.0 && wn < 1.0) {
        return Err(TextureError::invalid(
            "lowpass_wavelength",
            format!(
                "must be longer than twice the resampling interval ({} mm)",
                2e3 * w
            ),
        ));
    }
    let (b, a) = butter2(wn, false);
    let rh = filtfilt(&b, &a, &rh);

    // 5.-6. Segments, every one from the crop start to the last distance
    // listed. More segments than samples means a stray distance (1e12 mm in a
    // 500 mm profile): there is no MPD to give, and sizing the segment
    // tables by it would exhaust memory.
    let last = p.x_m[p.len() - 1];
    let spanned = (last / s.segment_m).ceil();
    if spanned.is_nan() || spanned > p.len() as f64 {
        return Err(TextureError::invalid(
            "distance",
            format!(
                "the distances reach {:.6e} mm, {spanned:.3e} segments of {} mm, with only {} samples: at most one segment per sample",
                last * 1e3,
                s.segment_m * 1e3,
                p.len()
            ),
        ));
    }
    let seg_of = |x: f64| right_closed_bin(x, s.segment_m) - 1;
    let nseg = seg_of(last) + 1;
    let mut raw_count = vec![0usize; nseg];
    let mut raw_drops = vec![0usize; nseg];
    for (x, d) in p.x_m.iter().zip(&raw_drop) {
        let k = seg_of(*x);
        raw_count[k] += 1;
        raw_drops[k] += *d as usize;
    }
    let mut seg_idx: Vec<Vec<usize>> = vec![Vec::new(); nseg];
    for (i, x) in rx.iter().enumerate() {
        let k = seg_of(*x);
        if k < nseg {
            seg_idx[k].push(i);
        }
    }
    let full = (s.segment_m / w).round();
    let mut segments = Vec::new();
    let (mut n_drop_bad, mut n_spike_bad) = (0usize, 0usize);
    for (k, idx) in seg_idx.iter().enumerate() {
        if (idx.len() as f64) < 0.9 * full {
            continue;
        }
        let xs: Vec<f64> = idx.iter().map(|&i| rx[i]).collect();
        let ys: Vec<f64> = idx.iter().map(|&i| rh[i]).collect();
        let (a0, b0) = fit_line(&xs, &ys);
        let ys: Vec<f64> = xs.iter().zip(&ys).map(|(x, y)| y - a0 - b0 * x).collect();
        let mid = ys.len() / 2;
        let peak1 = ys[..mid].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let peak2 = ys[mid..].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mean = ys.iter().sum::<f64>() / ys.len() as f64;
        let dropout_fraction = if raw_count[k] > 0 {
            raw_drops[k] as f64 / raw_count[k] as f64
        } else {
            1.0
        };
        let spike_fraction = idx.iter().filter(|&&i| spike[i]).count() as f64 / idx.len() as f64;
        let drop_ok = dropout_fraction <= 0.10;
        let spike_ok = spike_fraction <= 0.05;
        n_drop_bad += !drop_ok as usize;
        n_spike_bad += !spike_ok as usize;
        segments.push(Segment {
            start_m: k as f64 * s.segment_m,
            msd_m: (peak1 + peak2) / 2.0 - mean,
            dropout_fraction,
            spike_fraction,
            valid: drop_ok && spike_ok,
        });
    }
    Ok(summarise(segments, n_drop_bad, n_spike_bad, spikes))
}

fn summarise(
    segments: Vec<Segment>,
    n_drop_bad: usize,
    n_spike_bad: usize,
    spikes: usize,
) -> MpdResult {
    let depths: Vec<f64> = segments
        .iter()
        .filter(|s| s.valid)
        .map(|s| s.msd_m)
        .collect();
    let n = depths.len();
    let mpd = (n > 0).then(|| depths.iter().sum::<f64>() / n as f64);
    let std = (n > 1).then(|| {
        let m = mpd.unwrap_or(0.0);
        (depths.iter().map(|d| (d - m) * (d - m)).sum::<f64>() / (n - 1) as f64).sqrt()
    });
    let total = segments.len();
    let valid = total > 0 && 2 * n >= total;
    let mut reasons = Vec::new();
    if total == 0 {
        reasons.push(
            "no 100 mm segment has 90 % of its samples: the profile is too short".to_string(),
        );
    } else if !valid {
        reasons.push(format!(
            "only {n} of {total} segments are valid; at least half must be"
        ));
    }
    if !valid && n_spike_bad > 0 {
        reasons.push(format!(
            "{n_spike_bad} segment(s) have more than 5 % spikes ({spikes} spike samples in all)"
        ));
    }
    if !valid && n_drop_bad > 0 {
        reasons.push(format!(
            "{n_drop_bad} segment(s) have more than 10 % dropouts"
        ));
    }
    MpdResult {
        mpd_m: mpd,
        etd_m: mpd.map(|m| 0.2e-3 + 0.8 * m),
        msd_std_m: std,
        segments,
        valid_segments: n,
        valid,
        reasons,
        spikes,
    }
}

#[cfg(test)]
mod tests;
