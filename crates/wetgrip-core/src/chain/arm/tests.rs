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
    let model =
        crate::chain::model::ChainModel::new(&material, &crate::chain::ChainSettings::default());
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
    let model =
        crate::chain::model::ChainModel::new(&material, &crate::chain::ChainSettings::default());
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

/// The ramp kernel on stored forces f with ratio r is the plain kernel on
/// r f bitwise (r f is what the ramp's own pass stored before), and its
/// energy sum is sum f^2 / c of the stored forces; AVX and portable agree
/// bitwise.
#[test]
fn the_ramp_kernel_is_the_kernel_on_the_scaled_forces() {
    let material = crate::material::Material::builtin();
    let model =
        crate::chain::model::ChainModel::new(&material, &crate::chain::ChainSettings::default());
    let mut rng = crate::texture::synth::SplitMix64::new(11);
    for (dt, t_k, fast) in [(1.65e-6, 293.15, 0), (5.5e-8, 310.0, 3), (5e-4, 280.0, 5)] {
        let row = model.arm_row(t_k, dt, fast);
        let pass = &row.column;
        let mut inv_c = model.inv_c_arm[fast..].to_vec();
        inv_c.resize(pass.span(), 0.0);
        for _ in 0..300 {
            let f: Vec<f64> = (0..pass.span() + 2)
                .map(|_| (rng.next_f64() - 0.5) * 10f64.powf(4.0 * rng.next_f64()))
                .collect();
            let ds = (rng.next_f64() - 0.5) * 1e-6;
            let s = 0.5 + rng.next_f64();
            let r = 0.7 + 0.6 * rng.next_f64();
            let mut scaled = f.clone();
            for x in &mut scaled[..pass.arms()] {
                *x *= r;
            }
            let mut plain = scaled.clone();
            // SAFETY: the portable kernel has no requirement.
            let (d0, h0) = unsafe { pass.kernel::<false>(&mut plain, ds, s, 1.0 / s) };
            let mut ramped = f.clone();
            // SAFETY: as above.
            let (d1, h1, e1) =
                unsafe { pass.ramp_kernel::<false, true>(&mut ramped, ds, s, 1.0 / s, r, &inv_c) };
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&ramped[..pass.arms()]), bits(&plain[..pass.arms()]));
            assert_eq!(bits(&ramped[pass.arms()..]), bits(&f[pass.arms()..]));
            assert_eq!([d1.to_bits(), h1.to_bits()], [d0.to_bits(), h0.to_bits()]);
            let e: f64 = f[..pass.arms()]
                .iter()
                .zip(&model.inv_c_arm[fast..])
                .map(|(f, ic)| f * f * ic)
                .sum();
            assert!((e1 - e).abs() <= 1e-13 * e, "{e1} vs {e}");
            if simd_available() {
                let mut avx = f.clone();
                // SAFETY: AVX and FMA were detected.
                let a =
                    unsafe { pass.ramp_kernel::<true, true>(&mut avx, ds, s, 1.0 / s, r, &inv_c) };
                assert_eq!(bits(&avx), bits(&ramped));
                assert_eq!(
                    [a.0.to_bits(), a.1.to_bits(), a.2.to_bits()],
                    [d1.to_bits(), h1.to_bits(), e1.to_bits()]
                );
            }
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
