//! The rubber: Prony series, WLF time-temperature shift and Kraus strain
//! factors (MODEL.md 2).
//!
//! [`MaterialDoc`] is the JSON document as users write it (document units,
//! e.g. `t_ref_c` in degC); [`Material`] is its validated form, whose physics
//! methods take SI arguments (rad/s, K, Pa).

mod kraus;
mod prony;
mod wlf;

pub use kraus::Kraus;
pub use prony::{IsothermalModulus, PronyTerm};
pub use wlf::{Wlf, KELVIN_OFFSET};

use num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// Most Prony terms accepted: a few per decade over 20 decades is already
/// generous, and every term costs a state per element in the chain.
pub const MAX_PRONY_TERMS: usize = 64;

/// The material document (JSON), field for field as
/// `data/materials/tread-default.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialDoc {
    /// Short name of the compound.
    pub name: String,
    /// Free-text description.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The Prony series at the WLF reference temperature.
    pub prony: PronyDoc,
    /// The WLF shift constants.
    pub wlf: WlfDoc,
    /// Kraus (Payne effect) parameters; absent for a strain-independent material.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kraus: Option<KrausDoc>,
    /// Poisson ratio nu (dimensionless, 0 <= nu <= 0.5; 0.5 is incompressible).
    pub poisson_ratio: f64,
    /// Density, in kg/m^3 (> 0).
    pub density_kg_m3: f64,
    /// Specific heat capacity, in J/(kg K) (> 0).
    pub specific_heat_j_kg_k: f64,
    /// Thermal conductivity, in W/(m K) (> 0).
    pub conductivity_w_m_k: f64,
    /// The temperatures the compound's data hold for, `[min, max]` in degC
    /// (absent: [`DEFAULT_TEMPERATURE_RANGE_C`], raised to 1 K above the WLF
    /// singularity when that is higher). A job's start temperature and its
    /// flash temperatures must stay inside.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature_range_c: Option<[f64; 2]>,
}

/// The rubber's temperature range of a document that gives none, degC: a
/// tread compound is glassy below about -50 degC, and above 300 degC it
/// decomposes (a flash temperature of 200 degC on a sharp asperity is
/// what the flash-layer model gives a 300-ERE chain at 10 m/s).
pub const DEFAULT_TEMPERATURE_RANGE_C: [f64; 2] = [-50.0, 300.0];

/// The Prony series part of a [`MaterialDoc`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PronyDoc {
    /// Equilibrium (rubbery) modulus E0, in Pa (> 0).
    pub e0_pa: f64,
    /// The Maxwell arms, 1 to 64 of them.
    pub terms: Vec<PronyTerm>,
}

/// The WLF part of a [`MaterialDoc`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WlfDoc {
    /// C1 (dimensionless, finite).
    pub c1: f64,
    /// C2, in K (> 0).
    pub c2_k: f64,
    /// Reference temperature, in degC: the Prony relaxation times hold here.
    pub t_ref_c: f64,
}

/// The Kraus part of a [`MaterialDoc`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KrausDoc {
    /// Characteristic strain eps_c (dimensionless, > 0).
    pub eps_c: f64,
    /// Exponent m (dimensionless, > 0).
    pub m: f64,
    /// r' = E'_inf / E'_0 (dimensionless, 0 < r' <= 1).
    pub storage_ratio: f64,
    /// p = E''_max / E''_inf (dimensionless, >= 1).
    pub loss_peak_ratio: f64,
}

/// Why a material document or a condition on it was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MaterialError {
    /// A field breaks a rule; `field` is its path in the document, e.g.
    /// `prony.terms[3].tau_s`.
    #[error("{field}: {message}")]
    Invalid {
        /// Path of the offending field in the document.
        field: String,
        /// What is wrong, with the value found.
        message: String,
    },
    /// The document is not valid JSON or does not have the expected shape
    /// (including unknown fields). `message` is the parser's and already
    /// names the position.
    #[error("material JSON: {message}")]
    Json {
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A temperature at or below the WLF singularity `T_ref - C2`.
    #[error(
        "{field}: {} degC is at or below the WLF singularity of this material \
         (C2 + T - T_ref must be > 0): the temperature must be above {} degC",
        tidy(.temperature_c),
        tidy(.limit_c)
    )]
    TemperatureBelowWlfLimit {
        /// Which temperature (e.g. `temperature`, `temperature_min`).
        field: String,
        /// The offending temperature, in degC.
        temperature_c: f64,
        /// The singular temperature `T_ref - C2`, in degC; allowed are
        /// temperatures strictly above it.
        limit_c: f64,
    },
    /// A temperature outside the rubber's range (the document's
    /// `temperature_range_c`).
    #[error(
        "{field}: {} degC is outside this material's temperature range, {} to {} degC",
        tidy(.temperature_c),
        tidy(.min_c),
        tidy(.max_c)
    )]
    TemperatureOutOfRange {
        /// Which temperature (`temperature_c`, or the flash temperature).
        field: String,
        /// The offending temperature, in degC.
        temperature_c: f64,
        /// The range's lower end, degC.
        min_c: f64,
        /// Its upper end, degC.
        max_c: f64,
    },
}

