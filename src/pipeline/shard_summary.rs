//! The per-shard summary a `batch` run writes for the farm (format `rigsynth.batch-summary/1`,
//! `schemas/batch-summary.schema.json`): what became of each of the shard's scans, the counts,
//! the seconds, and where it ran.
//!
//! It is written to `OUT/.rigsynth-batch/shard-<I>-of-<N>.json` (a cache name never starts
//! with `.`, so the folder cannot clash with a cache) atomically when the run ends, also when it
//! was interrupted; a re-run of the same shard (a requeued task) replaces it. `batch --collect`
//! merges the summaries of every shard ([`super::batch_report`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::batch::{Outcome, ScanOutcome};
use super::inputs::Shard;
use super::scheduler::ShardSource;

/// The `format` value of a shard summary.
pub const FORMAT: &str = "rigsynth.batch-summary/1";

/// The folder of the shard summaries inside a batch output folder.
pub const DIR: &str = ".rigsynth-batch";

/// Why a summary could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    /// Writing the summary (or creating its folder) failed.
    #[error("{path}: cannot write the batch summary: {source}")]
    Write {
        /// The summary file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Reading a summary failed.
    #[error("{path}: cannot read the batch summary: {source}")]
    Read {
        /// The summary file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A summary is not valid JSON of this format.
    #[error("{path}: not a {FORMAT} summary: {why}")]
    Invalid {
        /// The summary file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

/// A shard's place in the farm job.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ShardInfo {
    /// The shard index, `0 ≤ index < count`.
    pub index: usize,
    /// How many shards the inputs are split into.
    pub count: usize,
    /// Where the index came from.
    pub source: ShardSource,
}

/// What became of one scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ScanState {
    /// Its cache was written.
    Done,
    /// Its cache already held this input and model.
    Skipped,
    /// It failed (see `stage` and `error`).
    Failed,
    /// The run was interrupted (SIGTERM/SIGINT) before it started; a re-run does it.
    NotStarted,
}

/// One scan of the shard.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ScanRecord {
    /// The scan, as in the input list.
    pub scan: PathBuf,
    /// What became of it.
    pub state: ScanState,
    /// Its cache folder (done or skipped).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cache: Option<PathBuf>,
    /// The stage that failed (`ingest`, `register`, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stage: Option<String>,
    /// The error, naming the scan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl ScanRecord {
    /// The record of a finished scan.
    pub fn of(o: &ScanOutcome) -> ScanRecord {
        let (state, cache, stage, error) = match &o.outcome {
            Outcome::Done { dir } => (ScanState::Done, Some(dir.clone()), None, None),
            Outcome::Skipped { dir } => (ScanState::Skipped, Some(dir.clone()), None, None),
            Outcome::Failed { stage, error } => (ScanState::Failed, None, Some(stage.name().to_string()), Some(error.clone())),
        };
        ScanRecord {
            scan: o.scan.clone(),
            state,
            cache,
            stage,
            error,
        }
    }
}

/// Counts of a shard's scans by state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Counts {
    /// Caches written.
    pub done: usize,
    /// Caches already complete.
    pub skipped: usize,
    /// Scans that failed.
    pub failed: usize,
    /// Scans not started because the run was interrupted.
    pub not_started: usize,
}

impl Counts {
    /// The counts of `scans`.
    pub fn of(scans: &[ScanRecord]) -> Counts {
        let mut c = Counts::default();
        for s in scans {
            match s.state {
                ScanState::Done => c.done += 1,
                ScanState::Skipped => c.skipped += 1,
                ScanState::Failed => c.failed += 1,
                ScanState::NotStarted => c.not_started += 1,
            }
        }
        c
    }

    /// All scans counted.
    pub fn total(&self) -> usize {
        self.done + self.skipped + self.failed + self.not_started
    }
}

/// Where and when the shard ran.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RunInfo {
    /// The machine's host name.
    pub host: String,
    /// The process id.
    pub pid: u32,
    /// Start, seconds since the Unix epoch.
    pub started_unix: u64,
    /// Wall seconds of the run (model loading included).
    pub seconds: f64,
    /// Whether a signal stopped the run before every scan was started.
    pub interrupted: bool,
    /// The scheduler's job variables seen (`SLURM_JOB_ID`, `SLURM_ARRAY_JOB_ID`,
    /// `SLURM_RESTART_COUNT`, `JOB_COMPLETION_INDEX`, `AWS_BATCH_JOB_ID`, …), by name.
    #[serde(default)]
    pub scheduler: std::collections::BTreeMap<String, String>,
}

