//! The exact exponential update of a Maxwell arm and its exact dissipation
//! (MODEL.md 3), tabulated per temperature for the whole chain.

/// `phi(x) = x - 2 (1 - e^-x) + (1 - e^-2x) / 2`, without cancellation.
///
/// The closed form loses every digit for small x (tau >> dt); below 0.1 the
/// alternating series `sum_{k>=3} (-1)^(k+1) (2^(k-1) - 2) x^k / k!` is used.
pub fn phi(x: f64) -> f64 {
    if x < 0.1 {
        let mut term = x * x * x / 6.0; // x^k / k! at k = 3
        let mut pow2 = 4.0; // 2^(k-1)
        let mut sum = 0.0;
        let mut sign = 1.0;
        for k in 3..20 {
            sum += sign * (pow2 - 2.0) * term;
            let kf = k as f64;
            term *= x / (kf + 1.0);
            pow2 *= 2.0;
            sign = -sign;
        }
        sum
    } else {
        x + 2.0 * (-x).exp_m1() - 0.5 * (-2.0 * x).exp_m1()
    }
}

/// The step coefficients of one arm (relaxation time tau at the current
/// temperature) for a step dt: `f' = a f + c g ds`, and the dissipation
/// `D = c ds^2 da + f ds db + f^2 dc / c`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmStep {
    /// exp(-dt / tau).
    pub a: f64,
    /// (tau / dt)(1 - a), the algorithmic stiffness factor.
    pub g: f64,
    /// phi(x) / x^2 (multiplies c ds^2).
    pub da: f64,
    /// (1 - a)^2 / x (multiplies f ds).
    pub db: f64,
    /// (1 - a^2) / 2 (multiplies f^2 / c).
    pub dc: f64,
}

impl ArmStep {
    /// Coefficients for relaxation time `tau_s` (s) and step `dt_s` (s).
    pub fn new(tau_s: f64, dt_s: f64) -> ArmStep {
        let x = dt_s / tau_s;
        if x.is_nan() || x <= 0.0 {
            // A zero step: nothing moves, nothing relaxes.
            return ArmStep {
                a: 1.0,
                g: 1.0,
                da: 0.0,
                db: 0.0,
                dc: 0.0,
            };
        }
        let one_minus_a = -(-x).exp_m1();
        let g = one_minus_a / x;
        ArmStep {
            a: (-x).exp(),
            g,
            da: phi(x) / (x * x),
            db: one_minus_a * one_minus_a / x,
            dc: -0.5 * (-2.0 * x).exp_m1(),
        }
    }

    /// Dissipated energy (J) over the step of an arm of stiffness `c` (N/m)
    /// starting at force `f` (N) with stretch increment `ds` (m).
    #[inline]
    pub fn dissipation(&self, c: f64, f: f64, ds: f64) -> f64 {
        c * ds * ds * self.da + f * ds * self.db + f * f * self.dc / c
    }
}

/// Arm coefficients for one temperature: one [`ArmStep`] per Prony term,
/// and the same folded with the springs, laid out per arm so the passes
/// load an arm's four coefficients at once (no division in them).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmRow {
    /// Per-term coefficients.
    pub arms: Vec<ArmStep>,
    /// The arms' algorithmic stiffness of a column at unit strain scale,
    /// N/m: c_i g_i of the stateful arms, c_i tau_i / dt of the pure
    /// dampers, and the slow lump's b0 - b1 h / 2 (see [`SlowSums`]).
    pub column_stiffness: f64,
    /// The same for a link (its springs c_ki), N/m.
    pub link_stiffness: f64,
    /// Pass coefficients of the stateful arms (between the table's fast and
    /// slow ones), for the column springs; a link's springs are `ChainModel::link_ratio` times
    /// these, so the link pass runs on them with its strain scale times that
    /// ratio (one set of coefficients per bin, not one for columns and one
    /// for links: half the memory a hot run's rows take; `ArmPass::wide`
    /// adds their four-times-over copy, 128 bytes per arm and bin).
    pub column: ArmPass,
    /// The fast column arms, lumped.
    pub column_fast: FastLump,
    /// The fast link arms, lumped.
    pub link_fast: FastLump,
    /// a_T / dt, 1/s: a fast arm's force after a step with stretch
    /// increment ds at strain scale s is c_i tau_ref_i W, W = (a_T / dt) s ds.
    pub fast_rate: f64,
    /// Half the reduced step, (dt / a_T) / 2, s: the slow arms' integral
    /// G = int u dxi grows by it times (u + u') (see [`SlowSums`]).
    pub slow_half_h: f64,
    /// A column's coefficient of its new compression in the next step's
    /// history term at unit strain scale, N/m: `column_stiffness` less the
    /// slow arms' (sum c_i - sum (c_i / tau_ref_i) h / 2), plus their
    /// (sum c_i / tau_ref_i) h / 2; the same as `column_stiffness` without
    /// slow arms.
    pub column_memory: f64,
    /// The same for a link, N/m.
    pub link_memory: f64,
    /// The column springs' slow arms' step at this bin's reduced step.
    pub column_slow: SlowStep,
    /// The link springs' slow arms' step.
    pub link_slow: SlowStep,
}

