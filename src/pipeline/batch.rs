//! A batch run: the scans of one shard through the staged pipeline ([`super::stages`]), each
//! scan skipped when its cache is already complete for this input and model, failures reported
//! per scan.
//!
//! A feeder sends the shard's scans into a bounded crossbeam channel, so only as many scans as
//! the pipeline has room for are in memory at any time; the caller's thread drains the
//! pipeline's events, reporting each scan as it finishes.
//!
//! A stop flag (set by SIGTERM/SIGINT: `scancel`, a Kubernetes pod deletion, Ctrl-C) stops the
//! feeder: the scans in flight finish and are installed, the others are reported as not started.
//! A run owns the cache names of its shard: at start it clears what a killed earlier run of them
//! left ([`super::leftovers`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{bounded, unbounded};

use super::inputs::Shard;
use super::job::{self, JobSettings, Stage};
use super::leftovers;
use super::shard_summary::{self, ScanRecord, ScanState};
use super::stages::{run_pipeline, JobInput, Outcome as StageOutcome, PipelineEvent, PipelineSettings, StageLoad};
use crate::synth::ModelContext;

/// What happened to one scan.
#[derive(Clone, Debug)]
pub enum Outcome {
    /// The cache `dir` was written.
    Done {
        /// The cache folder, `out/<name>`.
        dir: PathBuf,
    },
    /// `dir` already held the cache of this input and model.
    Skipped {
        /// The cache folder, `out/<name>`, left as it was.
        dir: PathBuf,
    },
    /// The scan could not be processed: the stage and the error (naming the scan).
    Failed {
        /// The stage that failed ([`Stage::Ingest`] when an earlier scan of the list has the same
        /// cache name).
        stage: Stage,
        /// The error's message, naming the scan.
        error: String,
    },
}

/// One scan and its outcome.
#[derive(Clone, Debug)]
pub struct ScanOutcome {
    /// The scan file, as in the input list.
    pub scan: PathBuf,
    /// What happened to it.
    pub outcome: Outcome,
}

/// Counts of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    /// Scans whose cache was written ([`Outcome::Done`]).
    pub done: usize,
    /// Scans whose cache already held this input and model ([`Outcome::Skipped`]).
    pub skipped: usize,
    /// Scans that failed at any stage ([`Outcome::Failed`]).
    pub failed: usize,
    /// Scans not started because the run was stopped.
    pub not_started: usize,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} done, {} skipped, {} failed", self.done, self.skipped, self.failed)?;
        if self.not_started > 0 {
            write!(f, ", {} not started (interrupted)", self.not_started)?;
        }
        Ok(())
    }
}

/// A finished (or stopped) batch run.
#[derive(Clone, Debug)]
pub struct BatchRun {
    /// The counts.
    pub summary: Summary,
    /// Each of the shard's scans in input order, with what became of it.
    pub records: Vec<ScanRecord>,
    /// Temporaries of killed earlier runs removed (or caches restored) at the start.
    pub cleared: Vec<PathBuf>,
}

