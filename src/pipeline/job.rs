//! One scan → one cache: read the mesh, synthesize the rig, write the cache with the input and
//! model hashes in its manifest. Shared by `rigsynth synth`, `rigsynth batch` and the daemon.
//!
//! Also the idempotency test: [`cached`] tells whether `OUT/<name>/manifest.json` already
//! records this input's SHA-256 and this model's content hash.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::cache::manifest::{read_manifest, sha256_file, ManifestError};
use crate::cache::names::check_cache_name;
use crate::cache::{write_cache, CacheError, CacheFormat, CacheOutput, CacheRequest};
use crate::dataset::Units;
use crate::mesh::io::read_mesh;
use crate::mesh::MeshError;
use crate::register::{to_template, RegisterError, RegisterSettings, RegistrationReport};
use crate::synth::rig::Rig;
use crate::synth::{synthesize, Method, ModelContext, SynthError, SynthSettings};

/// What every job of a run shares: how to synthesize and what to write.
#[derive(Clone, Debug)]
pub struct JobSettings {
    /// Model indices of the expressions to synthesize (see [`crate::synth::rig::expression_indices`]).
    pub expressions: Vec<usize>,
    pub method: Method,
    pub synth: SynthSettings,
    pub formats: BTreeSet<CacheFormat>,
    /// Units of the scans' coordinates.
    pub units: Units,
}

/// The stage of a job that failed (recorded in error reports).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Naming the cache, hashing the input.
    Ingest,
    /// Reading the mesh.
    Read,
    /// Registering a scan in another topology onto the template (`crate::register`).
    Register,
    /// Alignment, global fit, local solves.
    Synth,
    /// Writing the cache.
    Export,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Ingest => "ingest",
            Stage::Read => "read",
            Stage::Register => "register",
            Stage::Synth => "synth",
            Stage::Export => "export",
        }
    }
}

/// Why a job failed. Every variant names the scan.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("{file}: cannot name a cache after it: {why}")]
    Name { file: PathBuf, why: &'static str },
    #[error("{file}: {source}")]
    Hash { file: PathBuf, #[source] source: ManifestError },
    #[error("{file}: cannot read the mesh: {source}")]
    Read { file: PathBuf, #[source] source: MeshError },
    #[error("{file}: registration onto the template failed: {source}")]
    Register { file: PathBuf, #[source] source: RegisterError },
    #[error("{file}: cannot synthesize: {source}")]
    Synth { file: PathBuf, #[source] source: SynthError },
    #[error("{file}: cannot write the cache: {source}")]
    Export { file: PathBuf, #[source] source: CacheError },
}

impl JobError {
    /// The stage that failed.
    pub fn stage(&self) -> Stage {
        match self {
            JobError::Name { .. } | JobError::Hash { .. } => Stage::Ingest,
            JobError::Read { .. } => Stage::Read,
            JobError::Register { .. } => Stage::Register,
            JobError::Synth { .. } => Stage::Synth,
            JobError::Export { .. } => Stage::Export,
        }
    }
}

/// The cache name of a scan: its file stem (`scans/anna.obj` → `anna`).
pub fn cache_name(scan: &Path) -> Result<String, JobError> {
    let name = scan.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    check_cache_name(&name).map_err(|why| JobError::Name { file: scan.to_path_buf(), why })?;
    Ok(name)
}

/// Whether `out/<name>/manifest.json` exists and records the SHA-256 `input_sha256` of the
/// input and the model content hash `model_hash`. A missing or unreadable manifest is "not
/// cached" (the job then rewrites the cache).
pub fn cached(out: &Path, name: &str, input_sha256: &str, model_hash: &str) -> bool {
    match read_manifest(&out.join(name).join("manifest.json")) {
        Ok(m) => m.input.is_some_and(|i| i.sha256 == input_sha256) && m.model.hash.as_deref() == Some(model_hash),
        Err(_) => false,
    }
}

/// SHA-256 (lowercase hex) of a scan file.
pub fn input_sha256(scan: &Path) -> Result<String, JobError> {
    sha256_file(scan).map(|(_, sha)| sha).map_err(|source| JobError::Hash { file: scan.to_path_buf(), source })
}

/// Reads `scan`, synthesizes its rig and writes the cache `out/<name>`.
pub fn run_job(ctx: &ModelContext<'_>, scan: &Path, name: &str, out: &Path, settings: &JobSettings) -> Result<CacheOutput, JobError> {
    let file = || scan.to_path_buf();
    let neutral = read_mesh(scan).map_err(|source| JobError::Read { file: file(), source })?;
    let register = RegisterSettings { scan_units: settings.units, ..Default::default() };
    let (neutral, registration) = to_template(ctx.model, &neutral, scan, &register).map_err(|source| JobError::Register { file: file(), source })?;
    let rig = synthesize(ctx, &neutral, &settings.expressions, settings.method, &settings.synth)
        .map_err(|source| JobError::Synth { file: file(), source })?;
    let model = ctx.model;
    let request = CacheRequest {
        formats: settings.formats.clone(),
        units: settings.units,
        input_file: Some(scan.to_path_buf()),
        model_id: Some(model.info.id()),
        model_hash: Some(model.info.content_hash.clone()),
        extra: with_registration(diagnostics(&rig), registration.as_ref()),
        ..CacheRequest::new(name)
    };
    write_cache(out, &rig, &request).map_err(|source| JobError::Export { file: file(), source })
}

/// `diagnostics` with the registration report as its `registration` member (the cache copies it
/// to the manifest's top-level `registration`).
pub fn with_registration(mut diagnostics: serde_json::Value, report: Option<&RegistrationReport>) -> serde_json::Value {
    if let (Some(r), Some(obj)) = (report, diagnostics.as_object_mut()) {
        obj.insert("registration".into(), serde_json::to_value(r).unwrap_or(serde_json::Value::Null));
    }
    diagnostics
}

/// The solver diagnostics and alignment of a rig, as recorded in the cache manifest.
pub fn diagnostics(rig: &Rig) -> serde_json::Value {
    serde_json::json!({
        "alignment": {"scale": rig.alignment.scale, "rotation": rig.alignment.rotation, "translation": rig.alignment.translation, "rms_mm": rig.alignment_rms_mm},
        "global_fit_rms_mm": rig.global_fit_rms_mm,
        "solves": rig.shapes.iter().map(|s| serde_json::json!({
            "expression": s.name,
            "stages": s.solves.iter().map(|(stage, e, it)| serde_json::json!({"stage": stage, "energy": e, "iterations": it})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}
