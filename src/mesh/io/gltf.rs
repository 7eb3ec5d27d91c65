//! glTF 2.0 reader (`.gltf` JSON and `.glb` binary; the content decides, not the extension).
//!
//! Reads the first primitive of the first mesh: `POSITION` (any component type, normalized
//! integers as in `KHR_mesh_quantization`), `indices` (unsigned byte/short/int; absent → vertices
//! taken three at a time) and optionally `TEXCOORD_0`. The primitive mode must be triangles.
//! Node transforms are not applied: points are in the mesh's own frame, in the file's units.
//! glTF UVs have their origin at the top-left; they are flipped to the OBJ convention
//! (`v ← 1 − v`), so an exporter must flip them back.
//!
//! Buffers may be the GLB `BIN` chunk, base64 `data:` URIs, or files referenced relative to the
//! glTF file. The document is deserialised with the `gltf` crate's JSON types, but the GLB
//! container (in [`super::glb`]), buffer resolution and accessor decoding are our own, with
//! every offset, length and count checked against the actual data: `gltf::Gltf::from_slice`
//! can panic on hostile input (its validation indexes `accessors[POSITION]` without a bounds
//! check, and its GLB header check subtracts without checking), which a reader of user files
//! must not do.
//! Sparse accessors are refused.

use std::collections::BTreeMap;
use std::path::Path;

use ::gltf::json;
use json::accessor::{ComponentType, Type};
use json::mesh::{Mode, Semantic};
use json::validation::Checked;

use super::{glb, read_file};
use crate::mesh::{Mesh, MeshError, Uvs};

/// Reads a `.gltf` or `.glb` file; external buffers are resolved relative to its folder.
pub fn read_gltf(path: &Path) -> Result<Mesh, MeshError> {
    let data = read_file(path)?;
    parse_gltf(&data, Some(buffer_folder(path)), path)
}

