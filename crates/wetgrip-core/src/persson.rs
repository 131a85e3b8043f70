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
mod tests;
