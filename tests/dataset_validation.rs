//! `dataset check` / `load_dataset` report every kind of problem, each with its file.

use std::path::Path;
use std::process::Command;

use rigsynth::dataset::{check_dataset, load_dataset};
use rigsynth::mesh::io::write_mesh;
use rigsynth::mesh::Mesh;

fn grid(n: usize, z: f64) -> Mesh {
    let mut m = Mesh::quad_grid(n - 1);
    m.points.iter_mut().for_each(|p| p[2] = z);
    m
}

/// A valid 2 identities × 3 expressions dataset.
fn write_valid(dir: &Path) {
    let ids = ["a", "b"];
    let exprs = ["neutral", "jawOpen", "smile"];
    for (i, id) in ids.iter().enumerate() {
        std::fs::create_dir_all(dir.join(id)).unwrap();
        for (e, ex) in exprs.iter().enumerate() {
            write_mesh(&dir.join(id).join(format!("{ex}.obj")), &grid(4, (i * 3 + e) as f64)).unwrap();
        }
    }
    let json = serde_json::json!({
        "format": "rigsynth.dataset/1", "units": "cm", "neutral": "neutral",
        "expressions": exprs, "identities": ids, "landmarks": {"noseTip": 5}, "markers": [1, 2], "eval_vertices": [0, 1, 2, 3]
    });
    std::fs::write(dir.join("dataset.json"), serde_json::to_string(&json).unwrap()).unwrap();
}

fn problems(dir: &Path) -> Vec<String> {
    check_dataset(dir).problems.iter().map(|p| p.to_string()).collect()
}

#[test]
fn a_valid_dataset_loads_in_mm() {
    let d = tempfile::tempdir().unwrap();
    write_valid(d.path());
    let ds = load_dataset(d.path()).unwrap();
    assert_eq!((ds.n_identities(), ds.n_expressions(), ds.n_vertices()), (2, 3, 16));
    // cm → mm.
    assert_eq!(ds.shape(1, 2)[2], 50.0);
    assert_eq!(ds.landmarks["noseTip"], 5);
}

#[test]
fn shapes_read_from_their_vertex_lines_equal_the_full_reader() {
    // Written by `write_mesh`, every shape's text after its vertex lines is the template's, so
    // only the vertex lines are parsed; with a comment appended to each file the tails differ
    // and every file goes through the full reader. Same shapes either way; a shape whose faces
    // are written differently but mean the same (extra spaces) is accepted by the full reader.
    let fast = tempfile::tempdir().unwrap();
    write_valid(fast.path());
    let full = tempfile::tempdir().unwrap();
    write_valid(full.path());
    for id in ["a", "b"] {
        for ex in ["jawOpen", "smile"] {
            let p = full.path().join(id).join(format!("{ex}.obj"));
            let text = std::fs::read_to_string(&p).unwrap();
            let text = if ex == "smile" {
                text.replace("\nf ", "\nf  ")
            } else {
                text + "# edited\n"
            };
            std::fs::write(&p, text).unwrap();
        }
    }
    let (a, b) = (load_dataset(fast.path()).unwrap(), load_dataset(full.path()).unwrap());
    assert_eq!(a.shapes, b.shapes);
    assert!(a.shapes.iter().any(|&x| x != 0.0));
}

