//! `batch` as a real Slurm array job (issue 16): a one-node cluster (munged, slurmctld, slurmd
//! from Debian's `slurm-wlm` and `munge`, started by `tests/slurm/cluster.sh` with a generated
//! configuration in a temporary folder) runs `docs/deploy/slurm/submit.sh` over 48 scans (120 for
//! the cancel case)
//! (same-topology neutrals, raw scans with landmark sidecars in another topology and pose, two
//! bad files). Then every good scan has exactly one complete cache, every bad one is in the
//! collected report with its reason, no temporary is left; a task cancelled while it runs and
//! re-submitted finishes its shard without touching a finished cache, and so does a finished
//! task requeued with `scontrol requeue`. Every daemon it started is stopped by pid, also when
//! the test fails.
//!
//! Needs root and apt (it installs the packages when missing): it runs when
//! `RIGSYNTH_SLURM_TEST=1` (tests/run.sh sets it and shows its output), and says why it skips
//! otherwise.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant, SystemTime};

use common::cli::{junk, model_and_scans, nan_copy, s};
use rigsynth::cache::manifest::verify_cache;

/// Exit status of `slurm_install` when apt is not available (a skip, not a failure).
const NO_APT: i32 = 3;
const SHARDS: usize = 4;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `script` in bash with `tests/slurm/cluster.sh` sourced and the cluster's config.
fn cluster(conf: Option<&Path>, script: &str) -> Output {
    let mut cmd = Command::new("bash");
    cmd.current_dir(repo())
        .arg("-c")
        .arg(format!("set -euo pipefail; source tests/slurm/cluster.sh; {script}"));
    if let Some(c) = conf {
        cmd.env("SLURM_CONF", c);
    }
    cmd.output().expect("run bash")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn must(o: Output, what: &str) -> String {
    assert!(o.status.success(), "{what} failed:\n{}", text(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The one-node cluster; stopped (every pid it recorded) when dropped, panics included.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        std::fs::create_dir_all(dir).unwrap();
        let c = Cluster {
            dir: dir.to_path_buf(),
            conf: dir.join("slurm.conf"),
        };
        must(cluster(None, &format!("slurm_start {}", s(dir))), "slurm_start");
        c
    }

    fn run(&self, script: &str) -> String {
        must(cluster(Some(&self.conf), script), script)
    }

    fn wait(&self, job: &str) {
        self.run(&format!("slurm_wait_job {job} 240"));
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let o = cluster(Some(&self.conf), &format!("slurm_stop {}", s(&self.dir)));
        eprintln!("slurm_stop: {}", text(&o).trim());
        assert!(o.status.success() || std::thread::panicking(), "slurm_stop failed");
    }
}

/// `submit.sh` over `inputs` into `out`; returns (array job id, collect job id).
fn submit(c: &Cluster, bin: &Path, model: &Path, out: &Path, inputs: &Path) -> (String, String) {
    let line = c.run(&format!(
        "RIGSYNTH_BIN={} RIGSYNTH_BATCH_FLAGS='--formats glb,usda' SBATCH_FLAGS='--cpus-per-task=1 --mem=1G' \
         docs/deploy/slurm/submit.sh {SHARDS} {} {} {}",
        s(bin),
        s(model),
        s(out),
        s(inputs)
    ));
    let words: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(words.len(), 4, "submit.sh printed {line:?}");
    (words[1].to_string(), words[3].to_string())
}

/// The caches in `out` by name with their manifest's mtime; fails on anything else there but
/// the summaries' folder (a temporary), and checks each against its manifest (sha256).
fn caches(out: &Path) -> BTreeMap<String, SystemTime> {
    let mut m = BTreeMap::new();
    for e in std::fs::read_dir(out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name == ".rigsynth-batch" {
            continue;
        }
        assert!(!name.starts_with('.'), "left-over temporary {name} in {}", out.display());
        verify_cache(&out.join(&name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let t = std::fs::metadata(out.join(&name).join("manifest.json"))
            .unwrap()
            .modified()
            .unwrap();
        m.insert(name, t);
    }
    // The summaries' folder: shard summaries, the report, the logs; no temporaries.
    for e in std::fs::read_dir(out.join(".rigsynth-batch")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "left-over temporary {name} in .rigsynth-batch");
    }
    m
}

/// Every task log of `out` (for failure messages).
fn logs(out: &Path) -> String {
    let mut all = String::new();
    if let Ok(entries) = std::fs::read_dir(out.join(".rigsynth-batch/logs")) {
        let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        paths.sort();
        for p in paths {
            all += &format!("--- {}\n{}\n", p.display(), std::fs::read_to_string(&p).unwrap_or_default());
        }
    }
    all
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

#[test]
fn batch_runs_as_a_slurm_array_and_a_cancelled_task_resumes() {
    if std::env::var_os("RIGSYNTH_SLURM_TEST").is_none() {
        eprintln!("slurm: skipped (set RIGSYNTH_SLURM_TEST=1 to install and start a one-node Slurm; tests/run.sh does)");
        return;
    }
    let t0 = Instant::now();
    let install = cluster(None, "slurm_install");
    match install.status.code() {
        Some(0) => {}
        Some(NO_APT) => {
            println!("slurm: skipped: {}", text(&install).trim());
            return;
        }
        _ => panic!("slurm_install failed:\n{}", text(&install)),
    }
    let installed = t0.elapsed().as_secs_f64();

    // 48 scans: 34 same-topology neutrals (20 identities and copies), 12 raw scans with
    // landmarks, 2 bad files.
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let (model, good) = model_and_scans(root, 20);
    let scans = root.join("farm-scans");
    std::fs::create_dir_all(&scans).unwrap();
    for (i, g) in good.iter().enumerate() {
        std::fs::copy(g, scans.join(format!("id{i:03}.obj"))).unwrap();
    }
    for i in 0..14 {
        std::fs::copy(&good[i], scans.join(format!("copy{i:02}.obj"))).unwrap();
    }
    raw_scans(root, &model, &scans, 12);
    junk(&scans.join("junk.obj"));
    nan_copy(&good[0], &scans.join("nan.obj"));
    let inputs = rigsynth::pipeline::inputs::expand(std::slice::from_ref(&scans)).unwrap();
    assert_eq!(inputs.len(), 48);
    let bad: BTreeSet<String> = ["junk", "nan"].iter().map(|s| s.to_string()).collect();
    let good_names: BTreeSet<String> = inputs
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .filter(|n| !bad.contains(n))
        .collect();
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_rigsynth"));

    let c = Cluster::start(&root.join("cluster"));
    let started = t0.elapsed().as_secs_f64();

    // 1. The whole array, then the collect job.
    let out = root.join("rigs");
    let (array, collect) = submit(&c, &bin, &model, &out, &scans);
    c.wait(&array);
    c.wait(&collect);
    let made = caches(&out);
    assert_eq!(
        made.keys().cloned().collect::<BTreeSet<_>>(),
        good_names,
        "one cache per good scan\n{}",
        logs(&out)
    );
    let report = json(&out.join(".rigsynth-batch/report.json"));
    assert_eq!(report["ok"], false, "two bad scans: {report}");
    assert_eq!(report["counts"]["done"], 46);
    assert_eq!(report["missing_shards"].as_array().unwrap().len(), 0);
    let failed: BTreeSet<String> = report["failed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            assert!(!f["error"].as_str().unwrap().is_empty());
            Path::new(f["scan"].as_str().unwrap())
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    assert_eq!(failed, bad);
    for i in 0..SHARDS {
        let sm = json(&out.join(format!(".rigsynth-batch/shard-{i}-of-{SHARDS}.json")));
        assert_eq!(sm["shard"]["source"], "slurm");
        assert_eq!(sm["run"]["scheduler"]["SLURM_ARRAY_JOB_ID"], array.as_str());
        let log = out.join(format!(".rigsynth-batch/logs/batch-{array}_{i}.log"));
        let log = std::fs::read_to_string(&log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
        assert!(log.contains(&format!("task {array}_{i} on")), "{log}");
    }
    let collect_log = std::fs::read_to_string(out.join(format!(".rigsynth-batch/logs/collect-{collect}.log"))).unwrap();
    assert!(collect_log.contains("4 of 4 shards: 46 done, 0 skipped, 2 failed"), "{collect_log}");
    let first = t0.elapsed().as_secs_f64();

    // 2. A finished task requeued: it runs its shard again and finishes nothing anew.
    c.run(&format!("scontrol requeue {array}_1"));
    std::thread::sleep(Duration::from_millis(500));
    c.wait(&array);
    assert_eq!(caches(&out), made, "a requeued finished task touches no cache");
    let sm = json(&out.join(format!(".rigsynth-batch/shard-1-of-{SHARDS}.json")));
    assert_eq!(sm["counts"]["done"], 0, "{sm}");
    assert_eq!(sm["run"]["scheduler"]["SLURM_RESTART_COUNT"], "1", "{sm}");

    // 3. A task cancelled while it runs, then re-submitted alone: the rest of its shard is
    //    done, nothing finished is touched, nothing half-written is left. 72 more scans, so
    //    that a shard (30 scans) is more than the pipeline takes in at once (13).
    for i in 0..72 {
        std::fs::copy(&good[i % good.len()], scans.join(format!("more{i:02}.obj"))).unwrap();
    }
    let inputs = rigsynth::pipeline::inputs::expand(std::slice::from_ref(&scans)).unwrap();
    assert_eq!(inputs.len(), 120);
    let good_names: BTreeSet<String> = inputs
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .filter(|n| !bad.contains(n))
        .collect();
    let out2 = root.join("rigs2");
    let (array2, collect2) = submit(&c, &bin, &model, &out2, &scans);
    let shard2: Vec<String> = rigsynth::pipeline::inputs::shard(&inputs, rigsynth::pipeline::inputs::Shard { index: 2, count: SHARDS })
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !shard2.iter().any(|n| out2.join(n).join("manifest.json").exists()) {
        assert!(Instant::now() < deadline, "shard 2 never made a cache");
        std::thread::sleep(Duration::from_millis(20));
    }
    c.run(&format!("scancel {array2}_2"));
    c.wait(&array2);
    c.wait(&collect2);
    let partial = caches(&out2);
    let sm = json(&out2.join(format!(".rigsynth-batch/shard-2-of-{SHARDS}.json")));
    assert_eq!(
        sm["run"]["interrupted"], true,
        "the cancelled task drained and wrote its summary: {sm}"
    );
    let not_started = sm["counts"]["not_started"].as_u64().unwrap();
    assert!(not_started >= 1, "{sm}\n{}", logs(&out2));
    let r = json(&out2.join(".rigsynth-batch/report.json"));
    assert_eq!(r["not_started"].as_array().unwrap().len() as u64, not_started);
    let resubmitted = c.run(&format!(
        "RIGSYNTH_BIN={bin} RIGSYNTH_SHARDS={SHARDS} RIGSYNTH_BATCH_FLAGS='--formats glb,usda' sbatch --parsable \
         --array=2 --cpus-per-task=1 --mem=1G --output={out}/.rigsynth-batch/logs/batch-%A_%a.log \
         docs/deploy/slurm/rigsynth-batch.sbatch {model} {out} {scans}",
        bin = s(&bin),
        out = s(&out2),
        model = s(&model),
        scans = s(&scans)
    ));
    c.wait(resubmitted.trim());
    let after = caches(&out2);
    assert_eq!(after.keys().cloned().collect::<BTreeSet<_>>(), good_names, "{}", logs(&out2));
    for (name, t) in &partial {
        assert_eq!(after[name], *t, "{name} was finished before the cancel and must not be touched");
    }
    let sm = json(&out2.join(format!(".rigsynth-batch/shard-2-of-{SHARDS}.json")));
    assert_eq!(sm["counts"]["not_started"], 0);
    assert_eq!(sm["counts"]["done"].as_u64().unwrap(), not_started, "{sm}");
    let o = Command::new(&bin).args(["batch", "--collect", "--out", s(&out2)]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "the two bad scans still fail the report");
    let r = json(&out2.join(".rigsynth-batch/report.json"));
    assert_eq!(r["counts"]["not_started"], 0);
    assert_eq!(r["failed"].as_array().unwrap().len(), 2);
    drop(c);
    println!(
        "slurm: install {installed:.1} s, cluster up at {started:.1} s, first array + collect at {first:.1} s, \
         all done at {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

/// `n` raw scans (another topology, turned and moved, a hole, noise) of the fixture's identities with
/// their landmarks sidecars, as `raw00.obj` … in `to`.
fn raw_scans(root: &Path, model_path: &Path, to: &Path, n: usize) {
    use rigsynth::eval::raw::{simulate_scan, RawScanSettings};
    let model = rigsynth::model::load_model(model_path, false).unwrap();
    let ds = rigsynth::dataset::load_dataset(&root.join("faces")).unwrap();
    for k in 0..n {
        let id = k % ds.n_identities();
        let neutral = ds.shape_points(id, 0);
        // In mm (batch's default --units), turned and moved, in another topology.
        let settings = RawScanSettings {
            units: rigsynth::dataset::Units::Mm,
            ..RawScanSettings::default()
        };
        let sim = simulate_scan(&model, &ds.template, &neutral, k as u64, &settings);
        let scan = to.join(format!("raw{k:02}.obj"));
        rigsynth::mesh::io::write_mesh(&scan, &sim.scan).unwrap();
        let lm = sim.landmarks.expect("the fixture's model has landmarks");
        rigsynth::register::landmarks::write_landmarks(&rigsynth::register::landmarks::sidecar_path(&scan), &lm).unwrap();
    }
}
