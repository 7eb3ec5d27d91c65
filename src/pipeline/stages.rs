//! The staged pipeline shared by `rigsynth batch` and the daemon: stage workers joined by
//! bounded crossbeam channels,
//!
//! ```text
//! jobs → ingest → register → global fit → local expression → local identity → export → events
//! ```
//!
//! each stage with its own number of workers ([`StageCounts`]). Every channel holds at most one
//! job per worker of the stage it feeds, so a full stage blocks the one before it and the number
//! of jobs in memory is bounded by the workers and channel slots, whatever the caller queues.
//! The caller's `jobs` channel should be bounded too (the daemon claims a scan only when the
//! pipeline has room, so unclaimed scans stay in `ingest/` for other daemons).
//!
//! Workers report to the caller through `events` (a job entering a stage, a retry, the outcome);
//! the caller moves files and writes the journal. Transient read failures (a file that vanished
//! or a network share that hiccupped, [`JobError::is_transient`]) are retried by the ingest stage
//! a bounded number of times.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, Sender};

use super::job::{self, JobError, JobSettings, Loaded, Stage};
use crate::pipeline::name_lock::{NameGuard, NameLocks};
use crate::synth::rig::RigJob;
use crate::synth::ModelContext;

/// Workers per stage (each at least 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct StageCounts {
    /// Hashing, the cache check and reading the mesh.
    pub ingest: usize,
    /// Registration onto the template (same-topology checks).
    pub register: usize,
    /// Alignment and the global fit.
    pub global_fit: usize,
    /// The local expression solves of every expression (in parallel inside a job).
    pub local_expression: usize,
    /// The local identity solves of every expression (in parallel inside a job).
    pub local_identity: usize,
    /// Writing the cache.
    pub export: usize,
}

impl Default for StageCounts {
    fn default() -> Self {
        StageCounts {
            ingest: 1,
            register: 1,
            global_fit: 1,
            local_expression: 1,
            local_identity: 1,
            export: 1,
        }
    }
}

impl StageCounts {
    /// Every stage with `n` workers.
    pub fn all(n: usize) -> StageCounts {
        StageCounts {
            ingest: n,
            register: n,
            global_fit: n,
            local_expression: n,
            local_identity: n,
            export: n,
        }
    }

    /// The workers of `stage` (reading is part of ingest).
    pub fn get(&self, stage: Stage) -> usize {
        match stage {
            Stage::Ingest | Stage::Read => self.ingest,
            Stage::Register => self.register,
            Stage::GlobalFit => self.global_fit,
            Stage::LocalExpression => self.local_expression,
            Stage::LocalIdentity => self.local_identity,
            Stage::Export => self.export,
        }
    }

    /// The most jobs the pipeline holds at once: one per worker plus one per channel slot.
    pub fn capacity(&self) -> usize {
        Stage::PIPELINE.iter().map(|&s| 2 * self.get(s).max(1)).sum()
    }

    /// Checks every count is at least 1.
    pub fn validate(&self) -> Result<(), String> {
        match Stage::PIPELINE.iter().find(|&&s| self.get(s) == 0) {
            Some(s) => Err(format!("the {} stage needs at least 1 worker", s.name())),
            None => Ok(()),
        }
    }
}

/// How the pipeline runs.
#[derive(Clone, Debug)]
pub struct PipelineSettings {
    pub workers: StageCounts,
    /// Extra attempts after a transient read failure.
    pub retries: u32,
    /// Wait before the first retry (doubled for each further one).
    pub retry_delay: Duration,
    /// A cache belongs to the scan file name that made it: a scan of another name with the same
    /// stem (`anna.ply` after `anna.obj`) fails instead of replacing it (the daemon; `batch`
    /// decides over its whole input list instead).
    pub one_scan_per_cache: bool,
}

impl Default for PipelineSettings {
    fn default() -> Self {
        PipelineSettings {
            workers: StageCounts::default(),
            retries: 2,
            retry_delay: Duration::from_millis(500),
            one_scan_per_cache: false,
        }
    }
}

/// One scan to process.
#[derive(Clone, Debug)]
pub struct JobInput {
    /// The caller's id of the job (echoed in its events).
    pub id: u64,
    pub scan: PathBuf,
    /// Output folder: the cache goes to `out/<cache name>`.
    pub out: PathBuf,
    pub settings: JobSettings,
}

