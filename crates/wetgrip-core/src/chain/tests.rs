//! The chain's physics tests (MODEL.md 8), against analytic results, the
//! general method and the reference table.

use super::full::FullSystem;
use super::integrator::GenAlpha;
use super::model::ChainModel;
use super::run::{run_velocity, Control};
use super::state::Chain;
use super::step::{RimDrive, StepParams};
use super::table::ArmTable;
use super::*;
use crate::material::{Material, MaterialDoc};
use crate::texture::synth::SelfAffine;
use crate::texture::{example, PreparedProfile, Profile};

const T20: f64 = 293.15;

fn prepared(x_m: Vec<f64>, h_m: Vec<f64>) -> PreparedProfile {
    let p = Profile::from_pairs(x_m, h_m).unwrap();
    PreparedProfile::new(&p, 0.1).unwrap()
}

fn flat(length_m: f64) -> PreparedProfile {
    // Two samples suffice: a flat road.
    PreparedProfile {
        x_m: vec![0.0, length_m],
        h_m: vec![0.0, 0.0],
        dropouts: 0,
    }
}

/// A self-affine profile (the tests' road; also the road module's).
pub(super) fn synthetic(length_m: f64, dx_m: f64, seed: u64) -> PreparedProfile {
    let n = (length_m / dx_m) as usize + 1;
    let s = SelfAffine {
        n,
        dx_m,
        hurst: 0.8,
        rolloff_wavelength_m: 5e-3,
        rms_m: 0.5e-3,
        seed,
    };
    let h = s.generate();
    prepared((0..n).map(|i| i as f64 * dx_m).collect(), h)
}

fn captif_station_0() -> PreparedProfile {
    let p = example::profile()
        .crop(Some(example::CROP_M.0), Some(example::CROP_M.1))
        .unwrap();
    PreparedProfile::new(&p, 0.1).unwrap()
}

fn material_with_terms(e0: f64, terms: &[(f64, f64)]) -> Material {
    let mut doc: MaterialDoc = Material::builtin().doc().clone();
    doc.prony.e0_pa = e0;
    doc.prony.terms = terms
        .iter()
        .map(|&(e_pa, tau_s)| crate::material::PronyTerm { e_pa, tau_s })
        .collect();
    doc.kraus = None;
    Material::from_doc(doc).unwrap()
}

fn quiet() -> ChainSettings {
    ChainSettings {
        thermal: false,
        strain: false,
        ..ChainSettings::default()
    }
}

fn run(p: &PreparedProfile, m: &Material, s: &ChainSettings, v: f64) -> VelocityResult {
    let c = Conditions {
        velocity_m_s: v,
        temperature_k: T20,
        pressure_pa: 0.2e6,
    };
    run_velocity(p, m, s, &c, &Control::default(), &mut |_, _, _| {}).unwrap()
}

/// MODEL.md 8's first test through the production step: one ERE, no links,
/// strain and thermal off, its compression prescribed as u = u0 + A sin(w t)
/// by a road it is pressed on through a contact spring ten orders stiffer
/// than the rubber (the rim held), 400 steps per cycle. Its arms, the pure
/// dampers among them lumped as the step lumps them and updated by the
/// AVX kernel where the CPU has it, dissipate pi E''(w) (A/L0)^2 dx b L0 in
/// cycle 10 (0.1 %). The static part u0 (which keeps the node on the road)
/// is relaxed first by one step of 1e12 s.
#[test]
fn single_ere_harmonic_dissipation_matches_loss_modulus() {
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 1,
        coupling_length_m: 0.0,
        road_modulus_pa: 1e17,
        ..quiet()
    };
    let model = ChainModel::new(&m, &s);
    assert!(!model.has_links());
    let (a_m, f_hz) = (1e-5, 10.0);
    let u0 = 6.0 * a_m;
    let omega = 2.0 * std::f64::consts::PI * f_hz;
    let steps = 400;
    let dt = 1.0 / (f_hz * steps as f64);
    let mut chain = Chain::new(&model, 0.0, T20);
    let rim = RimDrive::Position(chain.rim);
    let ga = GenAlpha::new(0.8);
    let step = |chain: &mut Chain, table: &ArmTable, dt_s: f64, w: f64| {
        chain
            .step(
                &StepParams {
                    model: &model,
                    table,
                    dt_s,
                    integrator: ga,
                    max_iterations: 10,
                    helper: None,
                },
                &[w],
                rim,
            )
            .unwrap()
    };
    // Press to u0 and let every arm relax there.
    let relax = ArmTable::new(&model, T20, 1e12, usize::MAX);
    chain.relayout(&model, &relax);
    let mut relax = relax;
    relax.ensure(0, &model);
    chain.refresh_history(&model, &relax);
    step(&mut chain, &relax, 1e12, u0);
    let mut table = ArmTable::new(&model, T20, dt, chain.fast());
    chain.relayout(&model, &table);
    table.ensure(0, &model);
    chain.refresh_history(&model, &table);
    let lumped = chain.fast();
    let mut cycle_d = 0.0;
    for k in 1..=10 * steps {
        let w = u0 + a_m * (omega * k as f64 * dt).sin();
        let out = step(&mut chain, &table, dt, w);
        assert!(chain.active()[0], "the node stays on the road");
        if k > 9 * steps {
            cycle_d += out.dissipation;
        }
    }
    let e2 = m.loss_modulus(omega, T20);
    let expect = std::f64::consts::PI
        * e2
        * (a_m / s.tread_height_m).powi(2)
        * s.spacing_m
        * s.tread_height_m;
    let rel = cycle_d / expect - 1.0;
    eprintln!(
        "through Chain::step ({lumped} arms lumped, SIMD {}): cycle-10 dissipation {cycle_d:.6e} J vs pi E'' eps^2 V {expect:.6e} J ({:+.4} %)",
        super::arm::simd_available(),
        100.0 * rel
    );
    assert!(lumped > 0, "the test exercises the lumped arms");
    assert!(rel.abs() < 1e-3, "{cycle_d} vs {expect}");
}

