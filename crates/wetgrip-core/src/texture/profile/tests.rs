use super::*;

#[test]
fn sorts_and_rejects_duplicates() {
    let p = Profile::from_pairs(vec![2.0, 0.0, 1.0], vec![3.0, 1.0, 2.0]).unwrap();
    assert_eq!(p.x_m, vec![0.0, 1.0, 2.0]);
    assert_eq!(p.h_m, vec![1.0, 2.0, 3.0]);
    let e = Profile::from_pairs(vec![0.0, 1.0, 1.0], vec![1.0, 2.0, 3.0]).unwrap_err();
    assert!(matches!(
        e,
        TextureError::DuplicateDistance {
            first_line: 2,
            second_line: 3,
            ..
        }
    ));
}

#[test]
fn crop_is_half_open_and_relative() {
    let p = Profile::uniform(1.0, (0..10).map(|i| i as f64).collect()).unwrap();
    let c = p.crop(Some(2.0), Some(5.0)).unwrap();
    assert_eq!(c.x_m, vec![0.0, 1.0, 2.0]);
    assert_eq!(c.h_m, vec![2.0, 3.0, 4.0]);
    assert!(p.crop(Some(5.0), Some(5.0)).is_err());
}

#[test]
fn dropouts_interpolate_with_ends_held() {
    let x = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
    let y = [f64::NAN, 1.0, f64::NAN, f64::NAN, 4.0, f64::NAN];
    assert_eq!(fill_gaps(&x, &y), vec![1.0, 1.0, 2.0, 3.0, 4.0, 4.0]);
}

#[test]
fn too_many_dropouts_names_counts() {
    let mut h = vec![1.0; 10];
    h[3] = f64::NAN;
    h[4] = f64::NAN;
    let p = Profile::uniform(1.0, h).unwrap();
    let e = p.check_dropouts(0.1).unwrap_err();
    assert_eq!(
        e.to_string(),
        "2 of 10 samples (20.0 %) are dropouts; at most 10 % are allowed"
    );
    assert_eq!(p.check_dropouts(0.2).unwrap(), 2);
}

#[test]
fn detrend_removes_line_exactly() {
    let x: Vec<f64> = (0..50).map(|i| i as f64 * 0.1).collect();
    let y: Vec<f64> = x.iter().map(|x| 3.0 - 2.0 * x + (7.0 * x).sin()).collect();
    let d = detrend(&x, &y);
    let (a, b) = fit_line(&x, &d);
    assert!(a.abs() < 1e-12 && b.abs() < 1e-12);
}

#[test]
fn resample_linear_interpolates_and_holds() {
    let x = [0.0, 1.0, 2.0];
    let y = [0.0, 10.0, 0.0];
    assert_eq!(
        resample_linear(&x, &y, &[-1.0, 0.5, 1.5, 3.0]),
        vec![0.0, 5.0, 5.0, 0.0]
    );
}

/// A line with dropouts, sloped, at uneven spacing: what the in-place
/// paths must reproduce bitwise.
fn uneven_line() -> Profile {
    let x: Vec<f64> = (0..400)
        .map(|i| 0.37 + i as f64 * 1.1e-4 + ((i * 7919) % 13) as f64 * 3e-6)
        .collect();
    let h: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, x)| {
            if i % 17 == 3 || (40..44).contains(&i) {
                f64::NAN
            } else {
                1e-3 * (x * 900.0).sin() + 0.02 * x
            }
        })
        .collect();
    Profile::from_pairs(x, h).unwrap()
}

#[test]
fn cropping_keeps_the_samples_in_range_relative_to_the_start() {
    // Against the crop written out: keep start <= x < end, subtract start.
    let p = uneven_line();
    for (start, end) in [(None, None), (Some(0.38), None), (Some(0.381), Some(0.39))] {
        let s = start.unwrap_or(p.x_m[0]);
        let e = end.unwrap_or(f64::INFINITY);
        let (x, h): (Vec<f64>, Vec<f64>) = p
            .x_m
            .iter()
            .zip(&p.h_m)
            .filter(|(x, _)| **x >= s && **x < e)
            .map(|(x, h)| (x - s, *h))
            .unzip();
        let c = p.clone().into_cropped(start, end).unwrap();
        assert_eq!(c.x_m.len(), x.len());
        assert!(x
            .iter()
            .zip(&c.x_m)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(h
            .iter()
            .zip(&c.h_m)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
    // The refusal names the profile's span as read, not as overwritten.
    let e = p
        .clone()
        .into_cropped(Some(0.4), Some(0.40001))
        .unwrap_err();
    assert!(e.to_string().contains("spanning 370 mm"), "{e}");
}

#[test]
fn preparing_in_place_matches_the_written_out_steps() {
    // MODEL.md 1: dropouts interpolated (ends held), then mean and line
    // removed; here each step by the copying helpers, against the in-place
    // preparation.
    let p = uneven_line().crop(Some(0.37), None).unwrap();
    let filled = fill_gaps(&p.x_m, &p.h_m);
    let expect = detrend(&p.x_m, &filled);
    let prepared = PreparedProfile::from_cropped(p.clone(), 0.2).unwrap();
    assert_eq!(
        prepared.dropouts,
        p.h_m.iter().filter(|h| h.is_nan()).count()
    );
    assert!(expect
        .iter()
        .zip(&prepared.h_m)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    // The filled values lie on the lines between their valid neighbours.
    let (a, b) = (39, 44);
    for (i, f) in filled.iter().enumerate().take(b).skip(a + 1) {
        let t = (p.x_m[i] - p.x_m[a]) / (p.x_m[b] - p.x_m[a]);
        let line = p.h_m[a] + t * (p.h_m[b] - p.h_m[a]);
        assert!((f - line).abs() < 1e-15, "{i}");
    }
}

#[test]
fn unsorted_samples_sort_by_distance_and_name_their_lines() {
    let p = Profile::from_pairs(vec![3.0, 1.0, 2.0, 0.5], vec![30.0, 10.0, 20.0, 5.0]).unwrap();
    assert_eq!(p.x_m, vec![0.5, 1.0, 2.0, 3.0]);
    assert_eq!(p.h_m, vec![5.0, 10.0, 20.0, 30.0]);
    let e = Profile::from_pairs(vec![3.0, 1.0, 2.0, 1.0], vec![0.0; 4]).unwrap_err();
    assert!(matches!(
        e,
        TextureError::DuplicateDistance {
            first_line: 2,
            second_line: 4,
            ..
        }
    ));
}
