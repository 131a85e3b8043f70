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

    /// [`SlowSums::step_avx`] in eight lanes (each lane's row coefficients
    /// in `k`, broadcast or two rows blended), bitwise its numbers.
    ///
    /// # Safety
    /// The CPU must have AVX-512F, and `pg` must point at eight values.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn step_avx512(
        &self,
        (s, half_h): (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d),
        k: [std::arch::x86_64::__m512d; 6],
        (u0, u1): (std::arch::x86_64::__m512d, std::arch::x86_64::__m512d),
        pg: *mut f64,
        (d, hist): (
            &mut std::arch::x86_64::__m512d,
            &mut std::arch::x86_64::__m512d,
        ),
    ) {
        use std::arch::x86_64::*;
        // SAFETY: passed on from the caller.
        unsafe {
            let g0 = _mm512_loadu_pd(pg);
            *d = _mm512_add_pd(*d, SlowStep::dissipation_avx512(k, s, u0, u1, g0));
            let g1 = _mm512_add_pd(g0, _mm512_mul_pd(half_h, _mm512_add_pd(u0, u1)));
            _mm512_storeu_pd(pg, g1);
            let sb1 = _mm512_mul_pd(s, _mm512_set1_pd(self.b[1]));
            *hist = _mm512_sub_pd(*hist, _mm512_mul_pd(sb1, g1));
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

    /// [`SlowStep::dissipation_avx`] in eight lanes, bitwise its numbers.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn dissipation_avx512(
        k: [std::arch::x86_64::__m512d; 6],
        s: std::arch::x86_64::__m512d,
        u0: std::arch::x86_64::__m512d,
        u1: std::arch::x86_64::__m512d,
        g0: std::arch::x86_64::__m512d,
    ) -> std::arch::x86_64::__m512d {
        use std::arch::x86_64::*;
        let [k0, k1, k2, k3, k4, k5] = k;
        // SAFETY: AVX-512F is present (the caller's contract).
        unsafe {
            let (a, b, p) = (u0, _mm512_sub_pd(u1, u0), g0);
            let x = _mm512_fmadd_pd(k3, p, _mm512_fmadd_pd(k1, b, _mm512_mul_pd(k0, a)));
            let y = _mm512_fmadd_pd(k4, p, _mm512_mul_pd(k2, b));
            let r = _mm512_fmadd_pd(
                p,
                _mm512_mul_pd(k5, p),
                _mm512_fmadd_pd(b, y, _mm512_mul_pd(a, x)),
            );
            // As vmaxpd in AVX: the second operand on NaN and on zeros.
            _mm512_max_pd(_mm512_setzero_pd(), _mm512_mul_pd(s, r))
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
/// defaults, as much of a link pass's), and the step is bound by
/// the bytes it moves, not by its arithmetic. Every step computes in f64
/// from the stored values and rounds each new force once (relative error
/// at most 2^-24, 6e-8); every sum and history term is made from the
/// rounded forces, so the state stays consistent with itself (README,
/// Performance, the eleventh round, measures what it moves).
pub type ArmForce = f32;

/// The relative error of a force kept as [`ArmForce`] (rounded to
/// nearest): at most half a unit in its last place, 2^-24 (the tests'
/// bound where they compare kept forces with f64 ones).
#[cfg(test)]
pub(crate) const ARM_FORCE_ROUNDING: f64 = ArmForce::EPSILON as f64 / 2.0;

/// Blocks (columns or links) per group of the arm state's layout: arm i of
/// eight neighbouring blocks side by side (32 bytes of [`ArmForce`], half
/// a cache line: the array is not aligned to lines), so the
/// passes update the eight blocks' arm i in one AVX-512 register, or each
/// half of them in an AVX one (no sums across lanes, no per-block setup).
pub const GROUP: usize = 8;

/// Blocks per AVX register (four doubles): the passes' partial sums, one
/// per lane, and the blocks [`group_avx`] updates at once, half a group.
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
/// for springs `c_i` at unit strain scale: per arm `[a, c g, db, dc / c]`,
/// one 32-byte run that a pass transposes into lanes where four blocks
/// are in different temperature bins (and [`ArmPass::wide`], the same four
/// times over, which it reads where they share one).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPass {
    /// Per arm: exp(-dt/tau), c g (N/m), (1 - a)^2 / x, (1 - a^2) / (2 c) (m/N).
    pub coef: Vec<[f64; 4]>,
    /// `coef` with each value four times over (a, a, a, a, c g, ...): the
    /// AVX kernel's operands where four blocks share the row, read from
    /// memory by the instructions that use them.
    pub wide: Vec<[f64; 16]>,
    /// sum_i c_i phi(x_i) / x_i^2 over the pass's arms and the pure
    /// dampers (not the slow arms: their lump has its own), N/m.
    pub ca_sum: f64,
}

impl ArmPass {
    /// Folds the step coefficients with springs `c` (N/m, all > 0);
    /// `ca_sum` is sum c da over the arms and the block's pure dampers.
    pub fn new(arms: &[ArmStep], c: &[f64], ca_sum: f64) -> ArmPass {
        let coef = arms
            .iter()
            .zip(c)
            .map(|(st, c)| {
                let dc = if *c > 0.0 { st.dc / c } else { 0.0 };
                [st.a, c * st.g, st.db, dc]
            })
            .collect::<Vec<_>>();
        let wide = coef
            .iter()
            .map(|c| std::array::from_fn(|k| c[k / 4]))
            .collect();
        ArmPass { coef, wide, ca_sum }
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
        for (i, co) in self.coef.iter().enumerate() {
            h[i % 2] += co[0] * f64::from(f[i * step]);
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
    /// ramp scaled, for its softening work). `inv_c` is 1 / c_i per arm.
    /// Without `RAMP`, `r` and `inv_c` are not read and the third value is
    /// 0. Every sum runs arm by arm with `f64::mul_add` (one rounding, as
    /// the FMA instruction), the order [`group_avx`] keeps in each lane,
    /// so every machine gives the same numbers.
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
        inv_c: &[f64],
    ) -> (f64, f64, f64) {
        let sds = s * ds;
        let (mut s_db, mut s_dc, mut s_h, mut s_e) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let inv_c = if RAMP { &inv_c[..self.coef.len()] } else { &[] };
        for (i, &[a, cg, db, dc]) in self.coef.iter().enumerate() {
            let k = i * step;
            let stored = f64::from(f[k]);
            let fo = if RAMP {
                s_e = (stored * inv_c[i]).mul_add(stored, s_e);
                r * stored
            } else {
                stored
            };
            s_db = db.mul_add(fo, s_db);
            s_dc = (dc * fo).mul_add(fo, s_dc);
            let new = a.mul_add(fo, cg * sds) as ArmForce;
            s_h = a.mul_add(f64::from(new), s_h);
            f[k] = new;
        }
        (
            sds * ds * self.ca_sum + (ds * s_db + inv_s * s_dc),
            s_h,
            s_e,
        )
    }
}

/// [`ArmPass::block`] for the four blocks of one half group (`f` from the
/// first one's first arm, [`half_len`] long, laid out as [`slot`] says:
/// arm i at `GROUP i`) in the four lanes of AVX registers:
/// `passes[c]` is block c's row (`SAME`: all four are `passes[0]`, whose
/// coefficients are then read four times over from `wide`; otherwise each
/// arm's four runs are transposed into lanes), `ds`, `sds` (s ds),
/// `inv_s` and `r` per lane, and `inv_c` the portable block's 1 / c_i,
/// each eight times over ([`group_times`]; `RAMP` only: an operand per arm,
/// not a broadcast). Returns, per lane, (`ds sum db f + inv_s sum (dc/c)
/// f^2`, `sum a f'`, `RAMP`: `sum f^2 inv_c`), each lane bitwise the
/// portable block's sums (the same operations in the same order: the
/// caller adds `s ds^2 ca`).
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn group_avx<const RAMP: bool, const SAME: bool>(
    passes: [&ArmPass; HALF],
    f: &mut [ArmForce],
    ds: std::arch::x86_64::__m256d,
    sds: std::arch::x86_64::__m256d,
    inv_s: std::arch::x86_64::__m256d,
    r: std::arch::x86_64::__m256d,
    inv_c: &[f64],
) -> [std::arch::x86_64::__m256d; 3] {
    use std::arch::x86_64::*;
    let arms = passes[0].coef.len();
    // Every row of a table has as many arms in state; the slices are cut
    // to them once, so no index is checked in the loop.
    let f = &mut f[..half_len(arms)];
    let inv_c = if RAMP { &inv_c[..GROUP * arms] } else { &[] };
    // SAFETY: AVX and FMA are present (the caller's contract); every load
    // and store is of four values inside the slices above, unaligned.
    unsafe {
        let (mut s_db, mut s_dc, mut s_h, mut s_e) = (
            _mm256_setzero_pd(),
            _mm256_setzero_pd(),
            _mm256_setzero_pd(),
            _mm256_setzero_pd(),
        );
        // One arm of the four blocks: its coefficients in lanes, its forces
        // loaded (and, with a ramp, rescaled), the sums and the new forces.
        macro_rules! arm {
            ($i:expr, $coef:expr) => {{
                let i = $i;
                let [a, cg, db, dc] = $coef;
                let p = f.as_mut_ptr().add(GROUP * i);
                let stored = _mm256_cvtps_pd(_mm_loadu_ps(p));
                let fo = if RAMP {
                    let ic = _mm256_loadu_pd(inv_c.as_ptr().add(GROUP * i));
                    s_e = _mm256_fmadd_pd(_mm256_mul_pd(stored, ic), stored, s_e);
                    _mm256_mul_pd(r, stored)
                } else {
                    stored
                };
                s_db = _mm256_fmadd_pd(db, fo, s_db);
                s_dc = _mm256_fmadd_pd(_mm256_mul_pd(dc, fo), fo, s_dc);
                // Rounded to the stored precision as `as` rounds (to
                // nearest), and the sum made of what is stored.
                let kept = _mm256_cvtpd_ps(_mm256_fmadd_pd(a, fo, _mm256_mul_pd(cg, sds)));
                s_h = _mm256_fmadd_pd(a, _mm256_cvtps_pd(kept), s_h);
                _mm_storeu_ps(p, kept);
            }};
        }
        let ahead = PREFETCH_GROUPS * GROUP * arms;
        if SAME {
            // The coefficients stored four times over, so each is an operand
            // read from memory (no broadcast of its own); two arms a round
            // (their forces 64 bytes, with the other half's: a prefetch
            // for each 32, as the span may cross a line).
            // (A macro, not a closure: a closure would not inherit the
            // caller's target features.)
            let wide = &passes[0].wide[..arms];
            macro_rules! coef {
                ($i:expr) => {{
                    let w = wide.as_ptr().add($i) as *const f64;
                    [
                        _mm256_loadu_pd(w),
                        _mm256_loadu_pd(w.add(4)),
                        _mm256_loadu_pd(w.add(8)),
                        _mm256_loadu_pd(w.add(12)),
                    ]
                }};
            }
            // Counted in pairs (one induction variable: a loop test of
            // i + 2 <= arms cost three instructions more per pair).
            for k in 0..arms / 2 {
                let i = 2 * k;
                let p = f.as_ptr().add(GROUP * i);
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(ahead) as *const i8);
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(ahead + GROUP) as *const i8);
                arm!(i, coef!(i));
                arm!(i + 1, coef!(i + 1));
            }
            if arms % 2 == 1 {
                let i = arms - 1;
                let p = f.as_ptr().add(GROUP * i);
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(ahead) as *const i8);
                arm!(i, coef!(i));
            }
        } else {
            let co = passes.map(|p| &p.coef[..arms]);
            for i in 0..arms {
                let ld = |c: usize| co[c].as_ptr().add(i) as *const f64;
                let q = [
                    _mm256_loadu_pd(ld(0)),
                    _mm256_loadu_pd(ld(1)),
                    _mm256_loadu_pd(ld(2)),
                    _mm256_loadu_pd(ld(3)),
                ];
                // [a0 a1 db0 db1], [cg0 cg1 dc0 dc1], and the same of 2, 3.
                let (t0, t1) = (
                    _mm256_unpacklo_pd(q[0], q[1]),
                    _mm256_unpackhi_pd(q[0], q[1]),
                );
                let (t2, t3) = (
                    _mm256_unpacklo_pd(q[2], q[3]),
                    _mm256_unpackhi_pd(q[2], q[3]),
                );
                let p = f.as_ptr().add(GROUP * i);
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(ahead) as *const i8);
                arm!(
                    i,
                    [
                        _mm256_permute2f128_pd::<0x20>(t0, t2),
                        _mm256_permute2f128_pd::<0x20>(t1, t3),
                        _mm256_permute2f128_pd::<0x31>(t0, t2),
                        _mm256_permute2f128_pd::<0x31>(t1, t3),
                    ]
                );
            }
        }
        let d = _mm256_add_pd(_mm256_mul_pd(ds, s_db), _mm256_mul_pd(inv_s, s_dc));
        [d, s_h, s_e]
    }
}

