//! `rigsynth animate`: takes (Live Link Face CSV, rigsynth.take/1 JSON) drive caches.
//!
//! The caches and takes are written under `$RIGSYNTH_CACHE_TEST_OUT` when it is set
//! (`takes-src/<cache>/` and `takes/<take>/`), where `tests/python/test_takes.py` evaluates
//! them with usd-core and the glTF validator; to a temporary folder otherwise.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::cli::{ok, procedural_model, rigsynth, s};
use serde_json::Value;

struct Fixture {
    _dir: Option<tempfile::TempDir>,
    root: PathBuf,
    /// ICT-named cache (glb, usdc, usda, obj).
    ict: PathBuf,
    /// The same rig ARKit-named (glb, usdc, obj).
    apple: PathBuf,
    /// Its expression names.
    names: Vec<String>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let (root, dir) = match std::env::var_os("RIGSYNTH_CACHE_TEST_OUT") {
            Some(p) if !p.is_empty() => (PathBuf::from(p), None),
            _ => {
                let d = tempfile::tempdir().unwrap();
                (d.path().to_path_buf(), Some(d))
            }
        };
        let src = root.join("takes-src");
        let _ = std::fs::remove_dir_all(&src);
        let _ = std::fs::remove_dir_all(root.join("takes"));
        let (ds, model) = procedural_model(&src, 6, 12, 11);
        let neutral = ds.join("id002/neutral.obj");
        let caches = src.join("caches");
        for (name, names, formats) in [("ict", "ict", "glb,usdc,usda,obj"), ("apple", "arkit", "glb,usdc,obj")] {
            ok(&[
                "-q",
                "synth",
                "--model",
                s(&model),
                "--neutral",
                s(&neutral),
                "--out",
                s(&caches),
                "--name",
                name,
                "--names",
                names,
                "--formats",
                formats,
            ]);
        }
        let manifest: Value = serde_json::from_str(&std::fs::read_to_string(caches.join("ict/manifest.json")).unwrap()).unwrap();
        let names = manifest["expressions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["name"].as_str().unwrap().to_string())
            .collect();
        Fixture {
            _dir: dir,
            root,
            ict: caches.join("ict"),
            apple: caches.join("apple"),
            names,
        }
    })
}

/// A Live Link Face CSV: `frames` rows at 60 fps from 10:20:30:00, columns `cols` (weights a
/// smooth function of frame and column), then the head rotations.
fn live_link(path: &Path, cols: &[&str], frames: usize) {
    let mut text = format!("Timecode,BlendShapeCount,{},HeadYaw,HeadPitch,HeadRoll\n", cols.join(","));
    for k in 0..frames {
        let (sec, f) = (30 + k / 60, k % 60);
        let w: Vec<String> = (0..cols.len()).map(|c| format!("{:.6}", weight(k, c))).collect();
        text.push_str(&format!("10:20:{sec:02}:{f:02}.000,{},{},0.1,-0.2,0.3\n", cols.len(), w.join(",")));
    }
    std::fs::write(path, text).unwrap();
}

fn weight(frame: usize, col: usize) -> f32 {
    let x = (0.5 + 0.5 * ((frame as f64) / 9.0 + col as f64).sin()) as f32;
    format!("{x:.6}").parse().unwrap()
}

/// The glb's JSON and BIN chunks.
fn glb(path: &Path) -> (Value, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let doc: Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
    let bin = bytes[20 + json_len + 8..].to_vec();
    (doc, bin)
}

fn floats(doc: &Value, bin: &[u8], accessor: usize) -> Vec<f32> {
    let a = &doc["accessors"][accessor];
    let v = &doc["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
    let at = v["byteOffset"].as_u64().unwrap_or(0) as usize;
    let n = a["count"].as_u64().unwrap() as usize;
    bin[at..at + 4 * n]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn report(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("take.json")).unwrap()).unwrap()
}

