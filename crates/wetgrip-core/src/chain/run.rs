//! A run: every setting validated, then per velocity the penetration
//! module and the friction module from its end state (MODEL.md 4, 5, 7),
//! and the parallel run over velocities.

use super::helper::Helper;
use super::integrator::GenAlpha;
use super::model::ChainModel;
use super::road::Road;
use super::state::Chain;
use super::step::{RimDrive, StepFailure, StepOutcome, StepParams};
use super::table::ArmTable;
use super::thermal::Thermal;
use super::{friction, penetration};
use super::{invalid, ChainError, ChainSettings, Conditions, VelocityResult};
use crate::material::Material;
use crate::texture::PreparedProfile;
use std::cell::RefCell;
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

/// Cooperative control of a run: a cancellation flag checked before every
/// step (one relaxed load against a step of 30 us or more: a dismissal
/// stops even a million-ERE run, 40 ms a step, within one step), and a
/// progress callback every [`Control::CHECK_EVERY`] steps.
#[derive(Clone, Copy, Default)]
pub struct Control<'a> {
    /// Set to stop the run; it then ends with [`ChainError::Cancelled`].
    pub cancel: Option<&'a AtomicBool>,
    /// Called with the progress, from the worker threads.
    pub progress: Option<&'a (dyn Fn(Progress) + Sync)>,
}

impl Control<'_> {
    /// Steps between progress reports.
    pub const CHECK_EVERY: usize = 64;

    pub(super) fn cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
    }
}

/// Physical and numerical ranges of the settings, in the API's units: what
/// a tyre on a road can be, and what the solver's counters can hold. Every
/// refusal names the field, its allowed range and the value given, in the
/// field's own unit.
pub mod ranges {
    /// Nominal pressure, MPa: a car tyre is about 0.2, a truck's 0.8.
    pub const PRESSURE_MPA: (f64, f64) = (1e-3, 2.0);
    /// Sliding velocity, m/s.
    pub const VELOCITY_M_S: (f64, f64) = (1e-4, 100.0);
    /// ERE spacing, um.
    pub const SPACING_UM: (f64, f64) = (0.1, 1000.0);
    /// Tread height L0, mm.
    pub const TREAD_HEIGHT_MM: (f64, f64) = (0.01, 100.0);
    /// Coupling length l_c, mm.
    pub const COUPLING_LENGTH_MM: (f64, f64) = (0.0, 100.0);
    /// Road modulus, GPa.
    pub const ROAD_MODULUS_GPA: (f64, f64) = (1e-3, 1e3);
    /// Sliding distance S, mm.
    pub const SLIDE_MM: (f64, f64) = (1e-4, 1e4);
    /// Contact window offset, mm (a kilometre of survey line is 1e6).
    pub const OFFSET_MM: (f64, f64) = (0.0, 1e8);
    /// Penetration loading time, s.
    /// (quasi-static loading slower than the longest relaxation time is a
    /// test of MODEL.md 8: 1e12 s).
    pub const LOADING_TIME_S: (f64, f64) = (1e-9, 1e15);
    /// Flash layer thickness, mm.
    pub const THERMAL_LAYER_MM: (f64, f64) = (1e-6, 100.0);
    /// Factor on the node mass.
    pub const MASS_SCALE: (f64, f64) = (1e-12, 1e6);
    /// Steps of one velocity's run (penetration plus friction, after the
    /// inertia limit): counted in f64 first, so no counter can wrap.
    pub const STEPS: f64 = 1e9;
    /// Report windows (each is a row of the result: MODEL.md's default is 24).
    pub const WINDOWS: usize = 10_000;
}

fn in_range(field: &str, v: f64, (lo, hi): (f64, f64), unit: &str) -> Result<(), ChainError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be from {lo} to {hi} {unit}, got {v} {unit}"),
        ))
    }
}

