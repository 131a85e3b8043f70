//! Seeded synthetic self-affine profiles with a known Hurst exponent, for
//! tests and examples.

use realfft::num_complex::Complex64;
use realfft::RealFftPlanner;

/// SplitMix64: tiny, seedable, identical on every platform and release.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Parameters of a synthetic self-affine profile.
#[derive(Debug, Clone, PartialEq)]
pub struct SelfAffine {
    /// Number of samples.
    pub n: usize,
    /// Spacing, m.
    pub dx_m: f64,
    /// Hurst exponent H: C1D ~ q^-(1+2H) above the roll-off.
    pub hurst: f64,
    /// Roll-off wavelength, m: the spectrum is flat for longer wavelengths.
    pub rolloff_wavelength_m: f64,
    /// Target rms height, m.
    pub rms_m: f64,
    /// Random seed.
    pub seed: u64,
}

impl SelfAffine {
    /// Heights (m) at `x_k = k dx`: random phases on a power-law amplitude
    /// spectrum, then scaled to the rms height exactly.
    pub fn generate(&self) -> Vec<f64> {
        let n = self.n.max(8);
        let mut rng = SplitMix64::new(self.seed);
        let dq = 2.0 * std::f64::consts::PI / (n as f64 * self.dx_m);
        let q_r = 2.0 * std::f64::consts::PI / self.rolloff_wavelength_m;
        let mut planner = RealFftPlanner::<f64>::new();
        let ifft = planner.plan_fft_inverse(n);
        let mut spec = ifft.make_input_vec();
        for (m, s) in spec.iter_mut().enumerate() {
            if m == 0 || 2 * m == n {
                *s = Complex64::new(0.0, 0.0);
                continue;
            }
            let q = (m as f64 * dq).max(q_r);
            let amp = q.powf(-(1.0 + 2.0 * self.hurst) / 2.0);
            let phase = 2.0 * std::f64::consts::PI * rng.next_f64();
            *s = Complex64::from_polar(amp, phase);
        }
        let mut h = ifft.make_output_vec();
        ifft.process(&mut spec, &mut h)
            .expect("buffer sizes come from the plan");
        let rms = (h.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let scale = if rms > 0.0 { self.rms_m / rms } else { 0.0 };
        h.iter_mut().for_each(|v| *v *= scale);
        h.truncate(self.n);
        h
    }
}

#[cfg(test)]
mod tests;
