//! `batch --collect`: the shard summaries of a batch output folder ([`super::shard_summary`])
//! merged into one report (format `rigsynth.batch-report/1`,
//! `schemas/batch-report.schema.json`), written to `OUT/.rigsynth-batch/report.json`.
//!
//! The report is complete (`ok`) when every shard `0..N` has a summary, they agree on the shard
//! count, the model and the number of inputs, their scans add up to the inputs, and no scan
//! failed or was left unstarted; otherwise it says which shards are missing and which scans
//! failed, with their reasons.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::shard_summary::{Counts, ScanState, ShardSummary, SummaryError, DIR};

/// The `format` value of a batch report.
pub const FORMAT: &str = "rigsynth.batch-report/1";

/// The report's file name inside `OUT/.rigsynth-batch/`.
pub const FILE: &str = "report.json";

/// Why the summaries could not be collected.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The summary folder could not be listed.
    #[error("{dir}: cannot list the batch summaries ({why}); was `batch` run with this --out?")]
    Folder {
        /// `OUT/.rigsynth-batch`.
        dir: PathBuf,
        /// The I/O error.
        why: std::io::Error,
    },
    /// The folder holds no shard summary.
    #[error("{dir}: no shard summaries (shard-<I>-of-<N>.json)")]
    Empty {
        /// `OUT/.rigsynth-batch`.
        dir: PathBuf,
    },
    /// Summaries of different shard counts and no `--shard-count` to choose.
    #[error("{dir}: summaries of different shard counts ({counts}): give --shard-count N")]
    MixedCounts {
        /// `OUT/.rigsynth-batch`.
        dir: PathBuf,
        /// The counts found, e.g. `4, 8`.
        counts: String,
    },
    /// A summary could not be read.
    #[error(transparent)]
    Summary(#[from] SummaryError),
}

/// A scan that failed, in the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FailedScan {
    /// The scan.
    pub scan: PathBuf,
    /// Its shard.
    pub shard: usize,
    /// The stage that failed.
    pub stage: String,
    /// The error, naming the scan.
    pub error: String,
}

/// One shard's run, in the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ShardRun {
    /// The shard index.
    pub index: usize,
    /// Its host.
    pub host: String,
    /// Its wall seconds.
    pub seconds: f64,
    /// Whether it was interrupted.
    pub interrupted: bool,
    /// Its counts.
    pub counts: Counts,
}

/// The merged report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct BatchReport {
    /// Always `rigsynth.batch-report/1`.
    pub format: String,
    /// True when every shard ran and every scan has its cache.
    pub ok: bool,
    /// The shard count.
    pub shards: usize,
    /// Shards without a summary (not run, or still running).
    pub missing_shards: Vec<usize>,
    /// Totals over the shards present.
    pub counts: Counts,
    /// The largest shard wall time (the job's critical path), seconds.
    pub max_shard_seconds: f64,
    /// The sum of the shards' wall times, seconds.
    pub total_seconds: f64,
    /// Every failed scan with its reason.
    pub failed: Vec<FailedScan>,
    /// Scans an interrupted shard did not start.
    pub not_started: Vec<PathBuf>,
    /// Disagreements between the summaries (model, number of inputs, scans not adding up).
    pub problems: Vec<String>,
    /// Each shard present.
    pub runs: Vec<ShardRun>,
}

/// `shard-<I>-of-<N>.json` → `(I, N)`.
fn parse_name(name: &str) -> Option<(usize, usize)> {
    let rest = name.strip_prefix("shard-")?.strip_suffix(".json")?;
    let (i, n) = rest.split_once("-of-")?;
    Some((i.parse().ok()?, n.parse().ok()?))
}

