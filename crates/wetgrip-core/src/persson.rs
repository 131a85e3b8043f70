//! Persson's theory of hysteresis friction on a randomly rough surface, the
//! analytic reference (MODEL.md 6).
//!
//! ```text
//! mu(v) = 1/2 int_{q0}^{q1} dq q^3 C2D(q) S(q) P(q) int_0^{2pi} dphi cos(phi)
//!         Im E(q v cos phi) / ((1 - nu^2) sigma0)
//! P(q)  = erf(1 / (2 sqrt(G(q))))
//! G(q)  = 1/8 int_{q0}^{q} dq' q'^3 C2D(q') int_0^{2pi} dphi
//!         |E(q' v cos phi) / ((1 - nu^2) sigma0)|^2
//! ```
//!
//! Both q integrals run on a grid uniform in ln q (integrand `q^4 C2D ...`
//! in `d ln q`, trapezoid), G accumulated in one pass; the angular integrals
//! are 4 x a Gauss-Legendre rule on [0, pi/2], since `E(-w) = conj E(w)`
//! makes the integrands symmetric about pi/2 and pi. S(q) = 1 unless the
//! optional correction `S = gamma + (1 - gamma) P^2` is switched on.

use crate::material::{IsothermalModulus, Material, MaterialError};
use crate::quadrature::gauss_legendre_on;
use crate::texture::spectrum::IsotropicSpectrum;
use serde::Serialize;
use std::f64::consts::FRAC_PI_2;

/// Default wavenumber grid density, points per decade of q.
pub const DEFAULT_Q_POINTS_PER_DECADE: usize = 40;
/// Fewest points per decade of q accepted (MODEL.md 6).
pub const MIN_Q_POINTS_PER_DECADE: usize = 20;
/// Default Gauss-Legendre nodes on [0, pi/2].
pub const DEFAULT_PHI_POINTS: usize = 32;
/// Fewest angular nodes accepted: below this the angular rule visibly
/// under-resolves the frequency sweep `q v cos phi`.
pub const MIN_PHI_POINTS: usize = 8;
/// Most angular nodes accepted (work grows linearly with them).
pub const MAX_PHI_POINTS: usize = 4096;
/// Most wavenumber grid points accepted in one run, to bound work and memory.
pub const MAX_Q_POINTS: usize = 1_000_000;
/// The customary gamma of the optional S(q) correction (MODEL.md 6).
pub const DEFAULT_S_CORRECTION_GAMMA: f64 = 0.5;

/// Settings of one Persson calculation. Units: K, Pa, rad/m.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PerssonSettings {
    /// Rubber temperature T0, in K (must be above the material's WLF limit).
    pub temperature_k: f64,
    /// Nominal contact pressure sigma0, in Pa (> 0).
    pub pressure_pa: f64,
    /// Lower wavenumber cut-off q0, in rad/m (> 0); MODEL.md default 2 pi / L.
    pub q0_per_m: f64,
    /// Upper wavenumber cut-off q1, in rad/m (> q0).
    pub q1_per_m: f64,
    /// Grid points per decade of q, uniform in ln q (default 40, at least 20).
    pub q_points_per_decade: usize,
    /// Gauss-Legendre nodes on [0, pi/2] for the angular integrals (default 32, 8 to 4096).
    pub phi_points: usize,
    /// Force P(q) = 1 (full contact at every scale), for tests and analysis.
    pub full_contact: bool,
    /// `Some(gamma)` multiplies the friction integrand by
    /// `S(q) = gamma + (1 - gamma) P(q)^2` (0 <= gamma <= 1; customary 0.5); off by default.
    pub s_correction_gamma: Option<f64>,
    /// `Some(eps)` applies the material's Kraus factors at strain amplitude
    /// `eps` (dimensionless, >= 0): `E = s' E' + i s'' E''`; ignored for a
    /// material without Kraus parameters. Off by default.
    pub strain_amplitude: Option<f64>,
}

impl PerssonSettings {
    /// Settings with the defaults of MODEL.md 6 for everything but the
    /// temperature (K), pressure (Pa) and wavenumber range (rad/m).
    pub fn new(temperature_k: f64, pressure_pa: f64, q0_per_m: f64, q1_per_m: f64) -> Self {
        Self {
            temperature_k,
            pressure_pa,
            q0_per_m,
            q1_per_m,
            q_points_per_decade: DEFAULT_Q_POINTS_PER_DECADE,
            phi_points: DEFAULT_PHI_POINTS,
            full_contact: false,
            s_correction_gamma: None,
            strain_amplitude: None,
        }
    }
}

