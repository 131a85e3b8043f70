//! The arm table (MODEL.md 3): each arm's exact-update coefficients for one
//! step size, by temperature bin, made when first asked for. It depends on
//! the model and the arm update; neither depends on it.

use super::arm::{ArmPass, ArmRow, ArmStep, FastLump, SlowStep, SlowSums};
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
    slow: usize,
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
    /// arms that are pure dampers at `t0_k`, at most `max_fast` of them, and
    /// no slow arm.
    pub fn new(model: &ChainModel, t0_k: f64, dt_s: f64, max_fast: usize) -> ArmTable {
        Self::with_slow(model, t0_k, dt_s, max_fast, 0)
    }

    /// [`ArmTable::new`] lumping also the `slow` slowest arms (see
    /// [`super::arm::SlowSums`]; fewer if the fast ones leave fewer).
    pub fn with_slow(
        model: &ChainModel,
        t0_k: f64,
        dt_s: f64,
        max_fast: usize,
        slow: usize,
    ) -> ArmTable {
        let fast = model.fast_arms(t0_k, dt_s).min(max_fast);
        ArmTable {
            t0_k,
            bin_k: Self::BIN_K,
            inv_bin_k: 1.0 / Self::BIN_K,
            dt_s,
            fast,
            slow: slow.min(model.arms() - fast),
            rows: Vec::new(),
        }
    }

    /// How many arms (fastest first) the rows lump as pure dampers.
    pub fn fast(&self) -> usize {
        self.fast
    }

    /// How many arms (slowest first) the rows lump as slow.
    pub fn slow(&self) -> usize {
        self.slow
    }

    /// The start temperature, K.
    pub fn t0_k(&self) -> f64 {
        self.t0_k
    }

    /// Every bin a row has been made for.
    pub fn bins(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.rows.len() as u32).filter(|&b| self.rows[b as usize].is_some())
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
        // (`thermal::rebin_avx` makes these operations in lanes: change both.)
        ((t_k - self.t0_k) * self.inv_bin_k + 0.5) as u32
    }

    /// `bin_of`'s start temperature (K) and inverse bin width (1/K).
    pub(super) fn bin_scale(&self) -> (f64, f64) {
        (self.t0_k, self.inv_bin_k)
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
            self.rows[b] = Some(model.arm_row(t, self.dt_s, self.fast, self.slow));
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
    /// first `fast` arms lumped as pure dampers (see [`super::arm::FastLump`])
    /// and the last `slow` as slow ones (see [`super::arm::SlowSums`]).
    pub fn arm_row(&self, t_k: f64, dt_s: f64, fast: usize, slow: usize) -> ArmRow {
        let shift = self.material.wlf_shift(t_k);
        let arms: Vec<ArmStep> = self
            .tau_ref_s
            .iter()
            .map(|tau| ArmStep::new(tau * shift, dt_s))
            .collect();
        let end = self.arms() - slow;
        let half_h = 0.5 * (dt_s / shift);
        let [col, link] = self.slow_sums(slow);
        // The stateful arms' c g and the pure dampers' c tau / dt (the law
        // their lump follows, so the solve and the stored forces agree); the
        // slow lump's force at the step's end is s (b0 u' - b1 (G + h (u +
        // u') / 2)): stiffness b0 - b1 h / 2, and the history's coefficient
        // of u (next step) b1 h / 2.
        let rate = shift / dt_s;
        let exact = |c: &[f64]| {
            (0..end)
                .map(|i| {
                    if i < fast {
                        c[i] * self.tau_ref_s[i] * rate
                    } else {
                        c[i] * arms[i].g
                    }
                })
                .sum::<f64>()
        };
        let (kc, kl) = (exact(&self.c_arm), exact(&self.ck_arm));
        let column_stiffness = kc + (col[0] - col[1] * half_h);
        let link_stiffness = kl + (link[0] - link[1] * half_h);
        let ca = |c: &[f64]| {
            arms[..end]
                .iter()
                .zip(c)
                .map(|(s, c)| c * s.da)
                .sum::<f64>()
        };
        let column = ArmPass::new(&arms[fast..end], &self.c_arm[fast..end], ca(&self.c_arm));
        let lump = |c: &[f64]| FastLump::new(&arms[..fast], &c[..fast], &self.tau_ref_s[..fast]);
        ArmRow {
            column_fast: lump(&self.c_arm),
            link_fast: lump(&self.ck_arm),
            fast_rate: rate,
            slow_half_h: half_h,
            column_memory: if slow > 0 {
                kc + col[1] * half_h
            } else {
                column_stiffness
            },
            link_memory: if slow > 0 {
                kl + link[1] * half_h
            } else {
                link_stiffness
            },
            column_slow: SlowStep::new(&SlowSums::new(col), half_h),
            link_slow: SlowStep::new(&SlowSums::new(link), half_h),
            arms,
            column_stiffness,
            link_stiffness,
            column,
        }
    }
}
