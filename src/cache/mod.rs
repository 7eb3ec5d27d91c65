//! Blendshape caches: a synthesized [`Rig`] written as files for DCCs and engines.
//!
//! ```text
//! OUT/<name>/<name>.glb          glTF 2.0 binary (or <name>.gltf + <name>.bin)  [gltf]
//! OUT/<name>/<name>.usda         USD stage, UsdSkel blend shapes                [usd]
//! OUT/<name>/<name>.vat.exr      vertex-animation texture of the deltas         [exr]
//! OUT/<name>/<name>.uvmaps.exr   UV-space delta maps (template with UVs only)   [exr]
//! OUT/<name>/shapes/<expr>.obj   one OBJ per expression (optional)
//! OUT/<name>/preview.png         contact sheet of the neutral and every shape   [preview]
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

pub mod data;
pub mod exr;
pub mod gltf;
pub mod manifest;
pub mod names;
pub mod preview;
pub mod usd;

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Instant;

use serde_json::json;

use crate::atomic;
use crate::dataset::Units;
use crate::mesh::MeshError;
use crate::synth::local_solve::Energy;
use crate::synth::rig::Rig;
use data::{CacheData, DataError};
use manifest::{Diagnostics, ExpressionEntry, ExrInfo, InputInfo, Manifest, ManifestError, ModelInfo, OutputFile, SolveEntry};

/// The format tag of a cache (manifest `format`, glTF `asset.extras`, USD and EXR metadata).
pub const CACHE_FORMAT: &str = "rigsynth.cache/1";

/// Default size of a UV-space delta map tile, in pixels.
pub const DEFAULT_UV_MAP_SIZE: usize = 256;

/// A file format a cache can contain. The manifest is always written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum CacheFormat {
    /// `<name>.glb`.
    Glb,
    /// `<name>.gltf` + `<name>.bin`.
    Gltf,
    /// `<name>.usda`.
    Usda,
    /// `<name>.vat.exr` (+ `<name>.uvmaps.exr` when the template has UVs).
    Exr,
    /// `shapes/<expr>.obj`.
    Obj,
    /// `preview.png`.
    Preview,
}

impl CacheFormat {
    /// Every format.
    pub const ALL: [CacheFormat; 6] = [
        CacheFormat::Glb,
        CacheFormat::Gltf,
        CacheFormat::Usda,
        CacheFormat::Exr,
        CacheFormat::Obj,
        CacheFormat::Preview,
    ];

    /// The name used in lists: `glb`, `gltf`, `usda`, `exr`, `obj`, `preview`.
    pub fn name(self) -> &'static str {
        match self {
            CacheFormat::Glb => "glb",
            CacheFormat::Gltf => "gltf",
            CacheFormat::Usda => "usda",
            CacheFormat::Exr => "exr",
            CacheFormat::Obj => "obj",
            CacheFormat::Preview => "preview",
        }
    }

    /// Parses one name (case-insensitive; `usd` for `usda` and `png` for `preview` too).
    pub fn parse(s: &str) -> Option<CacheFormat> {
        match s.trim().to_ascii_lowercase().as_str() {
            "glb" => Some(CacheFormat::Glb),
            "gltf" => Some(CacheFormat::Gltf),
            "usda" | "usd" => Some(CacheFormat::Usda),
            "exr" => Some(CacheFormat::Exr),
            "obj" => Some(CacheFormat::Obj),
            "preview" | "png" => Some(CacheFormat::Preview),
            _ => None,
        }
    }

    /// The default set: glb, usda, exr, preview (and the manifest, always).
    pub fn default_set() -> BTreeSet<CacheFormat> {
        [CacheFormat::Glb, CacheFormat::Usda, CacheFormat::Exr, CacheFormat::Preview]
            .into_iter()
            .collect()
    }

    /// Parses a comma-separated list such as `glb,usda,obj`. Blanks around items and empty
    /// items are ignored; `manifest` is accepted (it is always written), `default` stands for
    /// [`CacheFormat::default_set`] and `all` for every format. An unknown item is an error.
    pub fn parse_list(list: &str) -> Result<BTreeSet<CacheFormat>, CacheError> {
        let mut out = BTreeSet::new();
        for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            match item.to_ascii_lowercase().as_str() {
                "manifest" => {}
                "default" => out.extend(CacheFormat::default_set()),
                "all" => out.extend(CacheFormat::ALL),
                _ => {
                    out.insert(CacheFormat::parse(item).ok_or_else(|| CacheError::UnknownFormat(item.to_string()))?);
                }
            }
        }
        Ok(out)
    }
}