/// [`group_avx`] for the eight blocks of one whole group (`f`, `GROUP
/// arms` long from its first arm) in the eight lanes of AVX-512 registers,
/// their rows `passes[0]` and, with `TWO`, `passes[1]` in the lanes whose
/// bit of `second` is set: each coefficient broadcast from its row (and
/// with `TWO` the two blended), `inv_c` eight times over as there. Returns
/// what `group_avx` returns, per lane, each lane bitwise the portable
/// block's sums.
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn group_avx512<const RAMP: bool, const TWO: bool>(
    passes: [&ArmPass; 2],
    second: u8,
    f: &mut [ArmForce],
    ds: std::arch::x86_64::__m512d,
    sds: std::arch::x86_64::__m512d,
    inv_s: std::arch::x86_64::__m512d,
    r: std::arch::x86_64::__m512d,
    inv_c: &[f64],
) -> [std::arch::x86_64::__m512d; 3] {
    use std::arch::x86_64::*;
    let arms = passes[0].coef.len();
    let f = &mut f[..GROUP * arms];
    let inv_c = if RAMP { &inv_c[..GROUP * arms] } else { &[] };
    // Every row of a table has as many arms in state.
    let other = &passes[1].coef[..if TWO { arms } else { 0 }];
    let ahead = PREFETCH_GROUPS * GROUP * arms;
    // SAFETY: AVX-512F is present (the caller's contract); every load and
    // store is of eight values inside the slices above, unaligned.
    unsafe {
        let (mut s_db, mut s_dc, mut s_h, mut s_e) = (
            _mm512_setzero_pd(),
            _mm512_setzero_pd(),
            _mm512_setzero_pd(),
            _mm512_setzero_pd(),
        );
        for (i, &[a, cg, db, dc]) in passes[0].coef.iter().enumerate() {
            // Broadcasts the compiler folds into the instructions' operands
            // (one row), or the second row's in its lanes.
            macro_rules! coef {
                ($x:expr, $k:expr) => {
                    if TWO {
                        _mm512_mask_blend_pd(
                            second,
                            _mm512_set1_pd($x),
                            _mm512_set1_pd(other.get_unchecked(i)[$k]),
                        )
                    } else {
                        _mm512_set1_pd($x)
                    }
                };
            }
            let (a, cg, db, dc) = (coef!(a, 0), coef!(cg, 1), coef!(db, 2), coef!(dc, 3));
            let p = f.as_mut_ptr().add(GROUP * i);
            _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(ahead) as *const i8);
            let stored = _mm512_cvtps_pd(_mm256_loadu_ps(p));
            let fo = if RAMP {
                let ic = _mm512_loadu_pd(inv_c.as_ptr().add(GROUP * i));
                s_e = _mm512_fmadd_pd(_mm512_mul_pd(stored, ic), stored, s_e);
                _mm512_mul_pd(r, stored)
            } else {
                stored
            };
            s_db = _mm512_fmadd_pd(db, fo, s_db);
            s_dc = _mm512_fmadd_pd(_mm512_mul_pd(dc, fo), fo, s_dc);
            let kept = _mm512_cvtpd_ps(_mm512_fmadd_pd(a, fo, _mm512_mul_pd(cg, sds)));
            s_h = _mm512_fmadd_pd(a, _mm512_cvtps_pd(kept), s_h);
            _mm256_storeu_ps(p, kept);
        }
        let d = _mm512_add_pd(_mm512_mul_pd(ds, s_db), _mm512_mul_pd(inv_s, s_dc));
        [d, s_h, s_e]
    }
}

/// Each value of `x` [`GROUP`] times over, in order: a per-arm array as the
/// vector kernels read it, one value per lane of a group ([`group_avx`]
/// reads the first four of each).
pub(crate) fn group_times(x: &[f64]) -> Vec<f64> {
    x.iter().flat_map(|&v| [v; GROUP]).collect()
}

/// Whether this CPU runs the AVX-512 kernels too ([`group_avx512`]): AVX-512F
/// and AVX2 besides AVX and FMA (checked once, then cached by std).
#[inline]
pub fn wide_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        // The AVX-512 code uses AVX2 too (a VM may hide either bit).
        simd_available()
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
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
