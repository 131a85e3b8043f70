//! Power spectra of texture profiles (MODEL.md 1.2): the one-sided 1D PSD,
//! its log binning, the Hurst fit, and the isotropic 2D spectrum by Abel
//! inversion for Persson's theory.

use super::TextureError;
use crate::quadrature::gauss_legendre;
use realfft::RealFftPlanner;

/// An isotropic 2D surface-roughness power spectrum C2D(q), in m^4, of the
/// wavenumber magnitude q in rad/m, normalised so that
/// `<h^2> = 2 pi int q C2D(q) dq`.
pub trait IsotropicSpectrum {
    /// C2D at wavenumber `q_per_m` (rad/m), in m^4. Never negative.
    fn c2d(&self, q_per_m: f64) -> f64;
    /// The wavenumber range (rad/m) over which the spectrum is known, if bounded.
    fn q_range(&self) -> Option<(f64, f64)>;
}

/// The raw one-sided 1D PSD of a uniformly sampled profile.
#[derive(Debug, Clone, PartialEq)]
pub struct Psd1d {
    /// Wavenumbers q_m = 2 pi m / (n dx), 0 < m < n/2, rad/m.
    pub q_per_m: Vec<f64>,
    /// C1D(q_m), m^3.
    pub c1d_m3: Vec<f64>,
    /// Wavenumber step 2 pi / (n dx), rad/m.
    pub dq_per_m: f64,
    /// The Nyquist wavenumber pi / dx, rad/m: the top bin's upper edge.
    pub nyquist_per_m: f64,
    /// The window-weighted variance sum (w h)^2 / sum w^2, m^2.
    pub windowed_variance_m2: f64,
}

/// One-sided 1D PSD with a Hann window (MODEL.md 1.2):
/// `C1D(q_m) = dx |sum_k w_k h_k e^(-i q_m k dx)|^2 / (pi sum_k w_k^2)`.
/// `h` are heights (m) at uniform spacing `dx_m`, taken: they are windowed
/// in their own buffer, which the FFT then uses as scratch (one copy of a
/// long line fewer).
pub fn psd_1d(mut h: Vec<f64>, dx_m: f64) -> Result<Psd1d, TextureError> {
    let n = h.len();
    if n < 8 {
        return Err(TextureError::TooFewSamples { got: n, need: 8 });
    }
    // The periodic Hann window (the symmetric one leaks more for spectral
    // estimates), applied as it is computed.
    let mut sw2 = 0.0;
    for (k, v) in h.iter_mut().enumerate() {
        let s = (std::f64::consts::PI * k as f64 / n as f64).sin();
        let w = s * s;
        sw2 += w * w;
        *v *= w;
    }
    let mut input = h;
    let windowed_variance_m2 = input.iter().map(|v| v * v).sum::<f64>() / sw2;
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(n);
    let mut spectrum = fft.make_output_vec();
    fft.process(&mut input, &mut spectrum)
        .map_err(|e| TextureError::Format(format!("FFT failed: {e}")))?;
    drop(input);
    let dq = 2.0 * std::f64::consts::PI / (n as f64 * dx_m);
    let m_max = n.div_ceil(2); // m < n/2
    let q_per_m = (1..m_max).map(|m| m as f64 * dq).collect();
    let c1d_m3 = (1..m_max)
        .map(|m| dx_m * spectrum[m].norm_sqr() / (std::f64::consts::PI * sw2))
        .collect();
    Ok(Psd1d {
        q_per_m,
        c1d_m3,
        dq_per_m: dq,
        nyquist_per_m: std::f64::consts::PI / dx_m,
        windowed_variance_m2,
    })
}

/// The PSD averaged in logarithmic bins: what is reported, plotted, fitted and
/// used (MODEL.md 1.2).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BinnedSpectrum {
    /// Bin centres sqrt(lo hi) of the clipped edges, rad/m, increasing.
    pub q_per_m: Vec<f64>,
    /// Mean C1D of the bin's members, m^3.
    pub c1d_m3: Vec<f64>,
    /// Members per bin.
    pub counts: Vec<usize>,
}

