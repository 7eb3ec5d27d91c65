//! The model file: one safetensors file (little-endian arrays + a JSON header, readable from
//! Python with `safetensors.numpy.load_file`) holding the template, the global and local models,
//! the patch layout and markers. Its `__metadata__` has one key, `rigsynth`, whose value is the
//! [`ModelInfo`] JSON, with a sha256 content hash over the info and every array.
//!
//! Loading reads the file into memory once ([`ModelBytes`]; never memory-mapped, so a model file
//! replaced or truncated underneath cannot crash the process) and the two big arrays
//! (`global.core`, `local.tensors`) are used in place from those bytes, never copied, so several
//! workers share one model. With `verify` the content hash is recomputed over what was read, so
//! the model in use is exactly the one its hash names. Layout: `docs/formats.md`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use faer::Mat;
use rayon::prelude::*;
use safetensors::tensor::{Dtype, TensorView};
use sha2::{Digest, Sha256};

use crate::mesh::{Mesh, Uvs};
use crate::model::buffer::{Floats, ModelBytes};
use crate::model::global::GlobalModel;
use crate::model::local::LocalModel;
use crate::model::patches::{Patch, PatchLayout};
use crate::model::tucker::Tucker;
use crate::model::{Model, ModelInfo};

/// The format tag of model files this version reads and writes.
pub const MODEL_FORMAT: &str = "rigsynth.model/1";
const META_KEY: &str = "rigsynth";

/// Errors of reading and writing model files; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The file could not be opened, read or written (not a regular file, too large, disk full, …).
    #[error("{file}: cannot access the model file: {source}")]
    Io {
        /// Path of the model file, as given.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file has no valid safetensors header.
    #[error("{file}: not a rigsynth model (not a safetensors file: {detail})")]
    NotSafetensors {
        /// Path of the model file, as given.
        file: PathBuf,
        /// The safetensors reader's message.
        detail: String,
    },
    /// The safetensors header has no `rigsynth` metadata key (a safetensors file of another tool).
    #[error("{file}: not a rigsynth model (no \"rigsynth\" metadata)")]
    NoMetadata {
        /// Path of the model file, as given.
        file: PathBuf,
    },
    /// The metadata's `format` is not [`MODEL_FORMAT`] (a model of another rigsynth version).
    #[error(
        "{file}: model format {found:?} is not supported by this rigsynth (reads {MODEL_FORMAT:?}); retrain the model with this version"
    )]
    Version {
        /// Path of the model file, as given.
        file: PathBuf,
        /// The `format` the file has (`"(none)"` when missing).
        found: String,
    },
    /// The metadata or an array is invalid: not JSON, a missing array, a wrong type or shape, data
    /// beyond the end of the file.
    #[error("{file}: corrupt model: {what}")]
    Corrupt {
        /// Path of the model file, as given.
        file: PathBuf,
        /// What is wrong, human-readable.
        what: String,
    },
    /// With verification, the content hash recomputed over the file differs from the stored one.
    #[error("{file}: content hash mismatch (stored {stored}, computed {computed}): the file was modified or damaged")]
    Hash {
        /// Path of the model file, as given.
        file: PathBuf,
        /// The hash stored in the metadata (sha256, hex).
        stored: String,
        /// The hash computed over what was read (sha256, hex).
        computed: String,
    },
}

/// One array to write.
struct Array<'a> {
    dtype: Dtype,
    shape: Vec<usize>,
    data: ArrayData<'a>,
}

/// An array's values: borrowed from the model where it holds them as stored, else owned (built
/// for the file). Saving must not copy the model's large arrays (the local models' tensors are
/// gigabytes at 95 000 vertices): their bytes are viewed in place.
enum ArrayData<'a> {
    Borrowed(&'a [u8]),
    F32(Vec<f32>),
    F64(Vec<f64>),
    U32(Vec<u32>),
}

// The file is little-endian; values are viewed in memory as they are.
const _: () = assert!(
    cfg!(target_endian = "little"),
    "model files are little-endian: a big-endian build needs byte swapping here"
);

