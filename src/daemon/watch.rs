//! The daemon's loop: poll `ingest/`, claim stable scans while a worker slot is free, process
//! them on a bounded pool, move each to `done/` or `failed/`, until told to stop.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, TrySendError};

use super::failure::ErrorReport;
use super::name_lock::NameLocks;
use super::root::{Root, RootError};
use super::stability::Stability;
use crate::pipeline::job::{self, JobSettings, Stage};
use crate::synth::ModelContext;

/// How the daemon runs.
#[derive(Clone, Debug)]
pub struct WatchSettings {
    /// Scans processed at once (at least 1).
    pub workers: usize,
    /// Time between listings of `ingest/`.
    pub poll: Duration,
    /// How long a file's size and mtime must stay unchanged before it is claimed.
    pub stable: Duration,
    /// Return once `ingest/` holds no scan and nothing is in flight.
    pub exit_when_idle: bool,
}

/// A job state change, one per log line.
#[derive(Clone, Debug)]
pub enum Event {
    /// Claimed into `processing/` (or found there at start-up: `recovered`).
    Claimed { scan: PathBuf, recovered: bool },
    /// The cache is complete in `out/` and the scan is in `done/`.
    Done { scan: PathBuf, cache: PathBuf, skipped: bool },
    /// The scan is in `failed/` with its error report.
    Failed { scan: PathBuf, stage: Stage, error: String },
    /// Stopping: a claimed scan that was not started went back to `ingest/`.
    Returned { scan: PathBuf },
}

/// Counts of a daemon run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WatchSummary {
    pub done: usize,
    pub failed: usize,
}

/// Errors that stop the daemon (a scan's failure does not: it goes to `failed/`).
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    #[error(transparent)]
    Root(#[from] RootError),
}

/// Runs the daemon on `root` until `stop` is set (then in-flight scans finish and claimed,
/// unstarted ones go back to `ingest/`) or, with `exit_when_idle`, until there is nothing to do.
pub fn watch(ctx: &ModelContext<'_>, root: &Root, settings: &WatchSettings, job: &JobSettings, stop: &AtomicBool, mut log: impl FnMut(&Event)) -> Result<WatchSummary, WatchError> {
    let workers = settings.workers.max(1);
    let mut summary = WatchSummary::default();
    let mut pending: VecDeque<PathBuf> = VecDeque::new();
    for s in Root::scans_in(&root.processing)? {
        log(&Event::Claimed { scan: s.path.clone(), recovered: true });
        pending.push_back(s.path);
    }
    let (job_tx, job_rx) = bounded::<PathBuf>(workers);
    let (ev_tx, ev_rx) = bounded::<Event>(workers);
    let mut tracker = Stability::new(settings.stable);
    let mut in_flight = 0usize;
    let locks = NameLocks::new();
    let locks = &locks;
    let count = |e: &Event, summary: &mut WatchSummary| match e {
        Event::Done { .. } => summary.done += 1,
        Event::Failed { .. } => summary.failed += 1,
        _ => {}
    };
    let result = std::thread::scope(|s| -> Result<(), WatchError> {
        for _ in 0..workers {
            let job_rx = job_rx.clone();
            let ev_tx = ev_tx.clone();
            s.spawn(move || {
                for scan in job_rx {
                    if ev_tx.send(process(ctx, root, &scan, job, locks)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(ev_tx);
        let result = (|| -> Result<(), WatchError> {
            loop {
                if stop.load(Ordering::SeqCst) {
                    return Ok(());
                }
                while let Some(scan) = pending.pop_front() {
                    match job_tx.try_send(scan) {
                        Ok(()) => in_flight += 1,
                        Err(TrySendError::Full(scan) | TrySendError::Disconnected(scan)) => {
                            pending.push_front(scan);
                            break;
                        }
                    }
                }
                let listing = Root::scans_in(&root.ingest)?;
                // Claim only while a slot is free: backpressure keeps the rest in ingest/.
                if in_flight + pending.len() < workers {
                    for scan in tracker.observe(&listing, Instant::now()) {
                        if in_flight + pending.len() >= workers {
                            break;
                        }
                        if let Some(claimed) = root.claim(&scan)? {
                            log(&Event::Claimed { scan: claimed.clone(), recovered: false });
                            pending.push_back(claimed);
                        }
                    }
                }
                if settings.exit_when_idle && listing.is_empty() && pending.is_empty() && in_flight == 0 {
                    return Ok(());
                }
                let deadline = Instant::now() + settings.poll;
                // Wait out the poll period, handling outcomes; a freed slot with claimed scans
                // waiting ends the wait early.
                while let Ok(e) = ev_rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                    in_flight -= 1;
                    count(&e, &mut summary);
                    log(&e);
                    if !pending.is_empty() {
                        break;
                    }
                }
            }
        })();
        drop(job_tx);
        for e in ev_rx.iter() {
            count(&e, &mut summary);
            log(&e);
        }
        result
    });
    // Claimed but never started: back to ingest/ for the next start (or another daemon).
    for scan in pending {
        if let Some(name) = scan.file_name() {
            let back = Root::free_name(&root.ingest, &name.to_string_lossy());
            Root::move_to(&scan, &back)?;
            log(&Event::Returned { scan: back });
        }
    }
    result.map(|()| summary)
}

/// One claimed scan (in `processing/`): the cache, then the move to `done/` or `failed/`.
fn process(ctx: &ModelContext<'_>, root: &Root, scan: &Path, settings: &JobSettings, locks: &NameLocks) -> Event {
    let file_name = scan.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let outcome = (|| -> Result<(PathBuf, bool), job::JobError> {
        let name = job::cache_name(scan)?;
        let _writing = locks.lock(&name);
        let sha = job::input_sha256(scan)?;
        if job::cached(&root.out, &name, &sha, &ctx.model.info.content_hash) {
            return Ok((root.out.join(&name), true));
        }
        Ok((job::run_job(ctx, scan, &name, &root.out, settings)?.dir, false))
    })();
    match outcome {
        Ok((cache, skipped)) => {
            let to = Root::free_name(&root.done, &file_name);
            match Root::move_to(scan, &to) {
                Ok(()) => Event::Done { scan: to, cache, skipped },
                Err(e) => Event::Failed { scan: scan.to_path_buf(), stage: Stage::Export, error: e.to_string() },
            }
        }
        Err(e) => {
            let (stage, error) = (e.stage(), e.to_string());
            let to = Root::free_name(&root.failed, &file_name);
            let to_name = to.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            // The report first: after a crash between the two steps the scan is still in
            // processing/ and is redone, rewriting the report.
            let report = ErrorReport::new(&to_name, stage, &error).write(&root.failed.join(format!("{to_name}.error.json")));
            let moved = Root::move_to(scan, &to);
            match report.err().map(|e| e.to_string()).or(moved.err().map(|e| e.to_string())) {
                None => Event::Failed { scan: to, stage, error },
                Some(more) => Event::Failed { scan: scan.to_path_buf(), stage, error: format!("{error}; and then: {more}") },
            }
        }
    }
}