/// The value below which exp(-dt/tau) makes an arm a pure damper.
///
/// Such an arm forgets its force within the step: its exact new force is
/// a f + c g s ds with g = (1 - a) tau / dt. The lump drops a: f' =
/// c tau_ref (a_T / dt) s ds, the same shape c_i tau_ref_i for every fast
/// arm, so one value W per column or link carries them all, whatever the
/// temperature bin or step size, and they need no state of their own. Its
/// force is off the exact update's by a (f - c tau s ds / dt), at most
/// 1e-6 of |f| + |f'|; the step solves with the lump's own law (stiffness
/// c tau / dt, no memory), so the solve, the stored forces and the
/// energies agree. At 1e-6 (rather than the 1e-20 it was) it lumps one
/// more arm at most velocities of the paper defaults, which moved mu,
/// mu_work and depth there by 1e-11.
pub const FAST_A: f64 = 1e-6;

/// The reduced time since the chain was at rest, as a fraction of an arm's
/// reference relaxation time, up to which the chain lumps the arm as slow.
///
/// In reduced time xi (dxi = dt / a_T, so heating is exact), an arm that
/// starts at rest has `u - z = sum_k (-1/tau)^k G_k`, G_0 = u and
/// G_k = int G_(k-1) dxi: an alternating series whose terms shrink by xi /
/// tau. The lump keeps k = 0 and 1, so its force `c (u - G_1 / tau)` is off
/// by at most `(xi / tau)^2 / 2` of c max|u|: 4.5e-6 at this bound. Every
/// slow arm of a column then shares its one state G_1 (see [`SlowSums`]).
pub const SLOW_XI: f64 = 3e-3;

/// The sums over a column's (or link's) slow arms that carry them all:
/// `b[k] = sum c_i tau_ref_i^-k`. With G the integral of the compression
/// (or stretch) u over reduced time since rest, arm i's force is
/// `s c_i (u - G / tau_ref_i)` ([`SLOW_XI`] bounds what that leaves out).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SlowSums {
    /// sum c_i tau_ref_i^-k for k = 0..3: N/m, N/(m s), N/(m s^2), N/(m s^3).
    pub b: [f64; 4],
}

#[cfg(test)]
impl SlowSums {
    /// The sums of arms with springs `c` (N/m) and reference times `tau`
    /// (s), from their definition (the tests' own, beside the model's).
    pub(crate) fn of_arms(c: &[f64], tau: &[f64]) -> SlowSums {
        let b = |k: i32| c.iter().zip(tau).map(|(c, t)| c / t.powi(k)).sum::<f64>();
        SlowSums::new([b(0), b(1), b(2), b(3)])
    }

    /// The slow arms' dissipation over a step (J) in which u goes linearly
    /// from `u0` to `u1` (m) and G starts at `g0`, reduced step `2 half_h`:
    /// `s h int_0^1 sum (c_i / tau_i)(u - G / tau_i)^2 dtheta`, each arm's
    /// f^2 / (s c_i tau_i) with the lumped force, so never negative. The
    /// integrand is of degree 4 in theta: three Gauss points are exact.
    /// (The lump's own power balance would have f u / tau where this has
    /// f (u - G / tau) / tau, the exact arm's: the difference, xi / tau of
    /// the slow arms' dissipation, shows in the energy residual.) NaN stays
    /// NaN, for the step's check. The definition the passes' closed form
    /// ([`SlowStep`]) is tested against.
    pub(crate) fn dissipation(&self, s: f64, half_h: f64, u0: f64, u1: f64, g0: f64) -> f64 {
        let h = 2.0 * half_h;
        let du = u1 - u0;
        let mut acc = 0.0;
        for (t, t2, wk) in GAUSS3 {
            let u = u0 + t * du;
            let g = g0 + h * (t * u0 + t2 * du);
            let q = u * (self.b[1] * u - 2.0 * self.b[2] * g) + self.b[3] * (g * g);
            acc += wk * q;
        }
        let d = (s * h) * acc;
        // Not f64::max: its choice between -0 and +0 is not the AVX one's,
        // and it would hide a NaN.
        if d < 0.0 {
            0.0
        } else {
            d
        }
    }
}

/// Gauss-Legendre nodes and weights on [0, 1]: (theta, theta^2 / 2, weight),
/// exact for polynomials of degree 5.
#[cfg(test)]
const GAUSS3: [(f64, f64, f64); 3] = {
    // sqrt(15) / 10 (sqrt is not const).
    const R: f64 = 0.387_298_334_620_741_7;
    const A: f64 = 0.5 - R;
    const B: f64 = 0.5 + R;
    [
        (A, 0.5 * A * A, 5.0 / 18.0),
        (0.5, 0.125, 8.0 / 18.0),
        (B, 0.5 * B * B, 5.0 / 18.0),
    ]
};

