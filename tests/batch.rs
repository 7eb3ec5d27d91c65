//! `rigsynth batch` on a procedural dataset: good scans get exactly one complete cache each,
//! bad scans are reported and fail the run, shards partition the inputs, re-runs do no work.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::cli::{junk, model_and_scans, nan_copy, ok, rigsynth, s};
use rigsynth::cache::manifest::verify_cache;

const GOOD: usize = 8;

/// The dataset (8 identities), its model, and a folder `scans/` with the neutrals as
/// `id000.obj` … `id007.obj`, built once for every test.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    model: PathBuf,
    good: Vec<PathBuf>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let (model, good) = model_and_scans(&root, GOOD);
        Fixture {
            _dir: dir,
            root,
            model,
            good,
        }
    })
}

fn lines_with<'a>(text: &'a str, prefix: &str) -> Vec<&'a str> {
    text.lines().filter(|l| l.starts_with(prefix)).collect()
}

/// The cache folders in `out` (anything else there but the shard summaries'
/// `.rigsynth-batch/`, e.g. a temporary, fails the test).
fn caches(out: &Path) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for e in std::fs::read_dir(out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name == ".rigsynth-batch" {
            continue;
        }
        assert!(!name.starts_with('.'), "left-over temporary {name} in {}", out.display());
        names.insert(name);
    }
    names
}

