//! The stable, seeded counterpart of the cargo-fuzz targets (`tests/fuzz/`): every parser a
//! user can feed (`rigsynth::parsers`) gets a few thousand byte-level mutations of the seed
//! corpus in `tests/fuzz/seeds/<target>/`, and must neither panic nor hang (a watchdog aborts
//! with the input after 60 s). Deterministic: the same mutations on every run.
//!
//! `RIGSYNTH_WRITE_SEEDS=1 cargo test --release --test fuzz_corpus seeds` rewrites the seeds
//! this file generates (files added by hand in those folders are kept and used too).

mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rigsynth::mesh::Mesh;
use rigsynth::parsers::Parser;
use serde_json::json;

/// Mutations per parser.
const ROUNDS: usize = 20_000;

fn seeds_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("fuzz").join("seeds")
}

/// A GLB container of `doc` and `bin`.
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

fn base64(data: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for chunk in data.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            s.push(if k <= chunk.len() {
                A[(n >> (18 - 6 * k) & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    s
}

/// A square of two triangles: positions (f32), UVs (f32), u16 indices, and its glTF document.
fn square(uri: Option<String>) -> (serde_json::Value, Vec<u8>) {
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
    let mut buffer = json!({"byteLength": b.len()});
    if let Some(u) = uri {
        buffer["uri"] = u.into();
    }
    let doc = json!({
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
    });
    (doc, b)
}

/// The generated seeds: (target, file name, bytes). Each is a valid input of its parser.
#[allow(clippy::vec_init_then_push)] // one seed per statement, each with its comment
fn generated() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    let mut out: Vec<(&'static str, &'static str, Vec<u8>)> = Vec::new();
    out.push((
        "obj",
        "quad.obj",
        b"# a quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1 4/4/1\n".to_vec(),
    ));
    out.push(("obj", "tetra.obj", b"o tetra\nv 0 0 0 1\nv 1 0 0\nv 0 1 0 0.5 0.5 0.5\nv 0 0 \\\n 1\ng side\nf -4 -2 -3\nf 1 2 4\nf 2//1 3//1 4//1\nf 1 4 3\nusemtl skin\ns off\n".to_vec()));
    out.push(("ply_ascii", "quad.ply", b"ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty float s\nproperty float t\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 0 0\n1 0 0 1 0\n1 1 0 1 1\n0 1 0 0 1\n4 0 1 2 3\n".to_vec()));
    out.push(("ply_ascii", "wedge_uvs.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nproperty uchar red\nelement face 1\nproperty list uchar uint vertex_index\nproperty list uchar float texcoord\nelement edge 0\nproperty int vertex1\nend_header\n0 0 0 255\n1 0 0 0\n0 1 0 7\n3 0 1 2 6 0 0 1 0 0 1\n".to_vec()));
    let quad = Mesh::from_polygons(
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        &[[0u32, 1, 2, 3]],
    );
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("q.ply");
    rigsynth::mesh::io::ply::write_ply(&ply, &quad).unwrap();
    out.push(("ply_binary", "quad_le.ply", std::fs::read(&ply).unwrap()));
    let mut be = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for p in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        p.iter().for_each(|c| be.extend_from_slice(&c.to_be_bytes()));
    }
    be.push(3);
    for i in [0i32, 1, 2] {
        be.extend_from_slice(&i.to_be_bytes());
    }
    out.push(("ply_binary", "tri_be.ply", be));
    let (_, bin) = square(None);
    let (doc, _) = square(Some(format!("data:application/octet-stream;base64,{}", base64(&bin))));
    out.push(("gltf", "square.gltf", serde_json::to_vec_pretty(&doc).unwrap()));
    let (doc, bin) = square(None);
    out.push(("glb", "square.glb", glb(&doc, &bin)));
    let mut no_index = doc.clone();
    no_index["meshes"][0]["primitives"][0] = json!({"attributes": {"POSITION": 0}, "mode": 4});
    no_index["accessors"][0]["count"] = json!(3);
    out.push(("glb", "triangle_no_indices.glb", glb(&no_index, &bin)));
    let points: serde_json::Map<String, serde_json::Value> = ["eye_l", "eye_r", "nose", "mouth_l", "mouth_r", "chin"]
        .iter()
        .enumerate()
        .map(|(i, n)| (n.to_string(), json!([i as f64 * 10.0 - 25.0, (i % 2) as f64 * 5.0, 80.5])))
        .collect();
    out.push((
        "landmarks",
        "six.json",
        serde_json::to_vec_pretty(&json!({"format": "rigsynth.landmarks/1", "units": "mm", "points": points})).unwrap(),
    ));
    out.push((
        "job_sidecar",
        "transfer.json",
        br#"{"format": "rigsynth.job/1", "method": "transfer", "formats": ["glb", "usda"], "units": "cm"}"#.to_vec(),
    ));
    out.push((
        "job_sidecar",
        "expressions.json",
        br#"{"format": "rigsynth.job/1", "expressions": ["jawOpen", "smile"], "method": "global-local"}"#.to_vec(),
    ));
    out.push(("config_toml", "full.toml", b"root = \"/shared/rigsynth\"\nmodel = \"faces.rsm\"\nlisten = \"127.0.0.1:9478\"\nnode = \"render-07\"\npoll_ms = 1000\nstable_ms = 2000\nnotify = true\nretries = 2\nretry_delay_ms = 500\nlease_s = 30\n\n[workers]\nlocal_expression = 2\n\n[job]\nformats = [\"glb\", \"usda\"]\n\n[[ingest]]\npath = \"ingest\"\n\n[[ingest]]\npath = \"ingest-preview\"\nmethod = \"transfer\"\nformats = [\"glb\", \"preview\"]\n".to_vec()));
    out.push(("config_toml", "empty.toml", Vec::new()));
    out.push((
        "take",
        "live_link.csv",
        b"Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,HeadYaw\n10:20:30:00.000,2,0.25,0.5,0.1\n10:20:30:01.500,2,0.5,1,0.1\n".to_vec(),
    ));
    out.push((
        "take",
        "keyed.json",
        br#"{"format": "rigsynth.take/1", "fps": 24, "shapes": ["jawOpen"], "frames": [{"weights": [0]}, {"time": 0.5, "weights": [1]}]}"#
            .to_vec(),
    ));
    // A tiny model: 3 identities × 2 expressions of an 8 × 8 grid, 2 patches.
    let ds = tiny_dataset();
    let settings = rigsynth::model::TrainSettings {
        patches: 2,
        markers: 12,
        global_prior_folds: 0,
        ..Default::default()
    };
    let mut model = rigsynth::model::train(&ds, &settings).unwrap();
    let path = dir.path().join("tiny.rsm");
    rigsynth::model::save_model(&mut model, &path).unwrap();
    out.push(("model_header", "tiny.rsm", std::fs::read(&path).unwrap()));
    out
}

/// 3 identities × 2 expressions of a curved 8 × 8 grid.
fn tiny_dataset() -> rigsynth::dataset::Dataset {
    let n = 8;
    let base: Vec<[f64; 3]> = (0..n * n)
        .map(|k| {
            let (x, y) = ((k % n) as f64 * 10.0 - 35.0, (k / n) as f64 * 10.0 - 35.0);
            [x, y, 60.0 - (x * x + y * y) / 100.0]
        })
        .collect();
    let mut quads = Vec::new();
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let v = (y * n + x) as u32;
            quads.push([v, v + 1, v + 1 + n as u32, v + n as u32]);
        }
    }
    let template = Mesh::from_polygons(base.clone(), &quads);
    let mut shapes = Vec::new();
    for i in 0..3 {
        for e in 0..2 {
            for p in &base {
                let bump = (i as f64 + 1.0) * (-(p[0] * p[0] + p[1] * p[1]) / 400.0).exp();
                let ex = e as f64 * 4.0 * (p[0] / 15.0).sin();
                shapes.extend_from_slice(&[(p[0] * (1.0 + 0.03 * i as f64)) as f32, p[1] as f32, (p[2] + bump + ex) as f32]);
            }
        }
    }
    rigsynth::dataset::Dataset {
        root: None,
        units: rigsynth::dataset::Units::Mm,
        template,
        identities: (0..3).map(|i| format!("id{i}")).collect(),
        expressions: vec!["neutral".into(), "open".into()],
        neutral: 0,
        shapes,
        landmarks: [("center".to_string(), 27u32)].into_iter().collect(),
        patches: None,
        markers: None,
        eval_vertices: None,
    }
}

