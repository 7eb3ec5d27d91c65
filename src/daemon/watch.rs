//! The daemon's loop: notice scans in the ingest folders, claim stable ones while the pipeline
//! has room, hand them to the staged pipeline ([`crate::pipeline::stages`]), move each to
//! `done/` or `failed/` when it ends, keep the journal, until told to stop.
//!
//! The loop runs on one thread and owns every file move and journal write; the stage workers
//! only compute and write caches. It wakes on pipeline events, file system events, signals and
//! the poll timer.
//!
//! Only start-up errors stop it (the root cannot be created, the journal cannot be opened or
//! its node is taken). Afterwards a file system error is a scan's or a moment's: a scan that
//! cannot be claimed stays where it is, with a log line, and is tried again a little later; a
//! folder of the root that vanished is recreated; a scan deleted after its claim is logged as
//! such and forgotten; a journal write that fails is retried on the next change or heartbeat.
//! Entries of an ingest folder that cannot be scans (links, folders, FIFOs, devices, names that
//! are not UTF-8) go to `failed/` with the reason. Temporaries of this node's dead processes are
//! swept ([`super::sweep`]) at start and with every orphan check. A new model file at the model
//! path ([`super::model_watch`]) is switched to between jobs: the pipeline drains, restarts on
//! the new model, and every job runs wholly on one model.

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use crossbeam_channel::{bounded, select, unbounded, Receiver, TrySendError};

use super::failure::{failed_name, rfc3339, ErrorReport};
use super::fs_events::FsEvents;
use super::journal::{self, JobState, Journal, JournalError};
use super::model_watch::ModelWatch;
use super::root::{Root, RootError};
use super::sidecar::{self, check_inside};
use super::stability::Stability;
use super::status::{JobView, Status};
use crate::model::Model;
use crate::pipeline::job::Stage;
use crate::pipeline::options::JobOptions;
use crate::pipeline::stages::{run_pipeline, JobInput, Outcome, PipelineEvent, PipelineSettings, StageLoad};
use crate::synth::{ModelContext, SynthSettings};

/// How the daemon runs.
#[derive(Clone, Debug)]
pub struct WatchSettings {
    /// This daemon's name in the journal.
    pub node: String,
    /// Time between listings of the ingest folders.
    pub poll: Duration,
    /// How long a file's size and mtime must stay unchanged before it is claimed.
    pub stable: Duration,
    /// Wake on file system events too.
    pub notify: bool,
    /// A peer whose journal heartbeat is older than this has its claims taken over.
    pub lease: Duration,
    /// The pipeline's workers per stage, transient-failure retries and their delay.
    pub pipeline: PipelineSettings,
    /// Job options per ingest folder (same order as [`Root::ingest_folders`]), every layer
    /// below the scan's own sidecar already applied.
    pub options: Vec<JobOptions>,
    /// Synthesis settings for the model given at start.
    pub synth: SynthSettings,
    /// The tunable settings given explicitly (command line, config); the others follow each
    /// model's validated values, resolved again when a new model file is switched to.
    pub overrides: crate::model::validation::Tuned,
    /// Return once the ingest folders hold no scan and nothing is in flight.
    pub exit_when_idle: bool,
    /// The model file: watched, and a new version switched to between jobs (`None`: the model
    /// given is used throughout).
    pub model_path: Option<PathBuf>,
}

