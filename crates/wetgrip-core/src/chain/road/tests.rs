use super::*;
use crate::chain::tests::synthetic;

/// The heights `fill` interpolates where the nodes fall between grid
/// points are bitwise the same in its AVX build (strides between 2 and 3
/// grid steps, the defaults' 2.00046 among them) and its portable one, at
/// every step of the slide, for node counts that leave a tail; and they
/// are the interpolation of the grid, node by node.
#[test]
fn the_road_fill_avx_build_is_bitwise_its_portable_build() {
    use crate::chain::passes::PORTABLE;
    if !crate::chain::arm::simd_available() {
        eprintln!("no AVX and FMA here: both runs take the portable code");
    }
    let p = synthetic(20e-3, 10e-6, 17);
    let dx = 3.3e-6;
    for (stride, nodes) in [
        (2.00046, 3001),
        (2.2, 501),
        (2.5, 302),
        (2.9, 57),
        (1.7, 100),
    ] {
        let step = dx / stride;
        let length = nodes as f64 * dx + 1e-3;
        let road = Road::new(&p, 1e-3, length, step, dx, false).unwrap();
        let steps = ((length - nodes as f64 * dx) / step) as usize - 2;
        let (mut fast, mut slow) = (vec![0.0; nodes], vec![0.0; nodes]);
        for k in (0..steps).step_by(7) {
            road.fill(k, &mut fast);
            PORTABLE.with(|p| p.set(true));
            road.fill(k, &mut slow);
            PORTABLE.with(|p| p.set(false));
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fast), bits(&slow), "stride {stride}, step {k}");
            for (j, &w) in fast.iter().enumerate() {
                let pos = j as f64 * road.stride;
                let cell = pos as usize + k;
                let f = pos - pos.floor();
                let (a, b) = (road.grid[cell], road.grid[cell + 1]);
                assert_eq!(
                    w.to_bits(),
                    (a + f * (b - a)).to_bits(),
                    "stride {stride}, step {k}, node {j}"
                );
            }
        }
    }
}

/// The road's grid, made in one resampling, is the profile's linear
/// interpolation at each grid position, as one call per position makes it
/// (bitwise); with `periodic` a window past the profile's end wraps: in the
/// last mean spacing it runs linearly from the last sample to the first,
/// then the profile starts again.
#[test]
fn the_grid_is_the_profile_at_its_positions() {
    let p = synthetic(20e-3, 10e-6, 17);
    let (step, dx) = (1.3e-6, 3.3e-6);
    let offset = 3e-3;
    let road = Road::new(&p, offset, 5e-3, step, dx, false).unwrap();
    for (k, &h) in road.grid.iter().enumerate() {
        let x = (offset + k as f64 * step).min(p.length_m());
        assert_eq!(h.to_bits(), p.heights_at(&[x])[0].to_bits(), "point {k}");
    }
    let (length, spacing) = (p.length_m(), p.mean_spacing_m());
    let offset = length - 1e-3;
    let road = Road::new(&p, offset, 3e-3, step, dx, true).unwrap();
    let (first, last) = (p.h_m[0], p.h_m[p.h_m.len() - 1]);
    let (mut wrapped, mut again) = (0, 0);
    for (k, &h) in road.grid.iter().enumerate() {
        let xp = (offset + k as f64 * step).rem_euclid(length + spacing);
        let want = if xp > length {
            wrapped += 1;
            last + (first - last) * (xp - length) / spacing
        } else {
            if xp < offset {
                again += 1;
            }
            p.heights_at(&[xp])[0]
        };
        assert_eq!(h.to_bits(), want.to_bits(), "periodic point {k}");
    }
    assert!(
        wrapped > 0 && again > 0,
        "the window wraps: {wrapped}, {again}"
    );
}