/// How a job ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The cache `dir` is complete; `skipped`: it already held this input and model.
    Done { dir: PathBuf, skipped: bool },
    /// The scan could not be processed: the stage and the error (naming the scan).
    Failed { stage: Stage, error: String },
}

/// What the workers report.
#[derive(Clone, Debug)]
pub enum PipelineEvent {
    /// Job `id` started `stage`.
    Entered { id: u64, stage: Stage },
    /// Job `id` failed transiently and is tried again (`attempt` counts from 2).
    Retrying { id: u64, attempt: u32, error: String },
    /// Job `id` ended; seconds spent in each stage it went through.
    Finished {
        id: u64,
        outcome: Outcome,
        seconds: Vec<(Stage, f64)>,
    },
}

/// Jobs waiting in each stage's input channel and workers busy in it (for `/metrics`).
#[derive(Debug, Default)]
pub struct StageLoad {
    queued: [AtomicUsize; 6],
    busy: [AtomicUsize; 6],
}

impl StageLoad {
    fn index(stage: Stage) -> usize {
        Stage::PIPELINE.iter().position(|&s| s == stage).unwrap_or(0)
    }

    /// Jobs waiting for a worker of `stage`.
    pub fn queued(&self, stage: Stage) -> usize {
        self.queued[Self::index(stage)].load(Ordering::Relaxed)
    }

    /// Workers of `stage` working on a job.
    pub fn busy(&self, stage: Stage) -> usize {
        self.busy[Self::index(stage)].load(Ordering::Relaxed)
    }
}

/// A job between stages.
struct Work<'s> {
    input: JobInput,
    /// Held from the cache check to the end of the export: one writer per cache name.
    _name: Option<NameGuard<'s>>,
    loaded: Option<Loaded>,
    rig: Option<RigJob<'s>>,
    seconds: Vec<(Stage, f64)>,
}

/// What a stage did with a job.
enum Step {
    /// Hand it to the next stage.
    Next,
    /// It is finished (a cache that was already complete).
    Finished(Outcome),
}

/// Runs jobs from `jobs` through the stages until `jobs` is closed and every job has finished;
/// reports to `events`. `load` is updated as jobs move.
pub fn run_pipeline(
    ctx: &ModelContext<'_>,
    settings: &PipelineSettings,
    jobs: Receiver<JobInput>,
    events: Sender<PipelineEvent>,
    load: &StageLoad,
) {
    let locks = NameLocks::new();
    let locks = &locks;
    std::thread::scope(|s| {
        let mut input: Receiver<Work<'_>> = {
            let (tx, rx) = bounded::<Work<'_>>(settings.workers.ingest.max(1));
            let events = events.clone();
            s.spawn(move || {
                for input in jobs {
                    let id = input.id;
                    let work = Work {
                        input,
                        _name: None,
                        loaded: None,
                        rig: None,
                        seconds: Vec::new(),
                    };
                    load.queued[0].fetch_add(1, Ordering::Relaxed);
                    if tx.send(work).is_err() {
                        let _ = events.send(PipelineEvent::Finished {
                            id,
                            outcome: Outcome::Failed {
                                stage: Stage::Ingest,
                                error: "the pipeline stopped".into(),
                            },
                            seconds: Vec::new(),
                        });
                    }
                }
            });
            rx
        };
        for (k, &stage) in Stage::PIPELINE.iter().enumerate() {
            let last = k + 1 == Stage::PIPELINE.len();
            let (tx, rx) = bounded::<Work<'_>>(Stage::PIPELINE.get(k + 1).map_or(1, |&n| settings.workers.get(n).max(1)));
            for _ in 0..settings.workers.get(stage).max(1) {
                let (input, tx, events) = (input.clone(), tx.clone(), events.clone());
                s.spawn(move || {
                    for mut work in input {
                        load.queued[k].fetch_sub(1, Ordering::Relaxed);
                        load.busy[k].fetch_add(1, Ordering::Relaxed);
                        let id = work.input.id;
                        let _ = events.send(PipelineEvent::Entered { id, stage });
                        let t0 = Instant::now();
                        let step = run_stage(ctx, settings, locks, stage, &mut work, &events);
                        work.seconds.push((stage, t0.elapsed().as_secs_f64()));
                        load.busy[k].fetch_sub(1, Ordering::Relaxed);
                        let finished = match step {
                            Ok(Step::Next) if !last => {
                                load.queued[k + 1].fetch_add(1, Ordering::Relaxed);
                                match tx.send(work) {
                                    Ok(()) => continue,
                                    Err(back) => {
                                        load.queued[k + 1].fetch_sub(1, Ordering::Relaxed);
                                        (
                                            back.0,
                                            Outcome::Failed {
                                                stage,
                                                error: "the pipeline stopped".into(),
                                            },
                                        )
                                    }
                                }
                            }
                            Ok(Step::Next) => {
                                let dir = work
                                    .input
                                    .out
                                    .join(&work.loaded.as_ref().map(|l| l.name.clone()).unwrap_or_default());
                                (work, Outcome::Done { dir, skipped: false })
                            }
                            Ok(Step::Finished(outcome)) => (work, outcome),
                            Err(e) => (
                                work,
                                Outcome::Failed {
                                    stage: e.stage(),
                                    error: e.to_string(),
                                },
                            ),
                        };
                        let (work, outcome) = finished;
                        let seconds = work.seconds.clone();
                        // Free the cache name and the job's memory before reporting.
                        drop(work);
                        let _ = events.send(PipelineEvent::Finished { id, outcome, seconds });
                    }
                });
            }
            input = rx;
            if last {
                drop(tx);
            }
        }
        drop(input);
    });
}