impl SlowSums {
    /// The sums `b` (see [`ChainModel::slow_sums`](super::model::ChainModel::slow_sums)).
    pub fn new(b: [f64; 4]) -> SlowSums {
        SlowSums { b }
    }

    /// The slow arms' total force at strain scale `s`, compression `u` (m)
    /// and integral `g` (m s), N.
    #[inline]
    pub fn force(&self, s: f64, u: f64, g: f64) -> f64 {
        s * (self.b[0] * u - self.b[1] * g)
    }

    /// The energy of the slow arms' springs, sum f_i^2 / (2 s c_i), J.
    #[inline]
    pub fn energy(&self, s: f64, u: f64, g: f64) -> f64 {
        0.5 * s * (u * (self.b[0] * u - 2.0 * self.b[1] * g) + self.b[2] * (g * g))
    }

    /// G after a step: `g0 + (h / 2)(u0 + u1)`, exact for u linear in the step.
    #[inline]
    pub fn advance(half_h: f64, g0: f64, u0: f64, u1: f64) -> f64 {
        g0 + half_h * (u0 + u1)
    }

    /// A block's step of its slow arms, as the passes make it: from `u0` to
    /// `u1` (m) at strain scale `s`, G (`g`, m s) advanced, the step's
    /// dissipation ([`SlowStep::dissipation`] of the row's `k`) added to
    /// `d` (J) and the next history's slow part, s b1 G', taken from `hist`
    /// (N).
    #[inline(always)]
    pub(crate) fn step(
        &self,
        (s, half_h): (f64, f64),
        k: &SlowStep,
        (u0, u1): (f64, f64),
        g: &mut f64,
        (d, hist): (&mut f64, &mut f64),
    ) {
        *d += k.dissipation(s, u0, u1, *g);
        *g = Self::advance(half_h, *g, u0, u1);
        *hist -= s * self.b[1] * *g;
    }

    /// [`SlowSums::step`] for four blocks in lanes, their rows' [`SlowStep`]
    /// coefficients in `k` and their G at `pg`, bitwise its numbers.
    ///
    /// # Safety
    /// The CPU must have AVX and FMA, and `pg` must point at four values.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn step_avx(
        &self,
        (s, half_h): (std::arch::x86_64::__m256d, std::arch::x86_64::__m256d),
        k: [std::arch::x86_64::__m256d; 6],
        (u0, u1): (std::arch::x86_64::__m256d, std::arch::x86_64::__m256d),
        pg: *mut f64,
        (d, hist): (
            &mut std::arch::x86_64::__m256d,
            &mut std::arch::x86_64::__m256d,
        ),
    ) {
        use std::arch::x86_64::*;
        // SAFETY: passed on from the caller.
        unsafe {
            let g0 = _mm256_loadu_pd(pg);
            *d = _mm256_add_pd(*d, SlowStep::dissipation_avx(k, s, u0, u1, g0));
            let g1 = Self::advance_avx(half_h, g0, u0, u1);
            _mm256_storeu_pd(pg, g1);
            let sb1 = _mm256_mul_pd(s, _mm256_set1_pd(self.b[1]));
            *hist = _mm256_sub_pd(*hist, _mm256_mul_pd(sb1, g1));
        }
    }

    /// [`SlowSums::advance`] in four lanes, bitwise its numbers.
    ///
    /// # Safety
    /// The CPU must have AVX.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn advance_avx(
        half_h: std::arch::x86_64::__m256d,
        g0: std::arch::x86_64::__m256d,
        u0: std::arch::x86_64::__m256d,
        u1: std::arch::x86_64::__m256d,
    ) -> std::arch::x86_64::__m256d {
        use std::arch::x86_64::*;
        // SAFETY: AVX is present (the caller's contract).
        unsafe { _mm256_add_pd(g0, _mm256_mul_pd(half_h, _mm256_add_pd(u0, u1))) }
    }
}

/// One temperature bin's step of a column's (or link's) slow arms: their
/// dissipation over the step, s h int_0^1 sum (c_i / tau_i)(u - G /
/// tau_i)^2 dtheta (the integral of a polynomial of degree 4 in the
/// step's fraction, which the tests evaluate by three Gauss points as
/// `SlowSums::dissipation`), in closed form, a
/// quadratic form in the compression at the step's start A = u0, its
/// increment B = u1 - u0 and the integral at the start P = G0, the
/// reduced step h folded into its six coefficients: ten multiplies (five
/// of them fused with an add) where the three Gauss points take thirty-odd
/// (the slow lump cost the passes as much as all their stateful arms).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SlowStep {
    /// The coefficients of A^2, A B, B^2 (N/m), A P, B P (N/(m s)) and P^2
    /// (N/(m s^2)); with the sums b of [`SlowSums`]: h (b1 - b2 h + b3 h^2 /
    /// 3), h (b1 - b2 h + b3 h^2 / 4), h (b1 / 3 - b2 h / 4 + b3 h^2 / 20),
    /// h (b3 h - 2 b2), h (b3 h / 3 - b2) and h b3.
    pub k: [f64; 6],
}

