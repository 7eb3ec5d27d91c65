//! `manifest.json`: what is in a cache and how it was made (format tag `rigsynth.cache/1`,
//! schema `schemas/cache-manifest.schema.json`, fields described in `docs/cache-formats.md`).
//!
//! The manifest lists every other file of the cache with its size and SHA-256, so a reader can
//! check a cache ([`verify_cache`]). Fields are only ever added, never renamed.

use std::collections::BTreeMap;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

pub use super::formats::exr::ExrInfo;
use super::formats::gltf::GltfLayout;
use super::formats::preview::PreviewLayout;
use super::formats::usda::UsdLayout;
use crate::atomic;

/// Problems reading, writing or checking a manifest.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// A file could not be read: the manifest, a file being hashed, or a cache folder being
    /// listed by [`verify_cache`].
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file or folder that could not be read.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: io::Error,
    },
    /// The manifest could not be serialized or written (atomically).
    #[error("{file}: cannot write: {source}")]
    Write {
        /// Path of the manifest being written.
        file: PathBuf,
        /// The underlying I/O error (or the serializer's, wrapped).
        #[source]
        source: io::Error,
    },
    /// The manifest is not JSON of the manifest's shape.
    #[error("{file}: not a valid cache manifest: {source}")]
    Parse {
        /// Path of the manifest.
        file: PathBuf,
        /// The `serde_json` error.
        #[source]
        source: serde_json::Error,
    },
    /// The manifest's `format` is not [`super::CACHE_FORMAT`].
    #[error("{file}: format is {found:?}, expected {expected:?}")]
    Format {
        /// Path of the manifest.
        file: PathBuf,
        /// The `format` the manifest has.
        found: String,
        /// The format tag this version reads, `rigsynth.cache/1`.
        expected: &'static str,
    },
    /// [`verify_cache`] found the folder disagreeing with the manifest: a listed file with
    /// another size or SHA-256, an unlisted file, or an output path with an empty, `.` or `..`
    /// component.
    #[error("{file}: {what}")]
    Mismatch {
        /// The file that disagrees (the manifest itself for a bad output path).
        file: PathBuf,
        /// What disagrees, human-readable.
        what: String,
    },
}

/// The input the rig was synthesized from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputInfo {
    /// File name (no folder).
    pub file: String,
    /// SHA-256 of the file's bytes, lowercase hex.
    pub sha256: String,
    /// Size in bytes.
    pub bytes: u64,
}

/// The model the rig was synthesized with.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModelInfo {
    /// Short model id, `rsm-` and the first 12 hex digits of the content hash.
    pub id: Option<String>,
    /// The model file's content hash (sha256, hex), verified over the bytes the model was read
    /// from.
    pub hash: Option<String>,
}

/// One expression of the cache.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ExpressionEntry {
    /// Position in model order (= glTF target, USD blend shape, VAT block, UV tile).
    pub index: usize,
    /// The name, unchanged (glTF `targetNames`).
    pub name: String,
    /// The USD blend shape name (an identifier; see `formats::usda::usd_identifiers`), also
    /// when no USD file was written.
    pub usd_name: String,
    /// `shapes/<file>.obj` when OBJs were written (filled by the `obj` format).
    pub obj: Option<String>,
}

/// One file of the cache.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct OutputFile {
    /// Path relative to the cache folder, `/`-separated.
    pub path: String,
    /// What it is: `glb`, `gltf`, `gltf-bin`, `usda`, `usdc`, `usdz`, `vat-exr`, `uvmaps-exr`, `obj`, `preview`
    /// (the kinds the formats' writers report).
    pub kind: String,
    /// Size in bytes.
    pub bytes: u64,
    /// SHA-256, lowercase hex.
    pub sha256: String,
}

/// Solver diagnostics of one shape.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveEntry {
    /// Name of the expression the solve was for.
    pub expression: String,
    /// Which solve: `local_expression` (Eq. 10 models) or `local_identity` (Eq. 12 models).
    pub stage: String,
    /// The energy terms at the solution (mm², except the consistency term).
    pub energy: crate::synth::local_solve::Energy,
    /// Rounds of the solver's alternation (Eq. 13–16).
    pub iterations: usize,
}

/// How well the input was fitted.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Diagnostics {
    /// Input → model-frame similarity: `scale`, row-major `rotation`, `translation`.
    pub alignment: serde_json::Value,
    /// RMS alignment residual over the rigid vertices (model mm).
    pub alignment_rms_mm: f64,
    /// RMS distance between the neutral and its global model fit (mm).
    pub global_fit_rms_mm: f64,
    /// Every solve of every shape.
    pub solves: Vec<SolveEntry>,
    /// Per expression where the fold guard acted: the folded triangles it found (absent:
    /// none, or a cache from before the guard).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub fold_guard: std::collections::BTreeMap<String, usize>,
    /// Free-form diagnostics passed by the caller (`CacheRequest::extra`).
    pub extra: serde_json::Value,
}

