use super::*;

#[test]
fn same_seed_same_profile() {
    let s = SelfAffine {
        n: 1000,
        dx_m: 1e-5,
        hurst: 0.7,
        rolloff_wavelength_m: 0.05,
        rms_m: 1e-3,
        seed: 7,
    };
    assert_eq!(s.generate(), s.generate());
    let other = SelfAffine {
        seed: 8,
        ..s.clone()
    }
    .generate();
    assert_ne!(s.generate(), other);
    let h = s.generate();
    let rms = (h.iter().map(|v| v * v).sum::<f64>() / h.len() as f64).sqrt();
    assert!((rms - 1e-3).abs() < 1e-15);
}
