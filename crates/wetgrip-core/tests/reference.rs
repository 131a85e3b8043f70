//! MPD on the real CAPTIF profiles against captif-slp's reference values
//! (data/profiles/README.md).

use wetgrip_core::{analyze, read_profile, ReadOptions, TextureSettings};

/// A vendored CAPTIF profile (data/profiles/captif, MIT licence). Missing
/// data fails the test: a reference test never passes without its reference.
fn captif(file: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/profiles/captif")
        .join(file);
    std::fs::read(&path).unwrap_or_else(|e| {
        panic!(
            "the vendored test profile {} is missing: {e}",
            path.display()
        )
    })
}

struct Reference {
    file: &'static str,
    crop_mm: (f64, f64),
    mpd_mm: f64,
    std_mm: f64,
    valid_segments: usize,
}

const REFERENCES: [Reference; 3] = [
    Reference {
        file: "20211011_aylesbury_dec_station_0.dat",
        crop_mm: (62.320, 1870.388),
        mpd_mm: 3.27775,
        std_mm: 0.8531,
        valid_segments: 17,
    },
    Reference {
        file: "20211011_aylesbury_dec_station_1.dat",
        crop_mm: (70.380, 1878.711),
        mpd_mm: 3.03320,
        std_mm: 0.4497,
        valid_segments: 16,
    },
    Reference {
        file: "20211011_aylesbury_dec_station_10.dat",
        crop_mm: (61.907, 1870.651),
        mpd_mm: 3.42016,
        std_mm: 0.8104,
        valid_segments: 14,
    },
];

fn settings(r: &Reference, alpha: f64) -> TextureSettings {
    let mut s = TextureSettings {
        crop_start_m: Some(r.crop_mm.0 * 1e-3),
        crop_end_m: Some(r.crop_mm.1 * 1e-3),
        ..Default::default()
    };
    s.mpd.spike_alpha = alpha;
    s
}

#[test]
fn captif_mpd_matches_reference_with_alpha_6() {
    for r in &REFERENCES {
        let bytes = captif(r.file);
        let p = read_profile(&bytes, &ReadOptions::default()).unwrap();
        let m = analyze(&p, &settings(r, 6.0)).unwrap();
        let mpd = m.mpd.mpd_m.unwrap() * 1e3;
        let std = m.mpd.msd_std_m.unwrap() * 1e3;
        let rel = mpd / r.mpd_mm - 1.0;
        eprintln!(
            "{}: MPD {mpd:.5} mm vs {:.5} ({:+.3} %), std {std:.4} vs {:.4}, valid {} vs {}",
            r.file,
            r.mpd_mm,
            100.0 * rel,
            r.std_mm,
            m.mpd.valid_segments,
            r.valid_segments
        );
        assert!(rel.abs() < 0.005, "{}: MPD {mpd} vs {}", r.file, r.mpd_mm);
        assert_eq!(m.mpd.valid_segments, r.valid_segments, "{}", r.file);
        assert!(m.mpd.valid);
        assert!(
            (std / r.std_mm - 1.0).abs() < 0.02,
            "{}: std {std} vs {}",
            r.file,
            r.std_mm
        );
    }
}

#[test]
fn captif_alpha_3_marks_stations_1_and_10_invalid() {
    for (r, expect_valid) in REFERENCES.iter().zip([None, Some(6usize), Some(0)]) {
        let bytes = captif(r.file);
        let p = read_profile(&bytes, &ReadOptions::default()).unwrap();
        let m = analyze(&p, &settings(r, 3.0)).unwrap();
        eprintln!(
            "{} alpha 3: valid {} of {}, reasons {:?}",
            r.file,
            m.mpd.valid_segments,
            m.mpd.segments.len(),
            m.mpd.reasons
        );
        if let Some(v) = expect_valid {
            assert!(!m.mpd.valid, "{} must be invalid", r.file);
            assert_eq!(m.mpd.valid_segments, v, "{}", r.file);
            assert!(
                m.mpd.reasons.iter().any(|s| s.contains("spikes")),
                "{:?}",
                m.mpd.reasons
            );
        }
    }
}
