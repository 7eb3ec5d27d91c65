//! `rigsynth bench`: the benchmarks whose figures go into `docs/performance.md`.
//!
//! Every size runs in a child process of its own so that its peak memory (VmHWM) is its own.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, Subcommand};

use rigsynth::dataset::synth::{generate, SynthConfig};
use rigsynth::model::{train, TrainSettings};
use rigsynth::synth::{synthesize, Method, ModelContext, SynthSettings};

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Training time and peak memory per vertex count (procedural data generated in memory).
    Train(BenchArgs),
    /// Per-stage synthesis times of a full rig per vertex count and method.
    Synth(BenchArgs),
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
    /// Internal: run one size in this process and print one JSON line.
    #[arg(long, hide = true)]
    pub child: bool,
}

/// Peak resident memory of this process so far, in MiB (Linux; 0 elsewhere).
fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)).and_then(|k| k.parse::<f64>().ok()))
        .map_or(0.0, |kib| kib / 1024.0)
}

fn current_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).and_then(|l| l.split_whitespace().nth(1)).and_then(|k| k.parse::<f64>().ok()))
        .map_or(0.0, |kib| kib / 1024.0)
}

pub fn run(cmd: BenchCommand) -> anyhow::Result<bool> {
    let (kind, a) = match cmd {
        BenchCommand::Train(a) => ("train", a),
        BenchCommand::Synth(a) => ("synth", a),
    };
    if a.child {
        let v = *a.vertices.first().context("no vertex count")?;
        let line = match kind {
            "train" => child_train(v, a.identities, a.expressions)?,
            _ => child_synth(v, a.identities, a.expressions)?,
        };
        println!("{line}");
        return Ok(true);
    }
    let exe = std::env::current_exe()?;
    let mut rows = Vec::new();
    for &v in &a.vertices {
        eprintln!("bench {kind}: {v} vertices, {} identities × {} expressions ...", a.identities, a.expressions);
        let out = Command::new(&exe)
            .args(["-q", "bench", kind, "--child", "--vertices", &v.to_string(), "--identities", &a.identities.to_string(), "--expressions", &a.expressions.to_string()])
            .output()?;
        if !out.status.success() {
            bail!("the {v}-vertex run failed: {}", String::from_utf8_lossy(&out.stderr));
        }
        let row: serde_json::Value = serde_json::from_slice(out.stdout.trim_ascii()).context("bad child output")?;
        println!("{}", serde_json::to_string(&row)?);
        rows.push(row);
    }
    if let Some(p) = &a.json {
        rigsynth::atomic::write_file(p, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    }
    Ok(true)
}

fn child_train(v: usize, ni: usize, ne: usize) -> anyhow::Result<String> {
    let t0 = Instant::now();
    let ds = generate(&SynthConfig { identities: ni, expressions: ne, vertices: v, seed: 1 })?;
    let gen_s = t0.elapsed().as_secs_f64();
    let before = current_rss_mib();
    let t1 = Instant::now();
    let model = train(&ds, &TrainSettings::default())?;
    let train_s = t1.elapsed().as_secs_f64();
    Ok(serde_json::to_string(&serde_json::json!({
        "vertices": ds.n_vertices(), "identities": ni, "expressions": ne,
        "generate_s": gen_s, "train_s": train_s, "stages_s": model.info.seconds,
        "dataset_rss_mib": before, "peak_rss_mib": peak_rss_mib(),
        "patches": model.layout.n_patches(), "markers": model.markers.len(),
    }))?)
}

fn child_synth(v: usize, ni: usize, ne: usize) -> anyhow::Result<String> {
    let ds = generate(&SynthConfig { identities: ni, expressions: ne, vertices: v, seed: 1 })?;
    let held = ds.identities[ni - 1].clone();
    let model = train(&ds, &TrainSettings { exclude: vec![held], ..Default::default() })?;
    let s = SynthSettings::default();
    let t0 = Instant::now();
    let ctx = ModelContext::new(&model, &s.solve, s.coarse_weight);
    let ctx_s = t0.elapsed().as_secs_f64();
    let neutral = ds.template.with_points(ds.shape_points(ni - 1, ds.neutral));
    let all: Vec<usize> = (0..model.n_expressions()).collect();
    let mut methods = serde_json::Map::new();
    for m in [Method::GlobalLocal, Method::Global, Method::Transfer] {
        let t = Instant::now();
        let rig = synthesize(&ctx, &neutral, &all, m, &s)?;
        methods.insert(m.name().to_string(), serde_json::json!({"total_s": t.elapsed().as_secs_f64(), "stages_s": rig.seconds}));
    }
    Ok(serde_json::to_string(&serde_json::json!({
        "vertices": ds.n_vertices(), "identities": ni - 1, "expressions": ne, "model_context_s": ctx_s,
        "methods": methods, "peak_rss_mib": peak_rss_mib(), "threads": rayon::current_num_threads(),
    }))?)
}
