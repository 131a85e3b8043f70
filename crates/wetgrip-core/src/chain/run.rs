//! The penetration and friction modules (MODEL.md 4, 5) with thermal and
//! strain coupling and the energy balance, and the parallel run over
//! velocities.

use super::arm::ArmTable;
use super::model::ChainModel;
use super::road::Road;
use super::structured::{Chain, GenAlpha, RimDrive, StepFailure};
use super::{
    invalid, ChainError, ChainSettings, Conditions, FrictionResult, PenetrationResult, RimControl,
    VelocityResult, Window,
};
use crate::material::Material;
use crate::texture::PreparedProfile;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Which module is running.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// The vertical loading.
    Penetration,
    /// The sliding.
    Friction,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Stage::Penetration => "penetration",
            Stage::Friction => "friction",
        })
    }
}

/// A progress report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Fraction of the whole run done, 0 to 1.
    pub fraction: f64,
    /// The module of the velocity reporting.
    pub stage: Stage,
    /// The velocity reporting, m/s.
    pub velocity_m_s: f64,
}

/// Cooperative control of a run: a cancellation flag checked every
/// [`Control::CHECK_EVERY`] steps and a progress callback.
#[derive(Clone, Copy, Default)]
pub struct Control<'a> {
    /// Set to stop the run; it then ends with [`ChainError::Cancelled`].
    pub cancel: Option<&'a AtomicBool>,
    /// Called with the progress, from the worker threads.
    pub progress: Option<&'a (dyn Fn(Progress) + Sync)>,
}

impl Control<'_> {
    /// Steps between checks of the flag and progress reports.
    pub const CHECK_EVERY: usize = 64;

    fn cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
    }
}

/// The per-ERE temperature model (MODEL.md 3, flash layer).
struct Thermal {
    on: bool,
    t0_k: f64,
    /// rho c_p dx b d_h, J/K per ERE.
    heat_capacity: f64,
    /// tau_th, s.
    tau_s: f64,
}

impl Thermal {
    fn new(model: &ChainModel, s: &ChainSettings, c: &Conditions) -> Thermal {
        let m = &model.material;
        let rho_cp = m.density_kg_m3() * m.specific_heat_j_kg_k();
        let kappa = m.conductivity_w_m_k();
        let t_c = s.contact_length_m() / c.velocity_m_s;
        let d_h = s
            .thermal_layer_m
            .unwrap_or_else(|| (kappa * t_c / rho_cp).sqrt());
        Thermal {
            on: s.thermal,
            t0_k: c.temperature_k,
            heat_capacity: rho_cp * s.spacing_m * d_h,
            tau_s: d_h * d_h * rho_cp / kappa,
        }
    }

    /// Heats each ERE by its share of the step's dissipation, relaxes it
    /// toward T0, and moves columns and links whose temperature bin changed
    /// onto their new arm coefficients.
    fn apply(&self, chain: &mut Chain, model: &ChainModel, table: &mut ArmTable, dt: f64) {
        if !self.on {
            return;
        }
        let relax = (-dt / self.tau_s).exp();
        let inv_capacity = 1.0 / self.heat_capacity;
        let n = chain.n;
        // One pass: link j - 1 takes its bin once both its ends are heated.
        for j in 0..n {
            let left = if j > 0 { chain.diss_link[j - 1] } else { 0.0 };
            let right = if j + 1 < n { chain.diss_link[j] } else { 0.0 };
            let heat = chain.diss_col[j] + 0.5 * (left + right);
            chain.temp[j] = self.t0_k + (chain.temp[j] - self.t0_k) * relax + heat * inv_capacity;
            let bin = table.bin_of(chain.temp[j]);
            if bin != chain.bin_col[j] {
                table.ensure(bin, model);
                chain.bin_col[j] = bin;
                chain.refresh_column(model, table, j);
            }
            if j > 0 {
                let bin = table.bin_of(0.5 * (chain.temp[j - 1] + chain.temp[j]));
                if bin != chain.bin_link[j - 1] {
                    table.ensure(bin, model);
                    chain.bin_link[j - 1] = bin;
                    chain.refresh_link(model, table, j - 1);
                }
            }
        }
    }
}

