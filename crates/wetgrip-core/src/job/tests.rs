use super::*;

#[test]
fn defaults_match_the_chain_settings() {
    // The API-unit defaults convert to the SI defaults (to the last bit
    // or two: 3.3 um / 1e6 is one ulp from the literal 3.3e-6 m).
    let a = serde_json::to_value(JobInputs::default().chain_settings()).unwrap();
    let b = serde_json::to_value(ChainSettings::default()).unwrap();
    let (a, b) = (a.as_object().unwrap(), b.as_object().unwrap());
    assert_eq!(a.len(), b.len());
    for (k, va) in a {
        let vb = &b[k];
        match (va.as_f64(), vb.as_f64()) {
            (Some(x), Some(y)) => assert!((x - y).abs() <= 1e-15 * y.abs(), "{k}: {x} vs {y}"),
            _ => assert_eq!(va, vb, "{k}"),
        }
    }
}

#[test]
fn the_inputs_schema_lists_every_input_with_its_default_and_range() {
    let schema = job_inputs_schema();
    let props = schema["properties"].as_object().unwrap();
    let defaults = serde_json::to_value(JobInputs::default()).unwrap();
    let defaults = defaults.as_object().unwrap();
    assert_eq!(
        props.keys().collect::<Vec<_>>(),
        defaults.keys().collect::<Vec<_>>(),
        "one schema property per input"
    );
    for (name, p) in props {
        assert_eq!(p["default"], defaults[name], "{name}: default");
        assert!(
            p["description"].as_str().is_some_and(|d| !d.is_empty()),
            "{name}: described"
        );
    }
    assert_eq!(schema["additionalProperties"], false);
    // Formats OpenAPI 3.0 does not define are dropped (clients choke on them).
    assert!(props
        .values()
        .all(|p| p.get("format").is_none_or(|f| f == "double")));
    assert_eq!(props["elements"]["maximum"], 10_000_000);
    assert_eq!(props["velocities_m_s"]["maxItems"], 100);
    assert_eq!(props["loading_time_s"]["nullable"], true);
    let rim: Vec<&str> = props["rim"]["oneOf"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["enum"][0].as_str().unwrap())
        .collect();
    assert_eq!(rim, ["load", "displacement"]);
}

fn example_profile() -> JobProfile {
    let raw = crate::texture::example::profile();
    JobProfile::new(
        "example",
        &raw,
        Some(crate::texture::example::CROP_M.0),
        Some(crate::texture::example::CROP_M.1),
    )
    .unwrap()
}

/// The refusal of `inputs`: (field, message without the field).
fn refusal(inputs: &JobInputs) -> (String, String) {
    let e = validate(&example_profile(), &Material::builtin(), inputs)
        .expect_err("the inputs are refused");
    (e.field().unwrap_or_default(), e.message())
}

// Issue 16, defect 2: these ran to "successful" (100 MPa: mu 22.6 and
// 56,880 degC; 1e6 degC) or wrapped the step count (9.2e15 mm, periodic).
#[test]
fn physical_ranges_are_refused_with_the_range_in_api_units() {
    let (field, msg) = refusal(&JobInputs {
        pressure_mpa: 1e6,
        ..JobInputs::default()
    });
    assert_eq!(field, "pressure_mpa");
    assert!(
        msg.contains("0.001 to 2 MPa") && msg.contains("got 1000000 MPa"),
        "{msg}"
    );
    let (field, msg) = refusal(&JobInputs {
        pressure_mpa: 100.0,
        ..JobInputs::default()
    });
    assert_eq!(field, "pressure_mpa", "{msg}");

    let (field, msg) = refusal(&JobInputs {
        temperature_c: 1e6,
        ..JobInputs::default()
    });
    assert_eq!(field, "temperature_c");
    assert!(msg.contains("-50 to 300 degC"), "{msg}");
    assert!(!msg.starts_with("temperature"), "no doubled field: {msg}");

    let (field, msg) = refusal(&JobInputs {
        slide_mm: 9.2e15,
        periodic: true,
        ..JobInputs::default()
    });
    assert_eq!(field, "slide_mm");
    assert!(msg.contains("got 9200000000000000 mm"), "{msg}");
    // Inside the slide range, but too many steps: refused before any usize.
    let (field, msg) = refusal(&JobInputs {
        slide_mm: 9000.0,
        spacing_um: 0.1,
        substeps: 100,
        periodic: true,
        ..JobInputs::default()
    });
    assert_eq!(field, "slide_mm");
    assert!(msg.contains("friction steps"), "{msg}");

    // The message says the value in the field's unit (it said "got -0.001"
    // in m under slide_mm).
    let (field, msg) = refusal(&JobInputs {
        slide_mm: -1.0,
        ..JobInputs::default()
    });
    assert_eq!(field, "slide_mm");
    assert!(msg.ends_with("got -1 mm"), "{msg}");
    let (_, msg) = refusal(&JobInputs {
        velocities_m_s: vec![1.0, 1e9],
        ..JobInputs::default()
    });
    assert!(msg.contains("m/s, got 1000000000 m/s"), "{msg}");
}

