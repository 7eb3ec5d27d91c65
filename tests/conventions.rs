//! Issue 17's command-line conventions, one test each, on the real binary: usage errors exit 2
//! and list the accepted values, an error is said once, JSON errors under `--log-format json`,
//! no colour off a terminal or under `NO_COLOR`, `-q` prints nothing but errors, `--name`, the
//! OBJ output holds the neutral, and `--names arkit` renames (and combines) the shapes.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use common::cli::{copy_dir, model_and_scans, ok, rigsynth, s};
use rigsynth::cache::manifest::verify_cache;

/// A model of 6 procedural identities (4 expressions) and its neutrals, built once.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    model: PathBuf,
    scans: Vec<PathBuf>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let (model, scans) = model_and_scans(&root, 6);
        Fixture {
            _dir: dir,
            root,
            model,
            scans,
        }
    })
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn fresh_out(tag: &str) -> PathBuf {
    let out = fixture().root.join(tag);
    let _ = std::fs::remove_dir_all(&out);
    out
}

#[test]
fn usage_errors_exit_2_and_list_the_accepted_values() {
    let f = fixture();
    let out = fresh_out("usage");
    let base = ["synth", "--model", s(&f.model), "--out", s(&out)];
    for (flag, value, accepted) in [
        ("--formats", "glb,foo", &["glb", "usda", "exr", "obj", "preview"][..]),
        (
            "--method",
            "magic",
            &["local-regression", "global-local", "transfer", "copy-delta"][..],
        ),
        ("--units", "inches", &["mm", "cm", "m"][..]),
        ("--names", "maya", &["ict", "arkit"][..]),
    ] {
        let mut args = base.to_vec();
        args.extend([flag, value, "--neutral", s(&f.scans[0])]);
        let o = rigsynth(&args);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {}", stderr(&o));
        let err = stderr(&o);
        for a in accepted {
            assert!(err.contains(a), "{flag} {value}: {a} not listed in\n{err}");
        }
        assert!(!out.exists(), "{flag} {value}: a usage error wrote output");
    }
    // eval's --methods too.
    let o = rigsynth(&[
        "eval",
        "--model",
        s(&f.model),
        "--dataset",
        s(&f.root.join("faces")),
        "--methods",
        "global,nope",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("copy-delta"), "{}", stderr(&o));
}

#[test]
fn an_error_is_said_once() {
    let f = fixture();
    let out = fresh_out("once");
    let missing = f.root.join("nope.obj");
    let o = rigsynth(&["synth", "--model", s(&f.model), "--out", s(&out), "--neutral", s(&missing)]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert_eq!(err.matches("nope.obj").count(), 1, "the file named once:\n{err}");
    assert!(err.matches("os error 2").count() <= 1, "the cause said once:\n{err}");
    assert_eq!(err.lines().filter(|l| !l.trim().is_empty()).count(), 1, "one line:\n{err}");
    // A missing model the same.
    let gone = f.root.join("gone.rsm");
    let o = rigsynth(&["synth", "--model", s(&gone), "--out", s(&out), "--neutral", s(&f.scans[0])]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(err.matches("gone.rsm").count(), 1, "{err}");
    assert!(err.matches("os error 2").count() <= 1, "{err}");
}

#[test]
fn errors_are_json_under_log_format_json() {
    let f = fixture();
    let out = fresh_out("json");
    let missing = f.root.join("nope.obj");
    let o = rigsynth(&[
        "--log-format",
        "json",
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--neutral",
        s(&missing),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(!lines.is_empty(), "no error written");
    for l in &lines {
        let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"));
        assert!(v["level"].is_string(), "{l}");
    }
    let last: serde_json::Value = serde_json::from_str(lines[lines.len() - 1]).unwrap();
    assert_eq!(last["level"], "ERROR", "{last}");
    assert!(last["fields"]["error"].as_str().unwrap_or("").contains("nope.obj"), "{last}");
}

/// Runs `rigsynth ARGS` with stderr (and stdout) on a pseudo-terminal made by util-linux
/// `script`; returns what the terminal showed. None where `script` is not installed.
fn on_a_terminal(args: &[&str], no_color: bool) -> Option<String> {
    let bin = env!("CARGO_BIN_EXE_rigsynth");
    let line = std::iter::once(bin)
        .chain(args.iter().copied())
        .map(shell_quote)
        .collect::<Vec<_>>()
        .join(" ");
    let mut cmd = Command::new("script");
    cmd.args(["-qec", &line, "/dev/null"]);
    if no_color {
        cmd.env("NO_COLOR", "1");
    } else {
        cmd.env_remove("NO_COLOR");
    }
    let o = cmd.output().ok()?;
    Some(String::from_utf8_lossy(&o.stdout).into_owned())
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

#[test]
fn colour_only_on_a_terminal_and_never_under_no_color() {
    let f = fixture();
    let out = fresh_out("colour");
    let args = [
        "-v",
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--formats",
        "glb",
        "--neutral",
        s(&f.scans[1]),
    ];
    // Piped: no escape codes.
    let o = rigsynth(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("INFO"), "-v logs: {}", stderr(&o));
    assert!(!stderr(&o).contains('\u{1b}'), "colour codes off a terminal:\n{}", stderr(&o));
    let Some(tty) = on_a_terminal(&args, false) else {
        eprintln!("skipping the terminal half: util-linux `script` is not installed");
        return;
    };
    // On a terminal: coloured (so the NO_COLOR half below tests something).
    assert!(tty.contains("\u{1b}["), "no colour on a terminal:\n{tty}");
    let plain = on_a_terminal(&args, true).unwrap();
    assert!(plain.contains("INFO"), "{plain}");
    // NO_COLOR: no SGR colour sequences (the progress line may still move the cursor).
    let sgr = plain.match_indices("\u{1b}[").any(|(i, _)| {
        let rest = &plain[i + 2..];
        let end = rest.find(|c: char| c.is_ascii_alphabetic()).unwrap_or(rest.len());
        rest[end..].starts_with('m')
    });
    assert!(!sgr, "colour under NO_COLOR:\n{plain:?}");
}

#[test]
fn quiet_prints_nothing_but_errors() {
    let f = fixture();
    let out = fresh_out("quiet");
    let o = rigsynth(&[
        "-q",
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--formats",
        "glb",
        "--neutral",
        s(&f.scans[2]),
    ]);
    assert!(o.status.success());
    assert_eq!(stdout(&o), "", "stdout under -q");
    assert_eq!(stderr(&o), "", "stderr under -q");
    assert!(out.join("id002/id002.glb").is_file());
    // Without -q the same command says what it wrote.
    let loud = fresh_out("loud");
    let said = ok(&[
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&loud),
        "--formats",
        "glb",
        "--neutral",
        s(&f.scans[2]),
    ]);
    assert!(said.contains("id002"), "{said}");
    // batch, dataset check, model info: silent too.
    let b = fresh_out("quiet-batch");
    for args in [
        vec![
            "-q",
            "batch",
            "--model",
            s(&f.model),
            "--out",
            s(&b),
            "--formats",
            "glb",
            s(&f.scans[3]),
        ],
        vec!["-q", "dataset", "check", s(&f.root.join("faces"))],
    ] {
        let o = rigsynth(&args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        assert_eq!(stdout(&o), "", "{args:?} printed under -q");
        assert_eq!(stderr(&o), "", "{args:?} printed under -q");
    }
    // An error still is.
    let o = rigsynth(&[
        "-q",
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--neutral",
        s(&f.root.join("nope.obj")),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("nope.obj"));
}

#[test]
fn name_sets_the_cache_name_so_dataset_neutrals_do_not_collide() {
    let f = fixture();
    let out = fresh_out("named");
    let faces = f.root.join("faces");
    for id in ["id000", "id001"] {
        let neutral = faces.join(id).join("neutral.obj");
        ok(&[
            "synth",
            "--model",
            s(&f.model),
            "--out",
            s(&out),
            "--formats",
            "glb,obj",
            "--name",
            id,
            "--neutral",
            s(&neutral),
        ]);
    }
    for id in ["id000", "id001"] {
        let cache = out.join(id);
        verify_cache(&cache).unwrap();
        assert!(cache.join(format!("{id}.glb")).is_file());
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(cache.join("manifest.json")).unwrap()).unwrap();
        assert_eq!(m["name"], id);
    }
    assert!(!out.join("neutral").exists());
    // The two rigs differ (each is its own identity, not one overwriting the other).
    assert_ne!(
        std::fs::read(out.join("id000/id000.obj")).unwrap(),
        std::fs::read(out.join("id001/id001.obj")).unwrap()
    );
    // A bad name is a usage error.
    let o = rigsynth(&[
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--name",
        ".hidden",
        "--neutral",
        s(&f.scans[0]),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn the_obj_output_holds_the_neutral() {
    let f = fixture();
    let out = fresh_out("obj");
    ok(&[
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--formats",
        "obj,glb",
        "--neutral",
        s(&f.scans[4]),
    ]);
    let cache = out.join("id004");
    verify_cache(&cache).unwrap();
    let neutral = rigsynth::mesh::io::read_mesh(&cache.join("id004.obj")).unwrap();
    let scan = rigsynth::mesh::io::read_mesh(&f.scans[4]).unwrap();
    assert_eq!(neutral.n_vertices(), scan.n_vertices());
    assert_eq!(neutral.face_indices, scan.face_indices, "the template's polygons");
    // The neutral is the rig's base: the input's points, in the input's units.
    let worst = neutral
        .points
        .iter()
        .zip(&scan.points)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "id004.obj vs the input neutral: {worst} mm");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(cache.join("manifest.json")).unwrap()).unwrap();
    assert!(
        m["outputs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|o| o["path"] == "id004.obj" && o["kind"] == "obj"),
        "{m}"
    );
}

fn target_names(glb: &Path) -> Vec<String> {
    let bytes = std::fs::read(glb).unwrap();
    let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let doc: serde_json::Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
    serde_json::from_value(doc["meshes"][0]["extras"]["targetNames"].clone()).unwrap()
}

#[test]
fn arkit_names_rename_and_combine_the_ict_halves() {
    // A model with both halves of ICT's split shapes: the ICT naming of the procedural set has
    // browInnerUp whole, so train one whose names are ICT's own by renaming the dataset.
    let f = fixture();
    let root = f.root.join("arkit");
    let _ = std::fs::remove_dir_all(&root);
    let ds = root.join("faces");
    ok(&[
        "-q",
        "dataset",
        "synth",
        "--out",
        s(&ds),
        "--identities",
        "6",
        "--expressions",
        "12",
        "--vertices",
        "1500",
        "--seed",
        "5",
    ]);
    // Split the procedural cheekPuff into ICT's two halves (each the whole shape here: the
    // ARKit sum of the halves' deltas is then twice the shape, which the test checks).
    let meta_path = ds.join("dataset.json");
    let mut meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&meta_path).unwrap()).unwrap();
    let names: Vec<String> = serde_json::from_value(meta["expressions"].clone()).unwrap();
    assert!(names.contains(&"cheekPuff".to_string()), "{names:?}");
    let mut split = Vec::new();
    for n in &names {
        if n == "cheekPuff" {
            split.extend(["cheekPuff_L".to_string(), "cheekPuff_R".to_string()]);
        } else {
            split.push(n.clone());
        }
    }
    meta["expressions"] = serde_json::json!(split);
    std::fs::write(&meta_path, serde_json::to_vec_pretty(&meta).unwrap()).unwrap();
    for entry in std::fs::read_dir(&ds).unwrap() {
        let dir = entry.unwrap().path();
        if dir.join("cheekPuff.obj").is_file() {
            std::fs::copy(dir.join("cheekPuff.obj"), dir.join("cheekPuff_L.obj")).unwrap();
            std::fs::rename(dir.join("cheekPuff.obj"), dir.join("cheekPuff_R.obj")).unwrap();
        }
    }
    let model = root.join("faces.rsm");
    ok(&["-q", "train", "--dataset", s(&ds), "--out", s(&model), "--patches", "12"]);
    let neutral = ds.join("id003/neutral.obj");
    let out = root.join("out");
    ok(&[
        "synth",
        "--model",
        s(&model),
        "--out",
        s(&out),
        "--formats",
        "glb,usda,obj",
        "--name",
        "ict",
        "--neutral",
        s(&neutral),
    ]);
    ok(&[
        "synth",
        "--model",
        s(&model),
        "--out",
        s(&out),
        "--formats",
        "glb,usda,obj",
        "--name",
        "apple",
        "--names",
        "arkit",
        "--neutral",
        s(&neutral),
    ]);
    let ict = target_names(&out.join("ict/ict.glb"));
    let apple = target_names(&out.join("apple/apple.glb"));
    assert!(
        ict.contains(&"eyeBlink_L".to_string()) && ict.contains(&"cheekPuff_L".to_string()),
        "{ict:?}"
    );
    for want in [
        "jawOpen",
        "mouthSmileLeft",
        "mouthSmileRight",
        "browDownLeft",
        "eyeBlinkLeft",
        "eyeBlinkRight",
        "cheekPuff",
        "browInnerUp",
    ] {
        assert!(apple.contains(&want.to_string()), "{want} not in {apple:?}");
    }
    assert!(!apple.iter().any(|n| n.ends_with("_L") || n.ends_with("_R")), "{apple:?}");
    assert_eq!(apple.len(), ict.len() - 1, "cheekPuff_L/_R are one shape");
    let usda = std::fs::read_to_string(out.join("apple/apple.usda")).unwrap();
    assert!(
        usda.contains("eyeBlinkLeft") && !usda.contains("eyeBlink_L"),
        "USD carries the ARKit names"
    );
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("apple/manifest.json")).unwrap()).unwrap();
    assert_eq!(m["diagnostics"]["extra"]["names"]["set"], "arkit", "{}", m["diagnostics"]);
    verify_cache(&out.join("apple")).unwrap();
    // ARKit's cheekPuff is the sum of the halves' deltas.
    let base = rigsynth::mesh::io::read_mesh(&out.join("ict/ict.obj")).unwrap();
    let obj = |cache: &str, name: &str| {
        let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join(cache).join("manifest.json")).unwrap()).unwrap();
        let e = m["expressions"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["name"] == name)
            .unwrap()
            .clone();
        rigsynth::mesh::io::read_mesh(&out.join(cache).join(e["obj"].as_str().unwrap())).unwrap()
    };
    let (l, r, sum) = (obj("ict", "cheekPuff_L"), obj("ict", "cheekPuff_R"), obj("apple", "cheekPuff"));
    let mut worst = 0.0f64;
    for v in 0..base.n_vertices() {
        for k in 0..3 {
            let want = l.points[v][k] + r.points[v][k] - base.points[v][k];
            worst = worst.max((sum.points[v][k] - want).abs());
        }
    }
    assert!(worst < 1e-6, "cheekPuff = base + Δ_L + Δ_R: off by {worst} mm");
    // Hand both caches to the Python suite (glTF-Validator, usd-core's validators).
    if let Ok(dest) = std::env::var("RIGSYNTH_CACHE_TEST_OUT") {
        for c in ["ict", "apple"] {
            let to = Path::new(&dest).join(format!("conventions-{c}"));
            let _ = std::fs::remove_dir_all(&to);
            copy_dir(&out.join(c), &to);
        }
    }
}

/// The OBJ `path` without its `vt` lines and with `f a/t b/t …` made `f a b …`.
fn without_uvs(from: &Path, to: &Path) {
    let text = std::fs::read_to_string(from).unwrap();
    let mut out = String::new();
    for l in text.lines().filter(|l| !l.starts_with("vt ")) {
        if let Some(rest) = l.strip_prefix("f ") {
            let corners: Vec<&str> = rest.split_whitespace().map(|c| c.split('/').next().unwrap()).collect();
            out.push_str(&format!("f {}\n", corners.join(" ")));
        } else {
            out.push_str(l);
            out.push('\n');
        }
    }
    std::fs::write(to, out).unwrap();
}

fn glb_has_texcoords(glb: &Path) -> bool {
    let bytes = std::fs::read(glb).unwrap();
    let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let doc: serde_json::Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
    doc["meshes"][0]["primitives"][0]["attributes"].get("TEXCOORD_0").is_some()
}

#[test]
fn a_neutral_without_uvs_gets_the_templates_and_a_warning_when_there_are_none() {
    let f = fixture();
    let out = fresh_out("uvs");
    let bare = f.root.join("bare.obj");
    without_uvs(&f.scans[5], &bare);
    assert!(rigsynth::mesh::io::read_mesh(&bare).unwrap().uvs.is_none());
    let o = rigsynth(&[
        "synth",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--formats",
        "glb,exr",
        "--neutral",
        s(&bare),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("WARN"), "{}", stderr(&o));
    assert!(out.join("bare/bare.uvmaps.exr").is_file(), "the UV maps are written");
    assert!(glb_has_texcoords(&out.join("bare/bare.glb")));
    // A model whose template has no UVs: the cache cannot have them, and the job says so.
    let ds = f.root.join("faces-bare");
    let _ = std::fs::remove_dir_all(&ds);
    let faces = f.root.join("faces");
    std::fs::create_dir_all(&ds).unwrap();
    std::fs::copy(faces.join("dataset.json"), ds.join("dataset.json")).unwrap();
    without_uvs(&faces.join("template.obj"), &ds.join("template.obj"));
    for id in std::fs::read_dir(&faces).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()) {
        let to = ds.join(id.file_name().unwrap());
        std::fs::create_dir_all(&to).unwrap();
        for mesh in std::fs::read_dir(&id).unwrap().map(|e| e.unwrap().path()) {
            without_uvs(&mesh, &to.join(mesh.file_name().unwrap()));
        }
    }
    let model = f.root.join("bare.rsm");
    ok(&["-q", "train", "--dataset", s(&ds), "--out", s(&model), "--patches", "12"]);
    let out = fresh_out("no-uvs");
    let o = rigsynth(&[
        "synth",
        "--model",
        s(&model),
        "--out",
        s(&out),
        "--formats",
        "glb,exr",
        "--neutral",
        s(&bare),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("WARN") && stderr(&o).contains("no UVs"), "{}", stderr(&o));
    assert!(!out.join("bare/bare.uvmaps.exr").exists());
    assert!(!glb_has_texcoords(&out.join("bare/bare.glb")));
}

#[test]
fn progress_bars_count_on_a_terminal_and_stay_off_a_pipe_and_under_quiet() {
    let f = fixture();
    let faces = f.root.join("faces");
    let model = f.root.join("progress.rsm");
    let args = ["train", "--dataset", s(&faces), "--out", s(&model), "--patches", "12"];
    // Piped: stderr holds no bar (only what -v would log: nothing at the default level).
    let o = rigsynth(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stderr(&o), "", "nothing on a piped stderr");
    let Some(tty) = on_a_terminal(&args, false) else {
        eprintln!("skipping the terminal half: util-linux `script` is not installed");
        return;
    };
    // 6 identities × 4 expressions read, the training's 9 stages, 3 validation folds.
    for want in ["reading the dataset", "/24 [", "training", "/9 [", "validation", "/3 ["] {
        assert!(tty.contains(want), "{want:?} not on the terminal:\n{tty}");
    }
    assert!(tty.contains("left]"), "an ETA: {tty}");
    let mut quiet = vec!["-q"];
    quiet.extend(args);
    let q = on_a_terminal(&quiet, false).unwrap();
    assert_eq!(q.trim(), "", "-q on a terminal: {q:?}");
}
