//! The review page (`rigsynth serve OUT`) on a batch output with a failed scan: the listing,
//! the known-files-only rule over HTTP, and — with `RIGSYNTH_BROWSER_TEST=1` (tests/run.sh sets
//! it after installing Debian's chromium and playwright-core) — the page driven in headless
//! Chromium by tests/tools/review_browser.mjs: the list, the viewer loading the glb without a
//! console error, the jawOpen slider changing the mouth's pixels, the failure's reason.
//! Screenshots go to `$RIGSYNTH_REVIEW_SHOTS` (default `target/review-shots`).

mod common;

use std::io::{BufRead, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use common::cli::{junk, model_and_scans, rigsynth, s};

/// A running `rigsynth serve`, killed on drop.
struct Serve {
    child: Child,
    addr: String,
}

impl Serve {
    fn start(out: &Path) -> Serve {
        let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
            .args(["serve", s(out), "--listen", "127.0.0.1:0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let addr = line
            .split("http://")
            .nth(1)
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .trim()
            .trim_end_matches('/')
            .to_string();
        Serve { child, addr }
    }
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let _ = self.child.wait();
    }
}

/// `GET path` (sent as is, not normalised): (status, content type, body).
fn get(addr: &str, path: &str) -> (u16, String, Vec<u8>) {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let split = raw.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let head = String::from_utf8_lossy(&raw[..split]).to_string();
    let code = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    let kind = head
        .lines()
        .find_map(|l| l.to_ascii_lowercase().strip_prefix("content-type:").map(|v| v.trim().to_string()))
        .unwrap_or_default();
    (code, kind, raw[split + 4..].to_vec())
}

#[test]
fn serve_lists_the_caches_and_failures_and_serves_only_known_files() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 6);
    let scans = d.path().join("batch-in");
    std::fs::create_dir_all(&scans).unwrap();
    for (i, name) in ["anna", "bob", "carl"].iter().enumerate() {
        std::fs::copy(&good[i], scans.join(format!("{name}.obj"))).unwrap();
    }
    junk(&scans.join("broken.obj"));
    let out = d.path().join("out");
    let o = rigsynth(&[
        "-q",
        "batch",
        "--model",
        s(&model),
        "--out",
        s(&out),
        "--formats",
        "glb,usda,preview",
        s(&scans),
    ]);
    assert_eq!(o.status.code(), Some(1), "the junk scan fails the batch");
    // One ARKit-named cache too: the viewer and three.js must take those names as well.
    let o = rigsynth(&[
        "-q",
        "synth",
        "--model",
        s(&model),
        "--out",
        s(&out),
        "--formats",
        "glb,preview",
        "--names",
        "arkit",
        "--name",
        "anna-arkit",
        "--neutral",
        s(&good[0]),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A take of anna (rigsynth animate's default folder out/anna-takes/): the jaw opening over a
    // second at 60 fps.
    let take = d.path().join("jaw.csv");
    let mut csv = String::from("Timecode,BlendShapeCount,JawOpen,HeadYaw\n");
    for k in 0..=60 {
        csv.push_str(&format!("00:00:{:02}:{:02},1,{:.4},0.1\n", k / 60, k % 60, k as f64 / 60.0));
    }
    std::fs::write(&take, csv).unwrap();
    let o = rigsynth(&["-q", "animate", "--cache", s(&out.join("anna")), "--take", s(&take)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::write(out.join("anna-takes/jaw/notes.txt"), b"not in the take's report").unwrap();
    std::fs::write(d.path().join("secret.txt"), b"not for the page").unwrap();
    std::fs::write(out.join("anna").join("notes.txt"), b"not in the manifest").unwrap();

    let serve = Serve::start(&out);
    let (code, kind, index) = get(&serve.addr, "/");
    let index = String::from_utf8(index).unwrap();
    assert_eq!(code, 200);
    assert!(kind.starts_with("text/html"), "{kind}");
    for name in ["anna", "bob", "carl", "anna-arkit"] {
        assert!(index.contains(&format!("data-cache=\"{name}\"")), "{name} not listed");
    }
    assert!(
        index.contains("broken.obj") && index.contains("not a valid OBJ file"),
        "the failure and its reason"
    );
    assert!(
        index.contains("/files/anna/preview.png") && index.contains("fold guard"),
        "preview and QC figures"
    );
    let (code, kind, glb) = get(&serve.addr, "/files/anna/anna.glb");
    assert_eq!((code, kind.as_str()), (200, "model/gltf-binary"));
    assert_eq!(glb, std::fs::read(out.join("anna/anna.glb")).unwrap(), "the glb byte for byte");
    let (code, _, viewer) = get(&serve.addr, "/cache/anna");
    assert_eq!(code, 200);
    assert!(
        String::from_utf8_lossy(&viewer).contains("value=\"/takes/anna/jaw/jaw.glb\""),
        "the viewer offers the take"
    );
    let (code, kind, take_glb) = get(&serve.addr, "/takes/anna/jaw/jaw.glb");
    assert_eq!((code, kind.as_str()), (200, "model/gltf-binary"));
    assert_eq!(take_glb, std::fs::read(out.join("anna-takes/jaw/jaw.glb")).unwrap());
    assert_eq!(get(&serve.addr, "/takes/anna/jaw/take.json").0, 200);
    let (code, kind, js) = get(&serve.addr, "/assets/three/build/three.module.js");
    assert_eq!(code, 200);
    assert!(kind.starts_with("text/javascript") && js.len() > 100_000);
    for bad in [
        "/files/anna/notes.txt",
        "/files/anna/../../secret.txt",
        "/files/anna/%2e%2e/%2e%2e/secret.txt",
        "/files/..%2fsecret.txt/x",
        "/files/anna//etc/passwd",
        "/files/.rigsynth-batch/shard-0-of-1.json",
        "/files/broken/broken.glb",
        "/takes/anna/jaw/notes.txt",
        "/takes/anna/jaw/../../anna/anna.glb",
        "/takes/anna/%2e%2e/anna/anna.glb",
        "/takes/bob/jaw/jaw.glb",
        "/takes/anna/.jaw.tmp-1/jaw.glb",
        "/cache/..",
        "/assets/../../Cargo.toml",
    ] {
        assert_eq!(get(&serve.addr, bad).0, 404, "{bad} must not be served");
    }
    let (code, _, _) = get(&serve.addr, "/healthz");
    assert_eq!(code, 200);

    if std::env::var("RIGSYNTH_BROWSER_TEST").as_deref() != Ok("1") {
        eprintln!("skipping the browser half: set RIGSYNTH_BROWSER_TEST=1 (tests/run.sh does, with chromium installed)");
        return;
    }
    let shots = std::env::var_os("RIGSYNTH_REVIEW_SHOTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/review-shots"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/review_browser.mjs");
    for (cache, shots) in [("anna", shots.join("ict-names")), ("anna-arkit", shots.join("arkit-names"))] {
        let o = Command::new("node")
            .arg(&script)
            .args([&format!("http://{}", serve.addr), s(&shots), cache, "broken.obj"])
            .args((cache == "anna").then_some("jaw"))
            .output()
            .expect("run node");
        let stdout = String::from_utf8_lossy(&o.stdout);
        eprintln!("{cache}: {stdout}");
        assert!(
            o.status.success(),
            "the browser checks failed:\n{stdout}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let m: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        assert!(m["jaw_open_changed_fraction"].as_f64().unwrap() > 0.05, "{m}");
        if cache == "anna" {
            assert!(m["take_changed_fraction"].as_f64().unwrap() > 0.05, "{m}");
        }
        for f in ["index.png", "viewer-neutral.png", "viewer-jawOpen.png"] {
            assert!(shots.join(f).is_file(), "{f}");
        }
    }
}
