use super::*;
use crate::texture::synth::SelfAffine;
use crate::texture::Profile;

fn profile(length_m: f64, dx_m: f64) -> PreparedProfile {
    let n = (length_m / dx_m) as usize + 1;
    let h = SelfAffine {
        n,
        dx_m,
        hurst: 0.8,
        rolloff_wavelength_m: 5e-3,
        rms_m: 0.5e-3,
        seed: 17,
    }
    .generate();
    let p = Profile::from_pairs((0..n).map(|i| i as f64 * dx_m).collect(), h).unwrap();
    PreparedProfile::new(&p, 0.1).unwrap()
}

/// Where the EREs sit on the grid (a whole stride: 1, 2 or 3 friction
/// steps per ERE spacing) and the profile does not wrap, `heights` gives
/// bitwise what `fill` writes at every step of the slide, and nothing past
/// the grid's end; with a fractional stride or a wrapping profile it gives
/// nothing (the caller fills).
#[test]
fn heights_are_what_fill_writes() {
    let p = profile(20e-3, 10e-6);
    let nodes = 300;
    let dx = 3.3e-6;
    for (stride, periodic, whole) in [
        (1.0, false, true),
        (2.0, false, true),
        (3.0, false, true),
        (2.5, false, false),
        (2.0, true, false),
    ] {
        let step = dx / stride;
        let length = nodes as f64 * dx + 2e-3;
        let road = Road::new(&p, 1e-3, length, step, dx, periodic).unwrap();
        let steps = ((length - nodes as f64 * dx) / step) as usize;
        let mut w = vec![0.0; nodes];
        let mut seen = 0;
        for k in 0..steps {
            match road.heights(k, nodes) {
                Some(h) => {
                    road.fill(k, &mut w);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(h), bits(&w), "stride {stride}, step {k}");
                    seen += 1;
                }
                None => assert!(!whole, "stride {stride}, step {k}: no heights"),
            }
        }
        assert_eq!(seen > 0, whole, "stride {stride}, periodic {periodic}");
        assert!(
            road.heights(road.grid.len(), nodes).is_none(),
            "past the grid"
        );
    }
}