/// Bins a PSD with edges at 10^(k / bins_per_decade) rad/m, clipped to the
/// data range; empty bins are skipped.
pub fn bin_spectrum(psd: &Psd1d, bins_per_decade: usize) -> BinnedSpectrum {
    let mut out = BinnedSpectrum {
        q_per_m: Vec::new(),
        c1d_m3: Vec::new(),
        counts: Vec::new(),
    };
    let (Some(&q_lo), Some(&q_hi)) = (psd.q_per_m.first(), psd.q_per_m.last()) else {
        return out;
    };
    let bpd = bins_per_decade as f64;
    let bin_of = |q: f64| (q.log10() * bpd + 1e-9).floor() as i64;
    let mut i = 0;
    while i < psd.q_per_m.len() {
        let k = bin_of(psd.q_per_m[i]);
        let mut j = i;
        let mut sum = 0.0;
        while j < psd.q_per_m.len() && bin_of(psd.q_per_m[j]) == k {
            sum += psd.c1d_m3[j];
            j += 1;
        }
        let lo = 10f64.powf(k as f64 / bpd).max(q_lo);
        // Edges are clipped to [q_1, q_Nyquist] (MODEL.md 1.2): the top bin
        // reaches the Nyquist wavenumber, not just the last q_m below it.
        let hi = 10f64
            .powf((k + 1) as f64 / bpd)
            .min(q_hi.max(psd.nyquist_per_m));
        out.q_per_m.push((lo * hi).sqrt());
        out.c1d_m3.push(sum / (j - i) as f64);
        out.counts.push(j - i);
        i = j;
    }
    out
}

/// A least-squares power-law fit C1D ~ q^-(1+2H) over a wavelength band.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HurstFit {
    /// Hurst exponent H, clamped to [0.05, 0.95].
    pub hurst: f64,
    /// H before clamping.
    pub hurst_unclamped: f64,
    /// Fitted slope of log10 C1D on log10 q (= -(1 + 2 H) before clamping).
    pub slope: f64,
    /// Fitted log10 C1D at q = 1 rad/m (C1D in m^3).
    pub log10_c1d_at_unit_q: f64,
    /// Shortest and longest wavelength of the band, m.
    pub band_m: (f64, f64),
    /// Binned points used.
    pub points: usize,
    /// Whether H was clamped.
    pub clamped: bool,
}

impl HurstFit {
    /// The fitted C1D at wavenumber q (rad/m), m^3.
    pub fn c1d_at(&self, q_per_m: f64) -> f64 {
        10f64.powf(self.log10_c1d_at_unit_q + self.slope * q_per_m.log10())
    }
}

/// Fits H over the binned points with wavelengths in `[lambda_min_m, lambda_max_m]`.
pub fn fit_hurst(
    b: &BinnedSpectrum,
    lambda_min_m: f64,
    lambda_max_m: f64,
) -> Result<HurstFit, TextureError> {
    if !(lambda_min_m > 0.0 && lambda_max_m > lambda_min_m) {
        return Err(TextureError::invalid(
            "hurst_band",
            format!(
                "needs 0 < shortest < longest wavelength, got {} mm to {} mm",
                lambda_min_m * 1e3,
                lambda_max_m * 1e3
            ),
        ));
    }
    let two_pi = 2.0 * std::f64::consts::PI;
    let (q_lo, q_hi) = (two_pi / lambda_max_m, two_pi / lambda_min_m);
    let pts: Vec<(f64, f64)> = b
        .q_per_m
        .iter()
        .zip(&b.c1d_m3)
        .filter(|(q, c)| **q >= q_lo && **q <= q_hi && **c > 0.0)
        .map(|(q, c)| (q.log10(), c.log10()))
        .collect();
    if pts.len() < 3 {
        return Err(TextureError::invalid(
            "hurst_band",
            format!(
                "only {} spectrum bin(s) fall between wavelengths {} mm and {} mm; at least 3 are needed (is the profile long and fine enough?)",
                pts.len(),
                lambda_min_m * 1e3,
                lambda_max_m * 1e3
            ),
        ));
    }
    let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
    let (a, slope) = super::profile::fit_line(&xs, &ys);
    let h = (-slope - 1.0) / 2.0;
    let hc = h.clamp(0.05, 0.95);
    Ok(HurstFit {
        hurst: hc,
        hurst_unclamped: h,
        slope,
        log10_c1d_at_unit_q: a,
        band_m: (lambda_min_m, lambda_max_m),
        points: xs.len(),
        clamped: hc != h,
    })
}

/// A 1D spectrum as a piecewise power law through points (log-log linear),
/// constant below the first point, continued above the last with `tail_slope`
/// (d log C1D / d log q).
#[derive(Debug, Clone, PartialEq)]
pub struct PiecewisePowerLaw {
    q: Vec<f64>,
    c: Vec<f64>,
    slopes: Vec<f64>,
    tail_slope: f64,
}

