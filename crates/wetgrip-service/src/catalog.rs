//! What the service knows of its inputs: a profile upload is read, checked,
//! prepared and analysed once here (`ingest_profile`, shared by uploads and
//! the built-in example), and stored prepared; jobs, plots and data routes
//! load the prepared samples, never the upload. Materials likewise.

use crate::state::CpuPool;
use crate::store::{self, Db, Json, MaterialRow, PreparedRow, ProfileRow, StoreError};
use serde_json::json;
use wetgrip_core::{
    check_limits, check_text, detect_format, estimate, example, material_sha256, read_profile,
    sha256_hex, validate, BinnedSpectrum, Format, HurstFit, JobEstimate, JobInputs, JobLimits,
    JobPlan, JobProfile, Material, MaterialDoc, PreparedProfile, ReadOptions, TextureError,
    TextureMetrics, TextureSettings, Unit, MAX_NAME_CHARS,
};

/// The id of the built-in material, always present.
pub const BUILTIN_MATERIAL: &str = "tread-default";
/// The id of the example profile preloaded at start.
pub const EXAMPLE_PROFILE: &str = "captif-station-0";

/// The catalog's one error type.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    /// An input the catalog refuses; `field` names it.
    #[error("{field}: {detail}")]
    Invalid {
        /// The field (`body`, `crop_start_mm`, `inputs.elements`...).
        field: String,
        /// What is wrong and what is allowed.
        detail: String,
    },
    /// Something stored no longer reads: ours to fix, not the client's.
    #[error("stored {what}: {detail}")]
    Corrupt {
        /// Which record.
        what: String,
        /// Why.
        detail: String,
    },
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

fn invalid(field: &str, detail: impl std::fmt::Display) -> CatalogError {
    CatalogError::Invalid {
        field: field.to_string(),
        detail: detail.to_string(),
    }
}

/// How an upload is to be read, from its query and media type.
#[derive(Debug, Clone, Default)]
pub struct UploadOptions {
    /// A name for people.
    pub name: Option<String>,
    /// The format, when given or implied by the media type.
    pub format: Option<Format>,
    /// The unit as given (kept verbatim in the row).
    pub unit: Option<String>,
    /// Sample spacing of a heights-only upload, mm.
    pub spacing_mm: Option<f64>,
    /// Crop start, mm in the file's distances.
    pub crop_start_mm: Option<f64>,
    /// Crop end, mm.
    pub crop_end_mm: Option<f64>,
    /// Spike threshold factor of the MPD procedure.
    pub spike_alpha: Option<f64>,
}

/// A profile read, checked and prepared: the rows to store.
pub struct Ingested {
    /// Metadata and texture report.
    pub row: ProfileRow,
    /// Prepared samples and spectrum.
    pub prepared: PreparedRow,
    /// Samples read.
    pub samples: usize,
}

/// Reads, checks, analyses and prepares an upload (MODEL.md 1): everything a
/// job, a plot or a data route will need, computed once. CPU-heavy: call it
/// off the async runtime.
pub fn ingest_profile(
    id: String,
    bytes: &[u8],
    o: &UploadOptions,
    created: String,
) -> Result<Ingested, CatalogError> {
    let unit = match &o.unit {
        Some(u) => Some(
            Unit::parse(u)
                .ok_or_else(|| invalid("unit", format!("'{u}' is not one of {}", Unit::ALLOWED)))?,
        ),
        None => None,
    };
    let opts = ReadOptions {
        format: o.format,
        unit,
        spacing_m: o.spacing_mm.map(|v| v / 1e3),
        channel: None,
    };
    let profile = read_profile(bytes, &opts).map_err(|e| invalid("body", e))?;
    let text = std::str::from_utf8(bytes).unwrap_or("");
    let detected = o.format.unwrap_or_else(|| detect_format(text));
    let mut settings = TextureSettings {
        crop_start_m: o.crop_start_mm.map(|v| v / 1e3),
        crop_end_m: o.crop_end_mm.map(|v| v / 1e3),
        ..Default::default()
    };
    if let Some(a) = o.spike_alpha {
        settings.mpd.spike_alpha = a;
    }
    let name = o.name.clone().unwrap_or_else(|| "profile".into());
    check_text("name", &name, 1, MAX_NAME_CHARS, false).map_err(|e| match e {
        wetgrip_core::MaterialError::Invalid { field, message } => invalid(&field, message),
        other => invalid("name", other),
    })?;
    let samples = profile.len();
    // One pass: the profile is cropped, prepared and analysed in its own
    // buffers, and the stored spectrum is the metrics' (a long line's FFT
    // is its largest transient).
    let (job_profile, metrics) = JobProfile::analyzed(&name, profile, &settings).map_err(|e| {
        let field = match &e {
            TextureError::Invalid { field, .. } => field.clone(),
            _ => "body".into(),
        };
        invalid(&field, e)
    })?;
    let report = metrics.report(&settings);
    let row = ProfileRow {
        id,
        name,
        format: serde_json::to_value(detected)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default(),
        unit: o.unit.clone(),
        spacing_mm: o.spacing_mm,
        crop_start_mm: o.crop_start_mm,
        crop_end_mm: o.crop_end_mm,
        sha256: sha256_hex(bytes),
        metrics: Json(serde_json::to_value(report).map_err(|e| invalid("body", e))?),
        created,
        tenant: None,
    };
    Ok(Ingested {
        row,
        prepared: prepared_row(&job_profile, Ok(&metrics)),
        samples,
    })
}

