//! The ERE chain (MODEL.md 3-5): the paper's multi-body system of elementary
//! rubber elements, pressed into the texture (penetration module) and slid
//! over it (friction module). One file per concern, in MODEL.md's order:
//!
//! - [`model`]: spring, damper and mass constants from a material (3);
//! - [`arm`]: the exact exponential arm update and its dissipation (3);
//! - [`table`]: the arm coefficients by temperature bin for a step size;
//! - [`state`]: the chain's state and its operations between steps;
//! - [`step`]: one step: the structured solve and the arm update;
//! - [`tridiag`]: the bordered tridiagonal solve of a step;
//! - [`passes`]: the fused arm passes of a step;
//! - [`integrator`]: generalized-alpha for the node masses;
//! - [`thermal`]: the flash-layer temperature of each ERE;
//! - [`road`]: the texture under the chain;
//! - [`penetration`] (4) and [`friction`] (5): the two modules;
//! - [`run`]: validation, one velocity, and the parallel run over velocities;
//! - [`full`]: the same step as one assembled sparse system (faer), the
//!   general method the structured step is proven against.

// The chain's arrays are index-parallel (node j, link j, arm block j): loops
// over indices say that more plainly than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod arm;
mod friction;
pub mod full;
pub mod helper;
pub mod integrator;
pub mod model;
mod passes;
mod penetration;
pub mod road;
pub mod run;
pub mod state;
pub mod step;
pub mod table;
mod thermal;
mod tridiag;

pub use run::{run_velocities, run_velocity, Control, Progress, Stage};

use serde::{Deserialize, Serialize};

/// How the rim is driven.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum RimControl {
    /// Massless rim under the normal load F_N (the paper's, default).
    Load,
    /// Rim held at its penetration-end height during friction; mu is then
    /// referred to the window's mean normal force.
    Displacement,
}

/// Every model setting of MODEL.md 7, SI units, with the MODEL defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChainSettings {
    /// Number of EREs N (30,000).
    pub elements: usize,
    /// ERE spacing dx, m (3.3 um).
    pub spacing_m: f64,
    /// Tread height L0, m (10 mm).
    pub tread_height_m: f64,
    /// Coupling length l_c, m (0.1 mm).
    pub coupling_length_m: f64,
    /// Road (stone) modulus E_road, Pa (30 GPa).
    pub road_modulus_pa: f64,
    /// Sliding distance S, m (10 mm).
    pub slide_m: f64,
    /// Report windows (24).
    pub windows: usize,
    /// Penetration load steps (200).
    pub penetration_steps: usize,
    /// Friction steps per ERE spacing (2).
    pub substeps: usize,
    /// Contact window offset x0 from the crop start, m (0).
    pub offset_m: f64,
    /// Loading time of the penetration module, s (`None`: L / v).
    pub loading_time_s: Option<f64>,
    /// Per-ERE temperature with WLF-shifted relaxation times (on).
    pub thermal: bool,
    /// Flash-layer thickness d_h, m (`None`: sqrt(kappa t_c / (rho c_p)), t_c = L / v).
    pub thermal_layer_m: Option<f64>,
    /// Kraus strain softening of the springs, when the material has Kraus parameters (on).
    pub strain: bool,
    /// Node masses and generalized-alpha integration (off: quasi-static).
    pub inertia: bool,
    /// Factor on the node mass rho dx b L0 / 3 (1; smaller values approach the quasi-static limit).
    pub mass_scale: f64,
    /// Generalized-alpha spectral radius rho_inf (0.8).
    pub rho_inf: f64,
    /// Rim control (load).
    pub rim: RimControl,
    /// Wrap the profile periodically instead of requiring x0 + L + S of it (off).
    pub periodic: bool,
    /// Most active-set iterations per step (100).
    pub max_active_set_iterations: usize,
    /// Most points of the stored deformed shape (2,000; `usize::MAX` keeps every ERE).
    pub shape_points: usize,
    /// Lump the arms too slow to move in the run (on): every arm whose
    /// reference relaxation time exceeds the reduced time since rest by
    /// 1 / [`arm::SLOW_XI`], its force then off by at most 4.5e-6 of
    /// c_i max|u| (the arms get their state back as heating shortens them).
    pub lump_slow_arms: bool,
    /// Least EREs at which a velocity borrows an idle core for its link
    /// passes (3,000), run on a helper thread kept for the velocity
    /// ([`helper::Helper`]). Measured on a 2-core EPYC, one velocity at
    /// 3 m/s with the core against without: N = 3,000 0.71 s against
    /// 0.86 s, N = 10,000 2.05 s against 2.50 s; N = 1,000 gained nothing
    /// (0.39 s both).
    pub lend_min_elements: usize,
}

