use super::*;
use crate::chain::ChainSettings;
use crate::material::Material;
use crate::texture::synth::SplitMix64;

/// A chain of 302 EREs (not a multiple of four: the passes' four-wide
/// code leaves a tail) at the default settings, its `slow` slowest arms
/// lumped, with arbitrary forces, heights, compressions, lumped factors,
/// slow integrals and temperature bins (the table has every bin it uses),
/// and the generator that drew them, from `seed`. The forces have 12
/// significant bits, the scales are 1: a ramp of [`ramp_scales`] scales
/// them exactly in the stored precision, so its paths can be compared
/// bitwise.
fn random_chain(seed: u64, slow: usize) -> (ChainModel, ArmTable, Chain, SplitMix64) {
    random_chain_of(302, seed, slow)
}

/// [`random_chain`] of `n` EREs.
fn random_chain_of(n: usize, seed: u64, slow: usize) -> (ChainModel, ArmTable, Chain, SplitMix64) {
    let material = Material::builtin();
    let s = ChainSettings {
        elements: n,
        ..ChainSettings::default()
    };
    let model = ChainModel::new(&material, &s);
    let n = model.n;
    let mut table = ArmTable::with_slow(&model, 293.15, 1e-6, usize::MAX, slow);
    let mut chain = Chain::new(&model, 0.0, 293.15);
    chain.relayout(&model, &table);
    assert_eq!(chain.slow(), slow);
    let mut rng = SplitMix64::new(seed);
    for f in chain.f_col.iter_mut().chain(chain.f_link.iter_mut()) {
        *f = (((rng.next_f64() - 0.5) * 4096.0).round() / 512.0) as ArmForce;
    }
    for j in 0..n {
        chain.y[j] = (rng.next_f64() - 0.5) * 1e-4;
        chain.u[j] = rng.next_f64() * 1e-4;
        chain.w_col[j] = rng.next_f64() * 1e-3;
        if slow > 0 {
            chain.g_col[j] = (rng.next_f64() - 0.3) * 1e-6;
        }
        chain.bin_col[j] = (rng.next_f64() * 20.0) as u32;
        table.ensure(chain.bin_col[j], &model);
    }
    for j in 0..n - 1 {
        chain.w_link[j] = rng.next_f64() * 1e-3;
        if slow > 0 {
            chain.g_link[j] = (rng.next_f64() - 0.3) * 1e-7;
        }
        chain.bin_link[j] = (rng.next_f64() * 20.0) as u32;
        table.ensure(chain.bin_link[j], &model);
    }
    (model, table, chain, rng)
}

/// Kraus scales for a ramp step on `n` EREs: every `stay_every`-th keeps
/// scale 1, the others are drawn from 0.6-1.4 in steps of 1/256 (so their
/// ratios to 1, and their pairs' means, scale a 12-bit force exactly).
fn ramp_scales(rng: &mut SplitMix64, n: usize, stay_every: usize) -> Vec<f64> {
    (0..n)
        .map(|j| {
            if j % stay_every == 0 {
                1.0
            } else {
                (154.0 + (205.0 * rng.next_f64()).floor()) / 256.0
            }
        })
        .collect()
}

/// The step of the ramp tests: 2 us, quasi-static (the chains have no mass).
fn step_params<'a>(
    model: &'a ChainModel,
    table: &'a ArmTable,
    helper: Option<&'a crate::chain::helper::Helper>,
) -> crate::chain::step::StepParams<'a> {
    crate::chain::step::StepParams {
        model,
        table,
        dt_s: 2e-6,
        integrator: crate::chain::integrator::GenAlpha::new(0.8),
        max_iterations: 50,
        helper,
    }
}

/// [`Chain::rescale`], the general method the ramp's O(1) rescale is
/// checked against, scales the forces from scratch on a chain with
/// arbitrary forces, heights, bins and scales: each column's by s'_new /
/// s'_old, each link's by the ratio of its two EREs' mean scales (to the
/// single-precision rounding of the stored forces), the lumped factors
/// by the same ratios, and sets the rim force to the sum of the columns'
/// new forces.
#[test]
fn rescale_scales_every_force_by_its_springs_ratio() {
    for slow in [0, 6] {
        rescale_scales_every_force_by_its_springs_ratio_with(slow);
    }
}

