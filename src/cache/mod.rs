//! Blendshape caches: a synthesized [`Rig`] written as files for DCCs and engines.
//!
//! ```text
//! OUT/<name>/<name>.glb          glTF 2.0 binary                                [formats::glb]
//! OUT/<name>/<name>.gltf + .bin  glTF 2.0 JSON and its buffer                   [formats::gltf]
//! OUT/<name>/<name>.usda         USD stage, UsdSkel blend shapes                [formats::usda]
//! OUT/<name>/<name>.usdc         the same stage as a USD crate file              [formats::usdc]
//! OUT/<name>/<name>.usdz         USDZ package: the usdc and the preview          [formats::usdz]
//! OUT/<name>/<name>.vat.exr      vertex-animation texture of the deltas         [formats::exr]
//! OUT/<name>/<name>.uvmaps.exr   UV-space delta maps (template with UVs only)   [formats::exr]
//! OUT/<name>/<name>.obj          the neutral as OBJ                             [formats::obj]
//! OUT/<name>/shapes/<expr>.obj   one OBJ per expression                         [formats::obj]
//! OUT/<name>/preview.png         contact sheet of the neutral and every shape   [formats::preview]
//! OUT/<name>/manifest.json       what is in the cache and how it was made       [manifest]
//! ```
//!
//! [`write_cache`] writes everything into a temporary sibling folder `.<name>.tmp-<pid>`,
//! fsyncs every file and folder, then renames it to `OUT/<name>` (replacing an existing cache:
//! the old folder is renamed away, the new one renamed in, the old one removed). A reader never
//! sees a half-written cache, and a failed write leaves no folder behind. Concurrent writes of
//! the same cache name from one process are not supported.
//!
//! Units: the rig's points are in the input's units ([`CacheRequest::units`], default mm). OBJ,
//! USD (with `metersPerUnit`) and the EXR deltas keep them; glTF is in metres. Every format is
//! Y-up, +X right, +Z towards the viewer. `docs/cache-formats.md` describes every file.
//!
//! Each format is one file of [`formats`] (a [`formats::CacheWriter`] in the registry
//! [`formats::WRITERS`]); this module runs the requested writers in the temporary folder and
//! assembles the manifest from what they report.

pub mod arkit;
pub mod data;
pub mod formats;
pub mod manifest;
pub mod names;
pub mod usd;

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;

use crate::atomic::{self, remove_any};
use crate::dataset::Units;
use crate::synth::local_solve::Energy;
use crate::synth::rig::Rig;
use data::{CacheData, DataError};
pub use formats::{CacheFormat, FormatError};
use manifest::{Diagnostics, ExpressionEntry, InputInfo, Manifest, ManifestError, ModelInfo, OutputFile, SolveEntry};

/// The format tag of a cache (manifest `format`, glTF `asset.extras`, USD and EXR metadata).
pub const CACHE_FORMAT: &str = "rigsynth.cache/1";

/// Default size of a UV-space delta map tile, in pixels.
pub const DEFAULT_UV_MAP_SIZE: usize = 256;

/// What to write.
#[derive(Clone, Debug)]
pub struct CacheRequest {
    /// Cache name: the folder `OUT/<name>` and the file stem (see [`names::check_cache_name`]).
    pub name: String,
    /// Formats to write (the manifest is always written), written in registry order.
    pub formats: BTreeSet<CacheFormat>,
    /// Units of the rig's points (the input's units).
    pub units: Units,
    /// The input scan, hashed into the manifest when given (and [`Self::input`] is not).
    pub input_file: Option<PathBuf>,
    /// The input as the caller already read and hashed it (the pipeline: the very bytes it
    /// parsed), recorded as is; takes the place of hashing [`Self::input_file`] again.
    pub input: Option<InputInfo>,
    /// Model id (`rsm-` and 12 hex digits of the content hash), recorded in the manifest's
    /// `model.id`.
    pub model_id: Option<String>,
    /// The model's content hash (sha256, hex), recorded in the manifest's `model.hash`.
    pub model_hash: Option<String>,
    /// Free-form diagnostics recorded in the manifest (`diagnostics.extra`); its `registration`
    /// and `quality` members are moved to the manifest's top-level `registration` and
    /// `quality` (recorded once).
    pub extra: serde_json::Value,
    /// UV-space delta map tile size `S` (pixels, 1 … 8192, and `S² · #S ≤ 2^27`), default 256.
    pub uv_map_size: usize,
}

impl CacheRequest {
    /// A request for the default formats, in mm, with nothing else known.
    pub fn new(name: impl Into<String>) -> CacheRequest {
        CacheRequest {
            name: name.into(),
            formats: CacheFormat::default_set(),
            units: Units::Mm,
            input_file: None,
            input: None,
            model_id: None,
            model_hash: None,
            extra: serde_json::Value::Null,
            uv_map_size: DEFAULT_UV_MAP_SIZE,
        }
    }
}

