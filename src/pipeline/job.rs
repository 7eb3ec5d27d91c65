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
use crate::mesh::{Mesh, MeshError};
use crate::register::{to_template, RegisterError, RegisterSettings, RegistrationReport};
use crate::synth::rig::{check_neutral, Rig, RigJob};
use crate::synth::{Method, ModelContext, SynthError, SynthSettings};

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

/// A stage of a job: the daemon runs each on its own workers (recorded in error reports and
/// the journal; `synth` is kept for reports of older versions, which had one synthesis stage).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Naming the cache, hashing the input, reading the sidecars.
    Ingest,
    /// Reading the mesh.
    Read,
    /// Bringing the scan into the template's topology (checks: vertex count, faces, NaN).
    Register,
    /// Alignment into the model frame and the global fit (Eq. 4–6).
    GlobalFit,
    /// Sparse samples and local expression models (Eq. 7, 10, 13–16).
    LocalExpression,
    /// Local identity models and the dense solve (Eq. 11–12).
    LocalIdentity,
    /// Writing the cache, moving the scan to `done/`.
    Export,
}

impl Stage {
    /// The pipeline's stages, in order (reading belongs to the ingest worker).
    pub const PIPELINE: [Stage; 6] = [
        Stage::Ingest,
        Stage::Register,
        Stage::GlobalFit,
        Stage::LocalExpression,
        Stage::LocalIdentity,
        Stage::Export,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Ingest => "ingest",
            Stage::Read => "read",
            Stage::Register => "register",
            Stage::GlobalFit => "global_fit",
            Stage::LocalExpression => "local_expression",
            Stage::LocalIdentity => "local_identity",
            Stage::Export => "export",
        }
    }
}

/// Why a job failed. Every variant names the scan.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("{file}: cannot name a cache after it: {why}")]
    Name { file: PathBuf, why: &'static str },
    #[error("{file}: its cache {cache} belongs to the scan {owner:?} (cache names are file stems; rename this scan, or remove {cache} for it to be replaced)")]
    Taken { file: PathBuf, cache: PathBuf, owner: String },
    #[error("{file}: {source}")]
    Hash {
        file: PathBuf,
        #[source]
        source: ManifestError,
    },
    #[error("{file}: cannot read the mesh: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: MeshError,
    },
    #[error("{file}: {what}")]
    Options { file: PathBuf, what: String },
    #[error("{file}: registration onto the template failed: {source}")]
    Register {
        file: PathBuf,
        #[source]
        source: RegisterError,
    },
    #[error("{file}: cannot synthesize: {source}")]
    Synth {
        file: PathBuf,
        stage: Stage,
        #[source]
        source: SynthError,
    },
    #[error("{file}: cannot write the cache: {source}")]
    Export {
        file: PathBuf,
        #[source]
        source: CacheError,
    },
}

impl JobError {
    /// The stage that failed.
    pub fn stage(&self) -> Stage {
        match self {
            JobError::Name { .. } | JobError::Taken { .. } | JobError::Hash { .. } | JobError::Options { .. } => Stage::Ingest,
            JobError::Read { .. } => Stage::Read,
            JobError::Register { .. } => Stage::Register,
            JobError::Synth { stage, .. } => *stage,
            JobError::Export { .. } => Stage::Export,
        }
    }

    /// Whether trying again may succeed: the file vanished or could not be read for a reason
    /// of the moment (a network share hiccup), not because of what it holds.
    pub fn is_transient(&self) -> bool {
        let transient = |e: &std::io::Error| {
            use std::io::ErrorKind::*;
            matches!(
                e.kind(),
                NotFound
                    | Interrupted
                    | WouldBlock
                    | TimedOut
                    | ConnectionReset
                    | ConnectionAborted
                    | StaleNetworkFileHandle
                    | ResourceBusy
            )
        };
        match self {
            JobError::Read {
                source: MeshError::Io { source, .. },
                ..
            } => transient(source),
            JobError::Hash {
                source: ManifestError::Read { source, .. },
                ..
            } => transient(source),
            _ => false,
        }
    }
}

/// A scan read from disk, before registration.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The scan file.
    pub scan: PathBuf,
    /// Its cache name ([`cache_name`]).
    pub name: String,
    /// SHA-256 of the file (lowercase hex).
    pub sha256: String,
    /// The scan; after the register stage, in the template's topology.
    pub mesh: Mesh,
    /// What the register stage did (absent before it).
    pub registration: Option<RegistrationReport>,
}

/// Stage "ingest" (with reading): names, hashes and reads `scan`.
pub fn load(scan: &Path) -> Result<Loaded, JobError> {
    let name = cache_name(scan)?;
    check_scan_file(scan)?;
    let sha256 = input_sha256(scan)?;
    let mesh = read_mesh(scan).map_err(|source| JobError::Read {
        file: scan.to_path_buf(),
        source,
    })?;
    Ok(Loaded {
        scan: scan.to_path_buf(),
        name,
        sha256,
        mesh,
        registration: None,
    })
}

/// Stage "register": the scan as a neutral in the model template's topology. A scan already in
/// that topology keeps its points (its similarity alignment is reported); another topology is
/// registered onto the template ([`crate::register::to_template`], with the scan's
/// `<scan>.landmarks.json` sidecar when present). The result is checked (vertex count, faces,
/// finite coordinates, no degenerate faces).
pub fn register(ctx: &ModelContext<'_>, loaded: Loaded, units: Units) -> Result<Loaded, JobError> {
    let settings = RegisterSettings {
        scan_units: units,
        ..Default::default()
    };
    let (mesh, registration) = to_template(ctx.model, &loaded.mesh, &loaded.scan, &settings).map_err(|source| JobError::Register {
        file: loaded.scan.clone(),
        source,
    })?;
    check_neutral(ctx.model, &mesh).map_err(|source| JobError::Synth {
        file: loaded.scan.clone(),
        stage: Stage::Register,
        source,
    })?;
    Ok(Loaded {
        mesh,
        registration,
        ..loaded
    })
}