impl SlowStep {
    /// The coefficients for the slow arms' sums `sums` and half the reduced
    /// step `half_h` (s).
    pub fn new(sums: &SlowSums, half_h: f64) -> SlowStep {
        let h = 2.0 * half_h;
        let [_, b1, b2, b3] = sums.b;
        let (b2h, b3h2) = (b2 * h, b3 * h * h);
        SlowStep {
            k: [
                h * (b1 - b2h + b3h2 / 3.0),
                h * (b1 - b2h + b3h2 / 4.0),
                h * (b1 / 3.0 - b2h / 4.0 + b3h2 / 20.0),
                h * (b3 * h - 2.0 * b2),
                h * (b3 * h / 3.0 - b2),
                h * b3,
            ],
        }
    }

    /// The slow arms' dissipation (J) over a step in which u goes linearly
    /// from `u0` to `u1` (m) at strain scale `s`, G starting at `g0` (m s):
    /// s (A (k0 A + k1 B + k3 P) + B (k2 B + k4 P) + k5 P^2), the Gauss
    /// integral to rounding (`the_slow_step_closed_form_is_the_gauss_integral`
    /// bounds the difference), five of its products fused with the sum they
    /// feed (`f64::mul_add`, one rounding everywhere: the AVX code's
    /// `vfmadd`s). Below zero (rounding, where the arms barely move) it is
    /// 0; NaN stays NaN, for the step's check.
    #[inline(always)]
    pub fn dissipation(&self, s: f64, u0: f64, u1: f64, g0: f64) -> f64 {
        let [k0, k1, k2, k3, k4, k5] = self.k;
        let (a, b, p) = (u0, u1 - u0, g0);
        let x = k3.mul_add(p, k1.mul_add(b, k0 * a));
        let y = k4.mul_add(p, k2 * b);
        let r = p.mul_add(k5 * p, b.mul_add(y, a * x));
        let d = s * r;
        // Not f64::max: its choice between -0 and +0 is not the AVX one's,
        // and it would hide a NaN.
        if d < 0.0 {
            0.0
        } else {
            d
        }
    }

    /// [`SlowStep::dissipation`] in four lanes, each lane's coefficients
    /// in `k`, bitwise its numbers.
    ///
    /// # Safety
    /// The CPU must have AVX and FMA.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn dissipation_avx(
        k: [std::arch::x86_64::__m256d; 6],
        s: std::arch::x86_64::__m256d,
        u0: std::arch::x86_64::__m256d,
        u1: std::arch::x86_64::__m256d,
        g0: std::arch::x86_64::__m256d,
    ) -> std::arch::x86_64::__m256d {
        use std::arch::x86_64::*;
        let [k0, k1, k2, k3, k4, k5] = k;
        // SAFETY: AVX and FMA are present (the caller's contract).
        unsafe {
            let (a, b, p) = (u0, _mm256_sub_pd(u1, u0), g0);
            let x = _mm256_fmadd_pd(k3, p, _mm256_fmadd_pd(k1, b, _mm256_mul_pd(k0, a)));
            let y = _mm256_fmadd_pd(k4, p, _mm256_mul_pd(k2, b));
            let r = _mm256_fmadd_pd(
                p,
                _mm256_mul_pd(k5, p),
                _mm256_fmadd_pd(b, y, _mm256_mul_pd(a, x)),
            );
            // The second operand on NaN and on zeros of either sign: d.
            _mm256_max_pd(_mm256_setzero_pd(), _mm256_mul_pd(s, r))
        }
    }
}

/// The sums over the fast arms (forces c_i tau_ref_i W) that the step, the
/// history and the dissipation need, for one temperature bin.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FastLump {
    /// sum db_i c_i tau_i, N s/m: times W ds, the f ds db dissipation term.
    pub q_db: f64,
    /// sum dc_i c_i tau_i^2, N s^2/m: times W^2 / s, the f^2 dc / c term.
    pub q_dc: f64,
}

impl FastLump {
    /// The sums for step coefficients `arms`, springs `c` (N/m) and
    /// reference relaxation times `tau_ref` (s) of the fast arms.
    pub fn new(arms: &[ArmStep], c: &[f64], tau_ref: &[f64]) -> FastLump {
        let mut l = FastLump::default();
        for ((st, c), t) in arms.iter().zip(c).zip(tau_ref) {
            l.q_db += st.db * c * t;
            l.q_dc += st.dc * c * t * t;
        }
        l
    }
}