/// Checks every setting and condition before any work (MODEL.md 7 ranges,
/// [`ranges`]); the messages are in the API's units.
pub fn validate(
    profile: &PreparedProfile,
    material: &Material,
    s: &ChainSettings,
    temperature_k: f64,
    pressure_pa: f64,
    velocities_m_s: &[f64],
) -> Result<(), ChainError> {
    if s.elements < 1 || s.elements > 10_000_000 {
        return Err(invalid(
            "elements",
            format!("must be 1 to 10,000,000, got {}", s.elements),
        ));
    }
    in_range("spacing_um", s.spacing_m * 1e6, ranges::SPACING_UM, "um")?;
    in_range(
        "tread_height_mm",
        s.tread_height_m * 1e3,
        ranges::TREAD_HEIGHT_MM,
        "mm",
    )?;
    in_range(
        "coupling_length_mm",
        s.coupling_length_m * 1e3,
        ranges::COUPLING_LENGTH_MM,
        "mm",
    )?;
    in_range(
        "road_modulus_gpa",
        s.road_modulus_pa / 1e9,
        ranges::ROAD_MODULUS_GPA,
        "GPa",
    )?;
    in_range("slide_mm", s.slide_m * 1e3, ranges::SLIDE_MM, "mm")?;
    if s.substeps < 1 || s.substeps > 1000 {
        return Err(invalid(
            "substeps",
            format!("must be 1 to 1000, got {}", s.substeps),
        ));
    }
    if s.penetration_steps < 1 || s.penetration_steps > 1_000_000 {
        return Err(invalid(
            "penetration_steps",
            format!("must be 1 to 1,000,000, got {}", s.penetration_steps),
        ));
    }
    in_range(
        "profile_offset_mm",
        s.offset_m * 1e3,
        ranges::OFFSET_MM,
        "mm",
    )?;
    if let Some(t) = s.loading_time_s {
        in_range("loading_time_s", t, ranges::LOADING_TIME_S, "s")?;
    }
    if let Some(d) = s.thermal_layer_m {
        in_range("thermal_layer_mm", d * 1e3, ranges::THERMAL_LAYER_MM, "mm")?;
    }
    in_range("mass_scale", s.mass_scale, ranges::MASS_SCALE, "")?;
    if !(0.0..=1.0).contains(&s.rho_inf) {
        return Err(invalid(
            "rho_inf",
            format!("must be from 0 to 1, got {}", s.rho_inf),
        ));
    }
    if s.max_active_set_iterations < 1 {
        return Err(invalid("max_active_set_iterations", "must be at least 1"));
    }
    in_range(
        "pressure_mpa",
        pressure_pa / 1e6,
        ranges::PRESSURE_MPA,
        "MPa",
    )?;
    if !temperature_k.is_finite() {
        return Err(invalid("temperature_c", "must be a finite number"));
    }
    material.check_temperature_range(temperature_k, temperature_k)?;
    material.check_rubber_range("temperature_c", temperature_k)?;
    if velocities_m_s.is_empty() {
        return Err(invalid("velocities_m_s", "give at least one velocity"));
    }
    for (i, v) in velocities_m_s.iter().enumerate() {
        in_range(
            &format!("velocities_m_s[{i}]"),
            *v,
            ranges::VELOCITY_M_S,
            "m/s",
        )?;
    }
    // Counted in f64 before any usize: a slide of 1e16 mm must not wrap.
    let cells = (s.slide_m / s.spacing_m).ceil();
    let friction = cells * s.substeps as f64;
    if friction > ranges::STEPS {
        return Err(invalid(
            "slide_mm",
            format!(
                "needs {friction:.3e} friction steps (slide / spacing x substeps), above the limit of {:.0e}; shorten the slide or coarsen the spacing",
                ranges::STEPS
            ),
        ));
    }
    if s.windows < 1 || s.windows > s.friction_steps().min(ranges::WINDOWS) {
        return Err(invalid(
            "windows",
            format!(
                "must be 1 to {} (the number of friction steps, at most {}), got {}",
                s.friction_steps().min(ranges::WINDOWS),
                ranges::WINDOWS,
                s.windows
            ),
        ));
    }
    let needed = s.offset_m + s.contact_length_m() + s.slide_m;
    if !s.periodic && needed > profile.length_m() * (1.0 + 1e-12) + 1e-12 {
        return Err(ChainError::ProfileTooShort {
            needed_mm: needed * 1e3,
            available_mm: profile.length_m() * 1e3,
        });
    }
    for &v in velocities_m_s {
        let (pen, fr) = step_counts_f64(material, s, v);
        if pen + fr > ranges::STEPS {
            return Err(invalid(
                "velocities_m_s",
                format!(
                    "the run at {v} m/s needs {:.3e} steps (the inertia limit dt <= 0.2 / w_max), above the limit of {:.0e}; turn inertia off or shorten the slide",
                    pen + fr,
                    ranges::STEPS
                ),
            ));
        }
    }
    // How much work is the operator's limit (crate::job::check_limits).
    Ok(())
}

