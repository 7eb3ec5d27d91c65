//! `rigsynth bench`: the benchmarks whose figures go into `docs/performance.md`.
//!
//! Every size runs in a child process of its own so that its peak memory (VmHWM) is its own.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, Subcommand};

use rigsynth::dataset::procedural::{generate, GeneratorConfig};
use rigsynth::model::{train, TrainSettings};
use rigsynth::synth::{synthesize, Method, ModelContext, SynthSettings};

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Training time and peak memory per vertex count (procedural data generated in memory).
    Train(BenchArgs),
    /// Per-stage synthesis times of a full rig per vertex count and method.
    Synth(BenchArgs),
    /// Daemon throughput (scans per minute) and peak memory with many scans queued at once.
    Watch(WatchBenchArgs),
    /// Registration of a dense raw scan onto the template: time per stage and accuracy.
    Register(RegisterBenchArgs),
}

#[derive(Debug, Args)]
pub struct WatchBenchArgs {
    /// Scans dropped into ingest/ before the daemon starts.
    #[arg(long, default_value_t = 100)]
    pub scans: usize,
    /// Vertices of the procedural template (11 248: the ICT-FaceKit face's size).
    #[arg(long, default_value_t = 11248)]
    pub vertices: usize,
    /// Identities × expressions of the training data.
    #[arg(long, default_value_t = 50)]
    pub identities: usize,
    #[arg(long, default_value_t = 24)]
    pub expressions: usize,
    /// Worker counts per stage to compare, e.g. `1,2` (each a separate daemon run).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub workers: Vec<usize>,
    /// Cache formats written by the daemon.
    #[arg(long, default_value = "glb,usda")]
    pub formats: String,
    /// Synthesis method the daemon runs (default: the model's, as `watch` would).
    #[arg(long)]
    pub method: Option<String>,
    /// Work folder (default: a temporary folder, removed afterwards).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Write the results as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RegisterBenchArgs {
    /// Approximate template vertex count of the model.
    #[arg(long, default_value_t = 11_000)]
    pub template_vertices: usize,
    /// Approximate vertex count of the scan (before triangulation, hole and extra geometry).
    #[arg(long, default_value_t = 200_000)]
    pub scan_vertices: usize,
    /// Identities of the generated training data (the first one is held out and scanned).
    #[arg(long, default_value_t = 20)]
    pub identities: usize,
    /// Expressions of the generated training data (neutral included).
    #[arg(long, default_value_t = 4)]
    pub expressions: usize,
    /// Registrations to time (the figures are of the fastest).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Write the result as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Vertex counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "10000,50000,95000")]
    pub vertices: Vec<usize>,
    /// Identities of the generated data.
    #[arg(long, default_value_t = 50)]
    pub identities: usize,
    /// Expressions of the generated data (neutral included).
    #[arg(long, default_value_t = 24)]
    pub expressions: usize,
    /// Write the results as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// `bench train` only: write the generated dataset as a rigsynth.dataset/1 folder of OBJ
    /// files first (in a temporary folder) and train from it as `rigsynth train` does, so the
    /// reading time and its memory are measured too (in a process that never held the
    /// generated data).
    #[arg(long)]
    pub from_disk: bool,
    /// `bench synth` only: synthesize each method's full rig this many times in the same
    /// process (methods alternated per round, so each round's ratio to `transfer` compares runs
    /// under the same machine state); `total_s` is then the median and `runs_s` every run.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=50))]
    pub repeat: u32,
    /// Internal: run one size in this process and print one JSON line.
    #[arg(long, hide = true)]
    pub child: bool,
    /// Internal (--from-disk): generate and write the dataset to this folder.
    #[arg(long, hide = true)]
    pub write_to: Option<PathBuf>,
    /// Internal (--from-disk): train from the dataset in this folder.
    #[arg(long, hide = true)]
    pub read_from: Option<PathBuf>,
}

/// Peak resident memory of this process so far, in MiB (Linux; 0 elsewhere).
fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<f64>().ok())
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

fn current_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<f64>().ok())
        })
        .map_or(0.0, |kib| kib / 1024.0)
}