/// Persson's friction at one sliding velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PerssonPoint {
    /// Sliding velocity, in m/s.
    pub velocity_m_s: f64,
    /// Hysteresis friction coefficient (dimensionless).
    pub mu: f64,
    /// Contact area ratio P(q1) (dimensionless, 0..1).
    pub contact_ratio: f64,
}

/// The q-resolved quantities behind one velocity's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PerssonDetail {
    /// Sliding velocity, in m/s.
    pub velocity_m_s: f64,
    /// The wavenumber grid, in rad/m, from q0 to q1 uniform in ln q.
    pub q_per_m: Vec<f64>,
    /// G(q) (dimensionless), 0 at q0.
    pub g: Vec<f64>,
    /// P(q) = erf(1 / (2 sqrt G)) (dimensionless), 1 at q0; all 1 with `full_contact`.
    pub p: Vec<f64>,
    /// d mu / d ln q (dimensionless): which scales carry the friction.
    pub dmu_dlnq: Vec<f64>,
    /// Hysteresis friction coefficient, the integral of `dmu_dlnq` over ln q.
    pub mu: f64,
    /// Contact area ratio P(q1).
    pub contact_ratio: f64,
}

/// Why a Persson calculation was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PerssonError {
    /// A setting or input is outside its allowed range; `field` names it.
    #[error("{field}: {message}")]
    Invalid {
        /// The offending setting, e.g. `pressure_pa` or `velocities_m_s[2]`.
        field: String,
        /// The rule broken, with the value found.
        message: String,
    },
    /// The spectrum returned a negative or non-finite value.
    #[error("spectrum: C2D({q_per_m} rad/m) = {value}, must be finite and >= 0")]
    BadSpectrum {
        /// Wavenumber, in rad/m.
        q_per_m: f64,
        /// The value returned, in m^4.
        value: f64,
    },
    /// The material rejects the temperature (WLF singularity).
    #[error(transparent)]
    Material(#[from] MaterialError),
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> PerssonError {
    PerssonError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

fn check_velocity(field: &str, v: f64) -> Result<(), PerssonError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be > 0 m/s and finite, got {v}"),
        ))
    }
}

/// Everything that does not depend on the velocity, computed once per call.
struct Prepared {
    /// Grid in q, rad/m.
    q: Vec<f64>,
    /// q^4 C2D(q), the spectral weight per unit ln q, in m^0 (dimensionless).
    q4c: Vec<f64>,
    /// Step in ln q.
    h: f64,
    cos_phi: Vec<f64>,
    /// Gauss-Legendre weights on [0, pi/2], times 4 for the full circle.
    w4: Vec<f64>,
    modulus: IsothermalModulus,
    /// 1 / ((1 - nu^2) sigma0), in 1/Pa.
    inv_stress: f64,
    full_contact: bool,
    gamma: Option<f64>,
}