/// A job state change (or a daemon-level event), one per log line.
#[derive(Clone, Debug)]
pub enum Event {
    /// Claimed into `processing/` (or found there at start-up: `recovered`).
    Claimed {
        /// The scan's path in `processing/`.
        scan: PathBuf,
        /// Found in `processing/` (listed by this node's journal, or owned by no live daemon)
        /// rather than claimed from an ingest folder.
        recovered: bool,
    },
    /// Entered a pipeline stage.
    Stage {
        /// The scan's path in `processing/`.
        scan: PathBuf,
        /// The stage entered.
        stage: Stage,
    },
    /// A transient failure, tried again.
    Retrying {
        /// The scan's path in `processing/`.
        scan: PathBuf,
        /// The attempt about to start (2 for the first retry).
        attempt: u32,
        /// The transient failure, human-readable.
        error: String,
    },
    /// The cache is complete in `out/` and the scan is in `done/`.
    Done {
        /// The scan's path in `done/`.
        scan: PathBuf,
        /// Its cache folder, `out/<file stem>`.
        cache: PathBuf,
        /// The cache already recorded this input and model: nothing was synthesized.
        skipped: bool,
    },
    /// The scan is in `failed/` with its error report.
    Failed {
        /// The scan's path in `failed/` (still in `processing/` when it could not be moved).
        scan: PathBuf,
        /// The stage that failed.
        stage: Stage,
        /// What went wrong, human-readable (as in the error report).
        error: String,
    },
    /// Stopping: a claimed scan that was not started went back to its ingest folder.
    Returned {
        /// The scan's path back in its ingest folder.
        scan: PathBuf,
    },
    /// A scan claimed by a daemon that stopped heart-beating went back to its ingest folder.
    TakenOver {
        /// The scan's path back in its ingest folder.
        scan: PathBuf,
        /// Node name of the daemon it was taken from (`"nobody"` when no journal listed it).
        from: String,
    },
    /// A scan that cannot be claimed or moved now (a read-only folder, a permission): it stays
    /// where it is and is tried again later.
    Blocked {
        /// The scan's path, where it stays.
        scan: PathBuf,
        /// Why it cannot be claimed or moved, human-readable.
        error: String,
    },
    /// A claimed scan was deleted from `processing/` by someone else: nothing to process, its
    /// journal entry is removed (its sidecars, if any, go to `failed/`).
    Vanished {
        /// The scan's former path in `processing/`.
        scan: PathBuf,
    },
    /// A temporary of a dead process was removed.
    Swept {
        /// The removed temporary file.
        path: PathBuf,
    },
    /// The model file changed; from now on (between jobs) this model is used.
    ModelReloaded {
        /// The watched model file.
        model: PathBuf,
        /// Id of the model used until now (`rsm-` and 12 hex digits of its content hash).
        from: String,
        /// Id of the new model.
        to: String,
    },
    /// The model file changed but cannot be used; the model in use stays.
    ModelRefused {
        /// The watched model file.
        model: PathBuf,
        /// Why it was refused, and which model is still in use.
        error: String,
    },
}

impl Event {
    /// The state name used in logs and `/jobs`.
    pub fn state(&self) -> &'static str {
        match self {
            Event::Claimed { .. } => "claimed",
            Event::Stage { .. } => "running",
            Event::Retrying { .. } => "retrying",
            Event::Done { skipped: false, .. } => "done",
            Event::Done { skipped: true, .. } => "skipped",
            Event::Failed { .. } => "failed",
            Event::Returned { .. } => "returned",
            Event::TakenOver { .. } => "taken_over",
            Event::Blocked { .. } => "blocked",
            Event::Vanished { .. } => "vanished",
            Event::Swept { .. } => "swept",
            Event::ModelReloaded { .. } => "model_reloaded",
            Event::ModelRefused { .. } => "model_refused",
        }
    }

    /// The scan (or file) the event is about.
    pub fn scan(&self) -> &Path {
        match self {
            Event::Claimed { scan, .. }
            | Event::Stage { scan, .. }
            | Event::Retrying { scan, .. }
            | Event::Done { scan, .. }
            | Event::Failed { scan, .. }
            | Event::Returned { scan }
            | Event::TakenOver { scan, .. }
            | Event::Blocked { scan, .. }
            | Event::Vanished { scan } => scan,
            Event::Swept { path } => path,
            Event::ModelReloaded { model, .. } | Event::ModelRefused { model, .. } => model,
        }
    }
}

/// Counts of a daemon run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WatchSummary {
    /// Scans moved to `done/` (skipped ones, whose cache was up to date, included).
    pub done: usize,
    /// Scans moved to `failed/` with an error report (ingest entries refused as scans included).
    pub failed: usize,
}

/// Errors that stop the daemon: only at start-up (a scan's failure does not: it goes to
/// `failed/`; a file system error later is logged and retried).
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// The root's folders could not be created or listed.
    #[error(transparent)]
    Root(#[from] RootError),
    /// This node's journal could not be opened, locked, read or written.
    #[error(transparent)]
    Journal(#[from] JournalError),
}

/// A scan this daemon has claimed.
#[derive(Clone, Debug)]
struct Claim {
    /// Its path in `processing/`.
    path: PathBuf,
    /// Its file name there (the journal key).
    name: String,
    /// Its ingest folder, relative to the root.
    origin: PathBuf,
    claimed: String,
}

/// The loop's state.
struct Daemon<'a, L: FnMut(&Event)> {
    root: &'a Root,
    settings: &'a WatchSettings,
    /// The synthesis settings for the model in use ([`SynthSettings::retuned_for`]).
    synth: SynthSettings,
    status: &'a Status,
    journal: Journal,
    claims: HashMap<u64, Claim>,
    next_id: u64,
    summary: WatchSummary,
    log: L,
    /// Per kind of trouble, the last warning logged (so a lasting one is logged once).
    warned: HashMap<&'static str, String>,
    /// Scans that could not be claimed (or refused) and when to try them again.
    blocked: HashMap<PathBuf, Instant>,
    /// The last reason logged for each blocked scan (a lasting one is logged once).
    blocked_said: HashMap<PathBuf, String>,
    /// Scans a vanished ingest folder held, already reported.
    unlisted: BTreeSet<PathBuf>,
}