#[test]
fn seeds_are_current_and_every_one_is_accepted() {
    let write = std::env::var_os("RIGSYNTH_WRITE_SEEDS").is_some();
    for (target, name, bytes) in generated() {
        let parser = Parser::named(target).unwrap();
        parser
            .parse(&bytes)
            .unwrap_or_else(|e| panic!("{target}/{name} is not accepted: {e}"));
        let path = seeds_dir().join(target).join(name);
        if write {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        // The model seed embeds the training time and version: only its presence is checked.
        if target != "model_header" {
            assert_eq!(
                std::fs::read(&path).ok().as_deref(),
                Some(&bytes[..]),
                "{} is stale: RIGSYNTH_WRITE_SEEDS=1 cargo test --release --test fuzz_corpus seeds",
                path.display()
            );
        } else {
            assert!(path.is_file(), "{} is missing", path.display());
        }
    }
}

/// The seed files of a target.
fn seeds(target: &str) -> Vec<Vec<u8>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(seeds_dir().join(target))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    files.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// Where a safetensors file's header ends (8-byte length + JSON).
fn header_end(file: &[u8]) -> usize {
    let n = file
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap()) as usize)
        .unwrap_or(0);
    (8 + n).min(file.len())
}

/// Tokens worth splicing into text formats: numbers at the edges, structure characters.
const TOKENS: &[&str] = &[
    "-1",
    "0",
    "4294967295",
    "4294967296",
    "18446744073709551616",
    "-2147483649",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "1e-400",
    "NaN",
    "9999999999999999999999",
    "\\",
    "#",
    "/",
    "//",
    "%",
    "%00",
    "%2e%2e/",
    "../",
    "/etc/passwd",
    "\"",
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "\n",
    "\r\n",
    "\0",
    " ",
    "\t",
    "\u{feff}",
    "é",
    "f",
    "v",
    "vt",
    "element vertex 4294967295\n",
    "property list uint uint vertex_indices\n",
    "binary_big_endian",
    "end_header\n",
    "data:;base64,",
    "\"uri\": \"x.bin\"",
    "\"byteLength\": 1e18",
    "\"count\": 4294967295",
    "\"byteStride\": 1",
    "[[ingest]]\npath = \"..\"\n",
    "[workers]\nexport = 0\n",
    "\"expressions\": []",
    "=",
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
];

