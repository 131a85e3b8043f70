//! The raw line profile and its preparation (MODEL.md 1): crop, dropouts,
//! detrend, resampling.

use super::TextureError;

/// Length unit of heights and distances in an uploaded profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Unit {
    /// Metres.
    M,
    /// Millimetres.
    Mm,
    /// Micrometres.
    Um,
    /// Inches (ERD files from road-profile software).
    In,
    /// Feet (ERD distance units).
    Ft,
}

impl Unit {
    /// Metres per one of this unit.
    pub fn to_m(self) -> f64 {
        match self {
            Unit::M => 1.0,
            Unit::Mm => 1e-3,
            Unit::Um => 1e-6,
            Unit::In => 0.0254,
            Unit::Ft => 0.3048,
        }
    }

    /// Parses `m`, `mm`, `um` (also `µm`, `micron`), `in`, `ft`, case-insensitive.
    pub fn parse(s: &str) -> Option<Unit> {
        match s.trim().to_ascii_lowercase().as_str() {
            "m" | "meter" | "metre" | "meters" | "metres" => Some(Unit::M),
            "mm" | "millimeter" | "millimetre" => Some(Unit::Mm),
            "um" | "µm" | "μm" | "micron" | "microns" | "micrometer" | "micrometre" => {
                Some(Unit::Um)
            }
            "in" | "inch" | "inches" => Some(Unit::In),
            "ft" | "feet" | "foot" => Some(Unit::Ft),
            _ => None,
        }
    }

    /// The allowed spellings, for error messages.
    pub const ALLOWED: &'static str = "m, mm, um, in, ft";
}

/// The most samples any profile may have.
pub const MAX_SAMPLES: usize = 50_000_000;

/// A measured line profile as read: distances strictly increasing, heights in
/// metres with `NaN` marking dropouts.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// Distances along the road, m, strictly increasing.
    pub x_m: Vec<f64>,
    /// Heights, m; `NaN` is a dropout.
    pub h_m: Vec<f64>,
}

/// Samples as read, each tagged with its line for error messages on
/// sorting. Columns rather than (x, h, line) records: a reader reserves
/// them once from the file's line count and the profile takes the x and h
/// columns as they are, so a two-million-point line is not copied.
pub(crate) struct SampleColumns {
    pub x_m: Vec<f64>,
    pub h_m: Vec<f64>,
    pub line: Vec<u32>,
}

impl SampleColumns {
    /// Room for `capacity` samples (capped at [`MAX_SAMPLES`] + 1, so a
    /// hostile line count cannot reserve more than a refused upload).
    pub fn with_capacity(capacity: usize) -> SampleColumns {
        let c = capacity.min(MAX_SAMPLES + 1);
        SampleColumns {
            x_m: Vec::with_capacity(c),
            h_m: Vec::with_capacity(c),
            line: Vec::with_capacity(c),
        }
    }

    pub fn push(&mut self, x_m: f64, h_m: f64, line: usize) {
        self.x_m.push(x_m);
        self.h_m.push(h_m);
        self.line.push(u32::try_from(line).unwrap_or(u32::MAX));
    }

    pub fn len(&self) -> usize {
        self.x_m.len()
    }
}

impl Profile {
    /// Builds a profile from heights at uniform spacing `spacing_m` starting at 0.
    pub fn uniform(spacing_m: f64, h_m: Vec<f64>) -> Result<Profile, TextureError> {
        if !(spacing_m.is_finite() && spacing_m > 0.0) {
            return Err(TextureError::invalid(
                "spacing",
                format!("must be a positive number, got {spacing_m}"),
            ));
        }
        let x_m = (0..h_m.len()).map(|i| i as f64 * spacing_m).collect();
        Profile::from_parts(x_m, h_m)
    }

    /// Builds a profile from distances (any order, m) and heights (m, NaN =
    /// dropout): sorts by distance and rejects duplicates.
    pub fn from_pairs(x_m: Vec<f64>, h_m: Vec<f64>) -> Result<Profile, TextureError> {
        if x_m.len() != h_m.len() {
            return Err(TextureError::Format(format!(
                "{} distances but {} heights; they must pair up",
                x_m.len(),
                h_m.len()
            )));
        }
        let line = (1..=x_m.len())
            .map(|i| u32::try_from(i).unwrap_or(u32::MAX))
            .collect();
        Profile::from_samples(SampleColumns { x_m, h_m, line })
    }

