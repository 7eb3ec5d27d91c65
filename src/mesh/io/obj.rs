//! Wavefront OBJ: a hand-written reader and an atomic writer.
//!
//! The reader is hand-written rather than built on `tobj` because `tobj` renumbers vertices per
//! model in order of first use by a face (and drops vertices no face uses). Datasets rely on
//! vertex correspondence, so here vertex `i` is always the `i`-th `v` line of the file, for
//! single- and multi-object files alike (objects and groups share OBJ's global vertex list and
//! are simply concatenated).
//!
//! Supported statements: `v x y z [w | r g b]` (extra values ignored), `vt u [v [w]]`, and
//! `f` with corners in any of the forms `v`, `v/vt`, `v//vn`, `v/vt/vn`, 1-based or negative
//! (relative) indices, polygons of any size kept as they are. Normals (`vn`), grouping,
//! smoothing, materials, lines and free-form geometry are ignored; `#` starts a comment and a
//! trailing `\` continues a line. Per-corner UVs are kept when every face corner has a `vt`
//! index; when only some have one the UVs are dropped (with a warning).

use std::collections::BTreeSet;
use std::io::Write;
use std::path::Path;

use super::{read_file, write_atomic};
use crate::mesh::{Mesh, MeshError, Uvs};

/// Statements that are valid OBJ but carry nothing rigsynth uses.
const IGNORED_STATEMENTS: &[&str] = &[
    "vn",
    "vp",
    "o",
    "g",
    "s",
    "mg",
    "usemtl",
    "mtllib",
    "l",
    "p",
    "cstype",
    "deg",
    "bmat",
    "step",
    "curv",
    "curv2",
    "surf",
    "parm",
    "trim",
    "hole",
    "scrv",
    "sp",
    "end",
    "con",
    "bevel",
    "c_interp",
    "d_interp",
    "lod",
    "usemap",
    "maplib",
    "shadow_obj",
    "trace_obj",
    "ctech",
    "stech",
    "call",
    "csh",
];

/// Reads an OBJ file. Vertex `i` of the result is the `i`-th `v` line of the file.
pub fn read_obj(path: &Path) -> Result<Mesh, MeshError> {
    let data = read_file(path)?;
    parse_obj(&data, path)
}