/// Collects the summaries in `out/.rigsynth-batch` (of `count` shards when given) into a
/// report; does not write it.
pub fn collect(out: &Path, count: Option<usize>) -> Result<BatchReport, ReportError> {
    let dir = out.join(DIR);
    let entries = std::fs::read_dir(&dir).map_err(|why| ReportError::Folder { dir: dir.clone(), why })?;
    let mut by_count: BTreeMap<usize, Vec<(usize, PathBuf)>> = BTreeMap::new();
    for e in entries {
        let e = e.map_err(|why| ReportError::Folder { dir: dir.clone(), why })?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some((i, n)) = parse_name(&name) {
            if i < n {
                by_count.entry(n).or_default().push((i, e.path()));
            }
        }
    }
    let n = match count {
        Some(n) => n,
        None => match by_count.len() {
            0 => return Err(ReportError::Empty { dir }),
            1 => *by_count.keys().next().unwrap_or(&1),
            _ => {
                let counts = by_count.keys().map(|k| k.to_string()).collect::<Vec<_>>().join(", ");
                return Err(ReportError::MixedCounts { dir, counts });
            }
        },
    };
    let mut files = by_count.remove(&n).unwrap_or_default();
    files.sort();
    let mut summaries = Vec::with_capacity(files.len());
    for (_, path) in &files {
        summaries.push(ShardSummary::read(path)?);
    }
    Ok(merge(n, &summaries))
}

/// Merges the summaries of shards of an `n`-shard job.
pub fn merge(n: usize, summaries: &[ShardSummary]) -> BatchReport {
    let present: BTreeSet<usize> = summaries.iter().map(|s| s.shard.index).collect();
    let missing_shards: Vec<usize> = (0..n).filter(|i| !present.contains(i)).collect();
    let mut problems = Vec::new();
    let models: BTreeSet<&str> = summaries.iter().map(|s| s.model_id.as_str()).collect();
    if models.len() > 1 {
        problems.push(format!(
            "the shards used different models: {}",
            models.into_iter().collect::<Vec<_>>().join(", ")
        ));
    }
    let inputs: BTreeSet<usize> = summaries.iter().map(|s| s.inputs).collect();
    if inputs.len() > 1 {
        problems.push(format!(
            "the shards saw different input lists ({} scans): every task must get the same inputs",
            inputs.iter().map(|k| k.to_string()).collect::<Vec<_>>().join(" vs ")
        ));
    }
    let mut counts = Counts::default();
    let mut failed = Vec::new();
    let mut not_started = Vec::new();
    let mut runs = Vec::new();
    for s in summaries {
        counts.done += s.counts.done;
        counts.skipped += s.counts.skipped;
        counts.failed += s.counts.failed;
        counts.not_started += s.counts.not_started;
        for r in &s.scans {
            match r.state {
                ScanState::Failed => failed.push(FailedScan {
                    scan: r.scan.clone(),
                    shard: s.shard.index,
                    stage: r.stage.clone().unwrap_or_default(),
                    error: r.error.clone().unwrap_or_default(),
                }),
                ScanState::NotStarted => not_started.push(r.scan.clone()),
                _ => {}
            }
        }
        runs.push(ShardRun {
            index: s.shard.index,
            host: s.run.host.clone(),
            seconds: s.run.seconds,
            interrupted: s.run.interrupted,
            counts: s.counts,
        });
    }
    if missing_shards.is_empty() && inputs.len() == 1 {
        let expected = *inputs.iter().next().unwrap_or(&0);
        if counts.total() != expected {
            problems.push(format!(
                "the shards hold {} scans but the input list has {expected}",
                counts.total()
            ));
        }
    }
    let ok = missing_shards.is_empty() && failed.is_empty() && not_started.is_empty() && problems.is_empty() && !summaries.is_empty();
    BatchReport {
        format: FORMAT.into(),
        ok,
        shards: n,
        missing_shards,
        counts,
        max_shard_seconds: runs.iter().map(|r| r.seconds).fold(0.0, f64::max),
        total_seconds: runs.iter().map(|r| r.seconds).sum(),
        failed,
        not_started,
        problems,
        runs,
    }
}