impl From<serde_json::Error> for MaterialError {
    fn from(e: serde_json::Error) -> Self {
        MaterialError::Json {
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        }
    }
}

/// Rounds to 1e-6 for messages: kelvin-to-Celsius conversion leaves
/// representation noise (e.g. -81.60000000000002) that users should not see.
/// Most characters of a name (a material's, a profile's).
pub const MAX_NAME_CHARS: usize = 200;
/// Most characters of a material's description.
pub const MAX_DESCRIPTION_CHARS: usize = 10_000;

/// Checks a name or free text: `min..=max` characters, no control
/// characters (a NUL made an invalid SVG), line breaks and tabs only where
/// `multiline`.
pub fn check_text(
    field: &str,
    text: &str,
    min: usize,
    max: usize,
    multiline: bool,
) -> Result<(), MaterialError> {
    let n = text.chars().count();
    if n < min || n > max {
        return Err(invalid(
            field,
            format!("must be {min} to {max} characters, got {n}"),
        ));
    }
    if let Some((i, c)) = text
        .chars()
        .enumerate()
        .find(|&(_, c)| c.is_control() && !(multiline && matches!(c, '\n' | '\t' | '\r')))
    {
        return Err(invalid(
            field,
            format!(
                "must not contain control characters; character {} is U+{:04X}",
                i + 1,
                c as u32
            ),
        ));
    }
    Ok(())
}

fn tidy(v: &f64) -> f64 {
    (v * 1e6).round() / 1e6
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> MaterialError {
    MaterialError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

fn require_positive(field: &str, v: f64) -> Result<(), MaterialError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be > 0 and finite, got {v}")))
    }
}

/// One point of a master curve: the modulus at one frequency and temperature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MasterCurvePoint {
    /// Frequency f, in Hz.
    pub frequency_hz: f64,
    /// Angular frequency w = 2 pi f, in rad/s.
    pub omega_rad_s: f64,
    /// Storage modulus E', in Pa.
    pub storage_pa: f64,
    /// Loss modulus E'', in Pa.
    pub loss_pa: f64,
    /// Loss tangent E''/E' (dimensionless).
    pub tan_delta: f64,
}

/// A validated rubber material. Physics methods take SI units: angular
/// frequency in rad/s, temperature in K, strain dimensionless; moduli in Pa.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    doc: MaterialDoc,
    wlf: Wlf,
    kraus: Option<Kraus>,
}

/// The default tread compound document (MODEL.md 2.4).
const BUILTIN_JSON: &str = include_str!("../../../../data/materials/tread-default.json");