fn rescale_scales_every_force_by_its_springs_ratio_with(slow: usize) {
    let (model, _table, mut chain, mut rng) = random_chain(21, slow);
    let n = model.n;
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
        let lanes = chain.stride;
        let col_ratio: Vec<f64> = (0..n).map(|j| scales[j] / chain.scale[j]).collect();
        let link_ratio: Vec<f64> = (0..n - 1)
            .map(|j| (scales[j] + scales[j + 1]) / (chain.scale[j] + chain.scale[j + 1]))
            .collect();
        let (f_col, f_link) = (chain.f_col.clone(), chain.f_link.clone());
        let (w_col, w_link) = (chain.w_col.clone(), chain.w_link.clone());
        let soft = chain.rescale(&model, &scales);
        assert!(soft != 0.0);
        // The ratio's last bits: r is new x (1 / old) in the code.
        let tol = 1e-14;
        for j in 0..n {
            for i in 0..lanes {
                let k = crate::chain::arm::slot(lanes, j, i);
                // Scaled in single precision: r rounded to it, then the
                // product (each to the nearest value).
                let tol = 2.0 * crate::chain::arm::ARM_FORCE_ROUNDING + tol;
                let want = f64::from(f_col[k]) * col_ratio[j];
                let a = f64::from(chain.f_col[k]);
                assert!((a - want).abs() <= tol * want.abs(), "column {j} force {i}");
                if j + 1 < n {
                    let want = f64::from(f_link[k]) * link_ratio[j];
                    let a = f64::from(chain.f_link[k]);
                    assert!((a - want).abs() <= tol * want.abs(), "link {j} force {i}");
                }
            }
            let want = w_col[j] * col_ratio[j];
            assert!(
                (chain.w_col[j] - want).abs() <= tol * want.abs(),
                "column {j} W"
            );
            assert_eq!(chain.scale[j].to_bits(), scales[j].to_bits());
            if j + 1 < n {
                let want = w_link[j] * link_ratio[j];
                assert!(
                    (chain.w_link[j] - want).abs() <= tol * want.abs(),
                    "link {j} W"
                );
                let mean = 0.5 * (scales[j] + scales[j + 1]);
                assert_eq!(chain.link_s[j].to_bits(), mean.to_bits(), "link {j} scale");
            }
        }
        let forces: Vec<f64> = (0..n).map(|j| chain.column_force(&model, j)).collect();
        let sum: f64 = forces.iter().sum();
        let size: f64 = forces.iter().map(|f| f.abs()).sum();
        assert!(
            (chain.rim_force - sum).abs() <= 1e-12 * size,
            "rim force {} vs {sum}",
            chain.rim_force
        );
        assert!(chain.rim_force != 0.0);
    }
}

/// The ramp's rescale, settled ([`Chain::settle_ramp`], what the next
/// step's passes do), gives the forces and scales of [`Chain::rescale`]
/// bitwise, its softening work to 1e-12, stiffnesses to 1e-12, and the
/// history terms and rim force of a refresh from scratch
/// ([`Chain::refresh_history`]) to 1e-12 and the rounding of the stored
/// forces they sum: the ramp scales the history terms by r in f64, the
/// refresh sums the scaled forces as stored, each within twice
/// [`ARM_FORCE_ROUNDING`] of r f (r rounded to the arms' precision, then
/// the product; every a_i is at most 1); with slow arms lumped and
/// without.
#[test]
fn ramp_rescale_equals_rescale_and_refresh() {
    for slow in [0, 6] {
        ramp_rescale_equals_rescale_and_refresh_with(slow);
    }
}