/// What the loop keeps between pipeline generations (a generation ends at a model switch).
struct LoopState {
    pending: VecDeque<u64>,
    tracker: Stability,
    last_orphan_check: Instant,
    last_heartbeat: Instant,
    model_watch: Option<ModelWatch>,
}

/// Runs the daemon on `root` with `model` until `stop` is set (then in-flight scans finish and
/// claimed, unstarted ones go back to their ingest folder) or, with `exit_when_idle`, until
/// there is nothing to do. `wake` interrupts the loop's waits (signals send on it).
pub fn watch(
    model: Model,
    root: &Root,
    settings: &WatchSettings,
    stop: &AtomicBool,
    wake: (crossbeam_channel::Sender<()>, Receiver<()>),
    status: &Status,
    load: &Arc<StageLoad>,
    log: impl FnMut(&Event),
) -> Result<WatchSummary, WatchError> {
    let journal = Journal::open(&root.journal, &settings.node)?;
    let mut d = Daemon {
        root,
        settings,
        synth: settings.synth.clone(),
        status,
        journal,
        claims: HashMap::new(),
        next_id: 0,
        summary: WatchSummary::default(),
        log,
        warned: HashMap::new(),
        blocked: HashMap::new(),
        blocked_said: HashMap::new(),
        unlisted: BTreeSet::new(),
    };
    d.sweep();
    let (wake_tx, wake_rx) = wake;
    let folders: Vec<PathBuf> = root.ingest_folders.iter().map(|(_, p)| p.clone()).collect();
    let _events = if settings.notify {
        let (ev, warning) = FsEvents::start(&folders, wake_tx.clone());
        if let Some(w) = warning {
            tracing::warn!("{w}");
        }
        Some(ev)
    } else {
        None
    };
    let now = Instant::now();
    let mut st = LoopState {
        pending: d.recover()?.into(),
        tracker: Stability::new(settings.stable),
        last_orphan_check: now,
        last_heartbeat: now,
        model_watch: settings.model_path.as_deref().map(|p| ModelWatch::new(p, settings.stable)),
    };
    let mut model = model;
    status.set_model(
        &settings.model_path.as_deref().map(|p| p.display().to_string()).unwrap_or_default(),
        &model.info.content_hash,
    );
    let result = loop {
        let ctx = ModelContext::new(&model, &d.synth.solve, d.synth.coarse_weight);
        let next = d.generation(&ctx, &mut st, stop, &wake_rx, load);
        drop(ctx);
        match next {
            Some(new) => {
                let path = settings.model_path.clone().unwrap_or_default();
                (d.log)(&Event::ModelReloaded {
                    model: path,
                    from: model.info.id(),
                    to: new.info.id(),
                });
                status.set_model(
                    &settings.model_path.as_deref().map(|p| p.display().to_string()).unwrap_or_default(),
                    &new.info.content_hash,
                );
                d.synth = settings.synth.retuned_for(&new, &settings.overrides);
                model = new;
            }
            None => break Ok(()),
        }
    };
    // Claimed but never started: back to their ingest folder for the next start (or another
    // daemon). A name taken there meanwhile keeps the scan in processing/ and the journal, so
    // this node's next run does it.
    for id in std::mem::take(&mut st.pending) {
        let Some(c) = d.claims.remove(&id) else { continue };
        let dir = root.ingest_dir(&c.origin).to_path_buf();
        match Root::put_back(&c.path, &dir) {
            Ok(true) => {
                d.journal_remove(&c.name);
                let back = dir.join(&c.name);
                d.status.upsert(view(id, &c, "returned", None));
                (d.log)(&Event::Returned { scan: back });
            }
            Ok(false) => {}
            Err(e) => tracing::warn!("{e} (it stays in processing/ for this node's next run)"),
        }
    }
    result.map(|()| d.summary)
}

/// A mesh file (not a sidecar or another file).
fn is_scan(p: &Path) -> bool {
    crate::mesh::io::MeshFormat::from_path(p).is_some()
}

/// How long a scan that could not be claimed waits before the next try.
fn blocked_retry(poll: Duration) -> Duration {
    (poll * 5).clamp(Duration::from_secs(1), Duration::from_secs(30))
}

fn view(id: u64, c: &Claim, state: &str, stage: Option<Stage>) -> JobView {
    JobView {
        id,
        scan: c.name.clone(),
        origin: c.origin.display().to_string(),
        state: state.into(),
        stage,
        claimed: c.claimed.clone(),
        updated: rfc3339(SystemTime::now()),
        cache: None,
        error: None,
        seconds: Default::default(),
    }
}