/// Checks every setting and condition before any work (MODEL.md 7 ranges).
pub fn validate(
    profile: &PreparedProfile,
    material: &Material,
    s: &ChainSettings,
    temperature_k: f64,
    pressure_pa: f64,
    velocities_m_s: &[f64],
) -> Result<(), ChainError> {
    let positive = |field: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(invalid(
                field,
                format!("must be a positive number, got {v}"),
            ))
        }
    };
    if s.elements < 1 || s.elements > 10_000_000 {
        return Err(invalid(
            "elements",
            format!("must be 1 to 10,000,000, got {}", s.elements),
        ));
    }
    if !(s.spacing_m.is_finite() && s.spacing_m >= 1e-7) {
        return Err(invalid(
            "spacing_um",
            format!("must be at least 0.1 um, got {} um", s.spacing_m * 1e6),
        ));
    }
    positive("tread_height_mm", s.tread_height_m)?;
    if !(s.coupling_length_m.is_finite() && s.coupling_length_m >= 0.0) {
        return Err(invalid(
            "coupling_length_mm",
            format!("must be >= 0, got {}", s.coupling_length_m * 1e3),
        ));
    }
    positive("road_modulus_gpa", s.road_modulus_pa)?;
    positive("slide_mm", s.slide_m)?;
    if s.substeps < 1 || s.substeps > 1000 {
        return Err(invalid(
            "substeps",
            format!("must be 1 to 1000, got {}", s.substeps),
        ));
    }
    if s.windows < 1 || s.windows > s.friction_steps() {
        return Err(invalid(
            "windows",
            format!(
                "must be 1 to the number of friction steps ({}), got {}",
                s.friction_steps(),
                s.windows
            ),
        ));
    }
    if s.penetration_steps < 1 || s.penetration_steps > 1_000_000 {
        return Err(invalid(
            "penetration_steps",
            format!("must be 1 to 1,000,000, got {}", s.penetration_steps),
        ));
    }
    if !(s.offset_m.is_finite() && s.offset_m >= 0.0) {
        return Err(invalid(
            "profile_offset_mm",
            format!("must be >= 0, got {}", s.offset_m * 1e3),
        ));
    }
    if let Some(t) = s.loading_time_s {
        positive("loading_time_s", t)?;
    }
    if let Some(d) = s.thermal_layer_m {
        positive("thermal_layer_mm", d)?;
    }
    positive("mass_scale", s.mass_scale)?;
    if !(0.0..=1.0).contains(&s.rho_inf) {
        return Err(invalid(
            "rho_inf",
            format!("must be in [0, 1], got {}", s.rho_inf),
        ));
    }
    if s.max_active_set_iterations < 1 {
        return Err(invalid("max_active_set_iterations", "must be at least 1"));
    }
    positive("pressure_mpa", pressure_pa)?;
    if !temperature_k.is_finite() {
        return Err(invalid("temperature_c", "must be a finite number"));
    }
    material.check_temperature_range(temperature_k, temperature_k)?;
    if velocities_m_s.is_empty() {
        return Err(invalid("velocities_m_s", "give at least one velocity"));
    }
    for (i, v) in velocities_m_s.iter().enumerate() {
        if !(v.is_finite() && *v > 0.0) {
            return Err(invalid(
                &format!("velocities_m_s[{i}]"),
                format!("must be > 0 m/s, got {v}"),
            ));
        }
    }
    let needed = s.offset_m + s.contact_length_m() + s.slide_m;
    if !s.periodic && needed > profile.length_m() * (1.0 + 1e-12) + 1e-12 {
        return Err(ChainError::ProfileTooShort {
            needed_mm: needed * 1e3,
            available_mm: profile.length_m() * 1e3,
        });
    }
    let arms = material
        .terms()
        .iter()
        .filter(|t| t.e_pa > 0.0)
        .count()
        .max(1) as f64;
    let work: f64 = velocities_m_s
        .iter()
        .map(|&v| {
            let (pen, fr) = step_counts(material, s, v);
            s.elements as f64 * arms * (pen + fr) as f64
        })
        .sum();
    if work > s.max_work {
        return Err(ChainError::TooLarge {
            work,
            limit: s.max_work,
        });
    }
    Ok(())
}

