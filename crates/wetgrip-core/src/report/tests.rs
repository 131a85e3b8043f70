use super::*;
use crate::job::{run_job, JobInputs, JobProfile};
use crate::material::Material;
use crate::texture::example;

/// The built-in example, cropped as the service's is.
fn example_profile() -> JobProfile {
    let raw = example::profile();
    JobProfile::new(
        "example",
        &raw,
        Some(example::CROP_M.0),
        Some(example::CROP_M.1),
    )
    .unwrap()
}

fn small_result() -> ResultDocument {
    let p = example_profile();
    let inputs = JobInputs {
        elements: 200,
        spacing_um: 10.0,
        slide_mm: 0.3,
        windows: 6,
        velocities_m_s: vec![1.0, 10.0, 30.0],
        ..JobInputs::default()
    };
    run_job(&p, &Material::builtin(), &inputs, 1, &Default::default()).unwrap()
}

/// Point counts of the polylines drawn in `color` (plotters writes `#RRGGBB`).
fn polylines(svg: &str, color: RGBColor) -> Vec<usize> {
    let doc = roxmltree::Document::parse(svg).expect("the SVG parses as XML");
    let hex = format!("#{:02X}{:02X}{:02X}", color.0, color.1, color.2);
    doc.descendants()
        .filter(|n| {
            n.has_tag_name("polyline")
                && n.attribute("stroke")
                    .is_some_and(|s| s.eq_ignore_ascii_case(&hex))
        })
        .map(|n| {
            n.attribute("points")
                .unwrap_or("")
                .split_whitespace()
                .count()
        })
        .collect()
}

fn count(svg: &str, tag: &str) -> usize {
    roxmltree::Document::parse(svg)
        .unwrap()
        .descendants()
        .filter(|n| n.has_tag_name(tag))
        .count()
}

fn has_text(svg: &str, needle: &str) -> bool {
    roxmltree::Document::parse(svg)
        .unwrap()
        .descendants()
        .any(|n| n.text().is_some_and(|t| t.contains(needle)))
}

#[test]
fn job_plots_hold_their_series() {
    let doc = small_result();
    let nv = doc.results.len();
    let conv = convergence(&doc).unwrap();
    for i in 0..nv {
        // The energy series: one polyline through every window (the legend swatch has 2 points).
        assert!(
            polylines(&conv, palette(i)).contains(&6),
            "velocity {i}: {:?}",
            polylines(&conv, palette(i))
        );
    }
    assert!(
        has_text(&conv, "report window")
            && has_text(&conv, "mu (-)")
            && has_text(&conv, "10 m/s, energy")
    );

    let fr = friction(&doc).unwrap();
    assert!(polylines(&fr, palette(0)).contains(&nv));
    assert!(polylines(&fr, palette(1)).contains(&doc.persson.velocities_m_s.len()));
    assert_eq!(count(&fr, "circle"), nv);
    assert!(has_text(&fr, "sliding velocity (m/s)") && has_text(&fr, "Persson"));

    let pe = penetration(&doc).unwrap();
    assert!(polylines(&pe, palette(0)).contains(&nv) && polylines(&pe, palette(1)).contains(&nv));
    assert_eq!(count(&pe, "circle"), 2 * nv);
    assert!(has_text(&pe, "length (mm)"));

    let sh = shape(&doc, 10.0).unwrap();
    let rubber = polylines(&sh, palette(0));
    // Whole window (every stored point) and the zoom, plus two legend swatches.
    assert!(
        rubber.contains(&doc.results[1].penetration.shape.x_mm.len()),
        "{rubber:?}"
    );
    assert!(rubber.iter().filter(|&&n| n > 2).count() == 2, "{rubber:?}");
    assert!(has_text(&sh, "10 m/s") && has_text(&sh, "zoom"));

    let csv = results_csv(&doc);
    assert_eq!(csv.lines().count(), nv + 1);
    assert!(csv.lines().nth(2).unwrap().starts_with(",,,,10,"));
}

