//! `cargo bench --bench solver`: the structured step's cost per ERE, arm and
//! step, the faer full-system step at the same size and the ratio, and the
//! wall times of a small job, the same with 8 patches, and the paper-default
//! single-patch job with its peak RSS; the structured step also with its
//! link passes on a second core (a lent core's helper). Each figure is the
//! best of a few runs (the step's with its median; the job's with every
//! run): the host is shared, and its load only adds. Pass `--quick` to
//! skip the paper-default job.

use std::time::Instant;
use wetgrip_core::example;
use wetgrip_core::internals::simd_available;
use wetgrip_core::internals::ArmTable;
use wetgrip_core::internals::ChainModel;
use wetgrip_core::internals::FullSystem;
use wetgrip_core::internals::Road;
use wetgrip_core::internals::{Chain, GenAlpha, RimDrive, StepParams};
use wetgrip_core::Material;
use wetgrip_core::{run_job, JobInputs, JobProfile};
use wetgrip_core::{ChainSettings, Control};

/// The CPU (its name, and family and model, which tell its generation),
/// the cores, whether it has AVX-512 (the figures of the same code differed
/// by about two between such a CPU and one with AVX and FMA alone: README,
/// the thirteenth round) and the code the arm passes run on it.
fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split(':').nth(1))
            .map(|v| v.trim().to_string())
    };
    let cpu = field("model name").unwrap_or_else(|| "unknown CPU".into());
    let generation = match (field("cpu family"), field("model")) {
        (Some(f), Some(m)) => format!(" (family {f}, model {m})"),
        _ => String::new(),
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    #[cfg(target_arch = "x86_64")]
    let avx512 = std::arch::is_x86_feature_detected!("avx512f");
    #[cfg(not(target_arch = "x86_64"))]
    let avx512 = false;
    let kernels = match (simd_available(), avx512) {
        (true, true) => "AVX and FMA, eight EREs to a register (AVX-512 present, not used)",
        (true, false) => "AVX and FMA, eight EREs to a register (no AVX-512)",
        (false, _) => "portable code (no AVX and FMA)",
    };
    format!("{cpu}{generation}, {cores} cores; arm passes: {kernels}")
}