impl Array<'_> {
    fn bytes(&self) -> &[u8] {
        match &self.data {
            ArrayData::Borrowed(b) => b,
            ArrayData::F32(v) => bytemuck::cast_slice(v),
            ArrayData::F64(v) => bytemuck::cast_slice(v),
            ArrayData::U32(v) => bytemuck::cast_slice(v),
        }
    }
}

fn f32s(shape: Vec<usize>, v: &[f32]) -> Array<'_> {
    Array {
        dtype: Dtype::F32,
        shape,
        data: ArrayData::Borrowed(bytemuck::cast_slice(v)),
    }
}
fn f64s(shape: Vec<usize>, v: &[f64]) -> Array<'_> {
    Array {
        dtype: Dtype::F64,
        shape,
        data: ArrayData::Borrowed(bytemuck::cast_slice(v)),
    }
}
fn u32s(shape: Vec<usize>, v: &[u32]) -> Array<'_> {
    Array {
        dtype: Dtype::U32,
        shape,
        data: ArrayData::Borrowed(bytemuck::cast_slice(v)),
    }
}
fn f32s_owned(shape: Vec<usize>, v: Vec<f32>) -> Array<'static> {
    Array {
        dtype: Dtype::F32,
        shape,
        data: ArrayData::F32(v),
    }
}
fn f64s_owned(shape: Vec<usize>, v: Vec<f64>) -> Array<'static> {
    Array {
        dtype: Dtype::F64,
        shape,
        data: ArrayData::F64(v),
    }
}
fn u32s_owned(shape: Vec<usize>, v: Vec<u32>) -> Array<'static> {
    Array {
        dtype: Dtype::U32,
        shape,
        data: ArrayData::U32(v),
    }
}
fn mat_rows(m: &Mat<f64>) -> Vec<f64> {
    (0..m.nrows()).flat_map(|r| (0..m.ncols()).map(move |c| m[(r, c)])).collect()
}

fn arrays(model: &Model) -> Vec<(String, Array<'_>)> {
    let t = &model.template;
    let nv = t.n_vertices();
    let g = &model.global.tucker;
    let mut a: Vec<(String, Array<'_>)> = Vec::new();
    let pts: Vec<f32> = t.points.iter().flat_map(|p| p.map(|x| x as f32)).collect();
    a.push(("template.points".into(), f32s_owned(vec![nv, 3], pts)));
    a.push(("template.face_offsets".into(), u32s(vec![t.face_offsets.len()], &t.face_offsets)));
    a.push(("template.face_indices".into(), u32s(vec![t.face_indices.len()], &t.face_indices)));
    if let Some(uv) = &t.uvs {
        let c: Vec<f32> = uv.coords.iter().flat_map(|p| p.map(|x| x as f32)).collect();
        a.push(("template.uv_coords".into(), f32s_owned(vec![uv.coords.len(), 2], c)));
        a.push((
            "template.uv_indices".into(),
            u32s(vec![uv.corner_indices.len()], &uv.corner_indices),
        ));
    }
    a.push(("global.mean".into(), f64s(vec![3 * nv], &model.global.mean)));
    a.push((
        "global.core".into(),
        f32s(vec![g.rank_identity(), g.rank_expression(), g.n_features], &g.core),
    ));
    a.push((
        "global.u_identity".into(),
        f64s_owned(vec![g.u_identity.nrows(), g.u_identity.ncols()], mat_rows(&g.u_identity)),
    ));
    a.push((
        "global.u_expression".into(),
        f64s_owned(vec![g.u_expression.nrows(), g.u_expression.ncols()], mat_rows(&g.u_expression)),
    ));
    a.push(("global.sv_identity".into(), f64s(vec![g.sv_identity.len()], &g.sv_identity)));
    a.push(("global.sv_expression".into(), f64s(vec![g.sv_expression.len()], &g.sv_expression)));
    a.push(("vertex_motion".into(), f32s(vec![nv], &model.vertex_motion)));
    if !model.regression_labels.is_empty() {
        let flat: Vec<u32> = model.regression_labels.iter().flatten().copied().collect();
        a.push((
            "regression.labels".into(),
            u32s_owned(vec![model.regression_labels.len(), nv], flat),
        ));
    }
    a.push(("markers".into(), u32s(vec![model.markers.len()], &model.markers)));
    a.push(("eval_vertices".into(), u32s(vec![model.eval_vertices.len()], &model.eval_vertices)));
    let l = &model.layout;
    a.push(("patches.labels".into(), u32s(vec![nv], &l.labels)));
    let mut offsets = vec![0u32];
    let mut verts = Vec::new();
    let mut weights = Vec::new();
    for p in &l.patches {
        verts.extend_from_slice(&p.vertices);
        weights.extend_from_slice(&p.weights);
        offsets.push(verts.len() as u32);
    }
    a.push(("patches.offsets".into(), u32s_owned(vec![offsets.len()], offsets)));
    a.push(("patches.vertices".into(), u32s_owned(vec![verts.len()], verts)));
    a.push(("patches.weights".into(), f32s_owned(vec![weights.len()], weights)));
    // Concatenated into vectors of exactly their size: collected from a flat iterator the
    // vector grew by doubling, up to twice the local tensors (2 GB at paper scale) and a
    // reallocation's two buffers at once — the peak of a paper-scale `train`.
    // The patches copied in parallel into their places of a zeroed (untouched until
    // written) vector.
    let concat = |part: &(dyn Fn(&crate::model::local::LocalModel) -> &[f32] + Sync)| {
        let mut out = vec![0f32; model.local.iter().map(|m| part(m).len()).sum()];
        let mut places = Vec::with_capacity(model.local.len());
        let mut rest = out.as_mut_slice();
        for m in &model.local {
            let (place, tail) = rest.split_at_mut(part(m).len());
            places.push(place);
            rest = tail;
        }
        places
            .into_par_iter()
            .zip(&model.local)
            .for_each(|(place, m)| place.copy_from_slice(part(m)));
        out
    };
    let means: Vec<f32> = concat(&|m| &m.mean);
    let tensors: Vec<f32> = concat(&|m| &m.tensor);
    a.push(("local.means".into(), f32s_owned(vec![means.len()], means)));
    a.push(("local.tensors".into(), f32s_owned(vec![tensors.len()], tensors)));
    a.push((
        "local.energy".into(),
        f64s_owned(vec![model.local.len()], model.local.iter().map(|m| m.energy).collect::<Vec<_>>()),
    ));
    a
}

fn dtype_name(d: Dtype) -> &'static str {
    match d {
        Dtype::F32 => "F32",
        Dtype::F64 => "F64",
        Dtype::U32 => "U32",
        _ => "other",
    }
}