/// The work of a run over `velocities_m_s`: EREs x arms x steps, summed
/// (the unit the limits count; about 1 ns each on one core).
pub fn work(material: &Material, s: &ChainSettings, velocities_m_s: &[f64]) -> f64 {
    let arms = material
        .terms()
        .iter()
        .filter(|t| t.e_pa > 0.0)
        .count()
        .max(1) as f64;
    velocities_m_s
        .iter()
        .map(|&v| {
            let (pen, fr) = step_counts_f64(material, s, v);
            s.elements as f64 * arms * (pen + fr)
        })
        .sum()
}

/// [`step_counts`] in f64, for limits: never wraps.
pub(crate) fn step_counts_f64(material: &Material, s: &ChainSettings, v: f64) -> (f64, f64) {
    let cells = (s.slide_m / s.spacing_m - 1e-9).ceil().max(1.0);
    if !s.inertia {
        return (s.penetration_steps as f64, cells * s.substeps as f64);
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
    let pen = (s.penetration_steps as f64).max((t_load / dt_max).ceil());
    let sub = (s.substeps as f64).max(((s.spacing_m / v) / dt_max).ceil());
    (pen, cells * sub)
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

/// The error of a flash temperature `t` that left the rubber's range.
pub(super) fn too_hot(
    v: &Velocity<'_>,
    stage: Stage,
    time_s: f64,
    t: super::thermal::TooHot,
) -> ChainError {
    use crate::material::KELVIN_OFFSET;
    ChainError::TooHot {
        velocity_m_s: v.c.velocity_m_s,
        stage,
        time_s,
        temperature_c: t.0 - KELVIN_OFFSET,
        max_c: v.model.material.temperature_range_k().1 - KELVIN_OFFSET,
    }
}

pub(super) fn fail(v: f64, stage: Stage, t: f64, e: StepFailure) -> ChainError {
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

/// What both modules of one velocity share.
pub(super) struct Velocity<'a> {
    /// The chain's constants.
    pub(super) model: ChainModel,
    /// The settings.
    pub(super) s: &'a ChainSettings,
    /// Velocity, temperature and pressure.
    pub(super) c: &'a Conditions,
    /// Generalized-alpha parameters (inertia only).
    pub(super) integrator: GenAlpha,
    /// The texture under the chain over the whole slide.
    pub(super) road: Road,
    /// The temperature model.
    pub(super) thermal: Thermal,
    /// Whether the springs follow Kraus softening.
    pub(super) strain: bool,
    /// Penetration load steps.
    pub(super) pen_steps: usize,
    /// Friction steps.
    pub(super) friction_steps: usize,
    /// The normal load F_N, N.
    pub(super) f_n: f64,
    /// Cancellation and progress.
    pub(super) control: &'a Control<'a>,
    /// Idle cores a step may borrow.
    pub(super) cores: &'a Cores,
    /// The core this velocity holds and the thread it runs on.
    pub(super) lent: RefCell<Lent<'a>>,
}

/// A velocity's borrowed core: the lease and the helper thread that works
/// on it. The helper is started with the first lease and kept, resting
/// (parked), while the velocity holds none.
#[derive(Default)]
pub(super) struct Lent<'a> {
    lease: Option<CoreLease<'a>>,
    helper: Option<Helper>,
    /// The helper thread could not be started: borrow no more cores.
    no_thread: bool,
    /// Whether the helper pays, measured while a core is held.
    probe: Probe,
}

/// Steps of a probe cycle: its first [`PROBE_STEPS`] run without the
/// helper, the next as many with it, and the rest as the faster did.
pub(super) const PROBE_CYCLE: u32 = 1024;
/// Steps run each way per probe cycle.
pub(super) const PROBE_STEPS: u32 = 32;
/// Of those, the first not timed: the link state moves between the two
/// cores' caches and the helper wakes.
pub(super) const PROBE_WARM: u32 = 8;

/// A lent core's gain depends on the host: on this 2-core machine a
/// velocity ran 17-26 % faster with it at some hours and 10-18 % slower
/// at others (the second virtual core shared or far away). The velocity
/// times its steps both ways now and then and uses the helper only while
/// it is the faster; the numbers are the same either way.
#[derive(Default)]
pub(super) struct Probe {
    /// Steps into the cycle.
    k: u32,
    /// The cycle's timed steps with and without the helper, s.
    with_s: f64,
    without_s: f64,
    /// The last cycle's verdict (before the first: not yet timed).
    skip_helper: bool,
}

impl Probe {
    /// Whether this step uses the helper.
    pub(super) fn use_helper(&self) -> bool {
        match self.k {
            k if k < PROBE_STEPS => false,
            k if k < 2 * PROBE_STEPS => true,
            _ => !self.skip_helper,
        }
    }

    /// Books a step of `seconds` that `with` the helper or without.
    pub(super) fn book(&mut self, with: bool, seconds: f64) {
        if self.k < 2 * PROBE_STEPS && self.k % PROBE_STEPS >= PROBE_WARM {
            if with {
                self.with_s += seconds;
            } else {
                self.without_s += seconds;
            }
        }
        self.k += 1;
        if self.k == 2 * PROBE_STEPS {
            self.skip_helper = self.with_s >= self.without_s;
            (self.with_s, self.without_s) = (0.0, 0.0);
        }
        if self.k == PROBE_CYCLE {
            self.k = 0;
        }
    }
}

impl Lent<'_> {
    /// Gives the core back (the helper rests at once, so the core is free).
    fn give_back(&mut self) {
        if self.lease.take().is_some() {
            if let Some(h) = &self.helper {
                h.rest();
            }
        }
    }
}