fn ramp_rescale_equals_rescale_and_refresh_with(slow: usize) {
    let (model, table, mut chain, mut rng) = random_chain(5, slow);
    assert!(chain.fast() > 0, "lumped arms are scaled too");
    let n = model.n;
    chain.refresh_history(&model, &table);
    let within = |a: &[f64], b: &[f64], bound: &[f64], what: &str| {
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= bound[i] + 1e-12 * y.abs() + 1e-300,
                "{what} {i}: {x} vs {y}"
            );
        }
    };
    let close = |a: &[f64], b: &[f64], what: &str| within(a, b, &vec![0.0; a.len()], what);
    // The stateful arms' stored forces' rounding, summed by block.
    let rounding = |c: &Chain, link: bool| -> Vec<f64> {
        let blocks = if link { c.n - 1 } else { c.n };
        (0..blocks)
            .map(|j| {
                let arms = c.fast()..c.na - c.slow();
                let f = |i| {
                    if link {
                        c.link_arm_force(&model, j, i)
                    } else {
                        c.column_arm_force(&model, j, i)
                    }
                };
                2.0 * crate::chain::arm::ARM_FORCE_ROUNDING * arms.map(|i| f(i).abs()).sum::<f64>()
            })
            .collect()
    };
    for round in 0..3 {
        let scales: Vec<f64> = (0..n)
            .map(|j| {
                if j % 5 == round {
                    chain.scale[j]
                } else {
                    0.5 + rng.next_f64()
                }
            })
            .collect();
        let mut two = chain.clone();
        let soft_two = two.rescale(&model, &scales);
        two.refresh_history(&model, &table);
        let soft = chain.ramp_rescale(&model, RampScales::fixed(&scales));
        assert!(chain.ramp.pending);
        let soft = soft + chain.settle_ramp();
        close(&[soft], &[soft_two], "softening");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let bits32 = |v: &[ArmForce]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (a, b) in [(&chain.f_col, &two.f_col), (&chain.f_link, &two.f_link)] {
            assert_eq!(bits32(a), bits32(b), "round {round}");
        }
        for (a, b) in [
            (&chain.w_col, &two.w_col),
            (&chain.w_link, &two.w_link),
            (&chain.scale, &two.scale),
            (&chain.link_s, &two.link_s),
        ] {
            assert_eq!(bits(a), bits(b), "round {round}");
        }
        assert!(soft != 0.0);
        let (col, link) = (rounding(&two, false), rounding(&two, true));
        within(&chain.hc, &two.hc, &col, "hc");
        close(&chain.kc, &two.kc, "kc");
        within(&chain.hl, &two.hl, &link, "hl");
        close(&chain.kl, &two.kl, "kl");
        let all = [col.iter().sum::<f64>()];
        within(&[chain.rim_force], &[two.rim_force], &all, "rim force");
    }
}

/// A ramp left to the next step (the friction module's path) and a ramp
/// made before it give the same step: the arm forces bitwise, heights,
/// history terms, rim force and dissipation to 1e-11, and the softening work (the ramp's
/// part plus the step's) to 1e-12 and the bound of the step's energy sums
/// in single precision (the settled ramp sums them in f64); on one thread
/// and two alike, bitwise; with slow arms lumped and without.
#[test]
fn a_ramp_left_to_the_step_equals_the_ramp_made_before_it() {
    for slow in [0, 6] {
        a_ramp_left_to_the_step_equals_the_ramp_made_before_it_with(slow);
    }
}

