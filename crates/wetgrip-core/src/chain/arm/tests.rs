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

/// The pass kernel in single precision ([`ArmCoef`]) against the exact
/// update in f64, arm by arm, within the bounds its roundings give (u =
/// 2^-24, n arms, gamma_k = k u / (1 - k u)):
/// - each new force f' = (f + cg sds) - (1 - a) f, with cg, sds and 1 - a
///   rounded once each and two roundings of the fused operations, is off
///   by at most 4 u |cg s ds| + 3 u |f| (first order);
/// - the dissipation's sums, n fused steps over products of rounded
///   coefficients, by gamma_(n+2) of the sums of their terms' magnitudes;
/// - the history sum a f' over the kept forces by gamma_(n+1) of sum |a f'|.
///
/// An arm with tau >> dt (x = 1e-7 here, a rounded to single precision
/// would be 1) relaxes by its 1 - a, not by a's rounding.
#[test]
fn the_single_precision_update_is_within_its_bound() {
    let material = crate::material::Material::builtin();
    let model =
        crate::chain::model::ChainModel::new(&material, &crate::chain::ChainSettings::default());
    let mut rng = crate::texture::synth::SplitMix64::new(8);
    let u = f64::from(ArmCoef::EPSILON) / 2.0;
    let gamma = |k: usize| k as f64 * u / (1.0 - k as f64 * u);
    let row = model.arm_row(300.0, 1.65e-6, 0, 0);
    // Links: the column coefficients at strain scale s times the ratio.
    let pass = &row.column;
    let n = pass.arms();
    for (c, k) in [(&model.c_arm, 1.0), (&model.ck_arm, model.link_ratio)] {
        for _ in 0..200 {
            let f: Vec<ArmForce> = (0..n)
                .map(|_| ((rng.next_f64() - 0.5) * 100.0) as ArmForce)
                .collect();
            let (ds, s) = ((rng.next_f64() - 0.5) * 1e-6, 0.5 + rng.next_f64());
            let mut g = f.clone();
            let (d, h) = pass.update(&mut g, ds, s * k, 1.0 / (s * k));
            let (mut d_ref, mut h_ref, mut d_mag, mut h_mag) = (0.0, 0.0, 0.0, 0.0);
            for (i, st) in row.arms.iter().enumerate() {
                let (fo, kept) = (f64::from(f[i]), f64::from(g[i]));
                d_ref += st.dissipation(s * c[i], fo, ds);
                d_mag += (fo * ds * st.db).abs() + fo * fo * st.dc / (s * c[i]);
                let cgsds = s * c[i] * st.g * ds;
                let f_new = st.a * fo + cgsds;
                let bound = 4.0 * u * cgsds.abs() + 3.0 * u * fo.abs();
                assert!(
                    (kept - f_new).abs() <= bound * (1.0 + 1e-6) + 1e-30,
                    "arm {i}: {kept} vs {f_new}, bound {bound}"
                );
                // The history sum is made of what is kept.
                h_ref += st.a * kept;
                h_mag += (st.a * kept).abs();
            }
            let d_bound = gamma(n + 2) * d_mag + 1e-12 * d_ref.abs();
            assert!(
                (d - d_ref).abs() <= d_bound,
                "{d} vs {d_ref}, bound {d_bound}"
            );
            let h_bound = gamma(n + 1) * h_mag + 1e-12 * h_ref.abs();
            assert!(
                (h - h_ref).abs() <= h_bound,
                "{h} vs {h_ref}, bound {h_bound}"
            );
        }
    }
    // A slow arm: x = dt / tau = 1e-7, where 1 - a from a in single
    // precision would be off by a fifth (its spacing below 1 is 6e-8); the
    // pass keeps 1 - a itself, to its rounding.
    let x = 1e-7;
    let st = ArmStep::new(1.0, x);
    let exact = -(-x).exp_m1();
    let slow = ArmPass::new(&[st], &[2.0e5], 0.0);
    let kept = f64::from(slow.coef[0][0]);
    assert!(
        (kept - exact).abs() <= 1.01 * u * exact,
        "{kept} vs {exact}"
    );
    let from_a = 1.0 - f64::from(st.a as ArmCoef);
    assert!((from_a - exact).abs() > 0.1 * exact, "{from_a} vs {exact}");
}