/// The variables recorded in [`RunInfo::scheduler`].
pub const SCHEDULER_VARS: [&str; 9] = [
    "SLURM_JOB_ID",
    "SLURM_ARRAY_JOB_ID",
    "SLURM_ARRAY_TASK_ID",
    "SLURM_RESTART_COUNT",
    "SLURMD_NODENAME",
    "JOB_COMPLETION_INDEX",
    "HOSTNAME",
    "AWS_BATCH_JOB_ID",
    "AWS_BATCH_JOB_ARRAY_INDEX",
];

/// A shard summary, `OUT/.rigsynth-batch/shard-<I>-of-<N>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ShardSummary {
    /// Always `rigsynth.batch-summary/1`.
    pub format: String,
    /// The shard.
    pub shard: ShardInfo,
    /// The model file, as given.
    pub model: PathBuf,
    /// The model's content hash (its id).
    pub model_id: String,
    /// The output folder, as given.
    pub out: PathBuf,
    /// How many scans the whole input list has (every shard).
    pub inputs: usize,
    /// The shard's scans by state.
    pub counts: Counts,
    /// Where and when it ran.
    pub run: RunInfo,
    /// Each of the shard's scans, in input order.
    pub scans: Vec<ScanRecord>,
}

/// The summary file of shard `shard` in the batch output folder `out`.
pub fn summary_path(out: &Path, shard: Shard) -> PathBuf {
    out.join(DIR).join(format!("shard-{}-of-{}.json", shard.index, shard.count))
}

/// This machine's host name (empty when unknown).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

impl ShardSummary {
    /// Writes the summary to `path` atomically (its folder created).
    pub fn write(&self, path: &Path) -> Result<(), SummaryError> {
        let err = |source| SummaryError::Write {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(err)?;
        }
        let mut text = serde_json::to_string_pretty(self).map_err(|e| err(std::io::Error::other(e)))?;
        text.push('\n');
        crate::atomic::write_file(path, text.as_bytes()).map_err(err)
    }

    /// Reads and checks the summary at `path` (at most [`crate::confine::MAX_SMALL_BYTES`]).
    pub fn read(path: &Path) -> Result<ShardSummary, SummaryError> {
        let text = crate::confine::read_text(path, crate::confine::MAX_SMALL_BYTES).map_err(|source| SummaryError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let invalid = |why: String| SummaryError::Invalid {
            path: path.to_path_buf(),
            why,
        };
        let s: ShardSummary = serde_json::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        if s.format != FORMAT {
            return Err(invalid(format!("format {:?}", s.format)));
        }
        if s.shard.count == 0 || s.shard.index >= s.shard.count {
            return Err(invalid(format!("shard {}/{}", s.shard.index, s.shard.count)));
        }
        if Counts::of(&s.scans) != s.counts {
            return Err(invalid("its counts do not match its scans".into()));
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_checks() {
        let dir = tempfile::tempdir().unwrap();
        let shard = Shard { index: 1, count: 3 };
        let scans = vec![
            ScanRecord {
                scan: "a.obj".into(),
                state: ScanState::Done,
                cache: Some("out/a".into()),
                stage: None,
                error: None,
            },
            ScanRecord {
                scan: "b.obj".into(),
                state: ScanState::Failed,
                cache: None,
                stage: Some("ingest".into()),
                error: Some("b.obj: not a mesh".into()),
            },
        ];
        let s = ShardSummary {
            format: FORMAT.into(),
            shard: ShardInfo {
                index: 1,
                count: 3,
                source: ShardSource::Slurm,
            },
            model: "m.rsm".into(),
            model_id: "abc".into(),
            out: dir.path().into(),
            inputs: 6,
            counts: Counts::of(&scans),
            run: RunInfo::default(),
            scans,
        };
        let path = summary_path(dir.path(), shard);
        assert!(path.ends_with(".rigsynth-batch/shard-1-of-3.json"));
        s.write(&path).unwrap();
        assert_eq!(ShardSummary::read(&path).unwrap(), s);
        let mut bad = s.clone();
        bad.counts.done = 7;
        bad.write(&path).unwrap();
        let e = ShardSummary::read(&path).unwrap_err().to_string();
        assert!(e.contains("shard-1-of-3.json") && e.contains("counts"), "{e}");
        std::fs::write(&path, "{").unwrap();
        assert!(matches!(ShardSummary::read(&path), Err(SummaryError::Invalid { .. })));
    }
}