impl Prepared {
    fn new(
        spectrum: &dyn IsotropicSpectrum,
        material: &Material,
        s: &PerssonSettings,
    ) -> Result<Prepared, PerssonError> {
        if !s.temperature_k.is_finite() {
            return Err(invalid(
                "temperature_k",
                format!("must be finite, got {}", s.temperature_k),
            ));
        }
        material.check_temperature_range(s.temperature_k, s.temperature_k)?;
        if !(s.pressure_pa.is_finite() && s.pressure_pa > 0.0) {
            return Err(invalid(
                "pressure_pa",
                format!("must be > 0 Pa and finite, got {}", s.pressure_pa),
            ));
        }
        if !(s.q0_per_m.is_finite() && s.q0_per_m > 0.0) {
            return Err(invalid(
                "q0_per_m",
                format!("must be > 0 rad/m and finite, got {}", s.q0_per_m),
            ));
        }
        if !(s.q1_per_m.is_finite() && s.q1_per_m > s.q0_per_m) {
            return Err(invalid(
                "q1_per_m",
                format!(
                    "must be finite and > q0_per_m ({} rad/m), got {}",
                    s.q0_per_m, s.q1_per_m
                ),
            ));
        }
        if s.q_points_per_decade < MIN_Q_POINTS_PER_DECADE {
            return Err(invalid(
                "q_points_per_decade",
                format!(
                    "must be >= {MIN_Q_POINTS_PER_DECADE}, got {}",
                    s.q_points_per_decade
                ),
            ));
        }
        if !(MIN_PHI_POINTS..=MAX_PHI_POINTS).contains(&s.phi_points) {
            return Err(invalid(
                "phi_points",
                format!(
                    "must be {MIN_PHI_POINTS} to {MAX_PHI_POINTS}, got {}",
                    s.phi_points
                ),
            ));
        }
        if let Some(g) = s.s_correction_gamma {
            if !(g.is_finite() && (0.0..=1.0).contains(&g)) {
                return Err(invalid(
                    "s_correction_gamma",
                    format!("must be in [0, 1], got {g}"),
                ));
            }
        }
        if let Some(eps) = s.strain_amplitude {
            if !(eps.is_finite() && eps >= 0.0) {
                return Err(invalid(
                    "strain_amplitude",
                    format!("must be >= 0 and finite, got {eps}"),
                ));
            }
        }

        let ln_span = (s.q1_per_m / s.q0_per_m).ln();
        let intervals_f =
            (ln_span / std::f64::consts::LN_10 * s.q_points_per_decade as f64 - 1e-9).ceil();
        // A range narrower than one grid step still gets one interval.
        let intervals = intervals_f.max(1.0);
        if intervals + 1.0 > MAX_Q_POINTS as f64 {
            return Err(invalid(
                "q_points_per_decade",
                format!(
                    "the q grid would have {:.0} points over {:.2} decades, at most {MAX_Q_POINTS} allowed",
                    intervals + 1.0,
                    ln_span / std::f64::consts::LN_10
                ),
            ));
        }
        let n = intervals as usize;
        let h = ln_span / n as f64;
        let mut q = Vec::with_capacity(n + 1);
        let mut q4c = Vec::with_capacity(n + 1);
        for k in 0..=n {
            // Pin the ends so that q1 is hit exactly, not via exp round-off.
            let qk = match k {
                0 => s.q0_per_m,
                _ if k == n => s.q1_per_m,
                _ => s.q0_per_m * (k as f64 * h).exp(),
            };
            let c = spectrum.c2d(qk);
            if !(c.is_finite() && c >= 0.0) {
                return Err(PerssonError::BadSpectrum {
                    q_per_m: qk,
                    value: c,
                });
            }
            q.push(qk);
            q4c.push(qk.powi(4) * c);
        }

        let (phi, w) = gauss_legendre_on(s.phi_points, 0.0, FRAC_PI_2);
        let cos_phi = phi.iter().map(|p| p.cos()).collect();
        let w4 = w.iter().map(|wi| 4.0 * wi).collect();

        let modulus = match s.strain_amplitude {
            Some(eps) => material.at_temperature_with_strain(s.temperature_k, eps),
            None => material.at_temperature(s.temperature_k),
        };
        let nu = material.poisson_ratio();
        Ok(Prepared {
            q,
            q4c,
            h,
            cos_phi,
            w4,
            modulus,
            inv_stress: 1.0 / ((1.0 - nu * nu) * s.pressure_pa),
            full_contact: s.full_contact,
            gamma: s.s_correction_gamma,
        })
    }

    /// The angular integrals at wavenumber `q` and velocity `v`:
    /// `(int cos(phi) Im E dphi, int |E|^2 dphi)` over the full circle, in Pa and Pa^2.
    #[inline]
    fn angular(&self, q: f64, v: f64) -> (f64, f64) {
        let qv = q * v;
        let mut im = 0.0;
        let mut abs2 = 0.0;
        for (&c, &w) in self.cos_phi.iter().zip(&self.w4) {
            let e = self.modulus.complex_modulus(qv * c);
            im += w * c * e.im;
            abs2 += w * e.norm_sqr();
        }
        (im, abs2)
    }

    /// One velocity; fills `detail` when given (its vectors are cleared first).
    fn run(&self, v: f64, mut detail: Option<&mut PerssonDetail>) -> PerssonPoint {
        let inv2 = self.inv_stress * self.inv_stress;
        let mut g_cum = 0.0;
        let mut g_prev = 0.0;
        let mut f_prev = 0.0;
        let mut mu = 0.0;
        let mut p = 1.0;
        if let Some(d) = detail.as_deref_mut() {
            d.velocity_m_s = v;
            d.q_per_m.clear();
            d.g.clear();
            d.p.clear();
            d.dmu_dlnq.clear();
        }
        for (k, (&q, &w)) in self.q.iter().zip(&self.q4c).enumerate() {
            let (im, abs2) = self.angular(q, v);
            let g_density = 0.125 * w * abs2 * inv2;
            if k > 0 {
                g_cum += 0.5 * self.h * (g_prev + g_density);
            }
            g_prev = g_density;
            p = if self.full_contact || g_cum == 0.0 {
                1.0
            } else {
                libm::erf(0.5 / g_cum.sqrt())
            };
            let s = self
                .gamma
                .map_or(1.0, |gamma| gamma + (1.0 - gamma) * p * p);
            let f = 0.5 * w * s * p * im * self.inv_stress;
            if k > 0 {
                mu += 0.5 * self.h * (f_prev + f);
            }
            f_prev = f;
            if let Some(d) = detail.as_deref_mut() {
                d.q_per_m.push(q);
                d.g.push(g_cum);
                d.p.push(p);
                d.dmu_dlnq.push(f);
            }
        }
        if let Some(d) = detail {
            d.mu = mu;
            d.contact_ratio = p;
        }
        PerssonPoint {
            velocity_m_s: v,
            mu,
            contact_ratio: p,
        }
    }
}