/// Where the info JSON records how long training took (seconds): left out of the content
/// hash, so that two trainings of the same data with the same settings give the same model id
/// (idempotent re-runs keyed on it).
const TIMING_KEYS: [&[&str]; 3] = [&["seconds"], &["regression", "seconds"], &["validation", "seconds"]];

/// sha256 over the info JSON (keys sorted, with an empty hash, without the training times of
/// [`TIMING_KEYS`]) and every array in name order. The JSON is taken as stored, so a model
/// keeps its hash when a later rigsynth adds fields to [`ModelInfo`].
fn content_hash<'a>(info: &serde_json::Value, arrays: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>) -> String {
    let mut info = info.clone();
    for path in TIMING_KEYS {
        let Some((last, parents)) = path.split_last() else { continue };
        let mut node = Some(&mut info);
        for p in parents {
            node = node.and_then(|n| n.get_mut(*p));
        }
        if let Some(o) = node.and_then(|n| n.as_object_mut()) {
            o.remove(*last);
        }
    }
    content_hash_with_times(&info, arrays)
}

/// [`content_hash`] with the training times kept: the hash of models saved before 0.1.0's
/// deterministic ids (still accepted when they are loaded).
fn content_hash_with_times<'a>(info: &serde_json::Value, arrays: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>) -> String {
    let mut info = info.clone();
    if let Some(o) = info.as_object_mut() {
        o.insert("content_hash".into(), serde_json::Value::String(String::new()));
    }
    hash_with(&serde_json::to_vec(&info).unwrap_or_default(), arrays)
}