    pub(crate) fn from_samples(s: SampleColumns) -> Result<Profile, TextureError> {
        let SampleColumns {
            mut x_m,
            mut h_m,
            line,
        } = s;
        if let Some(i) = x_m.iter().position(|x| !x.is_finite()) {
            return Err(TextureError::Parse {
                line: line[i] as usize,
                column: 1,
                message: "distance must be a finite number".into(),
            });
        }
        let mut line = line;
        if !x_m.windows(2).all(|w| w[0] < w[1]) {
            let mut order: Vec<usize> = (0..x_m.len()).collect();
            order.sort_by(|&a, &b| x_m[a].total_cmp(&x_m[b]).then(line[a].cmp(&line[b])));
            x_m = order.iter().map(|&i| x_m[i]).collect();
            h_m = order.iter().map(|&i| h_m[i]).collect();
            line = order.iter().map(|&i| line[i]).collect();
        }
        if let Some(i) = x_m.windows(2).position(|w| w[0] == w[1]) {
            return Err(TextureError::DuplicateDistance {
                x_mm: x_m[i] * 1e3,
                first_line: line[i] as usize,
                second_line: line[i + 1] as usize,
            });
        }
        drop(line);
        Profile::from_parts(x_m, h_m)
    }

    fn from_parts(x_m: Vec<f64>, h_m: Vec<f64>) -> Result<Profile, TextureError> {
        if x_m.len() > MAX_SAMPLES {
            return Err(TextureError::TooLarge {
                got: x_m.len(),
                max: MAX_SAMPLES,
            });
        }
        if x_m.is_empty() {
            return Err(TextureError::Empty("no samples found".into()));
        }
        let valid = h_m.iter().filter(|h| h.is_finite()).count();
        if valid < 2 {
            return Err(TextureError::TooFewSamples {
                got: valid,
                need: 2,
            });
        }
        Ok(Profile { x_m, h_m })
    }

    /// Number of samples, dropouts included.
    pub fn len(&self) -> usize {
        self.x_m.len()
    }

    /// True when there are no samples (never for a constructed profile).
    pub fn is_empty(&self) -> bool {
        self.x_m.is_empty()
    }

    /// Distance from the first to the last sample, m.
    pub fn length_m(&self) -> f64 {
        self.x_m[self.len() - 1] - self.x_m[0]
    }

    /// Keeps `start <= x < end` (m, in the file's distances) and makes
    /// distances relative to `start` (MODEL.md 1: crop comes first). `None`
    /// keeps that end.
    pub fn crop(&self, start_m: Option<f64>, end_m: Option<f64>) -> Result<Profile, TextureError> {
        self.clone().into_cropped(start_m, end_m)
    }

    /// [`Profile::crop`] in this profile's own buffers (a long line is not
    /// copied to be cropped).
    pub fn into_cropped(
        mut self,
        start_m: Option<f64>,
        end_m: Option<f64>,
    ) -> Result<Profile, TextureError> {
        let (start, end) = self.crop_range(start_m, end_m)?;
        let span = self.span_m();
        let mut kept = 0;
        for i in 0..self.len() {
            let x = self.x_m[i];
            if x >= start && x < end {
                self.x_m[kept] = x - start;
                self.h_m[kept] = self.h_m[i];
                kept += 1;
            }
        }
        check_crop(kept, start, end, span)?;
        self.x_m.truncate(kept);
        self.h_m.truncate(kept);
        if self.x_m.capacity() > 2 * kept {
            self.x_m.shrink_to_fit();
            self.h_m.shrink_to_fit();
        }
        Profile::from_parts(self.x_m, self.h_m)
    }