impl Velocity<'_> {
    /// One step of `chain` on `table`, on an idle core's helper thread too
    /// when there is one and the chain is long enough to gain by it
    /// ([`ChainSettings::lend_min_elements`]). The velocity keeps a core
    /// from step to step and gives it back at the next step's start when a
    /// lender waits for it ([`Cores::want_back`]).
    pub(super) fn step(
        &self,
        chain: &mut Chain,
        table: &ArmTable,
        w: &[f64],
        drive: RimDrive,
        dt_s: f64,
    ) -> Result<StepOutcome, StepFailure> {
        let mut lent = self.lent.borrow_mut();
        if self.model.n >= self.s.lend_min_elements && !lent.no_thread {
            if self.cores.is_wanted() {
                lent.give_back();
            }
            if lent.lease.is_none() {
                lent.lease = self.cores.take();
            }
            if lent.lease.is_some() && lent.helper.is_none() {
                // Without a thread to run on, the core goes back unused.
                lent.helper = Helper::new().ok();
                if lent.helper.is_none() {
                    lent.no_thread = true;
                    lent.give_back();
                }
            }
        }
        let held = match &*lent {
            Lent {
                lease: Some(_),
                helper: Some(h),
                ..
            } => Some(h),
            _ => None,
        };
        let with = held.is_some() && lent.probe.use_helper();
        let helper = held.filter(|_| with);
        if let (Some(h), false) = (held, with) {
            h.rest();
        }
        #[cfg(test)]
        // The state the step starts from, a pending ramp not applied: its
        // ratios scale the stored forces in f64 in the step, which a settled
        // copy would round to the stored precision.
        let before = STEP_HOOK
            .with(|h| h.get())
            .map(|hook| (hook, chain.clone()));
        let timed = held.is_some().then(std::time::Instant::now);
        let out = chain.step(
            &StepParams {
                model: &self.model,
                table,
                dt_s,
                integrator: self.integrator,
                max_iterations: self.s.max_active_set_iterations,
                helper,
            },
            w,
            drive,
        );
        if let Some(t) = timed {
            lent.probe.book(with, t.elapsed().as_secs_f64());
        }
        #[cfg(test)]
        if let (Some((hook, before)), Ok(_)) = (before, &out) {
            hook(&before, chain, &self.model, table);
        }
        out
    }
}

