//! The journal of job states: `ROOT/journal/<node>.json`, one file per daemon (so daemons on
//! one shared root never write the same file), rewritten tmp → fsync → rename on every state
//! change and every heartbeat (`schemas/journal.schema.json`, format `rigsynth.journal/1`).
//!
//! It records which scans in `processing/` this daemon owns and how far each got. After a
//! crash (`kill -9`, power loss) the restarted daemon of the same node finishes or redoes every
//! scan its journal lists; a scan listed by a daemon whose heartbeat is older than the lease is
//! taken over by the others (put back into its ingest folder, where the normal exclusive claim
//! decides who takes it). A scan is written into the journal *before* it is claimed, so no
//! claim is ever unrecorded.
//!
//! `ROOT/journal/<node>.lock` (an advisory `flock`) keeps a second daemon from running under
//! the same node name on one machine.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::atomic;
use crate::pipeline::job::Stage;

/// Format tag of a journal file.
pub const JOURNAL_FORMAT: &str = "rigsynth.journal/1";

/// Errors of the journal.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// Creating the journal folder, opening or locking `<node>.lock`, or writing `<node>.json`
    /// failed.
    #[error("{file}: cannot write the journal: {source}")]
    Write {
        /// The folder or file that failed: `journal/`, `<node>.lock` or `<node>.json`.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A journal file could not be read (not a regular file, too large, unreadable).
    #[error("{file}: cannot read the journal: {source}")]
    Read {
        /// Path of the journal file.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A journal file is not valid `rigsynth.journal/1` JSON.
    #[error("{file}: not a {JOURNAL_FORMAT} journal: {message} (move it away to start afresh; the scans in processing/ are then redone)")]
    Parse {
        /// Path of the journal file.
        file: PathBuf,
        /// What is wrong (the JSON parser's message, or the format tag found).
        message: String,
    },
    /// `<node>.lock` is already held: another daemon of this node name runs on this machine.
    #[error("{file}: another daemon with node name {node:?} is running on this root (give each daemon its own --node)")]
    NodeTaken {
        /// Path of the lock file, `journal/<node>.lock`.
        file: PathBuf,
        /// The node name taken.
        node: String,
    },
}

/// Where a job is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// About to be claimed (written before the claim).
    Claiming,
    /// In `processing/`, waiting for the pipeline.
    Claimed,
    /// In a stage of the pipeline.
    Running,
    /// The cache is complete; the scan is being moved to `done/`.
    Done,
    /// The error report is written; the scan is being moved to `failed/`.
    Failed,
}

/// One job of the journal, keyed by its file name in `processing/`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct JobRecord {
    /// Where the job is now.
    pub state: JobState,
    /// The stage it is in or failed in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stage: Option<Stage>,
    /// The ingest folder it came from, relative to the root.
    pub origin: PathBuf,
    /// Runs started (1 on the first; more after a restart or a takeover).
    pub attempts: u32,
    /// When it was claimed, RFC 3339 UTC.
    pub claimed: String,
    /// Last change, RFC 3339 UTC.
    pub updated: String,
}

/// A journal file.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct JournalFile {
    /// Always `rigsynth.journal/1`.
    pub format: String,
    /// Name of the daemon that owns the journal (`--node`, default the host name); the file is
    /// `<node>.json`.
    pub node: String,
    /// Process id of the daemon that wrote it.
    pub pid: u32,
    /// Version of the rigsynth that wrote it (the crate version).
    pub rigsynth_version: String,
    /// Seconds since 1970 of the last write; older than the lease means the daemon is gone.
    pub heartbeat: u64,
    /// Jobs by file name in `processing/`.
    pub jobs: BTreeMap<String, JobRecord>,
    /// Process ids of this node's earlier runs whose temporaries (`.<name>.tmp-<pid>`) may still
    /// lie in the root; swept at start and periodically, then forgotten.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub earlier_pids: Vec<u32>,
}

/// Earlier pids kept at most.
const MAX_EARLIER_PIDS: usize = 32;

/// This daemon's journal.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    /// The journal's content as last set; [`Journal::save`] writes it.
    pub file: JournalFile,
    _lock: File,
}

/// Seconds since 1970.
pub fn unix_now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0)
}

/// Reads a journal file.
pub fn read_journal(path: &Path) -> Result<JournalFile, JournalError> {
    let bytes = crate::confine::read_regular(path, crate::confine::MAX_SMALL_BYTES).map_err(|source| JournalError::Read {
        file: path.to_path_buf(),
        source,
    })?;
    let parse = |message: String| JournalError::Parse {
        file: path.to_path_buf(),
        message,
    };
    let j: JournalFile = serde_json::from_slice(&bytes).map_err(|e| parse(e.to_string()))?;
    if j.format != JOURNAL_FORMAT {
        return Err(parse(format!("format is {:?}", j.format)));
    }
    Ok(j)
}

