//! The daemon's loop: notice scans in the ingest folders, claim stable ones while the pipeline
//! has room, hand them to the staged pipeline ([`crate::pipeline::stages`]), move each to
//! `done/` or `failed/` when it ends, keep the journal, until told to stop.
//!
//! The loop runs on one thread and owns every file move and journal write; the stage workers
//! only compute and write caches. It wakes on pipeline events, file system events, signals and
//! the poll timer.

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use crossbeam_channel::{bounded, select, unbounded, Receiver, TrySendError};

use super::failure::{rfc3339, ErrorReport};
use super::fs_events::FsEvents;
use super::journal::{self, JobState, Journal, JournalError};
use super::root::{Root, RootError};
use super::sidecar::{self, check_inside};
use super::stability::Stability;
use super::status::{JobView, Status};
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
    pub pipeline: PipelineSettings,
    /// Job options per ingest folder (same order as [`Root::ingest_folders`]), every layer
    /// below the scan's own sidecar already applied.
    pub options: Vec<JobOptions>,
    pub synth: SynthSettings,
    /// Return once the ingest folders hold no scan and nothing is in flight.
    pub exit_when_idle: bool,
}

/// A job state change, one per log line.
#[derive(Clone, Debug)]
pub enum Event {
    /// Claimed into `processing/` (or found there at start-up: `recovered`).
    Claimed { scan: PathBuf, recovered: bool },
    /// Entered a pipeline stage.
    Stage { scan: PathBuf, stage: Stage },
    /// A transient failure, tried again.
    Retrying { scan: PathBuf, attempt: u32, error: String },
    /// The cache is complete in `out/` and the scan is in `done/`.
    Done { scan: PathBuf, cache: PathBuf, skipped: bool },
    /// The scan is in `failed/` with its error report.
    Failed { scan: PathBuf, stage: Stage, error: String },
    /// Stopping: a claimed scan that was not started went back to its ingest folder.
    Returned { scan: PathBuf },
    /// A scan claimed by a daemon that stopped heart-beating went back to its ingest folder.
    TakenOver { scan: PathBuf, from: String },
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
        }
    }

    /// The scan the event is about.
    pub fn scan(&self) -> &Path {
        match self {
            Event::Claimed { scan, .. } | Event::Stage { scan, .. } | Event::Retrying { scan, .. } | Event::Done { scan, .. } | Event::Failed { scan, .. } | Event::Returned { scan } | Event::TakenOver { scan, .. } => scan,
        }
    }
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
    status: &'a Status,
    journal: Journal,
    claims: HashMap<u64, Claim>,
    next_id: u64,
    summary: WatchSummary,
    log: L,
}

