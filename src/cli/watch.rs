//! `rigsynth watch`: the ingest daemon on a root folder.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;

use crate::cli::synth::{parse_method, parse_units, SynthFlags};
use rigsynth::cache::CacheFormat;
use rigsynth::daemon::root::Root;
use rigsynth::daemon::watch::{watch, Event, WatchSettings};
use rigsynth::dataset::Units;
use rigsynth::model::load_model;
use rigsynth::pipeline::job::JobSettings;
use rigsynth::synth::rig::expression_indices;
use rigsynth::synth::{Method, ModelContext};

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
    /// Synthesis method.
    #[arg(long, default_value = "global-local", value_parser = parse_method)]
    pub method: Method,
    /// Only these expressions (comma-separated model names); default: all.
    #[arg(long, value_delimiter = ',')]
    pub expressions: Vec<String>,
    /// Cache formats, comma-separated: glb, gltf, usda, exr, obj, preview.
    #[arg(long, default_value = "glb,usda,exr,preview")]
    pub formats: String,
    /// Units of the scans' coordinates.
    #[arg(long, default_value = "mm", value_parser = parse_units)]
    pub units: Units,
    #[command(flatten)]
    pub tuning: SynthFlags,
}

pub fn run(a: WatchArgs, quiet: bool) -> anyhow::Result<bool> {
    if a.workers == 0 {
        anyhow::bail!("--workers must be at least 1");
    }
    let formats = CacheFormat::parse_list(&a.formats)?;
    let settings = a.tuning.settings()?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let root = Root::open(&a.root)?;
    let model = load_model(&a.model, false)?;
    let expressions = expression_indices(&model, &a.expressions)?;
    let ctx = ModelContext::new(&model, &settings.solve, settings.coarse_weight);
    let job = JobSettings { expressions, method: a.method, synth: settings, formats, units: a.units };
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