/// Parses OBJ text held in memory; `file` is only used to name the source in errors.
pub fn parse_obj(data: &[u8], file: &Path) -> Result<Mesh, MeshError> {
    let text = std::str::from_utf8(data).map_err(|e| MeshError::Parse {
        file: file.to_path_buf(),
        format: "OBJ",
        detail: format!("not a text file (invalid UTF-8 at byte {})", e.valid_up_to()),
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);

    let mut parser = ObjParser::new(file);
    // A logical line may span several physical lines joined by a trailing backslash.
    let mut logical = String::new();
    for (i, raw) in lines(text).enumerate() {
        if logical.is_empty() {
            parser.line = i + 1;
        }
        match raw.strip_suffix('\\') {
            Some(head) => {
                logical.push_str(head);
                logical.push(' ');
            }
            // The common case, a line on its own: parsed in place, not copied.
            None if logical.is_empty() => parser.statement(raw)?,
            None => {
                logical.push_str(raw);
                parser.statement(&logical)?;
                logical.clear();
            }
        }
    }
    if !logical.is_empty() {
        parser.statement(&logical)?;
    }
    let mesh = parser.finish();
    mesh.validate(file)?;
    Ok(mesh)
}

/// The length of `data`'s leading run of comment and plain `v` lines (a byte offset at a line
/// start, or the end): what differs between the shapes of one dataset, the rest (UVs, faces)
/// being the same text in every file. A line continued with `\\` or a byte-order mark ends the
/// run (the full reader handles them).
pub fn vertex_head_len(data: &[u8]) -> usize {
    let mut start = 0;
    while start < data.len() {
        let end = memchr::memchr(b'\n', &data[start..]).map_or(data.len(), |p| start + p);
        let line = &data[start..end];
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        let vertex = line.len() > 1 && line[0] == b'v' && (line[1] == b' ' || line[1] == b'\t');
        if !(vertex || line.first() == Some(&b'#')) || line.last() == Some(&b'\\') {
            break;
        }
        start = end + 1;
    }
    start.min(data.len())
}

/// The vertices of `head`, a run of comment and `v` lines as [`vertex_head_len`] delimits it,
/// parsed as [`parse_obj`] parses them (same errors, line numbers from the file's start).
pub fn parse_obj_vertices(head: &[u8], file: &Path) -> Result<Vec<[f64; 3]>, MeshError> {
    let text = std::str::from_utf8(head).map_err(|e| MeshError::Parse {
        file: file.to_path_buf(),
        format: "OBJ",
        detail: format!("not a text file (invalid UTF-8 at byte {})", e.valid_up_to()),
    })?;
    let mut parser = ObjParser::new(file);
    let mut n_lines = 0;
    for (i, raw) in lines(text).enumerate() {
        n_lines = i + 1;
        if let Some(p) = plain_vertex(raw).filter(|_| parser.points.len() < u32::MAX as usize) {
            parser.points.push(p);
            continue;
        }
        parser.line = n_lines;
        parser.statement(raw)?;
    }
    parser.line = n_lines;
    if !parser.face_indices.is_empty() || !parser.uv_coords.is_empty() {
        return Err(parser.error("not a run of vertex lines"));
    }
    Ok(parser.points)
}

/// The three numbers of a line that is exactly `v x y z` (one space between tokens, nothing
/// after `z`): what the statement parser would read from it, without its tokenizer. Any other
/// line (tabs, more spaces, a fourth number, a comment, a bad number) is `None` and goes to the
/// statement parser with its checks and messages. Datasets are written this way; reading them
/// is mostly this.
fn plain_vertex(line: &str) -> Option<[f64; 3]> {
    let rest = line.strip_prefix("v ")?;
    let i = memchr::memchr(b' ', rest.as_bytes())?;
    let j = i + 1 + memchr::memchr(b' ', &rest.as_bytes()[i + 1..])?;
    // A token with a space, tab, `#` or anything else but a number fails to parse.
    Some([rest[..i].parse().ok()?, rest[i + 1..j].parse().ok()?, rest[j + 1..].parse().ok()?])
}

/// The lines of `text` as [`str::lines`] gives them (`\n` or `\r\n` ends a line), found with
/// `memchr`: reading a dataset is mostly this and the number parsing.
fn lines(text: &str) -> impl Iterator<Item = &str> {
    let bytes = text.as_bytes();
    let mut start = 0;
    std::iter::from_fn(move || {
        if start >= bytes.len() {
            return None;
        }
        let end = memchr::memchr(b'\n', &bytes[start..]).map_or(bytes.len(), |p| start + p);
        // `\n` is one byte of UTF-8, so both ends are character boundaries.
        let line = &text[start..end];
        start = end + 1;
        Some(line.strip_suffix('\r').unwrap_or(line))
    })
}

/// Accumulates the mesh while the statements are read.
struct ObjParser<'a> {
    file: &'a Path,
    /// 1-based number of the line being parsed (first physical line of a continued line).
    line: usize,
    points: Vec<[f64; 3]>,
    uv_coords: Vec<[f64; 2]>,
    face_offsets: Vec<u32>,
    face_indices: Vec<u32>,
    /// Per corner: the `vt` index, or 0 when the corner has none.
    uv_corners: Vec<u32>,
    corners_without_uv: usize,
    unknown: BTreeSet<String>,
}

