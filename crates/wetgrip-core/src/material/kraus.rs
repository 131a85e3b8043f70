//! Kraus model of the Payne effect: strain-amplitude factors on the modulus
//! (MODEL.md 2.3).

/// Validated Kraus parameters.
///
/// With `x = (|eps| / eps_c)^m`:
/// `s'(eps) = r' + (1 - r') / (1 + x^2)` and
/// `s''(eps) = 1 + 2 (p - 1) x / (1 + x^2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kraus {
    eps_c: f64,
    m: f64,
    storage_ratio: f64,
    loss_peak_ratio: f64,
}

impl Kraus {
    /// Builds from already validated parameters (see
    /// [`crate::material::Material::from_doc`] for the rules).
    pub(crate) fn new_unchecked(
        eps_c: f64,
        m: f64,
        storage_ratio: f64,
        loss_peak_ratio: f64,
    ) -> Self {
        Self {
            eps_c,
            m,
            storage_ratio,
            loss_peak_ratio,
        }
    }

    /// Characteristic strain `eps_c` (dimensionless, > 0).
    pub fn eps_c(&self) -> f64 {
        self.eps_c
    }

    /// Exponent `m` (dimensionless, > 0).
    pub fn m(&self) -> f64 {
        self.m
    }

    /// `r' = E'_inf / E'_0`, the large-strain storage ratio, in (0, 1].
    pub fn storage_ratio(&self) -> f64 {
        self.storage_ratio
    }

    /// `p = E''_max / E''_inf`, the loss peak ratio, >= 1.
    pub fn loss_peak_ratio(&self) -> f64 {
        self.loss_peak_ratio
    }

    /// Returns `(1 / (1 + x^2), x / (1 + x^2))` for `x = (|eps|/eps_c)^m`,
    /// written so that huge `x` (or infinite strain) neither overflows nor
    /// produces `inf / inf`.
    fn rational_parts(&self, eps: f64) -> (f64, f64) {
        let x = (eps.abs() / self.eps_c).powf(self.m);
        if x <= 1.0 {
            let d = 1.0 + x * x;
            (1.0 / d, x / d)
        } else {
            let y = 1.0 / x;
            let d = 1.0 + y * y;
            (y * y / d, y / d)
        }
    }

    /// Storage factor `s'(eps)` at strain amplitude `eps` (dimensionless):
    /// 1 at zero strain, falling to `r'` at large strain.
    pub fn storage_factor(&self, eps: f64) -> f64 {
        let (a, _) = self.rational_parts(eps);
        self.storage_ratio + (1.0 - self.storage_ratio) * a
    }

    /// Loss factor `s''(eps)` at strain amplitude `eps` (dimensionless):
    /// 1 at zero and at infinite strain, `p` at `eps = eps_c`.
    pub fn loss_factor(&self, eps: f64) -> f64 {
        let (_, b) = self.rational_parts(eps);
        1.0 + 2.0 * (self.loss_peak_ratio - 1.0) * b
    }
}