impl FromStr for CacheFormat {
    type Err = CacheError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        CacheFormat::parse(s).ok_or_else(|| CacheError::UnknownFormat(s.to_string()))
    }
}

impl std::fmt::Display for CacheFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What to write.
#[derive(Clone, Debug)]
pub struct CacheRequest {
    /// Cache name: the folder `OUT/<name>` and the file stem (see [`names::check_cache_name`]).
    pub name: String,
    /// Formats to write (the manifest is always written).
    pub formats: BTreeSet<CacheFormat>,
    /// Units of the rig's points (the input's units).
    pub units: Units,
    /// The input scan, hashed into the manifest when given.
    pub input_file: Option<PathBuf>,
    /// Model id and content hash, recorded in the manifest.
    pub model_id: Option<String>,
    pub model_hash: Option<String>,
    /// Free-form diagnostics recorded in the manifest (`diagnostics.extra`); a
    /// `registration` member is also copied to the manifest's top-level `registration`.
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
    #[error("invalid cache name {name:?}: {why}")]
    InvalidName { name: String, why: &'static str },
    #[error("unknown cache format {0:?} (expected glb, gltf, usda, exr, obj or preview)")]
    UnknownFormat(String),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Gltf(#[from] gltf::GltfError),
    #[error(transparent)]
    Usd(#[from] usd::UsdError),
    #[error(transparent)]
    Exr(#[from] exr::ExrError),
    #[error(transparent)]
    Preview(#[from] preview::PreviewError),
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    #[error(transparent)]
    Obj(#[from] MeshError),
    #[error("{path}: {what}: {source}")]
    Io {
        path: PathBuf,
        what: &'static str,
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

/// Removes a file or a folder tree.
fn remove_any(path: &Path) -> std::io::Result<()> {
    if fs::symlink_metadata(path)?.is_dir() {
        fs::remove_dir_all(path)
    } else {
        fs::remove_file(path)
    }
}

/// Moves the finished, synced folder `tmp` to `final_dir`, replacing what is there.
fn install(tmp: &Path, final_dir: &Path) -> Result<(), CacheError> {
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
    let mut files: Vec<(String, &'static str)> = Vec::new();
    let mut timed = |step: &str, t: Instant| {
        seconds.insert(format!("cache.{step}"), t.elapsed().as_secs_f64());
    };
    let has = |f: CacheFormat| req.formats.contains(&f);

    let usd_names = usd::usd_identifiers(&data.names);
    let obj_stems = names::unique_file_stems(&data.names);

    let mut gltf_layout = None;
    if has(CacheFormat::Glb) {
        let t = Instant::now();
        let file = format!("{name}.glb");
        gltf_layout = Some(gltf::write_glb(&dir.join(&file), data, name)?);
        files.push((file, "glb"));
        timed("glb", t);
    }
    if has(CacheFormat::Gltf) {
        let t = Instant::now();
        let file = format!("{name}.gltf");
        let (layout, _bin) = gltf::write_gltf(&dir.join(&file), data, name)?;
        gltf_layout = Some(layout);
        files.push((file, "gltf"));
        files.push((format!("{name}.bin"), "gltf-bin"));
        timed("gltf", t);
    }
    let mut usd_layout = None;
    if has(CacheFormat::Usda) {
        let t = Instant::now();
        let file = format!("{name}.usda");
        usd_layout = Some(usd::write_usda(&dir.join(&file), data, name)?);
        files.push((file, "usda"));
        timed("usda", t);
    }
    let mut exr_info = None;
    if has(CacheFormat::Exr) {
        let t = Instant::now();
        let file = format!("{name}.vat.exr");
        let vat = exr::write_vat(&dir.join(&file), data)?;
        files.push((file, "vat-exr"));
        timed("vat_exr", t);
        let t = Instant::now();
        let file = format!("{name}.uvmaps.exr");
        let uv_maps = exr::write_uv_maps(&dir.join(&file), data, req.uv_map_size)?;
        if uv_maps.is_some() {
            files.push((file, "uvmaps-exr"));
            timed("uvmaps_exr", t);
        }
        exr_info = Some(ExrInfo { vat, uv_maps });
    }
    if has(CacheFormat::Obj) {
        let t = Instant::now();
        let shapes_dir = dir.join("shapes");
        fs::create_dir(&shapes_dir).map_err(io_err(&shapes_dir, "cannot create the folder"))?;
        for (s, stem) in obj_stems.iter().enumerate() {
            let file = format!("shapes/{stem}.obj");
            let mesh = rig.neutral.with_points(rig.shapes[s].points.clone());
            crate::mesh::io::obj::write_obj(&dir.join(&file), &mesh)?;
            files.push((file, "obj"));
        }
        atomic::sync_file(&shapes_dir).map_err(io_err(&shapes_dir, "cannot sync the folder"))?;
        timed("obj", t);
    }
    let mut preview_layout = None;
    if has(CacheFormat::Preview) {
        let t = Instant::now();
        let file = "preview.png".to_string();
        preview_layout = Some(preview::write_preview(&dir.join(&file), data)?);
        files.push((file, "preview"));
        timed("preview", t);
    }

    let t = Instant::now();
    let input = match &req.input_file {
        None => None,
        Some(path) => {
            let (bytes, sha256) = manifest::sha256_file(path)?;
            let file = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            Some(InputInfo { file, sha256, bytes })
        }
    };
    let mut outputs = Vec::with_capacity(files.len());
    for (path, kind) in files {
        let (bytes, sha256) = manifest::sha256_file(&dir.join(&path))?;
        outputs.push(OutputFile {
            path,
            kind: kind.to_string(),
            bytes,
            sha256,
        });
    }
    timed("hash", t);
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
    let manifest = Manifest {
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
                obj: has(CacheFormat::Obj).then(|| format!("shapes/{}.obj", obj_stems[index])),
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
            extra: req.extra.clone(),
        },
        registration: req.extra.get("registration").cloned(),
        quality: req.extra.get("quality").cloned(),
        gltf: gltf_layout,
        usd: usd_layout,
        exr: exr_info,
        preview: preview_layout,
    };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_lists() {
        assert_eq!(
            CacheFormat::parse_list("glb, usda,exr").unwrap(),
            [CacheFormat::Glb, CacheFormat::Usda, CacheFormat::Exr].into()
        );
        assert_eq!(CacheFormat::parse_list("default").unwrap(), CacheFormat::default_set());
        assert_eq!(CacheFormat::parse_list("manifest").unwrap(), BTreeSet::new());
        assert_eq!(CacheFormat::parse_list("all").unwrap().len(), 6);
        assert_eq!(
            CacheFormat::parse_list("GLB,,png").unwrap(),
            [CacheFormat::Glb, CacheFormat::Preview].into()
        );
        assert!(matches!(CacheFormat::parse_list("glb,fbx"), Err(CacheError::UnknownFormat(f)) if f == "fbx"));
        for f in CacheFormat::ALL {
            assert_eq!(f.name().parse::<CacheFormat>().unwrap(), f);
        }
    }
}