/// The precision the stateful arms' forces are kept in between steps
/// (`Chain::f_col`, `Chain::f_link`): single. They were the step's largest
/// stream in f64 (128 of a column pass's about 276 bytes per column at the
/// defaults, as much of a link pass's) when the step was bound by the
/// bytes it moved (README, Performance, the eleventh round). Since the
/// fourteenth round the arms are updated in this precision too
/// ([`ArmCoef`]); every sum and history term is made from the kept
/// forces, so the state stays consistent with itself.
pub type ArmForce = f32;

/// The relative error of a force kept as [`ArmForce`] (rounded to
/// nearest): at most half a unit in its last place, 2^-24 (the tests'
/// bound where they compare kept forces with f64 ones).
#[cfg(test)]
pub(crate) const ARM_FORCE_ROUNDING: f64 = ArmForce::EPSILON as f64 / 2.0;

/// What one update in [`ArmCoef`] precision may move an arm's new force f'
/// from the exact update's, as multiples of |f'| and of the force it
/// started from, |f|: the update's 4 u |c g s ds| + 3 u |f| (u = 2^-24,
/// `the_single_precision_update_is_within_its_bound`) with |c g s ds| <=
/// |f'| + |f| (the tests' bound where they compare a step's forces with
/// f64 ones).
#[cfg(test)]
pub(crate) const ARM_UPDATE_ROUNDING: [f64; 2] =
    [4.0 * ARM_FORCE_ROUNDING, 7.0 * ARM_FORCE_ROUNDING];

/// gamma_k = k u / (1 - k u) (u = 2^-24): how far a sum of k - 2 terms in
/// [`ArmCoef`] precision may lie from the exact one, relative to the sum of
/// the terms' magnitudes, when each term is a product of rounded values
/// fused into the sum (the tests' bound on the passes' sums).
#[cfg(test)]
pub(crate) fn single_sum_bound(k: usize) -> f64 {
    let ku = k as f64 * ARM_FORCE_ROUNDING;
    ku / (1.0 - ku)
}

/// Blocks (columns or links) per group of the arm state's layout: arm i of
/// eight neighbouring blocks side by side (32 bytes of [`ArmForce`], half
/// a cache line: the array is not aligned to lines), so the
/// passes update the eight blocks' arm i in one AVX register ([`group8`]),
/// or each half of them in an SSE one ([`group4`]), with no sums across
/// lanes and no per-block setup.
pub const GROUP: usize = 8;

/// Blocks per AVX register of doubles: the passes' partial sums, one per
/// lane, their per-block work besides the arms, and the blocks [`group4`]
/// updates at once, half a group.
pub const HALF: usize = 4;

/// Where arm `i` of block `j` lies in an arm-state array of `stride` arms
/// per block, laid out in groups of [`GROUP`] blocks: group j / 8 takes
/// `8 stride` values, arm by arm, the eight blocks' values of each side by
/// side.
#[inline(always)]
pub fn slot(stride: usize, j: usize, i: usize) -> usize {
    (j / GROUP * stride + i) * GROUP + j % GROUP
}

/// Where block `j`'s first arm lies ([`slot`]); 0 for blocks without arms
/// in state (an empty array), so a block's slice can always start there.
#[inline(always)]
pub fn block_at(stride: usize, j: usize) -> usize {
    if stride == 0 {
        0
    } else {
        slot(stride, j, 0)
    }
}

/// How many groups ahead the kernels ask for the arm state: at the
/// paper's N = 30,000 the state (about 1 MB per pass, kept in single
/// precision; 2 MB when this was measured in f64) streams from the
/// shared cache every step, and the hardware prefetcher, tracking a dozen
/// other per-ERE streams of the pass, leaves the loads of the forces
/// waiting (perf put a fifth of the column pass on them); 4, 8 and 16
/// groups of four ahead measured alike, 10 % faster at 10 m/s than none
/// (4 groups of eight: the same distance).
const PREFETCH_GROUPS: usize = 4;

/// Length of a half group's slice of the arm state from its first arm
/// ([`block_at`] of its first block): its last arm's [`HALF`] values end
/// there (the other half's values lie between its arms).
#[inline(always)]
pub fn half_len(stride: usize) -> usize {
    if stride == 0 {
        0
    } else {
        GROUP * (stride - 1) + HALF
    }
}

/// Length of an arm-state array of `blocks` blocks of `stride` arms: whole
/// groups (a last group's missing blocks stay 0).
pub fn state_len(blocks: usize, stride: usize) -> usize {
    blocks.div_ceil(GROUP) * GROUP * stride
}