pub fn run(cmd: BenchCommand) -> anyhow::Result<bool> {
    let (kind, a) = match cmd {
        BenchCommand::Train(a) => ("train", a),
        BenchCommand::Synth(a) => ("synth", a),
        BenchCommand::Watch(w) => return bench_watch(&w),
        BenchCommand::Register(a) => return bench_register(&a),
    };
    if a.child {
        let v = *a.vertices.first().context("no vertex count")?;
        let line = match (kind, &a.write_to) {
            ("train", Some(dir)) => child_write(v, a.identities, a.expressions, dir)?,
            ("train", None) => child_train(v, a.identities, a.expressions, a.read_from.as_deref())?,
            _ => child_synth(v, a.identities, a.expressions, a.repeat as usize)?,
        };
        out!("{line}");
        return Ok(true);
    }
    let exe = std::env::current_exe()?;
    let from_disk = a.from_disk && kind == "train";
    let work = if from_disk { Some(tempfile_dir(None, "train")?) } else { None };
    let mut rows = Vec::new();
    for &v in &a.vertices {
        eprintln!(
            "bench {kind}: {v} vertices, {} identities × {} expressions{} ...",
            a.identities,
            a.expressions,
            if from_disk { ", from OBJ files" } else { "" }
        );
        let size = [
            "--vertices".to_string(),
            v.to_string(),
            "--identities".to_string(),
            a.identities.to_string(),
            "--expressions".to_string(),
            a.expressions.to_string(),
            "--repeat".to_string(),
            a.repeat.to_string(),
        ];
        let child = |extra: &[String]| -> anyhow::Result<serde_json::Value> {
            let out = Command::new(&exe)
                .args(["-q", "bench", kind, "--child"])
                .args(&size)
                .args(extra)
                .output()?;
            if !out.status.success() {
                bail!("the {v}-vertex run failed: {}", String::from_utf8_lossy(&out.stderr));
            }
            serde_json::from_slice(out.stdout.trim_ascii()).context("bad child output")
        };
        let row = match &work {
            Some(w) => {
                let dir = w.path.join(format!("faces-{v}"));
                let dir_arg = dir.display().to_string();
                let written = child(&["--write-to".into(), dir_arg.clone()])?;
                let mut row = child(&["--read-from".into(), dir_arg])?;
                row["write"] = written;
                std::fs::remove_dir_all(&dir)?;
                row
            }
            None => child(&[])?,
        };
        out!("{}", serde_json::to_string(&row)?);
        rows.push(row);
    }
    if let Some(p) = &a.json {
        rigsynth::atomic::write_file(p, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    }
    Ok(true)
}

/// `--from-disk`, first child: the dataset generated and written as OBJ files to `dir`.
fn child_write(v: usize, ni: usize, ne: usize, dir: &std::path::Path) -> anyhow::Result<String> {
    let ds = generate(&GeneratorConfig {
        identities: ni,
        expressions: ne,
        vertices: v,
        seed: 1,
    })?;
    let t0 = Instant::now();
    rigsynth::dataset::write_dataset(&ds, dir)?;
    let write_s = t0.elapsed().as_secs_f64();
    let mut bytes = 0u64;
    for entry in walk(dir)? {
        bytes += entry.metadata()?.len();
    }
    Ok(serde_json::to_string(
        &serde_json::json!({"write_s": write_s, "files_bytes": bytes}),
    )?)
}

/// Every file under `dir` (recursively).
fn walk(dir: &std::path::Path) -> std::io::Result<Vec<std::fs::DirEntry>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        if e.file_type()?.is_dir() {
            out.extend(walk(&e.path())?);
        } else {
            out.push(e);
        }
    }
    Ok(out)
}

/// One training run: on generated data, or (`read_from`) on the dataset folder there, read
/// as `rigsynth train` reads it.
fn child_train(v: usize, ni: usize, ne: usize, read_from: Option<&std::path::Path>) -> anyhow::Result<String> {
    let t0 = Instant::now();
    let ds = match read_from {
        Some(dir) => rigsynth::dataset::load_dataset(dir)?,
        None => generate(&GeneratorConfig {
            identities: ni,
            expressions: ne,
            vertices: v,
            seed: 1,
        })?,
    };
    let gen_s = t0.elapsed().as_secs_f64();
    let read = read_from.map(|_| {
        serde_json::json!({
            "read_s": gen_s,
            "read_vertices_per_s": (ds.n_identities() * ds.n_expressions() * ds.n_vertices()) as f64 / gen_s,
            "rss_after_read_mib": current_rss_mib(),
            "peak_rss_after_read_mib": peak_rss_mib(),
            "shapes_mib": (ds.shapes.len() * 4) as f64 / (1024.0 * 1024.0),
        })
    });
    let before = current_rss_mib();
    let t1 = Instant::now();
    // The whole of `rigsynth train`: training, the regression's selection, the validation.
    let nv = ds.n_vertices();
    let model = rigsynth::eval::validate::train_validated_owned(ds, &TrainSettings::default())?;
    let train_s = t1.elapsed().as_secs_f64();
    Ok(serde_json::to_string(&serde_json::json!({
        "vertices": nv, "identities": ni, "expressions": ne,
        "generate_s": if read.is_some() { serde_json::Value::Null } else { gen_s.into() }, "read": read,
        "train_s": train_s, "stages_s": model.info.seconds,
        "dataset_rss_mib": before, "peak_rss_mib": peak_rss_mib(),
        "patches": model.layout.n_patches(), "markers": model.markers.len(),
    }))?)
}