impl<'a> ObjParser<'a> {
    fn new(file: &'a Path) -> Self {
        ObjParser {
            file,
            line: 0,
            points: Vec::new(),
            uv_coords: Vec::new(),
            face_offsets: vec![0],
            face_indices: Vec::new(),
            uv_corners: Vec::new(),
            corners_without_uv: 0,
            unknown: BTreeSet::new(),
        }
    }

    fn error(&self, detail: impl std::fmt::Display) -> MeshError {
        MeshError::Parse {
            file: self.file.to_path_buf(),
            format: "OBJ",
            detail: format!("line {}: {detail}", self.line),
        }
    }

    /// Parses one logical line.
    fn statement(&mut self, text: &str) -> Result<(), MeshError> {
        let content = match memchr::memchr(b'#', text.as_bytes()) {
            Some(p) => &text[..p],
            None => text,
        };
        let mut tokens = content.split_ascii_whitespace();
        let Some(keyword) = tokens.next() else { return Ok(()) };
        match keyword {
            "v" => {
                let x = self.number(tokens.next(), "v", 3)?;
                let y = self.number(tokens.next(), "v", 3)?;
                let z = self.number(tokens.next(), "v", 3)?;
                if self.points.len() >= u32::MAX as usize {
                    return Err(self.error("too many vertices"));
                }
                self.points.push([x, y, z]);
            }
            "vt" => {
                let u = self.number(tokens.next(), "vt", 1)?;
                let v = match tokens.next() {
                    Some(t) => self.number(Some(t), "vt", 1)?,
                    None => 0.0,
                };
                if self.uv_coords.len() >= u32::MAX as usize {
                    return Err(self.error("too many texture coordinates"));
                }
                self.uv_coords.push([u, v]);
            }
            "f" => self.face(tokens)?,
            _ if IGNORED_STATEMENTS.contains(&keyword) => {}
            _ if is_identifier(keyword) => {
                self.unknown.insert(keyword.to_string());
            }
            _ => {
                let shown: String = keyword.chars().take(20).flat_map(char::escape_debug).collect();
                return Err(self.error(format!("unexpected `{shown}` (not an OBJ statement)")));
            }
        }
        Ok(())
    }

    /// A coordinate of a `what` statement, which needs at least `needed` numbers.
    fn number(&self, token: Option<&str>, what: &str, needed: usize) -> Result<f64, MeshError> {
        let Some(t) = token else {
            return Err(self.error(format!("`{what}` needs at least {needed} number(s)")));
        };
        t.parse::<f64>().map_err(|_| self.error(format!("`{t}` is not a number")))
    }