fn a_ramp_left_to_the_step_equals_the_ramp_made_before_it_with(slow: usize) {
    use crate::chain::step::RimDrive;
    let (model, table, mut chain, mut rng) = random_chain(9, slow);
    let n = model.n;
    chain.refresh_history(&model, &table);
    let close = |a: &[f64], b: &[f64], tol: f64, what: &str| {
        let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= tol * scale, "{what} {i}: {x} vs {y}");
        }
    };
    let scales = ramp_scales(&mut rng, n, 4);
    // The road far below: no contact, the rim held where it is.
    let w = vec![-1.0; n];
    let drive = RimDrive::Position(chain.rim);
    let helper = crate::chain::helper::Helper::new().unwrap();
    let run = |mut c: Chain, lazy: bool, two_threads: bool| {
        // Settled before the step: the scaling made in a pass of its own.
        let soft = c.ramp_rescale(&model, RampScales::fixed(&scales));
        let soft = if lazy { soft } else { soft + c.settle_ramp() };
        let params = step_params(&model, &table, two_threads.then_some(&helper));
        let out = c.step(&params, &w, drive).unwrap();
        assert!(!c.ramp.pending);
        (c, soft + out.softening, out)
    };
    let (settled, soft_s, out_s) = run(chain.clone(), false, false);
    let (lazy, soft_l, out_l) = run(chain.clone(), true, false);
    let (lazy2, soft_l2, out_l2) = run(chain.clone(), true, true);
    assert_eq!(out_s.softening, 0.0);
    assert!(out_l.softening != 0.0);
    // The step's part, sum_j k_j sum_i f_i^2 / c_i, in magnitude: each
    // block's sum in single precision is within gamma_(n+2) of it.
    let pending = {
        let mut c = chain.clone();
        c.ramp_rescale(&model, RampScales::fixed(&scales));
        c
    };
    let lanes = pending.stride;
    let energy = |f: &[ArmForce], j: usize| {
        (0..lanes)
            .map(|i| {
                let x = f64::from(f[crate::chain::arm::slot(lanes, j, i)]);
                x * x * pending.inv_c[i]
            })
            .sum::<f64>()
    };
    let mag = (0..n)
        .map(|j| pending.ramp.k_col[j].abs() * energy(&pending.f_col, j))
        .chain((0..n - 1).map(|l| pending.ramp.k_link[l].abs() * energy(&pending.f_link, l)))
        .sum::<f64>();
    let bound = crate::chain::arm::single_sum_bound(lanes + 2) * mag;
    assert!(
        (soft_l - soft_s).abs() <= 1e-12 * soft_s.abs() + bound,
        "softening: {soft_l} vs {soft_s}, bound {bound}"
    );
    close(
        &[out_l.dissipation],
        &[out_s.dissipation],
        1e-11,
        "dissipation",
    );
    close(&[lazy.rim_force], &[settled.rim_force], 1e-11, "rim force");
    let wide = |v: &[ArmForce]| v.iter().map(|&f| f64::from(f)).collect::<Vec<_>>();
    for (a, b, what) in [
        (&wide(&lazy.f_col), &wide(&settled.f_col), "column forces"),
        (&wide(&lazy.f_link), &wide(&settled.f_link), "link forces"),
        (&lazy.y, &settled.y, "heights"),
        (&lazy.hc, &settled.hc, "hc"),
        (&lazy.hl, &settled.hl, "hl"),
        (&lazy.kc, &settled.kc, "kc"),
    ] {
        close(a, b, 1e-11, what);
    }
    let bits = |v: &[ArmForce]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    // Both ways scale each stored force by r in the arms' precision, so the
    // step updates the same forces: bitwise the same.
    assert_eq!(bits(&lazy.f_col), bits(&settled.f_col), "column forces");
    assert_eq!(bits(&lazy.f_link), bits(&settled.f_link), "link forces");
    assert_eq!(bits(&lazy2.f_col), bits(&lazy.f_col));
    assert_eq!(bits(&lazy2.f_link), bits(&lazy.f_link));
    assert_eq!(soft_l2.to_bits(), soft_l.to_bits());
    assert_eq!(out_l2.dissipation.to_bits(), out_l.dissipation.to_bits());
}

/// The arm passes' AVX code (the arms of eight EREs at a time where a
/// group shares its row, of four otherwise), and the ramp's (`Chain::ramp_rescale`), give
/// bitwise the numbers of their portable per-ERE code: every
/// force, lumped factor, compression and its range, history term, total
/// and dissipation, the rim force and the softening work, and the step's
/// own loops (`Chain::step` compiled for AVX): heights, contact forces and
/// the road's and the load's work, the road pressing a third of the
/// nodes; with a pending
/// Kraus ramp and without (the ramp from scales away from 1, a third of
/// them staying, where its ratio must be exactly 1 though s (1 / s) need
/// not round to 1), with slow arms lumped (their integrals too) and
/// without, the columns' range tracked and not, on groups of eight in one
/// bin, in two and on arbitrary bins (rows change inside a group of four).
#[test]
fn the_passes_avx_code_is_bitwise_their_portable_code() {
    if !crate::chain::arm::simd_available() {
        eprintln!("no AVX and FMA here: both runs take the portable code");
    }
    // 302 EREs leave a tail of two; 304 end on a whole group of columns,
    // 297 on a whole group of links.
    for n in [302, 304, 297] {
        for slow in [0, 6] {
            for range in [false, true] {
                the_passes_avx_code_is_bitwise_their_portable_code_with(n, slow, range);
            }
        }
    }
}