/// The stored form of a prepared profile; `metrics` gives the spectrum
/// document, or why there is none.
fn prepared_row(p: &JobProfile, metrics: Result<&TextureMetrics, String>) -> PreparedRow {
    let mut samples = Vec::with_capacity(p.prepared.x_m.len() * 16);
    for (x, h) in p.prepared.x_m.iter().zip(&p.prepared.h_m) {
        samples.extend_from_slice(&x.to_le_bytes());
        samples.extend_from_slice(&h.to_le_bytes());
    }
    let (spectrum, spectrum_error) = match metrics {
        Ok(m) => {
            let (b, fit) = (&m.spectrum, m.hurst.as_ref());
            let doc = json!({"q_per_m": b.q_per_m, "c1d_m3": b.c1d_m3, "counts": b.counts, "hurst": fit.map(|f| f.hurst), "hurst_fit": fit});
            (Some(doc.to_string()), None)
        }
        Err(e) => (None, Some(e)),
    };
    let mut dropout_index = Vec::with_capacity(p.dropout_at.len() * 4);
    for &i in &p.dropout_at {
        dropout_index.extend_from_slice(&(i as u32).to_le_bytes());
    }
    PreparedRow {
        samples,
        dropouts: p.prepared.dropouts as i64,
        cropped_sha256: p.sha256.clone(),
        spectrum,
        spectrum_error,
        origin_mm: p.origin_m * 1e3,
        dropout_index,
        msd: serde_json::to_string(&p.msd).unwrap_or_else(|_| "[]".into()),
    }
}

/// Stores an ingested profile, within its tenant's storage quota of
/// `max_bytes` (its row's tenant; a built-in counts against none).
pub async fn store_profile(
    db: &Db,
    ingested: &Ingested,
    raw: &[u8],
    max_bytes: i64,
) -> Result<(), CatalogError> {
    Ok(store::insert_profile(db, &ingested.row, raw, &ingested.prepared, max_bytes).await?)
}

/// A stored profile as a job runs on it: the prepared samples as stored at
/// upload, bitwise, with the crop and hash that identify them.
/// `tenant` `None` reads any owner's (the worker's view).
pub async fn load_profile(
    db: &Db,
    cpu: &CpuPool,
    tenant: Option<&str>,
    id: &str,
) -> Result<JobProfile, CatalogError> {
    let row = match tenant {
        Some(t) => store::get_profile(db, t, id).await?,
        None => store::get_profile_any(db, id).await?,
    };
    let prepared = store::get_prepared(db, id)
        .await?
        .ok_or_else(|| corrupt(id, "its prepared samples are missing"))?;
    if prepared.samples.len() % 16 != 0 {
        return Err(corrupt(id, "its samples are not (x, h) pairs of f64"));
    }
    // Millions of samples: decoded off the async runtime.
    let bytes = prepared.samples;
    let (x_m, h_m) = cpu
        .run(move || {
            bytes
                .chunks_exact(16)
                .map(|c| {
                    let (x, h) = c.split_at(8);
                    (
                        f64::from_le_bytes(x.try_into().expect("8 bytes")),
                        f64::from_le_bytes(h.try_into().expect("8 bytes")),
                    )
                })
                .unzip()
        })
        .await
        .map_err(|e| corrupt(id, &format!("decoding its samples: {e}")))?;
    Ok(JobProfile {
        name: row.name,
        prepared: PreparedProfile {
            x_m,
            h_m,
            dropouts: prepared.dropouts as usize,
        },
        crop_start_m: row.crop_start_mm.map(|v| v / 1e3),
        crop_end_m: row.crop_end_mm.map(|v| v / 1e3),
        sha256: prepared.cropped_sha256,
        origin_m: prepared.origin_mm / 1e3,
        dropout_at: prepared
            .dropout_index
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")) as usize)
            .collect(),
        msd: serde_json::from_str(&prepared.msd)
            .map_err(|e| corrupt(id, &format!("its MPD segments: {e}")))?,
    })
}

