#[test]
fn example_reads_and_crops() {
    let p = super::profile()
        .crop(Some(super::CROP_M.0), Some(super::CROP_M.1))
        .unwrap();
    assert!((p.length_m() - 1.808).abs() < 0.001);
}
