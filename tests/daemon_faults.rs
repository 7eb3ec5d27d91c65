//! The daemon under faults and abuse: a thousand idle status connections, a model replaced,
//! damaged or truncated underneath, `kill -9` in the export, a full disk (a small tmpfs as
//! `out/`), read-only (immutable) and vanished folders, a scan deleted after its claim. Every
//! time: no crash, no partial cache, no temporary left, the reason in the log or in failed/, and
//! the next scan is processed.
//!
//! The full-disk and read-only tests need root (mount, chattr); they print why and return
//! early otherwise.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::cli::{model_and_scans, ok, rigsynth, s};
use common::daemon::{drop_scan, is_root, names, report, run_ok, Daemon};
use rigsynth::cache::manifest::verify_cache;

const LONG: Duration = Duration::from_secs(120);

fn args<'a>(root: &'a str, model: &'a str, node: &'a str) -> Vec<&'a str> {
    vec![
        "--root",
        root,
        "--model",
        model,
        "--formats",
        "glb",
        "--poll-ms",
        "20",
        "--stable-ms",
        "100",
        "--listen",
        "off",
        "--node",
        node,
    ]
}

fn manifest(root: &Path, cache: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(root.join("out").join(cache).join("manifest.json")).unwrap()).unwrap()
}

/// No dotted temporary anywhere in the root's own folders.
fn no_temporaries(root: &Path) {
    for dir in ["out", "failed", "done", "processing", "journal"] {
        let left: Vec<String> = names(&root.join(dir))
            .into_iter()
            .filter(|n| n.contains(".tmp-") || n.contains(".old-"))
            .collect();
        assert!(left.is_empty(), "{dir}/ holds temporaries {left:?}");
    }
}

