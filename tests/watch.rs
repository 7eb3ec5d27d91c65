//! `rigsynth watch` on a temporary root: scans dropped into ingest/ become caches, bad ones go
//! to failed/ with an error report, half-written files wait, SIGTERM exits cleanly.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::cli::{junk, model_and_scans, nan_copy, rigsynth, s};
use rigsynth::cache::manifest::verify_cache;

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn dropped_scans_become_caches_and_bad_ones_fail_with_a_report() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 3);
    let root = d.path().join("root");
    let ingest = root.join("ingest");
    std::fs::create_dir_all(&ingest).unwrap();
    for g in &good {
        std::fs::copy(g, ingest.join(g.file_name().unwrap())).unwrap();
    }
    junk(&ingest.join("junk.obj"));
    nan_copy(&good[0], &ingest.join("nan.obj"));
    std::fs::write(ingest.join("late.obj.part"), b"still uploading").unwrap();
    // A scan left in processing/ by a killed run is finished.
    std::fs::create_dir_all(root.join("processing")).unwrap();
    std::fs::copy(&good[1], root.join("processing").join("crashed.obj")).unwrap();

    let run = rigsynth(&["watch", "--root", s(&root), "--model", s(&model), "--formats", "glb", "--exit-when-idle", "--poll-ms", "50", "--stable-ms", "200", "--listen", "off"]);
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("stopped: 4 done, 2 failed"), "{stdout}\n{stderr}");
    assert!(stdout.contains("crashed.obj (left in processing by an earlier run)"), "{stdout}");

    assert_eq!(names(&root.join("ingest")), ["late.obj.part"]);
    assert!(names(&root.join("processing")).is_empty());
    assert_eq!(names(&root.join("done")), ["crashed.obj", "id000.obj", "id001.obj", "id002.obj"]);
    assert_eq!(names(&root.join("failed")), ["junk.obj", "junk.obj.error.json", "nan.obj", "nan.obj.error.json"]);
    assert_eq!(names(&root.join("out")), ["crashed", "id000", "id001", "id002"]);
    for c in names(&root.join("out")) {
        verify_cache(&root.join("out").join(&c)).unwrap();
    }
    for bad in ["junk.obj", "nan.obj"] {
        let report: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("failed").join(format!("{bad}.error.json"))).unwrap()).unwrap();
        assert_eq!(report["format"], "rigsynth.error/1");
        assert_eq!(report["scan"], bad);
        assert!(["read", "register"].contains(&report["stage"].as_str().unwrap()), "{report}");
        assert!(report["error"].as_str().unwrap().contains(bad), "{report}");
        assert_eq!(report["rigsynth_version"], env!("CARGO_PKG_VERSION"));
        assert!(report["time"].as_str().unwrap().ends_with('Z'), "{report}");
        assert!(stderr.contains(bad), "{stderr}");
    }
}

#[test]
fn sigterm_stops_the_daemon_with_exit_0_and_a_growing_file_waits() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 2);
    let root = d.path().join("root");
    let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args(["watch", "--root", s(&root), "--model", s(&model), "--formats", "glb", "--poll-ms", "50", "--stable-ms", "1500", "--listen", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Write a scan slowly: it must not be claimed before it is complete.
    let text = std::fs::read(&good[0]).unwrap();
    let ingest = root.join("ingest");
    let t0 = Instant::now();
    while !ingest.is_dir() {
        assert!(t0.elapsed() < Duration::from_secs(30), "daemon did not create the root");
        std::thread::sleep(Duration::from_millis(20));
    }
    let slow = ingest.join("slow.obj");
    let chunk = text.len().div_ceil(6);
    for (i, part) in text.chunks(chunk).enumerate() {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&slow).unwrap();
        f.write_all(part).unwrap();
        drop(f);
        assert!(i == 0 || slow.exists(), "claimed while being written");
        std::thread::sleep(Duration::from_millis(300));
    }
    let cache = root.join("out").join("slow");
    let t0 = Instant::now();
    while !root.join("done").join("slow.obj").exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "slow.obj was not processed");
        std::thread::sleep(Duration::from_millis(50));
    }
    verify_cache(&cache).unwrap();

    let kill = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "no exit after SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    };
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(status.code(), Some(0), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("stopped: 1 done, 0 failed"), "{stdout}");
}

