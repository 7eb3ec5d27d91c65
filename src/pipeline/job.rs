//! One scan → one cache: what every job shares ([`JobSettings`]), its stages' names ([`Stage`])
//! and errors ([`JobError`]), and [`run_job`]: the stages of [`crate::pipeline::stages`] in a
//! row (`rigsynth synth`; `batch` and the daemon run them on the staged workers of
//! [`crate::pipeline::runner`]).
//!
//! Also the idempotency test: [`cached`] tells whether `OUT/<name>/manifest.json` already
//! records this input's SHA-256 and this model's content hash.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::cache::manifest::read_manifest;
use crate::cache::names::check_cache_name;
use crate::cache::{CacheError, CacheFormat, CacheOutput};
use crate::dataset::Units;
use crate::mesh::MeshError;
use crate::pipeline::stages::{self, ingest::parse_scan, ingest::read_scan};
use crate::register::RegisterError;
use crate::synth::{Method, ModelContext, SynthError, SynthSettings};

/// What every job of a run shares: how to synthesize and what to write.
#[derive(Clone, Debug)]
pub struct JobSettings {
    /// Model indices of the expressions to synthesize (see [`crate::synth::rig::expression_indices`]).
    pub expressions: Vec<usize>,
    /// The synthesis method (by default the model's own, else `local-regression` when the model
    /// has it, else the paper's `global-local`; see [`Method::default_for`]).
    pub method: Method,
    /// Priors, forms and solver settings of the synthesis (Eq. 4, 11–16).
    pub synth: SynthSettings,
    /// The files the cache gets besides its manifest (glb, usda, exr, preview by default).
    pub formats: BTreeSet<CacheFormat>,
    /// Units of the scans' coordinates.
    pub units: Units,
    /// The shape names the cache gets ([`crate::cache::arkit`]).
    pub names: crate::cache::arkit::NameSet,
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

    /// The stage's name in reports, the journal and `/metrics` (as serialized, e.g.
    /// `global_fit`).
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
    /// The scan's file stem cannot name a cache folder: empty, longer than 200 bytes, starting
    /// with `.`, or containing `/`, `\` or a control character.
    #[error("{file}: cannot name a cache after it: {why}")]
    Name {
        /// Path of the scan file, as given.
        file: PathBuf,
        /// Which rule the stem breaks.
        why: &'static str,
    },
    /// `out/<name>` holds the cache of a scan of another file name with the same stem, and one
    /// scan per cache is enforced ([`crate::pipeline::runner::PipelineSettings::one_scan_per_cache`],
    /// the daemon).
    #[error("{file}: its cache {cache} belongs to the scan {owner:?} (cache names are file stems; rename this scan, or remove {cache} for it to be replaced)")]
    Taken {
        /// Path of the scan file refused, as given.
        file: PathBuf,
        /// The existing cache folder, `out/<name>`.
        cache: PathBuf,
        /// File name of the scan the cache's manifest records as its input.
        owner: String,
    },
    /// The scan file could not be read (missing, not a regular file, larger than
    /// [`crate::confine::MAX_MESH_BYTES`]) or parsed as a mesh. The message is the reader's,
    /// which names the file and what is wrong (said once, not wrapped again).
    #[error("{source}")]
    Read {
        /// Path of the scan file, as given.
        file: PathBuf,
        /// The mesh reader's error; [`MeshError::Io`] when the file could not be read.
        #[source]
        source: MeshError,
    },
    /// A scan of another topology could not be registered onto the model template, or its
    /// `<scan>.landmarks.json` sidecar could not be used.
    #[error("{file}: registration onto the template failed: {source}")]
    Register {
        /// Path of the scan file, as given.
        file: PathBuf,
        /// The registration's error.
        #[source]
        source: RegisterError,
    },
    /// The registered neutral was refused by the model ([`crate::synth::rig::check_neutral`]),
    /// or the global fit or a local solve failed.
    #[error("{file}: cannot synthesize: {source}")]
    Synth {
        /// Path of the scan file, as given.
        file: PathBuf,
        /// The stage that failed: register (the neutral check), global fit, local expression or
        /// local identity.
        stage: Stage,
        /// The synthesis error.
        #[source]
        source: SynthError,
    },
    /// Writing the cache `out/<name>` failed.
    #[error("{file}: cannot write the cache: {source}")]
    Export {
        /// Path of the scan file, as given.
        file: PathBuf,
        /// The cache writer's error.
        #[source]
        source: CacheError,
    },
}

impl JobError {
    /// The stage that failed.
    pub fn stage(&self) -> Stage {
        match self {
            JobError::Name { .. } | JobError::Taken { .. } => Stage::Ingest,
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
            _ => false,
        }
    }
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

/// Reads `scan`, synthesizes its rig and writes the cache `out/<name>`: every stage of
/// [`crate::pipeline::stages`] in a row (the cache is written even when it already holds this
/// input).
pub fn run_job(ctx: &ModelContext<'_>, scan: &Path, out: &Path, settings: &JobSettings) -> Result<CacheOutput, JobError> {
    run_job_named(ctx, scan, &cache_name(scan)?, out, settings)
}

/// [`run_job`] writing the cache as `out/<name>` (`synth --name`) instead of the scan's file
/// stem; `name` must be a valid cache name ([`check_cache_name`]).
pub fn run_job_named(ctx: &ModelContext<'_>, scan: &Path, name: &str, out: &Path, settings: &JobSettings) -> Result<CacheOutput, JobError> {
    check_cache_name(name).map_err(|why| JobError::Name {
        file: scan.to_path_buf(),
        why,
    })?;
    let (info, data) = read_scan(scan, name)?;
    let registered = stages::register(ctx, parse_scan(info, &data)?, settings.units)?;
    let fitted = stages::global_fit(ctx, registered, settings)?;
    let expressed = stages::local_expression(ctx, fitted, settings)?;
    let solved = stages::local_identity(ctx, expressed, settings)?;
    stages::export(ctx, &solved, out, settings)
}