    fn face<'t>(&mut self, tokens: impl Iterator<Item = &'t str>) -> Result<(), MeshError> {
        let face_number = self.face_offsets.len() - 1;
        let start = self.face_indices.len();
        for token in tokens {
            let (v, vt) = self.corner(token, face_number)?;
            self.face_indices.push(v);
            match vt {
                Some(t) => self.uv_corners.push(t),
                None => {
                    self.uv_corners.push(0);
                    self.corners_without_uv += 1;
                }
            }
        }
        let n = self.face_indices.len() - start;
        if n < 3 {
            return Err(self.error(format!("face has {n} corner(s), needs at least 3")));
        }
        let end = u32::try_from(self.face_indices.len()).map_err(|_| self.error("too many face corners"))?;
        self.face_offsets.push(end);
        Ok(())
    }

    /// One face corner `v`, `v/vt`, `v//vn` or `v/vt/vn`: 0-based vertex and texture indices.
    fn corner(&self, token: &str, face: usize) -> Result<(u32, Option<u32>), MeshError> {
        let mut parts = token.split('/');
        let v = parts.next().unwrap_or("");
        let vt = parts.next().filter(|s| !s.is_empty());
        let vn = parts.next().filter(|s| !s.is_empty());
        if parts.next().is_some() {
            return Err(self.error(format!("bad face corner `{token}`")));
        }
        let v = self.index(v, self.points.len(), "vertex")?;
        let v = u32::try_from(v).map_err(|_| MeshError::IndexOutOfRange {
            file: self.file.to_path_buf(),
            face,
            index: v,
            count: self.points.len(),
        })?;
        let vt = match vt {
            Some(s) => {
                let t = self.index(s, self.uv_coords.len(), "texture coordinate")?;
                Some(u32::try_from(t).map_err(|_| self.error(format!("texture index `{s}` is too large")))?)
            }
            None => None,
        };
        if let Some(n) = vn {
            if n.parse::<i64>().is_err() {
                return Err(self.error(format!("bad normal index `{n}`")));
            }
        }
        Ok((v, vt))
    }

    /// Resolves a 1-based or negative (relative to the `count` elements read so far) index to a
    /// 0-based one. Positive indices are range-checked later (forward references are legal).
    fn index(&self, s: &str, count: usize, what: &str) -> Result<usize, MeshError> {
        let k: i64 = s.parse().map_err(|_| self.error(format!("bad {what} index `{s}`")))?;
        if k > 0 {
            usize::try_from(k - 1).map_err(|_| self.error(format!("{what} index `{s}` is too large")))
        } else if k < 0 {
            let back = usize::try_from(k.unsigned_abs()).unwrap_or(usize::MAX);
            count
                .checked_sub(back)
                .ok_or_else(|| self.error(format!("relative {what} index {k}, but only {count} read so far")))
        } else {
            Err(self.error(format!("{what} index 0 (OBJ indices start at 1)")))
        }
    }

    fn finish(self) -> Mesh {
        if !self.unknown.is_empty() {
            tracing::warn!(file = %self.file.display(), statements = ?self.unknown, "ignored unknown OBJ statements");
        }
        let uvs = if self.face_indices.is_empty() || self.corners_without_uv == self.face_indices.len() {
            None
        } else if self.corners_without_uv == 0 {
            Some(Uvs {
                coords: self.uv_coords,
                corner_indices: self.uv_corners,
            })
        } else {
            tracing::warn!(
                file = %self.file.display(),
                without = self.corners_without_uv,
                corners = self.face_indices.len(),
                "some face corners have no texture coordinate; UVs dropped"
            );
            None
        };
        Mesh {
            points: self.points,
            face_offsets: self.face_offsets,
            face_indices: self.face_indices,
            uvs,
        }
    }
}

/// True for a plausible statement keyword (ASCII letter, then letters, digits or `_`).
fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic()) && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Writes `mesh` as OBJ, atomically (`<path>.tmp`, fsync, rename; see [`super`]). The mesh is validated first.
///
/// Coordinates are written in the shortest form that parses back to the identical `f64`, so
/// `write_obj` followed by [`read_obj`] reproduces the mesh exactly (points, faces, UVs).
pub fn write_obj(path: &Path, mesh: &Mesh) -> Result<(), MeshError> {
    mesh.validate(path)?;
    write_atomic(path, |w| write_obj_to(w, mesh))
}