/// The coefficients of one pass (columns or links) over the stateful arms,
/// for springs `c_i` at unit strain scale, in the precision the arms are
/// updated in ([`ArmCoef`]): per arm `[1 - a, a, c g, db, dc / c]`, once
/// (padded to 32 bytes, which a pass transposes into lanes where four
/// blocks are in different temperature bins) and eight times over (which
/// it reads where they share one).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPass {
    /// Per arm: 1 - exp(-dt/tau), exp(-dt/tau), c g (N/m), (1 - a)^2 / x,
    /// (1 - a^2) / (2 c) (m/N), then three zeros.
    pub coef: Vec<[ArmCoef; 8]>,
    /// `coef`'s five values each eight times over (1 - a eight times, then
    /// a, ...): the vector kernels' operands, read from memory by the
    /// instructions that use them.
    pub wide: Vec<[ArmCoef; 40]>,
    /// Per arm exp(-dt/tau) in f64: the history term of a refresh
    /// ([`ArmPass::dot_a`]).
    pub a: Vec<f64>,
    /// sum_i c_i phi(x_i) / x_i^2 over the pass's arms and the pure
    /// dampers (not the slow arms: their lump has its own), N/m.
    pub ca_sum: f64,
}

/// The precision the stateful arms are updated in: single, as they are
/// kept ([`ArmForce`]). A vector register then holds the arm of eight
/// blocks, where in f64 it held four: the passes, bound by their
/// instruction count on a CPU without AVX-512, count about a quarter fewer
/// (README, Performance, the fourteenth round). Each block's sums (dissipation,
/// history, a ramp's energy) run over its arms in this precision too, and
/// the block adds them in f64. The update keeps 1 - a, not a: an arm with
/// tau >> dt relaxes by 1 - a per step, which a in single precision would
/// hold to a few bits (`the_single_precision_update_is_within_its_bound`
/// bounds what it moves).
pub type ArmCoef = f32;

impl ArmPass {
    /// Folds the step coefficients with springs `c` (N/m, all > 0);
    /// `ca_sum` is sum c da over the arms and the block's pure dampers.
    pub fn new(arms: &[ArmStep], c: &[f64], ca_sum: f64) -> ArmPass {
        let five = |st: &ArmStep, c: f64| {
            let dc = if c > 0.0 { st.dc / c } else { 0.0 };
            // 1 - a from a to f64 rounding: -expm1(ln a) (a = e^-x, so ln a
            // is -x to the last bit of a, and 1 - a keeps every digit that
            // single precision holds).
            let one_minus_a = -st.a.ln().exp_m1();
            [one_minus_a, st.a, c * st.g, st.db, dc].map(|v| v as ArmCoef)
        };
        let coef: Vec<[ArmCoef; 8]> = arms
            .iter()
            .zip(c)
            .map(|(st, &c)| {
                let v = five(st, c);
                std::array::from_fn(|k| if k < 5 { v[k] } else { 0.0 })
            })
            .collect();
        let wide = coef
            .iter()
            .map(|c| std::array::from_fn(|k| c[k / GROUP]))
            .collect();
        let a = arms.iter().map(|st| st.a).collect();
        ArmPass {
            coef,
            wide,
            a,
            ca_sum,
        }
    }

    /// Arms in a block.
    pub fn arms(&self) -> usize {
        self.coef.len()
    }

    /// sum_i a_i f_i over a block's forces (N), arm i at `f[i * step]`: the
    /// history term of a refresh. Plain multiplies and adds (the code that
    /// calls it is not compiled for FMA, where `f64::mul_add` would be a
    /// call into libm per arm), in two partial sums.
    pub fn dot_a(&self, f: &[ArmForce], step: usize) -> f64 {
        let mut h = [0.0f64; 2];
        for (i, a) in self.a.iter().enumerate() {
            h[i % 2] += a * f64::from(f[i * step]);
        }
        h[0] + h[1]
    }

    /// Updates the arm forces `f[..arms]` (N; one block, contiguous) whose
    /// stretch grew by `ds` (m) at strain scale `s` (`inv_s` = 1/s); returns
    /// (dissipation J, sum_i a_i f_i of the new forces N).
    ///
    /// `D = s ds^2 sum c da + ds sum db f + (1/s) sum (dc/c) f^2` with the old
    /// forces.
    #[inline]
    pub fn update(&self, f: &mut [ArmForce], ds: f64, s: f64, inv_s: f64) -> (f64, f64) {
        let (d, h, _) = self.block::<false>(f, 1, ds, s, inv_s, 1.0, &[]);
        (d, h)
    }