/// Arm i of block c of a group at `8 i + c` ([`slot`]), every value in
/// exactly one place, and a half group's slice ([`half_len`]) inside the
/// array.
#[test]
fn the_layout_puts_every_arm_of_every_block_in_its_own_place() {
    for (blocks, stride) in [(1, 3), (4, 5), (7, 2), (9, 11), (5, 0), (12, 4), (17, 1)] {
        let len = state_len(blocks, stride);
        assert_eq!(len, blocks.div_ceil(GROUP) * GROUP * stride);
        let mut seen = vec![false; len];
        for j in 0..blocks {
            for i in 0..stride {
                let k = slot(stride, j, i);
                assert_eq!(k, (j / 8) * 8 * stride + 8 * i + j % 8);
                assert!(!seen[k], "block {j} arm {i} shares its place");
                seen[k] = true;
            }
            assert!(block_at(stride, j) <= len);
            if j % HALF == 0 {
                assert!(block_at(stride, j) + half_len(stride) <= len);
            }
        }
    }
}

/// A vector kernel test's random inputs for one group of `arms` arms per
/// block: the forces (a whole group's, magnitudes over four decades), and
/// per lane (`N` blocks) ds, s (times `link`, the link pass's scale) and a
/// ramp's r, in that order from `rng`.
#[allow(clippy::type_complexity)]
fn kernel_inputs<const N: usize>(
    rng: &mut crate::texture::synth::SplitMix64,
    arms: usize,
    link: f64,
) -> (Vec<ArmForce>, [f64; N], [f64; N], [f64; N]) {
    let f: Vec<ArmForce> = (0..GROUP * arms)
        .map(|_| ((rng.next_f64() - 0.5) * 10f64.powf(4.0 * rng.next_f64())) as ArmForce)
        .collect();
    let mut lane = || [0; N].map(|_| rng.next_f64());
    let ds = lane().map(|x| (x - 0.5) * 1e-6);
    let s = lane().map(|x| (0.5 + x) * link);
    let r = lane().map(|x| 0.7 + 0.6 * x);
    (f, ds, s, r)
}

/// The portable block kernel on the `N` blocks of a group from block
/// `first` (block c's row `pass_of(c)`; per block `ds`, `s` and, with a
/// ramp, `r`): the forces after it, and per block (d, h, e), the reference
/// the vector kernels' tests compare with.
fn portable_blocks<'p, const N: usize>(
    pass_of: &dyn Fn(usize) -> &'p ArmPass,
    f: &[ArmForce],
    first: usize,
    (ds, s): ([f64; N], [f64; N]),
    r: Option<[f64; N]>,
    inv_c: &[ArmCoef],
) -> (Vec<ArmForce>, [[f64; N]; 3]) {
    let mut forces = f.to_vec();
    let mut sums = [[0.0f64; N]; 3];
    for c in 0..N {
        let block = if r.is_some() {
            ArmPass::block::<true>
        } else {
            ArmPass::block::<false>
        };
        let rc = r.map_or(1.0, |r| r[c]);
        let (d, h, e) = block(
            pass_of(c),
            &mut forces[first + c..],
            GROUP,
            ds[c],
            s[c],
            1.0 / s[c],
            rc,
            inv_c,
        );
        (sums[0][c], sums[1][c], sums[2][c]) = (d, h, e);
    }
    (forces, sums)
}

/// Asserts that a vector kernel's forces and per-lane sums `got` (sum db
/// f, sum (dc/c) f^2, sum a f', sum f^2 inv_c) are bitwise the portable
/// ones `want` ([`portable_blocks`]) once combined as the passes combine
/// them (the s ds^2 ca term and the scaled sums, in f64, the portable
/// block's order), and that it moved the forces `before` (when there are
/// arms).
fn assert_kernel_is_portable<'p, const N: usize>(
    what: &str,
    before: &[ArmForce],
    got: (&[ArmForce], [[f64; N]; 4]),
    want: (&[ArmForce], [[f64; N]; 3]),
    pass_of: &dyn Fn(usize) -> &'p ArmPass,
    (ds, s): ([f64; N], [f64; N]),
) {
    let bits = |v: &[ArmForce]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(got.0), bits(want.0), "forces, {what}");
    if !before.is_empty() {
        assert_ne!(bits(got.0), bits(before), "the forces moved, {what}");
    }
    for c in 0..N {
        let ca = s[c] * ds[c] * ds[c] * pass_of(c).ca_sum;
        let (g, w) = (got.1, want.1);
        let d = ca + (ds[c] * g[0][c] + (1.0 / s[c]) * g[1][c]);
        assert_eq!(d.to_bits(), w[0][c].to_bits(), "d, lane {c}, {what}");
        assert_eq!(g[2][c].to_bits(), w[1][c].to_bits(), "h, lane {c}, {what}");
        assert_eq!(g[3][c].to_bits(), w[2][c].to_bits(), "e, lane {c}, {what}");
    }
}

