//! `rigsynth watch`: the ingest daemon on a root folder.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;

use crate::cli::synth::JobFlags;
use rigsynth::daemon::config::{host_name, schema, WatchConfig};
use rigsynth::daemon::root::Root;
use rigsynth::daemon::server::Server;
use rigsynth::daemon::status::Status;
use rigsynth::daemon::watch::{watch, Event, WatchSettings};
use rigsynth::model::load_model;
use rigsynth::pipeline::stages::{PipelineSettings, StageCounts, StageLoad};

#[derive(Debug, Args)]
pub struct WatchArgs {
    /// The config file (TOML; every setting documented in docs/operations.md). Flags override
    /// its top-level settings.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The root folder: ingest/ processing/ done/ failed/ out/ journal/ (created when missing)
    /// [default: watch_dirs].
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// The trained model file (read into memory and verified by its content hash; a new file at
    /// this path is switched to between jobs).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Status endpoint address (/healthz, /metrics, /jobs), or "off" [default: 127.0.0.1:9478].
    #[arg(long)]
    pub listen: Option<String>,
    /// This daemon's name in the journal (one daemon per name) [default: the host name].
    #[arg(long)]
    pub node: Option<String>,
    /// Workers for every pipeline stage (the config file can set each stage).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Milliseconds between listings of the ingest folders [default: 1000].
    #[arg(long)]
    pub poll_ms: Option<u64>,
    /// Milliseconds a file's size and mtime must stay unchanged before it is claimed
    /// [default: 2000].
    #[arg(long)]
    pub stable_ms: Option<u64>,
    /// Polling only: no file system events (for network shares where inotify sees nothing).
    #[arg(long)]
    pub poll_only: bool,
    /// Exit (0) once the ingest folders hold no scan and nothing is in flight.
    #[arg(long)]
    pub exit_when_idle: bool,
    /// Print the config file's JSON Schema and exit.
    #[arg(long)]
    pub print_config_schema: bool,
    #[command(flatten)]
    pub job: JobFlags,
}

pub fn run(a: WatchArgs, quiet: bool, json: bool) -> anyhow::Result<bool> {
    if a.print_config_schema {
        out!("{:#}", schema());
        return Ok(true);
    }
    let mut config = match &a.config {
        Some(f) => WatchConfig::load(f)?,
        None => WatchConfig::default(),
    };
    if let Some(r) = &a.root {
        config.root = r.clone();
    }
    if let Some(m) = &a.model {
        config.model = Some(m.clone());
    }
    if let Some(l) = &a.listen {
        config.listen = l.clone();
    }
    if let Some(n) = &a.node {
        config.node = Some(n.clone());
    }
    if let Some(w) = a.workers {
        if w == 0 {
            anyhow::bail!("--workers must be at least 1");
        }
        config.workers = StageCounts::all(w);
    }
    if let Some(p) = a.poll_ms {
        config.poll_ms = p;
    }
    if let Some(s) = a.stable_ms {
        config.stable_ms = s;
    }
    if a.poll_only {
        config.notify = false;
    }
    a.job.validate()?;
    let source = a.config.clone().unwrap_or_else(|| PathBuf::from("the command line"));
    config.job = config.job.overlay(&a.job.options());
    config.validate(&source)?;
    let Some(model_path) = config.model.clone() else {
        anyhow::bail!("no model: give --model MODEL or `model = \"…\"` in the config file");
    };
    let node = config.node.clone().unwrap_or_else(host_name);
    a.job.tuning.settings()?;
    let root = Root::open_with(&config.root, &config.ingest.iter().map(|f| f.path.clone()).collect::<Vec<_>>())?;
    // Idle status connections must never exhaust the descriptors the pipeline needs.
    match rigsynth::daemon::server::raise_open_file_limit() {
        Ok((before, after)) if after > before => tracing::info!("open-file limit raised from {before} to {after}"),
        Ok(_) => {}
        Err(e) => tracing::warn!("cannot raise the open-file limit: {e}"),
    }
    let model = load_model(&model_path, true)?;
    let synth = a.job.tuning.settings_for(&model)?;
    let settings = WatchSettings {
        node: node.clone(),
        poll: Duration::from_millis(config.poll_ms),
        stable: Duration::from_millis(config.stable_ms),
        notify: config.notify,
        lease: Duration::from_secs(config.lease_s),
        pipeline: PipelineSettings {
            workers: config.workers,
            retries: config.retries,
            retry_delay: Duration::from_millis(config.retry_delay_ms),
            one_scan_per_cache: true,
        },
        options: config.ingest.iter().map(|f| config.job.overlay(&f.job)).collect(),
        synth,
        overrides: a.job.tuning.overrides(),
        exit_when_idle: a.exit_when_idle,
        model_path: Some(model_path.clone()),
    };
    // Every folder's options must resolve against the model before anything is claimed.
    for (f, o) in config.ingest.iter().zip(&settings.options) {
        o.settings(&model, &settings.synth, &source)
            .map_err(|e| anyhow::anyhow!("ingest folder {}: {e}", f.path.display()))?;
    }
    let load = Arc::new(StageLoad::default());
    let status = Arc::new(Status::new(&node, &root.dir.display().to_string(), Arc::clone(&load)));
    let stop = Arc::new(AtomicBool::new(false));
    let wake = crossbeam_channel::bounded::<()>(1);
    let site = rigsynth::review::Site {
        out: root.out.clone(),
        title: format!("rigsynth watch — {node}: {}", root.dir.display()),
        show_queue: true,
    };
    let server = Server::start(&config.listen, Arc::clone(&status), Arc::clone(&stop), wake.0.clone(), Some(site))?;
    if !quiet {
        let folders: Vec<String> = root.ingest_folders.iter().map(|(_, p)| p.display().to_string()).collect();
        let w = config.workers;
        let workers = [w.ingest, w.register, w.global_fit, w.local_expression, w.local_identity, w.export];
        if json {
            out!(
                "{}",
                serde_json::json!({"state": "watching", "node": node, "ingest": folders, "workers": workers, "status": server.addr.map(|a| format!("http://{a}"))})
            );
        } else {
            let listen = server.addr.map(|a| format!(", status on http://{a}")).unwrap_or_default();
            out!(
                "watching {} (node {node}, workers per stage {workers:?}{listen})",
                folders.join(", ")
            );
        }
    }
    let summary = watch(model, &root, &settings, &stop, wake, &status, &load, |e| {
        log_event(e, &node, quiet, json)
    });
    server.shutdown();
    if !quiet {
        match (&summary, json) {
            (Ok(s), false) => out!("stopped: {} done, {} failed", s.done, s.failed),
            (Ok(s), true) => out!(
                "{}",
                serde_json::json!({"state": "stopped", "node": node, "done": s.done, "failed": s.failed, "stage_seconds_mean": status.stage_means()})
            ),
            (Err(_), false) => out!("stopped on an error"),
            (Err(e), true) => out!("{}", serde_json::json!({"state": "stopped", "node": node, "error": e.to_string()})),
        }
    }
    summary?;
    Ok(true)
}

