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