/// The rows and the stateful arms' 1 / c in the kernels' precision, each
/// eight times over, for the vector kernels' tests: at step `dt` with
/// `fast` and `slow` arms lumped, one row per temperature of `t_k`.
fn kernel_rows(
    model: &crate::chain::model::ChainModel,
    (dt, fast, slow): (f64, usize, usize),
    t_k: &[f64],
) -> (Vec<ArmRow>, Vec<ArmCoef>) {
    let rows = t_k
        .iter()
        .map(|&t| model.arm_row(t, dt, fast, slow))
        .collect();
    let inv_c = &model.inv_c_arm[fast..model.arms() - slow];
    (rows, group_times(inv_c))
}

/// The four-lane group kernel is, lane by lane, the portable block kernel
/// on the half group's blocks (bitwise: arrays, sums), either half of a
/// group, with four blocks of one row (coefficients read eight times over)
/// and of four rows (transposed), with and without a ramp, at several step
/// sizes, temperatures and lumps.
#[test]
fn the_four_lane_kernel_is_bitwise_the_portable_kernel() {
    if !simd_available() {
        eprintln!("no AVX and FMA on this CPU: nothing to compare");
        return;
    }
    let material = crate::material::Material::builtin();
    let model =
        crate::chain::model::ChainModel::new(&material, &crate::chain::ChainSettings::default());
    let mut rng = crate::texture::synth::SplitMix64::new(3);
    for lumps in [(1.65e-6, 0, 0), (5.5e-8, 3, 2), (5e-4, 5, 6)] {
        let (rows, inv_c_wide) = kernel_rows(&model, lumps, &[293.15, 310.0, 280.0, 330.0]);
        let arms = rows[0].column.arms();
        for k in 0..400 {
            let mixed = k % 2 == 1;
            // The group's first half, or its second (the slice from its
            // first arm is then exactly `half_len` long).
            let half = if k % 4 >= 2 { HALF } else { 0 };
            let passes: [&ArmPass; 4] = if mixed {
                [0, 1, 2, 3].map(|c| &rows[c].column)
            } else {
                [&rows[k % 4].column; 4]
            };
            let link = if k % 3 == 1 { model.link_ratio } else { 1.0 };
            let (f, ds, s, r) = kernel_inputs::<HALF>(&mut rng, arms, link);
            let pass_of = |c: usize| passes[c];
            for ramp in [false, true] {
                let (portable, want) =
                    portable_blocks(&pass_of, &f, half, (ds, s), ramp.then_some(r), &inv_c_wide);
                let mut avx = f.clone();
                // SAFETY: AVX and FMA were detected above; the group holds
                // four values per arm.
                let got = unsafe {
                    use std::arch::x86_64::*;
                    let v = |x: [f64; 4]| _mm256_cvtpd_ps(_mm256_loadu_pd(x.as_ptr()));
                    let sds = v([0, 1, 2, 3].map(|c| s[c] * ds[c]));
                    let rv = v(if ramp { r } else { [1.0; 4] });
                    macro_rules! group {
                        ($ramp:literal, $same:literal) => {
                            group4::<$ramp, $same>(passes, &mut avx[half..], sds, rv, &inv_c_wide)
                        };
                    }
                    let out = match (ramp, mixed) {
                        (false, false) => group!(false, true),
                        (false, true) => group!(false, false),
                        (true, false) => group!(true, true),
                        (true, true) => group!(true, false),
                    };
                    out.map(|x| {
                        let mut a = [0.0f32; 4];
                        _mm_storeu_ps(a.as_mut_ptr(), x);
                        a.map(f64::from)
                    })
                };
                assert_kernel_is_portable(
                    &format!("ramp {ramp}, mixed {mixed}, half {half}"),
                    if arms > 0 { &f } else { &[] },
                    (&avx, got),
                    (&portable, want),
                    &pass_of,
                    (ds, s),
                );
            }
        }
    }
}

