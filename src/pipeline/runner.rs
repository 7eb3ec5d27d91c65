//! The staged pipeline shared by `rigsynth batch` and the daemon: the stages of
//! [`crate::pipeline::stages`] on their own workers, joined by bounded crossbeam channels,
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
//! the caller moves files and writes the journal. The runner only moves each stage's typed
//! output to the next stage's workers; what a stage does is in its own file. Transient read failures (a file that vanished
//! or a network share that hiccupped, [`JobError::is_transient`]) are retried by the ingest stage
//! a bounded number of times.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, Sender};

use super::job::{self, JobError, JobSettings, Stage};
use super::stages::ingest::{ingest_with_retries, Ingest, IngestRules};
use super::stages::{self};
use crate::pipeline::name_lock::{NameGuard, NameLocks};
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
    /// Workers of each stage (1 each by default).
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
    /// The scan file; its stem names the cache.
    pub scan: PathBuf,
    /// Output folder: the cache goes to `out/<cache name>`.
    pub out: PathBuf,
    /// How to synthesize this scan and what to write.
    pub settings: JobSettings,
}

/// How a job ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The cache `dir` is complete; `skipped`: it already held this input and model.
    Done {
        /// The cache folder, `out/<cache name>`.
        dir: PathBuf,
        /// True when the cache already held this input and model and was left as it was.
        skipped: bool,
    },
    /// The scan could not be processed: the stage and the error (naming the scan).
    Failed {
        /// The stage that failed ([`JobError::stage`]).
        stage: Stage,
        /// The error's message, naming the scan (`the pipeline stopped` when the next stage's
        /// workers were gone).
        error: String,
    },
}

/// What the workers report.
#[derive(Clone, Debug)]
pub enum PipelineEvent {
    /// Job `id` started `stage`.
    Entered {
        /// The job's [`JobInput::id`].
        id: u64,
        /// The stage a worker took it into.
        stage: Stage,
    },
    /// Job `id` failed transiently and is tried again (`attempt` counts from 2).
    Retrying {
        /// The job's [`JobInput::id`].
        id: u64,
        /// The attempt about to start: 2 for the first retry.
        attempt: u32,
        /// The transient error's message.
        error: String,
    },
    /// Job `id` ended; seconds spent in each stage it went through.
    Finished {
        /// The job's [`JobInput::id`].
        id: u64,
        /// How it ended.
        outcome: Outcome,
        /// Wall-clock time spent in each stage it went through, in order, in seconds.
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

/// What a job holds for its whole run, whatever stage it is in.
struct Envelope<'s> {
    input: JobInput,
    /// Held from the cache check to the end of the export: one writer per cache name.
    name: Option<NameGuard<'s>>,
    seconds: Vec<(Stage, f64)>,
}

/// A job between stages: its envelope and the value the last stage made (`T`:
/// [`stages::Ingested`], [`stages::Registered`], …).
struct Job<'s, T> {
    envelope: Envelope<'s>,
    value: T,
}

/// What a stage did with a job.
enum Flow<T> {
    /// Hand this to the next stage.
    Next(T),
    /// The job is finished.
    Finished(Outcome),
}

