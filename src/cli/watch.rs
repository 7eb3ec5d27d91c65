//! `rigsynth watch`: the ingest daemon on a root folder.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;

use crate::cli::synth::JobFlags;
use rigsynth::daemon::root::Root;
use rigsynth::daemon::watch::{watch, Event, WatchSettings};
use rigsynth::model::load_model;
use rigsynth::synth::ModelContext;

#[derive(Debug, Args)]
pub struct WatchArgs {
    /// The root folder: ingest/ processing/ done/ failed/ out/ (created when missing).
    #[arg(long, default_value = "watch_dirs")]
    pub root: PathBuf,
    /// The trained model file (loaded once, memory-mapped).
    #[arg(long)]
    pub model: PathBuf,
    /// Scans processed at once.
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Milliseconds between listings of ingest/.
    #[arg(long, default_value_t = 1000)]
    pub poll_ms: u64,
    /// Milliseconds a file's size and mtime must stay unchanged before it is claimed.
    #[arg(long, default_value_t = 2000)]
    pub stable_ms: u64,
    /// Exit (0) once ingest/ holds no scan and nothing is in flight.
    #[arg(long)]
    pub exit_when_idle: bool,
    #[command(flatten)]
    pub job: JobFlags,
}

pub fn run(a: WatchArgs, quiet: bool) -> anyhow::Result<bool> {
    if a.workers == 0 {
        anyhow::bail!("--workers must be at least 1");
    }
    a.job.validate()?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let root = Root::open(&a.root)?;
    let model = load_model(&a.model, false)?;
    let job = a.job.job_settings(&model)?;
    let ctx = ModelContext::new(&model, &job.synth.solve, job.synth.coarse_weight);
    let ws = WatchSettings { workers: a.workers, poll: Duration::from_millis(a.poll_ms), stable: Duration::from_millis(a.stable_ms), exit_when_idle: a.exit_when_idle };
    if !quiet {
        println!("watching {} ({} workers)", root.ingest.display(), ws.workers);
    }
    let summary = watch(&ctx, &root, &ws, &job, &stop, |e| match e {
        Event::Claimed { scan, recovered } => {
            if !quiet {
                println!("claimed  {}{}", scan.display(), if *recovered { " (left in processing by an earlier run)" } else { "" });
            }
        }
        Event::Done { scan, cache, skipped } => {
            if !quiet {
                println!("done     {} → {}{}", scan.display(), cache.display(), if *skipped { " (already up to date)" } else { "" });
            }
        }
        Event::Failed { scan, stage, error } => eprintln!("failed   {} [{}]: {error}", scan.display(), stage.name()),
        Event::Returned { scan } => {
            if !quiet {
                println!("returned {} (not started; back in ingest/)", scan.display());
            }
        }
    })?;
    if !quiet {
        println!("stopped: {} done, {} failed", summary.done, summary.failed);
    }
    Ok(true)
}
