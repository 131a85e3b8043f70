//! The penetration module (MODEL.md 4): the road does not move; the rubber
//! starts touching the highest peak and the load ramps from 0 to F_N.

use super::run::{fail, strain_scales, Velocity};
use super::state::{Chain, RampScales};
use super::step::RimDrive;
use super::table::ArmTable;
use super::{Balance, ChainError, ChainSettings, PenetrationResult, Stage};

/// The penetration of one velocity: the loaded chain (its table still the
/// penetration step's), the module's result, and the road's highest peak
/// under the chain, m.
pub(super) fn run(
    v: &Velocity<'_>,
    w: &[f64],
    on_step: &mut dyn FnMut(Stage, usize, usize),
) -> Result<(Chain, PenetrationResult), ChainError> {
    let (model, s, c) = (&v.model, v.s, v.c);
    let n = model.n;
    let (pen_steps, n_s) = (v.pen_steps, v.friction_steps);
    let w_max = w.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut chain = Chain::new(model, w_max, c.temperature_k);
    chain.set_road(model, w);
    let t_load = s
        .loading_time_s
        .unwrap_or(s.contact_length_m() / c.velocity_m_s);
    let dt_p = t_load / pen_steps as f64;
    // The slow arms a run that never heats may lump from rest to its end.
    let slow = if s.lump_slow_arms {
        model.slow_arms_for(
            c.temperature_k,
            s.run_duration_s(c.velocity_m_s),
            model.arms(),
        )
    } else {
        0
    };
    let mut table = ArmTable::with_slow(model, c.temperature_k, dt_p, usize::MAX, slow);
    chain.relayout(model, &table);
    table.ensure(0, model);
    chain.refresh_history(model, &table);
    let mut scales = vec![1.0; n];
    let mut history = Vec::with_capacity(pen_steps.min(10_000));
    let hist_every = pen_steps.div_ceil(1000).max(1);
    let mut max_it_p = 0;
    // The module's own energy balance (MODEL.md 2.3): load work = D + change
    // of stored energy + softening + residual.
    let energy_start = chain.stored_energy(model);
    let (mut dissipation, mut load_work, mut road_work, mut softening) = (0.0, 0.0, 0.0, 0.0);
    // The strain measure is the half range of each column's compression
    // over the loading so far.
    chain.reset_range();
    for k in 1..=pen_steps {
        if v.control.cancelled() {
            return Err(ChainError::Cancelled);
        }
        v.keep_slow_lump(&mut chain, &mut table);
        if v.strain {
            // s' follows the strain before every load step's solve, in the
            // friction ramp's O(1) rescale: the step's arm passes scale the
            // forces as they load them and book their springs' share of
            // the softening in the step's outcome.
            strain_scales(model, &chain, &mut scales);
            softening += chain.ramp_rescale(model, RampScales::fixed(&scales));
        }
        let force = v.f_n * k as f64 / pen_steps as f64;
        let out = v
            .step(&mut chain, &table, w, RimDrive::Load(force), dt_p)
            .map_err(|e| fail(c.velocity_m_s, Stage::Penetration, k as f64 * dt_p, e))?;
        max_it_p = max_it_p.max(out.iterations);
        softening += out.softening;
        dissipation += out.dissipation;
        load_work += out.load_work;
        road_work += out.road_work;
        v.thermal
            .apply(&mut chain, model, &mut table, dt_p)
            .map_err(|t| super::run::too_hot(v, Stage::Penetration, k as f64 * dt_p, t))?;
        if k.is_multiple_of(hist_every) || k == pen_steps {
            let depth = w_max - chain.y.iter().cloned().fold(f64::INFINITY, f64::min);
            history.push((k as f64 * dt_p, k as f64 / pen_steps as f64, depth));
        }
        on_step(Stage::Penetration, k, pen_steps + n_s);
    }
    // No steps until the friction module's first: a lender need not wait.
    v.give_back_core();
    let balance = Balance::new(
        road_work,
        load_work,
        dissipation,
        chain.stored_energy(model) - energy_start,
        softening,
    );
    let mut result = penetration_result(&chain, w_max, s, t_load, pen_steps, history, max_it_p);
    result.balance = balance;
    Ok((chain, result))
}

fn penetration_result(
    chain: &Chain,
    w_max: f64,
    s: &ChainSettings,
    t_load: f64,
    steps: usize,
    history: Vec<(f64, f64, f64)>,
    max_iterations: usize,
) -> PenetrationResult {
    let n = chain.n;
    let y_min = chain.y.iter().cloned().fold(f64::INFINITY, f64::min);
    let compression = chain.u.iter().sum::<f64>() / n as f64;
    let sep: f64 = chain
        .y
        .iter()
        .zip(&chain.w)
        .map(|(y, w)| y - w)
        .sum::<f64>()
        / n as f64;
    let contact = chain.active.iter().filter(|&&a| a).count() as f64 / n as f64;
    let stride = n.div_ceil(s.shape_points.max(1)).max(1);
    let idx: Vec<usize> = (0..n).step_by(stride).collect();
    PenetrationResult {
        depth_m: w_max - y_min,
        mean_separation_m: sep,
        contact_ratio: contact,
        mean_compression_m: compression,
        loading_time_s: t_load,
        steps,
        shape_x_m: idx.iter().map(|&j| j as f64 * s.spacing_m).collect(),
        shape_y_m: idx.iter().map(|&j| chain.y[j]).collect(),
        shape_w_m: idx.iter().map(|&j| chain.w[j]).collect(),
        history,
        max_iterations,
        balance: Balance::default(),
    }
}