impl PiecewisePowerLaw {
    /// From increasing wavenumbers (rad/m) and positive C1D values (m^3).
    pub fn new(q: Vec<f64>, c: Vec<f64>, tail_slope: f64) -> Result<Self, TextureError> {
        if q.len() != c.len() || q.is_empty() {
            return Err(TextureError::Format(
                "spectrum: q and C1D must pair up and not be empty".into(),
            ));
        }
        if q.windows(2).any(|w| w[1] <= w[0]) || q[0] <= 0.0 {
            return Err(TextureError::Format(
                "spectrum: wavenumbers must be positive and increasing".into(),
            ));
        }
        if c.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(TextureError::Format(
                "spectrum: C1D values must be positive".into(),
            ));
        }
        let slopes = q
            .windows(2)
            .zip(c.windows(2))
            .map(|(qw, cw)| (cw[1] / cw[0]).ln() / (qw[1] / qw[0]).ln())
            .collect();
        Ok(PiecewisePowerLaw {
            q,
            c,
            slopes,
            tail_slope,
        })
    }

    /// d C1D / d q at k (m^2 per rad... i.e. m^4 / rad).
    fn derivative(&self, k: f64) -> f64 {
        let n = self.q.len();
        if k <= self.q[0] {
            return 0.0;
        }
        if k >= self.q[n - 1] {
            let c = self.c[n - 1] * (k / self.q[n - 1]).powf(self.tail_slope);
            return self.tail_slope * c / k;
        }
        let i = self.q.partition_point(|&v| v <= k) - 1;
        let s = self.slopes[i];
        s * self.c[i] * (k / self.q[i]).powf(s) / k
    }

    #[cfg(test)]
    /// C1D at wavenumber k, m^3.
    pub fn c1d(&self, k: f64) -> f64 {
        let n = self.q.len();
        if k <= self.q[0] {
            return self.c[0];
        }
        if k >= self.q[n - 1] {
            return self.c[n - 1] * (k / self.q[n - 1]).powf(self.tail_slope);
        }
        let i = self.q.partition_point(|&v| v <= k) - 1;
        self.c[i] * (k / self.q[i]).powf(self.slopes[i])
    }

    /// The Abel inversion (MODEL.md 1.2), unclipped:
    /// `C2D(q) = -(1/(2 pi)) int_0^inf C1D'(q cosh t) dt`, m^4.
    ///
    /// The t-integral is split where q cosh t crosses a breakpoint so that
    /// each Gauss-Legendre piece sees a smooth integrand.
    pub fn abel(&self, q: f64, nodes: &(Vec<f64>, Vec<f64>)) -> f64 {
        let (gx, gw) = nodes;
        let mut cuts: Vec<f64> = vec![0.0];
        for &qi in &self.q {
            if qi > q {
                cuts.push((qi / q).acosh());
            }
        }
        let t_last = *cuts.last().unwrap();
        // The tail decays like e^((s - 1) t): integrate until 1e-14 of it is left.
        let decay = (1.0 - self.tail_slope).max(0.5);
        let span = 32.0 / decay;
        let pieces = 12;
        for p in 1..=pieces {
            cuts.push(t_last + span * p as f64 / pieces as f64);
        }
        let mut sum = 0.0;
        for w in cuts.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (h, c) = (0.5 * (b - a), 0.5 * (a + b));
            for (xi, wi) in gx.iter().zip(gw) {
                let t = c + h * xi;
                sum += h * wi * self.derivative(q * t.cosh());
            }
        }
        -sum / (2.0 * std::f64::consts::PI)
    }
}

/// The isotropic 2D spectrum of a profile: Abel inversion of its binned 1D
/// spectrum, tabulated once on a fine log grid (C2D clipped at 0) from the
/// first bin centre up; below it, the fitted power law C2D ~ q^-(2 + 2H)
/// continued from the first value (a short profile puts Persson's q0 = 2
/// pi / L below its first bin).
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileSpectrum2d {
    ln_q: Vec<f64>,
    c2d: Vec<f64>,
    /// The exponent of C2D below the table, -(2 + 2H).
    low_slope: f64,
    /// The measured part: the first and last bin centres, rad/m.
    pub measured_q_per_m: (f64, f64),
    /// The largest wavenumber (rad/m) at which the inversion came out negative
    /// and was clipped to 0, if any.
    pub clipped_below_q_per_m: Option<f64>,
}

impl ProfileSpectrum2d {
    /// Grid density of the tabulation, points per decade.
    const POINTS_PER_DECADE: f64 = 100.0;