#[test]
fn a_thousand_idle_connections_neither_stop_the_daemon_nor_the_pipeline() {
    use std::io::{Read, Write};
    rigsynth::daemon::server::raise_open_file_limit().unwrap();
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 2);
    let root = d.path().join("root");
    let mut a = args(s(&root), s(&model), "conns");
    a.retain(|x| *x != "off");
    a.retain(|x| *x != "--listen");
    a.extend(["--listen", "127.0.0.1:0"]);
    let mut daemon = Daemon::start(&a);
    let addr = daemon.addr.clone().unwrap();
    // The daemon raised its open-file limit to the hard one.
    let limits = std::fs::read_to_string(format!("/proc/{}/limits", daemon.child.id())).unwrap();
    let files = limits
        .lines()
        .find(|l| l.starts_with("Max open files"))
        .unwrap()
        .split_whitespace()
        .skip(3)
        .take(2)
        .collect::<Vec<_>>();
    assert_eq!(files[0], files[1], "soft = hard: {limits}");
    let mut idle: Vec<std::net::TcpStream> = (0..1000).filter_map(|_| std::net::TcpStream::connect(&addr).ok()).collect();
    assert!(idle.len() >= 900, "{} connections", idle.len());
    // A slow client dribbling a header, and an oversized request head.
    let mut slow = std::net::TcpStream::connect(&addr).unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\n").unwrap();
    let mut big = std::net::TcpStream::connect(&addr).unwrap();
    let _ = write!(big, "GET /jobs HTTP/1.1\r\nX-Big: {}\r\n\r\n", "a".repeat(64 * 1024));
    // The pipeline goes on meanwhile.
    drop_scan(&good[0], &root.join("ingest"), "busy.obj");
    daemon.wait_state("done", "busy.obj", LONG);
    // Every idle connection is closed by the daemon (over the limit at once, the others after
    // the header timeout); then the endpoint answers again.
    for c in &mut idle {
        c.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        let mut buf = [0u8; 16];
        let n = c.read(&mut buf).unwrap_or(0);
        assert_eq!(n, 0, "an idle connection got data");
    }
    slow.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut text = String::new();
    let _ = slow.read_to_string(&mut text);
    assert!(!text.contains("200 OK"), "a header never finished got an answer: {text}");
    big.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut text = String::new();
    let _ = big.read_to_string(&mut text);
    assert!(!text.contains("200 OK"), "an oversized request was served: {text}");
    drop(idle);
    let mut answered = false;
    for _ in 0..50 {
        let mut c = std::net::TcpStream::connect(&addr).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        write!(c, "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").unwrap();
        let mut text = String::new();
        let _ = c.read_to_string(&mut text);
        if text.starts_with("HTTP/1.1 200") {
            answered = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(answered, "/healthz does not answer after the idle connections");
    drop_scan(&good[1], &root.join("ingest"), "after.obj");
    daemon.wait_state("done", "after.obj", LONG);
    assert!(daemon.alive());
    let (code, stderr, _) = daemon.stop();
    assert_eq!(code, Some(0), "{stderr}");
}

#[test]
fn a_model_replaced_damaged_or_truncated_underneath_never_crashes_and_a_good_one_is_switched_to() {
    let d = tempfile::tempdir().unwrap();
    let (model_a, good) = model_and_scans(d.path(), 3);
    let model_b = d.path().join("b.rsm");
    ok(&[
        "-q",
        "train",
        "--dataset",
        s(&d.path().join("faces")),
        "--out",
        s(&model_b),
        "--patches",
        "10",
    ]);
    let hash = |p: &Path| rigsynth::model::load_model(p, true).unwrap().info.content_hash;
    let (hash_a, hash_b) = (hash(&model_a), hash(&model_b));
    assert_ne!(hash_a, hash_b);
    let in_use = d.path().join("in-use.rsm");
    std::fs::copy(&model_a, &in_use).unwrap();
    let root = d.path().join("root");
    let ingest = root.join("ingest");

    // A damaged model is refused at start.
    let mut flipped = std::fs::read(&model_b).unwrap();
    let k = flipped.len() - 64;
    flipped[k] ^= 0x10;
    let damaged = d.path().join("damaged.rsm");
    std::fs::write(&damaged, &flipped).unwrap();
    let run = rigsynth(&[
        "watch",
        "--root",
        s(&root),
        "--model",
        s(&damaged),
        "--listen",
        "off",
        "--exit-when-idle",
    ]);
    assert_eq!(run.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&run.stderr).contains("content hash mismatch"),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let mut daemon = Daemon::start(&args(s(&root), s(&in_use), "models"));
    drop_scan(&good[0], &ingest, "one.obj");
    daemon.wait_state("done", "one.obj", LONG);
    assert_eq!(manifest(&root, "one")["model"]["hash"], hash_a.as_str());
    // Copied over in place (same inode, as cp does): a damaged file is refused, the model in
    // use (in memory) stays.
    std::fs::write(&in_use, &flipped).unwrap();
    let refused = daemon.wait_state("model_refused", "in-use.rsm", LONG);
    assert!(refused["error"].as_str().unwrap().contains("content hash mismatch"), "{refused}");
    drop_scan(&good[1], &ingest, "two.obj");
    daemon.wait_state("done", "two.obj", LONG);
    assert_eq!(
        manifest(&root, "two")["model"]["hash"],
        hash_a.as_str(),
        "the damaged model was not used"
    );
    // Truncated underneath: no SIGBUS, refused.
    std::fs::OpenOptions::new().write(true).open(&in_use).unwrap().set_len(100).unwrap();
    daemon.wait_state("model_refused", "in-use.rsm", LONG);
    assert!(daemon.alive());
    // A good new model: verified, switched to between jobs, logged.
    std::fs::write(&in_use, std::fs::read(&model_b).unwrap()).unwrap();
    let reloaded = daemon.wait_state("model_reloaded", "in-use.rsm", LONG);
    assert_eq!(reloaded["to"], format!("rsm-{}", &hash_b[..12]), "{reloaded}");
    drop_scan(&good[2], &ingest, "three.obj");
    daemon.wait_state("done", "three.obj", LONG);
    assert_eq!(
        manifest(&root, "three")["model"]["hash"],
        hash_b.as_str(),
        "the manifest names the model used"
    );
    for c in ["one", "two", "three"] {
        verify_cache(&root.join("out").join(c)).unwrap();
    }
    let (code, stderr, _) = daemon.stop();
    assert_eq!(code, Some(0), "{stderr}");
}

#[test]
fn kill_9_during_the_export_leaves_no_temporary_after_the_restart() {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 4);
    let root = d.path().join("root");
    let ingest = root.join("ingest");
    std::fs::create_dir_all(&ingest).unwrap();
    for g in &good {
        std::fs::copy(g, ingest.join(g.file_name().unwrap())).unwrap();
    }
    let base = [
        "watch",
        "--root",
        s(&root),
        "--model",
        s(&model),
        "--formats",
        "glb,usda,exr,obj",
        "--poll-ms",
        "20",
        "--stable-ms",
        "50",
        "--listen",
        "off",
        "--node",
        "k9",
    ];
    let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args(base)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let killed = child.id();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    loop {
        let line = lines.next().expect("daemon output").unwrap();
        if line.starts_with("stage") && line.ends_with("export") {
            break;
        }
    }
    // Let the export start writing its temporary folder, then kill.
    std::thread::sleep(Duration::from_millis(30));
    child.kill().unwrap();
    child.wait().unwrap();
    let leftover: Vec<String> = names(&root.join("out")).into_iter().filter(|n| n.starts_with('.')).collect();
    eprintln!("left by the kill: {leftover:?}");
    // Whatever the kill left, plus the temporaries a killed writer leaves elsewhere.
    std::fs::create_dir_all(root.join("out").join(format!(".planted.tmp-{killed}"))).unwrap();
    std::fs::write(root.join("out").join(format!(".planted.tmp-{killed}")).join("planted.glb"), b"half").unwrap();
    std::fs::write(root.join("failed").join(format!(".x.obj.error.json.tmp-{killed}")), b"{").unwrap();
    std::fs::write(root.join("journal").join(format!(".k9.json.tmp-{killed}")), b"{").unwrap();
    // Another process's temporary (not this node's): left alone.
    let mut other = Command::new("true").spawn().unwrap();
    let foreign = format!(".foreign.tmp-{}", other.id());
    other.wait().unwrap();
    std::fs::create_dir_all(root.join("out").join(&foreign)).unwrap();
    let again = rigsynth(&[&base[..], &["--exit-when-idle"]].concat());
    let stdout = String::from_utf8_lossy(&again.stdout).into_owned();
    assert!(again.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&again.stderr));
    assert!(
        stdout.contains("swept") && stdout.contains(&format!(".planted.tmp-{killed}")),
        "{stdout}"
    );
    let want: Vec<String> = (0..good.len()).map(|i| format!("id{i:03}")).collect();
    let mut expect_out = vec![foreign.clone()];
    expect_out.extend(want.iter().cloned());
    assert_eq!(
        names(&root.join("out")),
        expect_out,
        "only the foreign temporary is left:\n{stdout}"
    );
    for c in &want {
        verify_cache(&root.join("out").join(c)).unwrap();
    }
    std::fs::remove_dir(root.join("out").join(&foreign)).unwrap();
    no_temporaries(&root);
    assert_eq!(names(&root.join("done")).len(), good.len());
    let journal: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("journal/k9.json")).unwrap()).unwrap();
    assert!(journal.get("earlier_pids").is_none(), "swept pids are forgotten: {journal}");
}