/// (penetration steps, friction steps) at velocity v, with the inertia limit
/// dt <= 0.2 / w_max applied by more steps.
fn step_counts(material: &Material, s: &ChainSettings, v: f64) -> (usize, usize) {
    let cells = ((s.slide_m / s.spacing_m - 1e-9).ceil() as usize).max(1);
    if !s.inertia {
        return (s.penetration_steps, cells * s.substeps);
    }
    let model = ChainModel::new(
        material,
        &ChainSettings {
            elements: 1,
            ..s.clone()
        },
    );
    let dt_max = 0.2 / model.max_frequency_rad_s();
    let t_load = s.loading_time_s.unwrap_or(s.contact_length_m() / v);
    let pen = s.penetration_steps.max((t_load / dt_max).ceil() as usize);
    let sub = s.substeps.max(((s.spacing_m / v) / dt_max).ceil() as usize);
    (pen, cells * sub)
}

fn fail(v: f64, stage: Stage, t: f64, e: StepFailure) -> ChainError {
    let reason = match e {
        StepFailure::ActiveSet { iterations } => {
            format!("the contact active set did not settle in {iterations} iterations")
        }
        StepFailure::NonFinite => "the state became non-finite".to_string(),
        StepFailure::NoContact => "nothing is in contact under load control".to_string(),
    };
    ChainError::Diverged {
        velocity_m_s: v,
        stage,
        time_s: t,
        reason,
    }
}

/// Default largest number of shape points stored (MODEL.md 4).
pub const SHAPE_POINTS: usize = 2000;

fn strain_scales(
    model: &ChainModel,
    strain: bool,
    eps: impl Iterator<Item = f64>,
    out: &mut [f64],
) {
    for (o, e) in out.iter_mut().zip(eps) {
        *o = model.storage_factor(e, strain);
    }
}

/// Idle cores that a running velocity may borrow, a step at a time, to
/// update its columns and links on two threads (when fewer velocities are
/// left than threads).
#[derive(Debug, Default)]
pub struct Cores {
    free: AtomicUsize,
}

/// A borrowed core, returned when dropped.
pub struct CoreLease<'a>(&'a Cores);

impl Drop for CoreLease<'_> {
    fn drop(&mut self) {
        self.0.free.fetch_add(1, Ordering::AcqRel);
    }
}

impl Cores {
    /// A pool of `free` idle cores.
    pub fn new(free: usize) -> Cores {
        Cores {
            free: AtomicUsize::new(free),
        }
    }

    /// Borrows an idle core if there is one.
    pub fn take(&self) -> Option<CoreLease<'_>> {
        self.free
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |f| f.checked_sub(1))
            .ok()
            .map(|_| CoreLease(self))
    }

    fn release(&self) {
        self.free.fetch_add(1, Ordering::AcqRel);
    }
}

/// Runs the penetration and then the friction module at one velocity, on
/// the calling thread.
pub fn run_velocity(
    profile: &PreparedProfile,
    material: &Material,
    s: &ChainSettings,
    c: &Conditions,
    control: &Control<'_>,
    on_step: &mut dyn FnMut(Stage, usize, usize),
) -> Result<VelocityResult, ChainError> {
    run_velocity_on(profile, material, s, c, control, on_step, &Cores::default())
}