#[test]
fn good_scans_get_one_complete_cache_bad_ones_are_reported() {
    let f = fixture();
    let mixed = f.root.join("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    for g in &f.good {
        std::fs::copy(g, mixed.join(g.file_name().unwrap())).unwrap();
    }
    // Junk bytes, a NaN coordinate, another topology, and files the folder scan must ignore.
    junk(&mixed.join("junk.obj"));
    nan_copy(&f.good[0], &mixed.join("nan.obj"));
    std::fs::write(
        mixed.join("tetra.obj"),
        "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n",
    )
    .unwrap();
    std::fs::write(mixed.join("id009.obj.part"), b"half a file").unwrap();
    std::fs::write(mixed.join(".hidden.obj"), b"junk").unwrap();
    std::fs::write(mixed.join("README.md"), b"not a scan").unwrap();

    let out = f.root.join("out-mixed");
    let args = [
        "batch",
        "--model",
        s(&f.model),
        "--out",
        s(&out),
        "--formats",
        "glb,usda",
        "--workers",
        "2",
        s(&mixed),
    ];
    let run = rigsynth(&args);
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(stdout.contains(&format!("{GOOD} done, 0 skipped, 3 failed")), "{stdout}");
    let failed = lines_with(&stderr, "failed");
    assert_eq!(failed.len(), 3, "{stderr}");
    for bad in ["junk.obj", "nan.obj", "tetra.obj"] {
        assert!(failed.iter().any(|l| l.contains(bad)), "{bad} not reported:\n{stderr}");
    }
    assert!(
        failed
            .iter()
            .any(|l| l.contains("tetra.obj") && l.contains("[register]") && l.contains("vertices")),
        "{stderr}"
    );

    let want: BTreeSet<String> = (0..GOOD).map(|i| format!("id{i:03}")).collect();
    assert_eq!(caches(&out), want);
    for name in &want {
        let m = verify_cache(&out.join(name)).unwrap();
        assert_eq!(m.input.unwrap().file, format!("{name}.obj"));
        assert!(m.model.hash.is_some());
    }

    // A re-run does no work: every good scan is skipped, the bad ones fail again.
    let again = rigsynth(&args);
    let stdout = String::from_utf8_lossy(&again.stdout).into_owned();
    assert_eq!(again.status.code(), Some(1));
    assert!(stdout.contains(&format!("0 done, {GOOD} skipped, 3 failed")), "{stdout}");
    assert_eq!(caches(&out), want);

    // A changed input is redone, the others still skipped.
    let changed = mixed.join("id003.obj");
    let mut text = std::fs::read_to_string(&changed).unwrap();
    text.push_str("# touched\n");
    std::fs::write(&changed, text).unwrap();
    let third = rigsynth(&args);
    let stdout = String::from_utf8_lossy(&third.stdout).into_owned();
    assert!(stdout.contains(&format!("1 done, {} skipped, 3 failed", GOOD - 1)), "{stdout}");
    assert!(lines_with(&stdout, "done").iter().any(|l| l.contains("id003.obj")), "{stdout}");
    // The collected report fails, naming each bad scan and why.
    let r = rigsynth(&["batch", "--collect", "--out", s(&out)]);
    assert_eq!(r.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(lines_with(&stderr, "failed").len(), 3, "{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(".rigsynth-batch/report.json")).unwrap()).unwrap();
    assert_eq!(report["ok"], false);
    assert!(report["failed"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f["scan"].as_str().unwrap().ends_with("junk.obj")));
}

#[test]
fn shards_cover_every_input_exactly_once() {
    let f = fixture();
    // The inputs through a list file (relative paths) plus one scan given directly, twice.
    let list = f.root.join("scans.txt");
    let lines: Vec<String> = f.good[1..]
        .iter()
        .map(|p| format!("scans/{}", p.file_name().unwrap().to_string_lossy()))
        .collect();
    std::fs::write(&list, format!("# the scans\n{}\n", lines.join("\n"))).unwrap();
    let out = f.root.join("out-shards");
    let mut seen: Vec<String> = Vec::new();
    for i in 0..3 {
        let shard = format!("{i}/3");
        let stdout = ok(&[
            "batch",
            "--model",
            s(&f.model),
            "--out",
            s(&out),
            "--formats",
            "glb",
            "--shard",
            &shard,
            &format!("@{}", s(&list)),
            s(&f.good[0]),
            s(&f.good[0]),
        ]);
        let done = lines_with(&stdout, "done");
        assert!(!done.is_empty() && done.len() <= GOOD.div_ceil(3), "shard {shard}:\n{stdout}");
        assert!(stdout.contains(&format!("{} done, 0 skipped, 0 failed", done.len())), "{stdout}");
        for l in done {
            let scan = l.split_whitespace().nth(1).unwrap();
            seen.push(Path::new(scan).file_stem().unwrap().to_string_lossy().into_owned());
        }
    }
    seen.sort();
    let want: Vec<String> = (0..GOOD).map(|i| format!("id{i:03}")).collect();
    assert_eq!(seen, want, "every scan in exactly one shard");
    assert_eq!(caches(&out), want.iter().cloned().collect());

    // Re-running every shard does no work.
    for i in 0..3 {
        let stdout = ok(&[
            "batch",
            "--model",
            s(&f.model),
            "--out",
            s(&out),
            "--formats",
            "glb",
            "--shard",
            &format!("{i}/3"),
            &format!("@{}", s(&list)),
            s(&f.good[0]),
        ]);
        assert!(
            lines_with(&stdout, "done").is_empty() && stdout.lines().any(|l| l.starts_with("0 done, ")),
            "{stdout}"
        );
        assert!(!lines_with(&stdout, "skipped").is_empty(), "{stdout}");
    }
    // The shard summaries merge into one complete report.
    let merged = ok(&["batch", "--collect", "--out", s(&out)]);
    assert!(merged.contains("3 of 3 shards: 0 done, 8 skipped, 0 failed"), "{merged}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(".rigsynth-batch/report.json")).unwrap()).unwrap();
    assert_eq!(report["ok"], true);
    assert_eq!(report["runs"].as_array().unwrap().len(), 3);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(".rigsynth-batch/shard-1-of-3.json")).unwrap()).unwrap();
    assert_eq!(summary["format"], "rigsynth.batch-summary/1");
    assert_eq!(summary["shard"]["source"], "explicit");
    assert_eq!(summary["inputs"], GOOD);
    assert!(summary["scans"].as_array().unwrap().iter().all(|r| r["state"] == "skipped"));

    // `--shard auto` reads the same shard from a Slurm array's variables, and needs them.
    let auto = |env: &[(&str, &str)], extra: &[&str]| {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_rigsynth"));
        for k in [
            "SLURM_ARRAY_TASK_ID",
            "SLURM_ARRAY_TASK_COUNT",
            "SLURM_ARRAY_TASK_MIN",
            "JOB_COMPLETION_INDEX",
            "AWS_BATCH_JOB_ARRAY_INDEX",
        ] {
            cmd.env_remove(k);
        }
        cmd.args([
            "batch",
            "--model",
            s(&f.model),
            "--out",
            s(&out),
            "--formats",
            "glb",
            "--shard",
            "auto",
        ])
        .args(extra)
        .arg(format!("@{}", s(&list)))
        .arg(s(&f.good[0]))
        .envs(env.iter().copied())
        .output()
        .unwrap()
    };
    let r = auto(
        &[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
        ],
        &[],
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(stdout.contains("(shard 2/3 of 8 inputs)"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(".rigsynth-batch/shard-2-of-3.json")).unwrap()).unwrap();
    assert_eq!(summary["shard"]["source"], "slurm");
    assert_eq!(summary["run"]["scheduler"]["SLURM_ARRAY_TASK_ID"], "2");
    // One index re-submitted (`--array=1`) with the count given.
    let r = auto(
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "1"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
        ],
        &["--shard-count", "3"],
    );
    assert!(String::from_utf8_lossy(&r.stdout).contains("(shard 1/3 of 8 inputs)"), "{r:?}");
    let r = auto(
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "1"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
        ],
        &[],
    );
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--shard-count"), "{r:?}");
    let r = auto(&[("JOB_COMPLETION_INDEX", "0")], &["--shard-count", "3"]);
    assert!(String::from_utf8_lossy(&r.stdout).contains("(shard 0/3 of 8 inputs)"), "{r:?}");
    let r = auto(&[], &[]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("SLURM_ARRAY_TASK_ID"), "{r:?}");
}