impl Velocity<'_> {
    /// Gives a borrowed core back, for the stretches without steps (a
    /// module's end): the next step borrows again if a core is free.
    pub(super) fn give_back_core(&self) {
        self.lent.borrow_mut().give_back();
    }

    /// Gives the chain's slow arms (fastest first) their state back where
    /// the next step would take the reduced time past [`super::arm::SLOW_XI`]
    /// of their relaxation time, moving the chain and `table` to the new
    /// layout (rare: at most once per arm and run).
    pub(super) fn keep_slow_lump(&self, chain: &mut Chain, table: &mut ArmTable) {
        if chain.slow() == 0 {
            return;
        }
        let model = &self.model;
        // The step adds the hottest bin's reduced step (Chain::step).
        let next = chain.reduced_time_s() + 2.0 * table.row(chain.bin_hot).slow_half_h;
        let slow = model.slow_arms(next, chain.slow());
        if slow == chain.slow() {
            return;
        }
        let bins: Vec<u32> = table.bins().collect();
        *table = ArmTable::with_slow(model, table.t0_k(), table.dt_s(), chain.fast(), slow);
        for b in bins {
            table.ensure(b, model);
        }
        chain.relayout(model, table);
        chain.refresh_history(model, table);
    }
}

/// A test's look at every step of a run on its thread: the chain before
/// the step (a pending ramp not applied) and after it, the model and the
/// step's table.
#[cfg(test)]
pub(super) type StepHook = fn(&Chain, &Chain, &ChainModel, &ArmTable);

#[cfg(test)]
thread_local! {
    /// The hook [`Velocity::step`] calls after each step, when set.
    pub(super) static STEP_HOOK: std::cell::Cell<Option<StepHook>> =
        const { std::cell::Cell::new(None) };
}

/// Default largest number of shape points stored (MODEL.md 4).
pub const SHAPE_POINTS: usize = 2000;

/// The Kraus storage factors s'_j (MODEL.md 2.3) of the one strain measure,
/// the half range of each column's compression since the chain's range was
/// last reset: eps_j = (max u_j - min u_j) / (2 L0).
pub(super) fn strain_scales(model: &ChainModel, chain: &Chain, out: &mut [f64]) {
    let eps = chain
        .u_max
        .iter()
        .zip(&chain.u_min)
        .map(|(a, b)| (a - b) / (2.0 * model.l0_m));
    for (o, e) in out.iter_mut().zip(eps) {
        *o = model.storage_factor(e, true);
    }
}

/// Idle cores that a running velocity may borrow, to update its links on a
/// helper thread there while its columns update on its own (when fewer
/// velocities are left than threads). A velocity keeps a core from step to
/// step and gives it back at its next step's start once any lender waits
/// (every holder does, and borrows again when a core is free), at each
/// module's end, or when it ends.
#[derive(Debug, Default)]
pub struct Cores {
    free: AtomicUsize,
    /// Lenders waiting to take a core back: while any waits, no velocity
    /// borrows (a core given back goes to the lender, not to the next
    /// step).
    wanted: AtomicUsize,
}

/// A borrowed core, returned when dropped.
pub struct CoreLease<'a>(&'a Cores);

impl Drop for CoreLease<'_> {
    fn drop(&mut self) {
        self.0.free.fetch_add(1, Ordering::AcqRel);
    }
}

/// A lender's claim on getting its core back (see [`Cores::want_back`]),
/// given up when dropped.
pub struct WantBack<'a>(&'a Cores);