/// Runs the daemon on `root` until `stop` is set (then in-flight scans finish and claimed,
/// unstarted ones go back to their ingest folder) or, with `exit_when_idle`, until there is
/// nothing to do. `wake` interrupts the loop's waits (signals send on it).
pub fn watch(ctx: &ModelContext<'_>, root: &Root, settings: &WatchSettings, stop: &AtomicBool, wake: (crossbeam_channel::Sender<()>, Receiver<()>), status: &Status, load: &Arc<StageLoad>, log: impl FnMut(&Event)) -> Result<WatchSummary, WatchError> {
    let journal = Journal::open(&root.journal, &settings.node)?;
    let mut d = Daemon { root, settings, status, journal, claims: HashMap::new(), next_id: 0, summary: WatchSummary::default(), log };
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
    let mut pending: VecDeque<u64> = d.recover()?.into();
    let capacity = settings.pipeline.workers.capacity();
    let (job_tx, job_rx) = bounded::<JobInput>(1);
    let (ev_tx, ev_rx) = unbounded::<PipelineEvent>();
    let mut tracker = Stability::new(settings.stable);
    let mut in_flight: BTreeSet<u64> = BTreeSet::new();
    let mut last_orphan_check = Instant::now();
    let mut last_heartbeat = Instant::now();
    let mut unlisted: BTreeSet<PathBuf> = BTreeSet::new();
    let result = std::thread::scope(|s| -> Result<(), WatchError> {
        let load = &**load;
        let pipeline = &settings.pipeline;
        s.spawn(move || run_pipeline(ctx, pipeline, job_rx, ev_tx, load));
        let result = (|| -> Result<(), WatchError> {
            loop {
                if stop.load(Ordering::SeqCst) {
                    return Ok(());
                }
                // Hand claimed scans to the pipeline while it takes them.
                while let Some(&id) = pending.front() {
                    let Some(input) = d.job_input(ctx, id)? else {
                        pending.pop_front();
                        continue;
                    };
                    match job_tx.try_send(input) {
                        Ok(()) => {
                            pending.pop_front();
                            in_flight.insert(id);
                        }
                        Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => break,
                    }
                }
                // List the ingest folders; claim stable scans while there is room.
                let mut listing = Vec::new();
                for (_, dir) in &root.ingest_folders {
                    // A folder that went away (an unmounted share) is reported, and recreated
                    // when possible; the other folders go on.
                    match Root::files_in(dir) {
                        Ok(files) => listing.extend(files),
                        Err(e) => {
                            if unlisted.insert(dir.clone()) {
                                tracing::warn!("{e}; retrying every poll");
                            }
                            let _ = std::fs::create_dir_all(dir);
                            continue;
                        }
                    }
                    unlisted.remove(dir);
                }
                let now = Instant::now();
                let ready = tracker.observe(&listing, now);
                let scans: Vec<&Path> = listing.iter().map(|s| s.path.as_path()).filter(|p| is_scan(p)).collect();
                status.set_waiting(scans.len());
                for scan in ready.iter().filter(|p| is_scan(p)) {
                    if d.claims.len() >= capacity {
                        break;
                    }
                    // Sidecars being written must have settled too (links are checked later).
                    let settling = sidecar::sidecars_of(scan).iter().any(|(_, side)| listing.iter().any(|f| &f.path == side) && !ready.contains(side));
                    if settling {
                        continue;
                    }
                    if let Some(id) = d.claim(scan)? {
                        pending.push_back(id);
                    }
                }
                if now.duration_since(last_orphan_check) >= settings.lease / 2 {
                    d.adopt_orphans()?.into_iter().for_each(|id| pending.push_back(id));
                    last_orphan_check = now;
                }
                if now.duration_since(last_heartbeat) >= settings.lease / 3 {
                    d.journal.save()?;
                    status.set_heartbeat(journal::unix_now());
                    last_heartbeat = now;
                }
                if settings.exit_when_idle && scans.is_empty() && pending.is_empty() && in_flight.is_empty() {
                    return Ok(());
                }
                // Wait for the next thing to do: a pipeline event, a file system event or
                // signal, a file becoming stable, or the poll period.
                let mut deadline = now + settings.poll;
                if let Some(t) = tracker.next_deadline().filter(|t| *t > now) {
                    deadline = deadline.min(t + Duration::from_millis(5));
                }
                let timeout = deadline.saturating_duration_since(Instant::now());
                select! {
                    recv(ev_rx) -> e => if let Ok(e) = e { d.pipeline_event(e, &mut in_flight)?; },
                    recv(wake_rx) -> _ => {},
                    default(timeout) => {},
                }
                while let Ok(e) = ev_rx.try_recv() {
                    d.pipeline_event(e, &mut in_flight)?;
                }
            }
        })();
        drop(job_tx);
        // Let the jobs inside the pipeline finish.
        for e in ev_rx.iter() {
            d.pipeline_event(e, &mut in_flight)?;
        }
        result
    });
    // Claimed but never started: back to their ingest folder for the next start (or another
    // daemon). A name taken there meanwhile keeps the scan in processing/ and the journal, so
    // this node's next run does it.
    for id in pending {
        let Some(c) = d.claims.remove(&id) else { continue };
        let dir = root.ingest_dir(&c.origin).to_path_buf();
        if Root::put_back(&c.path, &dir)? {
            d.journal.remove(&c.name)?;
            let back = dir.join(&c.name);
            d.status.upsert(view(id, &c, "returned", None));
            (d.log)(&Event::Returned { scan: back });
        }
    }
    result?;
    Ok(d.summary)
}