#[test]
fn flat_road_slow_loading_settles_on_the_rubbery_modulus() {
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 50,
        spacing_m: 10e-6,
        slide_m: 20e-6,
        windows: 1,
        loading_time_s: Some(1e12),
        ..quiet()
    };
    let r = run(&flat(1e-3), &m, &s, 1.0);
    let expect = 0.2e6 * s.tread_height_m / m.equilibrium_modulus();
    let got = r.penetration.mean_compression_m;
    eprintln!("slow flat settlement {got:.6e} m vs sigma0 L0 / E0 = {expect:.6e} m");
    assert_eq!(r.penetration.contact_ratio, 1.0);
    assert!((got / expect - 1.0).abs() < 5e-3, "{got} vs {expect}");
}

#[test]
fn flat_road_fast_loading_settles_on_the_glassy_modulus() {
    let m = material_with_terms(3e6, &[(5e6, 1.0), (10e6, 10.0), (20e6, 1e3)]);
    let s = ChainSettings {
        elements: 50,
        spacing_m: 10e-6,
        slide_m: 20e-6,
        windows: 1,
        loading_time_s: Some(1e-3),
        ..quiet()
    };
    let r = run(&flat(1e-3), &m, &s, 1.0);
    let expect = 0.2e6 * s.tread_height_m / m.glassy_modulus();
    let got = r.penetration.mean_compression_m;
    eprintln!("fast flat settlement {got:.6e} m vs sigma0 L0 / (E0 + sum E_i) = {expect:.6e} m");
    assert!((got / expect - 1.0).abs() < 5e-3, "{got} vs {expect}");
}

/// Compares two vectors to a relative tolerance of their largest magnitude.
fn assert_close(name: &str, a: &[f64], b: &[f64], rel: f64) {
    assert_close_each(name, a, b, rel, 0.0);
}

/// [`assert_close`] for arm forces the chain updates and keeps in single
/// precision ([`super::arm::ArmCoef`]): each may differ from the f64 update
/// by the update's rounding ([`super::arm::ARM_UPDATE_ROUNDING`] of itself
/// and of the force `before` it), besides `rel` of the largest magnitude.
fn assert_close_kept(name: &str, kept: &[f64], exact: &[f64], before: &[f64], rel: f64) {
    assert_eq!(before.len(), exact.len(), "{name}: lengths");
    let [k_new, k_old] = super::arm::ARM_UPDATE_ROUNDING;
    let scale = kept
        .iter()
        .chain(exact)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-300);
    for (i, ((x, y), b)) in kept.iter().zip(exact).zip(before).enumerate() {
        assert!(
            (x - y).abs() <= k_new * y.abs() + k_old * b.abs() + rel * scale,
            "{name}[{i}]: {x} vs {y}, {b} before (scale {scale})"
        );
    }
}

/// `|a_i - b_i| <= each |b_i| + rel max(|a|, |b|)` for every i.
fn assert_close_each(name: &str, a: &[f64], b: &[f64], rel: f64, each: f64) {
    assert_eq!(a.len(), b.len(), "{name}: lengths");
    let scale = a
        .iter()
        .chain(b)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-300);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= each * y.abs() + rel * scale,
            "{name}[{i}]: {x} vs {y} (scale {scale})"
        );
    }
}

