//! Williams-Landel-Ferry time-temperature shift (MODEL.md 2.2).

/// Offset between degrees Celsius and kelvin.
pub const KELVIN_OFFSET: f64 = 273.15;

/// A validated WLF shift: `log10 a_T = -C1 (T - T_ref) / (C2 + T - T_ref)`.
///
/// Relaxation times scale as `tau_i(T) = a_T tau_i`, so `a_T > 1` below
/// `T_ref` (slower, stiffer rubber) and `a_T < 1` above it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wlf {
    c1: f64,
    c2_k: f64,
    t_ref_k: f64,
}

impl Wlf {
    /// Builds the shift from already validated constants: `c1` (dimensionless,
    /// finite), `c2_k` (K, > 0) and the reference temperature `t_ref_k` (K).
    pub(crate) fn new_unchecked(c1: f64, c2_k: f64, t_ref_k: f64) -> Self {
        Self { c1, c2_k, t_ref_k }
    }

    /// The constant C1 (dimensionless).
    pub fn c1(&self) -> f64 {
        self.c1
    }

    /// The constant C2, in K.
    pub fn c2_k(&self) -> f64 {
        self.c2_k
    }

    /// The reference temperature, in K (where `a_T = 1`).
    pub fn t_ref_k(&self) -> f64 {
        self.t_ref_k
    }

    /// The singular temperature `T_ref - C2`, in K: the shift is defined only
    /// strictly above it.
    pub fn singular_temperature_k(&self) -> f64 {
        self.t_ref_k - self.c2_k
    }

    /// `log10 a_T` at temperature `t_k` (K).
    ///
    /// At or below the singular temperature the formula has no physical
    /// meaning (its sign flips); this returns `+inf` there (infinitely slow,
    /// glassy rubber) so that a caller who skipped
    /// [`crate::material::Material::check_temperature_range`] gets the glassy limit
    /// rather than a silently wrong soft one.
    pub fn log10_shift(&self, t_k: f64) -> f64 {
        let dt = t_k - self.t_ref_k;
        if dt == 0.0 {
            // Exactly 0 (not -0 * c1 / c2 rounding): a_T(T_ref) = 1 is a contract.
            return 0.0;
        }
        let denom = self.c2_k + dt;
        if denom <= 0.0 {
            return f64::INFINITY;
        }
        -self.c1 * dt / denom
    }

    /// The shift factor `a_T = 10^(log10 a_T)` at `t_k` (K); dimensionless.
    pub fn shift(&self, t_k: f64) -> f64 {
        10f64.powf(self.log10_shift(t_k))
    }
}
