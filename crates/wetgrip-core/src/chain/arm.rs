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
/// and the same folded with the springs, laid out per coefficient so the
/// structured step's inner loop streams them (no division in it).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmRow {
    /// Per-term coefficients.
    pub arms: Vec<ArmStep>,
    /// sum_i c_i g_i of a column at unit strain scale, N/m.
    pub column_stiffness: f64,
    /// sum_i c_ki g_i of a link at unit strain scale, N/m.
    pub link_stiffness: f64,
    /// Pass coefficients of the arms after the table's fast ones, for the
    /// column springs; a link's springs are `ChainModel::link_ratio` times
    /// these, so the link pass runs on them with its strain scale times that
    /// ratio (one copy of the coefficients per bin: half the memory a hot
    /// run's rows take).
    pub column: ArmPass,
    /// The fast column arms, lumped.
    pub column_fast: FastLump,
    /// The fast link arms, lumped.
    pub link_fast: FastLump,
    /// a_T / dt, 1/s: a fast arm's force after a step with stretch
    /// increment ds at strain scale s is c_i tau_ref_i W, W = (a_T / dt) s ds.
    pub fast_rate: f64,
}

/// The value below which exp(-dt/tau) makes an arm a pure damper.
///
/// Such an arm forgets its force within the step: its new force is
/// a f + c g s ds with a f below 1e-20 of the force the step's stretch gives,
/// and g = (1 - a) tau / dt. Dropping terms of that relative size leaves
/// f = c tau_ref (a_T / dt) s ds, the same shape c_i tau_ref_i for every
/// fast arm: one value W per column or link carries them all, whatever
/// the temperature bin or step size. They need no state of their own.
pub const FAST_A: f64 = 1e-20;

/// The sums over the fast arms (forces c_i tau_ref_i W) that the step, the
/// history and the dissipation need, for one temperature bin.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FastLump {
    /// sum db_i c_i tau_i, N s/m: times W ds, the f ds db dissipation term.
    pub q_db: f64,
    /// sum dc_i c_i tau_i^2, N s^2/m: times W^2 / s, the f^2 dc / c term.
    pub q_dc: f64,
    /// sum a_i c_i tau_i, N s/m: times the new W, the history sum a f.
    pub q_a: f64,
}

impl FastLump {
    /// The sums for step coefficients `arms`, springs `c` (N/m) and
    /// reference relaxation times `tau_ref` (s) of the fast arms.
    pub fn new(arms: &[ArmStep], c: &[f64], tau_ref: &[f64]) -> FastLump {
        let mut l = FastLump::default();
        for ((st, c), t) in arms.iter().zip(c).zip(tau_ref) {
            l.q_db += st.db * c * t;
            l.q_dc += st.dc * c * t * t;
            l.q_a += st.a * c * t;
        }
        l
    }
}

/// The coefficients of one pass (columns or links) over the arms, for
/// springs `c_i` at unit strain scale, in chunks of four arms (the last
/// chunk's unused lanes have every coefficient 0).
/// A chunk holds `[a, c g, db, dc / c]` for its four arms side by side, so a
/// row is one contiguous run of memory: rows of many temperatures stay
/// cache-friendly.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPass {
    /// Per chunk: exp(-dt/tau), c g (N/m), (1 - a)^2 / x, (1 - a^2) / (2 c) (m/N).
    pub chunks: Vec<[[f64; 4]; 4]>,
    /// sum_i c_i phi(x_i) / x_i^2, N/m.
    pub ca_sum: f64,
    arms: usize,
}

impl ArmPass {
    /// Folds the step coefficients with springs `c` (N/m, all > 0);
    /// `ca_sum` is sum c da over every arm of the block, lumped ones too.
    pub fn new(arms: &[ArmStep], c: &[f64], ca_sum: f64) -> ArmPass {
        let mut chunks = vec![[[0.0; 4]; 4]; arms.len().div_ceil(4)];
        for (i, (st, c)) in arms.iter().zip(c).enumerate() {
            let ch = &mut chunks[i / 4];
            let l = i % 4;
            ch[0][l] = st.a;
            ch[1][l] = c * st.g;
            ch[2][l] = st.db;
            ch[3][l] = if *c > 0.0 { st.dc / c } else { 0.0 };
        }
        ArmPass {
            chunks,
            ca_sum,
            arms: arms.len(),
        }
    }

    /// Arms in a block.
    pub fn arms(&self) -> usize {
        self.arms
    }

