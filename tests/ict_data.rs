//! Realistic data: a dataset assembled from ICT-FaceKit (`../shared/data/ict-facekit`, MIT) with
//! identity-specific expressions (see `rigsynth::dataset::ict`). Skips cleanly when the folder is
//! absent (it is not part of the repository).

use rigsynth::dataset::ict;
use rigsynth::eval::evaluate;
use rigsynth::model::{load_model, save_model, train, TrainSettings};
use rigsynth::synth::{Method, SynthSettings};

fn dataset(n: usize) -> Option<rigsynth::dataset::Dataset> {
    let dir = ict::default_dir();
    if !ict::available(&dir) {
        eprintln!("skipping: ICT-FaceKit data not found at {}", dir.display());
        return None;
    }
    Some(ict::assemble(&dir, n, &ict::DEFAULT_EXPRESSIONS, 7).expect("assemble the ICT dataset"))
}

#[test]
fn training_on_ict_reproduces_every_training_mesh() {
    let Some(ds) = dataset(12) else { return };
    assert_eq!(ds.n_vertices(), 11_248);
    assert!(ds.template.faces().all(|f| f.len() == 4), "ICT's template is all quads");
    let mut model = train(&ds, &TrainSettings::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ict.rsm");
    save_model(&mut model, &path).unwrap();
    let model = load_model(&path, true).unwrap();
    // The model holds the training identities in its frame (`model::frame`).
    let mut ds = ds.clone();
    rigsynth::model::frame::align_identities(&mut ds, &model.vertex_motion);
    let mut worst = 0.0f64;
    for i in 0..ds.n_identities() {
        for e in 0..ds.n_expressions() {
            for (a, b) in model.global.training_shape(i, e).iter().zip(ds.shape(i, e)) {
                worst = worst.max((a - *b as f64).abs());
            }
        }
    }
    assert!(worst < 1e-3, "worst reconstruction error {worst} mm");
}

#[test]
fn global_local_beats_the_baselines_on_ict() {
    let Some(ds) = dataset(30) else { return };
    let held: Vec<String> = ds.identities[26..].to_vec();
    let model = train(
        &ds,
        &TrainSettings {
            exclude: held.clone(),
            ..Default::default()
        },
    )
    .unwrap();
    let r = evaluate(
        &model,
        &ds,
        &held,
        &[Method::GLOBAL_LOCAL, Method::GLOBAL, Method::TRANSFER],
        &SynthSettings::default(),
    )
    .unwrap();
    let gl = &r.methods["global-local"];
    for base in ["global", "transfer"] {
        let b = &r.methods[base];
        assert!(
            gl.position_error_mm < b.position_error_mm,
            "position: global-local {} vs {base} {}",
            gl.position_error_mm,
            b.position_error_mm
        );
        assert!(
            gl.normal_error_deg < b.normal_error_deg,
            "normals: global-local {} vs {base} {}",
            gl.normal_error_deg,
            b.normal_error_deg
        );
    }
    eprintln!(
        "ICT held-out: global-local {:.3} mm / {:.2}°, transfer {:.3} / {:.2}, global {:.3} / {:.2}",
        gl.position_error_mm,
        gl.normal_error_deg,
        r.methods["transfer"].position_error_mm,
        r.methods["transfer"].normal_error_deg,
        r.methods["global"].position_error_mm,
        r.methods["global"].normal_error_deg
    );
}

/// Issue 17: `dataset ict --expressions all` gives every one of ICT-FaceKit's 53 expressions
/// (the neutral besides), found from another working folder through `$RIGSYNTH_ICT` or, with
/// nothing named, beside the repository the binary was built from; a wrong name is an error
/// listing the ones there are.
#[test]
fn dataset_ict_writes_all_53_expressions_from_any_folder() {
    let dir = ict::default_dir();
    if !ict::available(&dir) {
        eprintln!("skipping: ICT-FaceKit data not found at {}", dir.display());
        return;
    }
    let work = tempfile::tempdir().unwrap();
    let run = |args: &[&str], env: Option<&std::path::Path>| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_rigsynth"));
        c.current_dir(work.path()).args(args).env_remove("RIGSYNTH_ICT");
        if let Some(e) = env {
            c.env("RIGSYNTH_ICT", e);
        }
        c.output().unwrap()
    };
    let o = run(
        &["dataset", "ict", "--out", "all", "--identities", "3", "--expressions", "all"],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(work.path().join("all/dataset.json")).unwrap()).unwrap();
    let names: Vec<String> = serde_json::from_value(meta["expressions"].clone()).unwrap();
    assert_eq!(names.len(), 54, "neutral + 53: {names:?}");
    assert_eq!(names.iter().collect::<std::collections::BTreeSet<_>>().len(), 54, "unique");
    let ds = rigsynth::dataset::load_dataset(&work.path().join("all")).unwrap();
    assert_eq!(ds.n_expressions(), 54);
    // Every expression moves the face (none is left as a copy of the neutral).
    for e in (0..ds.n_expressions()).filter(|&e| e != ds.neutral) {
        let moved = ds
            .shape(0, e)
            .iter()
            .zip(ds.shape(0, ds.neutral))
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(moved > 0.1, "{} moves {moved} mm at most", ds.expressions[e]);
    }
    // Through the environment, a subset.
    let o = run(
        &[
            "dataset",
            "ict",
            "--out",
            "two",
            "--identities",
            "3",
            "--expressions",
            "jawOpen,cheekPuff_L",
        ],
        Some(&dir),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ds = rigsynth::dataset::load_dataset(&work.path().join("two")).unwrap();
    assert_eq!(ds.n_expressions(), 3);
    // A wrong name.
    let o = run(
        &[
            "dataset",
            "ict",
            "--out",
            "bad",
            "--identities",
            "3",
            "--expressions",
            "jawOpen,smile",
        ],
        Some(&dir),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(err.contains("\"smile\"") && err.contains("eyeBlink_L"), "{err}");
    assert!(!work.path().join("bad").exists());
}