/// The folder a `.gltf` file's external buffers are resolved in: the file's own folder (`.`
/// for a bare file name).
pub fn buffer_folder(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Parses glTF JSON or GLB data held in memory. External buffer files are looked up in `base`
/// (refused when `base` is `None`); `file` is only used to name the source in errors.
pub fn parse_gltf(data: &[u8], base: Option<&Path>, file: &Path) -> Result<Mesh, MeshError> {
    let (mesh, external) = decode(data, base).map_err(|detail| MeshError::Parse {
        file: file.to_path_buf(),
        format: "glTF",
        detail,
    })?;
    match mesh.validate(file) {
        // Indices read from a file beside the glTF are not quoted back (they are that file's bytes).
        Err(MeshError::IndexOutOfRange { face, count, .. }) if external => Err(MeshError::Parse {
            file: file.to_path_buf(),
            format: "glTF",
            detail: format!(
                "face {face} refers to a vertex past the {count} vertices (the value, from an external buffer file, is not shown)"
            ),
        }),
        Err(e) => Err(e),
        Ok(()) => Ok(mesh),
    }
}

/// Everything short of [`Mesh::validate`]; errors are the detail of a [`MeshError::Parse`]. Also
/// tells whether any buffer came from an external file.
fn decode(data: &[u8], base: Option<&Path>) -> Result<(Mesh, bool), String> {
    let (json_bytes, bin) = if glb::is_glb(data) { glb::split_glb(data)? } else { (data, None) };
    let json_bytes = json_bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(json_bytes);
    let root = json::Root::from_slice(json_bytes).map_err(|e| format!("invalid glTF JSON: {e}"))?;

    let mesh = root.meshes.first().ok_or("the file contains no mesh")?;
    let prim = mesh.primitives.first().ok_or("the first mesh has no primitive")?;
    if root.meshes.len() > 1 || mesh.primitives.len() > 1 {
        tracing::warn!(
            meshes = root.meshes.len(),
            primitives = mesh.primitives.len(),
            "glTF: reading only the first primitive of the first mesh"
        );
    }
    match prim.mode {
        Checked::Valid(Mode::Triangles) => {}
        Checked::Valid(m) => return Err(format!("primitive mode {m:?} is not supported (only triangles)")),
        Checked::Invalid => return Err("invalid primitive mode".into()),
    }
    let position = *prim
        .attributes
        .get(&Checked::Valid(Semantic::Positions))
        .ok_or("the primitive has no POSITION attribute")?;
    let texcoord = prim.attributes.get(&Checked::Valid(Semantic::TexCoords(0))).copied();

    let mut wanted = vec![("POSITION", position.value())];
    wanted.extend(prim.indices.map(|i| ("indices", i.value())));
    wanted.extend(texcoord.map(|i| ("TEXCOORD_0", i.value())));
    let buffers = load_buffers(&root, &wanted, base, bin.map(<[u8]>::to_vec))?;

    let positions = read_accessor(&root, &buffers, position.value(), "POSITION", Usage::Position)?;
    let n_vertices = positions.len() / 3;
    let n_vertices_u32 = u32::try_from(n_vertices).map_err(|_| "too many vertices")?;
    let points: Vec<[f64; 3]> = positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();

    let face_indices: Vec<u32> = match prim.indices {
        Some(i) => read_accessor(&root, &buffers, i.value(), "indices", Usage::Index)?
            .into_iter()
            .map(|x| x as u32)
            .collect(),
        None => (0..n_vertices_u32).collect(),
    };
    if !face_indices.len().is_multiple_of(3) {
        return Err(format!("{} triangle corners is not a multiple of 3", face_indices.len()));
    }
    let n_corners = u32::try_from(face_indices.len()).map_err(|_| "too many triangles")?;
    let face_offsets: Vec<u32> = (0..=n_corners).step_by(3).collect();

    let uvs = match texcoord {
        Some(t) => {
            let uv = read_accessor(&root, &buffers, t.value(), "TEXCOORD_0", Usage::TexCoord)?;
            if uv.len() / 2 != n_vertices {
                return Err(format!("TEXCOORD_0 has {} entries but POSITION has {n_vertices}", uv.len() / 2));
            }
            Some(Uvs {
                coords: uv.chunks_exact(2).map(|c| [c[0], 1.0 - c[1]]).collect(),
                corner_indices: face_indices.clone(),
            })
        }
        None => None,
    };
    let external = root
        .buffers
        .iter()
        .any(|b| b.uri.as_deref().is_some_and(|u| !u.starts_with("data:")));
    Ok((
        Mesh {
            points,
            face_offsets,
            face_indices,
            uvs,
        },
        external,
    ))
}

/// Loads the buffers behind the accessors in `wanted` (`(name, accessor index)`), by buffer index.
fn load_buffers(
    root: &json::Root,
    wanted: &[(&str, usize)],
    base: Option<&Path>,
    mut bin: Option<Vec<u8>>,
) -> Result<BTreeMap<usize, Vec<u8>>, String> {
    let mut out = BTreeMap::new();
    for &(name, a) in wanted {
        let accessor = root
            .accessors
            .get(a)
            .ok_or_else(|| format!("{name} refers to accessor {a}, which does not exist"))?;
        let Some(view) = accessor.buffer_view else { continue };
        let view = root
            .buffer_views
            .get(view.value())
            .ok_or_else(|| format!("accessor {a} refers to a missing buffer view"))?;
        let b = view.buffer.value();
        if out.contains_key(&b) {
            continue;
        }
        let buffer = root
            .buffers
            .get(b)
            .ok_or_else(|| format!("a buffer view refers to buffer {b}, which does not exist"))?;
        let declared = buffer.byte_length.0;
        if declared > crate::confine::MAX_MESH_BYTES {
            return Err(format!(
                "buffer {b} declares {declared} bytes, more than the {} rigsynth reads",
                crate::confine::MAX_MESH_BYTES
            ));
        }
        let data = match &buffer.uri {
            None => bin
                .take()
                .ok_or_else(|| format!("buffer {b} refers to the GLB BIN chunk, which is missing"))?,
            Some(uri) => read_uri(uri, base, declared).map_err(|e| format!("buffer {b}: {e}"))?,
        };
        if (data.len() as u64) < declared {
            return Err(format!("buffer {b} holds {} bytes but declares {declared}", data.len()));
        }
        out.insert(b, data);
    }
    Ok(out)
}

/// The bytes behind a buffer URI: a base64 `data:` URI, or a regular file inside `base` (the
/// glTF file's own folder: no absolute path, no `..`, no symbolic link out, no device or FIFO),
/// read up to the buffer's declared `byte_length`. Errors quote the URI (cut to 80 characters),
/// never the bytes of the file it names.
fn read_uri(uri: &str, base: Option<&Path>, byte_length: u64) -> Result<Vec<u8>, String> {
    let shown = || uri.chars().take(80).flat_map(char::escape_debug).collect::<String>();
    if let Some(rest) = uri.strip_prefix("data:") {
        let (meta, payload) = rest.split_once(',').ok_or("malformed data URI")?;
        if !meta.ends_with(";base64") {
            return Err("data URI is not base64-encoded".into());
        }
        return decode_base64(payload).ok_or_else(|| "invalid base64 in data URI".into());
    }
    let scheme_end = uri.find(':');
    let path_start = uri.find('/').unwrap_or(uri.len());
    if scheme_end.is_some_and(|c| c < path_start) {
        return Err(format!(
            "unsupported URI `{}` (only data: URIs and files beside the glTF file)",
            shown()
        ));
    }
    let relative = crate::confine::percent_decode(uri).ok_or_else(|| format!("malformed URI `{}`", shown()))?;
    if relative.contains('\0') {
        return Err(format!("malformed URI `{}` (a NUL byte)", shown()));
    }
    let base = base.ok_or("the buffer is an external file, but no folder to resolve it was given")?;
    crate::confine::read_inside(base, Path::new(&relative), byte_length).map_err(|e| {
        let name: String = relative.chars().take(80).flat_map(char::escape_debug).collect();
        format!("cannot read `{name}` beside the glTF file: {e}")
    })
}

/// Decodes standard base64 (padding optional); `None` on any other character.
fn decode_base64(s: &str) -> Option<Vec<u8>> {
    let s = s.trim_end_matches('=');
    let mut out = Vec::with_capacity(s.len() / 4 * 3 + 3);
    let mut acc = 0u32;
    let mut bits = 0u32;
    for c in s.bytes() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        };
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Some(out)
}