    /// From a binned 1D spectrum and the fitted tail slope (-(1 + 2H)),
    /// tabulated from the first bin centre up to `q_max_per_m`.
    pub fn from_binned(
        b: &BinnedSpectrum,
        tail_slope: f64,
        q_max_per_m: f64,
    ) -> Result<Self, TextureError> {
        let keep: Vec<usize> = (0..b.q_per_m.len())
            .filter(|&i| b.c1d_m3[i] > 0.0)
            .collect();
        let law = PiecewisePowerLaw::new(
            keep.iter().map(|&i| b.q_per_m[i]).collect(),
            keep.iter().map(|&i| b.c1d_m3[i]).collect(),
            tail_slope,
        )?;
        let q_lo = b.q_per_m[keep[0]];
        let q_hi = q_max_per_m.max(q_lo * 10.0);
        let n = ((q_hi / q_lo).log10() * Self::POINTS_PER_DECADE).ceil() as usize + 1;
        let nodes = gauss_legendre(16);
        let mut ln_q = Vec::with_capacity(n);
        let mut c2d = Vec::with_capacity(n);
        let mut clipped = None;
        for i in 0..n {
            let lq = q_lo.ln() + (q_hi / q_lo).ln() * i as f64 / (n - 1) as f64;
            let v = law.abel(lq.exp(), &nodes);
            if v < 0.0 {
                clipped = Some(lq.exp());
            }
            ln_q.push(lq);
            c2d.push(v.max(0.0));
        }
        Ok(ProfileSpectrum2d {
            ln_q,
            c2d,
            // C2D goes as C1D / q (MODEL.md 1.2).
            low_slope: tail_slope - 1.0,
            measured_q_per_m: (q_lo, b.q_per_m[keep[keep.len() - 1]]),
            clipped_below_q_per_m: clipped,
        })
    }
}

impl IsotropicSpectrum for ProfileSpectrum2d {
    fn c2d(&self, q: f64) -> f64 {
        let lq = q.ln();
        if lq < self.ln_q[0] {
            return self.c2d[0] * ((lq - self.ln_q[0]) * self.low_slope).exp();
        }
        interp_loglog(&self.ln_q, &self.c2d, q)
    }

    fn q_range(&self) -> Option<(f64, f64)> {
        Some(self.measured_q_per_m)
    }
}

/// Log-log interpolation on a table with ln q abscissae; 0 outside the table,
/// linear in ln q where a value is 0.
fn interp_loglog(ln_q: &[f64], c: &[f64], q: f64) -> f64 {
    let n = ln_q.len();
    let lq = q.ln();
    if !(lq >= ln_q[0] - 1e-12 && lq <= ln_q[n - 1] + 1e-12) {
        return 0.0;
    }
    let i = ln_q.partition_point(|&v| v <= lq).clamp(1, n - 1) - 1;
    let f = ((lq - ln_q[i]) / (ln_q[i + 1] - ln_q[i])).clamp(0.0, 1.0);
    let (a, b) = (c[i], c[i + 1]);
    if a > 0.0 && b > 0.0 {
        (a.ln() + f * (b.ln() - a.ln())).exp()
    } else {
        a + f * (b - a)
    }
}

/// A measured isotropic 2D spectrum given as a table (q rad/m, C2D m^4),
/// log-log interpolated, zero outside its range.
#[derive(Debug, Clone, PartialEq)]
pub struct TabulatedSpectrum2d {
    ln_q: Vec<f64>,
    c2d: Vec<f64>,
    range: (f64, f64),
}

impl TabulatedSpectrum2d {
    /// From increasing positive wavenumbers and non-negative C2D values.
    pub fn new(q_per_m: &[f64], c2d_m4: &[f64]) -> Result<Self, TextureError> {
        if q_per_m.len() != c2d_m4.len() || q_per_m.len() < 2 {
            return Err(TextureError::TooFewSamples {
                got: q_per_m.len().min(c2d_m4.len()),
                need: 2,
            });
        }
        for (i, w) in q_per_m.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(TextureError::invalid(
                    "q_per_m",
                    format!(
                        "must increase strictly; row {} has {} after {}",
                        i + 2,
                        w[1],
                        w[0]
                    ),
                ));
            }
        }
        if q_per_m[0] <= 0.0 {
            return Err(TextureError::invalid("q_per_m", "wavenumbers must be > 0"));
        }
        if let Some(i) = c2d_m4.iter().position(|c| !(c.is_finite() && *c >= 0.0)) {
            return Err(TextureError::invalid(
                "c2d_m4",
                format!("must be finite and >= 0; row {} has {}", i + 1, c2d_m4[i]),
            ));
        }
        Ok(TabulatedSpectrum2d {
            ln_q: q_per_m.iter().map(|q| q.ln()).collect(),
            c2d: c2d_m4.to_vec(),
            range: (q_per_m[0], q_per_m[q_per_m.len() - 1]),
        })
    }
}

impl IsotropicSpectrum for TabulatedSpectrum2d {
    fn c2d(&self, q: f64) -> f64 {
        interp_loglog(&self.ln_q, &self.c2d, q)
    }

    fn q_range(&self) -> Option<(f64, f64)> {
        Some(self.range)
    }
}

#[cfg(test)]
mod tests;
