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

/// The cache folders in `out` (anything else there, e.g. a temporary, fails the test).
fn caches(out: &Path) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for e in std::fs::read_dir(out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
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
