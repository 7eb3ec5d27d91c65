//! The command-line pipeline end to end on procedural data:
//! `dataset synth` → `dataset check` → `train` → `model info` → `synth` / `eval`.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::cli::copy_dir;
use rigsynth::dataset::load_dataset;
use rigsynth::eval::metrics::Evaluator;
use rigsynth::model::load_model;

fn rigsynth(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args(args)
        .output()
        .expect("run rigsynth");
    out
}

fn ok(args: &[&str]) -> String {
    let out = rigsynth(args);
    assert!(
        out.status.success(),
        "rigsynth {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `rigsynth dataset synth` into `dir`: `identities` × `expressions` procedural faces of about
/// `vertices` vertices (`seed`: the command's default when `None`).
fn synth_faces(dir: &Path, identities: usize, expressions: usize, vertices: usize, seed: Option<u64>) {
    let (i, e, v) = (identities.to_string(), expressions.to_string(), vertices.to_string());
    let seed = seed.map(|x| x.to_string());
    let mut args = vec![
        "dataset",
        "synth",
        "--out",
        s(dir),
        "--identities",
        &i,
        "--expressions",
        &e,
        "--vertices",
        &v,
    ];
    if let Some(seed) = &seed {
        args.extend(["--seed", seed.as_str()]);
    }
    ok(&args);
}

#[test]
fn synth_check_train_load_reproduces_the_training_meshes() {
    let d = tempfile::tempdir().unwrap();
    let ds_dir = d.path().join("faces");
    let model = d.path().join("faces.rsm");
    synth_faces(&ds_dir, 6, 5, 2000, Some(3));
    let check = ok(&["dataset", "check", s(&ds_dir)]);
    assert!(check.contains("no problems found") && check.contains("jawOpen"), "{check}");
    ok(&["train", "--dataset", s(&ds_dir), "--out", s(&model), "--patches", "12"]);
    let info = ok(&["model", "info", s(&model), "--verify"]);
    assert!(
        info.contains("content hash verified") && info.contains("6 identities × 5 expressions") && info.contains("training folds:"),
        "{info}"
    );
    // Writing the dataset somewhere that already has files is refused.
    let again = rigsynth(&[
        "dataset",
        "synth",
        "--out",
        s(&ds_dir),
        "--identities",
        "2",
        "--expressions",
        "2",
        "--vertices",
        "1000",
    ]);
    assert_eq!(again.status.code(), Some(1));

    let mut ds = load_dataset(&ds_dir).unwrap();
    let m = load_model(&model, true).unwrap();
    // The model holds the training identities in its frame (`model::frame`).
    rigsynth::model::frame::align_identities(&mut ds, &m.vertex_motion);
    let mut worst = 0.0f64;
    for i in 0..ds.n_identities() {
        for e in 0..ds.n_expressions() {
            let shape = m.global.training_shape(i, e);
            for (a, b) in shape.iter().zip(ds.shape(i, e)) {
                worst = worst.max((a - *b as f64).abs());
            }
        }
    }
    // Full rank: the model holds every training mesh (f32 storage → well under a micron).
    assert!(worst < 1e-3, "worst reconstruction error {worst} mm");
}

#[test]
fn held_out_evaluation_orders_the_methods_as_the_paper() {
    let d = tempfile::tempdir().unwrap();
    let ds_dir = d.path().join("faces");
    let model = d.path().join("faces.rsm");
    let report = d.path().join("report.json");
    synth_faces(&ds_dir, 20, 10, 4000, None);
    let held = "id016,id017,id018,id019";
    ok(&["train", "--dataset", s(&ds_dir), "--out", s(&model), "--exclude", held]);
    let plots = d.path().join("plots");
    ok(&[
        "eval",
        "--model",
        s(&model),
        "--dataset",
        s(&ds_dir),
        "--identities",
        held,
        "--report",
        s(&report),
        "--plots",
        s(&plots),
    ]);
    for f in [
        "position_by_expression.png",
        "normal_by_expression.png",
        "position_by_identity.png",
        "normal_by_identity.png",
    ] {
        assert!(plots.join(f).is_file(), "missing plot {f}");
    }
    let heatmaps = std::fs::read_dir(&plots)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("heatmap_"))
        .count();
    assert!(heatmaps >= 1, "no heatmap");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    // The report contract.
    for key in ["methods", "identities", "expressions", "model", "seconds"] {
        assert!(r.get(key).is_some(), "report lacks {key}");
    }
    for m in [
        "global-local",
        "global",
        "transfer",
        "ablation-sparse-expression",
        "ablation-sparse-identity",
    ] {
        let x = &r["methods"][m];
        for key in [
            "position_error_mm",
            "normal_error_deg",
            "flipped_triangles",
            "per_expression",
            "per_identity",
        ] {
            assert!(x.get(key).is_some(), "{m} lacks {key}");
        }
        assert!(x["per_expression"]["jawOpen"]["position_error_mm"].is_number());
        assert!(x["per_identity"]["id017"]["normal_error_deg"].is_number());
    }
    let get = |m: &str, k: &str| r["methods"][m][k].as_f64().unwrap();
    for k in ["position_error_mm", "normal_error_deg"] {
        assert!(
            get("global-local", k) < get("global", k),
            "{k}: global-local {} vs global {}",
            get("global-local", k),
            get("global", k)
        );
        assert!(
            get("global-local", k) < get("transfer", k),
            "{k}: global-local {} vs transfer {}",
            get("global-local", k),
            get("transfer", k)
        );
    }
    assert_eq!(r["methods"]["global-local"]["flipped_triangles"].as_u64(), Some(0));
    assert_eq!(r["identities"].as_array().unwrap().len(), 4);
    // Evaluating a training identity is allowed but warned about.
    let warned = rigsynth(&[
        "eval",
        "--model",
        s(&model),
        "--dataset",
        s(&ds_dir),
        "--identities",
        "id003",
        "--report",
        s(&report),
        "--methods",
        "global",
    ]);
    assert!(warned.status.success());
    assert!(String::from_utf8_lossy(&warned.stderr).contains("was in the model's training set"));
    let unknown = rigsynth(&[
        "eval",
        "--model",
        s(&model),
        "--dataset",
        s(&ds_dir),
        "--identities",
        "nobody",
        "--report",
        s(&report),
    ]);
    assert_eq!(unknown.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("nobody"));
}

#[test]
fn synth_writes_one_obj_per_expression_and_a_summary_and_refuses_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let ds_dir = d.path().join("faces");
    let model = d.path().join("faces.rsm");
    synth_faces(&ds_dir, 8, 6, 2000, None);
    ok(&[
        "train",
        "--dataset",
        s(&ds_dir),
        "--out",
        s(&model),
        "--exclude",
        "id007",
        "--patches",
        "12",
    ]);
    let out = d.path().join("out");
    let neutral = ds_dir.join("id007").join("neutral.obj");
    ok(&[
        "synth",
        "--model",
        s(&model),
        "--neutral",
        s(&neutral),
        "--out",
        s(&out),
        "--formats",
        "glb,usda,exr,obj,preview",
    ]);
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("neutral/manifest.json")).unwrap()).unwrap();
    let names: Vec<String> = manifest["expressions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap().to_string())
        .collect();
    // Every expression but the neutral, which is the base mesh.
    assert_eq!(names.len(), 5);
    assert!(!names.contains(&"neutral".to_string()));
    for n in &names {
        let mesh = rigsynth::mesh::io::read_mesh(&out.join("neutral/shapes").join(format!("{n}.obj"))).unwrap();
        assert_eq!(mesh.n_vertices(), load_model(&model, false).unwrap().n_vertices());
    }
    for f in ["neutral.glb", "neutral.usda", "neutral.vat.exr", "preview.png"] {
        assert!(out.join("neutral").join(f).is_file(), "{f} missing");
    }
    assert!(rigsynth::cache::manifest::verify_cache(&out.join("neutral")).is_ok());
    // Hand the synthesized cache to the Python suite (usd-core validators, glTF-Validator).
    if let Ok(dest) = std::env::var("RIGSYNTH_CACHE_TEST_OUT") {
        copy_dir(&out.join("neutral"), &Path::new(&dest).join("pipeline-synth"));
    }
    // A subset, another method.
    ok(&[
        "synth",
        "--model",
        s(&model),
        "--neutral",
        s(&neutral),
        "--out",
        s(&out),
        "--method",
        "transfer",
        "--expressions",
        "jawOpen",
        "--formats",
        "obj",
    ]);
    assert!(out.join("neutral/shapes/jawOpen.obj").exists() && !out.join("neutral/shapes/mouthSmile_L.obj").exists());
    // Bad input: unknown expression, a file of another topology, NaNs, a missing file.
    let e = rigsynth(&[
        "synth",
        "--model",
        s(&model),
        "--neutral",
        s(&neutral),
        "--out",
        s(&out),
        "--expressions",
        "grin",
    ]);
    assert_eq!(e.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&e.stderr).contains("grin"));
    let other = d.path().join("other.obj");
    std::fs::write(&other, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = rigsynth(&["synth", "--model", s(&model), "--neutral", s(&other), "--out", s(&out)]);
    assert_eq!(e.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&e.stderr).contains("registration"),
        "{}",
        String::from_utf8_lossy(&e.stderr)
    );
    let nan = d.path().join("nan.obj");
    let text = std::fs::read_to_string(&neutral).unwrap();
    let first_v = text.lines().position(|l| l.starts_with("v ")).unwrap();
    let broken: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, l)| if k == first_v { "v nan 0 0".to_string() } else { l.to_string() })
        .collect();
    std::fs::write(&nan, broken.join("\n")).unwrap();
    let e = rigsynth(&["synth", "--model", s(&model), "--neutral", s(&nan), "--out", s(&out)]);
    assert_eq!(e.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&e.stderr).contains("nan.obj"));
    let e = rigsynth(&["synth", "--model", s(&model), "--neutral", "/no/such/face.obj", "--out", s(&out)]);
    assert_eq!(e.status.code(), Some(1));
    // Nothing half-written is left in the output folder.
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn a_neutral_far_from_the_training_set_gives_artifact_free_shapes() {
    let ds = rigsynth::dataset::procedural::generate(&rigsynth::dataset::procedural::GeneratorConfig {
        identities: 16,
        expressions: 10,
        vertices: 3000,
        seed: 5,
    })
    .unwrap();
    let model = rigsynth::model::train(
        &ds,
        &rigsynth::model::TrainSettings {
            exclude: vec!["id015".into()],
            ..Default::default()
        },
    )
    .unwrap();
    let settings = rigsynth::synth::SynthSettings::default();
    let ctx = rigsynth::synth::ModelContext::new(&model, &settings.solve, settings.coarse_weight);
    // 1.3× wider, and strongly asymmetric: one side pushed forward and down.
    let pts: Vec<[f64; 3]> = ds
        .shape_points(15, 0)
        .iter()
        .map(|p| {
            let side = (p[0] / 40.0).max(0.0);
            [1.3 * p[0], p[1] - 6.0 * side * side, p[2] + 8.0 * side]
        })
        .collect();
    let neutral = ds.template.with_points(pts);
    let all: Vec<usize> = (0..model.n_expressions()).collect();
    let rig = rigsynth::synth::synthesize(&ctx, &neutral, &all, rigsynth::synth::Method::GLOBAL_LOCAL, &settings).unwrap();
    let ev = Evaluator::new(&ds.template, &[]);
    // The largest motion any training identity makes in any expression bounds plausible motion.
    let mut max_train = 0.0f64;
    for i in 0..15 {
        let n = ds.shape_points(i, 0);
        for e in 1..ds.n_expressions() {
            for (a, b) in ds.shape_points(i, e).iter().zip(&n) {
                max_train = max_train.max(rigsynth::mesh::norm(rigsynth::mesh::sub(*a, *b)));
            }
        }
    }
    for shape in &rig.shapes {
        assert_eq!(
            ev.flipped_against(&shape.points, &neutral.points),
            0,
            "{} has flipped triangles",
            shape.name
        );
        let max_motion = shape
            .points
            .iter()
            .zip(&neutral.points)
            .map(|(a, b)| rigsynth::mesh::norm(rigsynth::mesh::sub(*a, *b)))
            .fold(0.0, f64::max);
        assert!(
            max_motion < 2.0 * 1.3 * max_train,
            "{} moves {max_motion} mm (training max {max_train})",
            shape.name
        );
        assert!(shape.points.iter().all(|p| p.iter().all(|c| c.is_finite())));
    }
}

/// `rigsynth model info faces.rsm | head -1`: a reader that closes the pipe early is no crash
/// (println! panics on a broken pipe); the command ends as it would have.
#[test]
fn a_closed_stdout_is_not_a_panic() {
    use std::io::Read;
    use std::process::{Command, Stdio};
    let d = tempfile::tempdir().unwrap();
    let (ds_dir, model) = (d.path().join("faces"), d.path().join("faces.rsm"));
    synth_faces(&ds_dir, 4, 3, 800, Some(5));
    ok(&["train", "--dataset", s(&ds_dir), "--out", s(&model), "--patches", "6"]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args(["model", "info", s(&model), "--verify"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line is written (the hash check comes first).
    drop(child.stdout.take());
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(status.success(), "{status:?}: {stderr}");
}