/// A small tmpfs mounted at `dir` for the life of the guard.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(dir).unwrap();
        run_ok("mount", &["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs", s(dir)]).then(|| Tmpfs(dir.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = run_ok("umount", &["-l", s(&self.0)]);
    }
}

#[test]
fn a_full_disk_fails_the_scan_with_the_reason_leaves_nothing_partial_and_the_daemon_goes_on() {
    use std::io::Write;
    if !is_root() {
        eprintln!("skipped: mounting a tmpfs as out/ needs root");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 2);
    let root = d.path().join("root");
    let Some(_mount) = Tmpfs::mount(&root.join("out"), "4m") else {
        eprintln!("skipped: mount -t tmpfs is not permitted here");
        return;
    };
    let mut daemon = Daemon::start(&args(s(&root), s(&model), "full"));
    // Fill the disk but a few KiB.
    let filler = root.join("out").join("filler");
    let mut f = std::fs::File::create(&filler).unwrap();
    let block = vec![7u8; 4096];
    while f.write_all(&block).and_then(|()| f.sync_all()).is_ok() {}
    let len = f.metadata().unwrap().len();
    f.set_len(len.saturating_sub(12 * 1024)).unwrap();
    drop(f);
    drop_scan(&good[0], &root.join("ingest"), "big.obj");
    daemon.wait_state("failed", "big.obj", LONG);
    let r = report(&root.join("failed"), "big.obj");
    assert_eq!(r["stage"], "export", "{r}");
    assert!(r["error"].as_str().unwrap().contains("No space left on device"), "{r}");
    assert_eq!(names(&root.join("out")), ["filler"], "nothing partial in out/");
    no_temporaries(&root);
    // Space again: the next scan is processed.
    std::fs::remove_file(&filler).unwrap();
    drop_scan(&good[1], &root.join("ingest"), "next.obj");
    daemon.wait_state("done", "next.obj", LONG);
    verify_cache(&root.join("out").join("next")).unwrap();
    let (code, stderr, _) = daemon.stop();
    assert_eq!(code, Some(0), "{stderr}");
}