fn corrupt(id: &str, detail: &str) -> CatalogError {
    CatalogError::Corrupt {
        what: format!("profile '{id}'"),
        detail: detail.into(),
    }
}

/// A profile's spectrum document as computed at upload (the PSD route's
/// JSON body), or the reason it has none.
pub async fn load_spectrum(
    db: &Db,
    tenant: &str,
    id: &str,
) -> Result<Result<String, String>, CatalogError> {
    let (spectrum, error) = store::get_spectrum(db, tenant, id)
        .await?
        .ok_or_else(|| corrupt(id, "its prepared samples are missing"))?;
    Ok(match (spectrum, error) {
        (Some(doc), _) => Ok(doc),
        (None, e) => Err(e.unwrap_or_else(|| "no spectrum".into())),
    })
}

/// The parts of a spectrum document the PSD plot draws.
#[derive(serde::Deserialize)]
pub struct SpectrumDoc {
    /// The binned spectrum.
    #[serde(flatten)]
    pub binned: BinnedSpectrum,
    /// Its Hurst fit, when the band had points.
    pub hurst_fit: Option<HurstFit>,
}

/// Prepares the rows stored before samples were kept, from their uploads
/// (once, at start).
pub async fn backfill(db: &Db) -> Result<usize, CatalogError> {
    let ids = store::profiles_without_samples(db).await?;
    for id in &ids {
        let row = store::get_profile_any(db, id).await?;
        let raw = store::get_profile_raw(db, id).await?;
        let opts = ReadOptions {
            format: Format::parse(&row.format),
            unit: row.unit.as_deref().and_then(Unit::parse),
            spacing_m: row.spacing_mm.map(|s| s / 1e3),
            channel: None,
        };
        let bad = |e: &dyn std::fmt::Display| corrupt(id, &e.to_string());
        let p = read_profile(&raw, &opts).map_err(|e| bad(&e))?;
        let settings = TextureSettings {
            crop_start_m: row.crop_start_mm.map(|v| v / 1e3),
            crop_end_m: row.crop_end_mm.map(|v| v / 1e3),
            ..TextureSettings::default()
        };
        // A row stored before may have no spectrum (its reason is kept, as
        // it was then); only a profile that cannot be prepared is damaged.
        let prepared = match JobProfile::analyzed(&row.name, p.clone(), &settings) {
            Ok((jp, metrics)) => prepared_row(&jp, Ok(&metrics)),
            Err(spectrum_error) => {
                let jp =
                    JobProfile::with_settings(&row.name, &p, &settings).map_err(|e| bad(&e))?;
                prepared_row(&jp, Err(spectrum_error.to_string()))
            }
        };
        store::set_prepared(db, id, &prepared).await?;
    }
    Ok(ids.len())
}

/// A stored material; `tenant` `None` reads any owner's (the worker's view).
pub async fn load_material(
    db: &Db,
    tenant: Option<&str>,
    id: &str,
) -> Result<Material, CatalogError> {
    let row = match tenant {
        Some(t) => store::get_material(db, t, id).await?,
        None => store::get_material_any(db, id).await?,
    };
    let bad = |e: &dyn std::fmt::Display| CatalogError::Corrupt {
        what: format!("material '{id}'"),
        detail: e.to_string(),
    };
    let doc: MaterialDoc = serde_json::from_value(row.document.0).map_err(|e| bad(&e))?;
    Material::from_doc(doc).map_err(|e| bad(&e))
}

/// The row of a checked material; `tenant` `None` makes it a built-in.
pub fn material_row(
    id: String,
    m: &Material,
    tenant: Option<String>,
    created: String,
) -> MaterialRow {
    MaterialRow {
        id,
        name: m.name().into(),
        document: Json(serde_json::to_value(m.doc()).unwrap_or_default()),
        sha256: material_sha256(m),
        builtin: tenant.is_none(),
        created,
        tenant,
    }
}

