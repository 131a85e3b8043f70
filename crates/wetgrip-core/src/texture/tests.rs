use super::*;
use synth::SelfAffine;

#[test]
fn hurst_recovered_from_synthetic_profiles() {
    for (h, seed) in [(0.3, 1u64), (0.5, 2), (0.7, 3), (0.9, 4)] {
        let s = SelfAffine {
            n: 1 << 17,
            dx_m: 10e-6,
            hurst: h,
            rolloff_wavelength_m: 0.2,
            rms_m: 1e-3,
            seed,
        };
        let p = Profile::uniform(s.dx_m, s.generate()).unwrap();
        let m = analyze(&p, &TextureSettings::default()).unwrap();
        let fit = m.hurst.unwrap();
        eprintln!("H = {h}: fitted {:.4} over {} bins", fit.hurst, fit.points);
        assert!(
            (fit.hurst - h).abs() < 0.05,
            "H = {h}: fitted {}",
            fit.hurst
        );
    }
}

/// Below the first bin centre the 2D spectrum is the fitted power law
/// C2D ~ q^-(2 + 2H) continued from the first value, not zero, and its
/// measured range is that of the bins: a 20 mm profile's first bin is far
/// above a 99 mm contact's q0 = 2 pi / L.
#[test]
fn isotropic_spectrum_continues_the_fitted_law_below_the_first_bin() {
    let dx = 10e-6;
    let n = 2000;
    let h = SelfAffine {
        n,
        dx_m: dx,
        hurst: 0.7,
        rolloff_wavelength_m: 1e-3,
        rms_m: 0.2e-3,
        seed: 4,
    }
    .generate();
    let p = Profile::from_pairs((0..n).map(|i| i as f64 * dx).collect(), h).unwrap();
    let prepared = PreparedProfile::new(&p, 0.1).unwrap();
    let s = TextureSettings {
        hurst_band_m: (0.05e-3, 5e-3),
        ..Default::default()
    };
    let (spec, _) = isotropic_spectrum(&prepared, &s, std::f64::consts::PI / dx).unwrap();
    let fit = spectrum::fit_hurst(
        &binned_spectrum(&prepared, s.bins_per_decade).unwrap(),
        s.hurst_band_m.0,
        s.hurst_band_m.1,
    )
    .unwrap();
    let (lo, hi) = spec.measured_q_per_m;
    let q0 = 2.0 * std::f64::consts::PI / 0.099;
    assert!(q0 < lo / 3.0, "q0 {q0} is below the first bin {lo}");
    assert!(hi <= std::f64::consts::PI / dx && hi > lo);
    let at_lo = spec.c2d(lo);
    assert!(at_lo > 0.0);
    for q in [q0, lo / 2.0, lo * 0.999] {
        let want = at_lo * (q / lo).powf(-(2.0 + 2.0 * fit.hurst));
        let got = spec.c2d(q);
        assert!((got / want - 1.0).abs() < 1e-9, "q {q}: {got} vs {want}");
    }
    assert_eq!(spec.q_range(), Some((lo, hi)));
}