/// A mesh file (not a sidecar or another file).
fn is_scan(p: &Path) -> bool {
    crate::mesh::io::MeshFormat::from_path(p).is_some()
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
    /// Registers a claim of this daemon and returns its id.
    fn add(&mut self, path: PathBuf, origin: PathBuf, recovered: bool) -> Result<u64, WatchError> {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        self.journal.set(&name, JobState::Claimed, None, &origin)?;
        let id = self.next_id;
        self.next_id += 1;
        let claim = Claim { path: path.clone(), name, origin, claimed: rfc3339(SystemTime::now()) };
        self.status.upsert(view(id, &claim, "claimed", None));
        self.claims.insert(id, claim);
        (self.log)(&Event::Claimed { scan: path, recovered });
        Ok(id)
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
                ids.push(self.add(path, origin, true)?);
            } else {
                // Never claimed (the claim lost a race) or already moved on.
                self.journal.remove(&name)?;
            }
        }
        ids.extend(self.adopt_orphans()?);
        Ok(ids)
    }

    /// Scans in `processing/` that no live daemon owns: adopted directly when no other daemon
    /// is alive, else put back into their ingest folder (where the exclusive claim decides);
    /// those of a daemon whose heartbeat is older than the lease likewise.
    fn adopt_orphans(&mut self) -> Result<Vec<u64>, WatchError> {
        let mine: BTreeSet<String> = self.claims.values().map(|c| c.name.clone()).collect();
        let peers = journal::peers(&self.root.journal, &self.settings.node);
        let now = journal::unix_now();
        let lease = self.settings.lease.as_secs().max(1);
        let alive = |p: &journal::JournalFile| p.heartbeat + lease >= now;
        let any_alive = peers.iter().any(alive);
        let mut ids = Vec::new();
        for s in Root::scans_in(&self.root.processing)? {
            let name = s.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if mine.contains(&name) || self.journal.file.jobs.contains_key(&name) {
                continue;
            }
            let owner = peers.iter().find(|p| p.jobs.contains_key(&name));
            let origin = owner.and_then(|p| p.jobs.get(&name)).map(|r| r.origin.clone()).unwrap_or_else(|| self.root.ingest_folders[0].0.clone());
            match owner {
                Some(p) if alive(p) => continue,
                None if !any_alive => ids.push(self.add(s.path.clone(), origin, true)?),
                None => {
                    // Perhaps a peer's claim that is being journalled right now: only once it
                    // is older than the lease.
                    let age = s.modified.and_then(|m| SystemTime::now().duration_since(m).ok()).unwrap_or_default();
                    let ctime_age = ctime_age(&s.path).unwrap_or(age);
                    if ctime_age > self.settings.lease {
                        self.take_over(&s.path, &origin, "nobody")?;
                    }
                }
                Some(p) => {
                    let from = p.node.clone();
                    self.take_over(&s.path, &origin, &from)?;
                }
            }
        }
        Ok(ids)
    }

    fn take_over(&mut self, path: &Path, origin: &Path, from: &str) -> Result<(), WatchError> {
        let dir = self.root.ingest_dir(origin).to_path_buf();
        if Root::put_back(path, &dir)? {
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            (self.log)(&Event::TakenOver { scan: dir.join(name), from: from.to_string() });
        }
        Ok(())
    }

    /// Claims `scan` from an ingest folder: journalled first, then the exclusive claim, then
    /// its sidecars follow it into `processing/`.
    fn claim(&mut self, scan: &Path) -> Result<Option<u64>, WatchError> {
        let Some(name) = scan.file_name().map(|n| n.to_string_lossy().into_owned()) else { return Ok(None) };
        let origin = self.root.ingest_folders.iter().find(|(_, p)| Some(p.as_path()) == scan.parent()).map(|(r, _)| r.clone()).unwrap_or_default();
        if self.journal.file.jobs.contains_key(&name) {
            return Ok(None);
        }
        self.journal.set(&name, JobState::Claiming, None, &origin)?;
        match self.root.claim(scan)? {
            Some(claimed) => {
                Root::move_sidecars(scan, &claimed)?;
                Ok(Some(self.add(claimed, origin, false)?))
            }
            None => {
                self.journal.remove(&name)?;
                Ok(None)
            }
        }
    }

    /// The pipeline input of claim `id`, or `None` when its options are unusable (it then
    /// goes to `failed/` at once).
    fn job_input(&mut self, ctx: &ModelContext<'_>, id: u64) -> Result<Option<JobInput>, WatchError> {
        let Some(c) = self.claims.get(&id).cloned() else { return Ok(None) };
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
            options.settings(ctx.model, &self.settings.synth, &sidecar::sidecar_path(&c.path, "job")).map_err(|e| e.to_string())
        })();
        match settings {
            Ok(settings) => Ok(Some(JobInput { id, scan: c.path.clone(), out: self.root.out.clone(), settings })),
            Err(error) => {
                self.finish(id, Outcome::Failed { stage: Stage::Ingest, error }, Vec::new())?;
                Ok(None)
            }
        }
    }

    fn pipeline_event(&mut self, e: PipelineEvent, in_flight: &mut BTreeSet<u64>) -> Result<(), WatchError> {
        match e {
            PipelineEvent::Entered { id, stage } => {
                if let Some(c) = self.claims.get(&id).cloned() {
                    self.journal.set(&c.name, JobState::Running, Some(stage), &c.origin)?;
                    self.status.set_state(id, "running", Some(stage));
                    (self.log)(&Event::Stage { scan: c.path, stage });
                }
            }
            PipelineEvent::Retrying { id, attempt, error } => {
                if let Some(c) = self.claims.get(&id) {
                    self.status.retried();
                    (self.log)(&Event::Retrying { scan: c.path.clone(), attempt, error });
                }
            }
            PipelineEvent::Finished { id, outcome, seconds } => {
                in_flight.remove(&id);
                self.finish(id, outcome, seconds)?;
            }
        }
        Ok(())
    }

    /// Moves a finished scan (and its sidecars) to `done/` or `failed/` and forgets it.
    fn finish(&mut self, id: u64, outcome: Outcome, seconds: Vec<(Stage, f64)>) -> Result<(), WatchError> {
        let Some(c) = self.claims.remove(&id) else { return Ok(()) };
        let mut v = view(id, &c, "done", None);
        v.seconds = seconds.iter().map(|(s, t)| (s.name().to_string(), *t)).collect();
        let event = match outcome {
            Outcome::Done { dir, skipped } => {
                self.journal.set(&c.name, JobState::Done, None, &c.origin)?;
                let to = Root::free_name(&self.root.done, &c.name);
                match Root::move_to(&c.path, &to).and_then(|()| Root::move_sidecars(&c.path, &to)) {
                    Ok(()) => {
                        self.summary.done += 1;
                        v.state = if skipped { "skipped" } else { "done" }.into();
                        v.cache = Some(dir.display().to_string());
                        Event::Done { scan: to, cache: dir, skipped }
                    }
                    Err(e) => {
                        // The cache is complete; the scan stays in processing/ and the journal,
                        // so the next start moves it (finding the cache up to date).
                        v.state = "failed".into();
                        v.error = Some(e.to_string());
                        self.status.upsert(v);
                        (self.log)(&Event::Failed { scan: c.path.clone(), stage: Stage::Export, error: e.to_string() });
                        return Ok(());
                    }
                }
            }
            Outcome::Failed { stage, error } => {
                self.journal.set(&c.name, JobState::Failed, Some(stage), &c.origin)?;
                let to = Root::free_name(&self.root.failed, &c.name);
                let to_name = to.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                // The report first: after a crash between the two steps the scan is still in
                // processing/ and is redone, rewriting the report.
                let report = ErrorReport::new(&to_name, stage, &error).write(&self.root.failed.join(format!("{to_name}.error.json")));
                let moved = report.map_err(|e| e.to_string()).and_then(|()| Root::move_to(&c.path, &to).and_then(|()| Root::move_sidecars(&c.path, &to)).map_err(|e| e.to_string()));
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
                        (self.log)(&Event::Failed { scan: c.path.clone(), stage, error });
                        return Ok(());
                    }
                }
            }
        };
        self.journal.remove(&c.name)?;
        self.status.upsert(v);
        (self.log)(&event);
        Ok(())
    }
}

/// Time since the inode of `path` last changed (a hard link or rename updates it).
fn ctime_age(path: &Path) -> Option<Duration> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::symlink_metadata(path).ok()?;
    let ctime = std::time::UNIX_EPOCH + Duration::new(m.ctime().max(0) as u64, m.ctime_nsec().clamp(0, 999_999_999) as u32);
    SystemTime::now().duration_since(ctime).ok()
}
