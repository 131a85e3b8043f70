//! The fuzz targets' properties (`fuzz/`), checked by proptest on every
//! test run: any bytes as a profile of each format, any material document,
//! any execution inputs are refused with a reason and a field or prepared
//! consistently, and never panic (the `fuzz_*` functions assert it).

use super::*;
use proptest::prelude::*;

/// Numbers as a hostile client writes them: huge, tiny, negative, not finite.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        (-1e3f64..1e3).prop_map(|v| format!("{v}")),
        Just("1e12".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("".to_string()),
        Just("0".to_string()),
        "[0-9eE.+-]{1,12}",
    ]
}

/// A CSV-shaped text: a header, rows of one or two numbers, stray cells.
fn csv_text() -> impl Strategy<Value = String> {
    let row = prop_oneof![
        (number(), number()).prop_map(|(a, b)| format!("{a},{b}")),
        number(),
        "[ -~]{0,20}",
    ];
    (prop::bool::ANY, prop::collection::vec(row, 0..300)).prop_map(|(header, rows)| {
        let mut t = if header {
            "distance_mm,height_mm\n".to_string()
        } else {
            String::new()
        };
        for r in rows {
            t.push_str(&r);
            t.push('\n');
        }
        t
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn any_bytes_as_any_format_are_refused_or_prepared(
        selector in any::<u8>(),
        bytes in prop::collection::vec(any::<u8>(), 0..2000),
        format in prop_oneof![Just(Format::Csv), Just(Format::Json), Just(Format::Captif), Just(Format::Erd)],
    ) {
        let mut data = vec![selector];
        data.extend(bytes);
        fuzz_ingest(format, &data);
    }

    #[test]
    fn csv_like_text_is_refused_or_prepared(selector in any::<u8>(), text in csv_text()) {
        let mut data = vec![selector];
        data.extend(text.into_bytes());
        fuzz_ingest(Format::Csv, &data);
    }

    #[test]
    fn erd_and_captif_like_text_is_refused_or_prepared(
        selector in any::<u8>(),
        n in 0usize..5000,
        spacing in number(),
        rows in prop::collection::vec((number(), number()), 0..200),
    ) {
        let mut erd = format!("ERDFILEV2.00\n1, {n}, -1, 1, 5, {spacing}, -1\nTITLE t\nUNITSNAMmm\nEND\n");
        let mut captif = String::from("Road Name\tCAPTIF\n*****DATA*****\nData Point No:\tDistance (mm)\tDepth (mm)\n");
        for (i, (x, h)) in rows.iter().enumerate() {
            erd.push_str(&format!("{h}\n"));
            captif.push_str(&format!("{i}\t{x}\t{h}\n"));
        }
        fuzz_ingest(Format::Erd, &[&[selector][..], erd.as_bytes()].concat());
        fuzz_ingest(Format::Captif, &[&[selector][..], captif.as_bytes()].concat());
    }

    #[test]
    fn any_material_document_is_refused_or_reads_back(
        e0 in number(), e in number(), tau in number(), c1 in number(), c2 in number(),
        t_ref in number(), lo in number(), hi in number(), name in "\\PC{0,30}",
    ) {
        let doc = format!(
            r#"{{"name": {name:?}, "prony": {{"e0_pa": {e0}, "terms": [{{"e_pa": {e}, "tau_s": {tau}}}]}},
                "wlf": {{"c1": {c1}, "c2_k": {c2}, "t_ref_c": {t_ref}}}, "temperature_range_c": [{lo}, {hi}],
                "poisson_ratio": 0.5, "density_kg_m3": 1150, "specific_heat_j_kg_k": 1500, "conductivity_w_m_k": 0.3}}"#
        );
        fuzz_material(doc.as_bytes());
        fuzz_material(&doc.as_bytes()[..doc.len() / 2]);
    }

    #[test]
    fn any_execution_inputs_are_refused_with_a_field_or_fit_the_limits(
        values in prop::collection::vec((0usize..16, number()), 0..6),
        periodic in any::<bool>(),
        velocities in prop::collection::vec(number(), 0..30),
    ) {
        const FIELDS: [&str; 16] = [
            "elements", "spacing_um", "slide_mm", "pressure_mpa", "temperature_c", "substeps",
            "windows", "penetration_steps", "profile_offset_mm", "loading_time_s", "thermal_layer_mm",
            "mass_scale", "rho_inf", "tread_height_mm", "road_modulus_gpa", "persson_q1_max_per_m",
        ];
        let mut doc = String::from(r#"{"profile": "captif-station-0""#);
        for (k, v) in &values {
            doc.push_str(&format!(r#", "{}": {v}"#, FIELDS[*k]));
        }
        let vs: Vec<&str> = velocities.iter().map(String::as_str).collect();
        doc.push_str(&format!(r#", "periodic": {periodic}, "velocities_m_s": [{}]}}"#, vs.join(",")));
        fuzz_inputs(doc.as_bytes());
    }
}

#[test]
fn the_fuzz_seed_corpus_is_kept_and_passes() {
    // The seeds the fuzz targets start from live in the repository; each
    // must hold the property too.
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fuzz/corpus");
    let mut n = 0;
    for (target, f) in [
        ("profile_csv", Format::Csv),
        ("profile_json", Format::Json),
        ("profile_captif", Format::Captif),
        ("profile_erd", Format::Erd),
    ] {
        for e in std::fs::read_dir(format!("{root}/{target}")).expect("the seed corpus") {
            fuzz_ingest(f, &std::fs::read(e.unwrap().path()).unwrap());
            n += 1;
        }
    }
    for e in std::fs::read_dir(format!("{root}/material")).unwrap() {
        fuzz_material(&std::fs::read(e.unwrap().path()).unwrap());
        n += 1;
    }
    for e in std::fs::read_dir(format!("{root}/job_inputs")).unwrap() {
        fuzz_inputs(&std::fs::read(e.unwrap().path()).unwrap());
        n += 1;
    }
    assert!(n >= 15, "{n} seeds");
}