fn structured_matches_full(inertia: bool) {
    let m = material_with_terms(
        3e6,
        &[
            (40e6, 1e-6),
            (20e6, 1e-4),
            (8e6, 1e-2),
            (4e6, 1.0),
            (2e6, 100.0),
            // Pure dampers at these steps: the structured step lumps them
            // (arm::FAST_A), the full system keeps them as unknowns.
            (60e6, 1e-9),
            (30e6, 1e-10),
        ],
    );
    let mut m_doc = m.doc().clone();
    m_doc.kraus = Material::builtin().doc().kraus.clone();
    let m = Material::from_doc(m_doc).unwrap();
    let s = ChainSettings {
        elements: 40,
        spacing_m: 20e-6,
        inertia,
        mass_scale: 1e-3,
        ..ChainSettings::default()
    };
    let model = ChainModel::new(&m, &s);
    let p = synthetic(4e-3, 5e-6, 3);
    let road = road::Road::new(&p, 0.0, 2e-3, 5e-6, s.spacing_m, false).unwrap();
    let n = model.n;
    let mut w = vec![0.0; n];
    road.fill(0, &mut w);
    let w_max = w.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut chain = Chain::new(&model, w_max, T20);
    chain.set_road(&model, &w);
    let ga = GenAlpha::new(0.8);
    let dt = if inertia { 1e-6 } else { 1e-5 };
    let mut table = ArmTable::new(&model, T20, dt, usize::MAX);
    chain.relayout(&model, &table);
    assert_eq!(chain.fast, 2, "the two fastest arms are lumped");
    table.ensure(0, &model);
    // Spread temperatures and strain scales so that every coefficient path is used.
    for j in 0..n {
        chain.temp[j] = T20 + 0.37 * j as f64;
        chain.bin_col[j] = table.bin_of(chain.temp[j]);
        table.ensure(chain.bin_col[j], &model);
    }
    for j in 0..n - 1 {
        chain.bin_link[j] = table.bin_of(0.5 * (chain.temp[j] + chain.temp[j + 1]));
        table.ensure(chain.bin_link[j], &model);
    }
    let scales: Vec<f64> = (0..n).map(|j| 1.0 - 0.4 * (j as f64 / n as f64)).collect();
    chain.rescale(&model, &scales);
    chain.refresh_history(&model, &table);
    let mut full = FullSystem::new(n, model.arms()).unwrap();
    let f_n = 0.2e6 * n as f64 * s.spacing_m;
    let helper = crate::chain::helper::Helper::new().unwrap();
    let mut compared = 0;
    let mut contacts = 0;
    for k in 1..=60 {
        // The history terms the last step's passes left, in single
        // precision, against a refresh from the stored forces in f64 (as
        // the general method makes them): within gamma_(n+1) of the sum of
        // their arms' |f| (a <= 1) and the f64 terms' last bits. Then the
        // steps are compared from the refreshed state.
        let (hc, hl) = (chain.hc.clone(), chain.hl.clone());
        chain.refresh_history(&model, &table);
        let stride = chain.stride;
        let gamma = super::arm::single_sum_bound(stride + 1);
        let arms_abs = |f: &[super::arm::ArmForce], j: usize| {
            (0..stride)
                .map(|i| f64::from(f[super::arm::slot(stride, j, i)]).abs())
                .sum::<f64>()
        };
        for (carried, fresh, f, what) in [
            (&hc, &chain.hc, &chain.f_col, "hc"),
            (&hl, &chain.hl, &chain.f_link, "hl"),
        ] {
            let h_scale = fresh.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (j, (a, b)) in carried.iter().zip(fresh.iter()).enumerate() {
                let bound = gamma * arms_abs(f, j) + 1e-12 * h_scale;
                assert!(
                    (a - b).abs() <= bound,
                    "{what}[{j}] at step {k}: carried {a} vs refreshed {b}, bound {bound}"
                );
            }
        }
        let before = chain.clone();
        let drive = if k <= 40 {
            RimDrive::Load(f_n * k as f64 / 40.0)
        } else {
            RimDrive::Load(f_n)
        };
        if k > 40 {
            road.fill(k - 40, &mut w);
        }
        chain
            .step(
                &StepParams {
                    model: &model,
                    table: &table,
                    dt_s: dt,
                    integrator: ga,
                    max_iterations: 100,
                    helper: (k % 2 == 0).then_some(&helper),
                },
                &w,
                drive,
            )
            .unwrap();
        // The general method finds its own contact set.
        let (sol, active, _) = full
            .step_with_contact(&model, &table, &before, &w, drive, dt, &ga, 100)
            .unwrap();
        assert_eq!(active, chain.active, "the contact sets at step {k}");
        contacts += active.iter().filter(|&&a| a).count();
        assert_close("y", &chain.y, &sol.y, 1e-9);
        let (col, link) = (
            before.column_arm_forces(&model),
            before.link_arm_forces(&model),
        );
        let kept = chain.column_arm_forces(&model);
        assert_close_kept("f_col", &kept, &sol.f_col, &col, 1e-9);
        let kept = chain.link_arm_forces(&model);
        assert_close_kept("f_link", &kept, &sol.f_link, &link, 1e-9);
        assert!(
            (chain.rim - sol.rim).abs() <= 1e-9 * chain.rim.abs(),
            "rim {} vs {}",
            chain.rim,
            sol.rim
        );
        if inertia {
            assert_close("vel", &chain.vel, &sol.vel, 1e-9);
        }
        compared += 1;
    }
    assert_eq!(compared, 60);
    assert!(contacts > 60, "the steps have contact to find ({contacts})");
}

#[test]
fn structured_step_equals_full_sparse_system() {
    structured_matches_full(false);
}

#[test]
fn structured_step_equals_full_sparse_system_with_inertia() {
    structured_matches_full(true);
}

