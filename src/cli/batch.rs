//! `rigsynth batch`: many scans → caches for farm jobs, sharded, idempotent.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use crate::cli::synth::{parse_method, parse_units, SynthFlags};
use rigsynth::cache::CacheFormat;
use rigsynth::dataset::Units;
use rigsynth::model::load_model;
use rigsynth::pipeline::batch::{run_batch, Outcome};
use rigsynth::pipeline::inputs::{expand, Shard};
use rigsynth::pipeline::job::JobSettings;
use rigsynth::synth::rig::expression_indices;
use rigsynth::synth::{Method, ModelContext};

#[derive(Debug, Args)]
pub struct BatchArgs {
    /// The trained model file (loaded once, memory-mapped, shared by the workers).
    #[arg(long)]
    pub model: PathBuf,
    /// Output folder; each scan's rig goes to OUT/<file stem of the scan>/.
    #[arg(long)]
    pub out: PathBuf,
    /// Only shard I of N (0 ≤ I < N): the scans at positions ≡ I (mod N) of the sorted input
    /// list, e.g. `--shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<Shard>,
    /// Scans processed at once (each also uses rayon threads across expressions).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Synthesis method.
    #[arg(long, default_value = "global-local", value_parser = parse_method)]
    pub method: Method,
    /// Only these expressions (comma-separated model names); default: all.
    #[arg(long, value_delimiter = ',')]
    pub expressions: Vec<String>,
    /// Cache formats, comma-separated: glb, gltf, usda, exr, obj, preview (the manifest is
    /// always written).
    #[arg(long, default_value = "glb,usda,exr,preview")]
    pub formats: String,
    /// Units of the scans' coordinates.
    #[arg(long, default_value = "mm", value_parser = parse_units)]
    pub units: Units,
    #[command(flatten)]
    pub tuning: SynthFlags,
    /// Scans: mesh files, folders (their mesh files, not recursive), or list files
    /// (`@list.txt` or a `.txt` file: one path per line, relative to the list's folder).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    Shard::parse(s).map_err(|e| e.to_string())
}

pub fn run(a: BatchArgs, quiet: bool) -> anyhow::Result<bool> {
    if a.workers == 0 {
        anyhow::bail!("--workers must be at least 1");
    }
    let formats = CacheFormat::parse_list(&a.formats)?;
    let settings = a.tuning.settings()?;
    let scans = expand(&a.inputs)?;
    let shard = a.shard.unwrap_or(Shard::ALL);
    let t0 = Instant::now();
    let model = load_model(&a.model, false)?;
    let expressions = expression_indices(&model, &a.expressions)?;
    let ctx = ModelContext::new(&model, &settings.solve, settings.coarse_weight);
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let job = JobSettings { expressions, method: a.method, synth: settings, formats, units: a.units };
    let summary = run_batch(&ctx, &scans, shard, &a.out, a.workers, &job, |o| match &o.outcome {
        Outcome::Done { dir } => {
            if !quiet {
                println!("done     {} → {}", o.scan.display(), dir.display());
            }
        }
        Outcome::Skipped { dir } => {
            if !quiet {
                println!("skipped  {} ({} is up to date)", o.scan.display(), dir.display());
            }
        }
        Outcome::Failed { stage, error } => eprintln!("failed   {} [{}]: {error}", o.scan.display(), stage.name()),
    });
    let shard_note = if shard.count > 1 { format!(" (shard {}/{} of {} inputs)", shard.index, shard.count, scans.len()) } else { String::new() };
    println!("{summary}{shard_note} in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(summary.failed == 0)
}
