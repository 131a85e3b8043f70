//! Texture profiles (MODEL.md 1): readers, preparation, MPD/ETD, spectra.
//!
//! Data flows one way: bytes -> [`read_profile`] -> [`Profile`] ->
//! [`Profile::crop`] -> [`analyze`] (metrics) or [`PreparedProfile`] (physics).

mod error;
pub mod example;
pub mod mpd;
pub mod profile;
pub mod readers;
pub mod spectrum;
pub mod synth;

pub use error::TextureError;
pub use mpd::{mean_profile_depth, MpdResult, MpdSettings};
pub use profile::{PreparedProfile, Profile, Unit};
pub use readers::{detect_format, read_profile, read_psd_csv, Format, ReadOptions};
pub use spectrum::{
    fit_hurst, BinnedSpectrum, HurstFit, IsotropicSpectrum, ProfileSpectrum2d, TabulatedSpectrum2d,
};

/// Settings of a texture analysis. Lengths in m.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureSettings {
    /// Crop start in the file's distances, m (`None`: the first sample).
    pub crop_start_m: Option<f64>,
    /// Crop end (exclusive), m (`None`: the last sample).
    pub crop_end_m: Option<f64>,
    /// The MPD procedure's settings (spike alpha etc.).
    pub mpd: MpdSettings,
    /// Wavelength band of the Hurst fit, m (MODEL.md: 0.5 mm to 50 mm).
    pub hurst_band_m: (f64, f64),
    /// Largest dropout fraction accepted (MODEL.md: 0.1).
    pub max_dropout_fraction: f64,
    /// Spectrum bins per decade (MODEL.md: 10).
    pub bins_per_decade: usize,
}

impl Default for TextureSettings {
    fn default() -> Self {
        TextureSettings {
            crop_start_m: None,
            crop_end_m: None,
            mpd: MpdSettings::default(),
            hurst_band_m: (0.5e-3, 50e-3),
            max_dropout_fraction: 0.1,
            bins_per_decade: 10,
        }
    }
}

/// Everything wetgrip reports about a profile's texture, SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureMetrics {
    /// Samples in the cropped profile.
    pub samples: usize,
    /// Cropped length, m.
    pub length_m: f64,
    /// Mean sampling interval, m.
    pub mean_spacing_m: f64,
    /// Interpolated dropouts.
    pub dropouts: usize,
    /// RMS height of the detrended cropped profile, m.
    pub rms_height_m: f64,
    /// RMS slope, dimensionless.
    pub rms_slope: f64,
    /// The MPD procedure's result.
    pub mpd: MpdResult,
    /// The binned 1D spectrum (rad/m, m^3).
    pub spectrum: BinnedSpectrum,
    /// The Hurst fit, when the band holds enough bins.
    pub hurst: Option<HurstFit>,
    /// Things the user should know (clamped H, unusable band...).
    pub warnings: Vec<String>,
}

/// The binned spectrum of a prepared profile, resampled at its mean spacing.
pub fn binned_spectrum(
    p: &PreparedProfile,
    bins_per_decade: usize,
) -> Result<BinnedSpectrum, TextureError> {
    let dx = p.mean_spacing_m();
    let psd = spectrum::psd_1d(p.uniform(dx), dx)?;
    Ok(spectrum::bin_spectrum(&psd, bins_per_decade))
}

/// The isotropic 2D spectrum of a prepared profile for Persson's theory
/// (MODEL.md 1.2), tabulated up to `q_max_per_m`, with its warnings (a
/// clipped negative region, a missing or clamped Hurst fit).
pub fn isotropic_spectrum(
    p: &PreparedProfile,
    s: &TextureSettings,
    q_max_per_m: f64,
) -> Result<(ProfileSpectrum2d, Vec<String>), TextureError> {
    let binned = binned_spectrum(p, s.bins_per_decade)?;
    let mut warnings = Vec::new();
    let fit = spectrum::fit_hurst(&binned, s.hurst_band_m.0, s.hurst_band_m.1)?;
    if fit.clamped {
        warnings.push(format!(
            "Hurst exponent {:.3} clamped to {:.2}",
            fit.hurst_unclamped, fit.hurst
        ));
    }
    let spec = ProfileSpectrum2d::from_binned(&binned, -(1.0 + 2.0 * fit.hurst), q_max_per_m)?;
    if let Some(q) = spec.clipped_below_q_per_m {
        warnings.push(format!(
            "the Abel inversion of the measured spectrum is negative below q = {q:.3e} rad/m; clipped to 0 there"
        ));
    }
    Ok((spec, warnings))
}

/// Analyses a raw profile: crop, dropouts, MPD/ETD, rms, spectrum, Hurst.
pub fn analyze(raw: &Profile, s: &TextureSettings) -> Result<TextureMetrics, TextureError> {
    let cropped = raw.crop(s.crop_start_m, s.crop_end_m)?;
    let prepared = PreparedProfile::new(&cropped, s.max_dropout_fraction)?;
    let mpd = mean_profile_depth(&cropped, &s.mpd)?;
    TextureMetrics::of_prepared(&prepared, mpd, s)
}

