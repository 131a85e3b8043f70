//! Prony series (generalized Maxwell model) in the frequency domain
//! (MODEL.md 2.1).

use num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// One Maxwell arm of the Prony series: spring modulus `e_pa` (Pa) in series
/// with a damper of relaxation time `tau_s` (s) at the reference temperature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PronyTerm {
    /// Arm modulus E_i, in Pa (>= 0).
    pub e_pa: f64,
    /// Relaxation time tau_i at the WLF reference temperature, in s (> 0).
    pub tau_s: f64,
}

/// `(x^2/(1+x^2), x/(1+x^2))`: the real and imaginary parts of
/// `i x / (1 + i x)`.
///
/// Relaxation times span 20 decades, so `x = w tau a_T` routinely reaches
/// 1e30 and more; the form in `1/x` keeps `x^2` from overflowing into
/// `inf / inf`.
#[inline]
pub(crate) fn maxwell_parts(x: f64) -> (f64, f64) {
    if x.abs() <= 1.0 {
        let d = 1.0 + x * x;
        (x * x / d, x / d)
    } else {
        let y = 1.0 / x;
        let d = 1.0 + y * y;
        (1.0 / d, y / d)
    }
}

/// The Prony series at one fixed temperature: relaxation times already
/// multiplied by `a_T`, so evaluating `E*(w)` costs one pass over the terms
/// and no allocation. Built by [`crate::material::Material::at_temperature`].
#[derive(Debug, Clone, PartialEq)]
pub struct IsothermalModulus {
    e0_pa: f64,
    /// `(E_i in Pa, a_T tau_i in s)`.
    arms: Vec<(f64, f64)>,
    storage_factor: f64,
    loss_factor: f64,
}

impl IsothermalModulus {
    /// `e0_pa` in Pa, the arms as `(E_i in Pa, shifted tau_i in s)`.
    pub(crate) fn new(e0_pa: f64, arms: Vec<(f64, f64)>) -> Self {
        Self {
            e0_pa,
            arms,
            storage_factor: 1.0,
            loss_factor: 1.0,
        }
    }

    /// The same modulus with storage and loss parts scaled by the Kraus
    /// factors `s'` and `s''` (dimensionless):
    /// `E*_eff = s' E' + i s'' E''`.
    pub(crate) fn with_factors(mut self, storage_factor: f64, loss_factor: f64) -> Self {
        self.storage_factor = storage_factor;
        self.loss_factor = loss_factor;
        self
    }

    /// Complex modulus `E*(w)` in Pa at angular frequency `omega_rad_s`
    /// (rad/s); negative frequencies give the complex conjugate.
    #[inline]
    pub fn complex_modulus(&self, omega_rad_s: f64) -> Complex64 {
        let mut re = self.e0_pa;
        let mut im = 0.0;
        if omega_rad_s != 0.0 {
            for &(e, tau) in &self.arms {
                let (r, i) = maxwell_parts(omega_rad_s * tau);
                re += e * r;
                im += e * i;
            }
        }
        Complex64::new(self.storage_factor * re, self.loss_factor * im)
    }

    /// Storage and loss factors applied, `(s', s'')` (1, 1 without strain).
    pub fn factors(&self) -> (f64, f64) {
        (self.storage_factor, self.loss_factor)
    }
}