impl Material {
    /// Validates a document. Errors name the field path and the rule broken,
    /// e.g. `prony.terms[3].tau_s: must be > 0 and finite, got 0`.
    pub fn from_doc(doc: MaterialDoc) -> Result<Material, MaterialError> {
        check_text("name", &doc.name, 1, MAX_NAME_CHARS, false)?;
        if let Some(d) = &doc.description {
            check_text("description", d, 0, MAX_DESCRIPTION_CHARS, true)?;
        }
        require_positive("prony.e0_pa", doc.prony.e0_pa)?;
        let n = doc.prony.terms.len();
        if n == 0 || n > MAX_PRONY_TERMS {
            return Err(invalid(
                "prony.terms",
                format!("must have 1 to {MAX_PRONY_TERMS} terms, got {n}"),
            ));
        }
        for (i, t) in doc.prony.terms.iter().enumerate() {
            if !(t.e_pa.is_finite() && t.e_pa >= 0.0) {
                return Err(invalid(
                    format!("prony.terms[{i}].e_pa"),
                    format!("must be >= 0 and finite, got {}", t.e_pa),
                ));
            }
            require_positive(&format!("prony.terms[{i}].tau_s"), t.tau_s)?;
        }

        let w = &doc.wlf;
        if !w.c1.is_finite() {
            return Err(invalid("wlf.c1", format!("must be finite, got {}", w.c1)));
        }
        require_positive("wlf.c2_k", w.c2_k)?;
        if !(w.t_ref_c.is_finite() && w.t_ref_c > -KELVIN_OFFSET) {
            return Err(invalid(
                "wlf.t_ref_c",
                format!(
                    "must be finite and above {} degC, got {}",
                    -KELVIN_OFFSET, w.t_ref_c
                ),
            ));
        }
        let wlf = Wlf::new_unchecked(w.c1, w.c2_k, w.t_ref_c + KELVIN_OFFSET);

        let kraus = match &doc.kraus {
            None => None,
            Some(k) => {
                require_positive("kraus.eps_c", k.eps_c)?;
                require_positive("kraus.m", k.m)?;
                if !(k.storage_ratio.is_finite() && k.storage_ratio > 0.0 && k.storage_ratio <= 1.0)
                {
                    return Err(invalid(
                        "kraus.storage_ratio",
                        format!("must be in (0, 1], got {}", k.storage_ratio),
                    ));
                }
                if !(k.loss_peak_ratio.is_finite() && k.loss_peak_ratio >= 1.0) {
                    return Err(invalid(
                        "kraus.loss_peak_ratio",
                        format!("must be >= 1 and finite, got {}", k.loss_peak_ratio),
                    ));
                }
                Some(Kraus::new_unchecked(
                    k.eps_c,
                    k.m,
                    k.storage_ratio,
                    k.loss_peak_ratio,
                ))
            }
        };

        let nu = doc.poisson_ratio;
        if !(nu.is_finite() && (0.0..=0.5).contains(&nu)) {
            return Err(invalid(
                "poisson_ratio",
                format!("must be in [0, 0.5], got {nu}"),
            ));
        }
        require_positive("density_kg_m3", doc.density_kg_m3)?;
        require_positive("specific_heat_j_kg_k", doc.specific_heat_j_kg_k)?;
        require_positive("conductivity_w_m_k", doc.conductivity_w_m_k)?;
        if let Some([lo, hi]) = doc.temperature_range_c {
            let wlf_limit = w.t_ref_c - w.c2_k;
            if !(lo.is_finite() && hi.is_finite() && lo < hi && lo > wlf_limit && hi <= 1000.0) {
                return Err(invalid(
                    "temperature_range_c",
                    format!(
                        "must be [min, max] degC with {} < min < max <= 1000 (above the WLF singularity), got [{lo}, {hi}]",
                        tidy(&wlf_limit)
                    ),
                ));
            }
        }

        Ok(Material { doc, wlf, kraus })
    }

    /// Parses and validates a JSON material document.
    pub fn from_json_str(json: &str) -> Result<Material, MaterialError> {
        let doc: MaterialDoc = serde_json::from_str(json)?;
        Material::from_doc(doc)
    }

    /// The default tread compound of MODEL.md 2.4
    /// (`data/materials/tread-default.json`, compiled in).
    pub fn builtin() -> Material {
        // The document is compiled in and covered by a test, so this cannot
        // fail at run time.
        Material::from_json_str(BUILTIN_JSON).expect("built-in material document is valid")
    }

    /// The document this material was built from.
    pub fn doc(&self) -> &MaterialDoc {
        &self.doc
    }

    /// The material's name.
    pub fn name(&self) -> &str {
        &self.doc.name
    }

    /// The Prony arms at the reference temperature (`e_pa` in Pa, `tau_s` in s).
    /// At temperature T the relaxation times are `wlf_shift(T) * tau_s`.
    pub fn terms(&self) -> &[PronyTerm] {
        &self.doc.prony.terms
    }

    /// Equilibrium (rubbery, w -> 0) modulus E0, in Pa.
    pub fn equilibrium_modulus(&self) -> f64 {
        self.doc.prony.e0_pa
    }

    /// Glassy (instantaneous, w -> inf) modulus E0 + sum E_i, in Pa.
    pub fn glassy_modulus(&self) -> f64 {
        self.doc.prony.e0_pa + self.terms().iter().map(|t| t.e_pa).sum::<f64>()
    }

    /// Poisson ratio (dimensionless).
    pub fn poisson_ratio(&self) -> f64 {
        self.doc.poisson_ratio
    }

    /// Density, in kg/m^3.
    pub fn density_kg_m3(&self) -> f64 {
        self.doc.density_kg_m3
    }

    /// Specific heat capacity, in J/(kg K).
    pub fn specific_heat_j_kg_k(&self) -> f64 {
        self.doc.specific_heat_j_kg_k
    }