    /// [`ArmPass::update`] of the block whose arm i is `f[i * step]`, on
    /// forces that a Kraus ramp scaled by `r` at fixed displacements since
    /// they were stored (`RAMP`): each stored force f is used as r f, the
    /// scaling the ramp would otherwise make in a pass of its own over the
    /// arm state, and the third value returned is `sum_i f_i^2 inv_c_i` of
    /// the stored forces (N^2 m/N = J x 2: the energy of the springs the
    /// ramp scaled, for its softening work). `inv_c` is 1 / c_i per arm,
    /// each [`GROUP`] times over ([`group_times`], as the vector kernels
    /// read it).
    /// Without `RAMP`, `r` and `inv_c` are not read and the third value is
    /// 0.
    ///
    /// The arms run in [`ArmCoef`] precision: s ds and r rounded to it
    /// once, then per arm f' = (f + c g (s ds)) - (1 - a) f and the sums,
    /// each with one rounding per `mul_add` (the FMA instruction), arm by
    /// arm, the order [`group4`] and [`group8`] keep in each lane, so every
    /// machine gives the same numbers; the sums are then combined in f64.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn block<const RAMP: bool>(
        &self,
        f: &mut [ArmForce],
        step: usize,
        ds: f64,
        s: f64,
        inv_s: f64,
        r: f64,
        inv_c: &[ArmCoef],
    ) -> (f64, f64, f64) {
        let sds = s * ds;
        let (sds1, r1) = (sds as ArmCoef, r as ArmCoef);
        let zero: ArmCoef = 0.0;
        let (mut s_db, mut s_dc, mut s_h, mut s_e) = (zero, zero, zero, zero);
        let inv_c = if RAMP {
            &inv_c[..GROUP * self.coef.len()]
        } else {
            &[]
        };
        for (i, co) in self.coef.iter().enumerate() {
            let [oma, a, cg, db, dc, ..] = *co;
            let k = i * step;
            let stored = f[k];
            let fo = if RAMP {
                s_e = (stored * inv_c[GROUP * i]).mul_add(stored, s_e);
                r1 * stored
            } else {
                stored
            };
            s_db = db.mul_add(fo, s_db);
            s_dc = (dc * fo).mul_add(fo, s_dc);
            let new = (-oma).mul_add(fo, cg.mul_add(sds1, fo));
            s_h = a.mul_add(new, s_h);
            f[k] = new;
        }
        (
            sds * ds * self.ca_sum + (ds * f64::from(s_db) + inv_s * f64::from(s_dc)),
            f64::from(s_h),
            f64::from(s_e),
        )
    }
}

/// [`ArmPass::block`] for the four blocks of one half group (`f` from the
/// first one's first arm, [`half_len`] long, laid out as [`slot`] says:
/// arm i at `GROUP i`) in the four lanes of SSE registers: `passes[c]` is
/// block c's row (`SAME`: all four are `passes[0]`, whose coefficients are
/// then read from `wide`; otherwise each arm's four runs are transposed
/// into lanes), `sds` (s ds) and `r` per lane in [`ArmCoef`] precision, and
/// `inv_c` the portable block's 1 / c_i, each eight times over
/// ([`group_times`]; `RAMP` only). Returns, per lane, the sums (`sum db
/// f`, `sum (dc/c) f^2`, `sum a f'`, `RAMP`: `sum f^2 inv_c`) in
/// [`ArmCoef`] precision, each lane bitwise the portable block's (the same
/// operations in the same order: the caller combines them in f64 as it
/// does).
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(crate) unsafe fn group4<const RAMP: bool, const SAME: bool>(
    passes: [&ArmPass; HALF],
    f: &mut [ArmForce],
    sds: std::arch::x86_64::__m128,
    r: std::arch::x86_64::__m128,
    inv_c: &[ArmCoef],
) -> [std::arch::x86_64::__m128; 4] {
    use std::arch::x86_64::*;
    let arms = passes[0].coef.len();
    // Every row of a table has as many arms in state; the slices are cut
    // to them once, so no index is checked in the loop.
    let f = &mut f[..half_len(arms)];
    let inv_c = if RAMP { &inv_c[..GROUP * arms] } else { &[] };
    let ahead = PREFETCH_GROUPS * GROUP * arms;
    // SAFETY: AVX and FMA are present (the caller's contract); every load
    // and store is of four values inside the slices above, unaligned.
    unsafe {
        let (mut s_db, mut s_dc, mut s_h, mut s_e) = (
            _mm_setzero_ps(),
            _mm_setzero_ps(),
            _mm_setzero_ps(),
            _mm_setzero_ps(),
        );
        let wide = &passes[0].wide[..if SAME { arms } else { 0 }];
        let co = passes.map(|p| &p.coef[..if SAME { 0 } else { arms }]);
        for i in 0..arms {
            // (No closures over intrinsics: a closure would not inherit the
            // caller's target features, and each would be a call.)
            let [oma, a, cg, db, dc] = if SAME {
                let w = wide.as_ptr().add(i) as *const ArmCoef;
                [
                    _mm_loadu_ps(w),
                    _mm_loadu_ps(w.add(GROUP)),
                    _mm_loadu_ps(w.add(2 * GROUP)),
                    _mm_loadu_ps(w.add(3 * GROUP)),
                    _mm_loadu_ps(w.add(4 * GROUP)),
                ]
            } else {
                // Rows c: [1 - a, a, cg, db] transposed into lanes, dc
                // gathered.
                let ld = |c: usize| co[c].as_ptr().add(i) as *const ArmCoef;
                let q = [
                    _mm_loadu_ps(ld(0)),
                    _mm_loadu_ps(ld(1)),
                    _mm_loadu_ps(ld(2)),
                    _mm_loadu_ps(ld(3)),
                ];
                let (t0, t1) = (_mm_unpacklo_ps(q[0], q[1]), _mm_unpacklo_ps(q[2], q[3]));
                let (t2, t3) = (_mm_unpackhi_ps(q[0], q[1]), _mm_unpackhi_ps(q[2], q[3]));
                let dc = _mm_set_ps(co[3][i][4], co[2][i][4], co[1][i][4], co[0][i][4]);
                [
                    _mm_movelh_ps(t0, t1),
                    _mm_movehl_ps(t1, t0),
                    _mm_movelh_ps(t2, t3),
                    _mm_movehl_ps(t3, t2),
                    dc,
                ]
            };
            let p = f.as_mut_ptr().add(GROUP * i);
            _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(ahead) as *const i8);
            let stored = _mm_loadu_ps(p);
            let fo = if RAMP {
                let ic = _mm_loadu_ps(inv_c.as_ptr().add(GROUP * i));
                s_e = _mm_fmadd_ps(_mm_mul_ps(stored, ic), stored, s_e);
                _mm_mul_ps(r, stored)
            } else {
                stored
            };
            s_db = _mm_fmadd_ps(db, fo, s_db);
            s_dc = _mm_fmadd_ps(_mm_mul_ps(dc, fo), fo, s_dc);
            let new = _mm_fnmadd_ps(oma, fo, _mm_fmadd_ps(cg, sds, fo));
            s_h = _mm_fmadd_ps(a, new, s_h);
            _mm_storeu_ps(p, new);
        }
        [s_db, s_dc, s_h, s_e]
    }
}

