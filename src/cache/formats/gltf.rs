//! The `gltf` cache format, `<name>.gltf` + `<name>.bin`, and the glTF 2.0 document of a rig
//! that it shares with the `glb` format ([`super::glb`], the same document and buffer in a GLB
//! container): one mesh, one triangle primitive, one morph target per expression.
//!
//! - **Units and axes**: metres, +Y up, +X right, +Z towards the viewer (glTF's frame, and the
//!   frame of our data). Points are scaled from the rig's units to metres.
//! - **Triangles**: polygons are cut by the fan rule ([`TriangulationRule::Fan`]), which
//!   depends on the topology only, so every shape is cut the same way.
//! - **Vertices**: one glTF vertex per unique (source vertex, UV index) pair met by a triangle
//!   corner, numbered in order of first use, so vertices are split at UV seams. Source vertices
//!   on no face are dropped. The map back (glTF vertex → source vertex) is stored in the file
//!   as an `UNSIGNED_INT` scalar accessor named by `primitive.extras.sourceVertexAccessor` (not
//!   a vertex attribute: readers that refuse unknown attribute semantics still load the file)
//!   and returned in [`GltfLayout::source_vertex`].
//! - **Attributes**: `POSITION` (with `min`/`max`), `NORMAL` (area-weighted unit vertex normals
//!   of the polygon mesh, see [`crate::cache::data`]), `TEXCOORD_0` when the mesh has UVs,
//!   written as `(u, 1 − v)` because glTF puts the texture origin at the top left (the mesh
//!   reader flips `v` back to the OBJ convention on read).
//! - **Morph targets**: per expression, in model order, `POSITION` deltas
//!   `f32((shape − neutral) · metres_per_unit)` (with `min`/`max`, as the specification
//!   requires) and `NORMAL` deltas `f32(n_shape − n_neutral)`. An attribute whose non-zero
//!   entries are few is written as a sparse accessor when that is smaller than the dense one
//!   (an all-zero one as a sparse accessor with a single zero entry). Default weights are 0.
//! - **Names**: `mesh.extras.targetNames` and `primitive.extras.targetNames`, one per target,
//!   in model order, unchanged.
//!
//! The JSON is built with `serde_json`. Files are written atomically ([`crate::atomic`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::{BoxError, CacheWriter, FormatReport, ManifestSection, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::manifest::Manifest;
use crate::cache::{CacheRequest, CACHE_FORMAT};
use crate::mesh::triangulate::{triangulate_with, TriangulationRule};

/// Why a glTF file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    /// Writing the `.gltf`, `.bin` or `.glb` file (atomically) failed.
    #[error("{file}: cannot write: {source}")]
    Io {
        /// The file that failed: the `.gltf` document, its `.bin` buffer, or the `.glb`.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The GLB container (header, JSON and binary chunks) would exceed 4 GiB, the most its `u32`
    /// length field holds (`glb` format only).
    #[error("{file}: the binary buffer would be {bytes} bytes, more than a GLB file can hold (4 GiB)")]
    TooLarge {
        /// Path of the `.glb` file that was not written.
        file: PathBuf,
        /// Size the GLB file would have, in bytes.
        bytes: usize,
    },
    /// `serde_json` could not serialize the glTF document.
    #[error("{file}: cannot encode the glTF JSON: {source}")]
    Json {
        /// Path of the `.gltf` or `.glb` file being written.
        file: PathBuf,
        /// The `serde_json` error.
        #[source]
        source: serde_json::Error,
    },
}

/// What was written, for the manifest and for readers.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GltfLayout {
    /// Number of glTF vertices (after splitting at UV seams).
    pub vertices: usize,
    /// Number of triangles.
    pub triangles: usize,
    /// Number of morph targets (= expressions).
    pub targets: usize,
    /// Morph target attributes written as sparse accessors (out of `2 · targets`).
    pub sparse_attributes: usize,
    /// For every glTF vertex, its source (rig) vertex index.
    #[serde(skip)]
    pub source_vertex: Vec<u32>,
}

