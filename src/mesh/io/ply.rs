//! Stanford PLY: reader (ASCII, binary little- and big-endian, via `ply-rs-bw`) and an atomic
//! binary little-endian writer.
//!
//! Read: element `vertex` with scalar properties `x`, `y`, `z` (any numeric type, widened to
//! `f64`); element `face` with an integer list `vertex_indices` (or `vertex_index`), polygons of
//! any size. UVs come from per-vertex `s,t`, `u,v`, `texture_u,texture_v` or
//! `texture_s,texture_t` (then the per-corner UV index is the vertex index), or else from a
//! per-face float list `texcoord` holding `2 · #corners` values (MeshLab's per-wedge UVs).
//! Other elements and properties are skipped. Vertex `i` is the `i`-th vertex record.

use std::io::{Cursor, Write};
use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{BeginList, ElementDef, Encoding, Property, PropertyAccess, PropertyAccessResult, PropertyType, ScalarType};

use super::{read_file, write_atomic};
use crate::mesh::{Mesh, MeshError, Uvs};

/// Longest parser message kept in an error (PLY parser messages quote the offending line).
const MAX_DETAIL: usize = 400;

/// Per-vertex UV property pairs recognised, in order of preference.
const UV_NAMES: [(&str, &str); 4] = [("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t")];

/// Reads a PLY file.
pub fn read_ply(path: &Path) -> Result<Mesh, MeshError> {
    let data = read_file(path)?;
    parse_ply(&data, path)
}

/// Parses PLY data held in memory; `file` is only used to name the source in errors.
pub fn parse_ply(data: &[u8], file: &Path) -> Result<Mesh, MeshError> {
    let parse_err = |detail: String| MeshError::Parse {
        file: file.to_path_buf(),
        format: "PLY",
        detail,
    };
    let ply_err = |e: ply_rs_bw::parser::ParseError| parse_err(shorten(&e.to_string()));
    if !data.starts_with(b"ply") {
        return Err(parse_err("missing the `ply` magic number".into()));
    }

    let mut reader = Reader::new(Cursor::new(data));
    let header = Parser::<Ignored>::new().read_header(&mut reader).map_err(ply_err)?;
    let remaining = data
        .len()
        .saturating_sub(usize::try_from(reader.get_ref().position()).unwrap_or(usize::MAX));

    // Refuse headers declaring more elements than the file can hold, before reading anything.
    let mut needed = 0usize;
    for def in header.elements.values() {
        needed = needed.saturating_add(def.count.saturating_mul(min_record_bytes(def, header.encoding)));
    }
    if needed > remaining {
        return Err(parse_err(format!(
            "the header declares at least {needed} bytes of data, but only {remaining} follow it (truncated file?)"
        )));
    }

    let vertex_def = header
        .elements
        .get("vertex")
        .ok_or_else(|| parse_err("no `vertex` element".into()))?;
    for axis in ["x", "y", "z"] {
        match vertex_def.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            Some(PropertyType::List(..)) => return Err(parse_err(format!("vertex property `{axis}` is a list"))),
            None => return Err(parse_err(format!("vertex element has no `{axis}` property"))),
        }
    }
    let vertex_uvs = UV_NAMES.iter().any(|(u, v)| {
        vertex_def
            .properties
            .get(*u)
            .is_some_and(|p| matches!(p.data_type, PropertyType::Scalar(_)))
            && vertex_def
                .properties
                .get(*v)
                .is_some_and(|p| matches!(p.data_type, PropertyType::Scalar(_)))
    });
    let face_def = header.elements.get("face");
    if let Some(def) = face_def {
        if def.count > 0 && !FACE_INDEX_NAMES.iter().any(|n| def.properties.contains_key(*n)) {
            return Err(parse_err("face element has no `vertex_indices` property".into()));
        }
    }
    let face_uvs = face_def.is_some_and(|d| d.properties.contains_key("texcoord"));

    // Elements must be read in header order.
    let mut vertices: Vec<PlyVertex> = Vec::new();
    let mut faces: Vec<PlyFace> = Vec::new();
    for (name, def) in &header.elements {
        match name.as_str() {
            "vertex" => {
                vertices = Parser::<PlyVertex>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(ply_err)?;
            }
            "face" => {
                faces = Parser::<PlyFace>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(ply_err)?;
            }
            _ => {
                Parser::<Ignored>::new()
                    .read_payload_for_element(&mut reader, def, &header)
                    .map_err(ply_err)?;
            }
        }
    }

    if vertices.len() > u32::MAX as usize {
        return Err(parse_err("too many vertices".into()));
    }
    let points: Vec<[f64; 3]> = vertices.iter().map(|v| v.xyz).collect();
    let mut face_offsets = Vec::with_capacity(faces.len() + 1);
    face_offsets.push(0u32);
    let mut face_indices = Vec::new();
    for (f, face) in faces.iter().enumerate() {
        if face.negative {
            return Err(parse_err(format!("face {f} has a negative vertex index")));
        }
        face_indices.extend_from_slice(&face.indices);
        face_offsets.push(u32::try_from(face_indices.len()).map_err(|_| parse_err("too many face corners".into()))?);
    }

    let uvs = if vertex_uvs {
        Some(Uvs {
            coords: vertices.iter().map(|v| v.uv).collect(),
            corner_indices: face_indices.clone(),
        })
    } else if face_uvs && !faces.is_empty() {
        if faces.iter().all(|f| f.texcoord.len() == 2 * f.indices.len()) {
            let coords: Vec<[f64; 2]> = faces
                .iter()
                .flat_map(|f| f.texcoord.chunks_exact(2).map(|c| [c[0], c[1]]))
                .collect();
            let corner_indices = (0..face_indices.len() as u32).collect();
            Some(Uvs { coords, corner_indices })
        } else {
            tracing::warn!(file = %file.display(), "PLY face texcoord lists do not match the corner counts; UVs dropped");
            None
        }
    } else {
        None
    };

    let mesh = Mesh {
        points,
        face_offsets,
        face_indices,
        uvs,
    };
    mesh.validate(file)?;
    Ok(mesh)
}

