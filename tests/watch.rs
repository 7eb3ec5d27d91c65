//! `rigsynth watch` on a temporary root: scans dropped into ingest/ become caches, bad ones go
//! to failed/ with an error report, half-written files wait, SIGTERM exits cleanly.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::cli::{junk, model_and_scans, nan_copy, rigsynth, s};
use rigsynth::cache::manifest::verify_cache;

/// Starts `rigsynth ARGS` with its stdout lines forwarded to a channel as they come.
fn spawn_daemon(args: &[&str]) -> (std::process::Child, std::sync::mpsc::Receiver<String>, std::thread::JoinHandle<()>) {
    use std::io::BufRead;
    let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines() {
            let _ = tx.send(line.unwrap());
        }
    });
    (child, rx, reader)
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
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

    let run = rigsynth(&[
        "watch",
        "--root",
        s(&root),
        "--model",
        s(&model),
        "--formats",
        "glb",
        "--exit-when-idle",
        "--poll-ms",
        "50",
        "--stable-ms",
        "200",
        "--listen",
        "off",
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("stopped: 4 done, 2 failed"), "{stdout}\n{stderr}");
    assert!(stdout.contains("crashed.obj (left in processing by an earlier run)"), "{stdout}");

    assert_eq!(names(&root.join("ingest")), ["late.obj.part"]);
    assert!(names(&root.join("processing")).is_empty());
    assert_eq!(names(&root.join("done")), ["crashed.obj", "id000.obj", "id001.obj", "id002.obj"]);
    assert_eq!(
        names(&root.join("failed")),
        ["junk.obj", "junk.obj.error.json", "nan.obj", "nan.obj.error.json"]
    );
    assert_eq!(names(&root.join("out")), ["crashed", "id000", "id001", "id002"]);
    for c in names(&root.join("out")) {
        verify_cache(&root.join("out").join(&c)).unwrap();
    }
    for bad in ["junk.obj", "nan.obj"] {
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(root.join("failed").join(format!("{bad}.error.json"))).unwrap()).unwrap();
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
        .args([
            "watch",
            "--root",
            s(&root),
            "--model",
            s(&model),
            "--formats",
            "glb",
            "--poll-ms",
            "50",
            "--stable-ms",
            "1500",
            "--listen",
            "127.0.0.1:0",
        ])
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
    // Eight pieces 450 ms apart: over three seconds of writing.
    let chunk = text.len().div_ceil(8);
    for (i, part) in text.chunks(chunk).enumerate() {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&slow).unwrap();
        f.write_all(part).unwrap();
        drop(f);
        assert!(i == 0 || slow.exists(), "claimed while being written");
        std::thread::sleep(Duration::from_millis(450));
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
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 6);
    let root = d.path().join("root");
    let spawn = |node: &str| {
        spawn_daemon(&[
            "watch",
            "--root",
            s(&root),
            "--model",
            s(&model),
            "--formats",
            "glb",
            "--workers",
            "1",
            "--poll-ms",
            "20",
            "--stable-ms",
            "100",
            "--listen",
            "off",
            "--node",
            node,
        ])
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
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "not all scans done: {:?}",
            names(&root.join("done"))
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    for child in [&a, &b] {
        assert!(Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap()
            .success());
    }
    assert_eq!(a.wait().unwrap().code(), Some(0));
    assert_eq!(b.wait().unwrap().code(), Some(0));
    a_reader.join().unwrap();
    b_reader.join().unwrap();
    lines[0].extend(a_rx.try_iter());
    lines[1].extend(b_rx.try_iter());
    let claimed = |l: &Vec<String>| -> Vec<String> {
        l.iter()
            .filter(|x| x.starts_with("claimed"))
            .map(|x| {
                Path::new(x.split_whitespace().nth(1).unwrap())
                    .file_name()
                    .unwrap()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect()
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
    // Kill at several moments: right after a claim, inside the solves, inside the export, right
    // after a scan is done.
    for (k, moment) in ["claimed", "stage    ", "local_identity", "export", "done"].into_iter().enumerate() {
        let root = d.path().join(format!("root{k}"));
        let ingest = root.join("ingest");
        std::fs::create_dir_all(&ingest).unwrap();
        for g in &good {
            std::fs::copy(g, ingest.join(g.file_name().unwrap())).unwrap();
        }
        let args = [
            "watch",
            "--root",
            s(&root),
            "--model",
            s(&model),
            "--formats",
            "glb,usda",
            "--workers",
            "2",
            "--poll-ms",
            "20",
            "--stable-ms",
            "50",
            "--listen",
            "off",
        ];
        let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
        loop {
            let line = lines.next().expect("daemon output").unwrap();
            if line.starts_with(moment) || (moment != "claimed" && moment != "done" && line.starts_with("stage") && line.ends_with(moment))
            {
                break;
            }
        }
        child.kill().unwrap();
        child.wait().unwrap();
        let again = rigsynth(&[&args[..], &["--exit-when-idle"]].concat());
        let stdout = String::from_utf8_lossy(&again.stdout).into_owned();
        assert!(
            again.status.success(),
            "{moment}: {stdout}\n{}",
            String::from_utf8_lossy(&again.stderr)
        );
        let want: Vec<String> = (0..good.len()).map(|i| format!("id{i:03}")).collect();
        // A write cut by the kill may leave a dotted temporary (`.id001.tmp-<pid>`), never a
        // cache; the restart sweeps it.
        let out: Vec<String> = names(&root.join("out"));
        assert_eq!(out, want, "{moment}: one cache per scan, no temporary left:\n{stdout}");
        for c in &out {
            verify_cache(&root.join("out").join(c)).unwrap();
        }
        let done: Vec<String> = want.iter().map(|n| format!("{n}.obj")).collect();
        assert_eq!(names(&root.join("done")), done, "{moment}");
        assert!(
            names(&root.join("processing")).is_empty() && names(&root.join("ingest")).is_empty() && names(&root.join("failed")).is_empty(),
            "{moment}"
        );
    }
}

/// `GET path` on the status endpoint: (status code, body).
fn http_get(addr: &str, path: &str) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let code = text.split_whitespace().nth(1).unwrap().parse().unwrap();
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (code, body)
}

/// Where the Python checks pick up the daemon's files (metrics, journal, reports).
fn python_out(name: &str) -> Option<std::path::PathBuf> {
    let d = std::path::PathBuf::from(std::env::var("RIGSYNTH_CACHE_TEST_OUT").ok()?)
        .join("daemon")
        .join(name);
    std::fs::create_dir_all(&d).unwrap();
    Some(d)
}

#[test]
fn twenty_scans_two_ingest_folders_sidecars_json_logs_and_the_status_endpoint() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 4);
    let root = d.path().join("root");
    let config = d.path().join("watch.toml");
    std::fs::write(
        &config,
        format!(
            "root = {:?}\nmodel = {:?}\nlisten = \"127.0.0.1:0\"\nnode = \"t20\"\npoll_ms = 50\nstable_ms = 300\n\n[workers]\nlocal_expression = 2\n\n[job]\nformats = [\"glb\"]\n\n[[ingest]]\npath = \"ingest\"\n\n[[ingest]]\npath = \"preview\"\nmethod = \"transfer\"\nformats = [\"glb\", \"usda\"]\n",
            s(&root),
            s(&model)
        ),
    )
    .unwrap();
    let ingest = root.join("ingest");
    let preview = root.join("preview");
    std::fs::create_dir_all(&ingest).unwrap();
    std::fs::create_dir_all(&preview).unwrap();
    // 16 good scans (12 in ingest/, 4 in preview/), 4 bad ones.
    for i in 0..16 {
        let dir = if i < 12 { &ingest } else { &preview };
        std::fs::copy(&good[i % good.len()], dir.join(format!("scan{i:02}.obj"))).unwrap();
    }
    // A job sidecar: only jawOpen, as usda.
    let expressions: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("faces").join("dataset.json")).unwrap()).unwrap();
    let one = expressions["expressions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap())
        .find(|e| *e != "neutral")
        .unwrap()
        .to_string();
    std::fs::write(
        ingest.join("scan03.obj.job.json"),
        format!(r#"{{"format": "rigsynth.job/1", "expressions": ["{one}"], "formats": ["usda"]}}"#),
    )
    .unwrap();
    junk(&ingest.join("bad-junk.obj"));
    nan_copy(&good[0], &ingest.join("bad-nan.obj"));
    std::fs::copy(&good[1], ingest.join("bad-sidecar.obj")).unwrap();
    std::fs::write(
        ingest.join("bad-sidecar.obj.job.json"),
        br#"{"format": "rigsynth.job/1", "formats": ["fbx"]}"#,
    )
    .unwrap();
    std::fs::copy(&good[2], ingest.join("bad-escape.obj")).unwrap();
    let secret = d.path().join("secret.json");
    std::fs::write(&secret, br#"{"format": "rigsynth.job/1"}"#).unwrap();
    std::os::unix::fs::symlink(&secret, ingest.join("bad-escape.obj.job.json")).unwrap();

    let (mut child, rx, reader) = spawn_daemon(&["--log-format", "json", "watch", "--config", s(&config)]);
    let first: serde_json::Value = serde_json::from_str(&rx.recv_timeout(Duration::from_secs(30)).unwrap()).unwrap();
    assert_eq!(first["state"], "watching", "{first}");
    let addr = first["status"].as_str().unwrap().trim_start_matches("http://").to_string();
    assert_eq!(http_get(&addr, "/healthz"), (200, "ok\n".to_string()));
    assert_eq!(http_get(&addr, "/nope").0, 404);
    // Backpressure: never more claimed than the pipeline holds (2 per worker and stage: 14).
    let mut most_claimed = 0;
    let t0 = Instant::now();
    while names(&root.join("done")).iter().filter(|n| n.ends_with(".obj")).count()
        + names(&root.join("failed")).iter().filter(|n| n.ends_with(".obj")).count()
        < 20
    {
        assert!(
            t0.elapsed() < Duration::from_secs(240),
            "not finished: done {:?} failed {:?}",
            names(&root.join("done")),
            names(&root.join("failed"))
        );
        most_claimed = most_claimed.max(names(&root.join("processing")).iter().filter(|n| n.ends_with(".obj")).count());
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(most_claimed <= 14, "{most_claimed} claimed at once");
    // The status follows the file moves by a moment.
    let t0 = Instant::now();
    let metrics = loop {
        let (code, metrics) = http_get(&addr, "/metrics");
        assert_eq!(code, 200);
        if metrics.contains("rigsynth_jobs_finished_total{state=\"done\"} 16") || t0.elapsed() > Duration::from_secs(10) {
            break metrics;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let (code, jobs) = http_get(&addr, "/jobs");
    assert_eq!(code, 200);
    let jobs: serde_json::Value = serde_json::from_str(&jobs).unwrap();
    // The review page at / (issue 17): the queue with every job's state, the failed scans with
    // their reasons, and each cache.
    let (code, page) = http_get(&addr, "/");
    assert_eq!(code, 200);
    assert!(page.contains("<h2>Queue</h2>") && page.contains("bad-junk.obj"), "{page}");
    assert!(
        page.matches("<td>failed</td>").count() >= 4,
        "the failed jobs with their state: {page}"
    );
    for cache in names(&root.join("out")).iter().filter(|n| !n.starts_with('.')) {
        assert!(page.contains(&format!("data-cache=\"{cache}\"")), "{cache} not on the page");
    }
    assert_eq!(http_get(&addr, "/files/scan00/../../secret.json").0, 404);
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    assert_eq!(child.wait().unwrap().code(), Some(0));
    reader.join().unwrap();
    let lines: Vec<serde_json::Value> = rx
        .try_iter()
        .map(|l| serde_json::from_str(&l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    let last = lines.last().unwrap();
    assert_eq!(last["state"], "stopped");
    assert_eq!((last["done"].as_u64(), last["failed"].as_u64()), (Some(16), Some(4)), "{last}");

    // Every good scan: exactly one complete cache; every bad one: failed/ with a reason.
    let want: Vec<String> = (0..16).map(|i| format!("scan{i:02}")).collect();
    assert_eq!(names(&root.join("out")), want);
    for c in &want {
        verify_cache(&root.join("out").join(c)).unwrap();
    }
    assert!(names(&root.join("processing")).is_empty() && names(&ingest).is_empty() && names(&preview).is_empty());
    for bad in ["bad-junk", "bad-nan", "bad-sidecar", "bad-escape"] {
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(root.join("failed").join(format!("{bad}.obj.error.json"))).unwrap()).unwrap();
        let error = report["error"].as_str().unwrap();
        let why = match bad {
            "bad-sidecar" => "fbx",
            "bad-escape" => "outside the root",
            "bad-nan" => "NaN",
            _ => "not a valid OBJ",
        };
        assert!(error.contains(why), "{bad}: {report}");
        assert!(
            lines.iter().any(|l| l["state"] == "failed"
                && l["scan"].as_str().unwrap().ends_with(&format!("{bad}.obj"))
                && l["error"].as_str().unwrap().contains(why)),
            "{bad}"
        );
    }
    // The sidecars travelled with their scans.
    assert!(root.join("done").join("scan03.obj.job.json").exists());
    assert!(root.join("failed").join("bad-sidecar.obj.job.json").exists());
    // Per-folder and per-scan options.
    let manifest = |c: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(root.join("out").join(c).join("manifest.json")).unwrap()).unwrap()
    };
    let m3 = manifest("scan03");
    assert_eq!(m3["expressions"].as_array().unwrap().len(), 1, "{m3}");
    assert!(root.join("out/scan03/scan03.usda").exists() && !root.join("out/scan03/scan03.glb").exists());
    assert!(root.join("out/scan00/scan00.glb").exists() && !root.join("out/scan00/scan00.usda").exists());
    assert_eq!(manifest("scan13")["method"], "transfer");
    assert!(root.join("out/scan13/scan13.usda").exists());
    // One log line per state change, naming the scan.
    for i in 0..16 {
        let scan = format!("scan{i:02}.obj");
        let states: Vec<&str> = lines
            .iter()
            .filter(|l| l["scan"].as_str().is_some_and(|p| p.ends_with(&scan)))
            .map(|l| l["state"].as_str().unwrap())
            .collect();
        assert_eq!(states.first(), Some(&"claimed"), "{scan}: {states:?}");
        assert_eq!(states.last(), Some(&"done"), "{scan}: {states:?}");
        assert_eq!(
            states.iter().filter(|s| **s == "running").count(),
            6,
            "{scan}: a line per stage: {states:?}"
        );
    }
    // The status endpoint: every job, Prometheus text.
    assert_eq!(jobs["jobs"].as_array().unwrap().len(), 20, "{jobs}");
    for needle in [
        "rigsynth_jobs_finished_total{state=\"done\"} 16",
        "rigsynth_jobs_finished_total{state=\"failed\"} 4",
        "rigsynth_stage_seconds_bucket{",
        "rigsynth_stage_queue_depth{stage=\"export\"} 0",
        "# EOF",
    ] {
        assert!(metrics.contains(needle), "{needle} not in\n{metrics}");
    }
    for line in metrics.lines().filter(|l| !l.starts_with('#')) {
        let (name, value) = line.rsplit_once(' ').unwrap_or_else(|| panic!("bad line {line:?}"));
        assert!(value.parse::<f64>().is_ok(), "{line}");
        assert!(name.starts_with("rigsynth_"), "{line}");
    }
    if let Some(py) = python_out("twenty") {
        std::fs::write(py.join("metrics.txt"), &metrics).unwrap();
        std::fs::write(py.join("jobs.json"), jobs.to_string()).unwrap();
        std::fs::copy(&config, py.join("watch.toml")).unwrap();
        std::fs::copy(root.join("journal").join("t20.json"), py.join("journal.json")).unwrap();
        std::fs::copy(root.join("done").join("scan03.obj.job.json"), py.join("scan03.job.json")).unwrap();
        for bad in ["bad-junk", "bad-nan", "bad-sidecar", "bad-escape"] {
            std::fs::copy(
                root.join("failed").join(format!("{bad}.obj.error.json")),
                py.join(format!("{bad}.obj.error.json")),
            )
            .unwrap();
        }
    }
}

#[test]
fn a_restart_leaves_a_live_peers_scans_alone_and_takes_over_a_dead_ones() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 2);
    let root = d.path().join("root");
    for sub in ["processing", "journal", "ingest"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    std::fs::copy(&good[0], root.join("processing").join("alive.obj")).unwrap();
    std::fs::copy(&good[1], root.join("processing").join("dead.obj")).unwrap();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    let journal = |node: &str, scan: &str, heartbeat: u64| {
        let j = serde_json::json!({
            "format": "rigsynth.journal/1", "node": node, "pid": 1, "rigsynth_version": "0.1.0", "heartbeat": heartbeat,
            "jobs": {scan: {"state": "running", "stage": "local_expression", "origin": "ingest", "attempts": 1, "claimed": "2026-12-14T00:00:00Z", "updated": "2026-12-14T00:00:00Z"}}
        });
        std::fs::write(root.join("journal").join(format!("{node}.json")), j.to_string()).unwrap();
    };
    journal("peer-alive", "alive.obj", now + 3600);
    journal("peer-dead", "dead.obj", now - 3600);
    let run = rigsynth(&[
        "watch",
        "--root",
        s(&root),
        "--model",
        s(&model),
        "--formats",
        "glb",
        "--exit-when-idle",
        "--poll-ms",
        "20",
        "--stable-ms",
        "50",
        "--listen",
        "off",
        "--node",
        "me",
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(run.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("takeover") && stdout.contains("peer-dead"), "{stdout}");
    assert_eq!(
        names(&root.join("processing")),
        ["alive.obj"],
        "a live peer's scan is left alone:\n{stdout}"
    );
    assert_eq!(names(&root.join("done")), ["dead.obj"]);
    assert_eq!(names(&root.join("out")), ["dead"]);
    let mine: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("journal").join("me.json")).unwrap()).unwrap();
    assert_eq!(mine["format"], "rigsynth.journal/1");
    assert!(mine["jobs"].as_object().unwrap().is_empty(), "{mine}");
    // A second daemon under the same node name is refused.
    let lock = std::fs::File::options()
        .write(true)
        .open(root.join("journal").join("me.lock"))
        .unwrap();
    lock.lock().unwrap();
    let twin = rigsynth(&[
        "watch",
        "--root",
        s(&root),
        "--model",
        s(&model),
        "--exit-when-idle",
        "--listen",
        "off",
        "--node",
        "me",
    ]);
    assert_eq!(twin.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&twin.stderr).contains("another daemon with node name \"me\""),
        "{}",
        String::from_utf8_lossy(&twin.stderr)
    );
}

#[test]
fn file_system_events_pick_up_a_scan_long_before_the_next_poll() {
    let d = tempfile::tempdir().unwrap();
    let (model, good) = model_and_scans(d.path(), 2);
    let root = d.path().join("root");
    // A one-minute poll: only inotify events can make this quick.
    let mut child = Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args([
            "watch",
            "--root",
            s(&root),
            "--model",
            s(&model),
            "--formats",
            "glb",
            "--poll-ms",
            "60000",
            "--stable-ms",
            "300",
            "--listen",
            "off",
            "--node",
            "events",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !root.join("journal").join("events.json").exists() {
        assert!(t0.elapsed() < Duration::from_secs(30), "daemon did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let tmp = root.join("ingest").join("fast.obj.part");
    std::fs::copy(&good[0], &tmp).unwrap();
    std::fs::rename(&tmp, root.join("ingest").join("fast.obj")).unwrap();
    let t0 = Instant::now();
    while !root.join("done").join("fast.obj").exists() {
        assert!(t0.elapsed() < Duration::from_secs(30), "not picked up without a poll");
        std::thread::sleep(Duration::from_millis(20));
    }
    verify_cache(&root.join("out").join("fast")).unwrap();
    // An ingest folder that vanishes (an unmounted share) does not stop the daemon.
    std::fs::remove_dir_all(root.join("ingest")).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert!(child.try_wait().unwrap().is_none(), "the daemon stopped when ingest/ vanished");
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    assert_eq!(child.wait().unwrap().code(), Some(0), "SIGINT exits 0 too");
}

#[test]
fn a_raw_scan_with_its_landmarks_sidecar_is_registered_in_the_register_stage() {
    let d = tempfile::tempdir().unwrap();
    let (model, _) = model_and_scans(d.path(), 4);
    // The same procedural people at another resolution: another topology.
    let fine = d.path().join("fine");
    common::cli::ok(&[
        "-q",
        "dataset",
        "synth",
        "--out",
        s(&fine),
        "--identities",
        "4",
        "--expressions",
        "2",
        "--vertices",
        "2600",
        "--seed",
        "5",
    ]);
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(fine.join("dataset.json")).unwrap()).unwrap();
    let text = std::fs::read_to_string(fine.join("id002").join("neutral.obj")).unwrap();
    let points: Vec<[f64; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let root = d.path().join("root");
    let ingest = root.join("ingest");
    std::fs::create_dir_all(&ingest).unwrap();
    let lms: serde_json::Map<String, serde_json::Value> = meta["landmarks"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), serde_json::json!(points[v.as_u64().unwrap() as usize])))
        .collect();
    std::fs::write(
        ingest.join("raw.obj.landmarks.json"),
        serde_json::json!({"format": "rigsynth.landmarks/1", "units": "mm", "points": lms}).to_string(),
    )
    .unwrap();
    std::fs::copy(fine.join("id002").join("neutral.obj"), ingest.join("raw.obj")).unwrap();
    std::fs::write(
        ingest.join("tetra.obj"),
        "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n",
    )
    .unwrap();
    let run = rigsynth(&[
        "watch",
        "--root",
        s(&root),
        "--model",
        s(&model),
        "--formats",
        "glb",
        "--exit-when-idle",
        "--poll-ms",
        "20",
        "--stable-ms",
        "50",
        "--listen",
        "off",
        "--node",
        "reg",
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{stdout}\n{stderr}");
    assert_eq!(
        names(&root.join("done")),
        ["raw.obj", "raw.obj.landmarks.json"],
        "{stdout}\n{stderr}"
    );
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("out/raw/manifest.json")).unwrap()).unwrap();
    assert!(manifest["registration"].is_object(), "{manifest}");
    verify_cache(&root.join("out/raw")).unwrap();
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("failed/tetra.obj.error.json")).unwrap()).unwrap();
    assert_eq!(report["stage"], "register", "{report}");
}