    fn crop_range(
        &self,
        start_m: Option<f64>,
        end_m: Option<f64>,
    ) -> Result<(f64, f64), TextureError> {
        let start = start_m.unwrap_or(self.x_m[0]);
        let end = end_m.unwrap_or(f64::INFINITY);
        if !start.is_finite() {
            return Err(TextureError::invalid(
                "crop_start",
                "must be a finite distance",
            ));
        }
        if end <= start {
            return Err(TextureError::invalid(
                "crop_end",
                format!(
                    "must be greater than the crop start ({} mm), got {} mm",
                    start * 1e3,
                    end * 1e3
                ),
            ));
        }
        Ok((start, end))
    }

    /// The first and last distance, m.
    fn span_m(&self) -> (f64, f64) {
        (self.x_m[0], self.x_m[self.len() - 1])
    }

    /// Mean sampling interval, m.
    pub fn mean_spacing_m(&self) -> f64 {
        self.length_m() / (self.len() - 1) as f64
    }

    /// Mask of dropout samples (non-finite heights).
    pub fn dropouts(&self) -> Vec<bool> {
        self.h_m.iter().map(|h| !h.is_finite()).collect()
    }

    /// Heights with dropouts linearly interpolated in distance, ends held at
    /// the nearest valid sample (MODEL.md 1).
    pub fn interpolated_heights(&self) -> Vec<f64> {
        fill_gaps(&self.x_m, &self.h_m)
    }

    /// Errors when more than `max_fraction` of the samples are dropouts.
    pub fn check_dropouts(&self, max_fraction: f64) -> Result<usize, TextureError> {
        let count = self.h_m.iter().filter(|h| !h.is_finite()).count();
        let total = self.len();
        if count as f64 > max_fraction * total as f64 {
            return Err(TextureError::TooManyDropouts {
                count,
                total,
                percent: 100.0 * count as f64 / total as f64,
                limit_percent: 100.0 * max_fraction,
            });
        }
        Ok(count)
    }
}

fn check_crop(kept: usize, start: f64, end: f64, span: (f64, f64)) -> Result<(), TextureError> {
    if kept < 2 {
        return Err(TextureError::invalid(
            "crop",
            format!(
                "the range {} mm to {} mm holds {} sample(s) of a profile spanning {} mm to {} mm",
                start * 1e3,
                end * 1e3,
                kept,
                span.0 * 1e3,
                span.1 * 1e3
            ),
        ));
    }
    Ok(())
}

/// Linear interpolation of non-finite values of `y` over `x`; ends held.
/// Needs at least one finite value (else returns `y` unchanged).
pub(crate) fn fill_gaps(x: &[f64], y: &[f64]) -> Vec<f64> {
    let mut out = y.to_vec();
    fill_gaps_in_place(x, &mut out);
    out
}

/// [`fill_gaps`] in `y`'s own buffer.
pub(crate) fn fill_gaps_in_place(x: &[f64], y: &mut [f64]) {
    let Some(first) = y.iter().position(|v| v.is_finite()) else {
        return;
    };
    let last = y.iter().rposition(|v| v.is_finite()).unwrap_or(first);
    let (head, tail) = (y[first], y[last]);
    y[..first].fill(head);
    y[last + 1..].fill(tail);
    let mut a = first;
    for b in first + 1..=last {
        if !y[b].is_finite() {
            continue;
        }
        if b > a + 1 {
            let (xa, xb, ya, yb) = (x[a], x[b], y[a], y[b]);
            for i in a + 1..b {
                y[i] = ya + (yb - ya) * (x[i] - xa) / (xb - xa);
            }
        }
        a = b;
    }
}

/// Least-squares line `a + b x` through the points; returns `(a, b)`.
pub fn fit_line(x: &[f64], y: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (xi, yi) in x.iter().zip(y) {
        sxx += (xi - mx) * (xi - mx);
        sxy += (xi - mx) * (yi - my);
    }
    let b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (my - b * mx, b)
}

/// Removes the mean and the least-squares line (MODEL.md 1: before any physics).
pub fn detrend(x: &[f64], y: &[f64]) -> Vec<f64> {
    let mut out = y.to_vec();
    detrend_in_place(x, &mut out);
    out
}

/// [`detrend`] in `y`'s own buffer.
pub fn detrend_in_place(x: &[f64], y: &mut [f64]) {
    let (a, b) = fit_line(x, y);
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = *yi - a - b * xi;
    }
}