impl<L: FnMut(&Event)> Daemon<'_, L> {
    /// Logs `message` as a warning of kind `slot` unless it was the last one of that kind.
    fn warn(&mut self, slot: &'static str, message: String) {
        if self.warned.get(slot) != Some(&message) {
            tracing::warn!("{message}");
            self.warned.insert(slot, message);
        }
    }

    /// The trouble of kind `slot` is over.
    fn clear(&mut self, slot: &'static str) {
        self.warned.remove(slot);
    }

    /// Saves a journal change; a failure is logged and the change is saved with the next one.
    fn journal_set(&mut self, name: &str, state: JobState, stage: Option<Stage>, origin: &Path) {
        match self.journal.set(name, state, stage, origin) {
            Ok(()) => self.clear("journal"),
            Err(e) => self.warn("journal", format!("{e} (kept in memory; saved with the next change)")),
        }
    }

    fn journal_remove(&mut self, name: &str) {
        match self.journal.remove(name) {
            Ok(()) => self.clear("journal"),
            Err(e) => self.warn("journal", format!("{e} (kept in memory; saved with the next change)")),
        }
    }

    /// Removes the temporaries of this node's dead processes.
    fn sweep(&mut self) {
        let pids: BTreeSet<u32> = self.journal.file.earlier_pids.iter().copied().collect();
        let (removed, left) = super::sweep::sweep(self.root, &self.settings.node, &pids);
        for path in removed {
            (self.log)(&Event::Swept { path });
        }
        if let Err(e) = self.journal.swept(&left) {
            self.warn("journal", e.to_string());
        }
    }

    /// One pipeline generation on `ctx`'s model: until stopped (`None`) or until a new model is
    /// loaded and the pipeline has drained (`Some`, to be run next).
    fn generation(
        &mut self,
        ctx: &ModelContext<'_>,
        st: &mut LoopState,
        stop: &AtomicBool,
        wake_rx: &Receiver<()>,
        load: &Arc<StageLoad>,
    ) -> Option<Model> {
        let settings = self.settings;
        let root = self.root;
        let capacity = settings.pipeline.workers.capacity();
        let (job_tx, job_rx) = bounded::<JobInput>(1);
        let (ev_tx, ev_rx) = unbounded::<PipelineEvent>();
        let mut in_flight: BTreeSet<u64> = BTreeSet::new();
        let mut next_model: Option<Model> = None;
        std::thread::scope(|s| {
            let load = &**load;
            let pipeline = &settings.pipeline;
            s.spawn(move || run_pipeline(ctx, pipeline, job_rx, ev_tx, load));
            loop {
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                if next_model.is_some() && in_flight.is_empty() {
                    break;
                }
                // Hand claimed scans to the pipeline while it takes them (not while a new
                // model waits for the pipeline to drain).
                while let Some(&id) = st.pending.front().filter(|_| next_model.is_none()) {
                    let Some(input) = self.job_input(ctx, id) else {
                        st.pending.pop_front();
                        continue;
                    };
                    match job_tx.try_send(input) {
                        Ok(()) => {
                            st.pending.pop_front();
                            in_flight.insert(id);
                        }
                        Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => break,
                    }
                }
                match root.ensure_folders() {
                    Ok(made) => {
                        self.clear("folders");
                        for m in made {
                            tracing::warn!("{}: the folder had vanished; recreated", m.display());
                        }
                    }
                    Err(e) => self.warn("folders", format!("{e}; retrying every poll")),
                }
                // List the ingest folders; claim stable scans while there is room.
                let mut listing = Vec::new();
                for (_, dir) in &root.ingest_folders {
                    // A folder that went away (an unmounted share) is reported, and recreated
                    // when possible; the other folders go on.
                    match Root::files_in(dir) {
                        Ok(files) => listing.extend(files),
                        Err(e) => {
                            if self.unlisted.insert(dir.clone()) {
                                tracing::warn!("{e}; retrying every poll");
                            }
                            let _ = std::fs::create_dir_all(dir);
                            continue;
                        }
                    }
                    self.unlisted.remove(dir);
                    if let Ok(odd) = Root::unusable_in(dir) {
                        for (path, why) in odd {
                            self.refuse(&path, &why);
                        }
                    }
                }
                let now = Instant::now();
                self.blocked.retain(|_, until| *until > now);
                let ready = st.tracker.observe(&listing, now);
                let scans: Vec<&Path> = listing.iter().map(|s| s.path.as_path()).filter(|p| is_scan(p)).collect();
                self.status.set_waiting(scans.len());
                for scan in ready.iter().filter(|p| is_scan(p)) {
                    if self.claims.len() >= capacity {
                        break;
                    }
                    if self.blocked.contains_key(scan) {
                        continue;
                    }
                    // Sidecars being written must have settled too (links are checked later).
                    let settling = sidecar::sidecars_of(scan)
                        .iter()
                        .any(|(_, side)| listing.iter().any(|f| &f.path == side) && !ready.contains(side));
                    if settling {
                        continue;
                    }
                    if let Some(id) = self.claim(scan) {
                        st.pending.push_back(id);
                    }
                }
                if now.duration_since(st.last_orphan_check) >= settings.lease / 2 {
                    let adopted = self.adopt_orphans();
                    st.pending.extend(adopted);
                    self.sweep();
                    self.blocked_said.retain(|p, _| p.symlink_metadata().is_ok());
                    st.last_orphan_check = now;
                }
                if now.duration_since(st.last_heartbeat) >= settings.lease / 3 {
                    match self.journal.save() {
                        Ok(()) => self.clear("journal"),
                        Err(e) => self.warn("journal", format!("{e} (heartbeat; retrying)")),
                    }
                    self.status.set_heartbeat(journal::unix_now());
                    st.last_heartbeat = now;
                }
                // A new model file: loaded and verified here; used once the pipeline is empty.
                if next_model.is_none() {
                    if let Some(mw) = st.model_watch.as_mut() {
                        match mw.poll(now) {
                            Some(Ok(m)) if m.info.content_hash == ctx.model.info.content_hash => {}
                            Some(Ok(m)) => match self.check_options(&m) {
                                Ok(()) => next_model = Some(m),
                                Err(error) => {
                                    let model = mw.path().to_path_buf();
                                    (self.log)(&Event::ModelRefused {
                                        model,
                                        error: format!("{error}; still using {}", ctx.model.info.id()),
                                    });
                                }
                            },
                            Some(Err(e)) => {
                                let model = mw.path().to_path_buf();
                                (self.log)(&Event::ModelRefused {
                                    model,
                                    error: format!("{e}; still using {}", ctx.model.info.id()),
                                });
                            }
                            None => {}
                        }
                    }
                }
                if settings.exit_when_idle && next_model.is_none() && scans.is_empty() && st.pending.is_empty() && in_flight.is_empty() {
                    break;
                }
                // Wait for the next thing to do: a pipeline event, a file system event or
                // signal, a file becoming stable, or the poll period.
                let mut deadline = now + settings.poll;
                for t in [st.tracker.next_deadline(), st.model_watch.as_ref().and_then(|m| m.next_deadline())]
                    .into_iter()
                    .flatten()
                {
                    if t > now {
                        deadline = deadline.min(t + Duration::from_millis(5));
                    }
                }
                let timeout = deadline.saturating_duration_since(Instant::now());
                select! {
                    recv(ev_rx) -> e => if let Ok(e) = e { self.pipeline_event(e, &mut in_flight); },
                    recv(wake_rx) -> _ => {},
                    default(timeout) => {},
                }
                while let Ok(e) = ev_rx.try_recv() {
                    self.pipeline_event(e, &mut in_flight);
                }
            }
            drop(job_tx);
            // Let the jobs inside the pipeline finish.
            for e in ev_rx.iter() {
                self.pipeline_event(e, &mut in_flight);
            }
        });
        if stop.load(Ordering::SeqCst) || (settings.exit_when_idle && next_model.is_none()) {
            return None;
        }
        next_model
    }

    /// Every ingest folder's options must resolve against a new model before it is used.
    fn check_options(&self, model: &Model) -> Result<(), String> {
        let synth = self.settings.synth.retuned_for(model, &self.settings.overrides);
        for ((rel, _), o) in self.root.ingest_folders.iter().zip(&self.settings.options) {
            o.settings(model, &synth, rel)
                .map_err(|e| format!("ingest folder {}: {e}", rel.display()))?;
        }
        Ok(())
    }

    /// An entry of an ingest folder that cannot be a scan goes to `failed/` with the reason
    /// (and its sidecars with it); when it cannot be moved it stays, is logged (once per
    /// reason) and tried again later.
    fn refuse(&mut self, path: &Path, why: &str) {
        if self.blocked.contains_key(path) {
            return;
        }
        let name = path.file_name().map(failed_name).unwrap_or_default();
        let to = Root::free_name(&self.root.failed, &name);
        let to_name = to.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let error = format!("{}: {why}", path.display());
        let report_path = self.root.failed.join(format!("{to_name}.error.json"));
        let moved = ErrorReport::new(&to_name, Stage::Ingest, &error)
            .write(&report_path)
            .map_err(|e| e.to_string())
            .and_then(|()| {
                Root::move_to(path, &to).and_then(|()| Root::move_sidecars(path, &to)).map_err(|e| {
                    let _ = std::fs::remove_file(&report_path);
                    e.to_string()
                })
            });
        match moved {
            Ok(()) => {
                self.blocked_said.remove(path);
                self.summary.failed += 1;
                let id = self.next_id;
                self.next_id += 1;
                let now = rfc3339(SystemTime::now());
                let mut v = JobView {
                    id,
                    scan: to_name,
                    origin: String::new(),
                    state: "failed".into(),
                    stage: Some(Stage::Ingest),
                    claimed: now.clone(),
                    updated: now,
                    cache: None,
                    error: Some(error.clone()),
                    seconds: Default::default(),
                };
                if let Some((rel, _)) = self.root.ingest_folders.iter().find(|(_, p)| Some(p.as_path()) == path.parent()) {
                    v.origin = rel.display().to_string();
                }
                self.status.upsert(v);
                (self.log)(&Event::Failed {
                    scan: to,
                    stage: Stage::Ingest,
                    error,
                });
            }
            Err(more) => self.block(path, format!("{error}; and it cannot be moved to failed/: {more}")),
        }
    }

    /// `path` cannot be claimed or moved now: tried again after a while; the reason is logged
    /// when it is new for that path.
    fn block(&mut self, path: &Path, error: String) {
        self.blocked
            .insert(path.to_path_buf(), Instant::now() + blocked_retry(self.settings.poll));
        // The retry delay in the message is not part of what makes it new.
        let key = error.split("; left in its folder").next().unwrap_or(&error).to_string();
        if self.blocked_said.get(path) != Some(&key) {
            self.blocked_said.insert(path.to_path_buf(), key);
            (self.log)(&Event::Blocked {
                scan: path.to_path_buf(),
                error,
            });
        }
    }

    /// Registers a claim of this daemon and returns its id.
    fn add(&mut self, path: PathBuf, origin: PathBuf, recovered: bool) -> u64 {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        self.journal_set(&name, JobState::Claimed, None, &origin);
        let id = self.next_id;
        self.next_id += 1;
        let claim = Claim {
            path: path.clone(),
            name,
            origin,
            claimed: rfc3339(SystemTime::now()),
        };
        self.status.upsert(view(id, &claim, "claimed", None));
        self.claims.insert(id, claim);
        (self.log)(&Event::Claimed { scan: path, recovered });
        id
    }

    /// Start-up: this node's journalled claims, then scans nobody owns.
    fn recover(&mut self) -> Result<Vec<u64>, WatchError> {
        let mut ids = Vec::new();
        // A claim this node journalled but lost to a live peer (both were `claiming`): the
        // peer's journal lists it past that state.
        let now = journal::unix_now();
        let lease = self.settings.lease.as_secs().max(1);
        let peers_own: BTreeSet<String> = journal::peers(&self.root.journal, &self.settings.node)
            .into_iter()
            .filter(|p| p.heartbeat + lease >= now)
            .flat_map(|p| p.jobs.into_iter().filter(|(_, r)| r.state != JobState::Claiming).map(|(n, _)| n))
            .collect();
        let listed: Vec<(String, PathBuf)> = self.journal.file.jobs.iter().map(|(n, r)| (n.clone(), r.origin.clone())).collect();
        for (name, origin) in listed {
            let path = self.root.processing.join(&name);
            if peers_own.contains(&name) && self.journal.file.jobs.get(&name).is_some_and(|r| r.state == JobState::Claiming) {
                self.journal.remove(&name)?;
            } else if std::fs::symlink_metadata(&path).is_ok() {
                ids.push(self.add(path, origin, true));
            } else {
                // Never claimed (the claim lost a race) or already moved on.
                self.journal.remove(&name)?;
            }
        }
        ids.extend(self.adopt_orphans());
        Ok(ids)
    }

    /// Scans in `processing/` that no live daemon owns: adopted directly when no other daemon
    /// is alive, else put back into their ingest folder (where the exclusive claim decides);
    /// those of a daemon whose heartbeat is older than the lease likewise.
    fn adopt_orphans(&mut self) -> Vec<u64> {
        let mine: BTreeSet<String> = self.claims.values().map(|c| c.name.clone()).collect();
        let peers = journal::peers(&self.root.journal, &self.settings.node);
        let now = journal::unix_now();
        let lease = self.settings.lease.as_secs().max(1);
        let alive = |p: &journal::JournalFile| p.heartbeat + lease >= now;
        let any_alive = peers.iter().any(alive);
        let mut ids = Vec::new();
        let scans = match Root::scans_in(&self.root.processing) {
            Ok(s) => {
                self.clear("orphans");
                s
            }
            Err(e) => {
                self.warn("orphans", e.to_string());
                return ids;
            }
        };
        for s in scans {
            let name = s.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if mine.contains(&name) || self.journal.file.jobs.contains_key(&name) {
                continue;
            }
            let owner = peers.iter().find(|p| p.jobs.contains_key(&name));
            let origin = owner
                .and_then(|p| p.jobs.get(&name))
                .map(|r| r.origin.clone())
                .unwrap_or_else(|| self.root.ingest_folders[0].0.clone());
            match owner {
                Some(p) if alive(p) => continue,
                None if !any_alive => ids.push(self.add(s.path.clone(), origin, true)),
                None => {
                    // Perhaps a peer's claim that is being journalled right now: only once it
                    // is older than the lease.
                    let age = s
                        .modified
                        .and_then(|m| SystemTime::now().duration_since(m).ok())
                        .unwrap_or_default();
                    let ctime_age = ctime_age(&s.path).unwrap_or(age);
                    if ctime_age > self.settings.lease {
                        self.take_over(&s.path, &origin, "nobody");
                    }
                }
                Some(p) => {
                    let from = p.node.clone();
                    self.take_over(&s.path, &origin, &from);
                }
            }
        }
        ids
    }

    fn take_over(&mut self, path: &Path, origin: &Path, from: &str) {
        let dir = self.root.ingest_dir(origin).to_path_buf();
        match Root::put_back(path, &dir) {
            Ok(true) => {
                let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                (self.log)(&Event::TakenOver {
                    scan: dir.join(name),
                    from: from.to_string(),
                });
            }
            Ok(false) => {}
            Err(e) => self.warn("takeover", format!("{e} (tried again with the next orphan check)")),
        }
    }

    /// Claims `scan` from an ingest folder: journalled first, then the exclusive claim, then
    /// its sidecars follow it into `processing/`. A scan that cannot be claimed now (a
    /// permission, a read-only folder, the journal cannot be written) stays, is logged, and is
    /// tried again after a while.
    fn claim(&mut self, scan: &Path) -> Option<u64> {
        let name = scan.file_name().map(|n| n.to_string_lossy().into_owned())?;
        let origin = self
            .root
            .ingest_folders
            .iter()
            .find(|(_, p)| Some(p.as_path()) == scan.parent())
            .map(|(r, _)| r.clone())
            .unwrap_or_default();
        if self.journal.file.jobs.contains_key(&name) {
            return None;
        }
        let block = |d: &mut Self, error: String| d.block(scan, error);
        if let Err(e) = self.journal.set(&name, JobState::Claiming, None, &origin) {
            let _ = self.journal.file.jobs.remove(&name);
            block(self, format!("{e}; not claimed"));
            return None;
        }
        match self.root.claim(scan) {
            Ok(Some(claimed)) => {
                self.blocked_said.remove(scan);
                if let Err(e) = Root::move_sidecars(scan, &claimed) {
                    // The sidecar is checked (and the scan failed with the reason) when the job
                    // starts, if it is still missing then.
                    tracing::warn!("{e}");
                }
                Some(self.add(claimed, origin, false))
            }
            Ok(None) => {
                self.journal_remove(&name);
                None
            }
            Err(e) => {
                self.journal_remove(&name);
                block(
                    self,
                    format!(
                        "{e}; left in its folder, tried again in {} s",
                        blocked_retry(self.settings.poll).as_secs()
                    ),
                );
                None
            }
        }
    }

    /// The pipeline input of claim `id`, or `None` when its options are unusable (it then
    /// goes to `failed/` at once) or the scan vanished.
    fn job_input(&mut self, ctx: &ModelContext<'_>, id: u64) -> Option<JobInput> {
        let c = self.claims.get(&id).cloned()?;
        if std::fs::symlink_metadata(&c.path).is_err() {
            self.vanished(id);
            return None;
        }
        let folder = self.root.ingest_folders.iter().position(|(r, _)| *r == c.origin).unwrap_or(0);
        let base = self.settings.options.get(folder).cloned().unwrap_or_default();
        let settings = (|| -> Result<_, String> {
            check_inside(&c.path, &self.root.dir).map_err(|e| e.to_string())?;
            let mut options = base;
            for (kind, side) in sidecar::sidecars_of(&c.path) {
                match kind {
                    "job" => options = options.overlay(&sidecar::read_job(&side, &self.root.dir).map_err(|e| e.to_string())?),
                    _ => check_inside(&side, &self.root.dir).map_err(|e| e.to_string())?,
                }
            }
            options
                .settings(ctx.model, &self.synth, &sidecar::sidecar_path(&c.path, "job"))
                .map_err(|e| e.to_string())
        })();
        match settings {
            Ok(settings) => Some(JobInput {
                id,
                scan: c.path.clone(),
                out: self.root.out.clone(),
                settings,
            }),
            Err(error) => {
                self.finish(
                    id,
                    Outcome::Failed {
                        stage: Stage::Ingest,
                        error,
                    },
                    Vec::new(),
                );
                None
            }
        }
    }

    fn pipeline_event(&mut self, e: PipelineEvent, in_flight: &mut BTreeSet<u64>) {
        match e {
            PipelineEvent::Entered { id, stage } => {
                if let Some(c) = self.claims.get(&id).cloned() {
                    self.journal_set(&c.name, JobState::Running, Some(stage), &c.origin);
                    self.status.set_state(id, "running", Some(stage));
                    (self.log)(&Event::Stage { scan: c.path, stage });
                }
            }
            PipelineEvent::Retrying { id, attempt, error } => {
                if let Some(c) = self.claims.get(&id) {
                    self.status.retried();
                    (self.log)(&Event::Retrying {
                        scan: c.path.clone(),
                        attempt,
                        error,
                    });
                }
            }
            PipelineEvent::Finished { id, outcome, seconds } => {
                in_flight.remove(&id);
                self.finish(id, outcome, seconds);
            }
        }
    }

    /// A claimed scan was deleted from `processing/`: logged, forgotten; its sidecars (if any)
    /// are moved to `failed/`.
    fn vanished(&mut self, id: u64) {
        let Some(c) = self.claims.remove(&id) else { return };
        for (kind, side) in sidecar::sidecars_of(&c.path) {
            let to = Root::free_name(
                &self.root.failed,
                &format!("{}.{kind}.json", failed_name(std::ffi::OsStr::new(&c.name))),
            );
            if let Err(e) = Root::move_to(&side, &to) {
                tracing::warn!("{e}");
            }
        }
        self.journal_remove(&c.name);
        let mut v = view(id, &c, "vanished", None);
        v.error = Some("deleted from processing/ after its claim".into());
        self.status.upsert(v);
        (self.log)(&Event::Vanished { scan: c.path });
    }

    /// Moves a finished scan (and its sidecars) to `done/` or `failed/` and forgets it.
    fn finish(&mut self, id: u64, outcome: Outcome, seconds: Vec<(Stage, f64)>) {
        let Some(c) = self.claims.get(&id).cloned() else { return };
        if std::fs::symlink_metadata(&c.path).is_err() {
            self.vanished(id);
            return;
        }
        self.claims.remove(&id);
        let mut v = view(id, &c, "done", None);
        v.seconds = seconds.iter().map(|(s, t)| (s.name().to_string(), *t)).collect();
        let event = match outcome {
            Outcome::Done { dir, skipped } => {
                self.journal_set(&c.name, JobState::Done, None, &c.origin);
                let to = Root::free_name(&self.root.done, &c.name);
                match Root::move_to(&c.path, &to).and_then(|()| Root::move_sidecars(&c.path, &to)) {
                    Ok(()) => {
                        self.summary.done += 1;
                        v.state = if skipped { "skipped" } else { "done" }.into();
                        v.cache = Some(dir.display().to_string());
                        Event::Done {
                            scan: to,
                            cache: dir,
                            skipped,
                        }
                    }
                    Err(e) => {
                        // The cache is complete; the scan stays in processing/ and the journal,
                        // so the next start moves it (finding the cache up to date).
                        v.state = "failed".into();
                        v.error = Some(e.to_string());
                        self.status.upsert(v);
                        (self.log)(&Event::Failed {
                            scan: c.path.clone(),
                            stage: Stage::Export,
                            error: e.to_string(),
                        });
                        return;
                    }
                }
            }
            Outcome::Failed { stage, error } => {
                self.journal_set(&c.name, JobState::Failed, Some(stage), &c.origin);
                // A name too long for its report beside it is shortened in failed/.
                let to = Root::free_name(&self.root.failed, &failed_name(c.path.file_name().unwrap_or_default()));
                let to_name = to.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                // The report first: after a crash between the two steps the scan is still in
                // processing/ and is redone, rewriting the report.
                let report = ErrorReport::new(&to_name, stage, &error).write(&self.root.failed.join(format!("{to_name}.error.json")));
                let moved = report.map_err(|e| e.to_string()).and_then(|()| {
                    Root::move_to(&c.path, &to)
                        .and_then(|()| Root::move_sidecars(&c.path, &to))
                        .map_err(|e| e.to_string())
                });
                self.summary.failed += 1;
                v.state = "failed".into();
                v.stage = Some(stage);
                match moved {
                    Ok(()) => {
                        v.error = Some(error.clone());
                        Event::Failed { scan: to, stage, error }
                    }
                    Err(more) => {
                        let error = format!("{error}; and then: {more}");
                        v.error = Some(error.clone());
                        self.status.upsert(v);
                        (self.log)(&Event::Failed {
                            scan: c.path.clone(),
                            stage,
                            error,
                        });
                        return;
                    }
                }
            }
        };
        self.journal_remove(&c.name);
        self.status.upsert(v);
        (self.log)(&event);
    }
}

/// Time since the inode of `path` last changed (a hard link or rename updates it).
fn ctime_age(path: &Path) -> Option<Duration> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::symlink_metadata(path).ok()?;
    let ctime = std::time::UNIX_EPOCH + Duration::new(m.ctime().max(0) as u64, m.ctime_nsec().clamp(0, 999_999_999) as u32);
    SystemTime::now().duration_since(ctime).ok()
}
