//! Sidecars: small files that travel with their scan from `ingest/` through `processing/` to
//! `done/` or `failed/`.
//!
//! * `<scan>.landmarks.json` — landmarks for registration (`schemas/landmarks.schema.json`);
//! * `<scan>.job.json` — per-job options (`schemas/job.schema.json`):
//!   `{"format": "rigsynth.job/1", "method": "transfer", "expressions": ["jawOpen"], "formats": ["glb"]}`.
//!
//! `<scan>` is the scan's whole file name (`anna.obj` → `anna.obj.job.json`,
//! `anna.obj.landmarks.json`), so `anna.obj` and `anna.ply` never share one. A sidecar must be a file inside the root: a symbolic link that
//! resolves outside it is refused (the scan fails with the reason), so a dropped sidecar can
//! never make the daemon read a file elsewhere.

use std::path::{Path, PathBuf};

use crate::dataset::Units;
use crate::pipeline::options::JobOptions;
use crate::synth::Method;

/// The kinds of sidecar.
pub const KINDS: [&str; 2] = ["landmarks", "job"];

/// Format tag of a job sidecar.
pub const JOB_FORMAT: &str = "rigsynth.job/1";

/// Why a sidecar is unusable.
#[derive(Debug, thiserror::Error)]
pub enum SidecarError {
    /// The sidecar resolves (through symbolic links) to a file outside the watched root.
    #[error("{file}: the sidecar resolves to {target}, outside the root {root}")]
    OutsideRoot {
        /// Path of the sidecar, as found beside the scan.
        file: PathBuf,
        /// What it resolves to (canonical path).
        target: PathBuf,
        /// The root (canonical path).
        root: PathBuf,
    },
    /// The sidecar (or the root, when resolving it) could not be resolved or read (not a
    /// regular file, too large, unreadable).
    #[error("{file}: cannot read the sidecar: {source}")]
    Read {
        /// The sidecar, or the root when that could not be resolved.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The sidecar is not a valid `rigsynth.job/1` JSON file: syntax, unknown fields, the wrong
    /// format tag, or job options that do not validate.
    #[error("{file}: not a valid job sidecar: {message}")]
    Parse {
        /// Path of the sidecar.
        file: PathBuf,
        /// What is wrong, human-readable.
        message: String,
    },
}

pub use crate::sidecar::sidecar_path;

/// The sidecars of `scan` that exist, as (kind, path).
pub fn sidecars_of(scan: &Path) -> Vec<(&'static str, PathBuf)> {
    KINDS
        .iter()
        .map(|&k| (k, sidecar_path(scan, k)))
        .filter(|(_, p)| std::fs::symlink_metadata(p).is_ok())
        .collect()
}

/// Refuses `file` when it resolves (through symbolic links) outside `root`.
pub fn check_inside(file: &Path, root: &Path) -> Result<(), SidecarError> {
    let target = std::fs::canonicalize(file).map_err(|source| SidecarError::Read {
        file: file.to_path_buf(),
        source,
    })?;
    let root_c = std::fs::canonicalize(root).map_err(|source| SidecarError::Read {
        file: root.to_path_buf(),
        source,
    })?;
    if target.starts_with(&root_c) {
        Ok(())
    } else {
        Err(SidecarError::OutsideRoot {
            file: file.to_path_buf(),
            target,
            root: root_c,
        })
    }
}

/// What a job sidecar holds.
#[derive(Clone, Debug, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSidecar {
    /// Always `rigsynth.job/1`.
    pub format: String,
    /// Synthesis method.
    #[serde(default)]
    pub method: Option<Method>,
    /// Only these expressions (model names).
    #[serde(default)]
    pub expressions: Option<Vec<String>>,
    /// Cache formats: glb, gltf, usda, exr, obj, preview.
    #[serde(default)]
    pub formats: Option<Vec<String>>,
    /// Units of the scan's coordinates.
    #[serde(default)]
    pub units: Option<Units>,
    /// Shape names in the cache: `ict` (the model's) or `arkit` (Apple ARKit's 52).
    #[serde(default)]
    pub names: Option<crate::cache::arkit::NameSet>,
}

/// Reads the job sidecar `file` (checked to lie inside `root`).
pub fn read_job(file: &Path, root: &Path) -> Result<JobOptions, SidecarError> {
    check_inside(file, root)?;
    let bytes = crate::confine::read_regular(file, crate::confine::MAX_SMALL_BYTES).map_err(|source| SidecarError::Read {
        file: file.to_path_buf(),
        source,
    })?;
    parse_job(&bytes, file)
}

/// Parses and checks job sidecar bytes; `file` is only used in errors.
pub fn parse_job(bytes: &[u8], file: &Path) -> Result<JobOptions, SidecarError> {
    let parse = |message: String| SidecarError::Parse {
        file: file.to_path_buf(),
        message,
    };
    let j: JobSidecar = serde_json::from_slice(bytes).map_err(|e| parse(e.to_string()))?;
    if j.format != JOB_FORMAT {
        return Err(parse(format!("format is {:?}, expected {JOB_FORMAT:?}", j.format)));
    }
    let options = JobOptions {
        method: j.method,
        expressions: j.expressions,
        formats: j.formats,
        units: j.units,
        names: j.names,
    };
    options.validate(file).map_err(|e| parse(e.to_string()))?;
    Ok(options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_sidecars_are_read_checked_and_kept_inside_the_root() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("root");
        std::fs::create_dir_all(root.join("ingest")).unwrap();
        let scan = root.join("ingest").join("anna.obj");
        assert_eq!(sidecar_path(&scan, "job"), root.join("ingest").join("anna.obj.job.json"));
        let job = sidecar_path(&scan, "job");
        std::fs::write(&job, br#"{"format": "rigsynth.job/1", "method": "transfer", "formats": ["glb"]}"#).unwrap();
        let o = read_job(&job, &root).unwrap();
        assert_eq!(o.method, Some(Method::TRANSFER));
        assert_eq!(sidecars_of(&scan), vec![("job", job.clone())]);
        std::fs::write(&job, br#"{"format": "rigsynth.job/1", "formats": ["fbx"]}"#).unwrap();
        assert!(read_job(&job, &root).unwrap_err().to_string().contains("fbx"));
        std::fs::write(&job, br#"{"format": "rigsynth.job/1", "colour": 3}"#).unwrap();
        assert!(read_job(&job, &root).unwrap_err().to_string().contains("colour"));
        std::fs::write(&job, br#"{"method": "transfer"}"#).unwrap();
        assert!(read_job(&job, &root).unwrap_err().to_string().contains("format"));
        // A link to a file outside the root is refused.
        let outside = d.path().join("secret.json");
        std::fs::write(&outside, br#"{"format": "rigsynth.job/1"}"#).unwrap();
        std::fs::remove_file(&job).unwrap();
        std::os::unix::fs::symlink(&outside, &job).unwrap();
        let e = read_job(&job, &root).unwrap_err();
        assert!(matches!(e, SidecarError::OutsideRoot { .. }), "{e}");
        assert!(e.to_string().contains("outside the root"), "{e}");
    }
}