/// The eight-lane group kernel is, lane by lane, the portable block kernel
/// on the whole group's eight blocks in one row (bitwise: arrays, sums),
/// with and without a ramp, at several step sizes, temperatures and lumps.
#[test]
fn the_eight_lane_kernel_is_bitwise_the_portable_kernel() {
    if !simd_available() {
        eprintln!("no AVX and FMA on this CPU: nothing to compare");
        return;
    }
    let material = crate::material::Material::builtin();
    let model =
        crate::chain::model::ChainModel::new(&material, &crate::chain::ChainSettings::default());
    let mut rng = crate::texture::synth::SplitMix64::new(5);
    for lumps in [(1.65e-6, 0, 0), (5.5e-8, 3, 2), (5e-4, 5, 6)] {
        let (rows, inv_c_wide) = kernel_rows(&model, lumps, &[293.15, 330.0]);
        let arms = rows[0].column.arms();
        for k in 0..400 {
            let pass = &rows[k % 2].column;
            let pass_of = |_: usize| pass;
            let link = if k % 3 == 1 { model.link_ratio } else { 1.0 };
            let (f, ds, s, r) = kernel_inputs::<GROUP>(&mut rng, arms, link);
            for ramp in [false, true] {
                let (portable, want) =
                    portable_blocks(&pass_of, &f, 0, (ds, s), ramp.then_some(r), &inv_c_wide);
                let mut avx = f.clone();
                // SAFETY: AVX and FMA were detected above; the group holds
                // eight values per arm.
                let got = unsafe {
                    use std::arch::x86_64::*;
                    let v = |x: [f64; GROUP]| {
                        let (lo, hi) = (
                            _mm256_loadu_pd(x.as_ptr()),
                            _mm256_loadu_pd(x[4..].as_ptr()),
                        );
                        _mm256_set_m128(_mm256_cvtpd_ps(hi), _mm256_cvtpd_ps(lo))
                    };
                    let sds = v(std::array::from_fn(|c| s[c] * ds[c]));
                    let rv = v(if ramp { r } else { [1.0; GROUP] });
                    let out = if ramp {
                        group8::<true>(pass, &mut avx, sds, rv, &inv_c_wide)
                    } else {
                        group8::<false>(pass, &mut avx, sds, rv, &inv_c_wide)
                    };
                    out.map(|x| {
                        let mut a = [0.0f32; GROUP];
                        _mm256_storeu_ps(a.as_mut_ptr(), x);
                        a.map(f64::from)
                    })
                };
                assert_kernel_is_portable(
                    &format!("ramp {ramp}, row {}", k % 2),
                    if arms > 0 { &f } else { &[] },
                    (&avx, got),
                    (&portable, want),
                    &pass_of,
                    (ds, s),
                );
            }
        }
    }
}