    /// sum_i a_i f_i over a block's forces `f` (N): the history term.
    pub fn dot_a(&self, f: &[f64]) -> f64 {
        // Four partial sums: one would be a chain of dependent adds.
        let mut acc = [0.0f64; LANES];
        for (fk, ch) in f.chunks(LANES).zip(&self.chunks) {
            for (l, x) in fk.iter().enumerate() {
                acc[l] += ch[0][l] * x;
            }
        }
        (acc[0] + acc[1]) + (acc[2] + acc[3])
    }

    /// Length a block's slice must have for [`ArmPass::update`]: the arms
    /// rounded up to whole chunks. The last chunk reads (never writes) up to
    /// three values past the block, which its zero coefficients cancel: an
    /// array of blocks needs that many spare values at its end.
    pub fn span(&self) -> usize {
        LANES * self.chunks.len()
    }

    /// Updates the arm forces `f[..arms]` (N; the block of one column or
    /// link, `f` at least [`ArmPass::span`] long, finite) whose stretch grew
    /// by `ds` (m) at strain scale `s` (`inv_s` = 1/s); returns (dissipation
    /// J, sum_i a_i f_i of the new forces N).
    ///
    /// `D = s ds^2 sum c da + ds sum db f + (1/s) sum (dc/c) f^2` with the old
    /// forces.
    #[inline]
    pub fn update(&self, f: &mut [f64], ds: f64, s: f64, inv_s: f64) -> (f64, f64) {
        // SAFETY: the portable kernel has no requirement.
        unsafe { self.kernel::<false>(f, ds, s, inv_s) }
    }

