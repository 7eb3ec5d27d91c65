//! `rigsynth batch`: many scans → caches for farm jobs, sharded (explicitly or from the
//! scheduler), idempotent, a JSON summary per shard; `batch --collect` merges the summaries.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use clap::Args;

use crate::cli::synth::JobFlags;
use rigsynth::model::load_model;
use rigsynth::pipeline::batch::{run_batch, Outcome};
use rigsynth::pipeline::batch_report::collect;
use rigsynth::pipeline::inputs::{expand, Shard};
use rigsynth::pipeline::scheduler::{shard_from_env, ShardSource};
use rigsynth::pipeline::shard_summary::{self, Counts, RunInfo, ShardInfo, ShardSummary, SCHEDULER_VARS};
use rigsynth::pipeline::stages::{PipelineSettings, StageCounts};
use rigsynth::pipeline::stop_signal;
use rigsynth::synth::ModelContext;

#[derive(Debug, Args)]
pub struct BatchArgs {
    /// The trained model file (loaded once, memory-mapped, shared by the workers).
    #[arg(long, required_unless_present = "collect")]
    pub model: Option<PathBuf>,
    /// Output folder; each scan's rig goes to OUT/<file stem of the scan>/, the shard's summary
    /// to OUT/.rigsynth-batch/shard-<I>-of-<N>.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Only shard I of N (0 ≤ I < N): the scans at positions ≡ I (mod N) of the sorted input
    /// list. `auto`: from the scheduler (Slurm array: SLURM_ARRAY_TASK_ID of
    /// SLURM_ARRAY_TASK_COUNT; Kubernetes indexed Job: JOB_COMPLETION_INDEX; AWS Batch:
    /// AWS_BATCH_JOB_ARRAY_INDEX; the last two need --shard-count).
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<ShardArg>,
    /// With `--shard auto`: the number of shards (Kubernetes `completions`, the AWS Batch
    /// array size, or a Slurm array that does not run 0..N-1, e.g. one index re-submitted).
    /// With `--collect`: which summaries to merge when several shard counts are present.
    #[arg(long)]
    pub shard_count: Option<usize>,
    /// Merge the shard summaries in OUT/.rigsynth-batch/ into OUT/.rigsynth-batch/report.json
    /// and exit 1 when a shard is missing or a scan failed (no model or inputs needed).
    #[arg(long, conflicts_with_all = ["shard", "inputs"])]
    pub collect: bool,
    /// Workers per pipeline stage (each job also uses rayon threads across expressions).
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    #[command(flatten)]
    pub job: JobFlags,
    /// Scans: mesh files, folders (their mesh files, not recursive), or list files
    /// (`@list.txt` or a `.txt` file: one path per line, relative to the list's folder).
    #[arg(required_unless_present = "collect")]
    pub inputs: Vec<PathBuf>,
}

/// A `--shard` value.
#[derive(Clone, Copy, Debug)]
pub enum ShardArg {
    /// `I/N`.
    Fixed(Shard),
    /// `auto`: from the scheduler's environment.
    Auto,
}

fn parse_shard(s: &str) -> Result<ShardArg, String> {
    if s == "auto" {
        return Ok(ShardArg::Auto);
    }
    Shard::parse(s).map(ShardArg::Fixed).map_err(|e| format!("{e}, or auto"))
}

