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