/// What every worker shares.
struct Shared<'s> {
    events: Sender<PipelineEvent>,
    load: &'s StageLoad,
    workers: StageCounts,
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
    let shared = Shared {
        events,
        load,
        workers: settings.workers,
    };
    let shared = &shared;
    std::thread::scope(|s| {
        let (feed, start) = bounded::<Job<'_, ()>>(settings.workers.ingest.max(1));
        s.spawn(move || {
            for input in jobs {
                let id = input.id;
                load.queued[0].fetch_add(1, Ordering::Relaxed);
                let job = Job {
                    envelope: Envelope {
                        input,
                        name: None,
                        seconds: Vec::new(),
                    },
                    value: (),
                };
                if feed.send(job).is_err() {
                    load.queued[0].fetch_sub(1, Ordering::Relaxed);
                    let stopped = Outcome::Failed {
                        stage: Stage::Ingest,
                        error: "the pipeline stopped".into(),
                    };
                    let _ = shared.events.send(PipelineEvent::Finished {
                        id,
                        outcome: stopped,
                        seconds: Vec::new(),
                    });
                }
            }
        });
        let ingested = spawn_stage(s, shared, Stage::Ingest, start, move |job: &mut Envelope<'_>, ()| {
            let scan = job.input.scan.clone();
            let name = job::cache_name(&scan)?;
            job.name = Some(locks.lock(&name));
            let rules = IngestRules {
                skip_cached: true,
                one_scan_per_cache: settings.one_scan_per_cache,
            };
            let id = job.input.id;
            let retry = |attempt, e: &JobError| {
                let _ = shared.events.send(PipelineEvent::Retrying {
                    id,
                    attempt,
                    error: e.to_string(),
                });
            };
            Ok(
                match ingest_with_retries(
                    ctx,
                    &scan,
                    &name,
                    &job.input.out,
                    rules,
                    settings.retries,
                    settings.retry_delay,
                    retry,
                )? {
                    Ingest::Cached => Flow::Finished(Outcome::Done {
                        dir: job.input.out.join(&name),
                        skipped: true,
                    }),
                    Ingest::Read(ingested) => Flow::Next(ingested),
                },
            )
        });
        let registered = spawn_stage(s, shared, Stage::Register, ingested, move |job: &mut Envelope<'_>, ingested| {
            stages::register(ctx, ingested, job.input.settings.units).map(Flow::Next)
        });
        let fitted = spawn_stage(
            s,
            shared,
            Stage::GlobalFit,
            registered,
            move |job: &mut Envelope<'_>, registered| stages::global_fit(ctx, registered, &job.input.settings).map(Flow::Next),
        );
        let expressed = spawn_stage(s, shared, Stage::LocalExpression, fitted, move |job: &mut Envelope<'_>, fitted| {
            stages::local_expression(ctx, fitted, &job.input.settings).map(Flow::Next)
        });
        let solved = spawn_stage(
            s,
            shared,
            Stage::LocalIdentity,
            expressed,
            move |job: &mut Envelope<'_>, expressed| stages::local_identity(ctx, expressed, &job.input.settings).map(Flow::Next),
        );
        let done = spawn_stage(
            s,
            shared,
            Stage::Export,
            solved,
            move |job: &mut Envelope<'_>, solved: stages::Solved| {
                let cache = stages::export(ctx, &solved, &job.input.out, &job.input.settings)?;
                Ok(Flow::<Never>::Finished(Outcome::Done {
                    dir: cache.dir,
                    skipped: false,
                }))
            },
        );
        drop(done);
    });
}

/// The value after the last stage: there is none.
enum Never {}

/// Starts the workers of `stage` ([`StageCounts::get`]), each taking jobs from `input`, running
/// `run` on them and handing what it makes to the returned channel (bounded by the next
/// stage's workers), or reporting the job finished. Keeps `load` and the events up to date.
fn spawn_stage<'scope, 'env, I, O, F>(
    s: &'scope std::thread::Scope<'scope, 'env>,
    shared: &'env Shared<'env>,
    stage: Stage,
    input: Receiver<Job<'env, I>>,
    run: F,
) -> Receiver<Job<'env, O>>
where
    I: Send + 'env,
    O: Send + 'env,
    F: Fn(&mut Envelope<'env>, I) -> Result<Flow<O>, JobError> + Send + Sync + 'env,
{
    let k = StageLoad::index(stage);
    let next = Stage::PIPELINE.get(k + 1).map_or(1, |&n| shared.workers.get(n).max(1));
    let (tx, rx) = bounded::<Job<'env, O>>(next);
    let run = std::sync::Arc::new(run);
    for _ in 0..shared.workers.get(stage).max(1) {
        let (input, tx, run) = (input.clone(), tx.clone(), run.clone());
        s.spawn(move || {
            for Job { mut envelope, value } in input {
                let load = shared.load;
                load.queued[k].fetch_sub(1, Ordering::Relaxed);
                load.busy[k].fetch_add(1, Ordering::Relaxed);
                let id = envelope.input.id;
                let _ = shared.events.send(PipelineEvent::Entered { id, stage });
                let t0 = Instant::now();
                let flow = run(&mut envelope, value);
                envelope.seconds.push((stage, t0.elapsed().as_secs_f64()));
                load.busy[k].fetch_sub(1, Ordering::Relaxed);
                let outcome = match flow {
                    Ok(Flow::Next(value)) => {
                        if k + 1 < load.queued.len() {
                            load.queued[k + 1].fetch_add(1, Ordering::Relaxed);
                        }
                        match tx.send(Job { envelope, value }) {
                            Ok(()) => continue,
                            Err(back) => {
                                if k + 1 < load.queued.len() {
                                    load.queued[k + 1].fetch_sub(1, Ordering::Relaxed);
                                }
                                envelope = back.0.envelope;
                                Outcome::Failed {
                                    stage,
                                    error: "the pipeline stopped".into(),
                                }
                            }
                        }
                    }
                    Ok(Flow::Finished(outcome)) => outcome,
                    Err(e) => Outcome::Failed {
                        stage: e.stage(),
                        error: e.to_string(),
                    },
                };
                let seconds = std::mem::take(&mut envelope.seconds);
                // Free the cache name and the job's memory before reporting.
                drop(envelope);
                let _ = shared.events.send(PipelineEvent::Finished { id, outcome, seconds });
            }
        });
    }
    rx
}