pub fn run(a: BatchArgs, quiet: bool) -> anyhow::Result<bool> {
    if a.collect {
        return run_collect(&a, quiet);
    }
    if a.workers == 0 {
        anyhow::bail!("--workers must be at least 1");
    }
    let (shard, source) = match (a.shard, a.shard_count) {
        (Some(ShardArg::Auto), count) => shard_from_env(|k| std::env::var(k).ok(), count)?,
        (_, Some(_)) => anyhow::bail!("--shard-count goes with --shard auto (or --collect)"),
        (Some(ShardArg::Fixed(s)), None) => (s, ShardSource::Explicit),
        (None, None) => (Shard::ALL, ShardSource::Explicit),
    };
    let model_path = a.model.clone().unwrap_or_default();
    a.job.validate()?;
    let scans = expand(&a.inputs)?;
    // Installed before the model is loaded: a task cancelled while loading still writes its
    // summary (every scan not started).
    let stop = stop_signal::install()?;
    let started_unix = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let t0 = Instant::now();
    let model = load_model(&model_path, true)?;
    let job = a.job.job_settings(&model)?;
    let ctx = ModelContext::new(&model, &job.synth.solve, job.synth.coarse_weight);
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let pipeline = PipelineSettings {
        workers: StageCounts::all(a.workers),
        ..PipelineSettings::default()
    };
    let run = run_batch(&ctx, &scans, shard, &a.out, &pipeline, &job, &stop, |o| match &o.outcome {
        Outcome::Done { dir } => {
            if !quiet {
                out!("done     {} → {}", o.scan.display(), dir.display());
            }
        }
        Outcome::Skipped { dir } => {
            if !quiet {
                out!("skipped  {} ({} is up to date)", o.scan.display(), dir.display());
            }
        }
        Outcome::Failed { stage, error } => eprintln!("failed   {} [{}]: {error}", o.scan.display(), stage.name()),
    });
    for p in &run.cleared {
        tracing::info!("{}: cleared, left by a killed earlier run", p.display());
    }
    let summary = run.summary;
    let seconds = t0.elapsed().as_secs_f64();
    let record = ShardSummary {
        format: shard_summary::FORMAT.into(),
        shard: ShardInfo {
            index: shard.index,
            count: shard.count,
            source,
        },
        model: model_path,
        model_id: model.info.content_hash.clone(),
        out: a.out.clone(),
        inputs: scans.len(),
        counts: Counts::of(&run.records),
        run: RunInfo {
            host: shard_summary::host_name(),
            pid: std::process::id(),
            started_unix,
            seconds,
            interrupted: stop.load(Ordering::SeqCst),
            scheduler: SCHEDULER_VARS
                .iter()
                .filter_map(|k| std::env::var(k).ok().map(|v| (k.to_string(), v)))
                .collect(),
        },
        scans: run.records,
    };
    let summary_file = shard_summary::summary_path(&a.out, shard);
    record.write(&summary_file)?;
    let shard_note = if shard.count > 1 {
        format!(" (shard {}/{} of {} inputs)", shard.index, shard.count, scans.len())
    } else {
        String::new()
    };
    if !quiet {
        out!("{summary}{shard_note} in {seconds:.1} s; summary {}", summary_file.display());
    }
    Ok(summary.failed == 0 && summary.not_started == 0)
}

/// `batch --collect`: merges the shard summaries of `--out` into its report.
fn run_collect(a: &BatchArgs, quiet: bool) -> anyhow::Result<bool> {
    if a.shard_count == Some(0) {
        anyhow::bail!("--shard-count must be at least 1");
    }
    let report = collect(&a.out, a.shard_count)?;
    let path = report.write(&a.out)?;
    for f in &report.failed {
        eprintln!("failed   {} [{}] (shard {}): {}", f.scan.display(), f.stage, f.shard, f.error);
    }
    for p in &report.problems {
        eprintln!("problem  {p}");
    }
    if !report.missing_shards.is_empty() {
        let list: Vec<String> = report.missing_shards.iter().map(|i| i.to_string()).collect();
        eprintln!(
            "missing  shards {} of {} have no summary (not run yet, still running, or killed)",
            list.join(","),
            report.shards
        );
    }
    if !report.not_started.is_empty() {
        eprintln!(
            "interrupted  {} scans were not started: re-run their shards",
            report.not_started.len()
        );
    }
    if !quiet {
        let c = report.counts;
        out!(
            "{} of {} shards: {} done, {} skipped, {} failed, {} not started; longest shard {:.1} s; report {}",
            report.runs.len(),
            report.shards,
            c.done,
            c.skipped,
            c.failed,
            c.not_started,
            report.max_shard_seconds,
            path.display()
        );
    }
    Ok(report.ok)
}