/// [`run_velocity`], borrowing idle `cores` for the arm updates when there are any.
pub fn run_velocity_on(
    profile: &PreparedProfile,
    material: &Material,
    s: &ChainSettings,
    c: &Conditions,
    control: &Control<'_>,
    on_step: &mut dyn FnMut(Stage, usize, usize),
    cores: &Cores,
) -> Result<VelocityResult, ChainError> {
    validate(
        profile,
        material,
        s,
        c.temperature_k,
        c.pressure_pa,
        &[c.velocity_m_s],
    )?;
    let v = c.velocity_m_s;
    let model = ChainModel::new(material, s);
    let n = model.n;
    let l = s.contact_length_m();
    let f_n = c.pressure_pa * l;
    let ga = GenAlpha::new(s.rho_inf);
    let (pen_steps, n_s) = step_counts(material, s, v);
    let strain = s.strain && material.kraus().is_some();
    let maxit = s.max_active_set_iterations;

    let shift = s.slide_m / n_s as f64;
    let road = Road::new(
        profile,
        s.offset_m,
        l + s.slide_m,
        shift,
        s.spacing_m,
        s.periodic,
    )?;
    let mut w = vec![0.0; n];
    road.fill(0, &mut w);

    // Penetration (MODEL.md 4): touch the highest peak, ramp the load.
    let w_max = w.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mut chain = Chain::new(&model, w_max, c.temperature_k);
    chain.set_road(&model, &w);
    let thermal = Thermal::new(&model, s, c);
    let t_load = s.loading_time_s.unwrap_or(l / v);
    let dt_p = t_load / pen_steps as f64;
    let mut table = ArmTable::new(&model, c.temperature_k, dt_p, usize::MAX);
    chain.relayout(&model, table.fast());
    table.ensure(0, &model);
    chain.refresh_history(&model, &table);
    let mut scales = vec![1.0; n];
    let mut history = Vec::with_capacity(pen_steps.min(10_000));
    let hist_every = pen_steps.div_ceil(1000).max(1);
    let mut max_it_p = 0;
    for k in 1..=pen_steps {
        if k.is_multiple_of(Control::CHECK_EVERY) && control.cancelled() {
            return Err(ChainError::Cancelled);
        }
        let force = f_n * k as f64 / pen_steps as f64;
        let lease = cores.take();
        let out = chain
            .step(
                &model,
                &table,
                &w,
                RimDrive::Load(force),
                dt_p,
                &ga,
                maxit,
                lease.is_some(),
            )
            .map_err(|e| fail(v, super::Stage::Penetration, k as f64 * dt_p, e))?;
        drop(lease);
        max_it_p = max_it_p.max(out.iterations);
        thermal.apply(&mut chain, &model, &mut table, dt_p);
        if strain {
            strain_scales(
                &model,
                true,
                chain.u.iter().map(|u| u.abs() / model.l0_m),
                &mut scales,
            );
            chain.rescale_and_refresh(&model, &table, &scales);
        }
        if k.is_multiple_of(hist_every) || k == pen_steps {
            let depth = w_max - chain.y.iter().cloned().fold(f64::INFINITY, f64::min);
            history.push((k as f64 * dt_p, k as f64 / pen_steps as f64, depth));
        }
        on_step(super::Stage::Penetration, k, pen_steps + n_s);
    }
    let penetration = penetration_result(&chain, w_max, s, t_load, pen_steps, history, max_it_p);

    // Friction (MODEL.md 5): the texture slides under the loaded rubber.
    let dt = s.slide_m / (n_s as f64 * v);
    // The friction step is the shorter: its pure dampers are among the
    // penetration's, whose lumped forces carry over.
    let mut table = ArmTable::new(&model, c.temperature_k, dt, chain.fast);
    chain.relayout(&model, table.fast());
    for j in 0..n {
        table.ensure(chain.bin_col[j], &model);
    }
    for j in 0..n.saturating_sub(1) {
        table.ensure(chain.bin_link[j], &model);
    }
    chain.refresh_history(&model, &table);
    let drive = match s.rim {
        RimControl::Load => RimDrive::Load(f_n),
        RimControl::Displacement => RimDrive::Position(chain.rim),
    };
    let ends: Vec<usize> = (1..=s.windows)
        .map(|k| ((k * n_s) as f64 / s.windows as f64 + 0.5).floor() as usize)
        .collect();
    chain.reset_range();
    let mut windows = Vec::with_capacity(s.windows);
    let mut energy_before = chain.stored_energy(&model);
    let mut softening = 0.0;
    let (mut diss, mut road_work, mut load_work, mut fn_sum) = (0.0, 0.0, 0.0, 0.0);
    let mut window_start = 0usize;
    let mut total_diss = 0.0;
    let (mut max_it, mut it_sum) = (0usize, 0usize);
    for step in 1..=n_s {
        if step.is_multiple_of(Control::CHECK_EVERY) && control.cancelled() {
            return Err(ChainError::Cancelled);
        }
        road.fill(step, &mut w);
        let lease = cores.take();
        let out = chain
            .step(&model, &table, &w, drive, dt, &ga, maxit, lease.is_some())
            .map_err(|e| fail(v, super::Stage::Friction, step as f64 * dt, e))?;
        drop(lease);
        max_it = max_it.max(out.iterations);
        it_sum += out.iterations;
        thermal.apply(&mut chain, &model, &mut table, dt);
        diss += out.dissipation;
        road_work += out.road_work;
        load_work += out.load_work;
        fn_sum += chain.rim_force;
        on_step(super::Stage::Friction, pen_steps + step, pen_steps + n_s);
        if ends.get(windows.len()) == Some(&step) {
            let steps_in = step - window_start;
            let duration = steps_in as f64 * dt;
            let energy_end = chain.stored_energy(&model);
            let normal = match s.rim {
                RimControl::Load => f_n,
                RimControl::Displacement => fn_sum / steps_in as f64,
            };
            let stored_change = energy_end - energy_before;
            let input = road_work + load_work;
            let residual = input - diss - stored_change - softening;
            let t_max = chain.temp.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            windows.push(Window {
                t_end_s: step as f64 * dt,
                duration_s: duration,
                mu_energy: diss / (normal * v * duration),
                mu_work: road_work / (normal * v * duration),
                dissipation_j: diss,
                road_work_j: road_work,
                load_work_j: load_work,
                stored_change_j: stored_change,
                softening_j: softening,
                residual_j: residual,
                residual_rel: if input.abs() > 0.0 {
                    residual / input
                } else {
                    0.0
                },
                normal_force_n: normal,
                temperature_rise_max_k: t_max - c.temperature_k,
            });
            total_diss += diss;
            window_start = step;
            diss = 0.0;
            road_work = 0.0;
            load_work = 0.0;
            fn_sum = 0.0;
            energy_before = energy_end;
            softening = 0.0;
            if strain && step < n_s {
                // The next window's springs follow this window's dynamic strain amplitude.
                strain_scales(
                    &model,
                    true,
                    chain
                        .u_max
                        .iter()
                        .zip(&chain.u_min)
                        .map(|(a, b)| (a - b) / (2.0 * model.l0_m)),
                    &mut scales,
                );
                let jump = chain.rescale(&model, &scales, true);
                chain.refresh_history(&model, &table);
                // The balance stays referred to the stored energy before the
                // jump: input = D + (E_end - E_before_jump) + softening.
                softening = -jump;
                chain.reset_range();
            }
        }
    }
    let friction = friction_result(
        &chain, &model, c, windows, total_diss, n_s, dt, max_it, it_sum,
    );
    Ok(VelocityResult {
        velocity_m_s: v,
        penetration,
        friction,
    })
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
    }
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

