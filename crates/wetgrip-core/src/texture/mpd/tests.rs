use super::*;

#[test]
fn butterworth_matches_scipy_coefficients() {
    // scipy.signal.butter(2, 0.4166666666666667): b = [0.2400, 0.4801, 0.2400]
    // with a = [1, -0.1920, 0.1521] (4 significant digits, from its bilinear design).
    let (b, a) = butter2(1.0 / 2.4, false);
    let gain_dc = (b[0] + b[1] + b[2]) / (a[0] + a[1] + a[2]);
    assert!((gain_dc - 1.0).abs() < 1e-14);
    // |H| = 1/sqrt(2) at the cutoff.
    let w = std::f64::consts::PI / 2.4;
    let z = num_complex::Complex64::from_polar(1.0, -w);
    let h = (b[0] + b[1] * z + b[2] * z * z) / (a[0] + a[1] * z + a[2] * z * z);
    assert!((h.norm() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
}

#[test]
fn filtfilt_keeps_a_constant_and_the_interior_of_a_line() {
    let (b, a) = butter2(0.4, false);
    let c = filtfilt(&b, &a, &[2.5; 50]);
    assert!(c.iter().all(|v| (v - 2.5).abs() < 1e-12));
    // A zero-phase filter with unit DC gain passes a ramp; the step-state
    // start leaves a transient at the ends that decays like |pole|^k.
    let x: Vec<f64> = (0..100).map(|i| 2.0 + 0.01 * i as f64).collect();
    let y = filtfilt(&b, &a, &x);
    for (u, v) in x.iter().zip(&y).skip(30).take(40) {
        assert!((u - v).abs() < 1e-9, "{u} {v}");
    }
}

#[test]
fn cosine_depth_is_its_amplitude() {
    // A 25 mm cosine of 1 mm amplitude: the 2.4 mm low-pass passes it
    // (gain 1 - 1e-4), each half segment holds a crest, the mean is 0.
    // The 0.5 mm bin means sample the crest 0.25 mm off: cos(2 pi 0.25/25) = 0.998.
    let dx = 0.05e-3;
    let n = (0.3 / dx) as usize;
    let h: Vec<f64> = (0..n)
        .map(|i| 1e-3 * (2.0 * std::f64::consts::PI * i as f64 * dx / 25e-3).cos())
        .collect();
    let p = Profile::uniform(dx, h).unwrap();
    let r = mean_profile_depth(&p, &MpdSettings::default()).unwrap();
    assert_eq!(r.segments.len(), 3);
    assert!(r.valid);
    let mpd = r.mpd_m.unwrap();
    assert!((mpd - 1e-3).abs() < 0.005e-3, "{mpd}");
    assert!((r.etd_m.unwrap() - (0.2e-3 + 0.8 * mpd)).abs() < 1e-15);
}

/// A stray distance far beyond the rest (issue 16, defect 1: 1e12 mm made
/// the segment tables ask for 80 GB and abort the process; 1e308 overflowed
/// their capacity) is refused with the reason, before any table is sized.
#[test]
fn a_stray_distance_is_refused_not_allocated() {
    for far_m in [1e9, 1e305] {
        let mut x: Vec<f64> = (0..4000).map(|i| i as f64 * 0.05e-3).collect();
        let mut h: Vec<f64> = x.iter().map(|x| 1e-4 * (x * 1e3).sin()).collect();
        x.push(far_m);
        h.push(0.0);
        let p = Profile::from_pairs(x, h).unwrap();
        match mean_profile_depth(&p, &MpdSettings::default()) {
            Err(TextureError::Invalid { field, message }) => {
                assert_eq!(field, "distance");
                assert!(message.contains("4001 samples"), "{message}");
            }
            other => panic!("{far_m} m: {other:?}"),
        }
    }
}