#[test]
fn profile_and_material_plots_hold_their_series() {
    let p = example_profile();
    let x: Vec<f64> = p.prepared.x_m.iter().map(|v| v * 1e3).collect();
    let h: Vec<f64> = p.prepared.h_m.iter().map(|v| v * 1e3).collect();
    let svg = profile(&x, &h, "example").unwrap();
    let lines = polylines(&svg, palette(0));
    assert!(lines.iter().any(|&n| n > 4000), "{lines:?}");
    let b = crate::texture::binned_spectrum(&p.prepared, 10).unwrap();
    let fit = crate::texture::spectrum::fit_hurst(&b, 0.5e-3, 50e-3).unwrap();
    let svg = psd(&b, Some(&fit)).unwrap();
    assert_eq!(count(&svg, "circle"), b.q_per_m.len());
    assert!(has_text(&svg, "H = "));
    let m = Material::builtin();
    let curve = m.master_curve(293.15, 1e-2, 1e10, 4).unwrap();
    let svg = master_curve(&curve, m.name(), 20.0).unwrap();
    for i in 0..3 {
        assert!(
            polylines(&svg, palette(i)).contains(&curve.len()),
            "series {i}"
        );
    }
    assert!(has_text(&svg, "tan delta") && has_text(&svg, "frequency (Hz)"));
}

fn small_survey() -> ResultDocument {
    let p = example_profile();
    let inputs = JobInputs {
        elements: 200,
        spacing_um: 10.0,
        slide_mm: 0.3,
        windows: 4,
        velocities_m_s: vec![1.0],
        patches: Some(3),
        segment_m: Some(0.6),
        start_chainage_m: 1000.0,
        mu_threshold: Some(0.5),
        ..JobInputs::default()
    };
    run_job(&p, &Material::builtin(), &inputs, 2, &Default::default()).unwrap()
}

#[test]
fn an_alignment_is_read_checked_and_interpolated() {
    let a = Alignment::from_csv("chainage_m,longitude,latitude\n0,10,50\n100,11,52\n").unwrap();
    // Linear between points: a quarter of the way, exactly.
    assert_eq!(a.at(25.0), Some([10.25, 50.5]));
    assert_eq!(a.at(100.0), Some([11.0, 52.0]));
    assert_eq!(a.at(100.5), None, "beyond its end");
    for (bad, says) in [
        ("0,10,50\n0,11,52\n", "line 2: chainage must increase"),
        ("0,10,50\n1,200,52\n", "longitude must be -180 to 180"),
        ("0,10\n1,11\n", "expected 3 columns"),
        ("0,10,50\n", "at least 2 points"),
        ("0,10,50\nx,y,z\n", "line 2: expected three numbers"),
    ] {
        let e = Alignment::from_csv(bad).unwrap_err();
        assert!(e.contains(says), "{bad:?}: {e}");
    }
}

#[test]
fn survey_outputs_hold_one_feature_bar_and_dot_per_segment_and_patch() {
    let doc = small_survey();
    let n = doc.segments.len();
    assert!(n >= 3, "{n}");
    // A straight alignment due north, 1e-5 degrees per metre.
    let a = Alignment::from_csv("999,5,45\n1003,5,45.00004\n").unwrap();
    let g: serde_json::Value = serde_json::from_str(&geojson(&doc, &a).unwrap()).unwrap();
    assert_eq!(g["type"], "FeatureCollection");
    let features = g["features"].as_array().unwrap();
    assert_eq!(features.len(), n);
    for (f, s) in features.iter().zip(&doc.segments) {
        assert_eq!(f["geometry"]["type"], "LineString");
        let c = f["geometry"]["coordinates"].as_array().unwrap();
        let lat0 = c[0][1].as_f64().unwrap();
        let lat1 = c[c.len() - 1][1].as_f64().unwrap();
        assert!((lat0 - (45.0 + 1e-5 * (s.start_chainage_m - 999.0))).abs() < 1e-9);
        assert!((lat1 - (45.0 + 1e-5 * (s.end_chainage_m - 999.0))).abs() < 1e-9);
        assert_eq!(f["properties"]["start_chainage_m"], s.start_chainage_m);
        assert_eq!(
            f["properties"]["results"][0]["mu"]["mean"],
            serde_json::json!(s.results[0].sampling.mu.as_ref().unwrap().mean)
        );
    }
    // An alignment that stops short is refused, naming both ranges.
    let short = Alignment::from_csv("999,5,45\n1001,5,45.00002\n").unwrap();
    let e = geojson(&doc, &short).unwrap_err();
    assert!(e.contains("covers chainage 999 to 1001 m"), "{e}");
    // The road plot: a dot per segment, an MPD cross series, the threshold.
    let svg = road(&doc, Some(0.5)).unwrap();
    assert_eq!(count(&svg, "circle"), n, "one dot per segment");
    assert!(has_text(&svg, "threshold 0.5") && has_text(&svg, "MPD (mm)"));
    // The spread: a dot per patch plus the mean.
    let patches: usize = doc
        .segments
        .iter()
        .map(|s| s.results[0].sampling.patches.len())
        .sum();
    let svg = spread(&doc).unwrap();
    assert_eq!(count(&svg, "circle"), patches + 1);
}
