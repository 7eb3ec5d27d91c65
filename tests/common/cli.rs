//! Running the real binary, and a procedural model with neutral scans to feed it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `rigsynth ARGS`.
pub fn rigsynth(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args(args)
        .output()
        .expect("run rigsynth")
}

/// Runs `rigsynth ARGS`, asserts success, returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = rigsynth(args);
    assert!(
        out.status.success(),
        "rigsynth {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// In `root`: a procedural dataset `faces/` of `identities` × `expressions` (1500 vertices,
/// generator seed `seed`) and its model `faces.rsm`; returns both paths.
pub fn procedural_model(root: &Path, identities: usize, expressions: usize, seed: u64) -> (PathBuf, PathBuf) {
    let ds = root.join("faces");
    let model = root.join("faces.rsm");
    ok(&[
        "-q",
        "dataset",
        "synth",
        "--out",
        s(&ds),
        "--identities",
        &identities.to_string(),
        "--expressions",
        &expressions.to_string(),
        "--vertices",
        "1500",
        "--seed",
        &seed.to_string(),
    ]);
    ok(&["-q", "train", "--dataset", s(&ds), "--out", s(&model), "--patches", "12"]);
    (ds, model)
}

/// In `root`: a procedural dataset of `n` identities (4 expressions, 1500 vertices), its model
/// `faces.rsm`, and the neutrals copied to `scans/id000.obj` …; returns the model and the scans.
pub fn model_and_scans(root: &Path, n: usize) -> (PathBuf, Vec<PathBuf>) {
    let (ds, model) = procedural_model(root, n, 4, 5);
    let scans = root.join("scans");
    std::fs::create_dir_all(&scans).unwrap();
    let good = (0..n)
        .map(|i| {
            let id = format!("id{i:03}");
            let to = scans.join(format!("{id}.obj"));
            std::fs::copy(ds.join(&id).join("neutral.obj"), &to).unwrap();
            to
        })
        .collect();
    (model, good)
}

/// A copy of the OBJ `from` with its first vertex's x replaced by NaN.
pub fn nan_copy(from: &Path, to: &Path) {
    let text = std::fs::read_to_string(from).unwrap();
    let first_v = text.lines().find(|l| l.starts_with("v ")).unwrap().to_string();
    std::fs::write(to, text.replacen(&first_v, "v nan 0 0", 1)).unwrap();
}

/// Junk bytes (not UTF-8, not a mesh) under a mesh name.
pub fn junk(to: &Path) {
    std::fs::write(to, [0u8, 159, 146, 150, 255, 1, 2, 3, 10, 118, 32, 49]).unwrap();
}

/// Copies the folder `from` to `to`, recursively.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}