/// The median of `x` (the mean of the middle two for an even count).
fn median(x: &[f64]) -> f64 {
    rigsynth::model::expected::percentile(x, 0.5)
}

fn child_synth(v: usize, ni: usize, ne: usize, repeat: usize) -> anyhow::Result<String> {
    let ds = generate(&GeneratorConfig {
        identities: ni,
        expressions: ne,
        vertices: v,
        seed: 1,
    })?;
    let held = ds.identities[ni - 1].clone();
    let model = train(
        &ds,
        &TrainSettings {
            exclude: vec![held],
            ..Default::default()
        },
    )?;
    let s = SynthSettings::default();
    let t0 = Instant::now();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let ctx_s = t0.elapsed().as_secs_f64();
    let neutral = ds.template.with_points(ds.shape_points(ni - 1, ds.neutral));
    let all: Vec<usize> = (0..model.n_expressions()).collect();
    let mut methods = serde_json::Map::new();
    let compared = [Method::GLOBAL_LOCAL, Method::GLOBAL, Method::TRANSFER];
    let mut runs: Vec<Vec<f64>> = vec![Vec::new(); compared.len()];
    for round in 0..repeat {
        for (k, m) in compared.into_iter().enumerate() {
            let t = Instant::now();
            let rig = synthesize(&ctx, &neutral, &all, m, &s)?;
            runs[k].push(t.elapsed().as_secs_f64());
            if round == 0 {
                methods.insert(
                    m.name().to_string(),
                    serde_json::json!({"stages_s": rig.seconds, "position_error_mm": held_out_error(&ds, ni - 1, &rig)}),
                );
            }
        }
    }
    for (k, m) in compared.into_iter().enumerate() {
        let row = &mut methods[m.name()];
        row["total_s"] = median(&runs[k]).into();
        row["runs_s"] = runs[k].clone().into();
    }
    // Per round, global-local over transfer (same machine state), and their median.
    let ratios: Vec<f64> = runs[0].iter().zip(&runs[2]).map(|(g, t)| g / t.max(1e-12)).collect();
    methods["global-local"]["ratio_to_transfer"] = ratios.clone().into();
    methods["global-local"]["median_ratio_to_transfer"] = median(&ratios).into();
    // What the motion fade and the fold guard cost, in the same process.
    let plain = SynthSettings {
        motion_fade_mm: 0.0,
        fold_guard_rounds: 0,
        ..s.clone()
    };
    let t = Instant::now();
    let rig = synthesize(&ctx, &neutral, &all, Method::GLOBAL_LOCAL, &plain)?;
    let total_s = t.elapsed().as_secs_f64();
    methods.insert(
        "global-local, fade and guard off".to_string(),
        serde_json::json!({"total_s": total_s, "stages_s": rig.seconds, "position_error_mm": held_out_error(&ds, ni - 1, &rig)}),
    );
    Ok(serde_json::to_string(&serde_json::json!({
        "vertices": ds.n_vertices(), "identities": ni - 1, "expressions": ne, "model_context_s": ctx_s,
        "methods": methods, "peak_rss_mib": peak_rss_mib(), "threads": rayon::current_num_threads(),
    }))?)
}

/// Mean vertex distance (mm) of the rig's non-neutral shapes to the held-out identity `id`'s
/// true shapes, so that a speed-up shows in the same run whether it changed the result.
fn held_out_error(ds: &rigsynth::dataset::Dataset, id: usize, rig: &rigsynth::synth::Rig) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for shape in &rig.shapes {
        let Some(e) = ds.expressions.iter().position(|n| *n == shape.name) else {
            continue;
        };
        if e == ds.neutral {
            continue;
        }
        for (p, q) in shape.points.iter().zip(ds.shape_points(id, e)) {
            sum += ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            count += 1;
        }
    }
    sum / count.max(1) as f64
}

/// Peak resident memory (VmHWM, MiB) of process `pid`, while it runs.
fn peak_rss_of(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|k| k.parse::<f64>().ok())
        .map(|kib| kib / 1024.0)
}

