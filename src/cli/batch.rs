//! `rigsynth batch`: many scans → caches for farm jobs, sharded, idempotent.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use crate::cli::synth::JobFlags;
use rigsynth::model::load_model;
use rigsynth::pipeline::batch::{run_batch, Outcome};
use rigsynth::pipeline::inputs::{expand, Shard};
use rigsynth::pipeline::stages::{PipelineSettings, StageCounts};
use rigsynth::synth::ModelContext;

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
    /// Workers per pipeline stage (each job also uses rayon threads across expressions).
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    #[command(flatten)]
    pub job: JobFlags,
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
    a.job.validate()?;
    let scans = expand(&a.inputs)?;
    let shard = a.shard.unwrap_or(Shard::ALL);
    let t0 = Instant::now();
    let model = load_model(&a.model, true)?;
    let job = a.job.job_settings(&model)?;
    let ctx = ModelContext::new(&model, &job.synth.solve, job.synth.coarse_weight);
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let pipeline = PipelineSettings {
        workers: StageCounts::all(a.workers),
        ..PipelineSettings::default()
    };
    let summary = run_batch(&ctx, &scans, shard, &a.out, &pipeline, &job, |o| match &o.outcome {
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
    let shard_note = if shard.count > 1 {
        format!(" (shard {}/{} of {} inputs)", shard.index, shard.count, scans.len())
    } else {
        String::new()
    };
    println!("{summary}{shard_note} in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(summary.failed == 0)
}