#[test]
fn a_live_link_take_drives_an_ict_named_cache() {
    let f = fixture();
    let take = f.root.join("takes-src/performance.csv");
    let cols = ["EyeBlinkLeft", "JawOpen", "MouthSmileLeft", "TongueOut", "BrowDownRight"];
    live_link(&take, &cols, 75);
    let takes = f.root.join("takes");
    let out = ok(&["animate", "--cache", s(&f.ict), "--take", s(&take), "--out", s(&takes)]);
    assert!(out.contains("75 frames") && out.contains("unknown columns: TongueOut"), "{out}");
    let dir = takes.join("performance");
    let r = report(&dir);
    assert_eq!(r["format"], "rigsynth.take-report/1");
    assert_eq!(r["frames"], 75);
    assert_eq!(r["unknown_columns"], serde_json::json!(["TongueOut"]));
    let ignored: Vec<&str> = r["ignored_columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["column"].as_str().unwrap())
        .collect();
    assert_eq!(ignored, ["Timecode", "BlendShapeCount", "HeadYaw", "HeadPitch", "HeadRoll"]);
    let drives: Vec<Value> = r["mapping"].as_array().unwrap().iter().map(|m| m["shapes"].clone()).collect();
    assert_eq!(drives[0], serde_json::json!(["eyeBlink_L"]));
    assert_eq!(drives[1], serde_json::json!(["jawOpen"]));
    let undriven = r["undriven_shapes"].as_array().unwrap().len();
    let driven = drives.iter().filter(|d| !d.as_array().unwrap().is_empty()).count();
    assert_eq!(undriven + driven, f.names.len());

    // The glTF animation: 75 keys 1/60 s apart; each key's weights are the mapped columns.
    let (doc, bin) = glb(&dir.join("performance.glb"));
    let anim = &doc["animations"][0];
    assert_eq!(anim["channels"][0]["target"]["path"], "weights");
    let sampler = &anim["samplers"][anim["channels"][0]["sampler"].as_u64().unwrap() as usize];
    let times = floats(&doc, &bin, sampler["input"].as_u64().unwrap() as usize);
    let w = floats(&doc, &bin, sampler["output"].as_u64().unwrap() as usize);
    assert_eq!(times.len(), 75);
    assert!((times[60] - 1.0).abs() < 1e-6, "{}", times[60]);
    let nt = f.names.len();
    assert_eq!(w.len(), 75 * nt);
    for k in [0, 37, 74] {
        for (c, shapes) in drives.iter().enumerate() {
            for shape in shapes.as_array().unwrap() {
                let j = f.names.iter().position(|n| n == shape.as_str().unwrap()).unwrap();
                assert_eq!(w[k * nt + j], weight(k, c), "frame {k}, {shape}");
            }
        }
    }
    // The USD layer sublayers the cache's usdc by a relative path and overrides the animation.
    let usda = std::fs::read_to_string(dir.join("performance.usda")).unwrap();
    assert!(usda.contains("@../../takes-src/caches/ict/ict.usdc@"), "{usda}");
    assert!(usda.contains("timeCodesPerSecond = 60.0") && usda.contains("endTimeCode = 74.0"));
    assert!(usda.contains("        74.0: ["));
    // No temporary folder is left.
    let names: Vec<String> = std::fs::read_dir(&takes)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
}

#[test]
fn a_json_take_drives_an_arkit_named_cache_and_a_rerun_replaces_it() {
    let f = fixture();
    let take = f.root.join("takes-src/keyed.json");
    std::fs::write(
        &take,
        r#"{"format": "rigsynth.take/1", "fps": 24, "shapes": ["jawOpen", "eyeBlinkLeft"],
            "frames": [{"weights": [0, 0]}, {"time": 0.5, "weights": [1, 0.5]}, {"time": 1, "weights": [0.25, 1]}]}"#,
    )
    .unwrap();
    let takes = f.root.join("takes");
    // What a killed run left (pid 4194000 runs nowhere): cleared by the next run of that take.
    let stale = takes.join(".keyed-apple.tmp-4194000");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("keyed-apple.glb"), b"half").unwrap();
    for _ in 0..2 {
        ok(&[
            "-q",
            "animate",
            "--cache",
            s(&f.apple),
            "--take",
            s(&take),
            "--out",
            s(&takes),
            "--name",
            "keyed-apple",
        ]);
    }
    assert!(!stale.exists(), "the killed run's temporary folder is cleared");
    let dir = takes.join("keyed-apple");
    let r = report(&dir);
    assert_eq!(r["fps"], 24.0);
    assert_eq!(r["mapping"][0]["shapes"], serde_json::json!(["jawOpen"]));
    assert_eq!(r["mapping"][1]["shapes"], serde_json::json!(["eyeBlinkLeft"]));
    assert!(r["unknown_columns"].as_array().unwrap().is_empty());
    let usda = std::fs::read_to_string(dir.join("keyed-apple.usda")).unwrap();
    assert!(usda.contains("12.0: [") && usda.contains("24.0: ["), "time codes at 24 fps");
    assert!(usda.contains("apple/apple.usdc@"));
}

#[test]
fn bad_takes_are_refused_with_the_line_and_nothing_is_written() {
    let f = fixture();
    let src = f.root.join("takes-src/bad");
    std::fs::create_dir_all(&src).unwrap();
    let out = src.join("out");
    let cases = [
        (
            "ragged.csv",
            "Timecode,JawOpen\n00:00:00:00,0.5\n00:00:00:01,0.5,0.1\n",
            "ragged.csv: line 3: 3 fields, the header has 2",
        ),
        (
            "word.csv",
            "Timecode,JawOpen\n00:00:00:00,0.5\n00:00:00:01,lots\n",
            "word.csv: line 3: column JawOpen: \"lots\" is not a number",
        ),
        ("notime.csv", "Frame,JawOpen\n0,0.5\n", "notime.csv: line 1: no Timecode column"),
        (
            "back.csv",
            "Timecode,JawOpen\n00:00:01:00,0.5\n00:00:00:30,0.5\n",
            "back.csv: line 3: Timecode \"00:00:00:30\" is not after",
        ),
        (
            "none.csv",
            "Timecode,Mystery\n00:00:00:00,0.5\n",
            "none.csv: no column drives a shape of the cache ict",
        ),
        (
            "bad.json",
            "{\"format\": \"rigsynth.take/1\", \"fps\": 30, \"shapes\": [\"jawOpen\"], \"frames\": [{\"weights\": [1, 2]}]}",
            "bad.json: frame 0: 2 weights for 1 shapes",
        ),
    ];
    for (file, text, want) in cases {
        let path = src.join(file);
        std::fs::write(&path, text).unwrap();
        let o = rigsynth(&["animate", "--cache", s(&f.ict), "--take", s(&path), "--out", s(&out)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{file}: {err}");
        assert!(err.contains(want), "{file}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    let left: Vec<_> = std::fs::read_dir(&out).map(|d| d.count()).into_iter().collect();
    assert!(left.iter().all(|&n| n == 0), "nothing is written for a refused take");
    // A folder that is not a cache.
    let good = src.join("good.csv");
    std::fs::write(&good, "Timecode,JawOpen\n0,0.5\n").unwrap();
    let o = rigsynth(&["animate", "--cache", s(&src), "--take", s(&good), "--out", s(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("not a valid cache"), "{err}");
    // Usage errors exit 2.
    let o = rigsynth(&["animate", "--cache", s(&f.ict)]);
    assert_eq!(o.status.code(), Some(2));
}