/// What an accessor is read for; decides the accepted element and component types.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Usage {
    Position,
    TexCoord,
    Index,
}

/// Reads accessor `a` as flat `f64` values (`count · dims`), checking type, layout and bounds.
fn read_accessor(root: &json::Root, buffers: &BTreeMap<usize, Vec<u8>>, a: usize, name: &str, usage: Usage) -> Result<Vec<f64>, String> {
    let acc = root
        .accessors
        .get(a)
        .ok_or_else(|| format!("{name} refers to accessor {a}, which does not exist"))?;
    if acc.sparse.is_some() {
        return Err(format!("{name}: sparse accessors are not supported"));
    }
    let Checked::Valid(ty) = acc.type_ else {
        return Err(format!("{name}: invalid accessor type"));
    };
    let Checked::Valid(component) = acc.component_type else {
        return Err(format!("{name}: invalid component type"));
    };
    let component = component.0;
    let (dims, expected) = match usage {
        Usage::Position => (3, Type::Vec3),
        Usage::TexCoord => (2, Type::Vec2),
        Usage::Index => (1, Type::Scalar),
    };
    if ty != expected {
        return Err(format!("{name}: accessor type {ty:?}, expected {expected:?}"));
    }
    let type_ok = match usage {
        Usage::Index => matches!(component, ComponentType::U8 | ComponentType::U16 | ComponentType::U32) && !acc.normalized,
        Usage::Position | Usage::TexCoord => component != ComponentType::U32,
    };
    if !type_ok {
        return Err(format!(
            "{name}: component type {component:?}{} is not allowed",
            if acc.normalized { " (normalized)" } else { "" }
        ));
    }
    let count = usize::try_from(acc.count.0).map_err(|_| format!("{name}: count too large"))?;
    if count == 0 {
        return Ok(Vec::new());
    }
    let view_index = acc
        .buffer_view
        .ok_or_else(|| format!("{name}: accessor without buffer view"))?
        .value();
    let view = root
        .buffer_views
        .get(view_index)
        .ok_or_else(|| format!("{name}: missing buffer view {view_index}"))?;
    let buffer = buffers.get(&view.buffer.value()).ok_or_else(|| format!("{name}: missing buffer"))?;
    let to_usize = |x: u64| usize::try_from(x).map_err(|_| format!("{name}: offset too large"));
    let view_start = to_usize(view.byte_offset.map_or(0, |o| o.0))?;
    let view_end = view_start
        .checked_add(to_usize(view.byte_length.0)?)
        .filter(|&e| e <= buffer.len())
        .ok_or_else(|| {
            format!(
                "{name}: buffer view {view_index} extends past the end of its buffer ({} bytes)",
                buffer.len()
            )
        })?;
    let view_bytes = &buffer[view_start..view_end];

    let size = component_size(component);
    let elem = size * dims;
    let stride = view.byte_stride.map_or(elem, |s| s.0);
    if stride < elem {
        return Err(format!("{name}: byte stride {stride} is smaller than an element ({elem} bytes)"));
    }
    let offset = to_usize(acc.byte_offset.map_or(0, |o| o.0))?;
    let needed = stride
        .checked_mul(count - 1)
        .and_then(|x| x.checked_add(elem))
        .and_then(|x| x.checked_add(offset))
        .filter(|&n| n <= view_bytes.len())
        .ok_or_else(|| {
            format!(
                "{name}: {count} elements do not fit in buffer view {view_index} ({} bytes)",
                view_bytes.len()
            )
        })?;
    debug_assert!(needed <= view_bytes.len());

    let mut out = Vec::with_capacity(count * dims);
    for i in 0..count {
        let start = offset + i * stride;
        for k in 0..dims {
            let at = start + k * size;
            let bytes = view_bytes
                .get(at..at + size)
                .ok_or_else(|| format!("{name}: read past the buffer view"))?;
            out.push(decode_component(bytes, component, acc.normalized));
        }
    }
    Ok(out)
}