/// Trains a procedural model, drops `scans` neutrals into a fresh root's ingest/ and times a
/// `rigsynth watch --exit-when-idle` child per worker count, sampling its peak memory.
fn bench_watch(a: &WatchBenchArgs) -> anyhow::Result<bool> {
    let tmp = tempfile_dir(a.dir.as_deref(), "watch")?;
    let work = tmp.path.clone();
    eprintln!(
        "bench watch: training a {}-vertex model ({} × {}) in {} ...",
        a.vertices,
        a.identities,
        a.expressions,
        work.display()
    );
    let ds = generate(&GeneratorConfig {
        identities: a.identities,
        expressions: a.expressions,
        vertices: a.vertices,
        seed: 1,
    })?;
    let held: Vec<String> = ds.identities.iter().rev().take(10.min(a.identities - 1)).cloned().collect();
    let mut model = train(
        &ds,
        &TrainSettings {
            exclude: held.clone(),
            ..Default::default()
        },
    )?;
    let model_path = work.join("bench.rsm");
    rigsynth::model::save_model(&mut model, &model_path)?;
    let exe = std::env::current_exe()?;
    let mut rows = Vec::new();
    for &w in &a.workers {
        let root = work.join(format!("root-w{w}"));
        let ingest = root.join("ingest");
        std::fs::create_dir_all(&ingest)?;
        for k in 0..a.scans {
            // Held-out identities' neutrals, each scan a distinct file (and cache).
            let i = ds.identities.len() - 1 - (k % held.len());
            let mesh = ds.template.with_points(ds.shape_points(i, ds.neutral));
            rigsynth::mesh::io::write_mesh(&ingest.join(format!("scan{k:04}.obj")), &mesh)?;
        }
        eprintln!("bench watch: {} scans queued, {w} worker(s) per stage ...", a.scans);
        let t0 = Instant::now();
        let mut child = Command::new(&exe)
            .args(["--log-format", "json", "watch", "--root"])
            .arg(&root)
            .arg("--model")
            .arg(&model_path)
            .args([
                "--exit-when-idle",
                "--listen",
                "off",
                "--poll-ms",
                "100",
                "--stable-ms",
                "0",
                "--workers",
                &w.to_string(),
                "--formats",
                &a.formats,
                "--node",
                "bench",
            ])
            .args(a.method.iter().flat_map(|m| ["--method", m.as_str()]))
            .stdout(std::process::Stdio::piped())
            .spawn()?;
        // The JSON log lines; the last one ("stopped") holds the mean seconds per stage.
        let stdout = child.stdout.take().context("no stdout")?;
        let lines = std::thread::spawn(move || std::io::read_to_string(stdout).unwrap_or_default());
        let mut peak: f64 = 0.0;
        let status = loop {
            if let Some(st) = child.try_wait()? {
                break st;
            }
            peak = peak.max(peak_rss_of(child.id()).unwrap_or(0.0));
            std::thread::sleep(std::time::Duration::from_millis(50));
        };
        let secs = t0.elapsed().as_secs_f64();
        if !status.success() {
            bail!("the daemon failed ({status})");
        }
        let log = lines.join().unwrap_or_default();
        let stopped: serde_json::Value = log
            .lines()
            .rev()
            .find_map(|l| {
                serde_json::from_str::<serde_json::Value>(l)
                    .ok()
                    .filter(|v| v["state"] == "stopped")
            })
            .unwrap_or_default();
        let done = std::fs::read_dir(root.join("done"))?.count();
        let caches = std::fs::read_dir(root.join("out"))?.count();
        if done != a.scans || caches != a.scans {
            bail!("{done} scans done and {caches} caches, expected {}", a.scans);
        }
        let row = serde_json::json!({
            "scans": a.scans, "vertices": ds.n_vertices(), "expressions": model.n_expressions(), "workers_per_stage": w,
            "formats": a.formats, "method": a.method.as_deref().unwrap_or("the model's"), "seconds": secs, "scans_per_minute": a.scans as f64 * 60.0 / secs,
            "peak_rss_mib": peak, "threads": rayon::current_num_threads(),
            "stage_seconds_mean": stopped["stage_seconds_mean"].clone(),
        });
        out!("{}", serde_json::to_string(&row)?);
        rows.push(row);
        std::fs::remove_dir_all(&root)?;
    }
    if let Some(p) = &a.json {
        rigsynth::atomic::write_file(p, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    }
    Ok(true)
}

/// A work folder: `dir` when given (kept), else a temporary one removed on drop.
struct WorkDir {
    path: PathBuf,
    remove: bool,
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        if self.remove {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

fn tempfile_dir(dir: Option<&std::path::Path>, tag: &str) -> anyhow::Result<WorkDir> {
    match dir {
        Some(d) => {
            std::fs::create_dir_all(d)?;
            Ok(WorkDir {
                path: d.to_path_buf(),
                remove: false,
            })
        }
        None => {
            let p = std::env::temp_dir().join(format!("rigsynth-bench-{tag}-{}", std::process::id()));
            std::fs::create_dir_all(&p)?;
            Ok(WorkDir { path: p, remove: true })
        }
    }
}

/// A held-out procedural identity generated at `scan_vertices` (another grid: another
/// topology), made into a raw scan (triangulated, shuffled, 0.05 mm noise, a 12 mm hole, a neck
/// and a plate), with the model's landmarks clicked with 0.3 mm noise, registered onto a model
/// trained at `template_vertices` on the other identities.
fn bench_register(a: &RegisterBenchArgs) -> anyhow::Result<bool> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use rigsynth::mesh::procrustes::Similarity;
    use rigsynth::mesh::{norm, sub};
    use rigsynth::register::simulate::{raw_scan, RawScan};
    use rigsynth::register::surface::Surface;
    use rigsynth::register::{register, Landmarks, RegisterSettings};
    if a.identities < 3 {
        bail!("--identities must be at least 3");
    }
    let t = Instant::now();
    let ds = generate(&GeneratorConfig {
        identities: a.identities,
        expressions: a.expressions,
        vertices: a.template_vertices,
        seed: 1,
    })?;
    let model = train(
        &ds,
        &TrainSettings {
            exclude: vec![ds.identities[0].clone()],
            ..Default::default()
        },
    )?;
    let fine = generate(&GeneratorConfig {
        identities: 1,
        expressions: 2,
        vertices: a.scan_vertices,
        seed: 1,
    })?;
    let clean = fine.template.with_points(fine.shape_points(0, 0));
    let c = clean.points[fine.landmarks["cheek_L"] as usize];
    let scan = raw_scan(
        &clean,
        &RawScan {
            noise: 0.05,
            hole: Some(([c[0] + 12.0, c[1] - 18.0, c[2]], 12.0)),
            extra_geometry: true,
            shuffle: true,
            seed: 2,
        },
    );
    let truth = ds.shape_points(0, 0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let click = Normal::new(0.0, 0.3)?;
    let landmarks = Landmarks {
        file: None,
        units: rigsynth::dataset::Units::Mm,
        points: model
            .info
            .landmarks
            .iter()
            .map(|(k, &v)| (k.clone(), truth[v as usize].map(|x| x + click.sample(&mut rng))))
            .collect(),
    };
    let setup_s = t.elapsed().as_secs_f64();
    eprintln!(
        "bench register: {} scan vertices onto a {}-vertex template (setup {setup_s:.1} s) ...",
        scan.n_vertices(),
        model.n_vertices()
    );
    let settings = RegisterSettings::default();
    let mut best: Option<rigsynth::register::Registration> = None;
    let mut totals = Vec::new();
    for _ in 0..a.repeat.max(1) {
        let t = Instant::now();
        let r = register(&model, &scan, Some(&landmarks), &settings)?;
        let s = t.elapsed().as_secs_f64();
        totals.push(s);
        if best.as_ref().is_none_or(|b| s < b.report.seconds_total) {
            best = Some(r);
        }
    }
    let reg = best.context("no registration")?;
    let face = &model.eval_vertices;
    let surface = Surface::new(&ds.template.with_points(truth.clone()), &Similarity::identity()).context("empty truth")?;
    let vertex_err = face
        .iter()
        .map(|&v| norm(sub(reg.mesh.points[v as usize], truth[v as usize])))
        .sum::<f64>()
        / face.len() as f64;
    let surface_err = face
        .iter()
        .map(|&v| surface.closest(reg.mesh.points[v as usize]).distance)
        .sum::<f64>()
        / face.len() as f64;
    let row = serde_json::json!({
        "scan_vertices": scan.n_vertices(), "scan_faces": scan.n_faces(), "template_vertices": model.n_vertices(),
        "total_s": totals, "stages_s": reg.report.stages, "levels": reg.report.nicp_levels,
        "vertex_error_mm": vertex_err, "surface_error_mm": surface_err, "quality": reg.report.quality,
        "threads": rayon::current_num_threads(), "peak_rss_mib": peak_rss_mib(),
    });
    out!("{}", serde_json::to_string(&row)?);
    if let Some(p) = &a.json {
        rigsynth::atomic::write_file(p, serde_json::to_string_pretty(&row)?.as_bytes())?;
    }
    Ok(true)
}