/// `chattr +i` on `dir` for the life of the guard (root, on a file system with attributes).
struct Immutable(PathBuf);

impl Immutable {
    fn set(dir: &Path) -> Option<Immutable> {
        run_ok("chattr", &["+i", s(dir)]).then(|| Immutable(dir.to_path_buf()))
    }
}

impl Drop for Immutable {
    fn drop(&mut self) {
        let _ = run_ok("chattr", &["-i", s(&self.0)]);
    }
}

#[test]
fn read_only_and_vanished_folders_and_a_scan_deleted_after_its_claim_never_stop_the_daemon() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 3);
    let root = d.path().join("root");
    let ingest = root.join("ingest");
    let mut daemon = Daemon::start(&args(s(&root), s(&model), "faults"));

    // Vanished folders of the root are recreated; the next scan goes through.
    for dir in ["processing", "done", "failed", "out"] {
        std::fs::remove_dir_all(root.join(dir)).unwrap();
    }
    drop_scan(&good[0], &ingest, "after-rm.obj");
    daemon.wait_state("done", "after-rm.obj", LONG);

    // A scan deleted from processing/ after its claim: logged as vanished, journal cleaned.
    // (Six scans queue behind one worker per stage; the last is deleted while it waits.)
    for i in 0..6 {
        drop_scan(&good[i % good.len()], &ingest, &format!("q{i}.obj"));
    }
    daemon.wait_state("claimed", "q5.obj", LONG);
    let _ = std::fs::remove_file(root.join("processing").join("q5.obj"));
    daemon.wait_state("vanished", "q5.obj", LONG);
    for i in 0..5 {
        daemon.wait_state("done", &format!("q{i}.obj"), LONG);
    }
    let journal: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("journal/faults.json")).unwrap()).unwrap();
    assert!(journal["jobs"].as_object().unwrap().is_empty(), "{journal}");
    assert!(
        !names(&root.join("failed")).iter().any(|n| n.starts_with("q5")),
        "{:?}",
        names(&root.join("failed"))
    );

    if !is_root() {
        eprintln!("skipped the read-only part: chattr needs root");
    } else if let Some(guard) = Immutable::set(&root.join("processing")) {
        // processing/ read-only: the scan cannot be claimed; it stays in ingest/, logged.
        drop_scan(&good[1], &ingest, "ro-processing.obj");
        let blocked = daemon.wait_state("blocked", "ro-processing.obj", LONG);
        assert!(blocked["error"].as_str().unwrap().contains("Operation not permitted"), "{blocked}");
        assert!(ingest.join("ro-processing.obj").exists());
        drop(guard);
        daemon.wait_state("done", "ro-processing.obj", LONG);

        // out/ read-only: the scan fails at the export with the reason.
        let guard = Immutable::set(&root.join("out")).unwrap();
        drop_scan(&good[2], &ingest, "ro-out.obj");
        daemon.wait_state("failed", "ro-out.obj", LONG);
        drop(guard);
        let r = report(&root.join("failed"), "ro-out.obj");
        assert_eq!(r["stage"], "export", "{r}");
        assert!(r["error"].as_str().unwrap().contains("Operation not permitted"), "{r}");

        // The ingest folder read-only: linked but not removable, so undone; stays, logged.
        let scan = drop_scan(&good[0], &ingest, "ro-ingest.obj");
        let guard = Immutable::set(&ingest).unwrap();
        let blocked = daemon.wait_state("blocked", "ro-ingest.obj", LONG);
        assert!(
            blocked["error"].as_str().unwrap().contains("cannot remove the claimed scan"),
            "{blocked}"
        );
        assert!(
            scan.exists() && !root.join("processing/ro-ingest.obj").exists(),
            "in exactly one folder"
        );
        drop(guard);
        daemon.wait_state("done", "ro-ingest.obj", LONG);
    } else {
        eprintln!("skipped the read-only part: chattr +i is not supported on this file system");
    }
    drop_scan(&good[1], &ingest, "last.obj");
    daemon.wait_state("done", "last.obj", LONG);
    no_temporaries(&root);
    let (code, stderr, _) = daemon.stop();
    assert_eq!(code, Some(0), "{stderr}");
}
