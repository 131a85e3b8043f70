use super::*;
use crate::material::KELVIN_OFFSET;
use crate::quadrature::gauss_legendre_on;
use std::f64::consts::PI;

fn c_to_k(t_c: f64) -> f64 {
    t_c + KELVIN_OFFSET
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Gaussian ring: C2D = c0 / (sqrt(2 pi) s) exp(-(q - qs)^2 / (2 s^2)), so int C2D dq = c0.
struct Ring {
    qs: f64,
    s: f64,
    c0: f64,
}

impl IsotropicSpectrum for Ring {
    fn c2d(&self, q: f64) -> f64 {
        let z = (q - self.qs) / self.s;
        self.c0 / ((2.0 * PI).sqrt() * self.s) * (-0.5 * z * z).exp()
    }
    fn q_range(&self) -> Option<(f64, f64)> {
        None
    }
}

/// Self-affine power law C2D = c_q0 (q/q0)^-(2(1+H)) on [q0, q1].
struct PowerLaw {
    q0: f64,
    q1: f64,
    hurst: f64,
    c_q0: f64,
    scale: f64,
}

impl PowerLaw {
    /// Amplitude set so that the rms height over [q0, q1] is `rms_m`:
    /// <h^2> = 2 pi int q C2D dq = 2 pi c q0^2 (1 - (q1/q0)^-2H) / (2H).
    fn with_rms(q0: f64, q1: f64, hurst: f64, rms_m: f64) -> Self {
        let c_q0 = rms_m * rms_m * 2.0 * hurst
            / (2.0 * PI * q0 * q0 * (1.0 - (q1 / q0).powf(-2.0 * hurst)));
        Self {
            q0,
            q1,
            hurst,
            c_q0,
            scale: 1.0,
        }
    }
}

impl IsotropicSpectrum for PowerLaw {
    fn c2d(&self, q: f64) -> f64 {
        self.scale * self.c_q0 * (q / self.q0).powf(-2.0 * (1.0 + self.hurst))
    }
    fn q_range(&self) -> Option<(f64, f64)> {
        Some((self.q0, self.q1))
    }
}

/// A road-like texture: 1 mm rms between 63 rad/m (10 cm) and 8e4 rad/m (79 um).
fn road() -> PowerLaw {
    PowerLaw::with_rms(63.0, 8e4, 0.8, 1e-3)
}

/// (A, B) of the collapsed ring: A = 4 int_0^{pi/2} cos(phi) Im E(qs v cos phi) dphi / ((1-nu^2) sigma0)
/// and B = 4 int_0^{pi/2} |E(qs v cos phi)|^2 dphi / ((1-nu^2) sigma0)^2, with a 256-point rule.
fn ring_factors(m: &Material, t_k: f64, sigma0: f64, qs: f64, v: f64) -> (f64, f64) {
    let (phi, w) = gauss_legendre_on(256, 0.0, FRAC_PI_2);
    let scale = (1.0 - m.poisson_ratio().powi(2)) * sigma0;
    let (mut a, mut b) = (0.0, 0.0);
    for (p, wi) in phi.iter().zip(&w) {
        let e = m.complex_modulus(qs * v * p.cos(), t_k);
        a += 4.0 * wi * p.cos() * e.im / scale;
        b += 4.0 * wi * e.norm_sqr() / (scale * scale);
    }
    (a, b)
}

fn ring_settings(ring: &Ring, width_sigmas: f64, t_k: f64, sigma0: f64) -> PerssonSettings {
    let mut s = PerssonSettings::new(
        t_k,
        sigma0,
        ring.qs - width_sigmas * ring.s,
        ring.qs + width_sigmas * ring.s,
    );
    // About 20 grid steps per ring sigma in ln q, so the trapezoid is spectrally exact.
    s.q_points_per_decade = (20.0 * std::f64::consts::LN_10 * ring.qs / ring.s).ceil() as usize;
    s
}

#[test]
fn ring_spectrum_collapses_to_analytic_mu_in_full_contact() {
    let m = Material::builtin();
    let (t, sigma0) = (c_to_k(20.0), 0.2e6);
    let qs = 1e3;
    let ring = Ring {
        qs,
        s: 1e-3 * qs,
        c0: 1e-12,
    };
    // q0 = qs (1 - 0.01), q1 = qs (1 + 0.01): 10 ring sigmas either side.
    let mut settings = ring_settings(&ring, 10.0, t, sigma0);
    settings.full_contact = true;
    let velocities = [1e-3, 0.1, 1.0, 10.0, 100.0];
    for phi_points in [256, DEFAULT_PHI_POINTS] {
        settings.phi_points = phi_points;
        let got = persson_mu(&ring, &m, &settings, &velocities).unwrap();
        for p in &got {
            let (a, _) = ring_factors(&m, t, sigma0, qs, p.velocity_m_s);
            let expected = 0.5 * qs.powi(3) * ring.c0 * a;
            eprintln!(
                "ring, full contact, {phi_points} phi nodes: v = {} m/s mu = {:.6e} analytic {:.6e} rel diff {:.2e}",
                p.velocity_m_s, p.mu, expected, rel(p.mu, expected)
            );
            assert!(
                rel(p.mu, expected) < 1e-3,
                "v={}: {} vs {expected}",
                p.velocity_m_s,
                p.mu
            );
            assert_eq!(p.contact_ratio, 1.0);
        }
    }
}

#[test]
fn ring_spectrum_contact_ratio_and_partial_contact_mu() {
    let m = Material::builtin();
    let (t, sigma0) = (c_to_k(20.0), 0.2e6);
    let qs = 1e3;
    // A narrower ring (1e-5 qs) so that A and B are constant across it to 1e-4.
    let mut ring = Ring {
        qs,
        s: 1e-5 * qs,
        c0: 1.0,
    };
    let v = 1.0;
    let (a, b) = ring_factors(&m, t, sigma0, qs, v);
    // Choose the amplitude for G(q1) = 1, where P(q1) = erf(1/2) and partial contact matters.
    ring.c0 = 8.0 / (qs.powi(3) * b);
    let g_final = 0.125 * qs.powi(3) * ring.c0 * b;
    let mut settings = ring_settings(&ring, 10.0, t, sigma0);
    settings.phi_points = 256;
    let d = persson_detail(&ring, &m, &settings, v).unwrap();
    assert!(
        rel(*d.g.last().unwrap(), g_final) < 1e-4,
        "{} vs {g_final}",
        d.g.last().unwrap()
    );
    let p_final = libm::erf(0.5 / g_final.sqrt());
    assert!(
        rel(d.contact_ratio, p_final) < 1e-4,
        "{} vs {p_final}",
        d.contact_ratio
    );
    // Across the ring G rises as g_final u, u from 0 to 1 with the same weight as the
    // friction integrand, so mu = 1/2 qs^3 C0 A int_0^1 erf(1/(2 sqrt(g_final u))) du;
    // u = t^2 removes the square-root behaviour at 0.
    let (tn, tw) = gauss_legendre_on(256, 0.0, 1.0);
    let mean_p: f64 = tn
        .iter()
        .zip(&tw)
        .map(|(x, w)| w * 2.0 * x * libm::erf(0.5 / (g_final.sqrt() * x)))
        .sum();
    let expected = 0.5 * qs.powi(3) * ring.c0 * a * mean_p;
    eprintln!(
        "ring, partial contact: P(q1) = {:.6} (erf(1/2) = {p_final:.6}), mean P = {mean_p:.6}, mu = {:.6e} analytic {:.6e}",
        d.contact_ratio, d.mu, expected
    );
    assert!(rel(d.mu, expected) < 1e-3, "{} vs {expected}", d.mu);
    // persson_mu gives the same numbers as the detail.
    let p = persson_mu(&ring, &m, &settings, &[v]).unwrap()[0];
    assert_eq!(p.mu, d.mu);
    assert_eq!(p.contact_ratio, d.contact_ratio);
}

/// MODEL.md 6's two integrals by a quadrature of another construction:
/// composite Simpson in ln q with 4,000 intervals (1,300 a decade, against
/// the production's 40-point trapezoid in ln q), G accumulated by Simpson on
/// the same fine grid, and Simpson in phi with 2,000 intervals (against 32
/// Gauss-Legendre nodes). Returns (mu, P(q1)).
fn persson_by_simpson(
    spectrum: &dyn IsotropicSpectrum,
    m: &Material,
    s: &PerssonSettings,
    v: f64,
) -> (f64, f64) {
    let simpson = |f: &dyn Fn(f64) -> f64, a: f64, b: f64, n: usize| {
        let h = (b - a) / n as f64;
        let mut sum = f(a) + f(b);
        for k in 1..n {
            sum += f(a + k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        sum * h / 3.0
    };
    let e_eff = (1.0 - m.poisson_ratio().powi(2)) * s.pressure_pa;
    let half_pi = std::f64::consts::FRAC_PI_2;
    // The phi integrals over [0, 2 pi], as 4 times [0, pi/2] (E(-w) = conj E(w)).
    let loss = |q: f64| {
        4.0 * simpson(
            &|phi: f64| phi.cos() * m.complex_modulus(q * v * phi.cos(), s.temperature_k).im,
            0.0,
            half_pi,
            2000,
        ) / e_eff
    };
    let modulus2 = |q: f64| {
        4.0 * simpson(
            &|phi: f64| {
                m.complex_modulus(q * v * phi.cos(), s.temperature_k)
                    .norm_sqr()
            },
            0.0,
            half_pi,
            2000,
        ) / (e_eff * e_eff)
    };
    let n = 4000;
    let (l0, l1) = (s.q0_per_m.ln(), s.q1_per_m.ln());
    let h = (l1 - l0) / n as f64;
    let q: Vec<f64> = (0..=n).map(|k| (l0 + k as f64 * h).exp()).collect();
    // Integrands in ln q (dq = q d ln q).
    let g_in: Vec<f64> = q
        .iter()
        .map(|&q| q.powi(4) * spectrum.c2d(q) * modulus2(q) / 8.0)
        .collect();
    let mu_in: Vec<f64> = q
        .iter()
        .map(|&q| q.powi(4) * spectrum.c2d(q) * loss(q) / 2.0)
        .collect();
    // G on the even nodes by Simpson over each pair of intervals, on the odd
    // ones by the half-interval Simpson rule (quadratic through three points).
    let mut g = vec![0.0; n + 1];
    for k in (2..=n).step_by(2) {
        g[k] = g[k - 2] + h / 3.0 * (g_in[k - 2] + 4.0 * g_in[k - 1] + g_in[k]);
        g[k - 1] = g[k - 2] + h / 12.0 * (5.0 * g_in[k - 2] + 8.0 * g_in[k - 1] - g_in[k]);
    }
    let p: Vec<f64> = g
        .iter()
        .map(|&g| {
            if g > 0.0 {
                libm::erf(1.0 / (2.0 * g.sqrt()))
            } else {
                1.0
            }
        })
        .collect();
    let f: Vec<f64> = mu_in.iter().zip(&p).map(|(a, p)| a * p).collect();
    let inner: f64 = f[1..n]
        .iter()
        .enumerate()
        .map(|(k, v)| v * if k % 2 == 0 { 4.0 } else { 2.0 })
        .sum();
    ((f[0] + f[n] + inner) * h / 3.0, p[n])
}

/// Persson's mu and contact ratio at the defaults (40 points a decade, 32
/// angular nodes) against the independent quadrature on a road-like power
/// law, in partial contact at three speeds: mu and the contact ratio within
/// 0.1 % (measured: 0.03 % at most).
#[test]
fn mu_matches_an_independent_quadrature() {
    let m = Material::builtin();
    let s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
    for v in [0.01, 1.0, 10.0] {
        let got = persson_mu(&road(), &m, &s, &[v]).unwrap()[0];
        let (mu, p1) = persson_by_simpson(&road(), &m, &s, v);
        eprintln!(
            "v = {v} m/s: mu {:.6} vs {mu:.6} ({:+.4} %), P(q1) {:.5e} vs {p1:.5e} ({:+.4} %)",
            got.mu,
            100.0 * (got.mu / mu - 1.0),
            got.contact_ratio,
            100.0 * (got.contact_ratio / p1 - 1.0)
        );
        assert!(p1 > 0.0 && p1 < 0.5, "partial contact: P(q1) = {p1}");
        assert!(rel(got.mu, mu) < 1e-3, "v = {v}: mu {} vs {mu}", got.mu);
        assert!(
            rel(got.contact_ratio, p1) < 1e-3,
            "v = {v}: P {} vs {p1}",
            got.contact_ratio
        );
    }
}

#[test]
fn vanishing_roughness_gives_full_contact() {
    let m = Material::builtin();
    let mut spectrum = road();
    spectrum.scale = 1e-20;
    let s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
    for p in persson_mu(&spectrum, &m, &s, &[0.01, 1.0, 30.0]).unwrap() {
        assert!(p.contact_ratio > 1.0 - 1e-6, "{p:?}");
        assert!(p.mu >= 0.0);
    }
}

#[test]
fn full_contact_mu_scales_inversely_with_pressure() {
    let m = Material::builtin();
    let mut s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
    s.full_contact = true;
    let v = [0.01, 1.0, 10.0];
    let low = persson_mu(&road(), &m, &s, &v).unwrap();
    s.pressure_pa *= 2.0;
    let high = persson_mu(&road(), &m, &s, &v).unwrap();
    for (a, b) in low.iter().zip(&high) {
        assert!(rel(b.mu, 0.5 * a.mu) < 1e-12, "{a:?} {b:?}");
    }
}

#[test]
fn higher_pressure_raises_contact_ratio() {
    let m = Material::builtin();
    let mut s = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
    let v = [0.01, 1.0, 10.0];
    let low = persson_mu(&road(), &m, &s, &v).unwrap();
    s.pressure_pa = 0.4e6;
    let high = persson_mu(&road(), &m, &s, &v).unwrap();
    for (a, b) in low.iter().zip(&high) {
        eprintln!(
            "road, v = {} m/s: P(q1) = {:.4e} at 0.2 MPa, {:.4e} at 0.4 MPa",
            a.velocity_m_s, a.contact_ratio, b.contact_ratio
        );
        assert!(b.contact_ratio > a.contact_ratio, "{a:?} {b:?}");
        // In the small-contact limit P ~ 1/sqrt(pi G) ~ sigma0: doubling sigma0 can at most double P.
        assert!(b.contact_ratio <= 2.0 * a.contact_ratio * (1.0 + 1e-9));
    }
}

#[test]
fn converges_on_power_law_road_spectrum() {
    let m = Material::builtin();
    let base = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
    let v = [0.01, 1.0, 10.0];
    let mu_of = |q_ppd: usize, phi: usize| {
        let mut s = base.clone();
        s.q_points_per_decade = q_ppd;
        s.phi_points = phi;
        persson_mu(&road(), &m, &s, &v).unwrap()
    };
    let coarse = mu_of(40, 32);
    let fine_q = mu_of(80, 32);
    let fine_phi = mu_of(40, 64);
    let fine = mu_of(80, 64);
    for k in 0..v.len() {
        let d_both = 100.0 * (fine[k].mu - coarse[k].mu) / coarse[k].mu;
        let d_q = 100.0 * (fine_q[k].mu - coarse[k].mu) / coarse[k].mu;
        let d_phi = 100.0 * (fine_phi[k].mu - coarse[k].mu) / coarse[k].mu;
        let d_p =
            100.0 * (fine[k].contact_ratio - coarse[k].contact_ratio) / coarse[k].contact_ratio;
        eprintln!(
            "road power law H=0.8, 1 mm rms, 20 degC, 0.2 MPa, v = {} m/s: mu = {:.5} (40/decade, 32 phi), \
             {:.5} (80, 64); change {d_both:+.4} % (q only {d_q:+.4} %, phi only {d_phi:+.4} %); \
             P(q1) = {:.4e}, change {d_p:+.4} %",
            v[k], coarse[k].mu, fine[k].mu, coarse[k].contact_ratio
        );
        assert!(d_both.abs() < 0.5, "v = {}: {d_both} %", v[k]);
        assert!(d_q.abs() < 0.5 && d_phi.abs() < 0.5);
    }
}

#[test]
fn s_correction_and_strain_options() {
    let m = Material::builtin();
    let base = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
    let v = [1.0];
    let plain = persson_mu(&road(), &m, &base, &v).unwrap()[0];
    // gamma = 1 makes S = 1: identical to no correction.
    let mut s = base.clone();
    s.s_correction_gamma = Some(1.0);
    assert_eq!(persson_mu(&road(), &m, &s, &v).unwrap()[0], plain);
    // gamma = 0.5 gives S = 0.5 + 0.5 P^2 <= 1: lower mu, same contact (S is not in G).
    s.s_correction_gamma = Some(DEFAULT_S_CORRECTION_GAMMA);
    let corrected = persson_mu(&road(), &m, &s, &v).unwrap()[0];
    assert!(corrected.mu < plain.mu && corrected.mu >= 0.5 * plain.mu);
    assert_eq!(corrected.contact_ratio, plain.contact_ratio);
    // Zero strain amplitude changes nothing (s' = s'' = 1).
    let mut s = base.clone();
    s.strain_amplitude = Some(0.0);
    assert_eq!(persson_mu(&road(), &m, &s, &v).unwrap()[0], plain);
    // At eps_c (s' = 0.75, s'' = 1.4) in full contact mu scales with s'' exactly.
    let mut s = base.clone();
    s.full_contact = true;
    let full = persson_mu(&road(), &m, &s, &v).unwrap()[0];
    s.strain_amplitude = Some(0.03);
    let strained = persson_mu(&road(), &m, &s, &v).unwrap()[0];
    assert!(
        rel(strained.mu, 1.4 * full.mu) < 1e-12,
        "{strained:?} {full:?}"
    );
}

#[test]
fn validation_errors_name_the_field() {
    let m = Material::builtin();
    let sp = road();
    let ok = PerssonSettings::new(c_to_k(20.0), 0.2e6, 63.0, 8e4);
    let field_of = |s: &PerssonSettings, v: &[f64]| match persson_mu(&sp, &m, s, v) {
        Err(PerssonError::Invalid { field, .. }) => field,
        Err(PerssonError::Material(e)) => format!("material: {e}"),
        other => panic!("unexpected {other:?}"),
    };
    assert_eq!(field_of(&ok, &[1.0, 0.0]), "velocities_m_s[1]");
    assert_eq!(field_of(&ok, &[-1.0]), "velocities_m_s[0]");
    assert_eq!(field_of(&ok, &[f64::NAN]), "velocities_m_s[0]");
    assert_eq!(field_of(&ok, &[f64::INFINITY]), "velocities_m_s[0]");
    type Edit = fn(&mut PerssonSettings);
    let edits: Vec<(Edit, &str)> = vec![
        (|s| s.pressure_pa = 0.0, "pressure_pa"),
        (|s| s.pressure_pa = -1.0, "pressure_pa"),
        (|s| s.q0_per_m = 0.0, "q0_per_m"),
        (|s| s.q1_per_m = 63.0, "q1_per_m"),
        (|s| s.q1_per_m = f64::INFINITY, "q1_per_m"),
        (|s| s.q_points_per_decade = 19, "q_points_per_decade"),
        (
            |s| s.q_points_per_decade = 10_000_000,
            "q_points_per_decade",
        ),
        (|s| s.phi_points = 4, "phi_points"),
        (|s| s.s_correction_gamma = Some(1.5), "s_correction_gamma"),
        (|s| s.strain_amplitude = Some(-0.1), "strain_amplitude"),
        (|s| s.temperature_k = f64::NAN, "temperature_k"),
    ];
    for (edit, field) in edits {
        let mut s = ok.clone();
        edit(&mut s);
        assert_eq!(field_of(&s, &[1.0]), field);
    }
    let msg = persson_mu(
        &sp,
        &m,
        &PerssonSettings {
            pressure_pa: 0.0,
            ..ok.clone()
        },
        &[1.0],
    )
    .unwrap_err()
    .to_string();
    assert_eq!(msg, "pressure_pa: must be > 0 Pa and finite, got 0");
    let mut cold = ok.clone();
    cold.temperature_k = c_to_k(-90.0);
    let msg = persson_mu(&sp, &m, &cold, &[1.0]).unwrap_err().to_string();
    assert!(msg.contains("above -81.6 degC"), "{msg}");
    assert!(matches!(
        persson_detail(&sp, &m, &ok, 0.0),
        Err(PerssonError::Invalid { .. })
    ));

    struct Broken;
    impl IsotropicSpectrum for Broken {
        fn c2d(&self, q: f64) -> f64 {
            if q > 1e3 {
                f64::NAN
            } else {
                1e-12
            }
        }
        fn q_range(&self) -> Option<(f64, f64)> {
            None
        }
    }
    assert!(matches!(
        persson_mu(&Broken, &m, &ok, &[1.0]),
        Err(PerssonError::BadSpectrum { .. })
    ));
    assert_eq!(persson_mu(&sp, &m, &ok, &[]).unwrap(), vec![]);
}

#[test]
fn log_velocity_sweep() {
    let v = log_velocities(0.01, 100.0, 10).unwrap();
    assert_eq!(v.len(), 41);
    assert_eq!(v[0], 0.01);
    assert_eq!(v[40], 100.0);
    assert!(rel(v[20], 1.0) < 1e-12);
    for w in v.windows(2) {
        assert!(rel(w[1] / w[0], 10f64.powf(0.1)) < 1e-12);
    }
    assert_eq!(log_velocities(3.0, 3.0, 10).unwrap(), vec![3.0]);
    assert!(log_velocities(0.0, 1.0, 10).is_err());
    assert!(log_velocities(2.0, 1.0, 10).is_err());
    assert!(log_velocities(1.0, 2.0, 0).is_err());
    assert!(log_velocities(1e-300, 1e300, 1000).is_err());
}