thread_local! {
    /// The most slow arms a chain lumped at a step [`every_arm_dissipates`] saw.
    static SLOW_SEEN: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Column (or link) `j`'s arm `i` force as the step starts from it, N: a
/// pending ramp's ratio applied to a stateful arm's stored force as the
/// step's pass applies it, in f64 (the lumped arms' are scaled already).
fn start_force(chain: &Chain, model: &ChainModel, j: usize, i: usize, link: bool) -> f64 {
    let stateful = (chain.fast..chain.na - chain.slow).contains(&i);
    let (f, r) = if link {
        (chain.link_arm_force(model, j, i), chain.ramp.r_link[j])
    } else {
        (chain.column_arm_force(model, j, i), chain.ramp.r_col[j])
    };
    if chain.ramp.pending && stateful {
        r * f
    } else {
        f
    }
}

/// Checks one step of a run arm by arm: each column and link arm's exact
/// dissipation over the step (MODEL.md 3, from its force before and its
/// stretch's change, at the step's strain scale and temperature bin) is at
/// least 0, and they sum to what the step's fused kernel reported (to 1e-9
/// and the bound of its sums in single precision).
fn every_arm_dissipates(before: &Chain, after: &Chain, model: &ChainModel, table: &ArmTable) {
    let na = model.arms();
    let first_slow = na - before.slow();
    SLOW_SEEN.with(|c| c.set(c.get().max(before.slow())));
    // A slow arm's dissipation is the lump's (arm::SlowSums), of it alone.
    let slow_arm = |c: f64, tau: f64| super::arm::SlowSums::of_arms(&[c], &[tau]);
    // The stateful arms' sums run in single precision: within gamma of
    // their terms' magnitudes `mag` (n fused steps, the rounded
    // coefficients, a ramp's rounded r f: gamma_(n+6)).
    let k = super::arm::single_sum_bound(before.stride + 6);
    let close = |sum: f64, got: f64, mag: f64, what: &str| {
        assert!(
            (sum - got).abs() <= 1e-9 * sum.abs() + k * mag + 1e-30,
            "{what}: arms sum to {sum:e} J, the kernel said {got:e} J"
        );
    };
    let stateful = before.fast..first_slow;
    // An arm's terms f ds db and f^2 dc / c in magnitude.
    let mag = |st: &super::arm::ArmStep, c: f64, f: f64, ds: f64| {
        (f * ds * st.db).abs() + f * f * st.dc / c
    };
    for j in 0..model.n {
        let row = table.row(before.bin_col[j]);
        let du = after.u[j] - before.u[j];
        let (mut sum, mut m) = (0.0, 0.0);
        for i in 0..na {
            let c = model.c_arm[i] * before.scale[j];
            let d = if i >= first_slow {
                slow_arm(model.c_arm[i], model.tau_ref_s[i]).dissipation(
                    before.scale[j],
                    row.slow_half_h,
                    before.u[j],
                    after.u[j],
                    before.g_col[j],
                )
            } else {
                let f = start_force(before, model, j, i, false);
                if stateful.contains(&i) {
                    m += mag(&row.arms[i], c, f, du);
                }
                row.arms[i].dissipation(c, f, du)
            };
            assert!(d >= 0.0, "column {j} arm {i}: D = {d:e} J");
            sum += d;
        }
        close(sum, after.diss_col[j], m, &format!("column {j}"));
    }
    if !model.has_links() {
        return;
    }
    for l in 0..model.n - 1 {
        let row = table.row(before.bin_link[l]);
        let dd = after.stretch(l) - before.stretch(l);
        let s = 0.5 * (before.scale[l] + before.scale[l + 1]);
        let (mut sum, mut m) = (0.0, 0.0);
        for i in 0..na {
            let c = model.ck_arm[i] * s;
            let d = if i >= first_slow {
                slow_arm(model.ck_arm[i], model.tau_ref_s[i]).dissipation(
                    s,
                    row.slow_half_h,
                    before.stretch(l),
                    after.stretch(l),
                    before.g_link[l],
                )
            } else {
                let f = start_force(before, model, l, i, true);
                if stateful.contains(&i) {
                    m += mag(&row.arms[i], c, f, dd);
                }
                row.arms[i].dissipation(c, f, dd)
            };
            assert!(d >= 0.0, "link {l} arm {i}: D = {d:e} J");
            sum += d;
        }
        close(sum, after.diss_link[l], m, &format!("link {l}"));
    }
}

/// D >= 0 for every arm and every step of a real run (MODEL.md 8): CAPTIF
/// station 0 with thermal and strain on, through the production modules,
/// every penetration and friction step inspected arm by arm.
#[test]
fn dissipation_never_negative_in_a_run() {
    let s = ChainSettings {
        elements: 300,
        spacing_m: 10e-6,
        slide_m: 1e-3,
        windows: 6,
        ..ChainSettings::default()
    };
    super::run::STEP_HOOK.with(|h| h.set(Some(every_arm_dissipates)));
    SLOW_SEEN.with(|c| c.set(0));
    let r = run(&captif_station_0(), &Material::builtin(), &s, 3.0);
    super::run::STEP_HOOK.with(|h| h.set(None));
    assert!(SLOW_SEEN.with(|c| c.get()) > 0, "slow arms lumped");
    assert!(r.friction.mu > 0.0);
    assert!(r.friction.temperature_rise_max_k > 0.0, "thermal on");
    assert!(r.friction.storage_factor_mean < 1.0, "strain on");
}

/// The most and the fewest slow arms a chain lumped at a step of a run.
fn record_slow(before: &Chain, _: &Chain, _: &ChainModel, _: &ArmTable) {
    SLOW_SEEN.with(|c| c.set(c.get().max(before.slow())));
    SLOW_LEAST.with(|c| c.set(c.get().min(before.slow())));
}

thread_local! {
    static SLOW_LEAST: std::cell::Cell<usize> = const { std::cell::Cell::new(usize::MAX) };
}

/// The slow-arm lump (arm::SLOW_XI) against the exact arms through the
/// production modules: CAPTIF station 0, thermal and strain on, at 0.1 m/s
/// (cool: the lump holds to the end) and 30 m/s (flash heating shortens
/// the relaxation times, and the chain gives arms back their state on the
/// way). The lump's force is off by at most (xi / tau)^2 / 2 = 4.5e-6 of
/// each slow arm's c_i max|u|, and the slow arms hold less than half of
/// the springs (sum E_i of tau >= 10 s is 2.2 MPa against E0 = 3 MPa): every
/// figure and every window agrees to 1e-5 (their residuals to 1e-5 of the
/// window's turnover).
#[test]
fn the_slow_lump_matches_the_exact_arms() {
    let m = Material::builtin();
    let lumped = ChainSettings {
        elements: 300,
        spacing_m: 10e-6,
        slide_m: 1e-3,
        windows: 6,
        ..ChainSettings::default()
    };
    let exact = ChainSettings {
        lump_slow_arms: false,
        ..lumped.clone()
    };
    let p = captif_station_0();
    for v in [0.1, 30.0] {
        super::run::STEP_HOOK.with(|h| h.set(Some(record_slow)));
        SLOW_SEEN.with(|c| c.set(0));
        SLOW_LEAST.with(|c| c.set(usize::MAX));
        let a = run(&p, &m, &lumped, v);
        let (most, least) = (SLOW_SEEN.with(|c| c.get()), SLOW_LEAST.with(|c| c.get()));
        SLOW_SEEN.with(|c| c.set(0));
        let b = run(&p, &m, &exact, v);
        assert_eq!(
            SLOW_SEEN.with(|c| c.get()),
            0,
            "the exact run lumps no slow arm"
        );
        super::run::STEP_HOOK.with(|h| h.set(None));
        assert!(most >= 6, "{v} m/s: {most} slow arms lumped");
        if v > 1.0 {
            assert!(
                least < most,
                "{v} m/s: heating gave arms back ({most} -> {least})"
            );
        } else {
            assert_eq!(least, most, "{v} m/s: the lump holds");
        }
        let mut worst = 0.0f64;
        let mut close = |x: f64, y: f64, scale: f64, what: &str| {
            let rel = (x - y).abs() / scale;
            worst = worst.max(rel);
            assert!(rel <= 1e-5, "{v} m/s, {what}: {x} lumped vs {y} exact");
        };
        let (pa, pb) = (&a.penetration, &b.penetration);
        close(pa.depth_m, pb.depth_m, pb.depth_m, "depth");
        close(
            pa.mean_separation_m,
            pb.mean_separation_m,
            pb.mean_separation_m,
            "separation",
        );
        close(pa.contact_ratio, pb.contact_ratio, 1.0, "contact ratio");
        let (fa, fb) = (&a.friction, &b.friction);
        for (x, y, what) in [
            (fa.mu, fb.mu, "mu"),
            (fa.mu_work, fb.mu_work, "mu_work"),
            (
                fa.dissipated_energy_j,
                fb.dissipated_energy_j,
                "dissipation",
            ),
            (
                fa.temperature_rise_max_k,
                fb.temperature_rise_max_k,
                "temperature rise",
            ),
            (
                fa.storage_factor_mean,
                fb.storage_factor_mean,
                "storage factor",
            ),
        ] {
            close(x, y, y.abs(), what);
        }
        for (k, (wa, wb)) in fa.windows.iter().zip(&fb.windows).enumerate() {
            close(
                wa.mu_energy,
                wb.mu_energy,
                wb.mu_energy.abs(),
                &format!("window {k} mu"),
            );
            close(
                wa.mu_work,
                wb.mu_work,
                wb.mu_work.abs(),
                &format!("window {k} mu_work"),
            );
            let t = wb.turnover_j;
            close(
                wa.residual_j,
                wb.residual_j,
                t,
                &format!("window {k} residual"),
            );
            close(
                wa.stored_change_j,
                wb.stored_change_j,
                t,
                &format!("window {k} stored"),
            );
        }
        eprintln!(
            "{v} m/s: {most} -> {least} slow arms lumped; mu {:.7} vs {:.7} exact, worst relative difference {worst:.2e}",
            fa.mu, fb.mu
        );
    }
}

#[test]
fn orientation_table_of_model_section_9() {
    // MODEL.md 9: an independent quasi-static implementation of the same
    // model on CAPTIF station 0 (the shipped example). MODEL allows a few per
    // cent for ramp discretisation and interpolation; this implementation
    // lands within 0.1 %, so 1 % guards against regressions.
    let p = captif_station_0();
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 2000,
        spacing_m: 10e-6,
        slide_m: 5e-3,
        offset_m: 0.5,
        ..quiet()
    };
    let table = [
        (0.1, 1.362, 1.680, 0.350, 0.2610, 0.2550),
        (1.0, 1.244, 1.753, 0.324, 0.4589, 0.4474),
        (10.0, 1.041, 1.882, 0.281, 0.6224, 0.6224),
    ];
    for (v, depth, sep, ratio, mu, mu_work) in table {
        let r = run(&p, &m, &s, v);
        let (pe, fr) = (&r.penetration, &r.friction);
        eprintln!(
            "v {v}: depth {:.4} ({depth}) sep {:.4} ({sep}) ratio {:.4} ({ratio}) mu {:.4} ({mu}) mu_work {:.4} ({mu_work}); residual max {:.2e}",
            pe.depth_m * 1e3, pe.mean_separation_m * 1e3, pe.contact_ratio, fr.mu, fr.mu_work, fr.energy_residual_max_rel
        );
        assert!(
            (pe.depth_m * 1e3 / depth - 1.0).abs() < 0.01,
            "depth at {v}"
        );
        assert!(
            (pe.mean_separation_m * 1e3 / sep - 1.0).abs() < 0.01,
            "separation at {v}"
        );
        assert!(
            (pe.contact_ratio / ratio - 1.0).abs() < 0.01,
            "contact ratio at {v}"
        );
        assert!((fr.mu / mu - 1.0).abs() < 0.01, "mu at {v}");
        assert!((fr.mu_work / mu_work - 1.0).abs() < 0.01, "mu_work at {v}");
    }
}

