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

/// A sample tagged with where it came from, for error messages on sorting.
pub(crate) struct SourcedSample {
    pub x_m: f64,
    pub h_m: f64,
    pub line: usize,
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
        let samples = x_m
            .into_iter()
            .zip(h_m)
            .enumerate()
            .map(|(i, (x, h))| SourcedSample {
                x_m: x,
                h_m: h,
                line: i + 1,
            })
            .collect();
        Profile::from_samples(samples)
    }

    pub(crate) fn from_samples(mut s: Vec<SourcedSample>) -> Result<Profile, TextureError> {
        if s.iter().any(|p| !p.x_m.is_finite()) {
            let p = s.iter().find(|p| !p.x_m.is_finite()).unwrap();
            return Err(TextureError::Parse {
                line: p.line,
                column: 1,
                message: "distance must be a finite number".into(),
            });
        }
        if !s.windows(2).all(|w| w[0].x_m < w[1].x_m) {
            s.sort_by(|a, b| a.x_m.total_cmp(&b.x_m).then(a.line.cmp(&b.line)));
        }
        for w in s.windows(2) {
            if w[0].x_m == w[1].x_m {
                return Err(TextureError::DuplicateDistance {
                    x_mm: w[0].x_m * 1e3,
                    first_line: w[0].line,
                    second_line: w[1].line,
                });
            }
        }
        let (x_m, h_m) = s.into_iter().map(|p| (p.x_m, p.h_m)).unzip();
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
        let (x_m, h_m): (Vec<f64>, Vec<f64>) = self
            .x_m
            .iter()
            .zip(&self.h_m)
            .filter(|(x, _)| **x >= start && **x < end)
            .map(|(x, h)| (x - start, *h))
            .unzip();
        if x_m.len() < 2 {
            return Err(TextureError::invalid(
                "crop",
                format!(
                    "the range {} mm to {} mm holds {} sample(s) of a profile spanning {} mm to {} mm",
                    start * 1e3,
                    end * 1e3,
                    x_m.len(),
                    self.x_m[0] * 1e3,
                    self.x_m[self.len() - 1] * 1e3
                ),
            ));
        }
        Profile::from_parts(x_m, h_m)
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

/// Linear interpolation of non-finite values of `y` over `x`; ends held.
/// Needs at least one finite value (else returns `y` unchanged).
pub(crate) fn fill_gaps(x: &[f64], y: &[f64]) -> Vec<f64> {
    let mut out = y.to_vec();
    let valid: Vec<usize> = (0..y.len()).filter(|&i| y[i].is_finite()).collect();
    let (Some(&first), Some(&last)) = (valid.first(), valid.last()) else {
        return out;
    };
    for v in out.iter_mut().take(first) {
        *v = y[first];
    }
    for v in out.iter_mut().skip(last + 1) {
        *v = y[last];
    }
    for w in valid.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b > a + 1 {
            let (xa, xb, ya, yb) = (x[a], x[b], y[a], y[b]);
            for i in a + 1..b {
                out[i] = ya + (yb - ya) * (x[i] - xa) / (xb - xa);
            }
        }
    }
    out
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
    let (a, b) = fit_line(x, y);
    x.iter().zip(y).map(|(xi, yi)| yi - a - b * xi).collect()
}

/// Linear interpolation of `(x, y)` (x increasing) at the points `at`;
/// outside the data the end values are held.
pub fn resample_linear(x: &[f64], y: &[f64], at: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(at.len());
    let mut k = 0usize;
    let n = x.len();
    for &t in at {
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
        let dropouts = cropped.check_dropouts(max_dropout_fraction)?;
        let filled = cropped.interpolated_heights();
        Ok(PreparedProfile {
            h_m: detrend(&cropped.x_m, &filled),
            x_m: cropped.x_m.clone(),
            dropouts,
        })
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
        let at: Vec<f64> = (0..n).map(|i| i as f64 * dx_m).collect();
        self.heights_at(&at)
    }
}

#[cfg(test)]
mod tests;