/// One random mutation of `data` (sometimes spliced with `other`).
fn mutate(rng: &mut ChaCha8Rng, data: &mut Vec<u8>, other: &[u8]) {
    let len = data.len();
    let at = |rng: &mut ChaCha8Rng, n: usize| if n == 0 { 0 } else { rng.random_range(0..n) };
    match rng.random_range(0..10) {
        0 if len > 0 => {
            let i = at(rng, len);
            data[i] ^= 1 << rng.random_range(0..8);
        }
        1 if len > 0 => {
            let i = at(rng, len);
            data[i] = [0u8, 0xff, 0x7f, 0x80, b'0', b'9', b'-', b'.', b'e'][rng.random_range(0..9)];
        }
        2 if len > 0 => {
            let i = at(rng, len);
            let n = rng.random_range(1..=(len - i).min(64));
            data.drain(i..i + n);
        }
        3 => {
            let i = at(rng, len + 1);
            let t = TOKENS[rng.random_range(0..TOKENS.len())];
            data.splice(i..i, t.bytes());
        }
        4 if len >= 4 => {
            // A 32-bit field set to an edge value (binary formats: counts, offsets, lengths).
            let i = at(rng, len - 3);
            let v: u32 = [0, 1, 0x7fff_ffff, 0x8000_0000, 0xffff_ffff, 0xffff, 0x1_0000, len as u32][rng.random_range(0..8)];
            data[i..i + 4].copy_from_slice(&v.to_le_bytes());
        }
        5 if len > 0 => {
            // Duplicate a run (repeated records, nested structures).
            let i = at(rng, len);
            let n = rng.random_range(1..=(len - i).min(256));
            let run: Vec<u8> = data[i..i + n].to_vec();
            let j = at(rng, len + 1);
            data.splice(j..j, run);
        }
        6 if len > 0 => data.truncate(at(rng, len)),
        7 if !other.is_empty() => {
            // Splice: the head of one input with the tail of another.
            let i = at(rng, len + 1);
            let j = at(rng, other.len());
            data.truncate(i);
            data.extend_from_slice(&other[j..]);
        }
        8 if len > 0 => {
            let i = at(rng, len);
            let n = rng.random_range(1..=(len - i).min(16));
            for b in &mut data[i..i + n] {
                *b = rng.random();
            }
        }
        _ => {
            let i = at(rng, len + 1);
            let n = rng.random_range(1..16);
            let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            data.splice(i..i, bytes);
        }
    }
}

