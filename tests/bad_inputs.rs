//! A corpus of bad inputs through one running daemon (a tiny model): for every kind, where the
//! scan ends up (failed/ with its report, or done/ for odd but valid files), the reason in its
//! `error.json`, that nothing outside the root leaks into a report, and that the next good scan
//! after it is processed. Table-driven: each row makes its files in `ingest/` (and, for glTF
//! buffers, beside the claimed scan in `processing/`).

mod common;

use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::cli::{model_and_scans, s};
use common::daemon::{names, report, Daemon};
use rigsynth::daemon::failure::failed_name;
use serde_json::json;

/// Bytes of a file outside the root that must never reach a report.
const SECRET: &str = "TOPSECRET-4f1d9a-not-for-reports";

/// Where a kind must end.
enum End {
    /// In failed/ with a report of one of these stages whose error contains `why`.
    Failed {
        stages: &'static [&'static str],
        why: &'static str,
    },
    /// In done/ with a cache (odd but valid).
    Done,
}
use End::*;

const READ: &[&str] = &["read"];
const INGEST: &[&str] = &["ingest"];
const REGISTER: &[&str] = &["register"];
const READ_OR_REGISTER: &[&str] = &["read", "register"];
const ANY_SOLVE: &[&str] = &["register", "global_fit", "local_expression", "local_identity"];

/// What a row gets to make its files.
struct Ctx<'a> {
    ingest: &'a Path,
    processing: &'a Path,
    outside: &'a Path,
    good: &'a [u8],
}

impl Ctx<'_> {
    /// Writes `bytes` as `ingest/<name>` (through a `.part` rename, as a careful client would).
    fn put(&self, name: &str, bytes: &[u8]) {
        let tmp = self.ingest.join(format!("{name}.part"));
        std::fs::write(&tmp, bytes).unwrap();
        std::fs::rename(&tmp, self.ingest.join(name)).unwrap();
    }

    fn side(&self, scan: &str, kind: &str, bytes: &[u8]) {
        std::fs::write(self.ingest.join(format!("{scan}.{kind}.json")), bytes).unwrap();
    }

    fn good_text(&self) -> String {
        String::from_utf8(self.good.to_vec()).unwrap()
    }

    /// The good scan with its first vertex line replaced by `line`.
    fn first_vertex(&self, line: &str) -> Vec<u8> {
        let t = self.good_text();
        let first = t.lines().find(|l| l.starts_with("v ")).unwrap().to_string();
        t.replacen(&first, line, 1).into_bytes()
    }

    /// The good scan with `line` appended.
    fn with_line(&self, line: &str) -> Vec<u8> {
        format!("{}\n{line}\n", self.good_text()).into_bytes()
    }

    fn points_and_faces(&self) -> (Vec<[f32; 3]>, Vec<u32>) {
        let mesh = rigsynth::mesh::io::obj::parse_obj(self.good, Path::new("good.obj")).unwrap();
        let tri = rigsynth::mesh::triangulate::triangulate(&mesh);
        (
            mesh.points.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect(),
            tri.iter().flatten().copied().collect(),
        )
    }
}

/// A GLB of `doc` and `bin`.
fn glb(doc: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut j = serde_json::to_vec(doc).unwrap();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while !b.len().is_multiple_of(4) {
        b.push(0);
    }
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + j.len() + 8 + b.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b);
    out
}

/// A triangle's buffer (3 f32 positions, 3 u16 indices) and its document; `buffer` is the buffer object.
fn tri_doc(buffer: serde_json::Value) -> (serde_json::Value, Vec<u8>) {
    let mut b = Vec::new();
    for p in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        p.iter().for_each(|c| b.extend_from_slice(&c.to_le_bytes()));
    }
    for i in [0u16, 1, 2] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    let doc = json!({
        "asset": {"version": "2.0"},
        "buffers": [buffer],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 6}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"}
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}]
    });
    (doc, b)
}

/// A `.gltf` whose buffer is `uri` (42 bytes declared unless `len`).
fn gltf_uri(uri: &str, len: Option<u64>) -> Vec<u8> {
    let (doc, _) = tri_doc(json!({"byteLength": len.unwrap_or(42), "uri": uri}));
    serde_json::to_vec(&doc).unwrap()
}

/// A GLB of the triangle with `edit` applied to its document.
fn tri_glb(edit: impl FnOnce(&mut serde_json::Value, &mut Vec<u8>)) -> Vec<u8> {
    let (mut doc, mut bin) = tri_doc(json!({"byteLength": 42}));
    edit(&mut doc, &mut bin);
    glb(&doc, &bin)
}

/// The good scan as a binary GLB (same topology: must be processed).
fn good_glb(cx: &Ctx) -> Vec<u8> {
    let (points, idx) = cx.points_and_faces();
    let mut bin = Vec::new();
    points.iter().flatten().for_each(|c| bin.extend_from_slice(&c.to_le_bytes()));
    let pos_len = bin.len();
    idx.iter().for_each(|i| bin.extend_from_slice(&i.to_le_bytes()));
    let (lo, hi) = points.iter().fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| {
        (
            [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
            [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
        )
    });
    let doc = json!({
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": pos_len}, {"buffer": 0, "byteOffset": pos_len, "byteLength": bin.len() - pos_len}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": points.len(), "type": "VEC3", "min": lo, "max": hi},
            {"bufferView": 1, "componentType": 5125, "count": idx.len(), "type": "SCALAR"}
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}]
    });
    glb(&doc, &bin)
}