impl TextureMetrics {
    /// The metrics of a prepared profile whose MPD (of the cropped
    /// profile, before preparation) is known: [`analyze`] without its crop
    /// and preparation, for a caller that keeps both (one pass over a long
    /// line instead of two).
    pub fn of_prepared(
        prepared: &PreparedProfile,
        mpd: MpdResult,
        s: &TextureSettings,
    ) -> Result<TextureMetrics, TextureError> {
        let spectrum = binned_spectrum(prepared, s.bins_per_decade)?;
        let mut warnings = Vec::new();
        let hurst = match spectrum::fit_hurst(&spectrum, s.hurst_band_m.0, s.hurst_band_m.1) {
            Ok(f) => {
                if f.clamped {
                    warnings.push(format!(
                        "Hurst exponent {:.3} is outside (0.05, 0.95); clamped to {:.2}",
                        f.hurst_unclamped, f.hurst
                    ));
                }
                Some(f)
            }
            Err(e) => {
                warnings.push(format!("no Hurst exponent: {e}"));
                None
            }
        };
        if !mpd.valid {
            warnings.push(format!("MPD invalid: {}", mpd.reasons.join("; ")));
        }
        Ok(TextureMetrics {
            samples: prepared.x_m.len(),
            length_m: prepared.length_m(),
            mean_spacing_m: prepared.mean_spacing_m(),
            dropouts: prepared.dropouts,
            rms_height_m: prepared.rms_height_m(),
            rms_slope: prepared.rms_slope(),
            mpd,
            spectrum,
            hurst,
            warnings,
        })
    }
}

/// The texture summary document (API units: mm), as the CLI's `--json` and
/// the service print it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TextureReport {
    /// Samples in the cropped profile.
    pub samples: usize,
    /// Cropped length, mm.
    pub length_mm: f64,
    /// Mean sampling interval, mm.
    pub spacing_mm: f64,
    /// Interpolated dropouts.
    pub dropouts: usize,
    /// Mean profile depth, mm (null when no segment is valid).
    pub mpd_mm: Option<f64>,
    /// Estimated texture depth, mm.
    pub etd_mm: Option<f64>,
    /// Sample standard deviation of the segment depths, mm.
    pub msd_std_mm: Option<f64>,
    /// RMS height, mm.
    pub rms_mm: f64,
    /// RMS slope.
    pub rms_slope: f64,
    /// Hurst exponent (null when it cannot be fitted).
    pub hurst: Option<f64>,
    /// Wavelength band of the Hurst fit, mm.
    pub hurst_band_mm: [f64; 2],
    /// Whether the MPD is valid (at least half of the segments valid).
    pub valid: bool,
    /// Why it is not.
    pub reasons: Vec<String>,
    /// Valid segments.
    pub valid_segments: usize,
    /// The evaluated segments.
    pub segments: Vec<SegmentReport>,
    /// Warnings.
    pub warnings: Vec<String>,
}

/// One segment of the texture report, mm.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SegmentReport {
    /// Segment start from the crop start, mm.
    pub start_mm: f64,
    /// Mean segment depth, mm.
    pub msd_mm: f64,
    /// Dropout fraction of its raw samples.
    pub dropout_fraction: f64,
    /// Spike fraction of its resampled samples.
    pub spike_fraction: f64,
    /// Whether it counts.
    pub valid: bool,
}

impl TextureMetrics {
    /// The report in API units.
    pub fn report(&self, s: &TextureSettings) -> TextureReport {
        TextureReport {
            samples: self.samples,
            length_mm: self.length_m * 1e3,
            spacing_mm: self.mean_spacing_m * 1e3,
            dropouts: self.dropouts,
            mpd_mm: self.mpd.mpd_m.map(|v| v * 1e3),
            etd_mm: self.mpd.etd_m.map(|v| v * 1e3),
            msd_std_mm: self.mpd.msd_std_m.map(|v| v * 1e3),
            rms_mm: self.rms_height_m * 1e3,
            rms_slope: self.rms_slope,
            hurst: self.hurst.as_ref().map(|h| h.hurst),
            hurst_band_mm: [s.hurst_band_m.0 * 1e3, s.hurst_band_m.1 * 1e3],
            valid: self.mpd.valid,
            reasons: self.mpd.reasons.clone(),
            valid_segments: self.mpd.valid_segments,
            segments: self
                .mpd
                .segments
                .iter()
                .map(|g| SegmentReport {
                    start_mm: g.start_m * 1e3,
                    msd_mm: g.msd_m * 1e3,
                    dropout_fraction: g.dropout_fraction,
                    spike_fraction: g.spike_fraction,
                    valid: g.valid,
                })
                .collect(),
            warnings: self.warnings.clone(),
        }
    }
}

#[cfg(test)]
mod tests;
