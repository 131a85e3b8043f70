//! The friction module (MODEL.md 5): from the penetration's end state the
//! texture slides under the loaded rubber for S; each report window closes
//! its energy balance.

use super::model::ChainModel;
use super::run::{fail, strain_scales, Velocity};
use super::state::{Chain, RampScales};
use super::step::{RimDrive, StepOutcome};
use super::table::ArmTable;
use super::{Balance, ChainError, Conditions, FrictionResult, RimControl, Stage, Window};

/// The running sums of one report window, J (per b = 1 m), and where it
/// started: what a window's balance is closed from.
struct WindowBook {
    /// The step the window started after.
    start_step: usize,
    /// Arm dissipation.
    dissipation: f64,
    /// Work of the road on the rubber.
    road_work: f64,
    /// Work of the rim load.
    load_work: f64,
    /// Sum of the rim force over the window's steps, N (displacement control).
    normal_sum: f64,
    /// Stored energy at the window's start.
    energy_before: f64,
    /// Kraus softening booked in the window (its ramp).
    softening: f64,
}

impl WindowBook {
    fn new(start_step: usize, energy_before: f64) -> WindowBook {
        WindowBook {
            start_step,
            dissipation: 0.0,
            road_work: 0.0,
            load_work: 0.0,
            normal_sum: 0.0,
            energy_before,
            softening: 0.0,
        }
    }

    /// Adds one step and the rim force after it (N).
    fn add(&mut self, out: &StepOutcome, rim_force: f64) {
        self.dissipation += out.dissipation;
        self.road_work += out.road_work;
        self.load_work += out.load_work;
        self.normal_sum += rim_force;
    }

    /// The window ending after `step` with stored energy `energy_end` (J).
    fn close(
        &self,
        v: &Velocity<'_>,
        chain: &Chain,
        step: usize,
        dt: f64,
        energy_end: f64,
    ) -> Window {
        let (s, c) = (v.s, v.c);
        let steps_in = step - self.start_step;
        let duration = steps_in as f64 * dt;
        let normal = match s.rim {
            RimControl::Load => v.f_n,
            RimControl::Displacement => self.normal_sum / steps_in as f64,
        };
        let b = Balance::new(
            self.road_work,
            self.load_work,
            self.dissipation,
            energy_end - self.energy_before,
            self.softening,
        );
        let t_max = chain.temp.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let speed = c.velocity_m_s;
        Window {
            t_end_s: step as f64 * dt,
            duration_s: duration,
            mu_energy: self.dissipation / (normal * speed * duration),
            mu_work: self.road_work / (normal * speed * duration),
            dissipation_j: self.dissipation,
            road_work_j: self.road_work,
            load_work_j: self.load_work,
            stored_change_j: b.stored_change_j,
            softening_j: self.softening,
            residual_j: b.residual_j,
            turnover_j: b.turnover_j,
            residual_rel: b.residual_rel,
            residual_mu: b.residual_j / (normal * speed * duration),
            normal_force_n: normal,
            temperature_rise_max_k: t_max - c.temperature_k,
        }
    }
}