fn ply_header(encoding: &str, nv: &str, extra: &str) -> String {
    format!("ply\nformat {encoding} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n{extra}element face 1\nproperty list uchar int vertex_indices\nend_header\n")
}

/// One row: the name dropped into ingest/, how to make it, where it must end.
type Make = fn(&Ctx, &str);

fn kinds() -> Vec<(String, Make, End)> {
    let long_stem = "x".repeat(246);
    let mid_stem = "y".repeat(205);
    let rows: Vec<(&str, Make, End)> = vec![
        // --- OBJ
        (
            "empty.obj",
            |c, n| c.put(n, b""),
            Failed {
                stages: READ,
                why: "empty",
            },
        ),
        (
            "spaces.obj",
            |c, n| c.put(n, b"   \n\t\n  \n"),
            Failed {
                stages: READ,
                why: "empty",
            },
        ),
        (
            "comments.obj",
            |c, n| c.put(n, b"# nothing\n# at all\n"),
            Failed {
                stages: READ,
                why: "empty",
            },
        ),
        (
            "binary-junk.obj",
            |c, n| c.put(n, &[0u8, 159, 146, 150, 255, 1, 2, 3, 10, 118, 32, 49]),
            Failed {
                stages: READ,
                why: "not a text file",
            },
        ),
        (
            "utf16.obj",
            |c, n| {
                c.put(
                    n,
                    &"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
                        .encode_utf16()
                        .flat_map(|u| u.to_le_bytes())
                        .collect::<Vec<u8>>(),
                )
            },
            Failed {
                stages: READ,
                why: "not a valid OBJ",
            },
        ),
        (
            "nul-bytes.obj",
            |c, n| c.put(n, &c.first_vertex("v 0\0 0 0")),
            Failed {
                stages: READ,
                why: "not a valid OBJ",
            },
        ),
        (
            "no-faces.obj",
            |c, n| c.put(n, b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
            Failed {
                stages: READ,
                why: "empty",
            },
        ),
        (
            "index-zero.obj",
            |c, n| c.put(n, &c.with_line("f 0 1 2")),
            Failed {
                stages: READ,
                why: "index 0",
            },
        ),
        (
            "index-too-big.obj",
            |c, n| c.put(n, &c.with_line("f 1 2 999999")),
            Failed {
                stages: READ,
                why: "refers to vertex",
            },
        ),
        (
            "index-huge.obj",
            |c, n| c.put(n, &c.with_line("f 1 2 99999999999999999999999")),
            Failed {
                stages: READ,
                why: "bad vertex index",
            },
        ),
        (
            "index-negative.obj",
            |c, n| c.put(n, &c.with_line("f -1 -2 -99999999")),
            Failed {
                stages: READ,
                why: "relative vertex index",
            },
        ),
        (
            "nan.obj",
            |c, n| c.put(n, &c.first_vertex("v nan 0 0")),
            Failed { stages: READ, why: "NaN" },
        ),
        (
            "inf.obj",
            |c, n| c.put(n, &c.first_vertex("v inf 0 0")),
            Failed {
                stages: READ,
                why: "NaN or infinite",
            },
        ),
        (
            "overflow.obj",
            |c, n| c.put(n, &c.first_vertex("v 1e309 0 0")),
            Failed {
                stages: READ,
                why: "NaN or infinite",
            },
        ),
        (
            "short-vertex.obj",
            |c, n| c.put(n, &c.first_vertex("v 1 2")),
            Failed {
                stages: READ,
                why: "needs at least 3",
            },
        ),
        (
            "word-vertex.obj",
            |c, n| c.put(n, &c.first_vertex("v a b c")),
            Failed {
                stages: READ,
                why: "is not a number",
            },
        ),
        (
            "garbage-statement.obj",
            |c, n| c.put(n, &c.with_line("@@@ 1 2 3")),
            Failed {
                stages: READ,
                why: "not an OBJ statement",
            },
        ),
        (
            "two-corners.obj",
            |c, n| c.put(n, &c.with_line("f 1 2")),
            Failed {
                stages: READ,
                why: "needs at least 3",
            },
        ),
        (
            "bad-corner.obj",
            |c, n| c.put(n, &c.with_line("f 1/2/3/4 2 3")),
            Failed {
                stages: READ,
                why: "bad face corner",
            },
        ),
        (
            "bad-normal-index.obj",
            |c, n| c.put(n, &c.with_line("f 1//x 2//1 3//1")),
            Failed {
                stages: READ,
                why: "bad normal index",
            },
        ),
        (
            "cut-before-faces.obj",
            |c, n| {
                let t = c.good_text();
                c.put(n, &t.as_bytes()[..t.find("\nf ").unwrap()])
            },
            Failed {
                stages: READ,
                why: "empty",
            },
        ),
        (
            "continuation-at-end.obj",
            |c, n| c.put(n, &c.with_line("f 1 2 \\")),
            Failed {
                stages: READ,
                why: "needs at least 3",
            },
        ),
        (
            "long-line.obj",
            |c, n| c.put(n, &c.with_line(&format!("v 1 2 3{}", "4".repeat(1 << 20)))),
            Failed {
                stages: READ,
                why: "NaN or infinite",
            },
        ),
        (
            "tetrahedron.obj",
            |c, n| c.put(n, b"v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n"),
            Failed { stages: REGISTER, why: "" },
        ),
        (
            "one-triangle.obj",
            |c, n| c.put(n, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
            Failed {
                stages: READ_OR_REGISTER,
                why: "",
            },
        ),
        (
            "collapsed.obj",
            |c, n| {
                let t: String = c
                    .good_text()
                    .lines()
                    .map(|l| {
                        if l.starts_with("v ") {
                            "v 1 1 1".to_string()
                        } else {
                            l.to_string()
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("\n");
                c.put(n, t.as_bytes())
            },
            Failed {
                stages: ANY_SOLVE,
                why: "",
            },
        ),
        (
            "huge-coordinates.obj",
            |c, n| {
                let t: String = c
                    .good_text()
                    .lines()
                    .map(|l| match l.strip_prefix("v ") {
                        Some(r) => format!(
                            "v {}",
                            r.split_whitespace().map(|x| format!("{}e300", x)).collect::<Vec<_>>().join(" ")
                        ),
                        None => l.to_string(),
                    })
                    .collect::<Vec<_>>()
                    .join("\n");
                c.put(n, t.as_bytes())
            },
            Failed {
                stages: ANY_SOLVE,
                why: "",
            },
        ),
        (
            "sparse-5gib.obj",
            |c, n| {
                let tmp = c.ingest.join(format!("{n}.part"));
                std::fs::File::create(&tmp).unwrap().set_len(5 << 30).unwrap();
                std::fs::rename(&tmp, c.ingest.join(n)).unwrap();
            },
            Failed {
                stages: READ,
                why: "more than the",
            },
        ),
        (
            "model-as-scan.obj",
            |c, n| c.put(n, b"\x08\0\0\0\0\0\0\0{}      "),
            Failed {
                stages: READ,
                why: "not an OBJ statement",
            },
        ),
        // --- PLY
        (
            "magic-only.ply",
            |c, n| c.put(n, b"ply"),
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "no-magic.ply",
            |c, n| c.put(n, b"format ascii 1.0\nend_header\n"),
            Failed {
                stages: READ,
                why: "magic",
            },
        ),
        (
            "no-end-header.ply",
            |c, n| c.put(n, b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"),
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "huge-count.ply",
            |c, n| c.put(n, ply_header("binary_little_endian", "4000000000", "").as_bytes()),
            Failed {
                stages: READ,
                why: "truncated file",
            },
        ),
        (
            "truncated-binary.ply",
            |c, n| {
                let mut b = ply_header("binary_little_endian", "3", "").into_bytes();
                b.extend_from_slice(&[0u8; 20]);
                c.put(n, &b)
            },
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "words.ply",
            |c, n| {
                c.put(
                    n,
                    format!("{}a b c\nd e f\ng h i\n3 0 1 2\n", ply_header("ascii", "3", "")).as_bytes(),
                )
            },
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "no-vertex-element.ply",
            |c, n| {
                c.put(
                    n,
                    b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n",
                )
            },
            Failed {
                stages: READ,
                why: "no `vertex` element",
            },
        ),
        (
            "x-is-a-list.ply",
            |c, n| {
                c.put(n, b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\nproperty float y\nproperty float z\nend_header\n1 0 0 0\n")
            },
            Failed {
                stages: READ,
                why: "is a list",
            },
        ),
        (
            "no-z.ply",
            |c, n| {
                c.put(
                    n,
                    b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n",
                )
            },
            Failed {
                stages: READ,
                why: "no `z` property",
            },
        ),
        (
            "face-without-indices.ply",
            |c, n| {
                c.put(n, b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int other\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
            },
            Failed {
                stages: READ,
                why: "no `vertex_indices`",
            },
        ),
        (
            "negative-index.ply",
            |c, n| {
                c.put(
                    n,
                    format!("{}0 0 0\n1 0 0\n0 1 0\n3 0 1 -2\n", ply_header("ascii", "3", "")).as_bytes(),
                )
            },
            Failed {
                stages: READ,
                why: "negative vertex index",
            },
        ),
        (
            "index-out-of-range.ply",
            |c, n| {
                c.put(
                    n,
                    format!("{}0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", ply_header("ascii", "3", "")).as_bytes(),
                )
            },
            Failed {
                stages: READ,
                why: "refers to vertex 7",
            },
        ),
        (
            "nan-binary.ply",
            |c, n| {
                let mut b = ply_header("binary_little_endian", "3", "").into_bytes();
                for v in [f32::NAN, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
                    b.extend_from_slice(&v.to_le_bytes());
                }
                b.push(3);
                [0i32, 1, 2].iter().for_each(|i| b.extend_from_slice(&i.to_le_bytes()));
                c.put(n, &b)
            },
            Failed { stages: READ, why: "NaN" },
        ),
        (
            "big-endian-truncated.ply",
            |c, n| {
                let mut b = ply_header("binary_big_endian", "3", "").into_bytes();
                b.extend_from_slice(&1.0f32.to_be_bytes());
                c.put(n, &b)
            },
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "middle-endian.ply",
            |c, n| c.put(n, ply_header("binary_middle_endian", "3", "").as_bytes()),
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "unknown-type.ply",
            |c, n| c.put(n, b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quaternion x\nend_header\n"),
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "float-list-count.ply",
            |c, n| {
                c.put(n, b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list float int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
            },
            Failed {
                stages: REGISTER,
                why: "too few for a face scan",
            },
        ),
        (
            "short-line.ply",
            |c, n| {
                c.put(
                    n,
                    format!("{}0 0\n1 0 0\n0 1 0\n3 0 1 2\n", ply_header("ascii", "3", "")).as_bytes(),
                )
            },
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "list-past-end.ply",
            |c, n| {
                let mut b = ply_header("binary_little_endian", "3", "").into_bytes();
                for v in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
                    b.extend_from_slice(&v.to_le_bytes());
                }
                b.push(255);
                b.extend_from_slice(&[0u8; 8]);
                c.put(n, &b)
            },
            Failed {
                stages: READ,
                why: "not a valid PLY",
            },
        ),
        (
            "vertices-only.ply",
            |c, n| {
                c.put(n, b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
            },
            Failed {
                stages: READ,
                why: "empty",
            },
        ),
        // --- glTF / GLB
        (
            "not-json.gltf",
            |c, n| c.put(n, b"{ this is not json"),
            Failed {
                stages: READ,
                why: "invalid glTF JSON",
            },
        ),
        (
            "no-meshes.gltf",
            |c, n| c.put(n, br#"{"asset": {"version": "2.0"}}"#),
            Failed {
                stages: READ,
                why: "no mesh",
            },
        ),
        (
            "deep-json.gltf",
            |c, n| c.put(n, format!("{}{}", "[".repeat(100_000), "]".repeat(100_000)).as_bytes()),
            Failed {
                stages: READ,
                why: "invalid glTF JSON",
            },
        ),
        (
            "uri-absolute.gltf",
            |c, n| c.put(n, &gltf_uri(&c.outside.join("secret.bin").display().to_string(), None)),
            Failed {
                stages: READ,
                why: "absolute path",
            },
        ),
        (
            "uri-parent.gltf",
            |c, n| c.put(n, &gltf_uri("../../secret.bin", None)),
            Failed { stages: READ, why: "'..'" },
        ),
        (
            "uri-encoded-parent.gltf",
            |c, n| c.put(n, &gltf_uri("%2E%2E/%2e%2e/secret.bin", None)),
            Failed { stages: READ, why: "'..'" },
        ),
        (
            "uri-etc-passwd.gltf",
            |c, n| c.put(n, &gltf_uri("/etc/passwd", None)),
            Failed {
                stages: READ,
                why: "absolute path",
            },
        ),
        (
            "uri-file-scheme.gltf",
            |c, n| c.put(n, &gltf_uri("file:///etc/passwd", None)),
            Failed {
                stages: READ,
                why: "unsupported URI",
            },
        ),
        (
            "uri-http.gltf",
            |c, n| c.put(n, &gltf_uri("http://127.0.0.1:9/x.bin", None)),
            Failed {
                stages: READ,
                why: "unsupported URI",
            },
        ),
        (
            "uri-dev-zero.gltf",
            |c, n| c.put(n, &gltf_uri("/dev/zero", Some(1 << 40))),
            Failed {
                stages: READ,
                why: "more than",
            },
        ),
        (
            "uri-dev-zero-small.gltf",
            |c, n| c.put(n, &gltf_uri("/dev/zero", None)),
            Failed {
                stages: READ,
                why: "absolute path",
            },
        ),
        (
            "uri-fifo.gltf",
            |c, n| {
                assert!(std::process::Command::new("mkfifo")
                    .arg(c.processing.join("pipe.bin"))
                    .status()
                    .unwrap()
                    .success());
                c.put(n, &gltf_uri("pipe.bin", None))
            },
            Failed { stages: READ, why: "FIFO" },
        ),
        (
            "uri-symlink-out.gltf",
            |c, n| {
                std::os::unix::fs::symlink(c.outside.join("secret.bin"), c.processing.join("link.bin")).unwrap();
                c.put(n, &gltf_uri("link.bin", None))
            },
            Failed {
                stages: READ,
                why: "symbolic link leading out",
            },
        ),
        (
            "uri-folder.gltf",
            |c, n| {
                std::fs::create_dir_all(c.processing.join("dir.bin")).unwrap();
                c.put(n, &gltf_uri("dir.bin", None))
            },
            Failed {
                stages: READ,
                why: "a folder",
            },
        ),
        (
            "uri-empty.gltf",
            |c, n| c.put(n, &gltf_uri("", None)),
            Failed {
                stages: READ,
                why: "folder itself",
            },
        ),
        (
            "uri-nul.gltf",
            |c, n| c.put(n, &gltf_uri("a%00b.bin", None)),
            Failed { stages: READ, why: "NUL" },
        ),
        (
            "uri-missing.gltf",
            |c, n| c.put(n, &gltf_uri("missing.bin", None)),
            Failed {
                stages: READ,
                why: "missing.bin",
            },
        ),
        (
            "uri-bad-escape.gltf",
            |c, n| c.put(n, &gltf_uri("%zz.bin", None)),
            Failed {
                stages: READ,
                why: "malformed URI",
            },
        ),
        (
            "data-uri-not-base64.gltf",
            |c, n| c.put(n, &gltf_uri("data:application/octet-stream,AAAA", None)),
            Failed {
                stages: READ,
                why: "not base64",
            },
        ),
        (
            "data-uri-bad-base64.gltf",
            |c, n| c.put(n, &gltf_uri("data:application/octet-stream;base64,@@@@", None)),
            Failed {
                stages: READ,
                why: "invalid base64",
            },
        ),
        (
            "data-uri-short.gltf",
            |c, n| {
                c.put(
                    n,
                    &gltf_uri("data:application/octet-stream;base64,AAAA", Some(1_000_000_000_000_000)),
                )
            },
            Failed {
                stages: READ,
                why: "more than",
            },
        ),
        (
            "huge-count.glb",
            |c, n| c.put(n, &tri_glb(|d, _| d["accessors"][0]["count"] = json!(4_000_000_000u64))),
            Failed {
                stages: READ,
                why: "do not fit",
            },
        ),
        (
            "view-past-buffer.glb",
            |c, n| c.put(n, &tri_glb(|d, _| d["bufferViews"][0]["byteOffset"] = json!(1u64 << 40))),
            Failed {
                stages: READ,
                why: "past the end",
            },
        ),
        (
            "small-stride.glb",
            |c, n| c.put(n, &tri_glb(|d, _| d["bufferViews"][0]["byteStride"] = json!(4))),
            Failed {
                stages: READ,
                why: "byte stride",
            },
        ),
        (
            "position-missing.glb",
            |c, n| {
                c.put(
                    n,
                    &tri_glb(|d, _| d["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(99)),
                )
            },
            Failed {
                stages: READ,
                why: "does not exist",
            },
        ),
        (
            "lines-mode.glb",
            |c, n| c.put(n, &tri_glb(|d, _| d["meshes"][0]["primitives"][0]["mode"] = json!(1))),
            Failed {
                stages: READ,
                why: "only triangles",
            },
        ),
        (
            "sparse.glb",
            |c, n| {
                c.put(
                    n,
                    &tri_glb(|d, _| {
                        d["accessors"][0]["sparse"] =
                            json!({"count": 1, "indices": {"bufferView": 1, "componentType": 5123}, "values": {"bufferView": 0}})
                    }),
                )
            },
            Failed {
                stages: READ,
                why: "sparse",
            },
        ),
        (
            "float-indices.glb",
            |c, n| c.put(n, &tri_glb(|d, _| d["accessors"][1]["componentType"] = json!(5126))),
            Failed {
                stages: READ,
                why: "not allowed",
            },
        ),
        (
            "nan-position.glb",
            |c, n| c.put(n, &tri_glb(|_, b| b[0..4].copy_from_slice(&f32::NAN.to_le_bytes()))),
            Failed { stages: READ, why: "NaN" },
        ),
        (
            "index-out-of-range.glb",
            |c, n| c.put(n, &tri_glb(|_, b| b[40..42].copy_from_slice(&9u16.to_le_bytes()))),
            Failed {
                stages: READ,
                why: "refers to vertex 9",
            },
        ),
        (
            "glb-version-1.glb",
            |c, n| {
                let mut g = tri_glb(|_, _| {});
                g[4..8].copy_from_slice(&1u32.to_le_bytes());
                c.put(n, &g)
            },
            Failed {
                stages: READ,
                why: "version 1",
            },
        ),
        (
            "glb-truncated.glb",
            |c, n| c.put(n, &tri_glb(|_, _| {})[..30]),
            Failed {
                stages: READ,
                why: "not a valid glTF",
            },
        ),
        (
            "glb-short-length.glb",
            |c, n| {
                let mut g = tri_glb(|_, _| {});
                g[8..12].copy_from_slice(&3u32.to_le_bytes());
                c.put(n, &g)
            },
            Failed {
                stages: READ,
                why: "not a valid glTF",
            },
        ),
        (
            "glb-chunk-overflow.glb",
            |c, n| {
                let mut g = tri_glb(|_, _| {});
                g[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
                c.put(n, &g)
            },
            Failed {
                stages: READ,
                why: "not a valid glTF",
            },
        ),
        (
            "glb-no-bin.glb",
            |c, n| {
                let (doc, _) = tri_doc(json!({"byteLength": 42}));
                let mut j = serde_json::to_vec(&doc).unwrap();
                while j.len() % 4 != 0 {
                    j.push(b' ');
                }
                let mut g = b"glTF".to_vec();
                g.extend_from_slice(&2u32.to_le_bytes());
                g.extend_from_slice(&((20 + j.len()) as u32).to_le_bytes());
                g.extend_from_slice(&(j.len() as u32).to_le_bytes());
                g.extend_from_slice(b"JSON");
                g.extend_from_slice(&j);
                c.put(n, &g)
            },
            Failed {
                stages: READ,
                why: "BIN chunk",
            },
        ),
        (
            "glb-junk.glb",
            |c, n| {
                c.put(
                    n,
                    &(0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 9) as u8).collect::<Vec<u8>>(),
                )
            },
            Failed {
                stages: READ,
                why: "not a valid glTF",
            },
        ),
        (
            "empty.glb",
            |c, n| c.put(n, b""),
            Failed {
                stages: READ,
                why: "not a valid glTF",
            },
        ),
        // --- sidecars
        (
            "job-not-json.obj",
            |c, n| {
                c.side(n, "job", b"{ nope");
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "not a valid job sidecar",
            },
        ),
        (
            "job-unknown-key.obj",
            |c, n| {
                c.side(n, "job", br#"{"format": "rigsynth.job/1", "colour": "red"}"#);
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "colour",
            },
        ),
        (
            "job-wrong-format.obj",
            |c, n| {
                c.side(n, "job", br#"{"format": "rigsynth.job/9"}"#);
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "rigsynth.job/9",
            },
        ),
        (
            "job-unknown-expression.obj",
            |c, n| {
                c.side(n, "job", br#"{"format": "rigsynth.job/1", "expressions": ["noSuchShape"]}"#);
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "noSuchShape",
            },
        ),
        (
            "job-unknown-format.obj",
            |c, n| {
                c.side(n, "job", br#"{"format": "rigsynth.job/1", "formats": ["fbx"]}"#);
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "fbx",
            },
        ),
        (
            "job-unknown-method.obj",
            |c, n| {
                c.side(n, "job", br#"{"format": "rigsynth.job/1", "method": "magic"}"#);
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "magic",
            },
        ),
        (
            "job-deep.obj",
            |c, n| {
                c.side(n, "job", format!("{}{}", "[".repeat(50_000), "]".repeat(50_000)).as_bytes());
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "not a valid job sidecar",
            },
        ),
        (
            "job-symlink-out.obj",
            |c, n| {
                std::os::unix::fs::symlink(c.outside.join("secret.json"), c.ingest.join(format!("{n}.job.json"))).unwrap();
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "outside the root",
            },
        ),
        (
            "job-fifo.obj",
            |c, n| {
                assert!(std::process::Command::new("mkfifo")
                    .arg(c.ingest.join(format!("{n}.job.json")))
                    .status()
                    .unwrap()
                    .success());
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "FIFO",
            },
        ),
        (
            "job-folder.obj",
            |c, n| {
                std::fs::create_dir_all(c.ingest.join(format!("{n}.job.json"))).unwrap();
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "a folder",
            },
        ),
        (
            "job-huge.obj",
            |c, n| {
                std::fs::File::create(c.ingest.join(format!("{n}.job.json")))
                    .unwrap()
                    .set_len(1 << 30)
                    .unwrap();
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "more than the",
            },
        ),
        (
            "landmarks-broken.obj",
            |c, n| {
                c.side(n, "landmarks", b"{ broken");
                c.put(n, b"v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
            },
            Failed {
                stages: REGISTER,
                why: "landmarks",
            },
        ),
        (
            "landmarks-fifo.obj",
            |c, n| {
                assert!(std::process::Command::new("mkfifo")
                    .arg(c.ingest.join(format!("{n}.landmarks.json")))
                    .status()
                    .unwrap()
                    .success());
                c.put(n, b"v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
            },
            Failed {
                stages: REGISTER,
                why: "landmarks",
            },
        ),
        (
            "landmarks-symlink-out.obj",
            |c, n| {
                std::os::unix::fs::symlink(c.outside.join("secret.json"), c.ingest.join(format!("{n}.landmarks.json"))).unwrap();
                c.put(n, c.good)
            },
            Failed {
                stages: INGEST,
                why: "outside the root",
            },
        ),
        // --- what lies in ingest/
        (
            "symlink-in.obj",
            |c, n| {
                std::fs::write(c.outside.join("linked.obj"), c.good).unwrap();
                std::os::unix::fs::symlink(c.outside.join("linked.obj"), c.ingest.join(n)).unwrap();
            },
            Failed {
                stages: INGEST,
                why: "symbolic link",
            },
        ),
        (
            "symlink-passwd.obj",
            |c, n| std::os::unix::fs::symlink("/etc/passwd", c.ingest.join(n)).unwrap(),
            Failed {
                stages: INGEST,
                why: "symbolic link",
            },
        ),
        (
            "symlink-dangling.obj",
            |c, n| std::os::unix::fs::symlink("/nonexistent/nothing.obj", c.ingest.join(n)).unwrap(),
            Failed {
                stages: INGEST,
                why: "symbolic link",
            },
        ),
        (
            "folder.obj",
            |c, n| {
                std::fs::create_dir_all(c.ingest.join(n).join("inner")).unwrap();
                std::fs::write(c.ingest.join(n).join("inner").join("x.obj"), c.good).unwrap();
            },
            Failed {
                stages: INGEST,
                why: "a folder",
            },
        ),
        (
            "fifo.obj",
            |c, n| {
                assert!(std::process::Command::new("mkfifo")
                    .arg(c.ingest.join(n))
                    .status()
                    .unwrap()
                    .success())
            },
            Failed {
                stages: INGEST,
                why: "FIFO",
            },
        ),
        (
            "socket.obj",
            |c, n| {
                let l = std::os::unix::net::UnixListener::bind(c.ingest.join(n)).unwrap();
                std::mem::forget(l);
            },
            Failed {
                stages: INGEST,
                why: "a socket",
            },
        ),
        (
            "device.ply",
            |c, n| {
                // A character device (root); elsewhere a FIFO stands in.
                if !std::process::Command::new("mknod")
                    .arg(c.ingest.join(n))
                    .args(["c", "1", "3"])
                    .status()
                    .unwrap()
                    .success()
                {
                    assert!(std::process::Command::new("mkfifo")
                        .arg(c.ingest.join(n))
                        .status()
                        .unwrap()
                        .success());
                }
            },
            Failed {
                stages: INGEST,
                why: "not a scan file",
            },
        ),
        (
            "newline\nname.obj",
            |c, n| c.put(n, c.good),
            Failed {
                stages: INGEST,
                why: "control character",
            },
        ),
        // --- names
        (
            "same-stem.ply",
            |c, n| c.put(n, c.good),
            Failed {
                stages: INGEST,
                why: "belongs to the scan",
            },
        ),
        // --- odd but valid
        ("crlf.obj", |c, n| c.put(n, c.good_text().replace('\n', "\r\n").as_bytes()), Done),
        ("bom.obj", |c, n| c.put(n, &[&b"\xEF\xBB\xBF"[..], c.good].concat()), Done),
        ("UPPER.OBJ", |c, n| c.put(n, c.good), Done),
        (
            "extra-statements.obj",
            |c, n| {
                c.put(
                    n,
                    &[
                        &b"mtllib x.mtl\no face\ng skin\ns 1\nusemtl skin\nvn 0 0 1\n# comment\nweird_statement 1 2\n"[..],
                        c.good,
                    ]
                    .concat(),
                )
            },
            Done,
        ),
        ("as-binary.glb", |c, n| c.put(n, &good_glb(c)), Done),
        (
            "good-with-job.obj",
            |c, n| {
                c.side(n, "job", br#"{"format": "rigsynth.job/1", "method": "transfer"}"#);
                c.put(n, c.good)
            },
            Done,
        ),
    ];
    let mut out: Vec<(String, Make, End)> = rows
        .into_iter()
        .filter(|(n, _, _)| !n.starts_with('.'))
        .map(|(n, m, e)| (n.to_string(), m, e))
        .collect();
    // Names of 251 and 210 bytes: the cache name check fails; the report needs a short name.
    out.push((
        format!("{long_stem}.obj"),
        |c, n| c.put(n, c.good),
        Failed {
            stages: INGEST,
            why: "longer than 200 bytes",
        },
    ));
    out.push((
        format!("{mid_stem}.obj"),
        |c, n| c.put(n, c.good),
        Failed {
            stages: INGEST,
            why: "longer than 200 bytes",
        },
    ));
    out
}

#[test]
fn eighty_and_more_kinds_of_bad_input_through_one_running_daemon() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 3);
    let root = d.path().join("root");
    let ingest = root.join("ingest");
    let processing = root.join("processing");
    let outside = d.path().join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(outside.join("secret.bin"), SECRET.repeat(8)).unwrap();
    std::fs::write(
        outside.join("secret.json"),
        format!(r#"{{"format": "rigsynth.job/1", "note": "{SECRET}"}}"#),
    )
    .unwrap();
    let good_bytes = std::fs::read(&good[0]).unwrap();
    let mut daemon = Daemon::start(&[
        "--root",
        s(&root),
        "--model",
        s(&model),
        "--formats",
        "glb",
        "--poll-ms",
        "20",
        "--stable-ms",
        "60",
        "--listen",
        "off",
        "--node",
        "bad",
        "--workers",
        "1",
    ]);
    // The owner of the stem `same-stem`.
    let cx = Ctx {
        ingest: &ingest,
        processing: &processing,
        outside: &outside,
        good: &good_bytes,
    };
    cx.put("same-stem.obj", &good_bytes);
    daemon.wait_state("done", "same-stem.obj", Duration::from_secs(120));

    let kinds = kinds();
    let t0 = Instant::now();
    let (mut refused, mut accepted) = (0, 0);
    let mut problems: Vec<String> = Vec::new();
    for (k, (name, make, end)) in kinds.iter().enumerate() {
        make(&cx, name);
        let next = format!("next-{k:03}.obj");
        cx.put(&next, &good_bytes);
        let in_failed = failed_name(std::ffi::OsStr::new(name));
        let (a, b) = (in_failed.clone(), name.clone());
        let line = daemon.wait_for(Duration::from_secs(120), |l| {
            ["failed", "done", "skipped"].contains(&l["state"].as_str().unwrap_or(""))
                && l["scan"]
                    .as_str()
                    .and_then(|p| Path::new(p).file_name().map(|n| n.to_string_lossy().into_owned()))
                    .is_some_and(|n| n == a || n == b)
        });
        let Some(line) = line else {
            problems.push(format!("{name:?}: no end within 120 s"));
            continue;
        };
        match end {
            Failed { stages, why } => {
                if line["state"] != "failed" {
                    problems.push(format!("{name:?}: expected failed, got {line}"));
                } else {
                    let r = report(&root.join("failed"), &in_failed);
                    let error = r["error"].as_str().unwrap();
                    if !stages.contains(&r["stage"].as_str().unwrap()) || !error.contains(why) {
                        problems.push(format!("{name:?}: expected {stages:?} with {why:?}, got {} {error:?}", r["stage"]));
                    }
                    assert_eq!(r["scan"], in_failed.as_str(), "{name:?}");
                    assert_eq!(line["error"], r["error"], "{name:?}: the log line has the reason");
                    assert!(!error.contains(SECRET), "{name:?} leaked the secret: {error}");
                    assert!(
                        root.join("failed").join(&in_failed).symlink_metadata().is_ok(),
                        "{name:?}: not in failed/"
                    );
                    refused += 1;
                }
            }
            Done => {
                if line["state"] != "done" {
                    problems.push(format!("{name:?}: expected done, got {line}"));
                } else {
                    accepted += 1;
                }
            }
        }
        daemon.wait_state("done", &next, Duration::from_secs(120));
        assert!(daemon.alive(), "the daemon died after {name:?}");
    }
    assert!(
        problems.is_empty(),
        "{} kinds did not end as expected:\n{}",
        problems.len(),
        problems.join("\n")
    );
    eprintln!(
        "{} kinds: {refused} refused with a report, {accepted} processed; {:.1} s",
        kinds.len(),
        t0.elapsed().as_secs_f64()
    );
    assert!(kinds.len() >= 80, "{} kinds", kinds.len());
    // Nothing left behind: ingest/ and processing/ hold only what the rows put there themselves.
    let left: Vec<String> = names(&ingest);
    assert!(left.is_empty(), "left in ingest/: {left:?}");
    let left: Vec<String> = names(&processing)
        .into_iter()
        .filter(|n| !["pipe.bin", "link.bin", "dir.bin"].contains(&n.as_str()))
        .collect();
    assert!(left.is_empty(), "left in processing/: {left:?}");
    assert!(!names(&root.join("out")).iter().any(|n| n.starts_with('.')), "a temporary in out/");
    // Every report is valid JSON naming an existing scan in failed/, and no report anywhere
    // holds the secret.
    for n in names(&root.join("failed")).iter().filter(|n| n.ends_with(".error.json")) {
        let text = std::fs::read_to_string(root.join("failed").join(n)).unwrap();
        assert!(!text.contains(SECRET), "{n}");
        assert!(n.len() <= 255);
    }
    let (code, stderr, log) = daemon.stop();
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        !stderr.contains(SECRET) && !log.iter().any(|l| l.to_string().contains(SECRET)),
        "the secret reached the logs"
    );
}

/// A name that is not UTF-8 and the invalid-UTF-8 path of refusals (its own daemon run: the
/// JSON log cannot name it exactly).
#[test]
fn a_scan_name_that_is_not_utf8_goes_to_failed_under_a_valid_name() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 2);
    let root = d.path().join("root");
    let ingest = root.join("ingest");
    std::fs::create_dir_all(&ingest).unwrap();
    let raw: PathBuf = ingest.join(std::ffi::OsStr::from_bytes(b"caf\xe9.obj"));
    std::fs::copy(&good[0], &raw).unwrap();
    std::fs::copy(&good[1], ingest.join("fine.obj")).unwrap();
    let run = common::cli::rigsynth(&[
        "watch",
        "--root",
        s(&root),
        "--model",
        s(&model),
        "--formats",
        "glb",
        "--exit-when-idle",
        "--poll-ms",
        "20",
        "--stable-ms",
        "50",
        "--listen",
        "off",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let failed = names(&root.join("failed"));
    let short = failed_name(std::ffi::OsStr::from_bytes(b"caf\xe9.obj"));
    assert_eq!(failed, [short.clone(), format!("{short}.error.json")]);
    assert!(report(&root.join("failed"), &short)["error"]
        .as_str()
        .unwrap()
        .contains("not valid UTF-8"));
    assert_eq!(names(&root.join("done")), ["fine.obj"]);
    assert!(names(&ingest).is_empty());
}

/// The command line is as careful as the daemon: a FIFO, a device or a glTF whose buffer leads
/// out of its folder is refused at once with the reason (never waited on, never read), by
/// `synth`, `batch` and `watch --config`.
#[test]
fn the_cli_refuses_fifos_devices_and_escaping_buffers_without_hanging() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 2);
    let scans = d.path().join("bad");
    std::fs::create_dir_all(&scans).unwrap();
    let fifo = scans.join("pipe.obj");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    std::fs::write(d.path().join("secret.bin"), SECRET).unwrap();
    std::fs::write(scans.join("escape.gltf"), gltf_uri("../secret.bin", None)).unwrap();
    let out = d.path().join("out");
    for (input, why) in [
        (fifo.clone(), "FIFO"),
        (PathBuf::from("/dev/zero"), "a device"),
        (scans.join("escape.gltf"), "'..'"),
    ] {
        let run = common::cli::rigsynth(&["synth", "--model", s(&model), "--neutral", s(&input), "--out", s(&out)]);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{input:?}: {stderr}");
        assert!(
            stderr.contains(why) && stderr.contains(input.file_name().unwrap().to_str().unwrap()) && !stderr.contains(SECRET),
            "{input:?}: {stderr}"
        );
    }
    let run = common::cli::rigsynth(&[
        "batch",
        "--model",
        s(&model),
        "--out",
        s(&out),
        s(&fifo),
        s(&scans.join("escape.gltf")),
        s(&good[0]),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("FIFO") && stderr.contains("'..'") && !stderr.contains(SECRET),
        "{stderr}"
    );
    assert!(
        String::from_utf8_lossy(&run.stdout).contains("1 done, 0 skipped, 2 failed"),
        "{}",
        String::from_utf8_lossy(&run.stdout)
    );
    // A config file that is a FIFO.
    let config = d.path().join("watch.toml");
    assert!(std::process::Command::new("mkfifo").arg(&config).status().unwrap().success());
    let run = common::cli::rigsynth(&[
        "watch",
        "--config",
        s(&config),
        "--model",
        s(&model),
        "--listen",
        "off",
        "--exit-when-idle",
    ]);
    assert_eq!(run.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&run.stderr).contains("FIFO"),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}