#[test]
fn two_daemons_on_one_root_never_process_a_scan_twice() {
    use std::io::BufRead;
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 6);
    let root = d.path().join("root");
    let spawn = |node: &str| {
        let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
            .args(["watch", "--root", s(&root), "--model", s(&model), "--formats", "glb", "--workers", "1", "--poll-ms", "20", "--stable-ms", "100", "--listen", "off", "--node", node])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        let reader = std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let line = line.unwrap();
                let _ = tx.send(line.clone());
            }
        });
        (child, rx, reader)
    };
    let (mut a, a_rx, a_reader) = spawn("node-a");
    let (mut b, b_rx, b_reader) = spawn("node-b");
    let mut lines: [Vec<String>; 2] = [Vec::new(), Vec::new()];
    for (i, rx) in [&a_rx, &b_rx].into_iter().enumerate() {
        let first = rx.recv_timeout(Duration::from_secs(30)).expect("daemon started");
        assert!(first.starts_with("watching"), "{first}");
        lines[i].push(first);
    }
    std::thread::sleep(Duration::from_millis(200));
    // Drop the scans by rename so each appears complete.
    let ingest = root.join("ingest");
    for g in &good {
        let tmp = ingest.join(format!("{}.part", g.file_name().unwrap().to_string_lossy()));
        std::fs::copy(g, &tmp).unwrap();
        std::fs::rename(&tmp, ingest.join(g.file_name().unwrap())).unwrap();
    }
    let t0 = Instant::now();
    while names(&root.join("done")).len() < good.len() {
        assert!(t0.elapsed() < Duration::from_secs(120), "not all scans done: {:?}", names(&root.join("done")));
        std::thread::sleep(Duration::from_millis(50));
    }
    for child in [&a, &b] {
        assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    }
    assert_eq!(a.wait().unwrap().code(), Some(0));
    assert_eq!(b.wait().unwrap().code(), Some(0));
    a_reader.join().unwrap();
    b_reader.join().unwrap();
    lines[0].extend(a_rx.try_iter());
    lines[1].extend(b_rx.try_iter());
    let claimed = |l: &Vec<String>| -> Vec<String> {
        l.iter().filter(|x| x.starts_with("claimed")).map(|x| Path::new(x.split_whitespace().nth(1).unwrap()).file_name().unwrap().to_string_lossy().into_owned()).collect()
    };
    let mut all: Vec<String> = claimed(&lines[0]).into_iter().chain(claimed(&lines[1])).collect();
    all.sort();
    let want: Vec<String> = (0..good.len()).map(|i| format!("id{i:03}.obj")).collect();
    assert_eq!(all, want, "each scan claimed exactly once:\n{lines:#?}");
    assert_eq!(names(&root.join("done")), want);
    assert_eq!(names(&root.join("out")).len(), good.len());
    assert!(names(&root.join("processing")).is_empty() && names(&root.join("failed")).is_empty());
}

#[test]
fn kill_9_then_restart_gives_every_scan_exactly_one_cache() {
    use std::io::BufRead;
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 5);
    let root = d.path().join("root");
    let ingest = root.join("ingest");
    std::fs::create_dir_all(&ingest).unwrap();
    for g in &good {
        std::fs::copy(g, ingest.join(g.file_name().unwrap())).unwrap();
    }
    let args = ["watch", "--root", s(&root), "--model", s(&model), "--formats", "glb,usda", "--workers", "2", "--poll-ms", "20", "--stable-ms", "50", "--listen", "off"];
    let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth")).args(args).stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap();
    // Kill as soon as the first scan is claimed: scans are in flight.
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    loop {
        let line = lines.next().expect("daemon output").unwrap();
        if line.starts_with("claimed") {
            break;
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let again = rigsynth(&[&args[..], &["--exit-when-idle"]].concat());
    let stdout = String::from_utf8_lossy(&again.stdout).into_owned();
    assert!(again.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&again.stderr));
    let want: Vec<String> = (0..good.len()).map(|i| format!("id{i:03}")).collect();
    // A write cut by the kill may leave a dotted temporary (`.id001.tmp-<pid>`), never a cache.
    let out: Vec<String> = names(&root.join("out")).into_iter().filter(|n| !n.starts_with('.')).collect();
    assert_eq!(out, want, "one cache per scan:\n{stdout}");
    for c in &out {
        verify_cache(&root.join("out").join(c)).unwrap();
    }
    let done: Vec<String> = want.iter().map(|n| format!("{n}.obj")).collect();
    assert_eq!(names(&root.join("done")), done);
    assert!(names(&root.join("processing")).is_empty() && names(&root.join("ingest")).is_empty() && names(&root.join("failed")).is_empty());
}