/// The whole manifest. The format sections (`gltf`, `usd`, `exr`, `preview`) are filled by the
/// formats' writers ([`super::formats::ManifestSection`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Always `rigsynth.cache/1`.
    pub format: String,
    /// Version of the rigsynth that wrote the cache (the crate version).
    pub rigsynth_version: String,
    /// The cache name (folder and file stem).
    pub name: String,
    /// The input scan (file name, SHA-256, size); `None` when the caller gave none.
    pub input: Option<InputInfo>,
    /// Id and content hash of the model that made the rig.
    pub model: ModelInfo,
    /// Synthesis method name (e.g. `global-local`).
    pub method: String,
    /// Units of the rig's points (`mm`, `cm` or `m`): OBJ, USD stage units, EXR deltas.
    pub units: String,
    /// Metres per unit of `units`.
    pub meters_per_unit: f64,
    /// Always `Y`.
    pub up_axis: String,
    /// `#V` of the template.
    pub vertices: usize,
    /// `#F` polygons of the template.
    pub faces: usize,
    /// Whether the template has UVs.
    pub has_uvs: bool,
    /// The expressions in model order.
    pub expressions: Vec<ExpressionEntry>,
    /// Every file of the cache but the manifest itself.
    pub outputs: Vec<OutputFile>,
    /// Seconds per stage: `synth.<stage>` from the synthesis, `cache.<step>` from writing.
    pub seconds: BTreeMap<String, f64>,
    /// How well the input was fitted: alignment, global fit, solves, fold guard.
    pub diagnostics: Diagnostics,
    /// Registration residuals of the input, when the caller passed them
    /// (`extra.registration`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub registration: Option<serde_json::Value>,
    /// How good the rig is expected to be: per expression the model's held-out error for the
    /// method used (`expected_error`), and the extrapolation check of this neutral
    /// (`synth::quality::RigQuality`; copied from `diagnostics.extra.quality`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<serde_json::Value>,
    /// The glTF layout (vertices, triangles, targets), when `gltf` or `glb` was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gltf: Option<GltfLayout>,
    /// The USD stage's prim paths and blend shapes, when `usda` was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub usd: Option<UsdLayout>,
    /// The VAT and UV-map layouts, when `exr` was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exr: Option<ExrInfo>,
    /// The contact sheet's size and tiles, when `preview` was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preview: Option<PreviewLayout>,
}

/// Size and SHA-256 (lowercase hex) of a file, streamed.
pub fn sha256_file(path: &Path) -> Result<(u64, String), ManifestError> {
    let read = |source| ManifestError::Read {
        file: path.to_path_buf(),
        source,
    };
    let (mut f, _) = crate::confine::open_regular(path).map_err(read)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut total = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(read)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        total += n as u64;
    }
    Ok((total, hex::encode(hasher.finalize())))
}

/// Writes `manifest` as pretty JSON to `path`, atomically.
pub fn write_manifest(path: &Path, manifest: &Manifest) -> Result<(), ManifestError> {
    let mut text = serde_json::to_vec_pretty(manifest).map_err(|e| ManifestError::Write {
        file: path.to_path_buf(),
        source: io::Error::other(e),
    })?;
    text.push(b'\n');
    atomic::write_file(path, &text).map_err(|source| ManifestError::Write {
        file: path.to_path_buf(),
        source,
    })
}

/// Reads a manifest and checks its format tag.
pub fn read_manifest(path: &Path) -> Result<Manifest, ManifestError> {
    let bytes = crate::confine::read_regular(path, crate::confine::MAX_SMALL_BYTES).map_err(|source| ManifestError::Read {
        file: path.to_path_buf(),
        source,
    })?;
    let m: Manifest = serde_json::from_slice(&bytes).map_err(|source| ManifestError::Parse {
        file: path.to_path_buf(),
        source,
    })?;
    if m.format != super::CACHE_FORMAT {
        return Err(ManifestError::Format {
            file: path.to_path_buf(),
            found: m.format,
            expected: super::CACHE_FORMAT,
        });
    }
    Ok(m)
}

/// Reads `<dir>/manifest.json` and checks that every listed file exists with the listed size
/// and SHA-256, and that the folder holds no unlisted file.
pub fn verify_cache(dir: &Path) -> Result<Manifest, ManifestError> {
    let m = read_manifest(&dir.join("manifest.json"))?;
    let mut listed = std::collections::BTreeSet::new();
    for out in &m.outputs {
        if out.path.split('/').any(|c| c.is_empty() || c == "." || c == "..") {
            return Err(ManifestError::Mismatch {
                file: dir.join("manifest.json"),
                what: format!("bad output path {:?}", out.path),
            });
        }
        let file = dir.join(&out.path);
        let (bytes, sha) = sha256_file(&file)?;
        if bytes != out.bytes || sha != out.sha256 {
            return Err(ManifestError::Mismatch {
                file,
                what: format!(
                    "is {bytes} bytes with SHA-256 {sha}, the manifest says {} bytes, {}",
                    out.bytes, out.sha256
                ),
            });
        }
        listed.insert(file);
    }
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|source| ManifestError::Read { file: d.clone(), source })?;
        for e in entries {
            let p = e.map_err(|source| ManifestError::Read { file: d.clone(), source })?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p != dir.join("manifest.json") && !listed.contains(&p) {
                return Err(ManifestError::Mismatch {
                    file: p,
                    what: "is not listed in the manifest".into(),
                });
            }
        }
    }
    Ok(m)
}