impl Default for ChainSettings {
    fn default() -> Self {
        ChainSettings {
            elements: 30_000,
            spacing_m: 3.3e-6,
            tread_height_m: 0.01,
            coupling_length_m: 1e-4,
            road_modulus_pa: 30e9,
            slide_m: 0.01,
            windows: 24,
            penetration_steps: 200,
            substeps: 2,
            offset_m: 0.0,
            loading_time_s: None,
            thermal: true,
            thermal_layer_m: None,
            strain: true,
            inertia: false,
            mass_scale: 1.0,
            rho_inf: 0.8,
            rim: RimControl::Load,
            periodic: false,
            max_active_set_iterations: 100,
            shape_points: run::SHAPE_POINTS,
            lump_slow_arms: true,
            lend_min_elements: 3_000,
        }
    }
}

impl ChainSettings {
    /// The time one velocity's run lasts, s: the penetration's loading
    /// (L / v unless set) and the slide S / v.
    pub fn run_duration_s(&self, velocity_m_s: f64) -> f64 {
        let t_load = self
            .loading_time_s
            .unwrap_or(self.contact_length_m() / velocity_m_s);
        t_load + self.slide_m / velocity_m_s
    }

    /// Contact length L = N dx, m.
    pub fn contact_length_m(&self) -> f64 {
        self.elements as f64 * self.spacing_m
    }

    /// Friction steps n_s = ceil(S / dx - 1e-9) x substeps (without the inertia limit).
    pub fn friction_steps(&self) -> usize {
        ((self.slide_m / self.spacing_m - 1e-9).ceil() as usize).max(1) * self.substeps
    }
}

/// The conditions of one run: SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Conditions {
    /// Sliding velocity, m/s.
    pub velocity_m_s: f64,
    /// Start temperature T0 of the rubber, K.
    pub temperature_k: f64,
    /// Nominal pressure sigma0, Pa.
    pub pressure_pa: f64,
}

/// The chain layer's one error type.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChainError {
    /// A setting or condition out of its range; `field` names it as the API spells it.
    #[error("{field}: {message}")]
    Invalid {
        /// The setting.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The cropped profile is shorter than x0 + L + S.
    #[error("the profile is {available_mm:.3} mm long after cropping; this job needs {needed_mm:.3} mm (offset + contact length + sliding distance), or set periodic")]
    ProfileTooShort {
        /// Length needed, mm.
        needed_mm: f64,
        /// Length available, mm.
        available_mm: f64,
    },
    /// The solver failed at a velocity and time.
    #[error(
        "solver failed at {velocity_m_s} m/s in the {stage} module at t = {time_s:.6e} s: {reason}"
    )]
    Diverged {
        /// Velocity, m/s.
        velocity_m_s: f64,
        /// Module.
        stage: Stage,
        /// Simulated time, s.
        time_s: f64,
        /// What happened.
        reason: String,
    },
    /// An ERE's flash temperature left the rubber's range during the run.
    #[error(
        "at {velocity_m_s} m/s in the {stage} module at t = {time_s:.6e} s the flash temperature reached {temperature_c:.1} degC, above this material's range (at most {max_c} degC); lower the pressure or the velocity, or give the material's temperature_range_c"
    )]
    TooHot {
        /// Velocity, m/s.
        velocity_m_s: f64,
        /// Module.
        stage: Stage,
        /// Simulated time, s.
        time_s: f64,
        /// The temperature reached, degC.
        temperature_c: f64,
        /// The range's upper end, degC.
        max_c: f64,
    },
    /// The run was cancelled through its [`Control`].
    #[error("cancelled")]
    Cancelled,
    /// The material or temperature is unusable.
    #[error(transparent)]
    Material(#[from] crate::material::MaterialError),
}

pub(crate) fn invalid(field: &str, message: impl Into<String>) -> ChainError {
    ChainError::Invalid {
        field: field.to_string(),
        message: message.into(),
    }
}

/// The end state of the penetration module (MODEL.md 4). Lengths in m.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PenetrationResult {
    /// max_j w_j - min_j y_j: how deep the rubber reaches below the highest peak, m.
    pub depth_m: f64,
    /// mean_j (y_j - w_j), m.
    pub mean_separation_m: f64,
    /// Fraction of EREs in contact.
    pub contact_ratio: f64,
    /// Mean column compression u_j = y_j - R + L0, m.
    pub mean_compression_m: f64,
    /// Loading time, s.
    pub loading_time_s: f64,
    /// Steps taken.
    pub steps: usize,
    /// Positions of the shape samples from the window start, m.
    pub shape_x_m: Vec<f64>,
    /// Deformed rubber heights y_j at those positions, m (texture frame).
    pub shape_y_m: Vec<f64>,
    /// Texture heights w_j there, m.
    pub shape_w_m: Vec<f64>,
    /// Depth history: (time s, load fraction, depth m).
    pub history: Vec<(f64, f64, f64)>,
    /// Most active-set iterations in a step.
    pub max_iterations: usize,
    /// The module's energy balance over the loading.
    pub balance: Balance,
}