fn the_passes_avx_code_is_bitwise_their_portable_code_with(n: usize, slow: usize, range: bool) {
    use crate::chain::passes::{EIGHT, PORTABLE};
    use crate::chain::step::RimDrive;
    let (model, mut table, mut chain, mut rng) = random_chain_of(n, 13, slow);
    assert_eq!(model.n, n);
    // The first hundred EREs in one bin: their groups take the
    // coefficients' broadcast path, the rest the transposed one; then
    // groups of eight in two bins, the second from lane g + 1 of group g
    // on (the AVX code's halves in one row, in two or, at g = 3, each in
    // one).
    table.ensure(3, &model);
    table.ensure(4, &model);
    for j in 0..100 {
        chain.bin_col[j] = 3;
        chain.bin_link[j] = 3;
    }
    for g in 0..7 {
        for l in 0..8 {
            let j = 104 + 8 * g + l;
            let bin = if l > g { 4 } else { 3 };
            chain.bin_col[j] = bin;
            chain.bin_link[j] = bin;
        }
    }
    // The last two whole groups (of columns; of links at n = 297) in one
    // bin, then in two, the second bin's lanes first.
    let end = (n - 1) / 8 * 8;
    for j in end - 16..end {
        let bin = if j >= end - 8 && j % 8 < 3 { 4 } else { 3 };
        chain.bin_col[j] = bin;
        chain.bin_link[j] = bin;
    }
    if n.is_multiple_of(8) {
        for j in n - 8..n {
            let bin = if j % 8 < 5 { 3 } else { 4 };
            chain.bin_col[j] = bin;
            if j < n - 1 {
                chain.bin_link[j] = bin;
            }
        }
    }
    // Scales away from 1 (so 1 / s is not exact, and s (1 / s) need not
    // round to 1 where a scale stays).
    let first: Vec<f64> = (0..n).map(|_| 0.55 + 0.9 * rng.next_f64()).collect();
    chain.rescale(&model, &first);
    chain.refresh_history(&model, &table);
    // The column pass has a copy with the range tracked and one without.
    if range {
        chain.reset_range();
    }
    let (lo, hi) = (chain.u_min.clone(), chain.u_max.clone());
    // A ramp part of the way from the chain's scales to new ones (every
    // third ERE's scale staying, so its ratio is exactly 1): the scales
    // are made where the ramp loads them.
    let starts = chain.scale.clone();
    let targets: Vec<f64> = ramp_scales(&mut rng, n, 3)
        .iter()
        .zip(&starts)
        .enumerate()
        .map(|(j, (t, s))| if j % 3 == 0 { *s } else { *t })
        .collect();
    let ramped = RampScales {
        from: &starts,
        to: &targets,
        part: 0.37,
    };
    // Every third node pressed by the road (the step's contact code too).
    let w: Vec<f64> = (0..n)
        .map(|j| if j % 3 == 0 { chain.y[j] + 1e-4 } else { -1.0 })
        .collect();
    let drive = RimDrive::Position(chain.rim - 1e-5);
    let params = step_params(&model, &table, None);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    // The AVX code and the portable code.
    let run = |ramp: bool, portable: bool| {
        let mut c = chain.clone();
        PORTABLE.with(|p| p.set(portable));
        EIGHT.with(|e| e.set(0));
        let soft = if ramp {
            c.ramp_rescale(&model, ramped)
        } else {
            0.0
        };
        let out = c.step(&params, &w, drive);
        PORTABLE.with(|p| p.set(false));
        (c, soft, out.unwrap())
    };
    for ramp in [false, true] {
        let (a, soft_a, out_a) = run(ramp, false);
        // The AVX code ran whole groups in one kernel call, where it ran.
        let eight = EIGHT.with(|e| e.get());
        if crate::chain::arm::simd_available() {
            assert!(eight > 0, "groups of eight: {eight}");
        }
        let (b, soft_b, out_b) = run(ramp, true);
        assert_eq!(EIGHT.with(|e| e.get()), 0, "the portable code ran");
        let label = format!("ramp {ramp}");
        let bits32 = |v: &[ArmForce]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (x, y, what) in [
            (&a.f_col, &b.f_col, "column forces"),
            (&a.f_link, &b.f_link, "link forces"),
        ] {
            assert_eq!(bits32(x), bits32(y), "{what}, {label}");
        }
        for (x, y, what) in [
            (&a.w_col, &b.w_col, "column lumps"),
            (&a.w_link, &b.w_link, "link lumps"),
            (&a.u, &b.u, "compressions"),
            (&a.u_min, &b.u_min, "least compressions"),
            (&a.u_max, &b.u_max, "greatest compressions"),
            (&a.hc, &b.hc, "column history"),
            (&a.hl, &b.hl, "link history"),
            (&a.diss_col, &b.diss_col, "column dissipation"),
            (&a.diss_link, &b.diss_link, "link dissipation"),
            (&a.col_total, &b.col_total, "column totals"),
            (&a.g_col, &b.g_col, "column slow integrals"),
            (&a.g_link, &b.g_link, "link slow integrals"),
            (&a.kc, &b.kc, "column stiffnesses"),
            (&a.kl, &b.kl, "link stiffnesses"),
            (&a.scale, &b.scale, "scales"),
            (&a.link_s, &b.link_s, "link scales"),
            (&a.y, &b.y, "heights"),
            (&a.fc, &b.fc, "contact forces"),
            (&a.w, &b.w, "road heights kept"),
        ] {
            assert_eq!(bits(x), bits(y), "{what}, {label}");
        }
        assert!(a.diss_col.iter().all(|&d| d > 0.0), "every column moved");
        // Tracked, the range widened where the compression left it; else
        // it stayed.
        let widened = a.u_min.iter().zip(&lo).any(|(x, y)| x != y)
            || a.u_max.iter().zip(&hi).any(|(x, y)| x != y);
        assert_eq!(widened, range, "the range tracked: {range}");
        assert!(a.fc.iter().any(|&f| f > 0.0), "the road presses some nodes");
        assert_eq!(bits(&a.w), bits(&w), "the step keeps the road's heights");
        // The step moved every slow integral (and there are none without).
        let moved = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| p != q);
        assert_eq!(moved(&a.g_col, &chain.g_col), slow > 0);
        assert_eq!(moved(&a.g_link, &chain.g_link), slow > 0);
        assert_eq!(a.rim_force.to_bits(), b.rim_force.to_bits());
        assert_eq!(out_a.dissipation.to_bits(), out_b.dissipation.to_bits());
        assert_eq!(out_a.road_work.to_bits(), out_b.road_work.to_bits());
        assert_eq!(out_a.load_work.to_bits(), out_b.load_work.to_bits());
        assert_eq!(out_a.softening.to_bits(), out_b.softening.to_bits());
        assert_eq!(soft_a.to_bits(), soft_b.to_bits());
        assert_eq!(
            out_a.softening != 0.0,
            ramp,
            "a pending ramp's arm softening"
        );
    }
}