/// Stores the built-in material and the example profile if absent.
pub async fn preload(db: &Db) -> Result<(), CatalogError> {
    let m = Material::builtin();
    store::insert_material(
        db,
        &material_row(BUILTIN_MATERIAL.into(), &m, None, store::now()),
    )
    .await?;
    if let Err(StoreError::NotFound(_)) = store::get_profile_any(db, EXAMPLE_PROFILE).await {
        let o = UploadOptions {
            name: Some("CAPTIF station 0 (example)".into()),
            format: Some(Format::Captif),
            unit: Some("mm".into()),
            crop_start_mm: Some(example::CROP_M.0 * 1e3),
            crop_end_mm: Some(example::CROP_M.1 * 1e3),
            spike_alpha: Some(example::SPIKE_ALPHA),
            ..Default::default()
        };
        let ingested = ingest_profile(EXAMPLE_PROFILE.into(), example::BYTES, &o, store::now())?;
        if let Err(e) = store_profile(db, &ingested, example::BYTES, i64::MAX).await {
            // API nodes starting together on one PostgreSQL race to store
            // it; the loser finds the winner's row.
            if store::get_profile_any(db, EXAMPLE_PROFILE).await.is_err() {
                return Err(e);
            }
        }
    }
    Ok(())
}

/// The execution inputs as stored: the profile and material ids and the rest.
#[derive(Debug, Clone)]
pub struct StoredInputs {
    /// Profile id.
    pub profile: String,
    /// Material id.
    pub material: String,
    /// Model inputs.
    pub inputs: JobInputs,
}

/// Splits an execution's inputs document into ids and model inputs; errors
/// name the field as `inputs.<path>`.
pub fn parse_inputs(v: &serde_json::Value) -> Result<StoredInputs, CatalogError> {
    let mut map = v
        .as_object()
        .cloned()
        .ok_or_else(|| invalid("inputs", "must be an object"))?;
    let profile = map
        .remove("profile")
        .and_then(|p| p.as_str().map(str::to_string))
        .ok_or_else(|| invalid("inputs.profile", "a profile id is required"))?;
    let material = match map.remove("material") {
        None | Some(serde_json::Value::Null) => BUILTIN_MATERIAL.to_string(),
        Some(serde_json::Value::String(s)) => s,
        Some(_) => return Err(invalid("inputs.material", "must be a material id")),
    };
    let de = serde_json::Value::Object(map);
    let inputs: JobInputs = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        invalid(&format!("inputs.{path}"), e.into_inner())
    })?;
    Ok(StoredInputs {
        profile,
        material,
        inputs,
    })
}

/// Everything submission checks of a job beyond its parse: the physical
/// ranges (the core's `validate`), then its estimate against the operator's
/// limits. Errors name the field as `inputs.<name>`; messages are in the
/// API's units. Returns the estimate and the job's plan (its units).
pub fn check_submission(
    profile: &JobProfile,
    material: &Material,
    inputs: &JobInputs,
    limits: &JobLimits,
    threads: usize,
) -> Result<(JobEstimate, JobPlan), CatalogError> {
    let named = |e: wetgrip_core::JobError| {
        let field = match e.field() {
            Some(f) if !f.is_empty() => format!("inputs.{f}"),
            _ => "inputs".to_string(),
        };
        invalid(&field, e.message())
    };
    validate(profile, material, inputs).map_err(named)?;
    let e = estimate(profile, material, inputs, threads);
    check_limits(inputs, &e, limits).map_err(named)?;
    let plan = JobPlan::new(profile, inputs).map_err(named)?;
    Ok((e, plan))
}

/// The upload options a fuzz input's first byte selects (spacing, crop,
/// unit), so that every branch of the preparation is reached.
fn fuzz_options(format: Format, selector: u8) -> UploadOptions {
    UploadOptions {
        name: Some("fuzz".into()),
        format: Some(format),
        unit: (selector & 4 != 0).then(|| "um".into()),
        spacing_mm: (selector & 1 != 0).then_some(0.5),
        crop_start_mm: (selector & 2 != 0).then_some(1.0),
        crop_end_mm: (selector & 2 != 0).then_some(80.0),
        spike_alpha: (selector & 8 != 0).then_some(6.0),
    }
}

