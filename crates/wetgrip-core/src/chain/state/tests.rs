use super::*;
use crate::chain::ChainSettings;
use crate::material::Material;

/// The penetration module's fused rescale and refresh gives bitwise
/// what [`Chain::rescale`] (without booking) and then
/// [`Chain::refresh_history`] give, on a chain with arbitrary forces,
/// heights, bins and scales; and the forces are those scaled from
/// scratch: each column's by s'_new / s'_old, each link's by the ratio
/// of its two EREs' mean scales.
#[test]
fn fused_rescale_and_refresh_equals_the_two_passes() {
    let material = Material::builtin();
    let s = ChainSettings {
        elements: 300,
        ..ChainSettings::default()
    };
    let model = ChainModel::new(&material, &s);
    let n = model.n;
    let mut table = ArmTable::new(&model, 293.15, 1e-6, usize::MAX);
    let mut chain = Chain::new(&model, 0.0, 293.15);
    chain.relayout(&model, table.fast());
    let mut rng = crate::texture::synth::SplitMix64::new(21);
    for f in chain.f_col.iter_mut().chain(chain.f_link.iter_mut()) {
        *f = (rng.next_f64() - 0.5) * 10.0;
    }
    for j in 0..n {
        chain.y[j] = (rng.next_f64() - 0.5) * 1e-4;
        chain.u[j] = rng.next_f64() * 1e-4;
        chain.w_col[j] = rng.next_f64() * 1e-3;
        chain.bin_col[j] = (rng.next_f64() * 20.0) as u32;
        table.ensure(chain.bin_col[j], &model);
    }
    for j in 0..n - 1 {
        chain.w_link[j] = rng.next_f64() * 1e-3;
        chain.bin_link[j] = (rng.next_f64() * 20.0) as u32;
        table.ensure(chain.bin_link[j], &model);
    }
    for round in 0..3 {
        // Some scales unchanged (r = 1 skips the scaling), most not.
        let scales: Vec<f64> = (0..n)
            .map(|j| {
                if j % 7 == round {
                    chain.scale[j]
                } else {
                    0.5 + rng.next_f64()
                }
            })
            .collect();
        let mut two = chain.clone();
        let lanes = chain.stride;
        let col_ratio: Vec<f64> = (0..n).map(|j| scales[j] / chain.scale[j]).collect();
        let link_ratio: Vec<f64> = (0..n - 1)
            .map(|j| (scales[j] + scales[j + 1]) / (chain.scale[j] + chain.scale[j + 1]))
            .collect();
        let (f_col, f_link) = (chain.f_col.clone(), chain.f_link.clone());
        two.rescale(&model, &scales);
        two.refresh_history(&model, &table);
        let _ = chain.rescale_and_refresh(&model, &table, &scales);
        for (i, (a, b)) in chain.f_col.iter().zip(&f_col).enumerate() {
            let want = b * col_ratio[i / lanes];
            assert!((a - want).abs() <= 1e-14 * want.abs(), "column force {i}");
        }
        for (i, (a, b)) in chain.f_link[..(n - 1) * lanes]
            .iter()
            .zip(&f_link)
            .enumerate()
        {
            let want = b * link_ratio[i / lanes];
            assert!((a - want).abs() <= 1e-14 * want.abs(), "link force {i}");
        }
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (a, b) in [
            (&chain.f_col, &two.f_col),
            (&chain.f_link, &two.f_link),
            (&chain.w_col, &two.w_col),
            (&chain.w_link, &two.w_link),
            (&chain.scale, &two.scale),
            (&chain.inv_scale, &two.inv_scale),
            (&chain.link_s, &two.link_s),
            (&chain.inv_link_s, &two.inv_link_s),
            (&chain.hc, &two.hc),
            (&chain.kc, &two.kc),
            (&chain.hl, &two.hl),
            (&chain.kl, &two.kl),
        ] {
            assert_eq!(bits(a), bits(b), "round {round}");
        }
        assert_eq!(chain.rim_force.to_bits(), two.rim_force.to_bits());
        assert!(chain.rim_force != 0.0 && chain.hc.iter().any(|&h| h != 0.0));
    }
}
