//! The arm table (MODEL.md 3): each arm's exact-update coefficients for one
//! step size, by temperature bin, made when first asked for. It depends on
//! the model and the arm update; neither depends on it.

use super::arm::{ArmPass, ArmRow, ArmStep, FastLump};
use super::model::ChainModel;

/// Arm rows by temperature bin for one step size: bin k holds the
/// coefficients at `T0 + k * bin_k`. Rows are made when first asked for.
#[derive(Debug, Clone)]
pub struct ArmTable {
    t0_k: f64,
    bin_k: f64,
    inv_bin_k: f64,
    dt_s: f64,
    fast: usize,
    rows: Vec<Option<ArmRow>>,
}

impl ArmTable {
    /// Width of a temperature bin, K: factors are exact at bin centres and
    /// at most 0.1 K off anywhere, the staleness MODEL.md 3 allows (an
    /// ERE's factors refreshed when its temperature has moved by more than
    /// 0.1 K). Twice the width halves the rows a hot run touches (their
    /// coefficients then stay in the core's cache) and the refreshes.
    pub const BIN_K: f64 = 0.2;

    /// An empty table for step `dt_s` (s) from `t0_k` (K) up, lumping the
    /// arms that are pure dampers at `t0_k`, at most `max_fast` of them.
    pub fn new(model: &ChainModel, t0_k: f64, dt_s: f64, max_fast: usize) -> ArmTable {
        ArmTable {
            t0_k,
            bin_k: Self::BIN_K,
            inv_bin_k: 1.0 / Self::BIN_K,
            dt_s,
            fast: model.fast_arms(t0_k, dt_s).min(max_fast),
            rows: Vec::new(),
        }
    }

    /// How many arms (fastest first) the rows lump as pure dampers.
    pub fn fast(&self) -> usize {
        self.fast
    }

    /// The step this table is for, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The bin of temperature `t_k` (never below 0: the chain only heats
    /// above its start temperature and relaxes back toward it).
    #[inline]
    pub fn bin_of(&self, t_k: f64) -> u32 {
        // Nearest bin; the cast truncates and saturates (negative -> 0),
        // cheaper than a libm round in this per-ERE, per-step call.
        ((t_k - self.t0_k) * self.inv_bin_k + 0.5) as u32
    }

    /// The temperature a bin stands for, K.
    pub fn bin_temperature_k(&self, bin: u32) -> f64 {
        self.t0_k + bin as f64 * self.bin_k
    }

    /// Makes sure row `bin` exists, computing it from the model's terms.
    pub fn ensure(&mut self, bin: u32, model: &ChainModel) {
        let b = bin as usize;
        if self.rows.len() <= b {
            self.rows.resize(b + 1, None);
        }
        if self.rows[b].is_none() {
            let t = self.bin_temperature_k(bin);
            self.rows[b] = Some(model.arm_row(t, self.dt_s, self.fast));
        }
    }

    /// Row `bin`; [`ArmTable::ensure`] must have made it.
    #[inline]
    pub fn row(&self, bin: u32) -> &ArmRow {
        self.rows[bin as usize]
            .as_ref()
            .expect("arm row ensured before use")
    }
}

impl ChainModel {
    /// Arm coefficients at temperature `t_k` (K) for step `dt_s` (s), the
    /// first `fast` arms lumped as pure dampers (see [`super::arm::FastLump`]).
    pub fn arm_row(&self, t_k: f64, dt_s: f64, fast: usize) -> ArmRow {
        let shift = self.material.wlf_shift(t_k);
        let arms: Vec<ArmStep> = self
            .tau_ref_s
            .iter()
            .map(|tau| ArmStep::new(tau * shift, dt_s))
            .collect();
        let column_stiffness = arms.iter().zip(&self.c_arm).map(|(a, c)| c * a.g).sum();
        let link_stiffness = arms.iter().zip(&self.ck_arm).map(|(a, c)| c * a.g).sum();
        let ca = |c: &[f64]| arms.iter().zip(c).map(|(s, c)| c * s.da).sum::<f64>();
        let column = ArmPass::new(&arms[fast..], &self.c_arm[fast..], ca(&self.c_arm));
        let lump = |c: &[f64]| FastLump::new(&arms[..fast], &c[..fast], &self.tau_ref_s[..fast]);
        ArmRow {
            column_fast: lump(&self.c_arm),
            link_fast: lump(&self.ck_arm),
            fast_rate: shift / dt_s,
            arms,
            column_stiffness,
            link_stiffness,
            column,
        }
    }
}
