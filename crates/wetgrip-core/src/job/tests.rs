use super::*;
use crate::texture::Profile;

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
    let one_run = estimate(&p, &m, &paper, 2).work / (5.0 * 8.0);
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

/// A small, fast job on the example profile (N = 300 at 10 um, 1 mm slide).
fn small(v: &[f64]) -> JobInputs {
    JobInputs {
        elements: 300,
        spacing_um: 10.0,
        slide_mm: 1.0,
        windows: 4,
        velocities_m_s: v.to_vec(),
        ..JobInputs::default()
    }
}

// MODEL.md 7.1: K patches at offset + U phi(k); the per-velocity figures
// are their means and the statistics are those of the patch values.
#[test]
fn a_job_samples_patches_and_reports_their_statistics() {
    let p = example_profile();
    let m = Material::builtin();
    let inputs = JobInputs {
        patches: Some(5),
        ..small(&[1.0, 10.0])
    };
    let doc = run_job(&p, &m, &inputs, 2, &Default::default()).unwrap();
    assert_eq!(doc.schema_version, 3);
    assert_eq!(doc.sampling.patches, 5);
    assert_eq!(doc.sampling.units, 10);
    assert_eq!(doc.sampling.units_used, 10);
    let window = 300.0 * 10e-6 + 1e-3;
    let u = p.prepared.length_m() - window;
    for r in &doc.results {
        let s = &r.sampling;
        assert_eq!(s.patches.len(), 5);
        // Starts: van der Corput over the usable length, from the crop start.
        for (k, patch) in s.patches.iter().enumerate() {
            let want = u * crate::sampling::van_der_corput(k as u64) * 1e3;
            assert!(
                (patch.start_mm - want).abs() < 1e-9,
                "{} vs {want}",
                patch.start_mm
            );
            assert!((patch.chainage_m - (p.origin_m + patch.start_mm / 1e3)).abs() < 1e-12);
        }
        let mu: Vec<f64> = s.patches.iter().map(|x| x.mu.unwrap()).collect();
        let stats = s.mu.as_ref().unwrap();
        let mean = mu.iter().sum::<f64>() / 5.0;
        let sd = (mu.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0).sqrt();
        assert!((stats.mean - mean).abs() < 1e-15);
        assert!((stats.std.unwrap() - sd).abs() < 1e-12);
        // t(0.975, 4) = 2.776 (the printed table).
        let half = 2.776 * sd / 5f64.sqrt();
        let [lo, hi] = stats.ci95.unwrap();
        assert!(
            (0.5 * (hi - lo) - half).abs() < 1e-3 * half,
            "{lo} {hi} {half}"
        );
        assert_eq!(r.friction.mu, stats.mean);
        assert_eq!(r.penetration.depth_mm, s.depth_mm.as_ref().unwrap().mean);
        // The patches differ: they are different road.
        assert!(sd > 0.0);
        assert!(s.patches.iter().all(|x| x.load_work_share.is_some()));
    }
    // Patch 0 of a job is the single patch at the offset: the same figures
    // as a job of one patch.
    let one = run_job(
        &p,
        &m,
        &JobInputs {
            patches: Some(1),
            ..inputs.clone()
        },
        1,
        &Default::default(),
    )
    .unwrap();
    for (a, b) in one.results.iter().zip(&doc.results) {
        assert_eq!(a.friction.mu, b.sampling.patches[0].mu.unwrap());
        assert!(a.sampling.mu.as_ref().unwrap().ci95.is_none());
        assert_eq!(a.friction.windows, b.friction.windows);
    }
}

// Every unit is computed alone: the document is bitwise the same on one
// thread or two, and the first K patches of a larger job are a smaller one's.
#[test]
fn patches_are_nested_and_independent_of_the_thread_count() {
    let p = example_profile();
    let m = Material::builtin();
    let inputs = JobInputs {
        patches: Some(4),
        ..small(&[3.0])
    };
    let a = run_job(&p, &m, &inputs, 1, &Default::default()).unwrap();
    let b = run_job(&p, &m, &inputs, 2, &Default::default()).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    let more = run_job(
        &p,
        &m,
        &JobInputs {
            patches: Some(6),
            ..inputs
        },
        2,
        &Default::default(),
    )
    .unwrap();
    assert_eq!(
        a.results[0].sampling.patches[..],
        more.results[0].sampling.patches[..4]
    );
}