    /// Thermal conductivity, in W/(m K).
    pub fn conductivity_w_m_k(&self) -> f64 {
        self.doc.conductivity_w_m_k
    }

    /// The WLF shift.
    pub fn wlf(&self) -> &Wlf {
        &self.wlf
    }

    /// The Kraus parameters, if the material is strain-dependent.
    pub fn kraus(&self) -> Option<&Kraus> {
        self.kraus.as_ref()
    }

    /// Checks that the WLF shift is defined on `[t_min_k, t_max_k]` (K):
    /// every temperature must be finite and strictly above `T_ref - C2`.
    /// The error names the lowest allowed temperature in degC.
    pub fn check_temperature_range(&self, t_min_k: f64, t_max_k: f64) -> Result<(), MaterialError> {
        for (field, t) in [("temperature_min", t_min_k), ("temperature_max", t_max_k)] {
            if !t.is_finite() {
                return Err(invalid(field, format!("must be finite, got {t} K")));
            }
        }
        if t_max_k < t_min_k {
            return Err(invalid(
                "temperature_max",
                format!("must be >= temperature_min ({t_min_k} K), got {t_max_k} K"),
            ));
        }
        // The condition is C2 + T - T_ref > 0, evaluated as written so that the
        // boundary decision agrees with `Wlf::log10_shift`.
        if self.wlf.c2_k() + (t_min_k - self.wlf.t_ref_k()) <= 0.0 {
            let field = if t_min_k == t_max_k {
                "temperature"
            } else {
                "temperature_min"
            };
            return Err(MaterialError::TemperatureBelowWlfLimit {
                field: field.to_string(),
                temperature_c: t_min_k - KELVIN_OFFSET,
                // From the document's own numbers, so the limit reads as the user wrote them.
                limit_c: self.doc.wlf.t_ref_c - self.doc.wlf.c2_k,
            });
        }
        Ok(())
    }

    /// The rubber's temperature range, K: the document's
    /// `temperature_range_c`, or [`DEFAULT_TEMPERATURE_RANGE_C`] kept 1 K
    /// above the WLF singularity.
    pub fn temperature_range_k(&self) -> (f64, f64) {
        let [lo, hi] = self.doc.temperature_range_c.unwrap_or_else(|| {
            let floor = self.doc.wlf.t_ref_c - self.doc.wlf.c2_k + 1.0;
            let [lo, hi] = DEFAULT_TEMPERATURE_RANGE_C;
            [lo.max(floor), hi.max(floor + 1.0)]
        });
        (lo + KELVIN_OFFSET, hi + KELVIN_OFFSET)
    }

    /// Checks that `t_k` (K) is inside the rubber's range
    /// ([`Material::temperature_range_k`]); `field` names it in the error.
    pub fn check_rubber_range(&self, field: &str, t_k: f64) -> Result<(), MaterialError> {
        let (lo, hi) = self.temperature_range_k();
        if t_k.is_finite() && t_k >= lo && t_k <= hi {
            return Ok(());
        }
        Err(MaterialError::TemperatureOutOfRange {
            field: field.to_string(),
            temperature_c: t_k - KELVIN_OFFSET,
            min_c: lo - KELVIN_OFFSET,
            max_c: hi - KELVIN_OFFSET,
        })
    }

    /// `log10 a_T` at `t_k` (K); 0 at the reference temperature. `+inf` at or
    /// below the WLF singularity (see [`Material::check_temperature_range`]).
    pub fn wlf_log10_shift(&self, t_k: f64) -> f64 {
        self.wlf.log10_shift(t_k)
    }

    /// The shift factor a_T at `t_k` (K), dimensionless: tau_i(T) = a_T tau_i,
    /// a_T(T_ref) = 1.
    pub fn wlf_shift(&self, t_k: f64) -> f64 {
        self.wlf.shift(t_k)
    }

    /// The modulus at one temperature `t_k` (K), precomputed for repeated
    /// evaluation over frequency (one allocation here, none per evaluation).
    pub fn at_temperature(&self, t_k: f64) -> IsothermalModulus {
        let a_t = self.wlf_shift(t_k);
        IsothermalModulus::new(
            self.doc.prony.e0_pa,
            self.terms()
                .iter()
                .map(|t| (t.e_pa, a_t * t.tau_s))
                .collect(),
        )
    }

    /// As [`Material::at_temperature`], with the Kraus factors at strain
    /// amplitude `eps` (dimensionless) applied: `s' E' + i s'' E''`.
    /// Without Kraus parameters this is the plain modulus.
    pub fn at_temperature_with_strain(&self, t_k: f64, eps: f64) -> IsothermalModulus {
        let m = self.at_temperature(t_k);
        match &self.kraus {
            Some(k) => m.with_factors(k.storage_factor(eps), k.loss_factor(eps)),
            None => m,
        }
    }