    /// [`ArmPass::update`] with the kernel chosen at compile time: `SIMD`
    /// uses 256-bit AVX registers, one chunk per instruction, and gives
    /// bitwise the portable kernel's numbers: the same operations in the
    /// same order per lane, with the same fused multiply-adds (the portable
    /// kernel's `f64::mul_add` rounds once, as the FMA instruction does, so
    /// every machine gives the same numbers; it is slow only on x86 without
    /// FMA, which then runs the portable kernel).
    ///
    /// # Safety
    /// With `SIMD` the CPU must have AVX and FMA.
    #[inline(always)]
    pub(crate) unsafe fn kernel<const SIMD: bool>(
        &self,
        f: &mut [f64],
        ds: f64,
        s: f64,
        inv_s: f64,
    ) -> (f64, f64) {
        let sds = s * ds;
        if self.chunks.is_empty() {
            return (sds * ds * self.ca_sum, 0.0);
        }
        let f = &mut f[..LANES * self.chunks.len()];
        let tail = self.arms % LANES;
        #[cfg(target_arch = "x86_64")]
        let [vd, vh] = if SIMD {
            // SAFETY: the caller guarantees AVX and FMA.
            unsafe { chunks_avx(f, &self.chunks, tail, sds, ds, inv_s) }
        } else {
            chunks_portable(f, &self.chunks, tail, sds, ds, inv_s)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let [vd, vh] = chunks_portable(f, &self.chunks, tail, sds, ds, inv_s);
        let sum = |v: [f64; 4]| (v[0] + v[1]) + (v[2] + v[3]);
        (sds * ds * self.ca_sum + sum(vd), sum(vh))
    }
}

/// Lanes per chunk of arms.
pub const LANES: usize = 4;

/// The lane sums of [`ArmPass::kernel`]: `ds db f + inv_s (dc/c) f^2` and
/// `a f'` per lane. `tail` (0 to 3) is how many lanes of the last chunk
/// belong to the block (0: all four).
#[inline(always)]
fn chunks_portable(
    f: &mut [f64],
    co: &[[[f64; LANES]; 4]],
    tail: usize,
    sds: f64,
    ds: f64,
    inv_s: f64,
) -> [[f64; LANES]; 2] {
    let (mut s_db, mut s_dc, mut s_h) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
    let (fc, _) = f.as_chunks_mut::<LANES>();
    let last = co.len() - 1;
    for (k, (fk, [a, cg, db, dc])) in fc.iter_mut().zip(co).enumerate() {
        let mut new = [0.0f64; LANES];
        for l in 0..LANES {
            let fo = fk[l];
            s_db[l] = db[l].mul_add(fo, s_db[l]);
            s_dc[l] = (dc[l] * fo).mul_add(fo, s_dc[l]);
            new[l] = a[l].mul_add(fo, cg[l] * sds);
            s_h[l] = a[l].mul_add(new[l], s_h[l]);
        }
        let keep = if k == last && tail > 0 { tail } else { LANES };
        fk[..keep].copy_from_slice(&new[..keep]);
    }
    let mut d = [0.0f64; LANES];
    for l in 0..LANES {
        d[l] = ds * s_db[l] + inv_s * s_dc[l];
    }
    [d, s_h]
}

/// [`chunks_portable`] in AVX registers.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn chunks_avx(
    f: &mut [f64],
    co: &[[[f64; LANES]; 4]],
    tail: usize,
    sds: f64,
    ds: f64,
    inv_s: f64,
) -> [[f64; LANES]; 2] {
    use std::arch::x86_64::*;
    let (fc, _) = f.as_chunks_mut::<LANES>();
    let last = co.len() - 1;
    // SAFETY: AVX and FMA are present (the caller's contract); every pointer is to a
    // whole [f64; 4] in bounds, and the loads and stores are unaligned ones.
    unsafe {
        let vs = _mm256_set1_pd(sds);
        let (mut s_db, mut s_dc, mut s_h) = (
            _mm256_setzero_pd(),
            _mm256_setzero_pd(),
            _mm256_setzero_pd(),
        );
        for (k, (fk, [a, cg, db, dc])) in fc.iter_mut().zip(co).enumerate() {
            let fo = _mm256_loadu_pd(fk.as_ptr());
            let a = _mm256_loadu_pd(a.as_ptr());
            let cg = _mm256_loadu_pd(cg.as_ptr());
            let db = _mm256_loadu_pd(db.as_ptr());
            let dc = _mm256_loadu_pd(dc.as_ptr());
            s_db = _mm256_fmadd_pd(db, fo, s_db);
            s_dc = _mm256_fmadd_pd(_mm256_mul_pd(dc, fo), fo, s_dc);
            let fnew = _mm256_fmadd_pd(a, fo, _mm256_mul_pd(cg, vs));
            s_h = _mm256_fmadd_pd(a, fnew, s_h);
            let p = fk.as_mut_ptr();
            if k < last || tail == 0 {
                _mm256_storeu_pd(p, fnew);
            } else {
                // Only the block's lanes: the rest belong to the next block.
                let lo = _mm256_castpd256_pd128(fnew);
                match tail {
                    1 => _mm_store_sd(p, lo),
                    2 => _mm_storeu_pd(p, lo),
                    _ => {
                        _mm_storeu_pd(p, lo);
                        _mm_store_sd(p.add(2), _mm256_extractf128_pd::<1>(fnew));
                    }
                }
            }
        }
        let d = _mm256_add_pd(
            _mm256_mul_pd(_mm256_set1_pd(ds), s_db),
            _mm256_mul_pd(_mm256_set1_pd(inv_s), s_dc),
        );
        let mut out = [[0.0f64; LANES]; 2];
        _mm256_storeu_pd(out[0].as_mut_ptr(), d);
        _mm256_storeu_pd(out[1].as_mut_ptr(), s_h);
        out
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
mod tests {
    use super::*;

    #[test]
    fn phi_series_and_closed_form_agree_at_the_switch() {
        let x = 0.1f64;
        let closed = x + 2.0 * (-x).exp_m1() - 0.5 * (-2.0 * x).exp_m1();
        let series = phi(0.0999999999);
        assert!((closed / series - 1.0).abs() < 1e-8, "{closed} {series}");
        // Leading term x^3/3 for tiny x.
        assert!((phi(1e-6) / (1e-18 / 3.0) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn g_is_accurate_for_slow_arms() {
        // The naive (1 - e^-x)/x loses digits at x = 1e-11.
        let s = ArmStep::new(1e4, 1e-7);
        assert!((s.g - (1.0 - 0.5e-11)).abs() < 1e-15);
        let fast = ArmStep::new(1e-12, 1e-3);
        assert_eq!(fast.a, 0.0);
        assert!((fast.g - 1e-9).abs() < 1e-24);
    }

    #[test]
    fn dissipation_matches_quadrature_of_the_exact_path() {
        // Stretch linear in time: s(t) = s0 + r t. The arm force obeys
        // f' = c r - f / tau; dissipation rate f^2 / (c tau). Integrate finely.
        let (c, tau, dt, f0, ds) = (2.5e5, 3e-4, 1e-3, 120.0, 2e-5);
        let step = ArmStep::new(tau, dt);
        let r = ds / dt;
        let n = 200_000;
        let h = dt / n as f64;
        let mut f = f0;
        let mut d = 0.0;
        for _ in 0..n {
            // Exact force at the sub-step ends; trapezoid of f^2.
            let a = (-h / tau).exp();
            let f1 = a * f + c * r * tau * (1.0 - a);
            d += 0.5 * h * (f * f + f1 * f1) / (c * tau);
            f = f1;
        }
        let exact = step.dissipation(c, f0, ds);
        assert!((exact / d - 1.0).abs() < 1e-8, "{exact} vs {d}");
        // The exact update gives the same end force.
        let f_end = step.a * f0 + c * step.g * ds;
        assert!((f_end / f - 1.0).abs() < 1e-10);
    }

    #[test]
    fn pass_kernel_equals_the_arm_by_arm_update() {
        let material = crate::material::Material::builtin();
        let model = crate::chain::model::ChainModel::new(
            &material,
            &crate::chain::ChainSettings::default(),
        );
        let mut rng = crate::texture::synth::SplitMix64::new(8);
        let row = model.arm_row(300.0, 1.65e-6, 0);
        // Links: the column coefficients at strain scale s times the ratio.
        let pass = &row.column;
        for (c, k) in [(&model.c_arm, 1.0), (&model.ck_arm, model.link_ratio)] {
            for _ in 0..200 {
                let f: Vec<f64> = (0..pass.span() + 3)
                    .map(|_| (rng.next_f64() - 0.5) * 100.0)
                    .collect();
                let (ds, s) = ((rng.next_f64() - 0.5) * 1e-6, 0.5 + rng.next_f64());
                let mut g = f.clone();
                let (d, h) = pass.update(&mut g, ds, s * k, 1.0 / (s * k));
                let (mut d_ref, mut h_ref) = (0.0, 0.0);
                for (i, st) in row.arms.iter().enumerate() {
                    d_ref += st.dissipation(s * c[i], f[i], ds);
                    let f_new = st.a * f[i] + s * c[i] * st.g * ds;
                    assert!((g[i] - f_new).abs() <= 1e-12 * f_new.abs().max(1e-9));
                    h_ref += st.a * f_new;
                }
                assert!((d / d_ref - 1.0).abs() < 1e-10, "{d} vs {d_ref}");
                assert!(
                    (h - h_ref).abs() < 1e-10 * h_ref.abs().max(1e-6),
                    "{h} vs {h_ref}"
                );
            }
        }
    }

    #[test]
    fn avx_kernel_is_bitwise_the_portable_kernel() {
        if !simd_available() {
            eprintln!("no AVX and FMA on this CPU: nothing to compare");
            return;
        }
        let material = crate::material::Material::builtin();
        let model = crate::chain::model::ChainModel::new(
            &material,
            &crate::chain::ChainSettings::default(),
        );
        let mut rng = crate::texture::synth::SplitMix64::new(3);
        for (dt, t_k) in [(1.65e-6, 293.15), (5.5e-8, 310.0), (5e-4, 280.0)] {
            let row = model.arm_row(t_k, dt, 0);
            // Links run the column coefficients at strain scale s times
            // link_ratio: both kinds of scale.
            let pass = &row.column;
            for k in 0..500 {
                // The block and the values after it that its last chunk reads.
                let f: Vec<f64> = (0..pass.span() + 2)
                    .map(|_| (rng.next_f64() - 0.5) * 10f64.powf(4.0 * rng.next_f64()))
                    .collect();
                let ds = (rng.next_f64() - 0.5) * 1e-6;
                let link = if k % 2 == 1 { model.link_ratio } else { 1.0 };
                let s = (0.5 + rng.next_f64()) * link;
                let (mut fa, mut fb) = (f.clone(), f.clone());
                // SAFETY: AVX and FMA were detected above.
                let a = unsafe { pass.kernel::<true>(&mut fa, ds, s, 1.0 / s) };
                // SAFETY: the portable kernel has no requirement.
                let b = unsafe { pass.kernel::<false>(&mut fb, ds, s, 1.0 / s) };
                assert_eq!(
                    [a.0.to_bits(), a.1.to_bits()],
                    [b.0.to_bits(), b.1.to_bits()]
                );
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                // Past the block nothing is written.
                assert_eq!(bits(&fa[pass.arms()..]), bits(&f[pass.arms()..]));
                assert_ne!(bits(&fa[..pass.arms()]), bits(&f[..pass.arms()]));
                assert_eq!(bits(&fa), bits(&fb));
            }
        }
    }

    #[test]
    fn dissipation_is_never_negative() {
        // Deterministic sweep over tau/dt from 1e-16 to 1e17, forces and
        // increments of both signs and wide magnitudes.
        let mut rng = crate::texture::synth::SplitMix64::new(11);
        for e in -16..=17 {
            let tau = 10f64.powi(e);
            let s = ArmStep::new(tau, 1.0);
            for _ in 0..200 {
                let c = 10f64.powf(3.0 + 6.0 * rng.next_f64());
                let f = (rng.next_f64() - 0.5) * 10f64.powf(6.0 * rng.next_f64());
                let ds = (rng.next_f64() - 0.5) * 10f64.powf(-9.0 + 6.0 * rng.next_f64());
                let d = s.dissipation(c, f, ds);
                assert!(
                    d >= 0.0,
                    "tau/dt = 1e{e}: D = {d} for c {c}, f {f}, ds {ds}"
                );
            }
        }
    }
}