/// The friction module of one velocity, from the loaded `chain`; `w` is the
/// road buffer under the nodes.
pub(super) fn run(
    v: &Velocity<'_>,
    mut chain: Chain,
    w: &mut [f64],
    on_step: &mut dyn FnMut(Stage, usize, usize),
) -> Result<FrictionResult, ChainError> {
    let (model, s, c) = (&v.model, v.s, v.c);
    let n = model.n;
    let (pen_steps, n_s) = (v.pen_steps, v.friction_steps);
    let dt = s.slide_m / (n_s as f64 * c.velocity_m_s);
    // The friction step is the shorter: its pure dampers are among the
    // penetration's, whose lumped forces carry over.
    let mut table = ArmTable::with_slow(model, c.temperature_k, dt, chain.fast, chain.slow);
    chain.relayout(model, &table);
    for j in 0..n {
        table.ensure(chain.bin_col[j], model);
    }
    for j in 0..n.saturating_sub(1) {
        table.ensure(chain.bin_link[j], model);
    }
    chain.refresh_history(model, &table);
    let drive = match s.rim {
        RimControl::Load => RimDrive::Load(v.f_n),
        RimControl::Displacement => RimDrive::Position(chain.rim),
    };
    let ends: Vec<usize> = (1..=s.windows)
        .map(|k| ((k * n_s) as f64 / s.windows as f64 + 0.5).floor() as usize)
        .collect();
    chain.reset_range();
    let mut windows = Vec::with_capacity(s.windows);
    let mut book = WindowBook::new(0, chain.stored_energy(model));
    // Kraus softening never jumps (MODEL.md 2.3): window 1 keeps the
    // penetration's scales; in window k >= 2 each ERE's s' moves from its
    // value at the window's start (`ramp_from`) to the target of window
    // k - 1's strain amplitude (`ramp_to`) in equal parts, one before each
    // step's solve, every change booked as softening.
    let mut ramp_from = chain.scale.clone();
    let mut ramp_to = chain.scale.clone();
    let mut ramping = false;
    let mut total_diss = 0.0;
    let (mut max_it, mut it_sum) = (0usize, 0usize);
    for step in 1..=n_s {
        if v.control.cancelled() {
            return Err(ChainError::Cancelled);
        }
        v.keep_slow_lump(&mut chain, &mut table);
        if ramping {
            let steps_in = (ends[windows.len()] - book.start_step) as f64;
            let part = (step - book.start_step) as f64 / steps_in;
            book.softening += chain.ramp_rescale(
                model,
                RampScales {
                    from: &ramp_from,
                    to: &ramp_to,
                    part,
                },
            );
        }
        v.road.fill(step, w);
        let out = v
            .step(&mut chain, &table, w, drive, dt)
            .map_err(|e| fail(c.velocity_m_s, Stage::Friction, step as f64 * dt, e))?;
        book.softening += out.softening;
        max_it = max_it.max(out.iterations);
        it_sum += out.iterations;
        v.thermal
            .apply(&mut chain, model, &mut table, dt)
            .map_err(|t| super::run::too_hot(v, Stage::Friction, step as f64 * dt, t))?;
        book.add(&out, chain.rim_force);
        on_step(Stage::Friction, pen_steps + step, pen_steps + n_s);
        if ends.get(windows.len()) == Some(&step) {
            let energy_end = chain.stored_energy(model);
            windows.push(book.close(v, &chain, step, dt, energy_end));
            total_diss += book.dissipation;
            if v.strain && step < n_s {
                // The next window's springs follow this window's dynamic
                // strain amplitude, the half range of each compression.
                strain_scales(model, &chain, &mut ramp_to);
                ramp_from.copy_from_slice(&chain.scale);
                ramping = true;
                chain.reset_range();
            }
            book = WindowBook::new(step, energy_end);
        }
    }
    v.give_back_core();
    Ok(friction_result(
        &chain, model, c, windows, total_diss, n_s, dt, max_it, it_sum,
    ))
}

#[allow(clippy::too_many_arguments)]
fn friction_result(
    chain: &Chain,
    model: &ChainModel,
    c: &Conditions,
    windows: Vec<Window>,
    total_diss: f64,
    steps: usize,
    dt: f64,
    max_iterations: usize,
    it_sum: usize,
) -> FrictionResult {
    let half = &windows[windows.len() / 2..];
    let mus: Vec<f64> = half.iter().map(|w| w.mu_energy).collect();
    let k = mus.len() as f64;
    let mu = mus.iter().sum::<f64>() / k;
    let mu_std = if mus.len() > 1 {
        (mus.iter().map(|m| (m - mu).powi(2)).sum::<f64>() / (k - 1.0)).sqrt()
    } else {
        0.0
    };
    let n = chain.n as f64;
    // The dynamic range of the last report window.
    let amp: Vec<f64> = chain
        .u_max
        .iter()
        .zip(&chain.u_min)
        .map(|(a, b)| (a - b) / (2.0 * model.l0_m))
        .collect();
    FrictionResult {
        mu,
        mu_std,
        mu_min: mus.iter().cloned().fold(f64::INFINITY, f64::min),
        mu_max: mus.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        mu_work: half.iter().map(|w| w.mu_work).sum::<f64>() / k,
        dissipated_energy_j: total_diss,
        temperature_rise_max_k: chain.temp.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - c.temperature_k,
        temperature_rise_mean_k: chain.temp.iter().sum::<f64>() / n - c.temperature_k,
        strain_amplitude_mean: amp.iter().sum::<f64>() / n,
        strain_amplitude_max: amp.iter().cloned().fold(0.0, f64::max),
        storage_factor_mean: chain.scale.iter().sum::<f64>() / n,
        energy_residual_max_rel: windows
            .iter()
            .map(|w| w.residual_rel.abs())
            .fold(0.0, f64::max),
        windows,
        steps,
        dt_s: dt,
        max_iterations,
        mean_iterations: it_sum as f64 / steps as f64,
    }
}