    /// Complex modulus `E*(w, T) = E0 + sum E_i (i w tau_i a_T)/(1 + i w tau_i a_T)`,
    /// in Pa, at angular frequency `omega_rad_s` (rad/s) and temperature `t_k` (K).
    pub fn complex_modulus(&self, omega_rad_s: f64, t_k: f64) -> Complex64 {
        let a_t = self.wlf_shift(t_k);
        let mut re = self.doc.prony.e0_pa;
        let mut im = 0.0;
        if omega_rad_s != 0.0 {
            for t in self.terms() {
                let (r, i) = prony::maxwell_parts(omega_rad_s * a_t * t.tau_s);
                re += t.e_pa * r;
                im += t.e_pa * i;
            }
        }
        Complex64::new(re, im)
    }

    /// Storage modulus E' = Re E*, in Pa (`omega_rad_s` in rad/s, `t_k` in K).
    pub fn storage_modulus(&self, omega_rad_s: f64, t_k: f64) -> f64 {
        self.complex_modulus(omega_rad_s, t_k).re
    }

    /// Loss modulus E'' = Im E*, in Pa (`omega_rad_s` in rad/s, `t_k` in K).
    pub fn loss_modulus(&self, omega_rad_s: f64, t_k: f64) -> f64 {
        self.complex_modulus(omega_rad_s, t_k).im
    }

    /// Loss tangent E''/E' (dimensionless; `omega_rad_s` in rad/s, `t_k` in K).
    pub fn tan_delta(&self, omega_rad_s: f64, t_k: f64) -> f64 {
        let e = self.complex_modulus(omega_rad_s, t_k);
        e.im / e.re
    }

    /// Strain-dependent modulus `s'(eps) E' + i s''(eps) E''`, in Pa, at strain
    /// amplitude `eps` (dimensionless); the plain E* without Kraus parameters.
    pub fn complex_modulus_with_strain(&self, omega_rad_s: f64, t_k: f64, eps: f64) -> Complex64 {
        let e = self.complex_modulus(omega_rad_s, t_k);
        match &self.kraus {
            Some(k) => Complex64::new(k.storage_factor(eps) * e.re, k.loss_factor(eps) * e.im),
            None => e,
        }
    }

    /// The master curve at `t_k` (K): log-spaced frequencies from `f_min_hz` to
    /// `f_max_hz` (Hz, both included) with `points_per_decade` intervals per
    /// decade (rounded up to a whole number over the span).
    pub fn master_curve(
        &self,
        t_k: f64,
        f_min_hz: f64,
        f_max_hz: f64,
        points_per_decade: usize,
    ) -> Result<Vec<MasterCurvePoint>, MaterialError> {
        self.check_temperature_range(t_k, t_k)?;
        require_positive("f_min_hz", f_min_hz)?;
        require_positive("f_max_hz", f_max_hz)?;
        if f_max_hz < f_min_hz {
            return Err(invalid(
                "f_max_hz",
                format!("must be >= f_min_hz ({f_min_hz} Hz), got {f_max_hz} Hz"),
            ));
        }
        if !(1..=1000).contains(&points_per_decade) {
            return Err(invalid(
                "points_per_decade",
                format!("must be 1 to 1000, got {points_per_decade}"),
            ));
        }
        let decades = (f_max_hz / f_min_hz).log10();
        if decades > 100.0 {
            return Err(invalid(
                "f_max_hz",
                format!("at most 100 decades above f_min_hz, got {decades:.1}"),
            ));
        }
        // 1e-9 keeps an exact whole number of decades from gaining a point to rounding.
        let n = (decades * points_per_decade as f64 - 1e-9).ceil().max(0.0) as usize;
        let modulus = self.at_temperature(t_k);
        let points = (0..=n)
            .map(|k| {
                let f = if n == 0 {
                    f_min_hz
                } else if k == n {
                    f_max_hz
                } else {
                    f_min_hz * 10f64.powf(decades * k as f64 / n as f64)
                };
                let omega = 2.0 * std::f64::consts::PI * f;
                let e = modulus.complex_modulus(omega);
                MasterCurvePoint {
                    frequency_hz: f,
                    omega_rad_s: omega,
                    storage_pa: e.re,
                    loss_pa: e.im,
                    tan_delta: e.im / e.re,
                }
            })
            .collect();
        Ok(points)
    }
}

#[cfg(test)]
mod tests;
