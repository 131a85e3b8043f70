use super::*;
use crate::chain::road::Road;
use crate::chain::tridiag::{backward, forward, Back, Rows, Sweep, Windows};
use crate::chain::ChainSettings;
use crate::material::Material;
use crate::texture::synth::SelfAffine;
use crate::texture::{PreparedProfile, Profile};

/// A chain of 6,000 EREs on a synthetic self-affine road, loaded from rest
/// (as the penetration module does), with the road, its heights now and
/// the full load, N: many sum blocks and many contact changes per step.
fn sliding_chain() -> (ChainModel, ArmTable, Chain, Road, Vec<f64>, f64) {
    let material = Material::builtin();
    let s = ChainSettings {
        elements: 6000,
        spacing_m: 5e-6,
        ..ChainSettings::default()
    };
    let model = ChainModel::new(&material, &s);
    let n = model.n;
    let dx = 2.5e-6;
    let count = (0.05 / dx) as usize;
    let h = SelfAffine {
        n: count,
        dx_m: dx,
        hurst: 0.8,
        rolloff_wavelength_m: 5e-3,
        rms_m: 0.5e-3,
        seed: 5,
    }
    .generate();
    let profile = Profile::from_pairs((0..count).map(|i| i as f64 * dx).collect(), h).unwrap();
    let prepared = PreparedProfile::new(&profile, 0.1).unwrap();
    let road = Road::new(&prepared, 0.0, 0.04, 2.5e-6, s.spacing_m, false).unwrap();
    let mut w = vec![0.0; n];
    road.fill(0, &mut w);
    let w_max = w.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut chain = Chain::new(&model, w_max, 293.15);
    chain.set_road(&model, &w);
    let mut table = ArmTable::new(&model, 293.15, 1e-6, usize::MAX);
    chain.relayout(&model, &table);
    table.ensure(0, &model);
    chain.refresh_history(&model, &table);
    let f_n = 0.2e6 * s.contact_length_m();
    (model, table, chain, road, w, f_n)
}

/// The step `k` of the sliding runs below: loading to the full load over
/// 40 steps, then sliding.
fn slide_step(k: usize, road: &Road, w: &mut [f64], f_n: f64) -> RimDrive {
    if k > 40 {
        road.fill(k - 40, w);
    }
    RimDrive::Load(f_n * (k.min(40) as f64 / 40.0))
}

/// The sliding runs' step: 1 us, quasi-static, one thread.
fn params<'a>(model: &'a ChainModel, table: &'a ArmTable, ga: &GenAlpha) -> StepParams<'a> {
    StepParams {
        model,
        table,
        dt_s: 1e-6,
        integrator: *ga,
        max_iterations: 100,
        helper: None,
    }
}