/// Keeps the first `MAX_DETAIL` characters of a parser message.
fn shorten(s: &str) -> String {
    if s.chars().count() <= MAX_DETAIL {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(MAX_DETAIL).collect();
        t.push('…');
        t
    }
}

/// Size of a scalar on disk, bytes.
fn scalar_size(t: &ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// A lower bound on the bytes one record of `def` occupies: binary, the scalar sizes plus the
/// list counts (lists may be empty), at least 1 so that the record count is bounded; ASCII, one
/// character per value plus separators.
fn min_record_bytes(def: &ElementDef, encoding: Encoding) -> usize {
    let n = def.properties.len();
    match encoding {
        Encoding::Ascii => (2 * n).saturating_sub(1),
        Encoding::BinaryLittleEndian | Encoding::BinaryBigEndian => def
            .properties
            .values()
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) => scalar_size(t),
                PropertyType::List(count, _) => scalar_size(count),
            })
            .sum::<usize>()
            .max(1),
    }
}

/// A scalar property as `f64`; `None` for lists.
fn scalar_f64(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => v.into(),
        Property::UChar(v) => v.into(),
        Property::Short(v) => v.into(),
        Property::UShort(v) => v.into(),
        Property::Int(v) => v.into(),
        Property::UInt(v) => v.into(),
        Property::Float(v) => v.into(),
        Property::Double(v) => v,
        _ => return None,
    })
}

/// Names of the face property holding the corner vertex indices.
const FACE_INDEX_NAMES: [&str; 2] = ["vertex_indices", "vertex_index"];

/// Skips every property of an element rigsynth does not use.
struct Ignored;

impl PropertyAccess for Ignored {
    fn new() -> Self {
        Ignored
    }
}