impl BatchReport {
    /// Writes the report to `out/.rigsynth-batch/report.json` atomically; returns that path.
    pub fn write(&self, out: &Path) -> Result<PathBuf, SummaryError> {
        let path = out.join(DIR).join(FILE);
        let err = |source| SummaryError::Write {
            path: path.clone(),
            source,
        };
        let mut text = serde_json::to_string_pretty(self).map_err(|e| err(std::io::Error::other(e)))?;
        text.push('\n');
        crate::atomic::write_file(&path, text.as_bytes()).map_err(err)?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::inputs::Shard;
    use crate::pipeline::scheduler::ShardSource;
    use crate::pipeline::shard_summary::{summary_path, RunInfo, ScanRecord, ShardInfo};

    fn summary(index: usize, count: usize, inputs: usize, scans: &[(&str, ScanState)]) -> ShardSummary {
        let scans: Vec<ScanRecord> = scans
            .iter()
            .map(|(s, state)| ScanRecord {
                scan: (*s).into(),
                state: *state,
                cache: None,
                stage: (*state == ScanState::Failed).then(|| "ingest".into()),
                error: (*state == ScanState::Failed).then(|| format!("{s}: not a mesh")),
            })
            .collect();
        ShardSummary {
            format: crate::pipeline::shard_summary::FORMAT.into(),
            shard: ShardInfo {
                index,
                count,
                source: ShardSource::Explicit,
            },
            model: "m.rsm".into(),
            model_id: "id".into(),
            out: "out".into(),
            inputs,
            counts: Counts::of(&scans),
            run: RunInfo {
                seconds: 1.5 + index as f64,
                ..RunInfo::default()
            },
            scans,
        }
    }

    #[test]
    fn complete_partial_and_failed_jobs() {
        use ScanState::*;
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        assert!(matches!(collect(out, None), Err(ReportError::Folder { .. })));
        let s0 = summary(0, 2, 3, &[("a.obj", Done), ("c.obj", Skipped)]);
        s0.write(&summary_path(out, Shard { index: 0, count: 2 })).unwrap();
        // Shard 1 missing.
        let r = collect(out, None).unwrap();
        assert!(!r.ok);
        assert_eq!(r.missing_shards, vec![1]);
        let s1 = summary(1, 2, 3, &[("b.obj", Done)]);
        s1.write(&summary_path(out, Shard { index: 1, count: 2 })).unwrap();
        let r = collect(out, None).unwrap();
        assert!(r.ok, "{r:?}");
        assert_eq!((r.counts.done, r.counts.skipped), (2, 1));
        assert_eq!(r.max_shard_seconds, 2.5);
        assert_eq!(r.write(out).unwrap(), out.join(".rigsynth-batch/report.json"));
        // A failed scan fails the report; a summary of another count needs --shard-count.
        summary(1, 2, 3, &[("b.obj", Failed)])
            .write(&summary_path(out, Shard { index: 1, count: 2 }))
            .unwrap();
        let r = collect(out, None).unwrap();
        assert!(!r.ok);
        assert_eq!(r.failed[0].scan, PathBuf::from("b.obj"));
        assert!(r.failed[0].error.contains("not a mesh"));
        summary(0, 4, 3, &[("a.obj", Done)])
            .write(&summary_path(out, Shard { index: 0, count: 4 }))
            .unwrap();
        assert!(matches!(collect(out, None), Err(ReportError::MixedCounts { .. })));
        assert_eq!(collect(out, Some(4)).unwrap().missing_shards, vec![1, 2, 3]);
        // Scans that do not add up to the inputs are a problem.
        let r = merge(2, &[s0, summary(1, 2, 3, &[])]);
        assert!(
            !r.ok && r.problems[0].contains("2 scans but the input list has 3"),
            "{:?}",
            r.problems
        );
    }
}
