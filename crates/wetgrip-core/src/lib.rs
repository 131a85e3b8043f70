//! wetgrip-core: the wet-grip (hysteresis friction) model of road pavements
//! from measured texture profiles, as `MODEL.md` specifies it.
//!
//! A pure, synchronous library: no I/O beyond parsing bytes handed to it, no
//! async, HTTP or database types (its `Cargo.toml` has none to offer). The
//! `wetgrip` CLI and the `wetgrip-service` HTTP service are thin layers over
//! the API re-exported here; the modules themselves are private.
//!
//! - texture (MODEL.md 1): profile readers, preparation, MPD/ETD, spectra;
//! - material (MODEL.md 2): the rubber (Prony series, WLF shift, Kraus factors);
//! - persson (MODEL.md 6): Persson's hysteresis-friction theory;
//! - chain (MODEL.md 3-5): the ERE chain solver, penetration then friction;
//! - job (MODEL.md 7): a job's inputs to its result document;
//! - report: SVG plots and CSV tables, pure functions of result documents.
//!
//! Units inside are SI (m, s, Pa, N, J, K); names carry the unit where it is
//! not SI, and the API-facing documents (job inputs, result documents) speak
//! the engineers' units named in every field (mm, um, MPa, degC).
#![warn(missing_docs)]

mod chain;
mod job;
mod material;
mod persson;
mod quadrature;
mod report;
mod sampling;
mod texture;

/// The wetgrip version, echoed in every result document.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Degrees Celsius to kelvin (T/K = t/degC + this).
pub use material::KELVIN_OFFSET;

// MODEL.md 1: texture profiles.
pub use texture::example;
pub use texture::synth::{SelfAffine, SplitMix64};
pub use texture::{
    analyze, binned_spectrum, detect_format, fit_hurst, isotropic_spectrum, mean_profile_depth,
    read_profile, read_psd_csv, BinnedSpectrum, Format, HurstFit, IsotropicSpectrum, MpdResult,
    MpdSettings, PreparedProfile, Profile, ProfileSpectrum2d, ReadOptions, SegmentReport,
    TabulatedSpectrum2d, TextureError, TextureMetrics, TextureReport, TextureSettings, Unit,
};

// MODEL.md 2: the rubber.
pub use material::{
    check_text, IsothermalModulus, Kraus, KrausDoc, MasterCurvePoint, Material, MaterialDoc,
    MaterialError, PronyDoc, PronyTerm, Wlf, WlfDoc, DEFAULT_TEMPERATURE_RANGE_C, MAX_NAME_CHARS,
    MAX_PRONY_TERMS,
};

// MODEL.md 6: Persson's theory.
pub use persson::{
    log_velocities, persson_detail, persson_mu, PerssonDetail, PerssonError, PerssonPoint,
    PerssonSettings, DEFAULT_PHI_POINTS, DEFAULT_Q_POINTS_PER_DECADE, DEFAULT_S_CORRECTION_GAMMA,
    MAX_PHI_POINTS, MAX_Q_POINTS, MIN_PHI_POINTS,
};

// MODEL.md 3-5: the chain.
pub use chain::{
    run_velocities, run_velocity, Balance, ChainError, ChainSettings, Conditions, Control,
    FrictionResult, PenetrationResult, Progress, RimControl, Stage, VelocityResult, Window,
};

// MODEL.md 7.1: a pavement's patches and their statistics.
pub use sampling::{
    overlaps, patches_for_target, plan_patches, plan_segments, t975, van_der_corput, PatchPlan,
    PatchStats, SamplingError, SegmentPlan, DEFAULT_PATCHES, MAX_PATCHES,
};

// MODEL.md 7: a job.
pub use chain::run::{CoreLease, Cores, WantBack};
pub use job::{
    assemble, check_limits, estimate, job_inputs_schema, material_sha256, next_round, run_job,
    run_unit, sha256_hex, validate, BalanceDocument, DepthPoint, FrictionDocument, JobError,
    JobEstimate, JobInputs, JobLimits, JobPlan, JobProfile, PatchDocument, PenetrationDocument,
    PerssonCurve, PlannedSegment, Provenance, ResultDocument, SampleDocument, SamplingDocument,
    SegmentDocument, SegmentVelocityDocument, ShapeDocument, UnitResult, VelocityDocument,
    WindowDocument, WorkUnit, DEFAULT_MAX_PATCHES, RESULT_SCHEMA_VERSION,
};

/// SVG plots and CSV tables of result documents, profiles and materials.
pub mod plots {
    pub use crate::report::{
        convergence, friction, geojson, master_curve, patches_csv, penetration, profile, psd,
        results_csv, road, shape, spread, Alignment, PlotError, MAX_ALIGNMENT_POINTS,
    };
}

/// The solver's building blocks, for the benchmark (`benches/solver.rs`)
/// only: not an API, and free to change with any commit.
#[doc(hidden)]
pub mod internals {
    pub use crate::chain::arm::simd_available;
    pub use crate::chain::full::FullSystem;
    pub use crate::chain::helper::Helper;
    pub use crate::chain::integrator::GenAlpha;
    pub use crate::chain::model::ChainModel;
    pub use crate::chain::road::Road;
    pub use crate::chain::state::{Chain, RampScales};
    pub use crate::chain::step::{RimDrive, StepParams};
    pub use crate::chain::table::ArmTable;
}