// Issue 16, defect 3: 10 M elements with periodic, or 100 velocities (20x
// the paper job), were accepted.
#[test]
fn the_operators_limits_refuse_weeks_of_cpu_and_admit_a_survey() {
    let p = example_profile();
    let m = Material::builtin();
    let limits = JobLimits::default();
    let check = |inputs: &JobInputs| {
        validate(&p, &m, inputs)?;
        check_limits(inputs, &estimate(&p, &m, inputs, 2), &limits)
    };
    let huge = JobInputs {
        elements: 10_000_000,
        periodic: true,
        ..JobInputs::default()
    };
    let e = check(&huge).expect_err("10 M elements");
    assert_eq!(e.field().as_deref(), Some("elements"));
    assert!(e.message().contains("at most 1000000"), "{}", e.message());
    let many = JobInputs {
        velocities_m_s: (1..=100).map(f64::from).collect(),
        ..JobInputs::default()
    };
    let e = check(&many).expect_err("100 velocities");
    assert_eq!(e.field().as_deref(), Some("velocities_m_s"));
    // The work limit: a million EREs over a 1 m slide is 6.3e13.
    let long = JobInputs {
        elements: 1_000_000,
        slide_mm: 1000.0,
        periodic: true,
        ..JobInputs::default()
    };
    let e = check(&long).expect_err("1e6 EREs, five velocities");
    assert!(e.message().contains("ERE x arm x steps"), "{}", e.message());
    // The paper-default job passes, and 2,000 of its runs (a 1 km survey at
    // 20 m segments, 8 patches, 5 velocities) fit the work limit.
    let paper = JobInputs::default();
    check(&paper).expect("the paper-default job");
    let one_run = estimate(&p, &m, &paper, 2).work / 5.0;
    assert!(2000.0 * one_run <= limits.max_work, "{one_run:e} per run");
    // The memory estimate bounds what was measured (365 MB at N = 4e5, 21
    // arms, one run) without being wildly above it.
    let big = JobInputs {
        elements: 400_000,
        spacing_um: 0.2,
        slide_mm: 0.002,
        periodic: true,
        velocities_m_s: vec![1.0],
        ..JobInputs::default()
    };
    let mem = estimate(&p, &m, &big, 1).memory_bytes;
    assert!((365e6..2.0 * 365e6).contains(&mem), "{mem:e} bytes");
    // The road is sampled at the friction step: a million EREs at 1000
    // substeps would ask for 8 GB of road alone; the estimate says so.
    let fine = JobInputs {
        elements: 1_000_000,
        slide_mm: 0.01,
        substeps: 1000,
        windows: 1,
        periodic: true,
        velocities_m_s: vec![1.0],
        ..JobInputs::default()
    };
    let e = check(&fine).expect_err("8 GB of road");
    assert!(e.message().contains("MiB of memory"), "{}", e.message());
    // Windows are rows of the result: at most 10,000 (1e8 asked 16 GB).
    let (field, msg) = refusal(&JobInputs {
        windows: 100_000_000,
        spacing_um: 0.1,
        slide_mm: 10.0,
        substeps: 1000,
        elements: 1,
        periodic: true,
        ..JobInputs::default()
    });
    assert_eq!(field, "windows");
    assert!(msg.contains("at most 10000"), "{msg}");
}

// Issue 16, defect 2: under 1e6 MPa the flash temperature grew the arm
// table without bound (23 GB asked); a run whose flash temperature leaves
// the rubber's range now fails with that message, and the table never
// gets a row above the range.
#[test]
fn a_flash_temperature_above_the_rubbers_range_fails_the_run() {
    let p = example_profile();
    let mut doc = Material::builtin().doc().clone();
    doc.temperature_range_c = Some([-50.0, 20.5]);
    let m = Material::from_doc(doc).unwrap();
    let inputs = JobInputs {
        elements: 300,
        spacing_um: 10.0,
        slide_mm: 1.0,
        windows: 4,
        velocities_m_s: vec![10.0],
        pressure_mpa: 2.0,
        ..JobInputs::default()
    };
    match run_job(&p, &m, &inputs, 1, &Default::default()) {
        Err(JobError::Chain(ChainError::TooHot {
            temperature_c,
            max_c,
            ..
        })) => {
            assert!(
                temperature_c > 20.5 && temperature_c < 30.0,
                "{temperature_c}"
            );
            assert_eq!(max_c, 20.5);
        }
        other => panic!("expected the flash temperature to fail the run: {other:?}"),
    }
    // The same job on the default range runs.
    run_job(&p, &Material::builtin(), &inputs, 1, &Default::default()).expect("in range");
}

#[test]
fn a_materials_temperature_range_is_checked() {
    let mut doc = Material::builtin().doc().clone();
    doc.temperature_range_c = Some([-90.0, 100.0]);
    let e = Material::from_doc(doc).expect_err("below the WLF singularity");
    assert!(e.to_string().contains("temperature_range_c"), "{e}");
    let m = Material::builtin();
    let (lo, hi) = m.temperature_range_k();
    assert_eq!((lo - KELVIN_OFFSET, hi - KELVIN_OFFSET), (-50.0, 300.0));
}