/// Giving slow arms their state back (`Chain::relayout` to a table that
/// lumps fewer) keeps every stateful arm force bitwise and each given-back
/// one to its rounding into the stored precision ([`ARM_FORCE_ROUNDING`]
/// relative); each column's force and the history terms (refreshed) to
/// that rounding of the forces they sum (plus 1e-12), and the stored
/// energy to twice it (the given-back arms' energies, all >= 0, are part
/// of it).
#[test]
fn giving_slow_arms_back_keeps_forces_and_energy() {
    use crate::chain::arm::ARM_FORCE_ROUNDING as EPS;
    let (model, table, mut chain, _) = random_chain(31, 6);
    chain.refresh_history(&model, &table);
    let before = chain.clone();
    let mut fewer = ArmTable::with_slow(&model, 293.15, 1e-6, usize::MAX, 2);
    for b in table.bins() {
        fewer.ensure(b, &model);
    }
    chain.relayout(&model, &fewer);
    chain.refresh_history(&model, &fewer);
    assert_eq!((chain.slow(), chain.stride), (2, before.stride + 4));
    let na = model.arms();
    // Arms fast..na - 6 were in state; na - 6..na - 2 are given back.
    let (kept, back) = (na - 6, na - 2);
    for (got, want) in [
        (
            chain.column_arm_forces(&model),
            before.column_arm_forces(&model),
        ),
        (
            chain.link_arm_forces(&model),
            before.link_arm_forces(&model),
        ),
    ] {
        let mut moved = 0;
        for (k, (x, y)) in got.iter().zip(&want).enumerate() {
            if (kept..back).contains(&(k % na)) {
                assert!((x - y).abs() <= EPS * y.abs(), "arm {k}: {x} vs {y}");
                moved += usize::from(x != y);
            } else {
                assert_eq!(x.to_bits(), y.to_bits(), "arm {k}");
            }
        }
        assert!(moved > 0, "the given-back forces were rounded");
    }
    let close = |x: f64, y: f64, bound: f64, what: &str| {
        assert!(
            (x - y).abs() <= bound + 1e-12 * y.abs(),
            "{what}: {x} vs {y} (bound {bound:e})"
        );
    };
    let e = before.stored_energy(&model);
    close(chain.stored_energy(&model), e, 2.0 * EPS * e, "energy");
    let sum_abs =
        |forces: &dyn Fn(usize) -> f64| (kept..back).map(|i| forces(i).abs()).sum::<f64>();
    for j in 0..model.n {
        let bound = EPS * sum_abs(&|i| before.column_arm_force(&model, j, i));
        close(
            chain.column_force(&model, j),
            before.column_force(&model, j),
            bound,
            "column force",
        );
        // The history refers to the state, not to how it is kept: the next
        // step sees the same system (every a_i is at most 1).
        close(chain.hc[j], before.hc[j], bound, "column history");
        close(chain.kc[j], before.kc[j], 0.0, "column stiffness");
    }
    for l in 0..model.n - 1 {
        let bound = EPS * sum_abs(&|i| before.link_arm_force(&model, l, i));
        close(chain.hl[l] + 1.0, before.hl[l] + 1.0, bound, "link history");
    }
}