/// The energy-balance chip of MODEL.md 8: CAPTIF station 0 as built in
/// (cropped), one patch at offset 0, N = 3,000, dx = 3.3 um, S = 3 mm,
/// every default physics (thermal and strain on), at speed `v` (m/s).
fn balance_chip(v: f64, substeps: usize, windows: usize) -> VelocityResult {
    let s = ChainSettings {
        elements: 3000,
        slide_m: 3e-3,
        offset_m: 0.0,
        substeps,
        windows,
        ..ChainSettings::default()
    };
    run(&captif_station_0(), &Material::builtin(), &s, v)
}

/// The window whose |R| / T is largest: (index, |R| / T).
fn worst_window(r: &VelocityResult) -> (usize, f64) {
    r.friction
        .windows
        .iter()
        .map(|w| w.residual_rel.abs())
        .enumerate()
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
}

/// MODEL.md 8's energy balance at 0.1, 1 and 10 m/s: every window closes to
/// 4 % of its turnover with 2 substeps and 1 % with 4; window by window, each
/// above 0.2 % with 2 substeps has at most 1/3.2 of its residual (J/m) with
/// 8; the penetration closes to 1 % of its turnover; 24 -> 48 windows moves
/// the equilibrium mu by less than 1 %.
#[test]
fn energy_balance_closes_against_the_turnover_and_converges_per_window() {
    let speeds = [0.1, 1.0, 10.0];
    let runs: Vec<[VelocityResult; 4]> = std::thread::scope(|sc| {
        let handles: Vec<_> = speeds
            .iter()
            .map(|&v| {
                sc.spawn(move || {
                    [
                        balance_chip(v, 2, 24),
                        balance_chip(v, 4, 24),
                        balance_chip(v, 8, 24),
                        balance_chip(v, 2, 48),
                    ]
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut failures = Vec::new();
    for (v, [r2, r4, r8, r48]) in speeds.iter().zip(&runs) {
        for (k, r) in [(2, r2), (4, r4), (8, r8)] {
            let (w, rel) = worst_window(r);
            let w2 = &r.friction.windows[1];
            let p = &r.penetration.balance;
            eprintln!(
                "{v} m/s, {k} substeps: worst window {} at {:.3} % of T ({:.3e} J/m); window 2 {:.3} % ({:.3e} J/m, softening {:.3e}); penetration {:.3} % of T; mu {:.5}",
                w + 1,
                100.0 * rel,
                r.friction.windows[w].residual_j,
                100.0 * w2.residual_rel,
                w2.residual_j,
                w2.softening_j,
                100.0 * p.residual_rel,
                r.friction.mu
            );
        }
        let (w, e2) = worst_window(r2);
        if e2 > 0.04 {
            failures.push(format!(
                "{v} m/s, 2 substeps: window {} at {:.3} % of T",
                w + 1,
                100.0 * e2
            ));
        }
        let (w, e4) = worst_window(r4);
        if e4 > 0.01 {
            failures.push(format!(
                "{v} m/s, 4 substeps: window {} at {:.3} % of T",
                w + 1,
                100.0 * e4
            ));
        }
        for (i, (a, c)) in r2
            .friction
            .windows
            .iter()
            .zip(&r8.friction.windows)
            .enumerate()
        {
            if a.residual_rel.abs() > 0.002 && c.residual_j.abs() > a.residual_j.abs() / 3.2 {
                failures.push(format!(
                    "{v} m/s, window {}: residual {:.3e} J/m with 2 substeps, {:.3e} with 8 (ratio {:.2}, needs 3.2)",
                    i + 1,
                    a.residual_j,
                    c.residual_j,
                    a.residual_j.abs() / c.residual_j.abs()
                ));
            }
        }
        for (k, r) in [(2, r2), (4, r4), (8, r8)] {
            let p = r.penetration.balance.residual_rel.abs();
            if p > 0.01 {
                failures.push(format!(
                    "{v} m/s, {k} substeps: penetration at {:.3} % of T",
                    100.0 * p
                ));
            }
        }
        let dmu = r48.friction.mu / r2.friction.mu - 1.0;
        eprintln!(
            "{v} m/s: 24 -> 48 windows moves mu by {:+.3} %",
            100.0 * dmu
        );
        if dmu.abs() >= 0.01 {
            failures.push(format!(
                "{v} m/s: 24 -> 48 windows moves mu by {:+.3} %",
                100.0 * dmu
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// At dx = 3.3 um, doubling the substeps (2 -> 4) changes the equilibrium mu
/// by < 2 % (MODEL.md 8).
#[test]
fn doubling_the_substeps_moves_mu_by_less_than_two_percent() {
    let (r2, r4) = std::thread::scope(|sc| {
        let a = sc.spawn(|| balance_chip(1.0, 2, 24));
        let b = balance_chip(1.0, 4, 24);
        (a.join().unwrap(), b)
    });
    let dmu = r4.friction.mu / r2.friction.mu - 1.0;
    eprintln!(
        "mu {:.5} -> {:.5} ({:+.3} %)",
        r2.friction.mu,
        r4.friction.mu,
        100.0 * dmu
    );
    assert!(dmu.abs() < 0.02, "mu changed by {dmu}");
}

#[test]
fn penetration_depth_falls_with_speed() {
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 2000,
        spacing_m: 10e-6,
        slide_m: 20e-6,
        windows: 1,
        ..ChainSettings::default()
    };
    for (name, p, offset) in [
        ("CAPTIF station 0", captif_station_0(), 0.5),
        ("synthetic", synthetic(40e-3, 5e-6, 21), 0.0),
    ] {
        let s = ChainSettings {
            offset_m: offset,
            ..s.clone()
        };
        let depths: Vec<f64> = [0.1, 0.3, 1.0, 3.0, 10.0, 30.0]
            .iter()
            .map(|&v| run(&p, &m, &s, v).penetration.depth_m)
            .collect();
        eprintln!(
            "{name}: depth (mm) at 0.1..30 m/s: {:?}",
            depths
                .iter()
                .map(|d| (d * 1e4).round() / 10.0)
                .collect::<Vec<_>>()
        );
        assert!(depths.windows(2).all(|w| w[1] < w[0]), "{name}: {depths:?}");
    }
}

#[test]
fn friction_energy_and_work_agree_on_a_periodic_texture() {
    // MODEL.md 8: h = 0.2 mm sin(2 pi x / 1 mm), N dx = 20 mm, S = 10 mm,
    // 24 windows, 10 m/s, the default material without its terms of
    // tau > 1e-3 s: over windows 13-24 (whole periods) mu and mu_work agree to 2 %.
    let doc = Material::builtin().doc().clone();
    let terms: Vec<(f64, f64)> = doc
        .prony
        .terms
        .iter()
        .filter(|t| t.tau_s <= 1e-3)
        .map(|t| (t.e_pa, t.tau_s))
        .collect();
    let mut doc2 = doc.clone();
    doc2.prony.terms = terms
        .iter()
        .map(|&(e_pa, tau_s)| crate::material::PronyTerm { e_pa, tau_s })
        .collect();
    let m = Material::from_doc(doc2).unwrap();
    let dx = 1e-6;
    let n = 40_000;
    let x: Vec<f64> = (0..n).map(|i| i as f64 * dx).collect();
    let h: Vec<f64> = x
        .iter()
        .map(|x| 0.2e-3 * (2.0 * std::f64::consts::PI * x / 1e-3).sin())
        .collect();
    let p = PreparedProfile {
        x_m: x,
        h_m: h,
        dropouts: 0,
    };
    let s = ChainSettings {
        elements: 2000,
        spacing_m: 10e-6,
        ..ChainSettings::default()
    };
    let r = run(&p, &m, &s, 10.0);
    let w = &r.friction.windows[12..];
    let mu: f64 = w.iter().map(|w| w.mu_energy).sum::<f64>() / w.len() as f64;
    let mu_work: f64 = w.iter().map(|w| w.mu_work).sum::<f64>() / w.len() as f64;
    eprintln!(
        "sine: mu {mu:.5}, mu_work {mu_work:.5} ({:+.3} %)",
        100.0 * (mu_work / mu - 1.0)
    );
    assert!((mu_work / mu - 1.0).abs() < 0.02, "{mu} vs {mu_work}");
}

#[test]
fn inertia_approaches_the_quasi_static_limit() {
    // As the node mass shrinks, the generalized-alpha dynamics approach the
    // quasi-static results: the penetration depth on a rough texture, and
    // depth and mu where the rubber keeps contact (a 0.02 mm sine under
    // 0.2 MPa). Where nodes snap off asperities the limits do not commute:
    // the released glassy-spring energy rings down and is dissipated (about
    // 2x the quasi-static mu on the rough synthetic texture at 20 um); that
    // is reported, not asserted away.
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 200,
        spacing_m: 20e-6,
        slide_m: 0.5e-3,
        windows: 4,
        ..quiet()
    };
    let rough = synthetic(20e-3, 5e-6, 5);
    let x: Vec<f64> = (0..40_000).map(|i| i as f64 * 1e-6).collect();
    let h: Vec<f64> = x
        .iter()
        .map(|x| 0.02e-3 * (2.0 * std::f64::consts::PI * x / 1e-3).sin())
        .collect();
    let sine = PreparedProfile {
        x_m: x,
        h_m: h,
        dropouts: 0,
    };
    let qs_rough = run(&rough, &m, &s, 10.0);
    let qs_sine = run(&sine, &m, &s, 10.0);
    assert_eq!(qs_sine.penetration.contact_ratio, 1.0);
    let mut last = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for scale in [1.0, 0.1, 0.01] {
        let dynamic = ChainSettings {
            inertia: true,
            mass_scale: scale,
            ..s.clone()
        };
        let r = run(&rough, &m, &dynamic, 10.0);
        let q = run(&sine, &m, &dynamic, 10.0);
        let d_rough = (r.penetration.depth_m / qs_rough.penetration.depth_m - 1.0).abs();
        let d_sine = (q.penetration.depth_m / qs_sine.penetration.depth_m - 1.0).abs();
        let mu_sine = (q.friction.mu / qs_sine.friction.mu - 1.0).abs();
        eprintln!(
            "mass x {scale}: rough depth {:.3} % off; sine depth {:.4} % off, mu {:.5} vs {:.5} ({:.3} % off); rough mu {:.4} vs quasi-static {:.4}; residual {:.2e}",
            100.0 * d_rough, 100.0 * d_sine, q.friction.mu, qs_sine.friction.mu, 100.0 * mu_sine,
            r.friction.mu, qs_rough.friction.mu, q.friction.energy_residual_max_rel
        );
        assert!(
            d_rough < last.0 && d_sine < last.1 && mu_sine < last.2,
            "no approach at mass x {scale}"
        );
        last = (d_rough, d_sine, mu_sine);
    }
    assert!(last.0 < 1e-3 && last.1 < 1e-3 && last.2 < 5e-3, "{last:?}");
}

#[test]
fn chain_without_links_runs() {
    // l_c = 0: independent columns (a Winkler foundation).
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 200,
        spacing_m: 20e-6,
        slide_m: 0.5e-3,
        windows: 4,
        coupling_length_m: 0.0,
        ..quiet()
    };
    let r = run(&synthetic(20e-3, 5e-6, 5), &m, &s, 10.0);
    assert!(r.friction.mu > 0.0 && r.friction.mu.is_finite());
    assert!(r.friction.windows.iter().all(|w| w.dissipation_j >= 0.0));
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    // Thermal and Kraus on, two velocities: on one thread each velocity runs
    // alone; on three the spare core runs the link arms of every step on a
    // second thread. Every number must be the same.
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 600,
        spacing_m: 10e-6,
        slide_m: 0.4e-3,
        windows: 4,
        // Every step of a lone velocity borrows the spare core.
        lend_min_elements: 0,
        ..ChainSettings::default()
    };
    let p = synthetic(30e-3, 5e-6, 11);
    let vs = [1.0, 10.0];
    let one = run_velocities(&p, &m, &s, T20, 0.2e6, &vs, 1, &Control::default()).unwrap();
    let three = run_velocities(&p, &m, &s, T20, 0.2e6, &vs, 3, &Control::default()).unwrap();
    assert!(one.iter().all(|r| r.friction.temperature_rise_max_k > 0.1));
    assert_eq!(one, three);
}

/// A lent core is borrowed a step at a time and can be taken back only
/// while no step holds it.
#[test]
fn a_lent_core_is_taken_back_only_between_steps() {
    let cores = super::run::Cores::new(0);
    assert!(cores.take().is_none() && !cores.withdraw(), "nothing lent");
    cores.release();
    let lease = cores.take().expect("the lent core");
    assert!(cores.take().is_none(), "one core, one borrower");
    assert!(!cores.withdraw(), "a step holds it");
    drop(lease);
    assert!(cores.withdraw(), "back between steps");
    assert!(cores.take().is_none() && !cores.withdraw(), "nothing left");
    // A lender waiting for its core comes before the next step.
    cores.release();
    let waiting = cores.want_back();
    assert!(
        cores.take().is_none(),
        "no step borrows while a lender waits"
    );
    assert!(cores.withdraw());
    drop(waiting);
    cores.release();
    assert!(cores.take().is_some(), "lendable again");
}

/// A velocity keeps a lent core (and its helper thread) from step to step,
/// gives it back at the next step's start once its lender wants it, and
/// computes the same numbers as without it.
#[test]
fn a_velocity_keeps_a_lent_core_until_its_lender_wants_it_back() {
    use super::run::{run_velocity_on, Cores};
    use std::cell::RefCell;
    let m = Material::builtin();
    let s = ChainSettings {
        elements: 400,
        spacing_m: 10e-6,
        slide_m: 0.3e-3,
        windows: 3,
        lend_min_elements: 0,
        ..ChainSettings::default()
    };
    let p = synthetic(30e-3, 5e-6, 11);
    let c = Conditions {
        velocity_m_s: 3.0,
        temperature_k: T20,
        pressure_pa: 0.2e6,
    };
    let alone = run_velocity(&p, &m, &s, &c, &Control::default(), &mut |_, _, _| {}).unwrap();
    let cores = Cores::new(1);
    let waiting = RefCell::new(None);
    let (mut held, mut wanted_at, mut back_at) = (0, 0, None);
    let mut on_step = |stage: Stage, k: usize, _: usize| {
        if stage != Stage::Friction || back_at.is_some() {
            return;
        }
        if waiting.borrow().is_none() {
            // Between steps the velocity still holds the core.
            assert!(cores.take().is_none(), "held after step {k}");
            held += 1;
            if held == 5 {
                *waiting.borrow_mut() = Some(cores.want_back());
                wanted_at = k;
            }
        } else if cores.withdraw() {
            back_at = Some(k);
        }
    };
    let lent = run_velocity_on(&p, &m, &s, &c, &Control::default(), &mut on_step, &cores).unwrap();
    drop(waiting);
    assert_eq!(held, 5);
    // The step after the want is the first without the core.
    assert_eq!(back_at, Some(wanted_at + 1));
    assert_eq!(lent, alone, "the same numbers with the helper");
}

/// A held core's helper is timed against no helper each probe cycle (its
/// first steps, after the warm-up, each way) and used for the rest of the
/// cycle only when it was the faster.
#[test]
fn a_probe_uses_the_helper_only_while_it_is_faster() {
    use super::run::{Probe, PROBE_CYCLE, PROBE_STEPS, PROBE_WARM};
    // One cycle: `without` and `with` seconds per timed step, the warm-up
    // steps far slower (they must not count).
    let cycle = |p: &mut Probe, without: f64, with: f64| {
        let mut used = Vec::new();
        for k in 0..PROBE_CYCLE {
            let h = p.use_helper();
            used.push(h);
            let warm = k % PROBE_STEPS < PROBE_WARM && k < 2 * PROBE_STEPS;
            let t = if warm {
                1.0
            } else if h {
                with
            } else {
                without
            };
            p.book(h, t);
        }
        used
    };
    let mut p = Probe::default();
    let used = cycle(&mut p, 2e-3, 1e-3);
    let n = PROBE_STEPS as usize;
    assert!(used[..n].iter().all(|&h| !h), "first without");
    assert!(used[n..2 * n].iter().all(|&h| h), "then with");
    assert!(used[2 * n..].iter().all(|&h| h), "the helper was faster");
    let used = cycle(&mut p, 1e-3, 2e-3);
    assert!(used[n..2 * n].iter().all(|&h| h), "timed again each cycle");
    assert!(
        used[2 * n..].iter().all(|&h| !h),
        "no helper once it is slower"
    );
    let used = cycle(&mut p, 2e-3, 1e-3);
    assert!(
        used[2 * n..].iter().all(|&h| h),
        "and back when it pays again"
    );
}

/// Runs (a job's units, `run_velocities`' velocities) start longest first;
/// among runs of equal cost the fastest velocity starts first when the
/// rubber heats, and their order stands when it does not.
#[test]
fn runs_start_longest_first_and_hot_ties_fastest_first() {
    use super::run::start_order;
    let speeds = [0.1, 1.0, 3.0, 10.0, 30.0];
    let equal = [5.0; 5];
    assert_eq!(
        start_order(&equal, |i| speeds[i], true),
        vec![4, 3, 2, 1, 0]
    );
    assert_eq!(
        start_order(&equal, |i| speeds[i], false),
        vec![0, 1, 2, 3, 4]
    );
    // Work decides before speed.
    let work = [9.0, 1.0, 9.0, 2.0, 1.0];
    assert_eq!(start_order(&work, |i| speeds[i], true), vec![2, 0, 3, 4, 1]);
    assert_eq!(
        start_order(&work, |i| speeds[i], false),
        vec![0, 2, 3, 1, 4]
    );
}

/// The flash-layer update compiled for AVX (`Thermal::apply`) gives
/// bitwise the temperatures, bins and refreshed history terms of its
/// portable build, on a chain whose EREs dissipate at random (some far
/// enough to change bin).
#[test]
fn the_thermal_update_avx_build_is_bitwise_its_portable_build() {
    use super::passes::PORTABLE;
    if !super::arm::simd_available() {
        eprintln!("no AVX and FMA here: both runs take the portable code");
    }
    use super::thermal::Thermal;
    let material = Material::builtin();
    let s = ChainSettings {
        elements: 203,
        ..ChainSettings::default()
    };
    let model = ChainModel::new(&material, &s);
    let c = Conditions {
        velocity_m_s: 1.0,
        temperature_k: T20,
        pressure_pa: 0.2e6,
    };
    let thermal = Thermal::new(&model, &s, &c);
    let mut table = ArmTable::new(&model, T20, 1e-6, usize::MAX);
    let mut chain = Chain::new(&model, 0.0, T20);
    chain.relayout(&model, &table);
    table.ensure(0, &model);
    chain.refresh_history(&model, &table);
    let mut rng = crate::texture::synth::SplitMix64::new(41);
    for d in chain.diss_col.iter_mut().chain(chain.diss_link.iter_mut()) {
        *d = 2e-3 * rng.next_f64().powi(2);
    }
    // A stretch that stays cold: whole groups of four keep their bins.
    chain.diss_col[40..60].fill(0.0);
    chain.diss_link[39..60].fill(0.0);
    let run = |portable: bool| {
        let (mut ch, mut tb) = (chain.clone(), table.clone());
        PORTABLE.with(|p| p.set(portable));
        let out = thermal.apply(&mut ch, &model, &mut tb, 1e-6);
        PORTABLE.with(|p| p.set(false));
        out.unwrap();
        ch
    };
    let (a, b) = (run(false), run(true));
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.temp), bits(&b.temp), "temperatures");
    assert_eq!(a.bin_col, b.bin_col, "column bins");
    assert_eq!(a.bin_link, b.bin_link, "link bins");
    assert_eq!(a.ws.moved, b.ws.moved, "the bins that moved, in order");
    assert_eq!(a.bin_hot, b.bin_hot, "the hottest bin");
    assert_eq!(bits(&a.hc), bits(&b.hc), "column history");
    assert_eq!(bits(&a.hl), bits(&b.hl), "link history");
    assert!(a.bin_col.iter().any(|&k| k > 0), "some EREs changed bin");
    assert!(a.bin_col.contains(&0), "some EREs kept their bin");
    assert!(a.bin_link.iter().any(|&k| k > 0), "some links changed bin");
    assert!(
        a.temp.iter().filter(|&&t| t > T20).count() == 203 - 20,
        "every ERE but the cold stretch heated"
    );
}