/// Persson's friction coefficient and contact ratio at each velocity (m/s).
///
/// All inputs are validated before any work: settings, the temperature
/// against the material's WLF limit, every velocity (> 0, finite) and the
/// spectrum values on the grid (finite, >= 0).
pub fn persson_mu(
    spectrum: &dyn IsotropicSpectrum,
    material: &Material,
    settings: &PerssonSettings,
    velocities_m_s: &[f64],
) -> Result<Vec<PerssonPoint>, PerssonError> {
    for (i, &v) in velocities_m_s.iter().enumerate() {
        check_velocity(&format!("velocities_m_s[{i}]"), v)?;
    }
    let prep = Prepared::new(spectrum, material, settings)?;
    Ok(velocities_m_s.iter().map(|&v| prep.run(v, None)).collect())
}

/// The q-resolved G(q), P(q) and d mu / d ln q at one velocity (m/s), with
/// the same mu and contact ratio as [`persson_mu`].
pub fn persson_detail(
    spectrum: &dyn IsotropicSpectrum,
    material: &Material,
    settings: &PerssonSettings,
    velocity_m_s: f64,
) -> Result<PerssonDetail, PerssonError> {
    check_velocity("velocity_m_s", velocity_m_s)?;
    let prep = Prepared::new(spectrum, material, settings)?;
    let mut detail = PerssonDetail {
        velocity_m_s,
        q_per_m: Vec::with_capacity(prep.q.len()),
        g: Vec::with_capacity(prep.q.len()),
        p: Vec::with_capacity(prep.q.len()),
        dmu_dlnq: Vec::with_capacity(prep.q.len()),
        mu: 0.0,
        contact_ratio: 1.0,
    };
    prep.run(velocity_m_s, Some(&mut detail));
    Ok(detail)
}

/// Most velocities [`log_velocities`] will produce.
pub const MAX_SWEEP_POINTS: usize = 100_000;