/// With slow arms lumped, a Kraus rescale's softening work is the drop of
/// the stored energy it causes (to 1e-12 of the energy): the lump's energy
/// scales with the springs as the stateful arms' does.
#[test]
fn softening_is_the_stored_energy_a_rescale_releases() {
    let (model, _, mut chain, mut rng) = random_chain(37, 6);
    let e0 = chain.stored_energy(&model);
    let scales = ramp_scales(&mut rng, model.n, 5);
    let soft = chain.rescale(&model, &scales);
    let e1 = chain.stored_energy(&model);
    assert!(soft != 0.0);
    assert!(
        (e0 - e1 - soft).abs() <= 1e-12 * e0,
        "released {:e} J, softening {soft:e} J",
        e0 - e1
    );
}

/// A ramp step given the window's start and target scales and its part
/// is bitwise the ramp step given the scales made from them first (the
/// friction module's old way, `from + (to - from) part` per ERE), in the
/// AVX build and the portable one.
#[test]
fn a_ramp_made_where_it_is_loaded_is_the_ramp_of_its_scales() {
    use crate::chain::passes::PORTABLE;
    let (model, _table, chain, mut rng) = random_chain(17, 0);
    let n = model.n;
    let targets = ramp_scales(&mut rng, n, 3);
    let starts = chain.scale.clone();
    let part = 0.61;
    let made: Vec<f64> = starts
        .iter()
        .zip(&targets)
        .map(|(a, b)| a + (b - a) * part)
        .collect();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for portable in [false, true] {
        PORTABLE.with(|p| p.set(portable));
        let (mut a, mut b) = (chain.clone(), chain.clone());
        let soft_a = a.ramp_rescale(
            &model,
            RampScales {
                from: &starts,
                to: &targets,
                part,
            },
        );
        let soft_b = b.ramp_rescale(&model, RampScales::fixed(&made));
        PORTABLE.with(|p| p.set(false));
        assert_eq!(
            soft_a.to_bits(),
            soft_b.to_bits(),
            "portable {portable}: softening"
        );
        for (x, y, what) in [
            (&a.scale, &b.scale, "scales"),
            (&a.link_s, &b.link_s, "link scales"),
            (&a.kc, &b.kc, "column stiffness"),
            (&a.hl, &b.hl, "link history"),
            (&a.ramp.r_col, &b.ramp.r_col, "column ratios"),
            (&a.ramp.k_link, &b.ramp.k_link, "link factors"),
        ] {
            assert_eq!(bits(x), bits(y), "portable {portable}: {what}");
        }
        assert_eq!(
            a.rim_force.to_bits(),
            b.rim_force.to_bits(),
            "portable {portable}: rim force"
        );
        assert_ne!(bits(&a.scale), bits(&starts), "the scales moved");
    }
}