// The default of 8 patches is lowered to the most without overlap, and
// says so; asked-for overlapping patches are kept with a warning.
#[test]
fn overlapping_patches_lower_the_default_or_warn() {
    let p = example_profile();
    // 1.8 m of profile, a 0.6 m road per patch: U = 1.2 m, so 2 patches
    // (U / 2 = 0.6) fit and 4 (U / 4 = 0.3) overlap.
    let long = JobInputs {
        slide_mm: 600.0 - 3.0,
        ..small(&[1.0])
    };
    let plan = JobPlan::new(&p, &long).unwrap();
    let k = plan.first_patches(0);
    assert_eq!(k, 2, "{:?}", plan.segments[0].patches);
    assert_eq!(
        plan.segments[0].patches.as_ref().unwrap().lowered_from,
        Some(8)
    );
    let asked = JobPlan::new(
        &p,
        &JobInputs {
            patches: Some(4),
            ..long
        },
    )
    .unwrap();
    assert!(
        asked.segments[0]
            .patches
            .as_ref()
            .unwrap()
            .overlapping_pairs
            > 0
    );
}

// The precision target adds patches one at a time and counts the smallest
// K whose half-width is within the target; the count is the same as
// sampling::patches_for_target applied to the patch values.
#[test]
fn the_precision_target_counts_the_smallest_sufficient_sample() {
    let p = example_profile();
    let m = Material::builtin();
    let inputs = JobInputs {
        patches: Some(3),
        max_patches: Some(12),
        ci_target_rel: Some(0.08),
        ..small(&[1.0])
    };
    let doc = run_job(&p, &m, &inputs, 2, &Default::default()).unwrap();
    let s = &doc.results[0].sampling;
    // All 12 computed without a target, to find the K the rule picks.
    let all = run_job(
        &p,
        &m,
        &JobInputs {
            patches: Some(12),
            ci_target_rel: None,
            max_patches: None,
            ..inputs.clone()
        },
        2,
        &Default::default(),
    )
    .unwrap();
    let mu: Vec<f64> = all.results[0]
        .sampling
        .patches
        .iter()
        .map(|x| x.mu.unwrap())
        .collect();
    let (k, reached) = crate::sampling::patches_for_target(&mu, 3, 0.08);
    assert_eq!(s.patches.len(), k, "{mu:?}");
    assert_eq!(s.target_reached, Some(reached));
    assert_eq!(doc.sampling.target_reached, Some(reached));
    let got: Vec<f64> = s.patches.iter().map(|x| x.mu.unwrap()).collect();
    assert_eq!(got[..], mu[..k]);
}

/// A seeded synthetic survey line: 10 um sampling, `len_m` long, with its
/// distances starting at `x0_m`.
fn survey_line(len_m: f64, x0_m: f64, seed: u64) -> Profile {
    let dx = 10e-6;
    let n = (len_m / dx) as usize;
    let h = crate::texture::synth::SelfAffine {
        n,
        dx_m: dx,
        hurst: 0.8,
        rolloff_wavelength_m: 5e-3,
        rms_m: 0.4e-3,
        seed,
    }
    .generate();
    let x = (0..n).map(|i| x0_m + i as f64 * dx).collect();
    Profile::from_pairs(x, h).unwrap()
}