/// [`group4`] for the eight blocks of one whole group (`f`, `GROUP arms`
/// long from its first arm), all in the row `pass`, in the eight lanes of
/// AVX registers: the same arguments and sums, eight lanes wide, each lane
/// bitwise the portable block's.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(crate) unsafe fn group8<const RAMP: bool>(
    pass: &ArmPass,
    f: &mut [ArmForce],
    sds: std::arch::x86_64::__m256,
    r: std::arch::x86_64::__m256,
    inv_c: &[ArmCoef],
) -> [std::arch::x86_64::__m256; 4] {
    use std::arch::x86_64::*;
    let arms = pass.coef.len();
    let f = &mut f[..GROUP * arms];
    let inv_c = if RAMP { &inv_c[..GROUP * arms] } else { &[] };
    let wide = &pass.wide[..arms];
    let ahead = PREFETCH_GROUPS * GROUP * arms;
    // SAFETY: AVX and FMA are present (the caller's contract); every load
    // and store is of eight values inside the slices above, unaligned.
    unsafe {
        let (mut s_db, mut s_dc, mut s_h, mut s_e) = (
            _mm256_setzero_ps(),
            _mm256_setzero_ps(),
            _mm256_setzero_ps(),
            _mm256_setzero_ps(),
        );
        for i in 0..arms {
            let w = wide.as_ptr().add(i) as *const ArmCoef;
            let [oma, a, cg, db, dc] = [
                _mm256_loadu_ps(w),
                _mm256_loadu_ps(w.add(GROUP)),
                _mm256_loadu_ps(w.add(2 * GROUP)),
                _mm256_loadu_ps(w.add(3 * GROUP)),
                _mm256_loadu_ps(w.add(4 * GROUP)),
            ];
            let p = f.as_mut_ptr().add(GROUP * i);
            _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(ahead) as *const i8);
            let stored = _mm256_loadu_ps(p);
            let fo = if RAMP {
                let ic = _mm256_loadu_ps(inv_c.as_ptr().add(GROUP * i));
                s_e = _mm256_fmadd_ps(_mm256_mul_ps(stored, ic), stored, s_e);
                _mm256_mul_ps(r, stored)
            } else {
                stored
            };
            s_db = _mm256_fmadd_ps(db, fo, s_db);
            s_dc = _mm256_fmadd_ps(_mm256_mul_ps(dc, fo), fo, s_dc);
            let new = _mm256_fnmadd_ps(oma, fo, _mm256_fmadd_ps(cg, sds, fo));
            s_h = _mm256_fmadd_ps(a, new, s_h);
            _mm256_storeu_ps(p, new);
        }
        [s_db, s_dc, s_h, s_e]
    }
}

/// Each value of `x` [`GROUP`] times over, in order and in [`ArmCoef`]
/// precision: a per-arm array as the vector kernels read it, one value per
/// lane of a group ([`group4`] reads the first four of each).
pub(crate) fn group_times(x: &[f64]) -> Vec<ArmCoef> {
    x.iter().flat_map(|&v| [v as ArmCoef; GROUP]).collect()
}

/// Whether this CPU runs the AVX kernel, which needs AVX and FMA (checked
/// once, then cached by std).
#[inline]
pub fn simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests;