/// sha256 over `info_bytes` and every array in name order.
fn hash_with<'a>(info_bytes: &[u8], arrays: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>) -> String {
    let mut h = Sha256::new();
    h.update(info_bytes);
    let mut list: Vec<_> = arrays.collect();
    list.sort_by(|a, b| a.0.cmp(b.0));
    for (name, dtype, shape, bytes) in list {
        h.update(name.as_bytes());
        h.update(dtype_name(dtype).as_bytes());
        for s in shape {
            h.update((*s as u64).to_le_bytes());
        }
        h.update(bytes);
    }
    hex::encode(h.finalize())
}

/// Writes `model` to `path` atomically (temporary sibling, fsync, rename) and returns the
/// content hash, which is also stored in `model.info`.
///
/// The hash and the write run side by side: the file is written with a placeholder of the
/// hash's length in its metadata, which is then overwritten in place ([`patch_hash`]); the
/// header keeps its length, so no offset moves. At paper scale (3 GB) hashing and writing took
/// about 2 s each, one after the other.
pub fn save_model(model: &mut Model, path: &Path) -> Result<String, ModelFileError> {
    let io = |source| ModelFileError::Io {
        file: path.to_path_buf(),
        source,
    };
    // A private temporary folder named like every temporary (`.<name>.tmp-<pid>`, which the
    // daemon's sweep recognises): safetensors writes through a temporary of its own, named
    // without our pid, in the folder of the file it is given, and a run killed while saving
    // would leave that one (3 GB at paper scale) beside the model.
    let tmp_dir = crate::atomic::temp_sibling(path);
    if std::fs::symlink_metadata(&tmp_dir).is_ok() {
        crate::atomic::remove_any(&tmp_dir).map_err(io)?;
    }
    std::fs::create_dir(&tmp_dir).map_err(io)?;
    let tmp = tmp_dir.join("model.rsm");
    // The arrays borrow the model (no copy of its large arrays), so the hash goes into a copy
    // of the info for the file and into the model once they are written.
    let clock = std::time::Instant::now();
    let (hash, written) = {
        let arrays = arrays(model);
        let mut info = model.info.clone();
        info.content_hash = HASH_PLACEHOLDER.to_string();
        let hash = || {
            let h = content_hash(
                &serde_json::to_value(&model.info).unwrap_or_default(),
                arrays.iter().map(|(n, a)| (n.as_str(), a.dtype, a.shape.as_slice(), a.bytes())),
            );
            tracing::debug!(seconds = clock.elapsed().as_secs_f64(), "model file: content hash");
            h
        };
        let write = || -> Result<(), ModelFileError> {
            let meta = serde_json::to_string(&info).map_err(|e| io(std::io::Error::other(e)))?;
            let views: Vec<(String, TensorView<'_>)> = arrays
                .iter()
                .map(|(n, a)| TensorView::new(a.dtype, a.shape.clone(), a.bytes()).map(|v| (n.clone(), v)))
                .collect::<Result<_, _>>()
                .map_err(|e| io(std::io::Error::other(e.to_string())))?;
            safetensors::serialize_to_file(views, Some(HashMap::from([(META_KEY.to_string(), meta)])), &tmp)
                .map_err(|e| io(std::io::Error::other(e.to_string())))?;
            tracing::debug!(seconds = clock.elapsed().as_secs_f64(), "model file: written");
            Ok(())
        };
        rayon::join(hash, write)
    };
    let done = written
        .and_then(|()| patch_hash(&tmp, &hash).map_err(io))
        .and_then(|()| crate::atomic::sync_file(&tmp).map_err(io))
        .and_then(|()| crate::atomic::commit(&tmp, path).map_err(io));
    if let Err(e) = done {
        let _ = std::fs::remove_dir_all(&tmp_dir);
        return Err(e);
    }
    std::fs::remove_dir(&tmp_dir).map_err(io)?;
    tracing::debug!(seconds = clock.elapsed().as_secs_f64(), "model file: synced and renamed");
    model.info.content_hash = hash.clone();
    Ok(hash)
}

/// What the metadata of a model file being written holds in place of its content hash: as
/// long as a sha256 in hex.
const HASH_PLACEHOLDER: &str = "0000000000000000000000000000000000000000000000000000000000000000";

/// Overwrites [`HASH_PLACEHOLDER`] in the metadata of the safetensors file `tmp` with `hash`
/// (same length). The metadata is JSON inside the header's JSON, so its own quotes are
/// escaped there: the `content_hash` key appears as `content_hash\":\"`, which no quote inside
/// a value (escaped twice) can imitate; it must appear exactly once.
fn patch_hash(tmp: &Path, hash: &str) -> std::io::Result<()> {
    use std::io::Read;
    use std::os::unix::fs::FileExt;
    if hash.len() != HASH_PLACEHOLDER.len() {
        return Err(std::io::Error::other(format!("a content hash of {} characters", hash.len())));
    }
    let mut f = std::fs::OpenOptions::new().read(true).write(true).open(tmp)?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)?;
    let n = usize::try_from(u64::from_le_bytes(len)).map_err(std::io::Error::other)?;
    let mut header = vec![0u8; n];
    f.read_exact(&mut header)?;
    let needle = format!("content_hash\\\":\\\"{HASH_PLACEHOLDER}");
    let found: Vec<usize> = header
        .windows(needle.len())
        .enumerate()
        .filter(|(_, w)| *w == needle.as_bytes())
        .map(|(k, _)| k)
        .collect();
    let [at] = found[..] else {
        return Err(std::io::Error::other(format!(
            "the written header holds the hash's placeholder {} times, not once",
            found.len()
        )));
    };
    f.write_all_at(hash.as_bytes(), (8 + at + needle.len() - HASH_PLACEHOLDER.len()) as u64)
}