/// The local re-solves (forward sweep ending where its outputs repeat,
/// back substitution ending where they repeat, rim sums per block) give
/// bitwise the solution of a sweep from scratch, on a chain long enough
/// for many sum blocks and many contact changes per step.
#[test]
fn local_resolves_equal_a_solve_from_scratch() {
    let (model, table, mut chain, road, mut w, f_n) = sliding_chain();
    let n = model.n;
    let ga = GenAlpha::new(0.8);
    let mut resolves = 0;
    for k in 1..=80 {
        let drive = slide_step(k, &road, &mut w, f_n);
        let out = chain.step(&params(&model, &table, &ga), &w, drive).unwrap();
        resolves += out.iterations - 1;
        // The step's last system (its diagonal, right side and final
        // contact set are still in the workspace), solved from scratch.
        let mut fresh = chain.clone();
        fresh.ws.dprev.fill(f64::NAN);
        let mut windows = Windows::default();
        forward(
            None,
            model.c_asp,
            &fresh.w,
            &fresh.active,
            Rows {
                diag: &fresh.ws.diag,
                rhs: &fresh.ws.rhs,
                kc: &chain.kc,
                kl: &chain.kl,
                stiffness_stands: false,
            },
            Sweep {
                cp: &mut fresh.ws.cp,
                inv: &mut fresh.ws.inv,
                dprev: &mut fresh.ws.dprev,
                pf: &mut fresh.ws.pf,
                qf: &mut fresh.ws.qf,
            },
            &mut windows,
        );
        assert_eq!(
            (&windows.p[..], &windows.q[..]),
            (&[(0, n)][..], &[(0, n)][..])
        );
        fresh.ws.dirty_p.fill(true);
        fresh.ws.dirty_q.fill(true);
        let sums = backward(
            &windows,
            &chain.kc,
            &fresh.ws.cp,
            &fresh.ws.pf,
            &fresh.ws.qf,
            Back {
                p: &mut fresh.ws.p,
                q: &mut fresh.ws.q,
                kp: &mut fresh.ws.kp_block,
                kq: &mut fresh.ws.kq_block,
                dirty_p: &mut fresh.ws.dirty_p,
                dirty_q: &mut fresh.ws.dirty_q,
            },
        );
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fresh.ws.p), bits(&chain.ws.p), "p at step {k}");
        assert_eq!(bits(&fresh.ws.q), bits(&chain.ws.q), "q at step {k}");
        assert_eq!(
            bits(&fresh.ws.kp_block),
            bits(&chain.ws.kp_block),
            "sums at step {k}"
        );
        assert_eq!(
            bits(&fresh.ws.kq_block),
            bits(&chain.ws.kq_block),
            "q's sums at step {k}"
        );
        let (kp, kq) = (
            chain.ws.kp_block.iter().sum::<f64>(),
            chain.ws.kq_block.iter().sum::<f64>(),
        );
        assert_eq!(
            (sums.0.to_bits(), sums.1.to_bits()),
            (kp.to_bits(), kq.to_bits())
        );
        for j in 0..n {
            assert_eq!(
                chain.y[j].to_bits(),
                (chain.ws.p[j] + chain.rim * chain.ws.q[j]).to_bits()
            );
        }
    }
    // The test is only worth something if steps did re-solve.
    assert!(resolves > 40, "only {resolves} re-solves in 80 steps");
}

/// The contact set a step converges to, and so every number of the step,
/// does not depend on the set its iteration starts from: the same steps
/// started from either prediction (extrapolated heights; and where the
/// stiffnesses moved, for nodes in contact the mean of those and of their
/// extrapolated overlap) and from the nodes the road reaches at their old
/// heights (the first step's start, forced at every step) give bitwise the
/// same heights, rim, contacts, forces and energies over a run that loads,
/// then slides. The mean needs fewer solves than the old heights (on this
/// road the heights' extrapolation alone needs a few more).
#[test]
fn the_converged_contact_set_does_not_depend_on_the_start() {
    for moved in [false, true] {
        the_converged_set_from_either_start(moved);
    }
}

/// [`the_converged_contact_set_does_not_depend_on_the_start`] with the
/// stiffnesses marked moved before every predicted step (`moved`: the
/// guess of heated and ramped runs; the chain's own stiffnesses stand, so
/// the mark only has every pivot made anew) or not.
fn the_converged_set_from_either_start(moved: bool) {
    let (model, table, chain, road, mut w, f_n) = sliding_chain();
    let ga = GenAlpha::new(0.8);
    let (mut predicted, mut old_heights) = (chain.clone(), chain);
    let (mut solves_p, mut solves_o) = (0, 0);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for k in 1..=80 {
        let drive = slide_step(k, &road, &mut w, f_n);
        predicted.stiffness_changed |= moved;
        let p = predicted
            .step(&params(&model, &table, &ga), &w, drive)
            .unwrap();
        old_heights.ws.has_previous = false;
        old_heights.active.fill(false);
        let o = old_heights
            .step(&params(&model, &table, &ga), &w, drive)
            .unwrap();
        (solves_p, solves_o) = (solves_p + p.iterations, solves_o + o.iterations);
        assert_eq!(
            bits(&predicted.y),
            bits(&old_heights.y),
            "heights at step {k}"
        );
        assert_eq!(predicted.active, old_heights.active, "contacts at step {k}");
        assert_eq!(
            bits(&predicted.fc),
            bits(&old_heights.fc),
            "forces at step {k}"
        );
        assert_eq!(
            predicted.rim.to_bits(),
            old_heights.rim.to_bits(),
            "rim at step {k}"
        );
        for (a, b, what) in [
            (p.dissipation, o.dissipation, "dissipation"),
            (p.road_work, o.road_work, "road work"),
            (p.load_work, o.load_work, "load work"),
        ] {
            assert_eq!(a.to_bits(), b.to_bits(), "{what} at step {k}");
        }
    }
    assert!(
        !moved || solves_p < solves_o,
        "the mean took {solves_p} solves, the old heights {solves_o}"
    );
}