#[test]
fn a_terminated_run_finishes_what_it_started_and_a_rerun_does_the_rest() {
    use std::io::BufRead;
    let f = fixture();
    // 40 scans (copies of the neutrals under other names), one worker: slow enough to stop.
    let many = f.root.join("many");
    std::fs::create_dir_all(&many).unwrap();
    for i in 0..40 {
        std::fs::copy(&f.good[i % GOOD], many.join(format!("copy{i:02}.obj"))).unwrap();
    }
    let out = f.root.join("out-term");
    // What a killed earlier run left: a half-written cache of one of the scans (a dead pid).
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    std::fs::create_dir_all(out.join(format!(".copy03.tmp-{dead}"))).unwrap();
    let mut run = std::process::Command::new(env!("CARGO_BIN_EXE_rigsynth"))
        .args(["batch", "--model", s(&f.model), "--out", s(&out), "--formats", "glb", s(&many)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(run.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    assert!(first.starts_with("done"), "{first}");
    // SAFETY: sends SIGTERM to our own child.
    assert_eq!(unsafe { libc::kill(run.id() as i32, libc::SIGTERM) }, 0);
    let rest: Vec<String> = lines.map(|l| l.unwrap()).collect();
    let status = run.wait().unwrap();
    assert_eq!(status.code(), Some(1), "an interrupted run fails: {rest:?}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(".rigsynth-batch/shard-0-of-1.json")).unwrap()).unwrap();
    assert_eq!(summary["run"]["interrupted"], true);
    let (done, not_started) = (
        summary["counts"]["done"].as_u64().unwrap() as usize,
        summary["counts"]["not_started"].as_u64().unwrap() as usize,
    );
    assert!(done >= 1 && not_started >= 1 && done + not_started == 40, "{summary}");
    // Every cache there is complete; nothing half-written is left, the old temporary cleared.
    let made = caches(&out);
    assert_eq!(made.len(), done);
    for name in &made {
        verify_cache(&out.join(name)).unwrap();
    }
    let r = rigsynth(&["batch", "--collect", "--out", s(&out)]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("not started"), "{r:?}");
    // The re-run does the rest and leaves the finished caches alone.
    let mtimes = |names: &BTreeSet<String>| -> Vec<std::time::SystemTime> {
        names
            .iter()
            .map(|n| std::fs::metadata(out.join(n).join("manifest.json")).unwrap().modified().unwrap())
            .collect()
    };
    let before = mtimes(&made);
    let stdout = ok(&["batch", "--model", s(&f.model), "--out", s(&out), "--formats", "glb", s(&many)]);
    assert!(
        stdout.contains(&format!("{not_started} done, {done} skipped, 0 failed")),
        "{stdout}"
    );
    assert_eq!(mtimes(&made), before);
    assert_eq!(caches(&out).len(), 40);
    ok(&["batch", "--collect", "--out", s(&out)]);
}

#[test]
fn bad_flags_and_missing_list_are_errors() {
    let f = fixture();
    let out = f.root.join("out-bad");
    for shard in ["3/3", "1/0", "a/b"] {
        let r = rigsynth(&["batch", "--model", s(&f.model), "--out", s(&out), "--shard", shard, s(&f.good[0])]);
        assert_eq!(r.status.code(), Some(2), "--shard {shard}");
    }
    let r = rigsynth(&["batch", "--model", s(&f.model), "--out", s(&out), "@/nonexistent/list.txt"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("list.txt"));
}

#[test]
fn a_scan_that_appears_late_is_retried_and_one_that_never_appears_fails_after_the_retries() {
    use rigsynth::pipeline::options::JobOptions;
    use rigsynth::pipeline::stages::{run_pipeline, JobInput, Outcome, PipelineEvent, PipelineSettings, StageLoad};
    use rigsynth::synth::{ModelContext, SynthSettings};
    use std::time::Duration;
    let d = tempfile::tempdir().unwrap();
    let (model_path, good) = common::cli::model_and_scans(d.path(), 2);
    let model = rigsynth::model::load_model(&model_path, false).unwrap();
    let synth = SynthSettings::default();
    let ctx = ModelContext::new(&model, &synth.solve, synth.coarse_weight);
    let options = JobOptions {
        formats: Some(vec!["glb".into()]),
        ..JobOptions::default()
    };
    let settings = options.settings(&model, &synth, std::path::Path::new("test")).unwrap();
    let out = d.path().join("out");
    let (late, never) = (d.path().join("late.obj"), d.path().join("never.obj"));
    let writer = {
        let (from, late) = (good[0].clone(), late.clone());
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            let tmp = late.with_extension("obj.part");
            std::fs::copy(&from, &tmp).unwrap();
            std::fs::rename(&tmp, &late).unwrap();
        })
    };
    let pipeline = PipelineSettings {
        retries: 3,
        retry_delay: Duration::from_millis(200),
        ..PipelineSettings::default()
    };
    let (job_tx, job_rx) = crossbeam_channel::bounded(1);
    let (ev_tx, ev_rx) = crossbeam_channel::unbounded();
    let load = StageLoad::default();
    std::thread::scope(|s| {
        s.spawn(|| run_pipeline(&ctx, &pipeline, job_rx, ev_tx, &load));
        for (id, scan) in [&late, &never].into_iter().enumerate() {
            job_tx
                .send(JobInput {
                    id: id as u64,
                    scan: scan.clone(),
                    out: out.clone(),
                    settings: settings.clone(),
                })
                .unwrap();
        }
        drop(job_tx);
    });
    writer.join().unwrap();
    let events: Vec<PipelineEvent> = ev_rx.try_iter().collect();
    let retries = |want: u64| {
        events
            .iter()
            .filter(|e| matches!(e, PipelineEvent::Retrying { id, .. } if *id == want))
            .count()
    };
    let outcome = |want: u64| {
        events
            .iter()
            .find_map(|e| match e {
                PipelineEvent::Finished { id, outcome, .. } if *id == want => Some(outcome.clone()),
                _ => None,
            })
            .unwrap()
    };
    assert!(matches!(outcome(0), Outcome::Done { skipped: false, .. }), "{:?}", outcome(0));
    assert!((1..=3).contains(&retries(0)), "{events:?}");
    rigsynth::cache::manifest::verify_cache(&out.join("late")).unwrap();
    match outcome(1) {
        Outcome::Failed { error, .. } => assert!(error.contains("never.obj"), "{error}"),
        o => panic!("{o:?}"),
    }
    assert_eq!(retries(1), 3, "bounded: {events:?}");
}