/// One `vertex` record: position, and UV when the file has one.
struct PlyVertex {
    xyz: [f64; 3],
    uv: [f64; 2],
}

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        PlyVertex {
            xyz: [0.0; 3],
            uv: [0.0; 2],
        }
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let slot = match name {
            "x" => &mut self.xyz[0],
            "y" => &mut self.xyz[1],
            "z" => &mut self.xyz[2],
            "s" | "u" | "texture_u" | "texture_s" => &mut self.uv[0],
            "t" | "v" | "texture_v" | "texture_t" => &mut self.uv[1],
            _ => return PropertyAccessResult::Ignored,
        };
        match scalar_f64(&property) {
            Some(x) => {
                *slot = x;
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// One `face` record: corner vertex indices, and per-corner UVs when the file has them.
struct PlyFace {
    indices: Vec<u32>,
    /// Set when a signed index list held a negative value.
    negative: bool,
    /// `2 · #corners` values `u0 v0 u1 v1 …`, when the face has a `texcoord` list.
    texcoord: Vec<f64>,
}

impl PlyFace {
    fn set_indices<T: Copy + TryInto<u32>>(&mut self, values: &[T]) {
        self.indices.clear();
        for &v in values {
            match v.try_into() {
                Ok(i) => self.indices.push(i),
                Err(_) => self.negative = true,
            }
        }
    }
}

impl PropertyAccess for PlyFace {
    fn new() -> Self {
        PlyFace {
            indices: Vec::new(),
            negative: false,
            texcoord: Vec::new(),
        }
    }

    fn begin_list_uint(&mut self, name: &str, _len: usize) -> BeginList<'_, u32> {
        if FACE_INDEX_NAMES.contains(&name) {
            BeginList::Fill(&mut self.indices)
        } else {
            BeginList::UseSetter
        }
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        if FACE_INDEX_NAMES.contains(&name) {
            match &property {
                Property::ListChar(v) => self.set_indices(v),
                Property::ListUChar(v) => self.set_indices(v),
                Property::ListShort(v) => self.set_indices(v),
                Property::ListUShort(v) => self.set_indices(v),
                Property::ListInt(v) => self.set_indices(v),
                Property::ListUInt(v) => self.set_indices(v),
                _ => return PropertyAccessResult::UnsupportedType,
            }
            PropertyAccessResult::Set
        } else if name == "texcoord" {
            self.texcoord = match property {
                Property::ListFloat(v) => v.into_iter().map(f64::from).collect(),
                Property::ListDouble(v) => v,
                _ => return PropertyAccessResult::UnsupportedType,
            };
            PropertyAccessResult::Set
        } else {
            PropertyAccessResult::Ignored
        }
    }
}

/// Writes `mesh` as binary little-endian PLY, atomically (`<path>.tmp`, fsync, rename; see [`super`]).
///
/// Coordinates are narrowed to `f32` (`property float x`…); a coordinate beyond the `f32` range
/// is refused. Faces are `list uchar uint vertex_indices` (`list uint uint` if a polygon has
/// more than 255 corners). UVs are written per vertex (`s`, `t`) when every vertex has a single
/// UV, else per face as a `texcoord` list (the seams survive); both read back with
/// [`read_ply`].
pub fn write_ply(path: &Path, mesh: &Mesh) -> Result<(), MeshError> {
    mesh.validate(path)?;
    if mesh.points.iter().flatten().any(|c| c.abs() > f64::from(f32::MAX)) {
        return Err(MeshError::Malformed {
            file: path.to_path_buf(),
            what: "a coordinate exceeds the f32 range of PLY".into(),
        });
    }
    write_atomic(path, |w| write_ply_to(w, mesh))
}

/// Writes `mesh` as binary little-endian PLY to `w` (see [`write_ply`]; the mesh must be valid).
pub fn write_ply_to<W: Write>(w: &mut W, mesh: &Mesh) -> std::io::Result<()> {
    let vertex_uvs = mesh.uvs.as_ref().and_then(|uv| per_vertex_uvs(mesh, uv));
    let big_faces = mesh.faces().any(|f| f.len() > 255);

    writeln!(w, "ply\nformat binary_little_endian 1.0\ncomment written by rigsynth")?;
    writeln!(w, "element vertex {}", mesh.n_vertices())?;
    writeln!(w, "property float x\nproperty float y\nproperty float z")?;
    if vertex_uvs.is_some() {
        writeln!(w, "property float s\nproperty float t")?;
    }
    writeln!(w, "element face {}", mesh.n_faces())?;
    writeln!(w, "property list {} uint vertex_indices", if big_faces { "uint" } else { "uchar" })?;
    if mesh.uvs.is_some() && vertex_uvs.is_none() {
        writeln!(w, "property list {} float texcoord", if big_faces { "uint" } else { "uchar" })?;
    }
    writeln!(w, "end_header")?;

    for (i, p) in mesh.points.iter().enumerate() {
        for c in p {
            w.write_all(&(*c as f32).to_le_bytes())?;
        }
        if let Some(uv) = &vertex_uvs {
            w.write_all(&(uv[i][0] as f32).to_le_bytes())?;
            w.write_all(&(uv[i][1] as f32).to_le_bytes())?;
        }
    }
    let write_count = |w: &mut W, n: usize| -> std::io::Result<()> {
        if big_faces {
            w.write_all(&(n as u32).to_le_bytes())
        } else {
            w.write_all(&[n as u8])
        }
    };
    for f in 0..mesh.n_faces() {
        let corners = mesh.face_corners(f);
        write_count(w, corners.len())?;
        for c in corners.clone() {
            w.write_all(&mesh.face_indices[c].to_le_bytes())?;
        }
        if let (Some(uv), None) = (&mesh.uvs, &vertex_uvs) {
            write_count(w, 2 * corners.len())?;
            for c in corners {
                let t = uv.coords[uv.corner_indices[c] as usize];
                w.write_all(&(t[0] as f32).to_le_bytes())?;
                w.write_all(&(t[1] as f32).to_le_bytes())?;
            }
        }
    }
    Ok(())
}

/// One UV per vertex (`#V` entries, `[0, 0]` for unused vertices) when no vertex has two
/// different UVs, else `None`.
fn per_vertex_uvs(mesh: &Mesh, uv: &Uvs) -> Option<Vec<[f64; 2]>> {
    let mut out: Vec<Option<[f64; 2]>> = vec![None; mesh.n_vertices()];
    for (c, &v) in mesh.face_indices.iter().enumerate() {
        let t = uv.coords[uv.corner_indices[c] as usize];
        match &mut out[v as usize] {
            slot @ None => *slot = Some(t),
            Some(prev) if *prev == t => {}
            Some(_) => return None,
        }
    }
    Some(out.into_iter().map(|t| t.unwrap_or([0.0, 0.0])).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(data: &[u8]) -> Result<Mesh, MeshError> {
        parse_ply(data, Path::new("scan.ply"))
    }

    fn parse_err(data: &[u8]) -> MeshError {
        let err = parse(data).expect_err("must be refused");
        assert!(err.to_string().contains("scan.ply"), "error must name the file: {err}");
        err
    }

    const ASCII_HEADER: &str = "ply\nformat ascii 1.0\ncomment test\nelement vertex 5\nproperty float x\n\
        property float y\nproperty double z\nproperty float s\nproperty float t\nproperty uchar red\n\
        element face 2\nproperty list uchar int vertex_indices\nelement edge 1\nproperty int vertex1\n\
        property int vertex2\nend_header\n";

    #[test]
    fn ascii_with_quad_triangle_and_vertex_uvs() {
        let text = format!(
            "{ASCII_HEADER}0 0 0 0 0 255\n1 0 0 1 0 255\n1 1 0.5 1 1 255\n0 1 0 0 1 255\n2 0.5 0 1 0.5 0\n\
             4 0 1 2 3\n3 1 4 2\n0 1\n"
        );
        let mesh = parse(text.as_bytes()).unwrap();
        assert_eq!(mesh.n_vertices(), 5);
        assert_eq!(mesh.points[2], [1.0, 1.0, 0.5]);
        assert_eq!(mesh.face(0), &[0, 1, 2, 3]);
        assert_eq!(mesh.face(1), &[1, 4, 2]);
        let uv = mesh.uvs.unwrap();
        assert_eq!(uv.coords[4], [1.0, 0.5]);
        assert_eq!(uv.corner_indices, vec![0, 1, 2, 3, 1, 4, 2]);
    }

    fn sample_mesh(seam: bool) -> Mesh {
        let points = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.25],
            [0.0, 1.0, 0.0],
            [2.0, 0.5, -1.5],
            [3.0, 3.0, 3.0],
        ];
        let mut mesh = Mesh::from_polygons(points, &[vec![0u32, 1, 2, 3], vec![1, 4, 2], vec![2, 4, 5, 3, 0]]);
        let n = mesh.face_indices.len();
        mesh.uvs = Some(if seam {
            Uvs {
                coords: (0..n).map(|i| [i as f64 / 8.0, 0.5]).collect(),
                corner_indices: (0..n as u32).collect(),
            }
        } else {
            Uvs {
                coords: (0..6).map(|i| [i as f64 / 8.0, 0.25]).collect(),
                corner_indices: mesh.face_indices.clone(),
            }
        });
        mesh
    }

    #[test]
    fn binary_round_trip_with_vertex_uvs_with_seams_and_without_uvs() {
        let dir = tempfile::tempdir().unwrap();
        for (name, mesh) in [
            ("vertex_uv", sample_mesh(false)),
            ("seams", sample_mesh(true)),
            (
                "plain",
                Mesh {
                    uvs: None,
                    ..sample_mesh(false)
                },
            ),
        ] {
            let path = dir.path().join(format!("{name}.ply"));
            write_ply(&path, &mesh).unwrap();
            let back = read_ply(&path).unwrap();
            // All sample values are exact in f32, so the round trip is exact.
            assert_eq!(back, mesh, "{name}");
            assert_eq!(super::super::read_mesh(&path).unwrap(), mesh);
        }
    }

    #[test]
    fn big_endian_with_double_coordinates_and_ushort_vertex_index() {
        let mut data = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\n\
            property double y\nproperty double z\nelement face 1\nproperty list uchar ushort vertex_index\nend_header\n"
            .to_vec();
        for p in [[0.0f64, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 2.5, 1e-9]] {
            for c in p {
                data.extend_from_slice(&c.to_be_bytes());
            }
        }
        data.push(3);
        for i in [0u16, 1, 2] {
            data.extend_from_slice(&i.to_be_bytes());
        }
        let mesh = parse(&data).unwrap();
        assert_eq!(mesh.points[2], [0.0, 2.5, 1e-9]);
        assert_eq!(mesh.face(0), &[0, 1, 2]);
        assert!(mesh.uvs.is_none());
    }

    fn binary_triangle(z1: f32, indices: [i32; 3]) -> Vec<u8> {
        let mut data = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
            property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
            .to_vec();
        for p in [[0.0f32, 0.0, 0.0], [1.0, 0.0, z1], [0.0, 1.0, 0.0]] {
            for c in p {
                data.extend_from_slice(&c.to_le_bytes());
            }
        }
        data.push(3);
        for i in indices {
            data.extend_from_slice(&i.to_le_bytes());
        }
        data
    }

    #[test]
    fn binary_triangle_reads() {
        let mesh = parse(&binary_triangle(0.5, [0, 1, 2])).unwrap();
        assert_eq!(mesh.points[1], [1.0, 0.0, 0.5]);
        assert_eq!(mesh.face(0), &[0, 1, 2]);
    }

    #[test]
    fn truncated_files_are_refused() {
        let full = binary_triangle(0.5, [0, 1, 2]);
        let header_len = full.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        for cut in [10, header_len - 3, header_len, header_len + 17, full.len() - 1] {
            assert!(matches!(parse_err(&full[..cut]), MeshError::Parse { .. }), "cut at {cut}");
        }
        let text = format!("{ASCII_HEADER}0 0 0 0 0 255\n1 0 0 1 0 255\n1 1 0.5 1");
        assert!(matches!(parse_err(text.as_bytes()), MeshError::Parse { .. }));
    }

    #[test]
    fn huge_declared_counts_are_refused_without_allocating() {
        let data = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000000\nproperty float x\n\
            property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\0\0\0\0";
        let err = parse_err(data);
        assert!(
            matches!(&err, MeshError::Parse { detail, .. } if detail.contains("truncated")),
            "{err:?}"
        );
        // An element without properties would otherwise loop for its whole count.
        let data = b"ply\nformat binary_little_endian 1.0\nelement junk 18446744073709551615\nend_header\n";
        assert!(matches!(parse_err(data), MeshError::Parse { .. }));
    }

    #[test]
    fn non_finite_coordinates_are_refused() {
        for bad in [f32::NAN, f32::INFINITY] {
            assert!(matches!(
                parse_err(&binary_triangle(bad, [0, 1, 2])),
                MeshError::NonFinite { vertex: 1, .. }
            ));
        }
        let ascii = |x: &str| {
            format!(
                "{ASCII_HEADER}0 0 0 0 0 255\n{x} 0 0 1 0 255\n1 1 0.5 1 1 255\n0 1 0 0 1 255\n2 0.5 0 1 0.5 0\n4 0 1 2 3\n3 1 4 2\n0 1\n"
            )
        };
        // 1e999 overflows f32 to infinity.
        assert!(matches!(
            parse_err(ascii("1e999").as_bytes()),
            MeshError::NonFinite { vertex: 1, .. }
        ));
        // The ASCII number grammar has no NaN literal: refused as a parse error.
        assert!(matches!(parse_err(ascii("nan").as_bytes()), MeshError::Parse { .. }));
        assert!(parse(ascii("-1.5e-3").as_bytes()).is_ok());
    }

    #[test]
    fn bad_indices_are_refused() {
        let err = parse_err(&binary_triangle(0.0, [0, 1, 3]));
        assert!(
            matches!(
                err,
                MeshError::IndexOutOfRange {
                    face: 0,
                    index: 3,
                    count: 3,
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(matches!(parse_err(&binary_triangle(0.0, [0, -1, 2])), MeshError::Parse { .. }));
    }

    #[test]
    fn empty_and_faceless_files_are_refused() {
        let data = b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n";
        assert!(matches!(parse_err(data), MeshError::Empty { .. }));
        let data = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n";
        assert!(matches!(parse_err(data), MeshError::Empty { .. }));
        assert!(matches!(parse_err(b""), MeshError::Parse { .. }));
    }

    #[test]
    fn junk_and_incomplete_headers_are_refused() {
        let junk: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 11) as u8).collect();
        assert!(matches!(parse_err(&junk), MeshError::Parse { .. }));
        let mut after_magic = b"ply\n".to_vec();
        after_magic.extend_from_slice(&junk);
        assert!(matches!(parse_err(&after_magic), MeshError::Parse { .. }));
        let no_xyz = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n";
        assert!(matches!(parse_err(no_xyz), MeshError::Parse { .. }));
        let float_indices = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
            element face 1\nproperty list uchar float vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        assert!(matches!(parse_err(float_indices), MeshError::Parse { .. }));
    }

    #[test]
    fn out_of_f32_range_is_refused_on_write() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = Mesh::from_polygons(vec![[0.0, 0.0, 0.0], [1e300, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0u32, 1, 2]]);
        let path = dir.path().join("big.ply");
        assert!(matches!(write_ply(&path, &mesh), Err(MeshError::Malformed { .. })));
        assert!(!path.exists());
    }
}