/// Stage "global fit": starts the rig of a registered scan.
pub fn global_fit<'c>(ctx: &'c ModelContext<'_>, loaded: &Loaded, settings: &JobSettings) -> Result<RigJob<'c>, JobError> {
    RigJob::global_fit(ctx, loaded.mesh.clone(), &settings.expressions, settings.method, &settings.synth).map_err(|source| {
        JobError::Synth {
            file: loaded.scan.clone(),
            stage: Stage::GlobalFit,
            source,
        }
    })
}

/// Stage "local expression".
pub fn local_expression<'c>(ctx: &'c ModelContext<'_>, scan: &Path, rig: &mut RigJob<'c>, settings: &JobSettings) -> Result<(), JobError> {
    rig.local_expression(ctx, &settings.synth).map_err(|source| JobError::Synth {
        file: scan.to_path_buf(),
        stage: Stage::LocalExpression,
        source,
    })
}

/// Stage "local identity".
pub fn local_identity<'c>(ctx: &'c ModelContext<'_>, scan: &Path, rig: &mut RigJob<'c>, settings: &JobSettings) -> Result<(), JobError> {
    rig.local_identity(ctx, &settings.synth).map_err(|source| JobError::Synth {
        file: scan.to_path_buf(),
        stage: Stage::LocalIdentity,
        source,
    })
}

/// Stage "export": writes the cache `out/<name>` with the input and model hashes.
pub fn export(ctx: &ModelContext<'_>, loaded: &Loaded, rig: &Rig, out: &Path, settings: &JobSettings) -> Result<CacheOutput, JobError> {
    let model = ctx.model;
    let request = CacheRequest {
        formats: settings.formats.clone(),
        units: settings.units,
        input_file: Some(loaded.scan.clone()),
        model_id: Some(model.info.id()),
        model_hash: Some(model.info.content_hash.clone()),
        extra: with_registration(diagnostics(rig), loaded.registration.as_ref()),
        ..CacheRequest::new(&loaded.name)
    };
    write_cache(out, rig, &request).map_err(|source| JobError::Export {
        file: loaded.scan.clone(),
        source,
    })
}

/// The cache name of a scan: its file stem (`scans/anna.obj` → `anna`).
pub fn cache_name(scan: &Path) -> Result<String, JobError> {
    let name = scan.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    check_cache_name(&name).map_err(|why| JobError::Name {
        file: scan.to_path_buf(),
        why,
    })?;
    Ok(name)
}

/// Refuses `scan` when `out/<name>` holds the cache of a scan with another file name (the same
/// stem: `anna.ply` after `anna.obj`). A missing or unreadable manifest is no cache.
pub fn check_cache_owner(out: &Path, name: &str, scan: &Path) -> Result<(), JobError> {
    let cache = out.join(name);
    let Ok(m) = read_manifest(&cache.join("manifest.json")) else {
        return Ok(());
    };
    let file = scan.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    match m.input {
        Some(i) if i.file != file => Err(JobError::Taken {
            file: scan.to_path_buf(),
            cache,
            owner: i.file,
        }),
        _ => Ok(()),
    }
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

/// Checks `scan` is a regular file of at most [`crate::confine::MAX_MESH_BYTES`] before it is
/// hashed or read (a FIFO would block, a huge sparse file would take minutes to hash).
pub fn check_scan_file(scan: &Path) -> Result<(), JobError> {
    let io = |source| JobError::Read {
        file: scan.to_path_buf(),
        source: MeshError::Io {
            file: scan.to_path_buf(),
            source,
        },
    };
    let (_, len) = crate::confine::open_regular(scan).map_err(io)?;
    let limit = crate::confine::MAX_MESH_BYTES;
    if len > limit {
        return Err(io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("it holds {len} bytes, more than the {limit} rigsynth reads"),
        )));
    }
    Ok(())
}

/// SHA-256 (lowercase hex) of a scan file.
pub fn input_sha256(scan: &Path) -> Result<String, JobError> {
    sha256_file(scan).map(|(_, sha)| sha).map_err(|source| JobError::Hash {
        file: scan.to_path_buf(),
        source,
    })
}

/// Reads `scan`, synthesizes its rig and writes the cache `out/<name>`: every stage in a row.
pub fn run_job(ctx: &ModelContext<'_>, scan: &Path, out: &Path, settings: &JobSettings) -> Result<CacheOutput, JobError> {
    let loaded = register(ctx, load(scan)?, settings.units)?;
    let mut rig = global_fit(ctx, &loaded, settings)?;
    local_expression(ctx, scan, &mut rig, settings)?;
    local_identity(ctx, scan, &mut rig, settings)?;
    export(ctx, &loaded, &rig.finish(), out, settings)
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
        "quality": rig.quality,
        "solves": rig.shapes.iter().map(|s| serde_json::json!({
            "expression": s.name,
            "stages": s.solves.iter().map(|(stage, e, it)| serde_json::json!({"stage": stage, "energy": e, "iterations": it})).collect::<Vec<_>>(),
            "fold_guard_triangles": s.fold_guard_triangles,
        })).collect::<Vec<_>>(),
    })
}