/// An energy balance (MODEL.md 5): road work + load work = dissipation +
/// change of stored energy + softening work + residual; J per b = 1 m.
/// Each term is the signed total over its span of steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Balance {
    /// Work of the road on the rubber.
    pub road_work_j: f64,
    /// Work of the rim load.
    pub load_work_j: f64,
    /// Arm dissipation (columns and links).
    pub dissipation_j: f64,
    /// Change of stored energy (springs, contact, kinetic), end minus start.
    pub stored_change_j: f64,
    /// Work released by Kraus softening (MODEL.md 2.3).
    pub softening_j: f64,
    /// The residual: road + load - dissipation - stored change - softening.
    pub residual_j: f64,
    /// The energy turnover T = (|road| + |load| + D + |stored change| +
    /// |softening|) / 2: what the sources supply and the sinks take.
    pub turnover_j: f64,
    /// Residual over turnover (0 when nothing turned over).
    pub residual_rel: f64,
}

impl Balance {
    /// The balance of these signed totals, J.
    pub fn new(
        road_work_j: f64,
        load_work_j: f64,
        dissipation_j: f64,
        stored_change_j: f64,
        softening_j: f64,
    ) -> Balance {
        let residual_j = road_work_j + load_work_j - dissipation_j - stored_change_j - softening_j;
        let turnover_j = 0.5
            * (road_work_j.abs()
                + load_work_j.abs()
                + dissipation_j
                + stored_change_j.abs()
                + softening_j.abs());
        Balance {
            road_work_j,
            load_work_j,
            dissipation_j,
            stored_change_j,
            softening_j,
            residual_j,
            turnover_j,
            residual_rel: if turnover_j > 0.0 {
                residual_j / turnover_j
            } else {
                0.0
            },
        }
    }
}

/// One report window of the friction module (MODEL.md 5). Energies in J per m width.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Window {
    /// End time of the window from the friction start, s.
    pub t_end_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// mu from dissipation: D / (F_N v t).
    pub mu_energy: f64,
    /// mu from the road's work: the mean horizontal contact force over F_N.
    pub mu_work: f64,
    /// Arm dissipation (columns and links).
    pub dissipation_j: f64,
    /// Work of the road on the rubber.
    pub road_work_j: f64,
    /// Work of the rim load.
    pub load_work_j: f64,
    /// Change of stored energy (springs, contact, kinetic) over the window.
    pub stored_change_j: f64,
    /// Work released by Kraus softening over the window (its ramp).
    pub softening_j: f64,
    /// Residual: road + load work - dissipation - stored change - softening.
    pub residual_j: f64,
    /// The window's energy turnover (see [`Balance::turnover_j`]).
    pub turnover_j: f64,
    /// Residual over the window's turnover.
    pub residual_rel: f64,
    /// The residual in friction units, R / (F_N v t_window): the bound it
    /// puts on mu.
    pub residual_mu: f64,
    /// Mean normal force over the window, N.
    pub normal_force_n: f64,
    /// Highest ERE temperature rise at the window's end, K.
    pub temperature_rise_max_k: f64,
}

/// The friction module's result (MODEL.md 5).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrictionResult {
    /// The report windows.
    pub windows: Vec<Window>,
    /// Equilibrium mu: mean of mu_energy over the second half of the windows.
    pub mu: f64,
    /// Sample standard deviation of those windows' mu.
    pub mu_std: f64,
    /// Smallest of them.
    pub mu_min: f64,
    /// Largest of them.
    pub mu_max: f64,
    /// Mean of mu_work over the second half.
    pub mu_work: f64,
    /// Dissipated energy over the slide, J per m width.
    pub dissipated_energy_j: f64,
    /// Highest temperature rise at the end, K.
    pub temperature_rise_max_k: f64,
    /// Mean temperature rise at the end, K.
    pub temperature_rise_mean_k: f64,
    /// Mean dynamic strain amplitude of the last window.
    pub strain_amplitude_mean: f64,
    /// Largest dynamic strain amplitude of the last window.
    pub strain_amplitude_max: f64,
    /// Mean Kraus storage factor at the end.
    pub storage_factor_mean: f64,
    /// Largest |residual_rel| of the windows: residual over turnover.
    pub energy_residual_max_rel: f64,
    /// Steps, step size.
    pub steps: usize,
    /// Step size, s.
    pub dt_s: f64,
    /// Most active-set iterations in a step.
    pub max_iterations: usize,
    /// Mean active-set iterations per step.
    pub mean_iterations: f64,
}

/// Penetration then friction at one velocity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VelocityResult {
    /// Velocity, m/s.
    pub velocity_m_s: f64,
    /// The penetration module's result.
    pub penetration: PenetrationResult,
    /// The friction module's result.
    pub friction: FrictionResult,
}

#[cfg(test)]
mod tests;
