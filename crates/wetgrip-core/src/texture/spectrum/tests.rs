use super::*;

/// The periodic Hann window, written out as MODEL.md 1.2 states it.
fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| (std::f64::consts::PI * k as f64 / n as f64).sin().powi(2))
        .collect()
}

#[test]
fn psd_parseval() {
    // Sum C1D dq equals the windowed variance less the DC and Nyquist
    // terms; with a zero-mean odd-length signal of sines those are tiny,
    // and exactly: sum C1D dq = (sum (wh)^2 - (|X0|^2 + |X_n/2|^2)/n) / sum w^2.
    let n = 4096;
    let dx = 1e-4;
    let h: Vec<f64> = (0..n)
        .map(|k| {
            let x = k as f64 * dx;
            1e-3 * (2.0 * std::f64::consts::PI * x / 0.01).sin()
                + 3e-4 * (2.0 * std::f64::consts::PI * x / 0.0013 + 0.3).cos()
        })
        .collect();
    let p = psd_1d(h.clone(), dx).unwrap();
    let total: f64 = p.c1d_m3.iter().sum::<f64>() * p.dq_per_m;
    let w = hann(n);
    let sw2: f64 = w.iter().map(|v| v * v).sum();
    let x0: f64 = h.iter().zip(&w).map(|(a, b)| a * b).sum();
    let xn: f64 = h
        .iter()
        .zip(&w)
        .enumerate()
        .map(|(k, (a, b))| if k % 2 == 0 { a * b } else { -a * b })
        .sum();
    let expect = p.windowed_variance_m2 - (x0 * x0 + xn * xn) / (n as f64 * sw2);
    assert!(
        (total - expect).abs() < 1e-12 * expect,
        "{total} vs {expect}"
    );
    // And the windowed variance is close to the variance of the sines.
    let var = 0.5 * (1e-3f64.powi(2) + 3e-4f64.powi(2));
    assert!((total - var).abs() < 0.01 * var);
}

#[test]
fn binning_averages_members() {
    let p = Psd1d {
        q_per_m: vec![1.0, 1.1, 1.2, 2.0, 20.0],
        c1d_m3: vec![1.0, 2.0, 3.0, 4.0, 5.0],
        dq_per_m: 0.1,
        nyquist_per_m: 20.0,
        windowed_variance_m2: 0.0,
    };
    let b = bin_spectrum(&p, 10);
    // 1.0, 1.1, 1.2 fall in [1, 1.2589); 2.0 in [1.995, 2.512); 20 in [19.95, 25.1).
    assert_eq!(b.counts, vec![3, 1, 1]);
    assert_eq!(b.c1d_m3, vec![2.0, 4.0, 5.0]);
    assert!((b.q_per_m[0] - (1.0f64 * 10f64.powf(0.1)).sqrt()).abs() < 1e-12);
    // The last bin's edges are clipped to the data's top.
    assert!((b.q_per_m[2] - (10f64.powf(1.3) * 20.0).sqrt()).abs() < 1e-9);
    // ... which is the Nyquist wavenumber, above the last q_m.
    let b = bin_spectrum(
        &Psd1d {
            nyquist_per_m: 22.0,
            ..p
        },
        10,
    );
    assert!((b.q_per_m[2] - (10f64.powf(1.3) * 22.0).sqrt()).abs() < 1e-9);
}

#[test]
fn abel_of_power_law_matches_closed_form() {
    for h in [0.3, 0.6, 0.8, 0.9] {
        let s = -(1.0 + 2.0 * h);
        let c0 = 1e-9;
        let q: Vec<f64> = (0..=30)
            .map(|k| 10f64.powf(1.0 + k as f64 / 10.0))
            .collect();
        let c: Vec<f64> = q.iter().map(|q| c0 * (q / 10.0).powf(s)).collect();
        let law = PiecewisePowerLaw::new(q.clone(), c, s).unwrap();
        let nodes = gauss_legendre(16);
        for &qq in &[150.0, 1000.0, 7777.0, 5e4] {
            let got = law.abel(qq, &nodes);
            let factor = libm::tgamma(h + 1.0)
                / (2.0 * std::f64::consts::PI.sqrt() * libm::tgamma(h + 0.5) * qq);
            let expect = law.c1d(qq) * factor;
            assert!(
                (got / expect - 1.0).abs() < 0.005,
                "H={h} q={qq}: {got} vs {expect}"
            );
        }
    }
}

#[test]
fn tabulated_spectrum_interpolates_loglog() {
    let t = TabulatedSpectrum2d::new(&[10.0, 1000.0], &[1.0, 1e-4]).unwrap();
    assert!((t.c2d(100.0) - 1e-2).abs() < 1e-14);
    assert_eq!(t.c2d(5.0), 0.0);
    assert!(TabulatedSpectrum2d::new(&[10.0, 5.0], &[1.0, 1.0]).is_err());
}