/// Runs every velocity (in parallel on `threads` threads, each velocity on
/// one), returning results in the order of `velocities_m_s`. The numbers do
/// not depend on the thread count: each velocity is computed alone.
#[allow(clippy::too_many_arguments)]
pub fn run_velocities(
    profile: &PreparedProfile,
    material: &Material,
    s: &ChainSettings,
    temperature_k: f64,
    pressure_pa: f64,
    velocities_m_s: &[f64],
    threads: usize,
    control: &Control<'_>,
) -> Result<Vec<VelocityResult>, ChainError> {
    validate(
        profile,
        material,
        s,
        temperature_k,
        pressure_pa,
        velocities_m_s,
    )?;
    let nv = velocities_m_s.len();
    // Longest first (the arms a velocity lumps make its steps cheaper), so
    // the velocity left running alone at the end is a short one.
    let cost = |v: f64| {
        let (pen, fr) = step_counts(material, s, v);
        let dt = s.slide_m / (fr as f64 * v);
        let model = ChainModel::new(
            material,
            &ChainSettings {
                elements: 1,
                ..s.clone()
            },
        );
        let arms = model.arms() - model.fast_arms(temperature_k, dt);
        (pen + fr) as f64 * (arms as f64 + 8.0)
    };
    let mut order: Vec<usize> = (0..nv).collect();
    let costs: Vec<f64> = velocities_m_s.iter().map(|&v| cost(v)).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]));
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<VelocityResult, ChainError>>>> =
        Mutex::new(vec![None; nv]);
    let done: Vec<AtomicUsize> = (0..nv).map(|_| AtomicUsize::new(0)).collect();
    let totals: Vec<usize> = velocities_m_s
        .iter()
        .map(|&v| {
            let (a, b) = step_counts(material, s, v);
            a + b
        })
        .collect();
    let grand_total: usize = totals.iter().sum();
    let stop = AtomicBool::new(false);
    let threads = threads.max(1);
    let workers = threads.min(nv);
    // Threads beyond the velocities, and workers that run out of velocities,
    // lend their core to the velocities still running.
    let cores = Cores::new(threads - workers);
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= nv || stop.load(Ordering::Relaxed) {
                    cores.release();
                    break;
                }
                let i = order[k];
                let v = velocities_m_s[i];
                let cond = Conditions {
                    velocity_m_s: v,
                    temperature_k,
                    pressure_pa,
                };
                let mut on_step = |stage: Stage, k: usize, _total: usize| {
                    if k.is_multiple_of(Control::CHECK_EVERY) {
                        done[i].store(k, Ordering::Relaxed);
                        if let Some(p) = control.progress {
                            let sum: usize = done.iter().map(|d| d.load(Ordering::Relaxed)).sum();
                            p(super::Progress {
                                fraction: sum as f64 / grand_total as f64,
                                stage,
                                velocity_m_s: v,
                            });
                        }
                    }
                };
                let r = run_velocity_on(profile, material, s, &cond, control, &mut on_step, &cores);
                done[i].store(totals[i], Ordering::Relaxed);
                if r.is_err() {
                    // One failure ends the job: do not start more velocities.
                    stop.store(true, Ordering::Relaxed);
                }
                results
                    .lock()
                    .expect("no worker panics while holding the lock")[i] = Some(r);
            });
        }
    });
    let results = results.into_inner().expect("workers finished");
    // Report the first failure in velocity order, so the error is
    // reproducible too; velocities a failure kept from starting come after.
    if let Some(e) = results.iter().flatten().find_map(|r| r.as_ref().err()) {
        return Err(e.clone());
    }
    let mut out = Vec::with_capacity(nv);
    for r in results {
        match r {
            Some(Ok(v)) => out.push(v),
            Some(Err(e)) => return Err(e),
            None => return Err(ChainError::Cancelled),
        }
    }
    Ok(out)
}