/// One line per job state change: human-readable, or a JSON object with `--log-format json`.
fn log_event(e: &Event, node: &str, quiet: bool, json: bool) {
    if json {
        let mut o = serde_json::json!({
            "time": rigsynth::daemon::failure::rfc3339(std::time::SystemTime::now()),
            "node": node,
            "state": e.state(),
            "scan": e.scan().display().to_string(),
        });
        match e {
            Event::Claimed { recovered, .. } => o["recovered"] = (*recovered).into(),
            Event::Stage { stage, .. } => o["stage"] = stage.name().into(),
            Event::Retrying { attempt, error, .. } => {
                o["attempt"] = (*attempt).into();
                o["error"] = error.clone().into();
            }
            Event::Done { cache, .. } => o["cache"] = cache.display().to_string().into(),
            Event::Failed { stage, error, .. } => {
                o["stage"] = stage.name().into();
                o["error"] = error.clone().into();
            }
            Event::TakenOver { from, .. } => o["from"] = from.clone().into(),
            Event::Blocked { error, .. } | Event::ModelRefused { error, .. } => o["error"] = error.clone().into(),
            Event::ModelReloaded { from, to, .. } => {
                o["from"] = from.clone().into();
                o["to"] = to.clone().into();
            }
            Event::Returned { .. } | Event::Vanished { .. } | Event::Swept { .. } => {}
        }
        if matches!(e, Event::Failed { .. } | Event::Blocked { .. } | Event::ModelRefused { .. }) || !quiet {
            out!("{o}");
        }
        return;
    }
    match e {
        Event::Failed { scan, stage, error } => eprintln!("failed   {} [{}]: {error}", scan.display(), stage.name()),
        Event::Blocked { scan, error } => eprintln!("blocked  {}: {error}", scan.display()),
        Event::ModelRefused { model, error } => eprintln!("model    {} refused: {error}", model.display()),
        _ if quiet => {}
        Event::Claimed { scan, recovered } => out!(
            "claimed  {}{}",
            scan.display(),
            if *recovered {
                " (left in processing by an earlier run)"
            } else {
                ""
            }
        ),
        Event::Stage { scan, stage } => out!("stage    {} {}", scan.display(), stage.name()),
        Event::Retrying { scan, attempt, error } => out!("retrying {} (attempt {attempt}): {error}", scan.display()),
        Event::Done { scan, cache, skipped } => out!(
            "done     {} → {}{}",
            scan.display(),
            cache.display(),
            if *skipped { " (already up to date)" } else { "" }
        ),
        Event::Returned { scan } => out!("returned {} (not started; back in its ingest folder)", scan.display()),
        Event::TakenOver { scan, from } => out!(
            "takeover {} (claimed by {from}, whose heartbeat stopped; back in its ingest folder)",
            scan.display()
        ),
        Event::Vanished { scan } => out!("vanished {} (deleted after its claim; nothing to process)", scan.display()),
        Event::Swept { path } => out!("swept    {} (a temporary of a dead process)", path.display()),
        Event::ModelReloaded { model, from, to } => {
            out!("model    {} reloaded: {from} → {to} (used from the next job on)", model.display())
        }
    }
}