#[test]
fn seeded_mutations_of_the_corpus_never_panic_or_hang() {
    if std::env::var_os("RIGSYNTH_WRITE_SEEDS").is_some() {
        eprintln!("skipped while the seeds are rewritten");
        return;
    }
    // A parser that hangs is a failure too: a watchdog aborts with the input.
    let current: Arc<Mutex<(String, Vec<u8>)>> = Arc::new(Mutex::new((String::new(), Vec::new())));
    let beat = Arc::new(AtomicU64::new(0));
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let (current, beat, done) = (Arc::clone(&current), Arc::clone(&beat), Arc::clone(&done));
        std::thread::spawn(move || {
            let mut last = (0, Instant::now());
            while !done.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(500));
                let b = beat.load(Ordering::SeqCst);
                if b != last.0 {
                    last = (b, Instant::now());
                } else if last.1.elapsed() > Duration::from_secs(60) {
                    let c = current.lock().unwrap();
                    let p = std::env::temp_dir().join("rigsynth-fuzz-hang.bin");
                    let _ = std::fs::write(&p, &c.1);
                    eprintln!("{}: one input has run for over 60 s (saved to {})", c.0, p.display());
                    std::process::abort();
                }
            }
        });
    }
    let mut panics = Vec::new();
    let mut accepted = 0usize;
    let mut total = 0usize;
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for (k, (parser, target)) in Parser::ALL.iter().enumerate() {
        let corpus = seeds(target);
        assert!(!corpus.is_empty(), "no seeds for {target}");
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_0000 + k as u64);
        let rounds = if *parser == Parser::ModelHeader { ROUNDS / 4 } else { ROUNDS };
        for round in 0..rounds {
            let seed = &corpus[round % corpus.len()];
            let other = &corpus[rng.random_range(0..corpus.len())];
            // A model file: mostly its header (length prefix and JSON) is mutated, the arrays kept.
            let keep = if *parser == Parser::ModelHeader && round % 4 != 0 {
                header_end(seed)
            } else {
                seed.len()
            };
            let mut data = seed[..keep].to_vec();
            for _ in 0..rng.random_range(1..=6) {
                mutate(&mut rng, &mut data, other);
            }
            data.extend_from_slice(&seed[keep..]);
            *current.lock().unwrap() = (target.to_string(), data.clone());
            beat.fetch_add(1, Ordering::SeqCst);
            total += 1;
            match std::panic::catch_unwind(|| parser.parse(&data)) {
                Ok(Ok(())) => accepted += 1,
                Ok(Err(e)) => assert!(e.contains("input"), "{target}: an error that does not name the file: {e}"),
                Err(_) => panics.push((target.to_string(), data)),
            }
        }
    }
    std::panic::set_hook(hook);
    done.store(true, Ordering::SeqCst);
    eprintln!("{total} mutated inputs, {accepted} accepted, {} panics", panics.len());
    for (i, (target, data)) in panics.iter().enumerate().take(5) {
        let p = std::env::temp_dir().join(format!("rigsynth-fuzz-panic-{target}-{i}.bin"));
        std::fs::write(&p, data).unwrap();
        eprintln!("{target}: panicked on {}", p.display());
    }
    assert!(
        panics.is_empty(),
        "{} inputs made a parser panic (saved in {})",
        panics.len(),
        std::env::temp_dir().display()
    );
}