/// Linear interpolation of `(x, y)` (x increasing) at the points `at`;
/// outside the data the end values are held.
pub fn resample_linear(x: &[f64], y: &[f64], at: &[f64]) -> Vec<f64> {
    resample_linear_at(x, y, at.iter().copied(), at.len())
}

/// [`resample_linear`] at `count` points from an iterator (no buffer of
/// the points themselves).
fn resample_linear_at(
    x: &[f64],
    y: &[f64],
    at: impl Iterator<Item = f64>,
    count: usize,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(count);
    let mut k = 0usize;
    let n = x.len();
    for t in at {
        if t <= x[0] {
            out.push(y[0]);
            continue;
        }
        if t >= x[n - 1] {
            out.push(y[n - 1]);
            continue;
        }
        // `at` is usually increasing: walk forward, fall back to search.
        if k >= n - 1 || x[k] > t {
            k = x.partition_point(|&v| v <= t).saturating_sub(1);
        }
        while x[k + 1] < t {
            k += 1;
        }
        let f = (t - x[k]) / (x[k + 1] - x[k]);
        out.push(y[k] + f * (y[k + 1] - y[k]));
    }
    out
}

/// A profile ready for physics: cropped, dropouts interpolated, mean and
/// least-squares line removed (MODEL.md 1).
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedProfile {
    /// Distances relative to the crop start, m.
    pub x_m: Vec<f64>,
    /// Detrended heights, m (mean zero, no linear trend).
    pub h_m: Vec<f64>,
    /// Dropouts that were interpolated.
    pub dropouts: usize,
}

impl PreparedProfile {
    /// Prepares an already-cropped profile; errors on more than
    /// `max_dropout_fraction` dropouts (MODEL.md: 0.1).
    pub fn new(cropped: &Profile, max_dropout_fraction: f64) -> Result<Self, TextureError> {
        PreparedProfile::from_cropped(cropped.clone(), max_dropout_fraction)
    }

    /// [`PreparedProfile::new`] in the cropped profile's own buffers.
    pub fn from_cropped(cropped: Profile, max_dropout_fraction: f64) -> Result<Self, TextureError> {
        let dropouts = cropped.check_dropouts(max_dropout_fraction)?;
        let Profile { x_m, mut h_m } = cropped;
        fill_gaps_in_place(&x_m, &mut h_m);
        detrend_in_place(&x_m, &mut h_m);
        Ok(PreparedProfile { x_m, h_m, dropouts })
    }

    /// Length from first to last sample, m.
    pub fn length_m(&self) -> f64 {
        self.x_m[self.x_m.len() - 1] - self.x_m[0]
    }

    /// Mean sampling interval, m.
    pub fn mean_spacing_m(&self) -> f64 {
        self.length_m() / (self.x_m.len() - 1) as f64
    }

    /// Root-mean-square height, m.
    pub fn rms_height_m(&self) -> f64 {
        (self.h_m.iter().map(|h| h * h).sum::<f64>() / self.h_m.len() as f64).sqrt()
    }

    /// Root-mean-square slope (dimensionless) from forward differences.
    pub fn rms_slope(&self) -> f64 {
        let n = self.h_m.len() - 1;
        let s: f64 = (0..n)
            .map(|i| {
                let d = (self.h_m[i + 1] - self.h_m[i]) / (self.x_m[i + 1] - self.x_m[i]);
                d * d
            })
            .sum();
        (s / n as f64).sqrt()
    }

    /// Heights at `x` (m, relative to the crop start) by linear interpolation.
    pub fn heights_at(&self, x: &[f64]) -> Vec<f64> {
        resample_linear(&self.x_m, &self.h_m, x)
    }

    /// The profile resampled at uniform spacing `dx_m` from 0 over its length.
    pub fn uniform(&self, dx_m: f64) -> Vec<f64> {
        let n = (self.length_m() / dx_m + 1e-9).floor() as usize + 1;
        resample_linear_at(&self.x_m, &self.h_m, (0..n).map(|i| i as f64 * dx_m), n)
    }
}

#[cfg(test)]
mod tests;