impl ManifestSection for GltfLayout {
    fn record(self: Box<Self>, manifest: &mut Manifest) {
        manifest.gltf = Some(*self);
    }
}

/// The `gltf` format: `<name>.gltf` (kind `gltf`) and its buffer `<name>.bin` (kind
/// `gltf-bin`); manifest section `gltf`.
pub struct GltfWriter;

impl CacheWriter for GltfWriter {
    fn name(&self) -> &'static str {
        "gltf"
    }

    fn description(&self) -> &'static str {
        "glTF 2.0 JSON <name>.gltf with its buffer <name>.bin (metres, morph targets)"
    }

    fn in_default_set(&self) -> bool {
        false
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let name = &req.name;
        let file = format!("{name}.gltf");
        let (layout, _bin) = write_gltf(&dir.join(&file), data, name)?;
        Ok(FormatReport {
            files: vec![WrittenFile::new(file, "gltf"), WrittenFile::new(format!("{name}.bin"), "gltf-bin")],
            steps: Vec::new(),
            section: Some(Box::new(layout)),
        })
    }
}

const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// Writes `data` as glTF JSON to `path` (`.gltf`) with its buffer in a file beside it, named
/// like `path` with the extension `.bin`. Returns the layout and the buffer's path.
pub fn write_gltf(path: &Path, data: &CacheData<'_>, name: &str) -> Result<(GltfLayout, PathBuf), GltfError> {
    let bin_path = path.with_extension("bin");
    let bin_name = bin_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let (doc, bin, layout) = build(data, name, Some(&uri_encode(&bin_name)));
    let text = serde_json::to_vec(&doc).map_err(|source| GltfError::Json {
        file: path.to_path_buf(),
        source,
    })?;
    atomic::write_file(&bin_path, &bin).map_err(|source| GltfError::Io {
        file: bin_path.clone(),
        source,
    })?;
    atomic::write_file(path, &text).map_err(|source| GltfError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    Ok((layout, bin_path))
}

/// Percent-encodes everything but RFC 3986 unreserved characters, for a relative URI.
fn uri_encode(name: &str) -> String {
    let mut out = String::new();
    for b in name.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'.' | b'_' | b'~') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// glTF vertices: corners of the fan triangulation, split at UV seams.
struct SplitMesh {
    /// Source vertex per glTF vertex.
    source: Vec<u32>,
    /// UV (OBJ convention) per glTF vertex, when the mesh has UVs.
    uv: Option<Vec<[f64; 2]>>,
    /// `3 · #T` glTF vertex indices.
    indices: Vec<u32>,
}

fn split_vertices(data: &CacheData<'_>) -> SplitMesh {
    let mesh = data.mesh();
    let triangles = triangulate_with(mesh, TriangulationRule::Fan);
    let mut ids: HashMap<(u32, u32), u32> = HashMap::new();
    let mut source = Vec::new();
    let mut uv = mesh.uvs.as_ref().map(|_| Vec::new());
    let mut indices = Vec::with_capacity(3 * triangles.len());
    for t in &triangles {
        for k in 0..3 {
            let v = t.vertices[k];
            let uv_index = mesh.uvs.as_ref().map_or(u32::MAX, |u| u.corner_indices[t.corners[k] as usize]);
            let id = *ids.entry((v, uv_index)).or_insert_with(|| {
                source.push(v);
                if let (Some(list), Some(u)) = (uv.as_mut(), mesh.uvs.as_ref()) {
                    list.push(u.coords[uv_index as usize]);
                }
                (source.len() - 1) as u32
            });
            indices.push(id);
        }
    }
    SplitMesh { source, uv, indices }
}

/// The binary buffer under construction and its buffer views.
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    /// Appends `bytes` 4-byte aligned as a new buffer view; returns its index.
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.data.len().is_multiple_of(4) {
            self.data.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.data.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.data.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    fn accessor(&mut self, a: Value) -> usize {
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// A dense VEC3 float accessor (min/max when `bounds`).
    fn vec3(&mut self, values: &[[f32; 3]], bounds: bool) -> usize {
        let view = self.view(&vec3_bytes(values), Some(ARRAY_BUFFER));
        let mut a = json!({"bufferView": view, "componentType": FLOAT, "count": values.len(), "type": "VEC3"});
        if bounds {
            let (lo, hi) = min_max(values);
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.accessor(a)
    }

    /// A morph-target delta accessor: sparse when smaller, dense otherwise. Returns the
    /// accessor and whether it is sparse.
    fn delta(&mut self, values: &[[f32; 3]], bounds: bool) -> (usize, bool) {
        let n = values.len();
        let nonzero: Vec<u32> = (0..n as u32).filter(|&i| values[i as usize] != [0.0; 3]).collect();
        let short = n <= u16::MAX as usize + 1;
        let index_bytes = if short { 2 } else { 4 };
        let sparse_size = nonzero.len().max(1) * 12 + (nonzero.len().max(1) * index_bytes).next_multiple_of(4);
        if sparse_size >= 12 * n {
            return (self.vec3(values, bounds), false);
        }
        // An all-zero attribute still gets one (zero) entry: sparse.count must be ≥ 1.
        let entries = if nonzero.is_empty() { vec![0u32] } else { nonzero };
        let idx: Vec<u8> = if short {
            entries.iter().flat_map(|&i| (i as u16).to_le_bytes()).collect()
        } else {
            entries.iter().flat_map(|&i| i.to_le_bytes()).collect()
        };
        let vals: Vec<[f32; 3]> = entries.iter().map(|&i| values[i as usize]).collect();
        let iv = self.view(&idx, None);
        let vv = self.view(&vec3_bytes(&vals), None);
        let mut a = json!({
            "componentType": FLOAT, "count": n, "type": "VEC3",
            "sparse": {
                "count": entries.len(),
                "indices": {"bufferView": iv, "componentType": if short { UNSIGNED_SHORT } else { UNSIGNED_INT }},
                "values": {"bufferView": vv}
            }
        });
        if bounds {
            let (lo, hi) = min_max(values);
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        (self.accessor(a), true)
    }
}

fn vec3_bytes(values: &[[f32; 3]]) -> Vec<u8> {
    values.iter().flat_map(|p| p.iter().flat_map(|c| c.to_le_bytes())).collect()
}

/// Component-wise min and max (`[0; 3]` twice for no values).
fn min_max(values: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let Some(&first) = values.first() else {
        return ([0.0; 3], [0.0; 3]);
    };
    values.iter().fold((first, first), |(mut lo, mut hi), p| {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
        (lo, hi)
    })
}

/// The glTF document, its binary buffer and layout. `bin_uri` is the buffer's URI for a
/// `.gltf` file, `None` for the GLB `BIN` chunk.
pub(super) fn build(data: &CacheData<'_>, name: &str, bin_uri: Option<&str>) -> (Value, Vec<u8>, GltfLayout) {
    let split = split_vertices(data);
    let n = split.source.len();
    let mpu = data.meters_per_unit();
    let mesh = data.mesh();
    let mut bin = Bin {
        data: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };

    let positions: Vec<[f32; 3]> = split
        .source
        .iter()
        .map(|&v| mesh.points[v as usize].map(|c| (c * mpu) as f32))
        .collect();
    let normals: Vec<[f32; 3]> = split
        .source
        .iter()
        .map(|&v| data.neutral_normals[v as usize].map(|c| c as f32))
        .collect();
    let mut attributes = serde_json::Map::new();
    attributes.insert("POSITION".into(), json!(bin.vec3(&positions, true)));
    attributes.insert("NORMAL".into(), json!(bin.vec3(&normals, false)));
    if let Some(uv) = &split.uv {
        let bytes: Vec<u8> = uv
            .iter()
            .flat_map(|c| [c[0] as f32, (1.0 - c[1]) as f32])
            .flat_map(|c| c.to_le_bytes())
            .collect();
        let view = bin.view(&bytes, Some(ARRAY_BUFFER));
        let a = bin.accessor(json!({"bufferView": view, "componentType": FLOAT, "count": n, "type": "VEC2"}));
        attributes.insert("TEXCOORD_0".into(), json!(a));
    }
    // The source-vertex map: an accessor named from the primitive's extras only (not a vertex
    // attribute, so readers that refuse unknown attribute semantics still load the file).
    let source_bytes: Vec<u8> = split.source.iter().flat_map(|&v| v.to_le_bytes()).collect();
    let source_view = bin.view(&source_bytes, None);
    let source_accessor = bin.accessor(json!({"bufferView": source_view, "componentType": UNSIGNED_INT, "count": n, "type": "SCALAR"}));
    let (index_bytes, index_type): (Vec<u8>, u32) = if n < u16::MAX as usize {
        (
            split.indices.iter().flat_map(|&i| (i as u16).to_le_bytes()).collect(),
            UNSIGNED_SHORT,
        )
    } else {
        (split.indices.iter().flat_map(|&i| i.to_le_bytes()).collect(), UNSIGNED_INT)
    };
    let index_view = bin.view(&index_bytes, Some(ELEMENT_ARRAY_BUFFER));
    let indices =
        bin.accessor(json!({"bufferView": index_view, "componentType": index_type, "count": split.indices.len(), "type": "SCALAR"}));

    let mut targets = Vec::with_capacity(data.n_shapes());
    let mut sparse_attributes = 0;
    for s in 0..data.n_shapes() {
        let dp: Vec<[f32; 3]> = split
            .source
            .iter()
            .map(|&v| data.delta(s, v as usize).map(|c| (c * mpu) as f32))
            .collect();
        let dn: Vec<[f32; 3]> = split.source.iter().map(|&v| data.normal_delta_f32(s, v as usize)).collect();
        let (p, p_sparse) = bin.delta(&dp, true);
        let (q, q_sparse) = bin.delta(&dn, false);
        sparse_attributes += usize::from(p_sparse) + usize::from(q_sparse);
        targets.push(json!({"POSITION": p, "NORMAL": q}));
    }

    let names = json!(data.names);
    let primitive = json!({
        "attributes": attributes,
        "indices": indices,
        "mode": 4,
        "targets": targets,
        "extras": {"targetNames": names, "sourceVertexAccessor": source_accessor},
    });
    let mut buffer = json!({"byteLength": bin.data.len()});
    if let Some(uri) = bin_uri {
        buffer["uri"] = json!(uri);
    }
    let doc = json!({
        "asset": {
            "version": "2.0",
            "generator": format!("rigsynth {}", env!("CARGO_PKG_VERSION")),
            "extras": {
                "rigsynth": {
                    "format": CACHE_FORMAT,
                    "sourceUnits": data.units.as_str(),
                    "metersPerSourceUnit": mpu,
                    "sourceVertexAccessor": source_accessor,
                }
            }
        },
        "scene": 0,
        "scenes": [{"name": name, "nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0}],
        "meshes": [{
            "name": name,
            "primitives": [primitive],
            "weights": vec![0.0f32; data.n_shapes()],
            "extras": {"targetNames": names},
        }],
        "accessors": bin.accessors,
        "bufferViews": bin.views,
        "buffers": [buffer],
    });
    let layout = GltfLayout {
        vertices: n,
        triangles: split.indices.len() / 3,
        targets: data.n_shapes(),
        sparse_attributes,
        source_vertex: split.source,
    };
    (doc, bin.data, layout)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uri_encoding_keeps_unreserved_characters() {
        assert_eq!(uri_encode("a-b_c.d~e.bin"), "a-b_c.d~e.bin");
        assert_eq!(uri_encode("my rig#1.bin"), "my%20rig%231.bin");
        assert_eq!(uri_encode("é"), "%C3%A9");
    }

    #[test]
    fn min_max_of_values() {
        let (lo, hi) = min_max(&[[1.0, -2.0, 0.0], [-1.0, 3.0, 0.5]]);
        assert_eq!((lo, hi), ([-1.0, -2.0, 0.0], [1.0, 3.0, 0.5]));
        assert_eq!(min_max(&[]), ([0.0; 3], [0.0; 3]));
    }
}