/// Bytes per component.
fn component_size(c: ComponentType) -> usize {
    match c {
        ComponentType::I8 | ComponentType::U8 => 1,
        ComponentType::I16 | ComponentType::U16 => 2,
        ComponentType::U32 | ComponentType::F32 => 4,
    }
}

/// One little-endian component (`bytes.len() == component_size(c)`), normalized integers mapped
/// to [0, 1] or [−1, 1] as the glTF specification defines.
fn decode_component(bytes: &[u8], c: ComponentType, normalized: bool) -> f64 {
    let mut b = [0u8; 4];
    let n = bytes.len().min(4);
    b[..n].copy_from_slice(&bytes[..n]);
    match c {
        ComponentType::I8 => {
            let x = f64::from(b[0] as i8);
            if normalized {
                (x / 127.0).max(-1.0)
            } else {
                x
            }
        }
        ComponentType::U8 => {
            let x = f64::from(b[0]);
            if normalized {
                x / 255.0
            } else {
                x
            }
        }
        ComponentType::I16 => {
            let x = f64::from(i16::from_le_bytes([b[0], b[1]]));
            if normalized {
                (x / 32767.0).max(-1.0)
            } else {
                x
            }
        }
        ComponentType::U16 => {
            let x = f64::from(u16::from_le_bytes([b[0], b[1]]));
            if normalized {
                x / 65535.0
            } else {
                x
            }
        }
        ComponentType::U32 => f64::from(u32::from_le_bytes(b)),
        ComponentType::F32 => f64::from(f32::from_le_bytes(b)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{json, Value};

    /// Packs a GLB container: the JSON chunk (padded with spaces) and an optional BIN chunk.
    fn glb(json: &Value, bin: Option<&[u8]>) -> Vec<u8> {
        glb::glb_bytes(&serde_json::to_vec(json).unwrap(), bin).unwrap()
    }

    /// A unit square as two triangles: 4 positions (f32), 4 UVs (f32), 6 u16 indices.
    fn square_bin() -> Vec<u8> {
        let mut b = Vec::new();
        for p in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.5]] {
            p.iter().for_each(|c| b.extend_from_slice(&c.to_le_bytes()));
        }
        for t in [[0.0f32, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.25]] {
            t.iter().for_each(|c| b.extend_from_slice(&c.to_le_bytes()));
        }
        for i in [0u16, 1, 2, 0, 2, 3] {
            b.extend_from_slice(&i.to_le_bytes());
        }
        b
    }

    /// The document for [`square_bin`]; `buffer` is the buffer object.
    fn square_json(buffer: Value) -> Value {
        json!({
            "asset": {"version": "2.0"},
            "buffers": [buffer],
            "bufferViews": [
                {"buffer": 0, "byteOffset": 0, "byteLength": 48},
                {"buffer": 0, "byteOffset": 48, "byteLength": 32},
                {"buffer": 0, "byteOffset": 80, "byteLength": 12}
            ],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0.5]},
                {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
                {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}
            ],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2}]}]
        })
    }

    fn check_square(mesh: &Mesh) {
        assert_eq!(
            mesh.points,
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.5]]
        );
        assert_eq!(mesh.face(0), &[0, 1, 2]);
        assert_eq!(mesh.face(1), &[0, 2, 3]);
        let uv = mesh.uvs.as_ref().unwrap();
        assert_eq!(uv.coords, vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.75]], "v is flipped");
        assert_eq!(uv.corner_indices, mesh.face_indices);
    }

    fn parse(data: &[u8]) -> Result<Mesh, MeshError> {
        parse_gltf(data, None, Path::new("face.glb"))
    }

    fn parse_err(data: &[u8]) -> MeshError {
        let err = parse(data).expect_err("must be refused");
        assert!(err.to_string().contains("face.glb"), "error must name the file: {err}");
        err
    }

    #[test]
    fn glb_with_indices_and_uvs() {
        let bin = square_bin();
        let data = glb(&square_json(json!({"byteLength": bin.len()})), Some(&bin));
        check_square(&parse(&data).unwrap());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("square.GLB");
        std::fs::write(&path, &data).unwrap();
        check_square(&super::super::read_mesh(&path).unwrap());
    }

    #[test]
    fn gltf_with_data_uri_buffer() {
        let bin = square_bin();
        let uri = format!("data:application/octet-stream;base64,{}", encode_base64(&bin));
        let data = serde_json::to_vec(&square_json(json!({"byteLength": bin.len(), "uri": uri}))).unwrap();
        check_square(&parse(&data).unwrap());
    }

    #[test]
    fn gltf_with_external_buffer_next_to_it() {
        let dir = tempfile::tempdir().unwrap();
        let bin = square_bin();
        std::fs::write(dir.path().join("square data.bin"), &bin).unwrap();
        let doc = square_json(json!({"byteLength": bin.len(), "uri": "square%20data.bin"}));
        let path = dir.path().join("square.gltf");
        std::fs::write(&path, serde_json::to_vec(&doc).unwrap()).unwrap();
        check_square(&read_gltf(&path).unwrap());
        // Missing external buffer: refused, naming the glTF file and the buffer.
        std::fs::remove_file(dir.path().join("square data.bin")).unwrap();
        let err = read_gltf(&path).unwrap_err();
        assert!(
            matches!(&err, MeshError::Parse { file, detail, .. } if file == &path && detail.contains("square data.bin")),
            "{err}"
        );
    }

    #[test]
    fn external_buffers_are_confined_to_the_gltf_folder() {
        let dir = tempfile::tempdir().unwrap();
        let scans = dir.path().join("scans");
        std::fs::create_dir_all(&scans).unwrap();
        let bin = square_bin();
        std::fs::write(dir.path().join("outside.bin"), &bin).unwrap();
        std::fs::write(scans.join("inside.bin"), &bin).unwrap();
        std::os::unix::fs::symlink(dir.path().join("outside.bin"), scans.join("link.bin")).unwrap();
        assert!(std::process::Command::new("mkfifo")
            .arg(scans.join("pipe.bin"))
            .status()
            .unwrap()
            .success());
        let path = scans.join("square.gltf");
        let with_uri = |uri: &str, len: usize| {
            std::fs::write(
                &path,
                serde_json::to_vec(&square_json(json!({"byteLength": len, "uri": uri}))).unwrap(),
            )
            .unwrap();
            read_gltf(&path)
        };
        check_square(&with_uri("inside.bin", bin.len()).unwrap());
        let outside = format!("{}", dir.path().join("outside.bin").display());
        for (uri, why) in [
            ("../outside.bin", "'..'"),
            (outside.as_str(), "absolute"),
            ("link.bin", "symbolic link"),
            ("pipe.bin", "FIFO"),
            ("/dev/zero", "absolute"),
            ("file:///etc/passwd", "unsupported URI"),
            (".", "folder itself"),
            ("%2e%2e/outside.bin", "'..'"),
        ] {
            let err = with_uri(uri, bin.len()).unwrap_err();
            assert!(err.to_string().contains(why), "{uri}: {err}");
        }
        // Only the declared length is read; a declared length beyond the limit is refused unread.
        let mut longer = bin.clone();
        longer.extend_from_slice(&[7u8; 1000]);
        std::fs::write(scans.join("inside.bin"), &longer).unwrap();
        check_square(&with_uri("inside.bin", bin.len()).unwrap());
        let err = with_uri("inside.bin", 1 << 40).unwrap_err();
        assert!(err.to_string().contains("more than"), "{err}");
        // An index out of range read from an external file is not quoted back.
        let mut bad = bin.clone();
        let n = bad.len();
        bad[n - 2..].copy_from_slice(&0x6f6fu16.to_le_bytes());
        std::fs::write(scans.join("inside.bin"), &bad).unwrap();
        let err = with_uri("inside.bin", bin.len()).unwrap_err().to_string();
        assert!(
            err.contains("past the 4 vertices") && !err.contains(&0x6f6fu16.to_string()),
            "{err}"
        );
    }

    #[test]
    fn no_indices_means_sequential_triangles_and_strides_are_honoured() {
        // Interleaved: position (12 bytes) + 4 bytes padding per vertex, stride 16.
        let mut bin = Vec::new();
        for p in [
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
        ] {
            p.iter().for_each(|c| bin.extend_from_slice(&c.to_le_bytes()));
            bin.extend_from_slice(&[0xff; 4]);
        }
        let doc = json!({
            "asset": {"version": "2.0"},
            "buffers": [{"byteLength": bin.len()}],
            "bufferViews": [{"buffer": 0, "byteLength": bin.len(), "byteStride": 16}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 6, "type": "VEC3", "min": [0,0,0], "max": [1,1,1]}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "mode": 4}]}]
        });
        let mesh = parse(&glb(&doc, Some(&bin))).unwrap();
        assert_eq!(mesh.n_faces(), 2);
        assert_eq!(mesh.face(1), &[3, 4, 5]);
        assert_eq!(mesh.points[4], [1.0, 0.0, 1.0]);
        assert!(mesh.uvs.is_none());
    }

    #[test]
    fn non_triangle_modes_are_refused() {
        let bin = square_bin();
        let mut doc = square_json(json!({"byteLength": bin.len()}));
        doc["meshes"][0]["primitives"][0]["mode"] = json!(1);
        let err = parse_err(&glb(&doc, Some(&bin)));
        assert!(matches!(&err, MeshError::Parse { detail, .. } if detail.contains("Lines")), "{err}");
    }

    #[test]
    fn out_of_range_references_are_refused_without_panicking() {
        let bin = square_bin();
        // POSITION refers to a missing accessor (gltf's own validation would panic here).
        let mut doc = square_json(json!({"byteLength": bin.len()}));
        doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(99);
        assert!(matches!(parse_err(&glb(&doc, Some(&bin))), MeshError::Parse { .. }));
        // An accessor running past its buffer view.
        let mut doc = square_json(json!({"byteLength": bin.len()}));
        doc["accessors"][0]["count"] = json!(4_000_000_000u64);
        assert!(matches!(parse_err(&glb(&doc, Some(&bin))), MeshError::Parse { .. }));
        // A buffer view running past its buffer.
        let mut doc = square_json(json!({"byteLength": bin.len()}));
        doc["bufferViews"][0]["byteOffset"] = json!(u64::MAX / 2);
        assert!(matches!(parse_err(&glb(&doc, Some(&bin))), MeshError::Parse { .. }));
        // A stride smaller than an element (gltf's reader would panic here).
        let mut doc = square_json(json!({"byteLength": bin.len()}));
        doc["bufferViews"][0]["byteStride"] = json!(4);
        assert!(matches!(parse_err(&glb(&doc, Some(&bin))), MeshError::Parse { .. }));
        // Wrong accessor types.
        let mut doc = square_json(json!({"byteLength": bin.len()}));
        doc["accessors"][0]["type"] = json!("VEC2");
        assert!(matches!(parse_err(&glb(&doc, Some(&bin))), MeshError::Parse { .. }));
        let mut doc = square_json(json!({"byteLength": bin.len()}));
        doc["accessors"][2]["componentType"] = json!(5126);
        assert!(matches!(parse_err(&glb(&doc, Some(&bin))), MeshError::Parse { .. }));
        // External buffer without a folder, and unsupported schemes.
        let doc = square_json(json!({"byteLength": bin.len(), "uri": "x.bin"}));
        assert!(matches!(parse_err(&serde_json::to_vec(&doc).unwrap()), MeshError::Parse { .. }));
        let doc = square_json(json!({"byteLength": bin.len(), "uri": "https://example.com/x.bin"}));
        assert!(matches!(parse_err(&serde_json::to_vec(&doc).unwrap()), MeshError::Parse { .. }));
        let doc = square_json(json!({"byteLength": bin.len(), "uri": "%FF%FE.bin"}));
        assert!(matches!(parse_err(&serde_json::to_vec(&doc).unwrap()), MeshError::Parse { .. }));
    }

    #[test]
    fn vertex_index_out_of_range_is_refused() {
        let mut bin = square_bin();
        let n = bin.len();
        bin[n - 2..].copy_from_slice(&7u16.to_le_bytes());
        let err = parse_err(&glb(&square_json(json!({"byteLength": bin.len()})), Some(&bin)));
        assert!(
            matches!(
                err,
                MeshError::IndexOutOfRange {
                    face: 1,
                    index: 7,
                    count: 4,
                    ..
                }
            ),
            "{err:?}"
        );
    }

    #[test]
    fn nan_positions_are_refused() {
        let mut bin = square_bin();
        bin[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
        let err = parse_err(&glb(&square_json(json!({"byteLength": bin.len()})), Some(&bin)));
        assert!(matches!(err, MeshError::NonFinite { vertex: 1, .. }), "{err:?}");
    }

    #[test]
    fn truncated_and_junk_files_are_refused() {
        let bin = square_bin();
        let data = glb(&square_json(json!({"byteLength": bin.len()})), Some(&bin));
        for cut in [0, 3, 7, 11, 12, 19, 40, data.len() - 1] {
            assert!(matches!(parse_err(&data[..cut]), MeshError::Parse { .. }), "cut at {cut}");
        }
        // Header announcing a length shorter than its own header.
        let mut short = data.clone();
        short[8..12].copy_from_slice(&3u32.to_le_bytes());
        assert!(matches!(parse_err(&short), MeshError::Parse { .. }));
        // A BIN chunk shorter than the buffer it backs.
        let data = glb(&square_json(json!({"byteLength": bin.len() + 64})), Some(&bin));
        assert!(matches!(parse_err(&data), MeshError::Parse { .. }));
        let junk: Vec<u8> = (0..2048u32).map(|i| (i.wrapping_mul(2654435761) >> 7) as u8).collect();
        assert!(matches!(parse_err(&junk), MeshError::Parse { .. }));
        let mut junk_glb = b"glTF\x02\0\0\0".to_vec();
        junk_glb.extend_from_slice(&(2060u32).to_le_bytes());
        junk_glb.extend_from_slice(&junk);
        assert!(matches!(parse_err(&junk_glb), MeshError::Parse { .. }));
    }

    #[test]
    fn empty_primitive_is_refused() {
        let doc = json!({
            "asset": {"version": "2.0"},
            "buffers": [{"byteLength": 0}],
            "bufferViews": [{"buffer": 0, "byteLength": 0}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 0, "type": "VEC3"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]
        });
        assert!(matches!(parse_err(&glb(&doc, Some(&[]))), MeshError::Empty { .. }));
        let doc = json!({"asset": {"version": "2.0"}});
        assert!(matches!(parse_err(&serde_json::to_vec(&doc).unwrap()), MeshError::Parse { .. }));
    }

    #[test]
    fn base64_decoding() {
        assert_eq!(decode_base64("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(decode_base64("aGVsbG8").unwrap(), b"hello");
        assert_eq!(decode_base64("").unwrap(), b"");
        assert!(decode_base64("a*b=").is_none());
        let bytes: Vec<u8> = (0..=255).collect();
        assert_eq!(decode_base64(&encode_base64(&bytes)).unwrap(), bytes);
    }

    /// Test-only standard base64 encoder (with padding).
    fn encode_base64(data: &[u8]) -> String {
        const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for chunk in data.chunks(3) {
            let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
            let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
            for k in 0..4 {
                if k <= chunk.len() {
                    s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
                } else {
                    s.push('=');
                }
            }
        }
        s
    }
}
