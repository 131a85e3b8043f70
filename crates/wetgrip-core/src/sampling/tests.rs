use super::*;

#[test]
fn the_van_der_corput_sequence_is_mirrored_bits() {
    let want = [0.0, 0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875];
    for (k, w) in want.iter().enumerate() {
        assert_eq!(van_der_corput(k as u64), *w, "phi({k})");
    }
    assert_eq!(van_der_corput(8), 1.0 / 16.0);
}

#[test]
fn patches_spread_over_the_usable_length_nested_and_one_is_the_offset() {
    // 1.8 m of profile, a 0.1 m window at offset 0.2 m: U = 1.5 m.
    let p = plan_patches(1.8, 0.2, 0.1, false, Some(8)).unwrap();
    assert!((p.usable_m - 1.5).abs() < 1e-12);
    let want = [0.0, 0.75, 0.375, 1.125, 0.1875, 0.9375, 0.5625, 1.3125];
    for (s, w) in p.starts_m.iter().zip(want) {
        assert!((s - (0.2 + w)).abs() < 1e-12, "{s} vs {}", 0.2 + w);
    }
    assert_eq!(p.overlapping_pairs, 0);
    // Nested: the first 3 of 8 are the 3 of a 3-patch plan.
    let q = plan_patches(1.8, 0.2, 0.1, false, Some(3)).unwrap();
    assert_eq!(q.starts_m, p.starts_m[..3]);
    // One patch is today's job: the patch at the offset.
    let one = plan_patches(1.8, 0.2, 0.1, false, Some(1)).unwrap();
    assert_eq!(one.starts_m, [0.2]);
    // The last patch's road ends inside the profile.
    assert!(p.starts_m.iter().all(|s| s + 0.1 <= 1.8 + 1e-12));
}

#[test]
fn overlap_is_warned_with_its_pairs_and_the_default_is_lowered() {
    // U = 0.25 m and a 0.1 m window: 2 patches are 0.125 m apart (no
    // overlap), 3 or 4 are 0.0625 apart (overlap).
    assert!(!overlaps(0.25, 2, 0.1));
    assert!(overlaps(0.25, 3, 0.1));
    let asked = plan_patches(0.35, 0.0, 0.1, false, Some(4)).unwrap();
    // Starts 0, 0.125, 0.0625, 0.1875: pairs closer than 0.1 m.
    assert_eq!(asked.overlapping_pairs, 3);
    assert_eq!(asked.lowered_from, None);
    let default = plan_patches(0.35, 0.0, 0.1, false, None).unwrap();
    assert_eq!(default.starts_m.len(), 2);
    assert_eq!(default.lowered_from, Some(DEFAULT_PATCHES));
    assert_eq!(default.overlapping_pairs, 0);
    // A profile with room for the default keeps it.
    let roomy = plan_patches(2.0, 0.0, 0.1, false, None).unwrap();
    assert_eq!((roomy.starts_m.len(), roomy.lowered_from), (8, None));
    // Too short is section 5's length error; no room at all is one patch.
    assert!(matches!(
        plan_patches(0.05, 0.0, 0.1, false, None),
        Err(SamplingError::TooShort { .. })
    ));
    let tight = plan_patches(0.1, 0.0, 0.1, false, None).unwrap();
    assert_eq!(tight.starts_m, [0.0]);
}

#[test]
fn periodic_starts_wrap_over_the_period() {
    let p = plan_patches(0.2, 0.15, 0.05, true, Some(4)).unwrap();
    assert_eq!(p.usable_m, 0.2);
    let want = [0.15, 0.05, 0.0, 0.1];
    for (s, w) in p.starts_m.iter().zip(want) {
        assert!((s - w).abs() < 1e-12, "{s} vs {w}");
    }
    assert_eq!(p.overlapping_pairs, 0);
}

#[test]
fn statistics_use_students_t_and_are_null_for_one_patch() {
    // Student's t quantiles against the printed table (Fisher & Yates):
    // t(0.975, 1) = 12.706, (3) = 3.182, (7) = 2.365, (30) = 2.042.
    for (df, table) in [(1, 12.706), (3, 3.182), (7, 2.365), (30, 2.042)] {
        assert!((t975(df) - table).abs() < 6e-4, "df {df}: {}", t975(df));
    }
    let s = PatchStats::of(&[1.0, 2.0, 3.0, 4.0]);
    assert_eq!(s.mean, 2.5);
    let std = (5.0f64 / 3.0).sqrt();
    assert!((s.std.unwrap() - std).abs() < 1e-15);
    assert!((s.std_error.unwrap() - std / 2.0).abs() < 1e-15);
    let [lo, hi] = s.ci95.unwrap();
    let half = 3.182446305284263 * std / 2.0;
    assert!(
        (lo - (2.5 - half)).abs() < 1e-9 && (hi - (2.5 + half)).abs() < 1e-9,
        "{lo} {hi}"
    );
    let one = PatchStats::of(&[0.4]);
    assert_eq!((one.mean, one.std, one.ci95), (0.4, None, None));
}

#[test]
fn the_precision_target_stops_at_the_first_patch_count_that_meets_it() {
    // The nine CAPTIF station 0 patches (mu at 1 m/s).
    let mu = [
        0.372, 0.536, 0.380, 0.500, 0.329, 0.466, 0.487, 0.403, 0.426,
    ];
    let all = PatchStats::of(&mu);
    let cv = all.std.unwrap() / all.mean;
    assert!((cv - 0.15).abs() < 0.01, "CV {cv}: the issue's 15 %");
    // A target as loose as the nine patches' own half-width is met by 9 or
    // fewer; each smaller K failed it.
    let target = all.half_width().unwrap() / all.mean.abs();
    let (k, reached) = patches_for_target(&mu, 2, target);
    assert!(reached && k <= 9);
    for j in 2..k {
        assert!(!PatchStats::of(&mu[..j]).reaches(target), "{j}");
    }
    // An unreachable target: every patch, not reached.
    assert_eq!(patches_for_target(&mu, 2, 1e-6), (9, false));
    // The answer depends on the values only, never on how many were run.
    assert_eq!(patches_for_target(&mu[..k], 2, target), (k, true));
}

#[test]
fn segments_split_the_line_and_a_short_last_piece_is_dropped() {
    let p = plan_segments(65.05, 20.0, 0.109).unwrap();
    assert_eq!(
        p.segments,
        [(0.0, 20.0), (20.0, 40.0), (40.0, 60.0), (60.0, 65.05)]
    );
    assert_eq!(p.dropped_m, None);
    let p = plan_segments(60.05, 20.0, 0.109).unwrap();
    assert_eq!(p.segments.len(), 3);
    assert!((p.dropped_m.unwrap() - 0.05).abs() < 1e-9);
    assert!(
        plan_segments(100.0, 20.05, 0.1).is_err(),
        "not a multiple of 0.1 m"
    );
    assert!(
        plan_segments(100.0, 0.1, 0.109).is_err(),
        "shorter than a patch"
    );
}
