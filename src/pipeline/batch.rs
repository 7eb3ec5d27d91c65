//! A batch run: the scans of one shard through a bounded pool of workers, each scan skipped
//! when its cache is already complete for this input and model, failures reported per scan.
//!
//! A feeder sends the shard's scans into a bounded crossbeam channel (capacity = worker
//! count), so at most `2 · workers` scans are claimed at any time; workers send outcomes into
//! another bounded channel that the caller's thread drains, reporting each as it arrives.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crossbeam_channel::bounded;

use super::inputs::Shard;
use super::job::{self, JobSettings, Stage};
use crate::synth::ModelContext;

/// What happened to one scan.
#[derive(Clone, Debug)]
pub enum Outcome {
    /// The cache `dir` was written.
    Done { dir: PathBuf },
    /// `dir` already held the cache of this input and model.
    Skipped { dir: PathBuf },
    /// The scan could not be processed: the stage and the error (naming the scan).
    Failed { stage: Stage, error: String },
}

/// One scan and its outcome.
#[derive(Clone, Debug)]
pub struct ScanOutcome {
    pub scan: PathBuf,
    pub outcome: Outcome,
}

/// Counts of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    pub done: usize,
    pub skipped: usize,
    pub failed: usize,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} done, {} skipped, {} failed", self.done, self.skipped, self.failed)
    }
}

/// Runs the scans of `shard` of `scans` (the whole sorted input list, as from
/// [`super::inputs::expand`]) with `workers` workers (at least 1), writing caches to `out`.
/// `report` is called on the caller's thread for each scan as it finishes.
///
/// Two scans with the same cache name (file stem) cannot both be written: over the whole list
/// (so every shard agrees), the first in path order is processed and the others fail.
pub fn run_batch(ctx: &ModelContext<'_>, scans: &[PathBuf], shard: Shard, out: &Path, workers: usize, settings: &JobSettings, mut report: impl FnMut(&ScanOutcome)) -> Summary {
    let mut first_of: HashMap<String, PathBuf> = HashMap::new();
    let mut jobs: Vec<(PathBuf, Result<String, Outcome>)> = Vec::new();
    for (i, scan) in scans.iter().enumerate() {
        let name = job::cache_name(scan).map_err(|e| Outcome::Failed { stage: e.stage(), error: e.to_string() });
        let name = match name {
            Ok(n) => match first_of.get(&n) {
                Some(first) => Err(Outcome::Failed {
                    stage: Stage::Ingest,
                    error: format!("{}: its cache name {n:?} is already taken by {} (cache names are file stems)", scan.display(), first.display()),
                }),
                None => {
                    first_of.insert(n.clone(), scan.clone());
                    Ok(n)
                }
            },
            Err(o) => Err(o),
        };
        if shard.contains(i) {
            jobs.push((scan.clone(), name));
        }
    }
    let workers = workers.max(1);
    let mut summary = Summary::default();
    let (job_tx, job_rx) = bounded::<(PathBuf, Result<String, Outcome>)>(workers);
    let (out_tx, out_rx) = bounded::<ScanOutcome>(workers);
    std::thread::scope(|s| {
        s.spawn(move || {
            for j in jobs {
                if job_tx.send(j).is_err() {
                    break;
                }
            }
        });
        for _ in 0..workers {
            let job_rx = job_rx.clone();
            let out_tx = out_tx.clone();
            s.spawn(move || {
                for (scan, name) in job_rx {
                    let outcome = match name {
                        Ok(name) => process(ctx, &scan, &name, out, settings),
                        Err(o) => o,
                    };
                    if out_tx.send(ScanOutcome { scan, outcome }).is_err() {
                        break;
                    }
                }
            });
        }
        drop(out_tx);
        for o in out_rx {
            match o.outcome {
                Outcome::Done { .. } => summary.done += 1,
                Outcome::Skipped { .. } => summary.skipped += 1,
                Outcome::Failed { .. } => summary.failed += 1,
            }
            report(&o);
        }
    });
    summary
}

/// One scan: skip when cached, else the job.
fn process(ctx: &ModelContext<'_>, scan: &Path, name: &str, out: &Path, settings: &JobSettings) -> Outcome {
    let failed = |e: job::JobError| Outcome::Failed { stage: e.stage(), error: e.to_string() };
    let sha = match job::input_sha256(scan) {
        Ok(s) => s,
        Err(e) => return failed(e),
    };
    if job::cached(out, name, &sha, &ctx.model.info.content_hash) {
        return Outcome::Skipped { dir: out.join(name) };
    }
    match job::run_job(ctx, scan, name, out, settings) {
        Ok(c) => Outcome::Done { dir: c.dir },
        Err(e) => failed(e),
    }
}