impl Journal {
    /// Opens (or starts) the journal of `node` in `dir`, taking its lock. The jobs a previous
    /// run of this node left are kept: they are this run's to finish.
    pub fn open(dir: &Path, node: &str) -> Result<Journal, JournalError> {
        std::fs::create_dir_all(dir).map_err(|source| JournalError::Write {
            file: dir.to_path_buf(),
            source,
        })?;
        let path = dir.join(format!("{node}.json"));
        let lock_path = dir.join(format!("{node}.lock"));
        let lock = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(|source| JournalError::Write {
                file: lock_path.clone(),
                source,
            })?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(JournalError::NodeTaken {
                    file: lock_path,
                    node: node.to_string(),
                })
            }
            Err(std::fs::TryLockError::Error(source)) => return Err(JournalError::Write { file: lock_path, source }),
        }
        let (jobs, mut earlier_pids) = match std::fs::symlink_metadata(&path) {
            Ok(_) => {
                let old = read_journal(&path)?;
                let mut pids = old.earlier_pids;
                pids.push(old.pid);
                (old.jobs, pids)
            }
            Err(_) => (BTreeMap::new(), Vec::new()),
        };
        let me = std::process::id();
        earlier_pids.retain(|&p| p != me);
        earlier_pids.dedup();
        if earlier_pids.len() > MAX_EARLIER_PIDS {
            earlier_pids.drain(..earlier_pids.len() - MAX_EARLIER_PIDS);
        }
        let file = JournalFile {
            format: JOURNAL_FORMAT.into(),
            node: node.to_string(),
            pid: std::process::id(),
            rigsynth_version: env!("CARGO_PKG_VERSION").into(),
            heartbeat: unix_now(),
            jobs,
            earlier_pids,
        };
        let mut j = Journal { path, file, _lock: lock };
        j.save()?;
        Ok(j)
    }

    /// Writes the journal durably (also the heartbeat).
    pub fn save(&mut self) -> Result<(), JournalError> {
        self.file.heartbeat = unix_now();
        let write = |source| JournalError::Write {
            file: self.path.clone(),
            source,
        };
        let mut text = serde_json::to_vec_pretty(&self.file).map_err(|e| write(std::io::Error::other(e)))?;
        text.push(b'\n');
        match atomic::write_file(&self.path, &text) {
            // The journal folder was deleted: recreate it.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                if let Some(dir) = self.path.parent() {
                    std::fs::create_dir_all(dir).map_err(write)?;
                }
                atomic::write_file(&self.path, &text).map_err(write)
            }
            other => other.map_err(write),
        }
    }

    /// Forgets earlier pids with nothing left to sweep (`left`: those that still have) and saves.
    pub fn swept(&mut self, left: &std::collections::BTreeSet<u32>) -> Result<(), JournalError> {
        let before = self.file.earlier_pids.len();
        self.file.earlier_pids.retain(|p| left.contains(p));
        if self.file.earlier_pids.len() != before {
            self.save()
        } else {
            Ok(())
        }
    }

    /// Records `name` (a file name in `processing/`) in `state` and saves.
    pub fn set(&mut self, name: &str, state: JobState, stage: Option<Stage>, origin: &Path) -> Result<(), JournalError> {
        let now = super::failure::rfc3339(SystemTime::now());
        let rec = self.file.jobs.entry(name.to_string()).or_insert_with(|| JobRecord {
            state,
            stage: None,
            origin: origin.to_path_buf(),
            attempts: 0,
            claimed: now.clone(),
            updated: now.clone(),
        });
        if state == JobState::Claimed {
            rec.attempts += 1;
        }
        rec.state = state;
        rec.stage = stage.or(rec.stage);
        rec.updated = now;
        self.save()
    }

    /// Forgets `name` (its scan left `processing/`) and saves.
    pub fn remove(&mut self, name: &str) -> Result<(), JournalError> {
        if self.file.jobs.remove(name).is_some() {
            self.save()
        } else {
            Ok(())
        }
    }
}

/// The other daemons' journals in `dir` (unreadable ones are reported and treated as absent).
pub fn peers(dir: &Path, me: &str) -> Vec<JournalFile> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut out = Vec::new();
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if !name.ends_with(".json") || name.starts_with('.') || name == format!("{me}.json") {
            continue;
        }
        match read_journal(&p) {
            Ok(j) => out.push(j),
            Err(err) => tracing::warn!("{err}"),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn journal_survives_reopening_and_refuses_a_second_holder() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("journal");
        let mut j = Journal::open(&dir, "node-a").unwrap();
        j.set("anna.obj", JobState::Claiming, None, Path::new("ingest")).unwrap();
        j.set("anna.obj", JobState::Claimed, None, Path::new("ingest")).unwrap();
        j.set("anna.obj", JobState::Running, Some(Stage::GlobalFit), Path::new("ingest"))
            .unwrap();
        assert!(matches!(Journal::open(&dir, "node-a"), Err(JournalError::NodeTaken { .. })));
        let on_disk = read_journal(&dir.join("node-a.json")).unwrap();
        assert_eq!(on_disk.jobs["anna.obj"].stage, Some(Stage::GlobalFit));
        assert_eq!(on_disk.jobs["anna.obj"].attempts, 1);
        assert_eq!(peers(&dir, "node-b").len(), 1);
        assert!(peers(&dir, "node-a").is_empty());
        drop(j);
        let again = Journal::open(&dir, "node-a").unwrap();
        assert_eq!(again.file.jobs["anna.obj"].state, JobState::Running, "a restart keeps its jobs");
        std::fs::write(dir.join("bad.json"), b"{").unwrap();
        assert!(matches!(read_journal(&dir.join("bad.json")), Err(JournalError::Parse { .. })));
    }
}