// MODEL.md 7.1's survey lines: segments [i s, (i + 1) s) from the crop
// start, a short last piece dropped with a warning, chainage from the
// start chainage and the file's distances, each segment's own detrend,
// dropout check, MPD and Persson mu, and the threshold's flags.
#[test]
fn a_survey_line_is_reported_by_segment() {
    // 0.85 m from x = 2 m in segments of 0.2 m: the 0.05 m rest is longer
    // than a patch's road (3 mm + 1 mm) and is kept.
    let mut raw = survey_line(0.851, 2.0, 7);
    // Segment 1 (0.2-0.4 m) loses 30 % of its samples.
    let (a, b) = (20_000, 20_000 + 6_000);
    for h in &mut raw.h_m[a..b] {
        *h = f64::NAN;
    }
    let p = JobProfile::new("line", &raw, None, None).unwrap();
    assert_eq!(p.origin_m, 2.0);
    let m = Material::builtin();
    validate(
        &p,
        &m,
        &JobInputs {
            segment_m: Some(0.2),
            ..small(&[1.0])
        },
    )
    .unwrap();
    let inputs = JobInputs {
        patches: Some(3),
        segment_m: Some(0.2),
        start_chainage_m: 100.0,
        mu_threshold: Some(0.2),
        ..small(&[1.0])
    };
    let doc = run_job(&p, &m, &inputs, 2, &Default::default()).unwrap();
    assert_eq!(
        doc.segments.len(),
        5,
        "4 whole segments and the 0.05 m rest"
    );
    for (i, s) in doc.segments.iter().enumerate() {
        assert!((s.start_chainage_m - (102.0 + 0.2 * i as f64)).abs() < 1e-9);
    }
    assert!((doc.segments[4].end_chainage_m - (102.0 + p.prepared.length_m())).abs() < 1e-9);
    let bad = &doc.segments[1];
    assert!(
        bad.error.as_deref().unwrap().contains("dropout"),
        "{:?}",
        bad.error
    );
    assert!(bad.results[0].sampling.mu.is_none());
    for s in doc.segments.iter().filter(|s| s.index != 1) {
        let r = &s.results[0];
        assert_eq!(r.sampling.patches.len(), 3);
        assert!(r.persson_mu.is_some_and(|m| m > 0.0));
        let mu = r.sampling.mu.as_ref().unwrap();
        assert_eq!(r.sampling.flagged, Some(mu.mean < 0.2));
        assert_eq!(r.sampling.flagged_certain, Some(mu.ci95.unwrap()[1] < 0.2));
        // Patches lie inside their segment.
        for x in &r.sampling.patches {
            assert!(
                x.chainage_m >= s.start_chainage_m
                    && x.chainage_m + 0.004 <= s.end_chainage_m + 1e-9
            );
        }
    }
    // MPD per segment: the mean of the line's 100 mm depths starting inside.
    let msd: Vec<f64> = p
        .msd
        .iter()
        .filter(|(x, _)| *x >= 0.4 && *x < 0.6)
        .filter_map(|&(_, m)| m)
        .collect();
    let want = msd.iter().sum::<f64>() / msd.len() as f64 * 1e3;
    assert!((doc.segments[2].mpd_mm.unwrap() - want).abs() < 1e-12);
    // The job's figures pool every counted patch of every segment.
    let pooled = &doc.results[0].sampling;
    assert_eq!(
        pooled.patches.iter().filter(|x| x.mu.is_some()).count(),
        4 * 3
    );
    assert_eq!(pooled.failed_patches, 3);
    assert_eq!(pooled.mu.as_ref().unwrap().n, 12);
    assert!(
        doc.warnings.iter().any(|w| w.contains("1 of 5 segments")),
        "{:?}",
        doc.warnings
    );
    // A rest shorter than a patch's road is dropped, with a warning.
    let short = run_job(
        &p,
        &m,
        &JobInputs {
            segment_m: Some(0.4),
            ..inputs.clone()
        },
        2,
        &Default::default(),
    )
    .unwrap();
    assert_eq!(short.segments.len(), 3);
    let drop = JobInputs {
        segment_m: Some(0.2),
        slide_mm: 60.0,
        ..inputs.clone()
    };
    let plan = JobPlan::new(&p, &drop).unwrap();
    assert_eq!(plan.segments.len(), 4);
    assert!(
        plan.warnings[0].contains("not sampled"),
        "{:?}",
        plan.warnings
    );
}

#[test]
fn survey_inputs_are_checked() {
    let (field, msg) = refusal(&JobInputs {
        segment_m: Some(0.25),
        ..JobInputs::default()
    });
    assert_eq!(field, "segment_m");
    assert!(msg.contains("multiple of 0.1 m"), "{msg}");
    let (field, _) = refusal(&JobInputs {
        segment_m: Some(0.2),
        profile_offset_mm: 5.0,
        ..JobInputs::default()
    });
    assert_eq!(field, "profile_offset_mm");
    let (field, msg) = refusal(&JobInputs {
        patches: Some(4),
        max_patches: Some(2),
        ..JobInputs::default()
    });
    assert_eq!(field, "max_patches");
    assert!(msg.contains("from patches (4)"), "{msg}");
    let (field, _) = refusal(&JobInputs {
        ci_target_rel: Some(0.0),
        ..JobInputs::default()
    });
    assert_eq!(field, "ci_target_rel");
}