/// One stage of one job.
fn run_stage<'s>(
    ctx: &'s ModelContext<'_>,
    settings: &PipelineSettings,
    locks: &'s NameLocks,
    stage: Stage,
    work: &mut Work<'s>,
    events: &Sender<PipelineEvent>,
) -> Result<Step, JobError> {
    let scan = work.input.scan.clone();
    let missing = |what: &'static str| JobError::Options {
        file: scan.clone(),
        what: format!("internal: {what} missing at stage {}", stage.name()),
    };
    match stage {
        Stage::Ingest | Stage::Read => {
            let name = job::cache_name(&scan)?;
            work._name = Some(locks.lock(&name));
            if settings.one_scan_per_cache {
                job::check_cache_owner(&work.input.out, &name, &scan)?;
            }
            let mut attempt = 1;
            loop {
                let tried = job::check_scan_file(&scan).and_then(|()| job::input_sha256(&scan)).and_then(|sha| {
                    if job::cached(&work.input.out, &name, &sha, &ctx.model.info.content_hash) {
                        Ok(None)
                    } else {
                        job::load(&scan).map(Some)
                    }
                });
                match tried {
                    Ok(None) => {
                        return Ok(Step::Finished(Outcome::Done {
                            dir: work.input.out.join(&name),
                            skipped: true,
                        }))
                    }
                    Ok(Some(loaded)) => {
                        work.loaded = Some(loaded);
                        return Ok(Step::Next);
                    }
                    Err(e) if e.is_transient() && attempt <= settings.retries => {
                        attempt += 1;
                        let _ = events.send(PipelineEvent::Retrying {
                            id: work.input.id,
                            attempt,
                            error: e.to_string(),
                        });
                        std::thread::sleep(settings.retry_delay * 2u32.saturating_pow(attempt - 2));
                    }
                    Err(e) => return Err(e),
                }
            }
        }
        Stage::Register => {
            let loaded = work.loaded.take().ok_or_else(|| missing("the mesh"))?;
            work.loaded = Some(job::register(ctx, loaded, work.input.settings.units)?);
            Ok(Step::Next)
        }
        Stage::GlobalFit => {
            let loaded = work.loaded.as_ref().ok_or_else(|| missing("the mesh"))?;
            work.rig = Some(job::global_fit(ctx, loaded, &work.input.settings)?);
            Ok(Step::Next)
        }
        Stage::LocalExpression => {
            let rig = work.rig.as_mut().ok_or_else(|| missing("the rig"))?;
            job::local_expression(ctx, &scan, rig, &work.input.settings)?;
            Ok(Step::Next)
        }
        Stage::LocalIdentity => {
            let rig = work.rig.as_mut().ok_or_else(|| missing("the rig"))?;
            job::local_identity(ctx, &scan, rig, &work.input.settings)?;
            Ok(Step::Next)
        }
        Stage::Export => {
            let rig = work.rig.take().ok_or_else(|| missing("the rig"))?.finish();
            let loaded = work.loaded.as_ref().ok_or_else(|| missing("the mesh"))?;
            job::export(ctx, loaded, &rig, &work.input.out, &work.input.settings)?;
            Ok(Step::Next)
        }
    }
}