/// Log-spaced velocities from `v_min` to `v_max` (m/s, both included) with
/// `points_per_decade` intervals per decade (rounded up over the span), for
/// the dense sweep of the plot.
pub fn log_velocities(
    v_min: f64,
    v_max: f64,
    points_per_decade: usize,
) -> Result<Vec<f64>, PerssonError> {
    check_velocity("v_min", v_min)?;
    check_velocity("v_max", v_max)?;
    if v_max < v_min {
        return Err(invalid(
            "v_max",
            format!("must be >= v_min ({v_min} m/s), got {v_max}"),
        ));
    }
    if points_per_decade == 0 {
        return Err(invalid("points_per_decade", "must be >= 1, got 0"));
    }
    let decades = (v_max / v_min).log10();
    // 1e-9 keeps an exact whole number of decades from gaining a point to rounding.
    let n_f = (decades * points_per_decade as f64 - 1e-9).ceil().max(0.0);
    if n_f + 1.0 > MAX_SWEEP_POINTS as f64 {
        return Err(invalid(
            "points_per_decade",
            format!("the sweep would have {n_f:.0} points, at most {MAX_SWEEP_POINTS} allowed"),
        ));
    }
    let n = n_f as usize;
    Ok((0..=n)
        .map(|k| match k {
            0 => v_min,
            _ if k == n => v_max,
            _ => v_min * 10f64.powf(decades * k as f64 / n as f64),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::KELVIN_OFFSET;
    use crate::quadrature::gauss_legendre_on;
    use std::f64::consts::PI;

    fn c_to_k(t_c: f64) -> f64 {
        t_c + KELVIN_OFFSET
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    /// Gaussian ring: C2D = c0 / (sqrt(2 pi) s) exp(-(q - qs)^2 / (2 s^2)), so int C2D dq = c0.
    struct Ring {
        qs: f64,
        s: f64,
        c0: f64,
    }

    impl IsotropicSpectrum for Ring {
        fn c2d(&self, q: f64) -> f64 {
            let z = (q - self.qs) / self.s;
            self.c0 / ((2.0 * PI).sqrt() * self.s) * (-0.5 * z * z).exp()
        }
        fn q_range(&self) -> Option<(f64, f64)> {
            None
        }
    }

    /// Self-affine power law C2D = c_q0 (q/q0)^-(2(1+H)) on [q0, q1].
    struct PowerLaw {
        q0: f64,
        q1: f64,
        hurst: f64,
        c_q0: f64,
        scale: f64,
    }

    impl PowerLaw {
        /// Amplitude set so that the rms height over [q0, q1] is `rms_m`:
        /// <h^2> = 2 pi int q C2D dq = 2 pi c q0^2 (1 - (q1/q0)^-2H) / (2H).
        fn with_rms(q0: f64, q1: f64, hurst: f64, rms_m: f64) -> Self {
            let c_q0 = rms_m * rms_m * 2.0 * hurst
                / (2.0 * PI * q0 * q0 * (1.0 - (q1 / q0).powf(-2.0 * hurst)));
            Self {
                q0,
                q1,
                hurst,
                c_q0,
                scale: 1.0,
            }
        }
    }

    impl IsotropicSpectrum for PowerLaw {
        fn c2d(&self, q: f64) -> f64 {
            self.scale * self.c_q0 * (q / self.q0).powf(-2.0 * (1.0 + self.hurst))
        }
        fn q_range(&self) -> Option<(f64, f64)> {
            Some((self.q0, self.q1))
        }
    }

    /// A road-like texture: 1 mm rms between 63 rad/m (10 cm) and 8e4 rad/m (79 um).
    fn road() -> PowerLaw {
        PowerLaw::with_rms(63.0, 8e4, 0.8, 1e-3)
    }

    /// (A, B) of the collapsed ring: A = 4 int_0^{pi/2} cos(phi) Im E(qs v cos phi) dphi / ((1-nu^2) sigma0)
    /// and B = 4 int_0^{pi/2} |E(qs v cos phi)|^2 dphi / ((1-nu^2) sigma0)^2, with a 256-point rule.
    fn ring_factors(m: &Material, t_k: f64, sigma0: f64, qs: f64, v: f64) -> (f64, f64) {
        let (phi, w) = gauss_legendre_on(256, 0.0, FRAC_PI_2);
        let scale = (1.0 - m.poisson_ratio().powi(2)) * sigma0;
        let (mut a, mut b) = (0.0, 0.0);
        for (p, wi) in phi.iter().zip(&w) {
            let e = m.complex_modulus(qs * v * p.cos(), t_k);
            a += 4.0 * wi * p.cos() * e.im / scale;
            b += 4.0 * wi * e.norm_sqr() / (scale * scale);
        }
        (a, b)
    }

    fn ring_settings(ring: &Ring, width_sigmas: f64, t_k: f64, sigma0: f64) -> PerssonSettings {
        let mut s = PerssonSettings::new(
            t_k,
            sigma0,
            ring.qs - width_sigmas * ring.s,
            ring.qs + width_sigmas * ring.s,
        );
        // About 20 grid steps per ring sigma in ln q, so the trapezoid is spectrally exact.
        s.q_points_per_decade = (20.0 * std::f64::consts::LN_10 * ring.qs / ring.s).ceil() as usize;
        s
    }

    #[test]
    fn ring_spectrum_collapses_to_analytic_mu_in_full_contact() {
        let m = Material::builtin();
        let (t, sigma0) = (c_to_k(20.0), 0.2e6);
        let qs = 1e3;
        let ring = Ring {
            qs,
            s: 1e-3 * qs,
            c0: 1e-12,
        };
        // q0 = qs (1 - 0.01), q1 = qs (1 + 0.01): 10 ring sigmas either side.
        let mut settings = ring_settings(&ring, 10.0, t, sigma0);
        settings.full_contact = true;
        let velocities = [1e-3, 0.1, 1.0, 10.0, 100.0];
        for phi_points in [256, DEFAULT_PHI_POINTS] {
            settings.phi_points = phi_points;
            let got = persson_mu(&ring, &m, &settings, &velocities).unwrap();
            for p in &got {
                let (a, _) = ring_factors(&m, t, sigma0, qs, p.velocity_m_s);
                let expected = 0.5 * qs.powi(3) * ring.c0 * a;
                eprintln!(
                    "ring, full contact, {phi_points} phi nodes: v = {} m/s mu = {:.6e} analytic {:.6e} rel diff {:.2e}",
                    p.velocity_m_s, p.mu, expected, rel(p.mu, expected)
                );
                assert!(
                    rel(p.mu, expected) < 1e-3,
                    "v={}: {} vs {expected}",
                    p.velocity_m_s,
                    p.mu
                );
                assert_eq!(p.contact_ratio, 1.0);
            }
        }
    }

    #[test]
    fn ring_spectrum_contact_ratio_and_partial_contact_mu() {
        let m = Material::builtin();
        let (t, sigma0) = (c_to_k(20.0), 0.2e6);
        let qs = 1e3;
        // A narrower ring (1e-5 qs) so that A and B are constant across it to 1e-4.
        let mut ring = Ring {
            qs,
            s: 1e-5 * qs,
            c0: 1.0,
        };
        let v = 1.0;
        let (a, b) = ring_factors(&m, t, sigma0, qs, v);
        // Choose the amplitude for G(q1) = 1, where P(q1) = erf(1/2) and partial contact matters.
        ring.c0 = 8.0 / (qs.powi(3) * b);
        let g_final = 0.125 * qs.powi(3) * ring.c0 * b;
        let mut settings = ring_settings(&ring, 10.0, t, sigma0);
        settings.phi_points = 256;
        let d = persson_detail(&ring, &m, &settings, v).unwrap();
        assert!(
            rel(*d.g.last().unwrap(), g_final) < 1e-4,
            "{} vs {g_final}",
            d.g.last().unwrap()
        );
        let p_final = libm::erf(0.5 / g_final.sqrt());
        assert!(
            rel(d.contact_ratio, p_final) < 1e-4,
            "{} vs {p_final}",
            d.contact_ratio
        );
        // Across the ring G rises as g_final u, u from 0 to 1 with the same weight as the
        // friction integrand, so mu = 1/2 qs^3 C0 A int_0^1 erf(1/(2 sqrt(g_final u))) du;
        // u = t^2 removes the square-root behaviour at 0.
        let (tn, tw) = gauss_legendre_on(256, 0.0, 1.0);
        let mean_p: f64 = tn
            .iter()
            .zip(&tw)
            .map(|(x, w)| w * 2.0 * x * libm::erf(0.5 / (g_final.sqrt() * x)))
            .sum();
        let expected = 0.5 * qs.powi(3) * ring.c0 * a * mean_p;
        eprintln!(
            "ring, partial contact: P(q1) = {:.6} (erf(1/2) = {p_final:.6}), mean P = {mean_p:.6}, mu = {:.6e} analytic {:.6e}",
            d.contact_ratio, d.mu, expected
        );
        assert!(rel(d.mu, expected) < 1e-3, "{} vs {expected}", d.mu);
        // persson_mu gives the same numbers as the detail.
        let p = persson_mu(&ring, &m, &settings, &[v]).unwrap()[0];
        assert_eq!(p.mu, d.mu);
        assert_eq!(p.contact_ratio, d.contact_ratio);
    }

    #[test]
    fn detail_grid_and_integral_are_consistent() {
        let m = Material::builtin();
        let s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
        let d = persson_detail(&road(), &m, &s, 1.0).unwrap();
        let n = d.q_per_m.len();
        // ceil(log10(8e4/63) * 40) intervals.
        let intervals = ((8e4f64 / 63.0).log10() * 40.0).ceil() as usize;
        assert_eq!(n, intervals + 1);
        assert_eq!(d.q_per_m[0], 63.0);
        assert_eq!(d.q_per_m[n - 1], 8e4);
        assert_eq!(d.g[0], 0.0);
        assert_eq!(d.p[0], 1.0);
        assert!(d.g.windows(2).all(|w| w[1] >= w[0]), "G is cumulative");
        assert!(d.p.windows(2).all(|w| w[1] <= w[0]), "P falls with q");
        assert_eq!(d.contact_ratio, d.p[n - 1]);
        let h = (8e4f64 / 63.0).ln() / intervals as f64;
        let trapezoid: f64 = d.dmu_dlnq.windows(2).map(|w| 0.5 * h * (w[0] + w[1])).sum();
        assert!(rel(trapezoid, d.mu) < 1e-12);
        assert!(d.mu > 0.0 && d.contact_ratio > 0.0 && d.contact_ratio < 1.0);
    }

    #[test]
    fn vanishing_roughness_gives_full_contact() {
        let m = Material::builtin();
        let mut spectrum = road();
        spectrum.scale = 1e-20;
        let s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
        for p in persson_mu(&spectrum, &m, &s, &[0.01, 1.0, 30.0]).unwrap() {
            assert!(p.contact_ratio > 1.0 - 1e-6, "{p:?}");
            assert!(p.mu >= 0.0);
        }
    }

    #[test]
    fn full_contact_mu_scales_inversely_with_pressure() {
        let m = Material::builtin();
        let mut s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
        s.full_contact = true;
        let v = [0.01, 1.0, 10.0];
        let low = persson_mu(&road(), &m, &s, &v).unwrap();
        s.pressure_pa *= 2.0;
        let high = persson_mu(&road(), &m, &s, &v).unwrap();
        for (a, b) in low.iter().zip(&high) {
            assert!(rel(b.mu, 0.5 * a.mu) < 1e-12, "{a:?} {b:?}");
        }
    }

    #[test]
    fn higher_pressure_raises_contact_ratio() {
        let m = Material::builtin();
        let mut s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
        let v = [0.01, 1.0, 10.0];
        let low = persson_mu(&road(), &m, &s, &v).unwrap();
        s.pressure_pa = 0.4e6;
        let high = persson_mu(&road(), &m, &s, &v).unwrap();
        for (a, b) in low.iter().zip(&high) {
            eprintln!(
                "road, v = {} m/s: P(q1) = {:.4e} at 0.2 MPa, {:.4e} at 0.4 MPa",
                a.velocity_m_s, a.contact_ratio, b.contact_ratio
            );
            assert!(b.contact_ratio > a.contact_ratio, "{a:?} {b:?}");
            // In the small-contact limit P ~ 1/sqrt(pi G) ~ sigma0: doubling sigma0 can at most double P.
            assert!(b.contact_ratio <= 2.0 * a.contact_ratio * (1.0 + 1e-9));
        }
    }

    #[test]
    fn converges_on_power_law_road_spectrum() {
        let m = Material::builtin();
        let base = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
        let v = [0.01, 1.0, 10.0];
        let mu_of = |q_ppd: usize, phi: usize| {
            let mut s = base.clone();
            s.q_points_per_decade = q_ppd;
            s.phi_points = phi;
            persson_mu(&road(), &m, &s, &v).unwrap()
        };
        let coarse = mu_of(40, 32);
        let fine_q = mu_of(80, 32);
        let fine_phi = mu_of(40, 64);
        let fine = mu_of(80, 64);
        for k in 0..v.len() {
            let d_both = 100.0 * (fine[k].mu - coarse[k].mu) / coarse[k].mu;
            let d_q = 100.0 * (fine_q[k].mu - coarse[k].mu) / coarse[k].mu;
            let d_phi = 100.0 * (fine_phi[k].mu - coarse[k].mu) / coarse[k].mu;
            let d_p =
                100.0 * (fine[k].contact_ratio - coarse[k].contact_ratio) / coarse[k].contact_ratio;
            eprintln!(
                "road power law H=0.8, 1 mm rms, 20 degC, 0.2 MPa, v = {} m/s: mu = {:.5} (40/decade, 32 phi), \
                 {:.5} (80, 64); change {d_both:+.4} % (q only {d_q:+.4} %, phi only {d_phi:+.4} %); \
                 P(q1) = {:.4e}, change {d_p:+.4} %",
                v[k], coarse[k].mu, fine[k].mu, coarse[k].contact_ratio
            );
            assert!(d_both.abs() < 0.5, "v = {}: {d_both} %", v[k]);
            assert!(d_q.abs() < 0.5 && d_phi.abs() < 0.5);
        }
    }

    #[test]
    fn s_correction_and_strain_options() {
        let m = Material::builtin();
        let base = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
        let v = [1.0];
        let plain = persson_mu(&road(), &m, &base, &v).unwrap()[0];
        // gamma = 1 makes S = 1: identical to no correction.
        let mut s = base.clone();
        s.s_correction_gamma = Some(1.0);
        assert_eq!(persson_mu(&road(), &m, &s, &v).unwrap()[0], plain);
        // gamma = 0.5 gives S = 0.5 + 0.5 P^2 <= 1: lower mu, same contact (S is not in G).
        s.s_correction_gamma = Some(DEFAULT_S_CORRECTION_GAMMA);
        let corrected = persson_mu(&road(), &m, &s, &v).unwrap()[0];
        assert!(corrected.mu < plain.mu && corrected.mu >= 0.5 * plain.mu);
        assert_eq!(corrected.contact_ratio, plain.contact_ratio);
        // Zero strain amplitude changes nothing (s' = s'' = 1).
        let mut s = base.clone();
        s.strain_amplitude = Some(0.0);
        assert_eq!(persson_mu(&road(), &m, &s, &v).unwrap()[0], plain);
        // At eps_c (s' = 0.75, s'' = 1.4) in full contact mu scales with s'' exactly.
        let mut s = base.clone();
        s.full_contact = true;
        let full = persson_mu(&road(), &m, &s, &v).unwrap()[0];
        s.strain_amplitude = Some(0.03);
        let strained = persson_mu(&road(), &m, &s, &v).unwrap()[0];
        assert!(
            rel(strained.mu, 1.4 * full.mu) < 1e-12,
            "{strained:?} {full:?}"
        );
    }

    #[test]
    fn validation_errors_name_the_field() {
        let m = Material::builtin();
        let sp = road();
        let ok = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
        let field_of = |s: &PerssonSettings, v: &[f64]| match persson_mu(&sp, &m, s, v) {
            Err(PerssonError::Invalid { field, .. }) => field,
            Err(PerssonError::Material(e)) => format!("material: {e}"),
            other => panic!("unexpected {other:?}"),
        };
        assert_eq!(field_of(&ok, &[1.0, 0.0]), "velocities_m_s[1]");
        assert_eq!(field_of(&ok, &[-1.0]), "velocities_m_s[0]");
        assert_eq!(field_of(&ok, &[f64::NAN]), "velocities_m_s[0]");
        assert_eq!(field_of(&ok, &[f64::INFINITY]), "velocities_m_s[0]");
        type Edit = fn(&mut PerssonSettings);
        let edits: Vec<(Edit, &str)> = vec![
            (|s| s.pressure_pa = 0.0, "pressure_pa"),
            (|s| s.pressure_pa = -1.0, "pressure_pa"),
            (|s| s.q0_per_m = 0.0, "q0_per_m"),
            (|s| s.q1_per_m = 63.0, "q1_per_m"),
            (|s| s.q1_per_m = f64::INFINITY, "q1_per_m"),
            (|s| s.q_points_per_decade = 19, "q_points_per_decade"),
            (
                |s| s.q_points_per_decade = 10_000_000,
                "q_points_per_decade",
            ),
            (|s| s.phi_points = 4, "phi_points"),
            (|s| s.s_correction_gamma = Some(1.5), "s_correction_gamma"),
            (|s| s.strain_amplitude = Some(-0.1), "strain_amplitude"),
            (|s| s.temperature_k = f64::NAN, "temperature_k"),
        ];
        for (edit, field) in edits {
            let mut s = ok.clone();
            edit(&mut s);
            assert_eq!(field_of(&s, &[1.0]), field);
        }
        let msg = persson_mu(
            &sp,
            &m,
            &PerssonSettings {
                pressure_pa: 0.0,
                ..ok.clone()
            },
            &[1.0],
        )
        .unwrap_err()
        .to_string();
        assert_eq!(msg, "pressure_pa: must be > 0 Pa and finite, got 0");
        let mut cold = ok.clone();
        cold.temperature_k = c_to_k(-90.0);
        let msg = persson_mu(&sp, &m, &cold, &[1.0]).unwrap_err().to_string();
        assert!(msg.contains("above -81.6 degC"), "{msg}");
        assert!(matches!(
            persson_detail(&sp, &m, &ok, 0.0),
            Err(PerssonError::Invalid { .. })
        ));

        struct Broken;
        impl IsotropicSpectrum for Broken {
            fn c2d(&self, q: f64) -> f64 {
                if q > 1e3 {
                    f64::NAN
                } else {
                    1e-12
                }
            }
            fn q_range(&self) -> Option<(f64, f64)> {
                None
            }
        }
        assert!(matches!(
            persson_mu(&Broken, &m, &ok, &[1.0]),
            Err(PerssonError::BadSpectrum { .. })
        ));
        assert_eq!(persson_mu(&sp, &m, &ok, &[]).unwrap(), vec![]);
    }

    #[test]
    fn log_velocity_sweep() {
        let v = log_velocities(0.01, 100.0, 10).unwrap();
        assert_eq!(v.len(), 41);
        assert_eq!(v[0], 0.01);
        assert_eq!(v[40], 100.0);
        assert!(rel(v[20], 1.0) < 1e-12);
        for w in v.windows(2) {
            assert!(rel(w[1] / w[0], 10f64.powf(0.1)) < 1e-12);
        }
        assert_eq!(log_velocities(3.0, 3.0, 10).unwrap(), vec![3.0]);
        assert!(log_velocities(0.0, 1.0, 10).is_err());
        assert!(log_velocities(2.0, 1.0, 10).is_err());
        assert!(log_velocities(1.0, 2.0, 0).is_err());
        assert!(log_velocities(1e-300, 1e300, 1000).is_err());
    }
}