/// Runs the scans of `shard` of `scans` (the whole sorted input list, as from
/// [`super::inputs::expand`]) through the staged pipeline with `workers` per stage, writing
/// caches to `out`. `report` is called on the caller's thread for each scan as it finishes.
/// Once `stop` is set no further scan is started.
///
/// Two scans with the same cache name (file stem) cannot both be written: over the whole list
/// (so every shard agrees), the first in path order is processed and the others fail.
pub fn run_batch(
    ctx: &ModelContext<'_>,
    scans: &[PathBuf],
    shard: Shard,
    out: &Path,
    workers: &PipelineSettings,
    settings: &JobSettings,
    stop: &AtomicBool,
    mut report: impl FnMut(&ScanOutcome),
) -> BatchRun {
    let mut records: Vec<Option<ScanRecord>> = Vec::new();
    let mut position: HashMap<PathBuf, usize> = HashMap::new();
    let mut names = Vec::new();
    let mut first_of: HashMap<String, PathBuf> = HashMap::new();
    let mut jobs: Vec<JobInput> = Vec::new();
    let mut summary = Summary::default();
    let task = crate::progress::Task::begin("batch: scans", (0..scans.len()).filter(|&i| shard.contains(i)).count());
    let mut count = |o: &ScanOutcome, summary: &mut Summary| {
        task.inc();
        match o.outcome {
            Outcome::Done { .. } => summary.done += 1,
            Outcome::Skipped { .. } => summary.skipped += 1,
            Outcome::Failed { .. } => summary.failed += 1,
        }
        report(o);
    };
    let record = |o: &ScanOutcome, records: &mut Vec<Option<ScanRecord>>, position: &HashMap<PathBuf, usize>| {
        if let Some(&i) = position.get(&o.scan) {
            records[i] = Some(ScanRecord::of(o));
        }
    };
    for (i, scan) in scans.iter().enumerate() {
        let taken = match job::cache_name(scan) {
            Ok(n) => match first_of.get(&n) {
                Some(first) => Some(Outcome::Failed {
                    stage: Stage::Ingest,
                    error: format!(
                        "{}: its cache name {n:?} is already taken by {} (cache names are file stems)",
                        scan.display(),
                        first.display()
                    ),
                }),
                None => {
                    first_of.insert(n, scan.clone());
                    None
                }
            },
            // The pipeline reports the naming error.
            Err(_) => None,
        };
        if !shard.contains(i) {
            continue;
        }
        position.insert(scan.clone(), records.len());
        records.push(None);
        match taken {
            Some(outcome) => {
                let o = ScanOutcome {
                    scan: scan.clone(),
                    outcome,
                };
                record(&o, &mut records, &position);
                count(&o, &mut summary);
            }
            None => {
                if let Ok(n) = job::cache_name(scan) {
                    names.push(n);
                }
                jobs.push(JobInput {
                    id: jobs.len() as u64,
                    scan: scan.clone(),
                    out: out.to_path_buf(),
                    settings: settings.clone(),
                })
            }
        }
    }
    let summary_file = shard_summary::summary_path(out, shard);
    let summary_name = summary_file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let cleared = leftovers::clear(out, &names, &summary_name);
    let scan_of: Vec<PathBuf> = jobs.iter().map(|j| j.scan.clone()).collect();
    let (job_tx, job_rx) = bounded::<JobInput>(1);
    let (ev_tx, ev_rx) = unbounded::<PipelineEvent>();
    let load = StageLoad::default();
    std::thread::scope(|s| {
        s.spawn(move || {
            for j in jobs {
                if stop.load(Ordering::SeqCst) || job_tx.send(j).is_err() {
                    break;
                }
            }
        });
        let load = &load;
        s.spawn(move || run_pipeline(ctx, workers, job_rx, ev_tx, load));
        for e in ev_rx {
            if let PipelineEvent::Finished { id, outcome, .. } = e {
                let outcome = match outcome {
                    StageOutcome::Done { dir, skipped: true } => Outcome::Skipped { dir },
                    StageOutcome::Done { dir, skipped: false } => Outcome::Done { dir },
                    StageOutcome::Failed { stage, error } => Outcome::Failed { stage, error },
                };
                let o = ScanOutcome {
                    scan: scan_of[id as usize].clone(),
                    outcome,
                };
                record(&o, &mut records, &position);
                count(&o, &mut summary);
            }
        }
    });
    let records: Vec<ScanRecord> = records
        .into_iter()
        .zip(scans.iter().enumerate().filter(|(i, _)| shard.contains(*i)))
        .map(|(r, (_, scan))| {
            r.unwrap_or_else(|| ScanRecord {
                scan: scan.clone(),
                state: ScanState::NotStarted,
                cache: None,
                stage: None,
                error: None,
            })
        })
        .collect();
    summary.not_started = records.iter().filter(|r| r.state == ScanState::NotStarted).count();
    BatchRun { summary, records, cleared }
}