/// A written cache.
#[derive(Clone, Debug)]
pub struct CacheOutput {
    /// `OUT/<name>`.
    pub dir: PathBuf,
    /// What was written (also in `dir/manifest.json`).
    pub manifest: Manifest,
}

/// Why a cache could not be written. Nothing is left behind when this is returned.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// The cache name fails [`names::check_cache_name`] (empty, over 200 bytes, a leading `.`,
    /// a `/`, `\` or control character).
    #[error("invalid cache name {name:?}: {why}")]
    InvalidName {
        /// The name given.
        name: String,
        /// Which rule it breaks, human-readable.
        why: &'static str,
    },
    /// A `--formats` item names no cache format; the value is the item.
    #[error("unknown cache format {0:?} (expected {list})", list = CacheFormat::accepted_names())]
    UnknownFormat(String),
    /// The rig's shape names cannot be mapped to the requested name set (two shapes map to the
    /// same ARKit name, [`arkit::ArkitError`]).
    #[error("shape names: {0}")]
    Names(String),
    /// The rig cannot be written as a cache ([`CacheData::new`]'s checks).
    #[error(transparent)]
    Data(#[from] DataError),
    /// A format's writer failed (the message is the writer's: the file and what is wrong).
    #[error(transparent)]
    Format(#[from] FormatError),
    /// Hashing the input or an output file, or writing `manifest.json`, failed.
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// A folder operation failed: creating the output or temporary folder, moving the cache
    /// into place, removing a stale folder, or syncing.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The folder or file the operation was on.
        path: PathBuf,
        /// What was being done, e.g. `"cannot move the cache into place"`.
        what: &'static str,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

fn io_err(path: &Path, what: &'static str) -> impl FnOnce(std::io::Error) -> CacheError {
    let path = path.to_path_buf();
    move |source| CacheError::Io { path, what, source }
}

/// Writes the cache of `rig` described by `req` to `out_dir/<req.name>` (see the module
/// documentation). `out_dir` is created if needed.
pub fn write_cache(out_dir: &Path, rig: &Rig, req: &CacheRequest) -> Result<CacheOutput, CacheError> {
    names::check_cache_name(&req.name).map_err(|why| CacheError::InvalidName {
        name: req.name.clone(),
        why,
    })?;
    let data = CacheData::new(rig, req.units)?;
    fs::create_dir_all(out_dir).map_err(io_err(out_dir, "cannot create the output folder"))?;
    let final_dir = out_dir.join(&req.name);
    let tmp = out_dir.join(format!(".{}.tmp-{}", req.name, std::process::id()));
    if fs::symlink_metadata(&tmp).is_ok() {
        remove_any(&tmp).map_err(io_err(&tmp, "cannot remove a stale temporary folder"))?;
    }
    fs::create_dir(&tmp).map_err(io_err(&tmp, "cannot create the temporary folder"))?;
    let manifest = match write_contents(&tmp, &data, req) {
        Ok(m) => m,
        Err(e) => {
            let _ = fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    if let Err(e) = install(&tmp, &final_dir) {
        let _ = fs::remove_dir_all(&tmp);
        return Err(e);
    }
    tracing::info!(dir = %final_dir.display(), files = manifest.outputs.len() + 1, "cache written");
    Ok(CacheOutput { dir: final_dir, manifest })
}

/// Moves the finished, synced folder `tmp` to `final_dir`, replacing what is there.
pub(crate) fn install(tmp: &Path, final_dir: &Path) -> Result<(), CacheError> {
    if fs::symlink_metadata(final_dir).is_err() {
        fs::rename(tmp, final_dir).map_err(io_err(final_dir, "cannot move the cache into place"))?;
        return atomic::sync_parent(final_dir).map_err(io_err(final_dir, "cannot sync the output folder"));
    }
    let name = final_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let old = final_dir.with_file_name(format!(".{name}.old-{}", std::process::id()));
    if fs::symlink_metadata(&old).is_ok() {
        remove_any(&old).map_err(io_err(&old, "cannot remove a stale old cache"))?;
    }
    fs::rename(final_dir, &old).map_err(io_err(final_dir, "cannot move the existing cache away"))?;
    if let Err(source) = fs::rename(tmp, final_dir) {
        let _ = fs::rename(&old, final_dir);
        return Err(CacheError::Io {
            path: final_dir.to_path_buf(),
            what: "cannot move the cache into place",
            source,
        });
    }
    atomic::sync_parent(final_dir).map_err(io_err(final_dir, "cannot sync the output folder"))?;
    if let Err(e) = fs::remove_dir_all(&old) {
        tracing::warn!(path = %old.display(), error = %e, "cache: could not remove the replaced cache");
    }
    Ok(())
}

/// Writes every file into `dir` (the temporary folder) and fsyncs it; returns the manifest.
fn write_contents(dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<Manifest, CacheError> {
    let name = &req.name;
    let rig = data.rig;
    let mut seconds: BTreeMap<String, f64> = rig.seconds.iter().map(|(k, v)| (format!("synth.{k}"), *v)).collect();
    let t_all = Instant::now();
    let mut reports = Vec::with_capacity(req.formats.len());
    for &format in &req.formats {
        let t = Instant::now();
        let report = format
            .writer()
            .write(dir, data, req)
            .map_err(|error| FormatError { format, error })?;
        if report.steps.is_empty() {
            seconds.insert(format!("cache.{}", format.name()), t.elapsed().as_secs_f64());
        }
        for (step, s) in &report.steps {
            seconds.insert(format!("cache.{step}"), *s);
        }
        reports.push(report);
    }

    let t = Instant::now();
    let input = match (&req.input, &req.input_file) {
        (Some(given), _) => Some(given.clone()),
        (None, None) => None,
        (None, Some(path)) => {
            let (bytes, sha256) = manifest::sha256_file(path)?;
            let file = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            Some(InputInfo { file, sha256, bytes })
        }
    };
    let mut extra = req.extra.clone();
    let (registration, quality) = match extra.as_object_mut() {
        Some(o) => (o.remove("registration"), o.remove("quality")),
        None => (None, None),
    };
    let mut outputs = Vec::new();
    for file in reports.iter().flat_map(|r| &r.files) {
        let (bytes, sha256) = manifest::sha256_file(&dir.join(&file.path))?;
        outputs.push(OutputFile {
            path: file.path.clone(),
            kind: file.kind.to_string(),
            bytes,
            sha256,
        });
    }
    seconds.insert("cache.hash".into(), t.elapsed().as_secs_f64());
    seconds.insert("cache.total".into(), t_all.elapsed().as_secs_f64());

    let a = &rig.alignment;
    let solves = rig
        .shapes
        .iter()
        .flat_map(|s| {
            s.solves.iter().map(|(stage, energy, iterations)| SolveEntry {
                expression: s.name.clone(),
                stage: stage.clone(),
                energy: Energy {
                    position: finite_or_zero(energy.position),
                    overlap: finite_or_zero(energy.overlap),
                    consistency: finite_or_zero(energy.consistency),
                    prior: finite_or_zero(energy.prior),
                    total: finite_or_zero(energy.total),
                },
                iterations: *iterations,
            })
        })
        .collect();
    let mesh = data.mesh();
    // Every expression's USD name is recorded, whether a USD file is written or not.
    let usd_names = formats::usda::usd_identifiers(&data.names);
    let mut manifest = Manifest {
        format: CACHE_FORMAT.to_string(),
        rigsynth_version: env!("CARGO_PKG_VERSION").to_string(),
        name: name.clone(),
        input,
        model: ModelInfo {
            id: req.model_id.clone(),
            hash: req.model_hash.clone(),
        },
        method: rig.method.name().to_string(),
        units: req.units.as_str().to_string(),
        meters_per_unit: data.meters_per_unit(),
        up_axis: "Y".to_string(),
        vertices: mesh.n_vertices(),
        faces: mesh.n_faces(),
        has_uvs: mesh.uvs.is_some(),
        expressions: data
            .names
            .iter()
            .enumerate()
            .map(|(index, n)| ExpressionEntry {
                index,
                name: n.clone(),
                usd_name: usd_names[index].clone(),
                obj: None,
            })
            .collect(),
        outputs,
        seconds,
        diagnostics: Diagnostics {
            alignment: json!({"scale": a.scale, "rotation": a.rotation, "translation": a.translation}),
            alignment_rms_mm: finite_or_zero(rig.alignment_rms_mm),
            global_fit_rms_mm: finite_or_zero(rig.global_fit_rms_mm),
            solves,
            fold_guard: rig
                .shapes
                .iter()
                .filter(|s| s.fold_guard_triangles > 0)
                .map(|s| (s.name.clone(), s.fold_guard_triangles))
                .collect(),
            extra,
        },
        registration,
        quality,
        gltf: None,
        usd: None,
        exr: None,
        preview: None,
    };
    for section in reports.into_iter().filter_map(|r| r.section) {
        section.record(&mut manifest);
    }
    manifest::write_manifest(&dir.join("manifest.json"), &manifest)?;
    atomic::sync_file(dir).map_err(io_err(dir, "cannot sync the folder"))?;
    Ok(manifest)
}

/// JSON has no NaN or infinity.
fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}