/// The process's peak resident set (VmHWM), as Linux reports it.
fn peak_rss() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .map(|l| l["VmHWM:".len()..].trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// The least and the median of `times` (sorted in place).
fn best_and_median(times: &mut [f64]) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (times[0], times[times.len() / 2])
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    println!("machine: {}", machine());
    let material = Material::builtin();
    let raw = example::profile();
    let profile = JobProfile::new(
        example::NAME,
        &raw,
        Some(example::CROP_M.0),
        Some(example::CROP_M.1),
    )
    .unwrap();
    let settings = ChainSettings {
        thermal: false,
        strain: false,
        ..ChainSettings::default()
    };
    let model = ChainModel::new(&material, &settings);
    let n = model.n;
    let arms = model.arms();
    let v = 10.0;
    let shift = settings.spacing_m / settings.substeps as f64;
    let road = Road::new(
        &profile.prepared,
        0.0,
        settings.contact_length_m() + settings.slide_m,
        shift,
        settings.spacing_m,
        false,
    )
    .unwrap();
    let mut w = vec![0.0; n];
    road.fill(0, &mut w);
    let w_max = w.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let ga = GenAlpha::new(settings.rho_inf);
    let f_n = 0.2e6 * settings.contact_length_m();

    // Load the chain as the penetration module does, then time friction steps.
    let mut chain = Chain::new(&model, w_max, 293.15);
    chain.set_road(&model, &w);
    let t_load = settings.contact_length_m() / v;
    let dt_p = t_load / settings.penetration_steps as f64;
    // The slow arms the production run lumps at this velocity (the 400
    // steps below stay within their bound: no arm needs its state back).
    let slow = model.slow_arms_for(293.15, settings.run_duration_s(v), model.arms());
    let mut table = ArmTable::with_slow(&model, 293.15, dt_p, usize::MAX, slow);
    chain.relayout(&model, &table);
    table.ensure(0, &model);
    chain.refresh_history(&model, &table);
    for k in 1..=settings.penetration_steps {
        let force = f_n * k as f64 / settings.penetration_steps as f64;
        chain
            .step(
                &StepParams {
                    model: &model,
                    table: &table,
                    dt_s: dt_p,
                    integrator: ga,
                    max_iterations: 100,
                    helper: None,
                },
                &w,
                RimDrive::Load(force),
            )
            .unwrap();
    }
    let dt = shift / v;
    let mut table = ArmTable::with_slow(&model, 293.15, dt, chain.fast(), chain.slow());
    chain.relayout(&model, &table);
    table.ensure(0, &model);
    chain.refresh_history(&model, &table);
    let friction = StepParams {
        model: &model,
        table: &table,
        dt_s: dt,
        integrator: ga,
        max_iterations: 100,
        helper: None,
    };
    let (steps, runs) = (400, 5);
    let mut iterations = 0;
    let before_full = chain.clone();
    // The first steps' dissipation, for the run on two cores below.
    let (check_steps, mut check_one) = (20, 0.0);
    // The same steps from the same state, five times: the best is the
    // step's cost with the least of the shared host's noise (which only
    // adds), the median the typical one.
    let mut times = Vec::with_capacity(runs);
    for run in 0..runs {
        let mut c = before_full.clone();
        let t = Instant::now();
        for k in 1..=steps {
            road.fill(k, &mut w);
            let out = c.step(&friction, &w, RimDrive::Load(f_n)).unwrap();
            if run == 0 {
                iterations += out.iterations;
                if k <= check_steps {
                    check_one += out.dissipation;
                }
            }
        }
        times.push(t.elapsed().as_secs_f64() / steps as f64);
    }
    let (per_step, median) = best_and_median(&mut times);
    println!(
        "structured step, N = {n}, {arms} arms ({} lumped as pure dampers, {} as slow): {:.3} ms per step (best of {runs} runs of {steps} steps; median {:.3}), {:.2} ns per ERE per arm per step (columns and links), {:.2} active-set solves per step",
        chain.fast(),
        chain.slow(),
        per_step * 1e3,
        median * 1e3,
        per_step / (n * arms) as f64 * 1e9,
        iterations as f64 / steps as f64
    );

    // The same steps from the same state with the link passes on a helper
    // thread (what a velocity does on a lent core): the same numbers.
    drop(chain);
    if std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2 {
        let helper = wetgrip_core::internals::Helper::new().unwrap();
        let two = StepParams {
            helper: Some(&helper),
            ..friction
        };
        let mut times = Vec::with_capacity(runs);
        for run in 0..runs {
            let mut lent = before_full.clone();
            let mut check_two = 0.0;
            let t = Instant::now();
            for k in 1..=steps {
                road.fill(k, &mut w);
                let out = lent.step(&two, &w, RimDrive::Load(f_n)).unwrap();
                if k <= check_steps {
                    check_two += out.dissipation;
                }
            }
            times.push(t.elapsed().as_secs_f64() / steps as f64);
            if run == 0 {
                assert_eq!(
                    check_one.to_bits(),
                    check_two.to_bits(),
                    "the helper changes no number"
                );
            }
        }
        let (per_step_two, median_two) = best_and_median(&mut times);
        println!(
            "the same step with its link passes on a second core (the helper a lone velocity borrows): {:.3} ms per step (best of {runs}; median {:.3}), {:.2} of one core's",
            per_step_two * 1e3,
            median_two * 1e3,
            per_step_two / per_step
        );
    }

    // Jobs through the production path (`run_job`: units of work on
    // `threads` threads), each the best of a few runs where it is short.
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let small = JobInputs {
        elements: 1000,
        spacing_um: 10.0,
        slide_mm: 3.0,
        substeps: 8,
        velocities_m_s: vec![0.1, 1.0, 10.0],
        inertia: false,
        thermal: false,
        strain: false,
        patches: Some(1),
        ..JobInputs::default()
    };
    let best = |inputs: &JobInputs, runs: usize| {
        let mut walls: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                run_job(&profile, &material, inputs, threads, &Control::default()).unwrap();
                t.elapsed().as_secs_f64()
            })
            .collect();
        best_and_median(&mut walls).0
    };
    println!(
        "small job (N = 1,000, dx = 10 um, 3 mm sliding, 8 substeps, 3 velocities, quasi-static, thermal and strain off, 1 patch): {:.3} s wall on {threads} threads (best of 5)",
        best(&small, 5)
    );
    let patches = JobInputs {
        patches: Some(8),
        ..small.clone()
    };
    println!(
        "the same with 8 patches (24 units): {:.3} s wall on {threads} threads (best of 3)",
        best(&patches, 3)
    );

    if !quick {
        let inputs = JobInputs {
            patches: Some(1),
            ..JobInputs::default()
        };
        // Three runs, as the small jobs' best of a few: the job takes
        // long enough for the host's load to change within one.
        let mut walls = Vec::with_capacity(3);
        let mut doc = None;
        for _ in 0..3 {
            let t = Instant::now();
            doc =
                Some(run_job(&profile, &material, &inputs, threads, &Control::default()).unwrap());
            walls.push(t.elapsed().as_secs_f64());
        }
        let doc = doc.expect("three runs");
        let each = walls
            .iter()
            .map(|w| format!("{w:.1}"))
            .collect::<Vec<_>>()
            .join(", ");
        let (best, _) = best_and_median(&mut walls);
        println!(
            "paper-default job (N = {}, dx = {} um, {} arms, {} mm sliding, {} velocities, thermal and strain on, 1 patch) on {}: {:.1} s wall on {threads} threads (best of 3: {each} s); peak RSS so far {}",
            inputs.elements,
            inputs.spacing_um,
            arms,
            inputs.slide_mm,
            inputs.velocities_m_s.len(),
            example::NAME,
            best,
            peak_rss()
        );
        for r in &doc.results {
            println!(
                "  v {:>5} m/s: depth {:.3} mm, mu {:.4}, mu_work {:.4}",
                r.velocity_m_s, r.penetration.depth_mm, r.friction.mu, r.friction.mu_work
            );
        }
    }

    // The general method at the same size: one assembled sparse system per step.
    let t = Instant::now();
    let mut full = FullSystem::new(n, arms).unwrap();
    let symbolic = t.elapsed().as_secs_f64();
    let reps = 3;
    let mut state = before_full;
    let t = Instant::now();
    for k in 1..=reps {
        road.fill(k, &mut w);
        let active = state.active().to_vec();
        full.step(
            &model,
            &table,
            &state,
            &active,
            &w,
            RimDrive::Load(f_n),
            dt,
            &ga,
        )
        .unwrap();
        state.step(&friction, &w, RimDrive::Load(f_n)).unwrap();
    }
    let full_step = t.elapsed().as_secs_f64() / reps as f64 - per_step;
    println!(
        "faer full system, {} unknowns: symbolic LU {:.2} s once, {:.1} ms per step (numeric LU + solve); structured is {:.0}x faster",
        full.unknowns(),
        symbolic,
        full_step * 1e3,
        full_step / per_step
    );
}