#[test]
fn each_kind_of_problem_is_reported_with_its_file() {
    let cases: Vec<(&str, Box<dyn Fn(&Path)>, &str, &str)> = vec![
        (
            "missing file",
            Box::new(|d: &Path| std::fs::remove_file(d.join("b/smile.obj")).unwrap()),
            "b/smile.obj",
            "missing file",
        ),
        (
            "vertex count",
            Box::new(|d: &Path| write_mesh(&d.join("a/jawOpen.obj"), &grid(5, 0.0)).unwrap()),
            "a/jawOpen.obj",
            "vertices",
        ),
        (
            "faces",
            Box::new(|d: &Path| {
                let mut m = grid(4, 0.0);
                m.face_indices.swap(0, 1);
                write_mesh(&d.join("b/jawOpen.obj"), &m).unwrap()
            }),
            "b/jawOpen.obj",
            "faces differ",
        ),
        (
            "NaN",
            Box::new(|d: &Path| {
                let p = d.join("a/smile.obj");
                let text = std::fs::read_to_string(&p).unwrap().replacen("v 0.0 0.0 2.0", "v nan 0.0 2.0", 1);
                std::fs::write(&p, text).unwrap()
            }),
            "a/smile.obj",
            "NaN",
        ),
        (
            "duplicate names",
            Box::new(|d: &Path| edit_json(d, |j| j["identities"] = serde_json::json!(["a", "b", "a"]))),
            "dataset.json",
            "duplicate identity",
        ),
        (
            "units",
            Box::new(|d: &Path| edit_json(d, |j| j["units"] = serde_json::json!("inch"))),
            "dataset.json",
            "unknown units",
        ),
        (
            "neutral",
            Box::new(|d: &Path| edit_json(d, |j| j["neutral"] = serde_json::json!("rest"))),
            "dataset.json",
            "neutral expression",
        ),
        (
            "format",
            Box::new(|d: &Path| edit_json(d, |j| j["format"] = serde_json::json!("other/2"))),
            "dataset.json",
            "format",
        ),
        (
            "marker range",
            Box::new(|d: &Path| edit_json(d, |j| j["markers"] = serde_json::json!([1, 99]))),
            "dataset.json",
            "vertex 99",
        ),
        (
            "landmark range",
            Box::new(|d: &Path| edit_json(d, |j| j["landmarks"] = serde_json::json!({"chin": 400}))),
            "dataset.json",
            "chin",
        ),
        (
            "junk",
            Box::new(|d: &Path| std::fs::write(d.join("b/neutral.obj"), [0u8, 159, 146, 150, 7, 0]).unwrap()),
            "b/neutral.obj",
            "",
        ),
        (
            "bad json",
            Box::new(|d: &Path| std::fs::write(d.join("dataset.json"), "{\"format\": ").unwrap()),
            "dataset.json",
            "not a valid",
        ),
    ];
    for (what, break_it, file, needle) in cases {
        let d = tempfile::tempdir().unwrap();
        write_valid(d.path());
        break_it(d.path());
        let p = problems(d.path());
        assert!(!p.is_empty(), "{what}: no problem reported");
        assert!(
            p.iter().any(|m| m.contains(file) && m.contains(needle)),
            "{what}: expected a problem naming {file} with {needle:?}, got {p:#?}"
        );
        assert!(load_dataset(d.path()).is_err(), "{what}: load must refuse");
    }
}

#[test]
fn several_problems_are_all_listed() {
    let d = tempfile::tempdir().unwrap();
    write_valid(d.path());
    std::fs::remove_file(d.path().join("a/smile.obj")).unwrap();
    write_mesh(&d.path().join("b/smile.obj"), &grid(6, 0.0)).unwrap();
    edit_json(d.path(), |j| j["units"] = serde_json::json!("furlong"));
    assert!(problems(d.path()).len() >= 3);
}

#[test]
fn the_cli_exits_1_on_problems_and_0_when_clean() {
    let bin = env!("CARGO_BIN_EXE_rigsynth");
    let d = tempfile::tempdir().unwrap();
    write_valid(d.path());
    let ok = Command::new(bin).args(["dataset", "check"]).arg(d.path()).output().unwrap();
    assert_eq!(ok.status.code(), Some(0), "{}", String::from_utf8_lossy(&ok.stderr));
    assert!(String::from_utf8_lossy(&ok.stdout).contains("no problems found"));
    std::fs::remove_file(d.path().join("a/smile.obj")).unwrap();
    let bad = Command::new(bin).args(["dataset", "check"]).arg(d.path()).output().unwrap();
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("smile.obj"));
    let usage = Command::new(bin).args(["dataset", "check", "--no-such-flag"]).output().unwrap();
    assert_eq!(usage.status.code(), Some(2));
}

fn edit_json(d: &Path, f: impl Fn(&mut serde_json::Value)) {
    let p = d.join("dataset.json");
    let mut j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut j);
    std::fs::write(&p, serde_json::to_string(&j).unwrap()).unwrap();
}