/// Reads and validates a model file (a regular file, read into memory once). With `verify`,
/// the content hash is recomputed over what was read (about a second per GB) and a mismatch
/// refuses the file.
pub fn load_model(path: &Path, verify: bool) -> Result<Model, ModelFileError> {
    let io = |source| ModelFileError::Io {
        file: path.to_path_buf(),
        source,
    };
    let (f, len) = crate::confine::open_regular(path).map_err(io)?;
    let len = usize::try_from(len).map_err(|_| io(std::io::Error::other("the file is too large for this machine")))?;
    let bytes = ModelBytes::read_from(std::io::BufReader::with_capacity(1 << 20, f), len).map_err(io)?;
    model_from_bytes(Arc::new(bytes), verify, path)
}

/// A model from the bytes of a model file (see [`load_model`]); `path` names it in errors.
pub fn parse_model(bytes: &[u8], verify: bool, path: &Path) -> Result<Model, ModelFileError> {
    model_from_bytes(Arc::new(ModelBytes::from_slice(bytes)), verify, path)
}

fn model_from_bytes(map: Arc<ModelBytes>, verify: bool, path: &Path) -> Result<Model, ModelFileError> {
    let file = path.to_path_buf();
    let corrupt = |what: String| ModelFileError::Corrupt { file: file.clone(), what };
    let (header_len, meta) = safetensors::SafeTensors::read_metadata(&map[..]).map_err(|e| ModelFileError::NotSafetensors {
        file: file.clone(),
        detail: e.to_string(),
    })?;
    let data_start = 8 + header_len;
    let info_json = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_KEY))
        .ok_or(ModelFileError::NoMetadata { file: file.clone() })?;
    let raw: serde_json::Value = serde_json::from_str(info_json).map_err(|e| corrupt(format!("metadata is not JSON: {e}")))?;
    let found = raw.get("format").and_then(|f| f.as_str()).unwrap_or("(none)").to_string();
    if found != MODEL_FORMAT {
        return Err(ModelFileError::Version { file, found });
    }
    let info: ModelInfo = serde_json::from_value(raw.clone()).map_err(|e| corrupt(format!("metadata: {e}")))?;
    let tensors = meta.tensors();
    let get = |name: &str, dtype: Dtype| -> Result<(&[usize], std::ops::Range<usize>), ModelFileError> {
        let t = tensors.get(name).ok_or_else(|| corrupt(format!("array {name} is missing")))?;
        if t.dtype != dtype {
            return Err(corrupt(format!("array {name} has type {:?}, expected {:?}", t.dtype, dtype)));
        }
        let (a, b) = t.data_offsets;
        let r = data_start.saturating_add(a)..data_start.saturating_add(b);
        if r.end > map.len() || a > b {
            return Err(corrupt(format!("array {name} lies outside the file (truncated?)")));
        }
        Ok((t.shape.as_slice(), r))
    };
    let u32v = |name: &str| -> Result<Vec<u32>, ModelFileError> {
        let (_, r) = get(name, Dtype::U32)?;
        Ok(map[r]
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    };
    let f64v = |name: &str| -> Result<(Vec<usize>, Vec<f64>), ModelFileError> {
        let (s, r) = get(name, Dtype::F64)?;
        Ok((
            s.to_vec(),
            map[r]
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                .collect(),
        ))
    };
    let f32v = |name: &str| -> Result<Floats, ModelFileError> {
        let (_, r) = get(name, Dtype::F32)?;
        let len = (r.end - r.start) / 4;
        Ok(Floats::shared(map.clone(), r.start, len).unwrap_or_else(|| {
            Floats::owned(
                map[r]
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            )
        }))
    };
    if verify {
        let mut list = Vec::new();
        for (name, t) in &tensors {
            let (a, b) = t.data_offsets;
            if a > b || data_start.checked_add(b).is_none_or(|end| end > map.len()) {
                return Err(corrupt(format!("array {name} lies outside the file (truncated?)")));
            }
            list.push((name.as_str(), t.dtype, t.shape.as_slice(), &map[data_start + a..data_start + b]));
        }
        let computed = content_hash(&raw, list.iter().copied());
        // Models saved before the hash was taken over sorted keys: the stored text itself
        // with the hash emptied.
        let legacy = || {
            hash_with(
                info_json
                    .replace(&format!("\"content_hash\":\"{}\"", info.content_hash), "\"content_hash\":\"\"")
                    .as_bytes(),
                list.iter().copied(),
            )
        };
        if computed != info.content_hash
            && content_hash_with_times(&raw, list.iter().copied()) != info.content_hash
            && legacy() != info.content_hash
        {
            return Err(ModelFileError::Hash {
                file,
                stored: info.content_hash.clone(),
                computed,
            });
        }
    }

    // Template.
    let pts = f32v("template.points")?;
    let nv = pts.len() / 3;
    let points: Vec<[f64; 3]> = pts.chunks_exact(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect();
    let mut template = Mesh {
        points,
        face_offsets: u32v("template.face_offsets")?,
        face_indices: u32v("template.face_indices")?,
        uvs: None,
    };
    if tensors.contains_key("template.uv_coords") {
        let c = f32v("template.uv_coords")?;
        template.uvs = Some(Uvs {
            coords: c.chunks_exact(2).map(|c| [c[0] as f64, c[1] as f64]).collect(),
            corner_indices: u32v("template.uv_indices")?,
        });
    }
    template.validate(path).map_err(|e| corrupt(format!("template: {e}")))?;

    // Global model.
    let (ni, ne) = (info.identities.len(), info.expressions.len());
    let mean = f64v("global.mean")?.1;
    let (su, u_id) = f64v("global.u_identity")?;
    let (se, u_exp) = f64v("global.u_expression")?;
    let core = f32v("global.core")?;
    let (cs, _) = get("global.core", Dtype::F32)?;
    if ni < 2 || ne < 1 {
        return Err(corrupt(format!(
            "{ni} identities and {ne} expressions (a model needs at least 2 and 1)"
        )));
    }
    if mean.len() != 3 * nv
        || su.len() != 2
        || se.len() != 2
        || su[0] != ni
        || se[0] != ne
        || cs != [su[1], se[1], 3 * nv]
        || su[1] == 0
        || su[1] > su[0]
        || se[1] == 0
        || se[1] > se[0]
    {
        return Err(corrupt("global model arrays have inconsistent shapes".into()));
    }
    let tucker = Tucker {
        n_features: 3 * nv,
        u_identity: Mat::from_fn(su[0], su[1], |r, c| u_id[r * su[1] + c]),
        u_expression: Mat::from_fn(se[0], se[1], |r, c| u_exp[r * se[1] + c]),
        sv_identity: f64v("global.sv_identity")?.1,
        sv_expression: f64v("global.sv_expression")?.1,
        core,
    };

    // Patches and local models.
    let labels = u32v("patches.labels")?;
    let offsets = u32v("patches.offsets")?;
    let verts = u32v("patches.vertices")?;
    let weights = f32v("patches.weights")?;
    if labels.len() != nv
        || offsets.first() != Some(&0)
        || offsets.last().map(|&o| o as usize) != Some(verts.len())
        || weights.len() != verts.len()
        || offsets.windows(2).any(|w| w[0] > w[1])
        || verts.iter().any(|&v| v as usize >= nv)
    {
        return Err(corrupt("patch arrays are inconsistent".into()));
    }
    let np = offsets.len() - 1;
    if np == 0 {
        return Err(corrupt("the model has no patches".into()));
    }
    let patches: Vec<Patch> = (0..np)
        .map(|p| {
            let r = offsets[p] as usize..offsets[p + 1] as usize;
            Patch {
                vertices: verts[r.clone()].to_vec(),
                weights: weights[r].to_vec(),
            }
        })
        .collect();
    let mut covered = vec![false; nv];
    for (p, patch) in patches.iter().enumerate() {
        let ok = patch.vertices.len() >= 4
            && patch.vertices.windows(2).all(|w| w[0] < w[1])
            && patch.weights.iter().all(|w| w.is_finite() && *w > 0.0);
        if !ok {
            return Err(corrupt(format!(
                "patch {p} is malformed (fewer than 4 vertices, unsorted vertices or bad weights)"
            )));
        }
        patch.vertices.iter().for_each(|&v| covered[v as usize] = true);
    }
    if let Some(v) = covered.iter().position(|c| !c) {
        return Err(corrupt(format!("vertex {v} belongs to no patch")));
    }
    let means = f32v("local.means")?;
    let tens = f32v("local.tensors")?;
    let (means_range, tens_range) = (get("local.means", Dtype::F32)?.1, get("local.tensors", Dtype::F32)?.1);
    let energy = f64v("local.energy")?.1;
    if info.local_ranks.len() != np || energy.len() != np {
        return Err(corrupt("local model count differs from patch count".into()));
    }
    let total_means: usize = patches.iter().map(|p| 3 * p.vertices.len()).sum();
    let total_tensors = total_means.checked_mul(ni).and_then(|x| x.checked_mul(ne));
    if means.len() != total_means || Some(tens.len()) != total_tensors {
        return Err(corrupt("local model arrays have inconsistent sizes".into()));
    }
    let mut local = Vec::with_capacity(np);
    let (mut om, mut ot) = (0usize, 0usize);
    for (p, patch) in patches.iter().enumerate() {
        let f = 3 * patch.vertices.len();
        let sub = |r: &std::ops::Range<usize>, all: &Floats, off: usize, len: usize| {
            Floats::shared(map.clone(), r.start + 4 * off, len).unwrap_or_else(|| Floats::owned(all[off..off + len].to_vec()))
        };
        local.push(LocalModel {
            mean: sub(&means_range, &means, om, f),
            tensor: sub(&tens_range, &tens, ot, f * ni * ne),
            rank_identity: info.local_ranks[p].0,
            rank_expression: info.local_ranks[p].1,
            energy: energy[p],
        });
        om += f;
        ot += f * ni * ne;
    }
    let markers = u32v("markers")?;
    let eval_vertices = u32v("eval_vertices")?;
    let vertex_motion = f32v("vertex_motion")?.to_vec();
    if markers.iter().chain(&eval_vertices).any(|&v| v as usize >= nv) || vertex_motion.len() != nv || info.neutral >= ne {
        return Err(corrupt("marker, evaluation or motion arrays are inconsistent".into()));
    }
    let regression_labels: Vec<Vec<u32>> = if tensors.contains_key("regression.labels") {
        let flat = u32v("regression.labels")?;
        if flat.len() % nv != 0 || flat.is_empty() || flat.iter().any(|&l| l as usize >= nv) || info.regression.is_none() {
            return Err(corrupt("regression labels are inconsistent".into()));
        }
        flat.chunks(nv).map(|c| c.to_vec()).collect()
    } else {
        Vec::new()
    };
    Ok(Model {
        info,
        template,
        global: GlobalModel { mean, tucker },
        layout: PatchLayout { labels, patches },
        local,
        markers,
        eval_vertices,
        vertex_motion,
        regression_labels,
    })
}