impl Drop for WantBack<'_> {
    fn drop(&mut self) {
        self.0.wanted.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Cores {
    /// A pool of `free` idle cores.
    pub fn new(free: usize) -> Cores {
        Cores {
            free: AtomicUsize::new(free),
            wanted: AtomicUsize::new(0),
        }
    }

    /// Whether a lender waits for its core ([`Cores::want_back`]): a
    /// velocity holding a lease gives it back.
    pub fn is_wanted(&self) -> bool {
        self.wanted.load(Ordering::Acquire) > 0
    }

    /// Borrows an idle core if there is one and no lender is waiting for
    /// its own back.
    pub fn take(&self) -> Option<CoreLease<'_>> {
        if self.wanted.load(Ordering::Acquire) > 0 {
            return None;
        }
        // Not `then_some`: a lease built and dropped would release a core.
        if self.grab() {
            Some(CoreLease(self))
        } else {
            None
        }
    }

    /// Takes one free core off the pool, if there is one.
    fn grab(&self) -> bool {
        self.free
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |f| f.checked_sub(1))
            .is_ok()
    }

    /// Gives one core to the pool (a thread out of work lends its own).
    pub fn release(&self) {
        self.free.fetch_add(1, Ordering::AcqRel);
    }

    /// Announces that a lender wants its core back: until the guard is
    /// dropped no velocity borrows, so [`Cores::withdraw`] succeeds at the
    /// latest when the velocities holding lent cores start their next step
    /// (or end a module, or end).
    pub fn want_back(&self) -> WantBack<'_> {
        self.wanted.fetch_add(1, Ordering::AcqRel);
        WantBack(self)
    }

    /// Takes back a core lent with [`Cores::release`] when one is free at
    /// the moment; false while every lent core is held by a velocity.
    pub fn withdraw(&self) -> bool {
        self.grab()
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
    let model = ChainModel::new(material, s);
    let (pen_steps, friction_steps) = step_counts(material, s, c.velocity_m_s);
    let l = s.contact_length_m();
    let road = Road::new(
        profile,
        s.offset_m,
        l + s.slide_m,
        s.slide_m / friction_steps as f64,
        s.spacing_m,
        s.periodic,
    )?;
    let velocity = Velocity {
        thermal: Thermal::new(&model, s, c),
        model,
        s,
        c,
        integrator: GenAlpha::new(s.rho_inf),
        road,
        strain: s.strain && material.kraus().is_some(),
        pen_steps,
        friction_steps,
        f_n: c.pressure_pa * l,
        control,
        cores,
        lent: RefCell::default(),
    };
    let mut w = vec![0.0; velocity.model.n];
    velocity.road.fill(0, &mut w);
    let (chain, penetration) = penetration::run(&velocity, &w, on_step)?;
    let friction = friction::run(&velocity, chain, &mut w, on_step)?;
    Ok(VelocityResult {
        velocity_m_s: c.velocity_m_s,
        penetration,
        friction,
    })
}

/// The order runs start in, by index into `cost` (their estimated work):
/// longest first, so the run left alone at the end is a short one. Runs of
/// equal cost (at the defaults every velocity of a job has the same steps)
/// go fastest velocity (`speed`, m/s) first when the rubber heats
/// (`thermal`): the flash heating gives slow arms their state back and
/// moves EREs between temperature bins, so a hot run costs more (one
/// thread, the paper defaults: 7.1 / 6.7 / 7.2 / 8.1 / 8.4 s at 0.1 / 1 /
/// 3 / 10 / 30 m/s); otherwise they keep their order.
pub(crate) fn start_order(cost: &[f64], speed: impl Fn(usize) -> f64, thermal: bool) -> Vec<usize> {
    let mut order: Vec<usize> = (0..cost.len()).collect();
    order.sort_by(|&a, &b| {
        cost[b].total_cmp(&cost[a]).then_with(|| {
            if thermal {
                speed(b).total_cmp(&speed(a))
            } else {
                std::cmp::Ordering::Equal
            }
        })
    });
    order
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
    // Each velocity's cost: the arms it lumps make its steps cheaper
    // (`start_order` starts the costliest first).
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
        let fast = model.fast_arms(temperature_k, dt);
        let slow = if s.lump_slow_arms {
            model.slow_arms_for(temperature_k, s.run_duration_s(v), model.arms() - fast)
        } else {
            0
        };
        let arms = model.arms() - fast - slow;
        (pen + fr) as f64 * (arms as f64 + 8.0)
    };
    let costs: Vec<f64> = velocities_m_s.iter().map(|&v| cost(v)).collect();
    let order = start_order(&costs, |i| velocities_m_s[i], s.thermal);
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
