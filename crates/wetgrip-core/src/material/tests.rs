use super::*;
use std::f64::consts::PI;

fn c_to_k(t_c: f64) -> f64 {
    t_c + KELVIN_OFFSET
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn one_term_doc(e0: f64, e1: f64, tau: f64) -> MaterialDoc {
    let mut doc = Material::builtin().doc().clone();
    doc.name = "one-term".into();
    doc.prony = PronyDoc {
        e0_pa: e0,
        terms: vec![PronyTerm {
            e_pa: e1,
            tau_s: tau,
        }],
    };
    doc
}

fn err_string(r: Result<Material, MaterialError>) -> String {
    match r {
        Ok(_) => panic!("expected a validation error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn low_and_high_frequency_limits() {
    let m = Material::builtin();
    let t = m.wlf().t_ref_k();
    // tau spans 1e-12..1e8 s: w = 1e-20 leaves w tau <= 1e-12, w = 1e24 gives w tau >= 1e12.
    let low = m.complex_modulus(1e-20, t);
    assert!(rel(low.re, m.equilibrium_modulus()) < 1e-9, "{low}");
    assert!(low.im.abs() < 1e-9 * m.equilibrium_modulus());
    let high = m.complex_modulus(1e24, t);
    assert!(rel(high.re, m.glassy_modulus()) < 1e-9, "{high}");
    assert!(high.im.abs() < 1e-9 * m.glassy_modulus());
    assert_eq!(
        m.complex_modulus(0.0, t),
        Complex64::new(m.equilibrium_modulus(), 0.0)
    );
    let sum: f64 = m.terms().iter().map(|t| t.e_pa).sum();
    assert_eq!(m.glassy_modulus(), 3.0e6 + sum);
}

#[test]
fn extreme_frequencies_stay_finite_and_conjugate() {
    let m = Material::builtin();
    let t = c_to_k(-50.0);
    for w in [1e-300, 1e-3, 1.0, 1e300] {
        let e = m.complex_modulus(w, t);
        assert!(
            e.re.is_finite() && e.im.is_finite() && e.im >= 0.0,
            "w={w}: {e}"
        );
        assert_eq!(m.complex_modulus(-w, t), e.conj());
    }
    assert!(rel(m.storage_modulus(1e300, t), m.glassy_modulus()) < 1e-12);
}

#[test]
fn one_term_loss_peak_at_unit_omega_tau() {
    let (e1, tau) = (9.0e6, 1e-3);
    let m = Material::from_doc(one_term_doc(1.0e6, e1, tau)).unwrap();
    let t = m.wlf().t_ref_k();
    // 2000 points per decade: the grid misses the peak by at most ln(10)/4000 in
    // ln w, which lowers the peak value by < 2e-7 relative.
    let per_decade = 2000;
    let (mut best_w, mut best) = (0.0, f64::MIN);
    for k in 0..=4 * per_decade {
        let w = 10f64.powf(1.0 + k as f64 / per_decade as f64);
        let l = m.loss_modulus(w, t);
        if l > best {
            best = l;
            best_w = w;
        }
    }
    assert!(
        (best_w * tau - 1.0).abs() < 0.01,
        "peak at w tau = {}",
        best_w * tau
    );
    assert!(rel(best, e1 / 2.0) < 1e-6, "peak {best} vs {}", e1 / 2.0);
    // At w tau = 1 exactly: E* = E0 + E1 (1 + i)/2.
    let e = m.complex_modulus(1.0 / tau, t);
    assert!(rel(e.re, 1.0e6 + e1 / 2.0) < 1e-14);
    assert!(rel(e.im, e1 / 2.0) < 1e-14);
}

#[test]
fn wlf_shift_is_one_at_reference() {
    let m = Material::builtin();
    assert_eq!(m.wlf_shift(m.wlf().t_ref_k()), 1.0);
    assert_eq!(m.wlf_shift(c_to_k(20.0)), 1.0);
    assert_eq!(m.wlf_log10_shift(c_to_k(20.0)), 0.0);
}

#[test]
fn wlf_shift_matches_hand_values() {
    let m = Material::builtin();
    // 0 degC: -8.86 (-20) / (101.6 - 20) = 177.2 / 81.6.
    let l0 = m.wlf_log10_shift(c_to_k(0.0));
    assert!((l0 - 177.2 / 81.6).abs() < 1e-12, "{l0}");
    assert!(rel(m.wlf_shift(c_to_k(0.0)), 10f64.powf(177.2 / 81.6)) < 1e-12);
    // 60 degC: -8.86 (40) / (141.6).
    let l60 = m.wlf_log10_shift(c_to_k(60.0));
    assert!((l60 + 354.4 / 141.6).abs() < 1e-12, "{l60}");
    // Shifting the temperature is shifting the frequency: E*(w, T) = E*(w a_T, T_ref).
    let w = 2.0 * PI * 10.0;
    let a = m.wlf_shift(c_to_k(0.0));
    let e_t = m.complex_modulus(w, c_to_k(0.0));
    let e_ref = m.complex_modulus(w * a, m.wlf().t_ref_k());
    assert!((e_t - e_ref).norm() < 1e-12 * e_ref.norm());
}

#[test]
fn wlf_below_singularity_is_glassy_not_soft() {
    let m = Material::builtin();
    assert_eq!(m.wlf_log10_shift(c_to_k(-81.6)), f64::INFINITY);
    assert_eq!(m.wlf_log10_shift(c_to_k(-120.0)), f64::INFINITY);
    assert!(rel(m.storage_modulus(1.0, c_to_k(-120.0)), m.glassy_modulus()) < 1e-12);
}

#[test]
fn default_material_at_10_hz() {
    let m = Material::builtin();
    let w = 2.0 * PI * 10.0;
    let expected = [(0.0, 0.72), (20.0, 0.12), (60.0, 0.08)];
    for (t_c, td) in expected {
        let got = m.tan_delta(w, c_to_k(t_c));
        eprintln!("default material: tan delta({t_c} degC, 10 Hz) = {got:.4}");
        assert!((got - td).abs() < 0.01, "{t_c} degC: {got} vs {td}");
    }
    let e_storage = m.storage_modulus(w, c_to_k(20.0));
    eprintln!(
        "default material: E'(20 degC, 10 Hz) = {:.4} MPa",
        e_storage / 1e6
    );
    assert!((e_storage - 6.8e6).abs() < 0.1e6, "{e_storage}");
    assert_eq!(m.poisson_ratio(), 0.5);
    assert_eq!(m.terms().len(), 21);
}

#[test]
fn kraus_factors() {
    let m = Material::builtin();
    let k = m.kraus().expect("default material has Kraus parameters");
    assert_eq!(k.storage_factor(0.0), 1.0);
    assert_eq!(k.loss_factor(0.0), 1.0);
    assert!((k.loss_factor(k.eps_c()) - 1.4).abs() < 1e-12);
    assert!((k.loss_factor(-k.eps_c()) - 1.4).abs() < 1e-12);
    // At eps_c: x = 1, s' = r' + (1 - r')/2.
    assert!((k.storage_factor(k.eps_c()) - 0.75).abs() < 1e-12);
    // eps = 1e6: x = (1e6/0.03)^0.45 ~ 2.4e3, so s' - r' = (1 - r')/(1 + x^2) ~ 9e-8.
    assert!((k.storage_factor(1e6) - 0.5).abs() < 1e-6);
    assert!(k.storage_factor(1e6) > 0.5);
    assert_eq!(k.storage_factor(f64::INFINITY), 0.5);
    assert_eq!(k.loss_factor(f64::INFINITY), 1.0);
    // The storage factor falls monotonically with strain.
    let mut prev = 1.0;
    for i in 1..200 {
        let s = k.storage_factor(1e-5 * 1.1f64.powi(i));
        assert!(s <= prev);
        prev = s;
    }
}

#[test]
fn strain_dependent_modulus() {
    let m = Material::builtin();
    let (w, t) = (2.0 * PI * 10.0, c_to_k(20.0));
    let e = m.complex_modulus(w, t);
    let es = m.complex_modulus_with_strain(w, t, 0.03);
    assert!(rel(es.re, 0.75 * e.re) < 1e-14);
    assert!(rel(es.im, 1.4 * e.im) < 1e-14);
    assert_eq!(m.complex_modulus_with_strain(w, t, 0.0), e);
    let iso = m.at_temperature_with_strain(t, 0.03);
    assert!((iso.complex_modulus(w) - es).norm() < 1e-14 * es.norm());

    let mut doc = m.doc().clone();
    doc.kraus = None;
    let plain = Material::from_doc(doc).unwrap();
    assert!(plain.kraus().is_none());
    assert_eq!(plain.complex_modulus_with_strain(w, t, 0.03), e);
}

#[test]
fn isothermal_modulus_matches_direct_evaluation() {
    let m = Material::builtin();
    for t_c in [-20.0, 20.0, 80.0] {
        let iso = m.at_temperature(c_to_k(t_c));
        for w in [1e-3, 1.0, 63.0, 1e5, 1e9] {
            let a = iso.complex_modulus(w);
            let b = m.complex_modulus(w, c_to_k(t_c));
            assert!((a - b).norm() <= 1e-14 * b.norm(), "{t_c} {w}: {a} vs {b}");
        }
    }
}

#[test]
fn master_curve_table() {
    let m = Material::builtin();
    let t = c_to_k(20.0);
    let curve = m.master_curve(t, 1e-2, 1e6, 10).unwrap();
    assert_eq!(curve.len(), 81);
    assert_eq!(curve[0].frequency_hz, 1e-2);
    assert_eq!(curve[80].frequency_hz, 1e6);
    for p in &curve {
        assert!(rel(p.omega_rad_s, 2.0 * PI * p.frequency_hz) < 1e-15);
        let e = m.complex_modulus(p.omega_rad_s, t);
        assert!(rel(p.storage_pa, e.re) < 1e-14 && rel(p.loss_pa, e.im) < 1e-14);
        assert!(rel(p.tan_delta, e.im / e.re) < 1e-14);
    }
    // Decade points land on 10^k.
    assert!(rel(curve[30].frequency_hz, 10.0) < 1e-12);
    assert_eq!(m.master_curve(t, 5.0, 5.0, 10).unwrap().len(), 1);
    assert!(m.master_curve(t, 0.0, 1.0, 10).is_err());
    assert!(m.master_curve(t, 10.0, 1.0, 10).is_err());
    assert!(m.master_curve(t, 1.0, 10.0, 0).is_err());
    assert!(m.master_curve(c_to_k(-90.0), 1.0, 10.0, 10).is_err());
}

#[test]
fn rejects_negative_modulus() {
    let mut doc = Material::builtin().doc().clone();
    doc.prony.terms[2].e_pa = -1.0;
    assert_eq!(
        err_string(Material::from_doc(doc.clone())),
        "prony.terms[2].e_pa: must be >= 0 and finite, got -1"
    );
    doc.prony.terms[2].e_pa = 0.0;
    assert!(
        Material::from_doc(doc.clone()).is_ok(),
        "E_i = 0 is allowed"
    );
    doc.prony.e0_pa = -3.0e6;
    assert!(err_string(Material::from_doc(doc)).starts_with("prony.e0_pa: must be > 0"));
}

#[test]
fn rejects_zero_tau() {
    let mut doc = Material::builtin().doc().clone();
    doc.prony.terms[3].tau_s = 0.0;
    let e = Material::from_doc(doc).unwrap_err();
    assert_eq!(
        e.to_string(),
        "prony.terms[3].tau_s: must be > 0 and finite, got 0"
    );
    match e {
        MaterialError::Invalid { field, .. } => assert_eq!(field, "prony.terms[3].tau_s"),
        other => panic!("unexpected {other:?}"),
    }
    let mut doc = Material::builtin().doc().clone();
    doc.prony.terms[0].tau_s = f64::NAN;
    assert!(err_string(Material::from_doc(doc)).starts_with("prony.terms[0].tau_s:"));
}

#[test]
fn rejects_term_counts_outside_1_to_64() {
    let term = PronyTerm {
        e_pa: 1e6,
        tau_s: 1.0,
    };
    let mut doc = Material::builtin().doc().clone();
    doc.prony.terms = vec![term; 65];
    assert_eq!(
        err_string(Material::from_doc(doc.clone())),
        "prony.terms: must have 1 to 64 terms, got 65"
    );
    doc.prony.terms = vec![term; 64];
    assert!(Material::from_doc(doc.clone()).is_ok());
    doc.prony.terms.clear();
    assert!(err_string(Material::from_doc(doc)).contains("got 0"));
}

#[test]
fn rejects_unknown_field_with_position() {
    let json = Material::builtin_json_for_tests().replacen(
        "\"name\"",
        "\"colour\": \"black\",\n \"name\"",
        1,
    );
    match Material::from_json_str(&json) {
        Err(MaterialError::Json {
            line,
            column,
            message,
        }) => {
            assert!(message.contains("unknown field `colour`"), "{message}");
            assert_eq!(line, 2);
            assert!(column > 0);
        }
        other => panic!("unexpected {other:?}"),
    }
    // Nested objects deny unknown fields too.
    let json = Material::builtin_json_for_tests().replacen("\"c1\"", "\"c3\": 1.0, \"c1\"", 1);
    assert!(matches!(
        Material::from_json_str(&json),
        Err(MaterialError::Json { .. })
    ));
    let json =
        Material::builtin_json_for_tests().replacen("\"e_pa\"", "\"g_pa\": 1.0, \"e_pa\"", 1);
    assert!(matches!(
        Material::from_json_str(&json),
        Err(MaterialError::Json { .. })
    ));
    assert!(matches!(
        Material::from_json_str("{"),
        Err(MaterialError::Json { .. })
    ));
}

#[test]
fn rejects_other_rule_breaks() {
    let base = Material::builtin().doc().clone();
    type Edit = fn(&mut MaterialDoc);
    let cases: Vec<(Edit, &str)> = vec![
        (|d| d.wlf.c1 = f64::INFINITY, "wlf.c1"),
        (|d| d.wlf.c2_k = 0.0, "wlf.c2_k"),
        (|d| d.wlf.t_ref_c = -300.0, "wlf.t_ref_c"),
        (|d| d.kraus.as_mut().unwrap().eps_c = 0.0, "kraus.eps_c"),
        (|d| d.kraus.as_mut().unwrap().m = -1.0, "kraus.m"),
        (
            |d| d.kraus.as_mut().unwrap().storage_ratio = 0.0,
            "kraus.storage_ratio",
        ),
        (
            |d| d.kraus.as_mut().unwrap().storage_ratio = 1.01,
            "kraus.storage_ratio",
        ),
        (
            |d| d.kraus.as_mut().unwrap().loss_peak_ratio = 0.99,
            "kraus.loss_peak_ratio",
        ),
        (|d| d.poisson_ratio = 0.51, "poisson_ratio"),
        (|d| d.poisson_ratio = -0.1, "poisson_ratio"),
        (|d| d.density_kg_m3 = 0.0, "density_kg_m3"),
        (|d| d.specific_heat_j_kg_k = -1.0, "specific_heat_j_kg_k"),
        (|d| d.conductivity_w_m_k = f64::NAN, "conductivity_w_m_k"),
    ];
    for (edit, field) in cases {
        let mut doc = base.clone();
        edit(&mut doc);
        match Material::from_doc(doc) {
            Err(MaterialError::Invalid { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: unexpected {other:?}"),
        }
    }
    let mut doc = base.clone();
    doc.poisson_ratio = 0.0;
    assert!(Material::from_doc(doc).is_ok());
    let mut doc = base;
    doc.kraus.as_mut().unwrap().storage_ratio = 1.0;
    doc.kraus.as_mut().unwrap().loss_peak_ratio = 1.0;
    assert!(Material::from_doc(doc).is_ok());
}

#[test]
fn temperature_range_names_the_wlf_limit() {
    let m = Material::builtin();
    // Limit: T_ref - C2 = 20 - 101.6 = -81.6 degC.
    assert!(m
        .check_temperature_range(c_to_k(-81.5), c_to_k(100.0))
        .is_ok());
    let e = m
        .check_temperature_range(c_to_k(-90.0), c_to_k(20.0))
        .unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("above -81.6 degC"), "{msg}");
    assert!(msg.starts_with("temperature_min: -90 degC"), "{msg}");
    match e {
        MaterialError::TemperatureBelowWlfLimit { limit_c, .. } => {
            assert!((limit_c + 81.6).abs() < 1e-12)
        }
        other => panic!("unexpected {other:?}"),
    }
    // The singular point itself is rejected.
    let msg = m
        .check_temperature_range(c_to_k(-81.6), c_to_k(-81.6))
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("temperature: ") && msg.contains("-81.6 degC"),
        "{msg}"
    );
    assert!(m.check_temperature_range(f64::NAN, 300.0).is_err());
    assert!(m.check_temperature_range(300.0, 290.0).is_err());
}

#[test]
fn builtin_doc_round_trips_through_json() {
    let m = Material::builtin();
    let json = serde_json::to_string_pretty(m.doc()).unwrap();
    let back: MaterialDoc = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, m.doc());
    assert_eq!(Material::from_json_str(&json).unwrap(), m);
    // And the compiled-in file parses to the same document.
    let file: MaterialDoc = serde_json::from_str(Material::builtin_json_for_tests()).unwrap();
    assert_eq!(&file, m.doc());
    assert_eq!(m.name(), "tread-default");
}

#[test]
fn optional_sections_may_be_absent() {
    let mut doc = Material::builtin().doc().clone();
    doc.kraus = None;
    doc.description = None;
    let json = serde_json::to_string(&doc).unwrap();
    assert!(!json.contains("kraus") && !json.contains("description"));
    let m = Material::from_json_str(&json).unwrap();
    assert!(m.kraus().is_none());
}

impl Material {
    fn builtin_json_for_tests() -> &'static str {
        BUILTIN_JSON
    }
}