/// The ramp kernel on stored forces f with ratio r is the plain kernel on
/// r f bitwise (r f is what the ramp's own pass stored before; the inputs
/// are chosen so that r f is exact in the stored precision: forces of 12
/// significant bits, ratios of 9), and its energy sum is sum f^2 / c of
/// the stored forces.
#[test]
fn the_ramp_kernel_is_the_kernel_on_the_scaled_forces() {
    let material = crate::material::Material::builtin();
    let model =
        crate::chain::model::ChainModel::new(&material, &crate::chain::ChainSettings::default());
    let mut rng = crate::texture::synth::SplitMix64::new(11);
    let bits = |v: &[ArmForce]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (dt, t_k, fast) in [(1.65e-6, 293.15, 0), (5.5e-8, 310.0, 3), (5e-4, 280.0, 5)] {
        let row = model.arm_row(t_k, dt, fast, 0);
        let pass = &row.column;
        let inv_c = &model.inv_c_arm[fast..];
        let inv_c_wide = group_times(inv_c);
        for _ in 0..300 {
            // One block in a group's layout: arm i at 4 i, the other
            // blocks' values between, which it must leave alone.
            let f: Vec<ArmForce> = (0..GROUP * pass.arms())
                .map(|_| {
                    let m = (rng.next_f64() * 8192.0).floor() - 4096.0;
                    (m * 2f64.powi((rng.next_f64() * 14.0) as i32 - 12)) as ArmForce
                })
                .collect();
            let ds = (rng.next_f64() - 0.5) * 1e-6;
            let s = 0.5 + rng.next_f64();
            let r = (179.0 + (rng.next_f64() * 154.0).floor()) / 256.0;
            let mut scaled = f.clone();
            for x in scaled.iter_mut().step_by(GROUP) {
                let exact = f64::from(*x) * r;
                *x = exact as ArmForce;
                assert_eq!(f64::from(*x), exact, "r f is exact in the stored precision");
            }
            let mut plain = scaled.clone();
            let (d0, h0, _) = pass.block::<false>(&mut plain, GROUP, ds, s, 1.0 / s, 1.0, &[]);
            let mut ramped = f.clone();
            let (d1, h1, e1) =
                pass.block::<true>(&mut ramped, GROUP, ds, s, 1.0 / s, r, &inv_c_wide);
            let own = |v: &[ArmForce]| bits(&v.iter().step_by(GROUP).copied().collect::<Vec<_>>());
            let others = |v: &[ArmForce]| {
                bits(
                    &v.iter()
                        .enumerate()
                        .filter(|(k, _)| k % GROUP != 0)
                        .map(|(_, x)| *x)
                        .collect::<Vec<_>>(),
                )
            };
            assert_eq!(own(&ramped), own(&plain));
            assert_eq!(others(&ramped), others(&f));
            assert_eq!([d1.to_bits(), h1.to_bits()], [d0.to_bits(), h0.to_bits()]);
            let e: f64 = f
                .iter()
                .step_by(GROUP)
                .zip(inv_c)
                .map(|(&f, ic)| f64::from(f) * f64::from(f) * ic)
                .sum();
            // Summed in single precision: n fused steps over products of
            // a rounded 1 / c (gamma_(n+2), u = 2^-24).
            let k = (pass.arms() + 2) as f64 * f64::from(ArmCoef::EPSILON) / 2.0;
            assert!((e1 - e).abs() <= k / (1.0 - k) * e, "{e1} vs {e}");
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

/// Three slow arms (tau_ref 10, 100 and 1000 s) driven from rest by a
/// random piecewise-linear compression over reduced time up to SLOW_XI of
/// the fastest one's tau, in 300 steps: each arm's lumped force
/// c (u - G / tau) stays within the bound (xi / tau)^2 / 2 c max|u| of the
/// exact exponential update's, the lump's energy within what that bound
/// gives the springs' energies, and its dissipation within 2 xi / tau of the
/// exact arms' (the lump's dissipation is f (u - G / tau) / tau where the
/// exact arm's is f (u - z) / tau).
#[test]
fn the_slow_lump_is_the_exact_arm_within_its_bound() {
    let taus: [f64; 3] = [10.0, 100.0, 1000.0];
    let cs = [5.8e5, 4.8e5, 3.75e5];
    let lump = SlowSums::of_arms(&cs, &taus);
    let mut rng = crate::texture::synth::SplitMix64::new(17);
    let steps = 300;
    let xi_end = SLOW_XI * taus[0];
    let h = xi_end / steps as f64;
    let arms: Vec<ArmStep> = taus.iter().map(|t| ArmStep::new(*t, h)).collect();
    let (mut f, mut g, mut u, mut u_max) = ([0.0f64; 3], 0.0, 0.0, 0.0f64);
    let (mut d_exact, mut d_lump) = (0.0, 0.0);
    let mut worst = 0.0f64;
    for k in 1..=steps {
        let u_new = 1e-3 * (0.2 + rng.next_f64());
        let du = u_new - u;
        for i in 0..3 {
            d_exact += arms[i].dissipation(cs[i], f[i], du);
            f[i] = arms[i].a * f[i] + cs[i] * arms[i].g * du;
        }
        // Through the passes' closed form (its own test checks it against
        // the Gauss rule that defines it).
        d_lump += SlowStep::new(&lump, 0.5 * h).dissipation(1.0, u, u_new, g);
        g = SlowSums::advance(0.5 * h, g, u, u_new);
        u = u_new;
        u_max = u_max.max(u.abs());
        let xi = k as f64 * h;
        for i in 0..3 {
            let lumped = cs[i] * (u - g / taus[i]);
            let bound = 0.5 * (xi / taus[i]).powi(2) * cs[i] * u_max;
            let err = (lumped - f[i]).abs();
            assert!(
                err <= bound * (1.0 + 1e-9) + 1e-15 * cs[i] * u_max,
                "step {k}, tau {}: error {err:e} N above the bound {bound:e} N",
                taus[i]
            );
            worst = worst.max(err / bound);
        }
    }
    let e_exact: f64 = f.iter().zip(&cs).map(|(f, c)| 0.5 * f * f / c).sum();
    let e_lump = lump.energy(1.0, u, g);
    let e_rel = (e_lump - e_exact).abs() / e_exact;
    // |f_l^2 - f_e^2| / 2c <= (force bound)(|f_l| + |f_e|) / 2c, per arm.
    let e_bound: f64 = (0..3)
        .map(|i| {
            let lumped = cs[i] * (u - g / taus[i]);
            let bound = 0.5 * (xi_end / taus[i]).powi(2) * cs[i] * u_max;
            bound * (lumped.abs() + f[i].abs()) / (2.0 * cs[i])
        })
        .sum();
    let d_rel = (d_lump - d_exact).abs() / d_exact;
    eprintln!(
        "slow lump at xi / tau <= {SLOW_XI}: worst force error {worst:.3} of its bound; energy {e_rel:.2e}, dissipation {d_rel:.2e} relative"
    );
    assert!(worst > 0.05, "the bound is not vacuous");
    assert!(
        (e_lump - e_exact).abs() <= e_bound * (1.0 + 1e-9),
        "energy {e_lump} vs {e_exact}, bound {e_bound:e}"
    );
    assert!(d_rel <= 2.0 * SLOW_XI, "dissipation {d_lump} vs {d_exact}");
}

/// The lump's sums are its arms': force and energy those of the arms'
/// forces s c_i (u - G / tau_i) (to 1e-13), dissipation a fine quadrature
/// of sum s (c_i / tau_i)(u - G / tau_i)^2 over the step with u linear and
/// G its integral (to 1e-6, the 2,000-point midpoint rule's own error),
/// never negative; the AVX code bitwise the portable one, each lane on its
/// own inputs.
#[test]
fn slow_sums_are_their_arms() {
    let taus: [f64; 4] = [10.0, 1e3, 1e5, 1e8];
    let cs = [5.8e5, 3.75e5, 1.88e5, 2.0e4];
    let lump = SlowSums::of_arms(&cs, &taus);
    let mut rng = crate::texture::synth::SplitMix64::new(23);
    for _ in 0..200 {
        let s = 0.5 + rng.next_f64();
        let (u0, u1) = ((rng.next_f64() - 0.3) * 1e-3, (rng.next_f64() - 0.3) * 1e-3);
        let g0 = (rng.next_f64() - 0.5) * 1e-4;
        let half_h = 0.5 * 10f64.powf(-8.0 + 6.0 * rng.next_f64());
        let f = |u: f64, g: f64, i: usize| s * cs[i] * (u - g / taus[i]);
        let force: f64 = (0..4).map(|i| f(u0, g0, i)).sum();
        let energy: f64 = (0..4)
            .map(|i| f(u0, g0, i).powi(2) / (2.0 * s * cs[i]))
            .sum();
        let scale_f: f64 = (0..4).map(|i| f(u0, g0, i).abs()).sum();
        assert!((lump.force(s, u0, g0) - force).abs() <= 1e-13 * scale_f);
        assert!((lump.energy(s, u0, g0) - energy).abs() <= 1e-13 * energy);
        let m = 2000;
        let h = 2.0 * half_h;
        let mut q = 0.0;
        for k in 0..m {
            let t = (k as f64 + 0.5) / m as f64;
            let u = u0 + t * (u1 - u0);
            let g = g0 + h * (u0 * t + 0.5 * (u1 - u0) * t * t);
            q += (0..4)
                .map(|i| f(u, g, i).powi(2) / (s * cs[i] * taus[i]))
                .sum::<f64>();
        }
        let want = q * h / m as f64;
        let got = lump.dissipation(s, half_h, u0, u1, g0);
        assert!(got >= 0.0);
        assert!((got - want).abs() <= 1e-6 * want, "{got:e} vs {want:e}");
        let closed = SlowStep::new(&lump, half_h).dissipation(s, u0, u1, g0);
        assert!(
            (closed - want).abs() <= 1e-6 * want,
            "{closed:e} vs {want:e}"
        );
        assert_eq!(
            SlowSums::advance(half_h, g0, u0, u1),
            g0 + half_h * (u0 + u1)
        );
        #[cfg(target_arch = "x86_64")]
        if simd_available() {
            use std::arch::x86_64::*;
            // Each lane its own inputs: lane l's scaled by 1 + l / 8, 1 - l / 5.
            let lane = |x: f64, l: usize, k: f64| x * (1.0 + k * l as f64);
            let ins: Vec<[f64; 5]> = (0..4)
                .map(|l| {
                    [
                        lane(s, l, 0.125),
                        lane(half_h, l, 0.5),
                        lane(u0, l, -0.2),
                        lane(u1, l, 0.125),
                        lane(g0, l, -0.3),
                    ]
                })
                .collect();
            // SAFETY: AVX was detected; the loads and stores are of whole arrays.
            let steps: Vec<SlowStep> = ins.iter().map(|x| SlowStep::new(&lump, x[1])).collect();
            let lanes = unsafe {
                let v = |k: usize| _mm256_set_pd(ins[3][k], ins[2][k], ins[1][k], ins[0][k]);
                let k = [0, 1, 2, 3, 4, 5].map(|i| {
                    _mm256_set_pd(steps[3].k[i], steps[2].k[i], steps[1].k[i], steps[0].k[i])
                });
                let d = SlowStep::dissipation_avx(k, v(0), v(2), v(3), v(4));
                let g = SlowSums::advance_avx(v(1), v(4), v(2), v(3));
                let (mut a, mut b) = ([0.0f64; 4], [0.0f64; 4]);
                _mm256_storeu_pd(a.as_mut_ptr(), d);
                _mm256_storeu_pd(b.as_mut_ptr(), g);
                (a, b)
            };
            for (l, [s, hh, u0, u1, g0]) in ins.iter().copied().enumerate() {
                let d = steps[l].dissipation(s, u0, u1, g0);
                assert_eq!(lanes.0[l].to_bits(), d.to_bits(), "lane {l}");
                let g = SlowSums::advance(hh, g0, u0, u1);
                assert_eq!(lanes.1[l].to_bits(), g.to_bits(), "lane {l}");
            }
        }
    }
}

/// The passes' closed form of the slow arms' dissipation (`SlowStep`) is
/// the integral that defines it (`SlowSums::dissipation`, three Gauss
/// points, exact for its degree 4) to rounding: within 1e-13 of it, over
/// the slow arms' range xi / tau <= SLOW_XI (G up to SLOW_XI tau max|u|),
/// steps from 1e-9 to 1e-3 of tau, increments from 1e-6 of u to u and
/// either sign; and 0 (not negative) where the arms do not move.
#[test]
fn the_slow_step_closed_form_is_the_gauss_integral() {
    let taus: [f64; 4] = [3.0, 10.0, 100.0, 1e8];
    let cs = [6.6e5, 5.8e5, 4.8e5, 4.2e4];
    let sums = SlowSums::of_arms(&cs, &taus);
    let mut rng = crate::texture::synth::SplitMix64::new(29);
    let mut worst = 0.0f64;
    for k in 0..20_000 {
        let u0 = 1e-3 * (rng.next_f64() - 0.3);
        let du = u0.abs() * 10f64.powf(-6.0 * rng.next_f64()) * (rng.next_f64() - 0.5) * 2.0;
        let half_h = 0.5 * taus[0] * 10f64.powf(-3.0 - 6.0 * rng.next_f64());
        let g0 = SLOW_XI * taus[0] * u0.abs() * (2.0 * rng.next_f64() - 1.0);
        let s = 0.5 + rng.next_f64();
        let gauss = sums.dissipation(s, half_h, u0, u0 + du, g0);
        let closed = SlowStep::new(&sums, half_h).dissipation(s, u0, u0 + du, g0);
        let err = (closed - gauss).abs() / gauss;
        assert!(
            err <= 1e-13,
            "case {k}: closed form {closed:e} J, Gauss {gauss:e} J ({err:.1e} relative)"
        );
        worst = worst.max(err);
    }
    eprintln!("slow step closed form against Gauss: worst {worst:.1e} relative");
    let still = SlowStep::new(&sums, 1e-4);
    assert_eq!(
        still.dissipation(1.0, 0.0, 0.0, 0.0).to_bits(),
        0.0f64.to_bits()
    );
    assert!(still.dissipation(1.0, f64::NAN, 0.0, 0.0).is_nan());
}
