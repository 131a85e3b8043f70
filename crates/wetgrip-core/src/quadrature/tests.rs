use super::*;

#[test]
fn integrates_polynomials_exactly() {
    // An n-point rule is exact for degree 2n - 1.
    for n in [1, 2, 5, 16, 64] {
        let (x, w) = gauss_legendre(n);
        let deg = 2 * n - 1;
        let integral: f64 = x
            .iter()
            .zip(&w)
            .map(|(xi, wi)| wi * xi.powi(deg as i32 - 1))
            .sum();
        let exact = if (deg - 1) % 2 == 0 {
            2.0 / deg as f64
        } else {
            0.0
        };
        assert!(
            (integral - exact).abs() < 1e-13,
            "n={n}: {integral} vs {exact}"
        );
        let sum_w: f64 = w.iter().sum();
        assert!((sum_w - 2.0).abs() < 1e-13);
    }
}

#[test]
fn mapped_rule_integrates_cosine() {
    let (x, w) = gauss_legendre_on(16, 0.0, std::f64::consts::FRAC_PI_2);
    let s: f64 = x.iter().zip(&w).map(|(xi, wi)| wi * xi.cos()).sum();
    assert!((s - 1.0).abs() < 1e-14);
}