/// The property the profile fuzz targets and tests check: any bytes are
/// refused with a reason or prepared into a consistent row; never a panic,
/// never an allocation beyond the input's own scale.
#[doc(hidden)]
pub fn fuzz_ingest(format: Format, data: &[u8]) {
    let Some((&selector, file)) = data.split_first() else {
        return;
    };
    let o = fuzz_options(format, selector);
    match ingest_profile("fuzz".into(), file, &o, String::new()) {
        Ok(i) => {
            assert_eq!(i.prepared.samples.len() % 16, 0, "(x, h) pairs");
            assert!(
                i.prepared.samples.len() / 16 <= i.samples,
                "no more samples than read"
            );
            assert_eq!(i.row.sha256, sha256_hex(file));
        }
        Err(CatalogError::Invalid { field, detail }) => {
            assert!(
                !field.is_empty() && !detail.is_empty(),
                "a reason and its field"
            );
        }
        Err(e) => panic!("an upload can only be refused as invalid: {e}"),
    }
}

/// The property of the material fuzz target: any bytes are refused with a
/// reason or give a material whose row reads back to the same material,
/// and whose master curve either draws or is refused.
#[doc(hidden)]
pub fn fuzz_material(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(m) = Material::from_json_str(text) else {
        return;
    };
    let row = material_row("fuzz".into(), &m, Some("fuzz".into()), String::new());
    let doc: MaterialDoc = serde_json::from_value(row.document.0).expect("the stored row reads");
    let back = Material::from_doc(doc).expect("the stored row validates");
    assert_eq!(material_sha256(&back), row.sha256, "stable hash");
    let _ = m.master_curve(20.0 + wetgrip_core::KELVIN_OFFSET, 1e-2, 1e10, 4);
}

/// The property of the job-inputs fuzz target: any JSON is refused with a
/// field, or accepted with a finite estimate inside the default limits.
#[doc(hidden)]
pub fn fuzz_inputs(data: &[u8]) {
    use std::sync::OnceLock;
    static PROFILE: OnceLock<JobProfile> = OnceLock::new();
    let profile = PROFILE.get_or_init(|| {
        let raw = example::profile();
        JobProfile::new(
            "example",
            &raw,
            Some(example::CROP_M.0),
            Some(example::CROP_M.1),
        )
        .expect("the example prepares")
    });
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) else {
        return;
    };
    let stored = match parse_inputs(&v) {
        Ok(s) => s,
        Err(CatalogError::Invalid { field, .. }) => {
            assert!(field.starts_with("inputs"), "{field}");
            return;
        }
        Err(e) => panic!("inputs can only be refused as invalid: {e}"),
    };
    let limits = JobLimits::default();
    match check_submission(profile, &Material::builtin(), &stored.inputs, &limits, 2) {
        Ok((e, _)) => {
            assert!(e.work.is_finite() && e.work <= limits.max_work, "{e:?}");
            assert!(e.memory_bytes <= limits.max_memory_bytes, "{e:?}");
        }
        Err(CatalogError::Invalid { field, .. }) => {
            assert!(field.starts_with("inputs"), "{field}")
        }
        Err(e) => panic!("inputs can only be refused as invalid: {e}"),
    }
}

#[cfg(test)]
mod tests;

/// The rows of a plan's units of work, as submission stores them.
pub fn new_units(plan: &JobPlan) -> Vec<store::NewUnit> {
    plan.units()
        .into_iter()
        .map(|u| store::NewUnit {
            idx: u.index as i64,
            segment: u.segment as i64,
            patch: u.patch as i64,
            velocity: u.velocity as i64,
            held: u.held,
        })
        .collect()
}

/// Plans the units of jobs queued before units of work existed (once, at
/// start); a job that can no longer be planned fails with the reason.
pub async fn plan_unplanned_jobs(db: &Db) -> Result<usize, CatalogError> {
    let ids = store::jobs_without_units(db).await?;
    let cpu = CpuPool::new(1);
    for id in &ids {
        let job = store::get_job_any(db, id).await?;
        let planned = async {
            let stored = parse_inputs(&job.inputs.0)?;
            let profile = load_profile(db, &cpu, None, &stored.profile).await?;
            JobPlan::new(&profile, &stored.inputs).map_err(|e| invalid("inputs", e))
        }
        .await;
        match planned {
            Ok(plan) => store::add_units(db, id, &new_units(&plan)).await?,
            Err(e) => store::fail_unplanned(db, id, &format!("could not be planned: {e}")).await?,
        }
    }
    Ok(ids.len())
}