/// Writes `mesh` as OBJ text to `w`: `v x y z`, then `vt u v` and `f v/vt ...` when the mesh has
/// UVs, `f v ...` otherwise (1-based indices).
pub fn write_obj_to<W: Write>(w: &mut W, mesh: &Mesh) -> std::io::Result<()> {
    writeln!(w, "# rigsynth mesh: {} vertices, {} faces", mesh.n_vertices(), mesh.n_faces())?;
    for p in &mesh.points {
        writeln!(w, "v {:?} {:?} {:?}", p[0], p[1], p[2])?;
    }
    if let Some(uv) = &mesh.uvs {
        for c in &uv.coords {
            writeln!(w, "vt {:?} {:?}", c[0], c[1])?;
        }
    }
    for f in 0..mesh.n_faces() {
        w.write_all(b"f")?;
        for c in mesh.face_corners(f) {
            let v = u64::from(mesh.face_indices[c]) + 1;
            match &mesh.uvs {
                Some(uv) => write!(w, " {v}/{}", u64::from(uv.corner_indices[c]) + 1)?,
                None => write!(w, " {v}")?,
            }
        }
        w.write_all(b"\n")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_vertex_head_ends_at_the_first_other_line() {
        let text = "# header\nv 1 2 3\r\nv\t4 5 6\nvt 0 1\nv 7 8 9\nf 1 2 3\n";
        let cut = vertex_head_len(text.as_bytes());
        assert_eq!(&text[cut..], "vt 0 1\nv 7 8 9\nf 1 2 3\n");
        let head = parse_obj_vertices(&text.as_bytes()[..cut], Path::new("t.obj")).unwrap();
        assert_eq!(head, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        // A continued line, a byte-order mark and a blank line end it; the whole text when all
        // lines are vertices.
        for (t, want) in [
            ("v 1 2 \\\n3\n", 0),
            ("\u{feff}v 1 2 3\n", 0),
            ("v 1 2 3\n\nv 4 5 6\n", 8),
            ("v 1 2 3", 7),
        ] {
            assert_eq!(vertex_head_len(t.as_bytes()), want, "{t:?}");
        }
        // Lines off the plain `v x y z` form read as the full parser reads them.
        let odd = "v  1 2 3\nv 1\t2 3\nv 1 2 3 1\nv 1 2 3 # c\nv -1e3 +2.5 .5\nv 1 2 3#c\nv 1 2 3 \n";
        let mut full = ObjParser::new(Path::new("t.obj"));
        lines(odd).for_each(|l| full.statement(l).unwrap());
        let want = full.points;
        assert_eq!(want.len(), 7);
        assert_eq!(parse_obj_vertices(odd.as_bytes(), Path::new("t.obj")).unwrap(), want);
        let err = parse_obj_vertices(b"v 1 x 3\n", Path::new("t.obj")).unwrap_err().to_string();
        assert!(
            err.contains("t.obj") && err.contains("line 1") && err.contains("`x` is not a number"),
            "{err}"
        );
    }

    fn parse(text: &str) -> Result<Mesh, MeshError> {
        parse_obj(text.as_bytes(), Path::new("test.obj"))
    }

    /// Two quads, a triangle and a pentagon over 9 vertices, with per-corner UVs (a seam: vertex
    /// 1 has two UVs).
    fn mixed_mesh(with_uvs: bool) -> Mesh {
        let points = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.1],
            [2.0, 1.0, -0.25],
            [0.5, 2.0, 1e-7],
            [1.5, 2.0, 12345.678],
            [3.0, 0.5, 0.1f32 as f64],
        ];
        let polys: Vec<Vec<u32>> = vec![vec![0, 1, 4, 3], vec![1, 2, 5, 4], vec![3, 4, 6], vec![4, 5, 8, 7, 6]];
        let mut mesh = Mesh::from_polygons(points, &polys);
        if with_uvs {
            let coords: Vec<[f64; 2]> = (0..mesh.face_indices.len())
                .map(|i| [i as f64 / 16.0, 1.0 - i as f64 / 32.0])
                .collect();
            let corner_indices = (0..mesh.face_indices.len() as u32).collect();
            mesh.uvs = Some(Uvs { coords, corner_indices });
        }
        mesh
    }

    #[test]
    fn round_trip_with_and_without_uvs_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        for with_uvs in [false, true] {
            let mesh = mixed_mesh(with_uvs);
            let path = dir.path().join(format!("m{with_uvs}.obj"));
            write_obj(&path, &mesh).unwrap();
            let back = read_obj(&path).unwrap();
            assert_eq!(back, mesh, "with_uvs = {with_uvs}");
            assert_eq!(back.face(3).len(), 5, "the pentagon stays a pentagon");
            assert_eq!(back.face(0).len(), 4, "quads stay quads");
            assert!(!dir.path().join(format!("m{with_uvs}.obj.tmp")).exists());
        }
    }

    #[test]
    fn vertex_order_is_the_order_of_v_lines() {
        // Faces use the vertices in an order unrelated to the v lines; vertex 5 is unused.
        let mesh = parse(
            "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 5 5 5\nv 9 9 9\n\
             f 5 3 4\nf 2 3 5\nf 1 2 5\n",
        )
        .unwrap();
        assert_eq!(mesh.n_vertices(), 6);
        assert_eq!(mesh.points[4], [5.0, 5.0, 5.0]);
        assert_eq!(mesh.points[5], [9.0, 9.0, 9.0]);
        assert_eq!(mesh.face(0), &[4, 2, 3]);
        assert_eq!(mesh.face(2), &[0, 1, 4]);
    }

    #[test]
    fn all_face_corner_forms_parse() {
        let head = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n";
        for (face, uv) in [
            ("f 1 2 3 4", false),
            ("f 1/1 2/2 3/3 4/4", true),
            ("f 1//1 2//1 3//1 4//1", false),
            ("f 1/1/1 2/2/1 3/3/1 4/4/1", true),
            ("f -4/-4/-1 -3/-3/-1 -2/-2/-1 -1/-1/-1", true),
        ] {
            let mesh = parse(&format!("{head}{face}\n")).unwrap_or_else(|e| panic!("{face}: {e}"));
            assert_eq!(mesh.face(0), &[0, 1, 2, 3], "{face}");
            assert_eq!(mesh.uvs.is_some(), uv, "{face}");
            if let Some(uvs) = &mesh.uvs {
                assert_eq!(uvs.corner_indices, vec![0, 1, 2, 3]);
                assert_eq!(uvs.coords[2], [1.0, 1.0]);
            }
        }
    }

    #[test]
    fn objects_and_groups_are_concatenated_with_global_indices() {
        let mesh = parse(
            "mtllib x.mtl\no a\nv 0 0 0\nv 1 0 0\nv 0 1 0\ng g1\nusemtl skin\ns 1\nf 1 2 3\n\
             o b\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nf 4 5 6 7\nf -1 -4 1\n",
        )
        .unwrap();
        assert_eq!(mesh.n_vertices(), 7);
        assert_eq!(mesh.n_faces(), 3);
        assert_eq!(mesh.face(1), &[3, 4, 5, 6]);
        assert_eq!(mesh.face(2), &[6, 3, 0]);
    }

    #[test]
    fn lines_are_those_of_str_lines() {
        for text in ["", "a", "a\n", "a\r\nb", "\n\n", "a\r\n\r\nb\n", "é\nü\r\n", "x\ry\nz"] {
            let ours: Vec<&str> = super::lines(text).collect();
            let std: Vec<&str> = text.lines().collect();
            assert_eq!(ours, std, "{text:?}");
        }
        // A bare `\r` ending the text is stripped (whitespace to the statement parser anyway).
        assert_eq!(super::lines("v 1 2 3\r").collect::<Vec<_>>(), ["v 1 2 3"]);
    }

    #[test]
    fn comments_crlf_continuations_bom_and_extra_values() {
        let mesh =
            parse("\u{feff}# header\r\nv 0 0 0 1.0\r\nv 1 0 0 0.5 0.5 0.5\r\nv 0 1 0 # inline\r\nvt 0.5\r\nf 1/1 \\\r\n 2/1 3/1\r\n")
                .unwrap();
        assert_eq!(mesh.points[1], [1.0, 0.0, 0.0]);
        assert_eq!(mesh.face(0), &[0, 1, 2]);
        assert_eq!(mesh.uvs.unwrap().coords, vec![[0.5, 0.0]]);
    }

    #[test]
    fn uvs_on_only_some_faces_are_dropped() {
        let mesh = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf 2 4 3\n").unwrap();
        assert!(mesh.uvs.is_none());
        assert_eq!(mesh.n_faces(), 2);
    }

    fn parse_err(text: &[u8]) -> MeshError {
        let err = parse_obj(text, Path::new("bad/face.obj")).expect_err("must be refused");
        assert!(err.to_string().contains("face.obj"), "error must name the file: {err}");
        err
    }

    #[test]
    fn truncated_lines_are_refused() {
        for text in [
            "v 0 0 0\nv 1 0 0\nv 0 1",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2",
        ] {
            let err = parse_err(text.as_bytes());
            match &err {
                MeshError::Parse { detail, .. } => assert!(detail.starts_with("line "), "{detail}"),
                other => panic!("{text:?}: unexpected {other:?}"),
            }
        }
        // "3/" has an empty vt, which is legal.
        assert!(parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3/").is_ok());
    }

    #[test]
    fn non_finite_coordinates_are_refused() {
        for bad in ["nan", "NaN", "inf", "-inf", "1e999"] {
            let err = parse_err(format!("v 0 0 0\nv 1 {bad} 0\nv 0 1 0\nf 1 2 3\n").as_bytes());
            assert!(matches!(err, MeshError::NonFinite { vertex: 1, .. }), "{bad}: {err:?}");
        }
    }

    #[test]
    fn out_of_range_indices_are_refused() {
        let err = parse_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n");
        assert!(
            matches!(
                err,
                MeshError::IndexOutOfRange {
                    face: 1,
                    index: 3,
                    count: 3,
                    ..
                }
            ),
            "{err:?}"
        );
        let err = parse_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999\n");
        assert!(matches!(err, MeshError::IndexOutOfRange { face: 0, count: 3, .. }), "{err:?}");
        assert!(matches!(
            parse_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n"),
            MeshError::Parse { .. }
        ));
        assert!(matches!(
            parse_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"),
            MeshError::Parse { .. }
        ));
        assert!(matches!(
            parse_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n"),
            MeshError::Malformed { .. }
        ));
        assert!(matches!(
            parse_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n"),
            MeshError::Parse { .. }
        ));
        assert!(matches!(
            parse_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1/1/1 2 3\n"),
            MeshError::Parse { .. }
        ));
    }

    #[test]
    fn empty_meshes_are_refused() {
        for text in ["", "# nothing\n\n", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", "o empty\ng x\n"] {
            assert!(matches!(parse_err(text.as_bytes()), MeshError::Empty { .. }), "{text:?}");
        }
    }

    #[test]
    fn binary_junk_is_refused() {
        let junk: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
        assert!(matches!(parse_err(&junk), MeshError::Parse { .. }));
        // Valid UTF-8 with control characters is not OBJ either.
        assert!(matches!(parse_err(b"v 0 0 0\n\x01\x02\x03 garbage\n"), MeshError::Parse { .. }));
        // A PNG header.
        assert!(matches!(parse_err(b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR"), MeshError::Parse { .. }));
    }

    #[test]
    fn writing_an_invalid_mesh_is_refused_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.obj");
        let mesh = Mesh::from_polygons(vec![[0.0, f64::NAN, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0u32, 1, 2]]);
        assert!(matches!(write_obj(&path, &mesh), Err(MeshError::NonFinite { vertex: 0, .. })));
        assert!(!path.exists());
    }

    proptest! {
        #[test]
        fn any_finite_coordinates_round_trip_exactly(
            coords in proptest::collection::vec(proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO, 9..60),
        ) {
            let points: Vec<[f64; 3]> = coords.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            let n = points.len() as u32;
            let tris: Vec<[u32; 3]> = (0..n - 2).map(|i| [i, i + 1, i + 2]).collect();
            let mesh = Mesh::from_polygons(points, &tris);
            let mut text = Vec::new();
            write_obj_to(&mut text, &mesh).unwrap();
            let back = parse_obj(&text, Path::new("p.obj")).unwrap();
            prop_assert_eq!(back, mesh);
        }
    }
}
