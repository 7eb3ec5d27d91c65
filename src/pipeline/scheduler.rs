//! `--shard auto`: this task's shard read from the farm scheduler's environment.
//!
//! | scheduler | index | count |
//! |---|---|---|
//! | Slurm array job | `SLURM_ARRAY_TASK_ID` | `SLURM_ARRAY_TASK_COUNT`, or `--shard-count` |
//! | Kubernetes indexed Job | `JOB_COMPLETION_INDEX` | `--shard-count` (the Job's `completions`) |
//! | AWS Batch array job | `AWS_BATCH_JOB_ARRAY_INDEX` | `--shard-count` (the array `size`) |
//!
//! Slurm is looked at first, then Kubernetes, then AWS Batch. Without `--shard-count` a Slurm
//! array must be `0-(N-1)` with step 1 (`--array=0-15`), so that the task id is the shard index;
//! any other array (`--array=2` to re-run one shard, `--array=1-16`) needs `--shard-count N`,
//! and then the task id itself is the index. Kubernetes and AWS Batch do not tell a task how
//! many there are, so they always need `--shard-count`.

use super::inputs::Shard;

/// Why `--shard auto` found no shard.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SchedulerError {
    /// None of the scheduler variables is set.
    #[error(
        "--shard auto: no scheduler array index in the environment (looked for SLURM_ARRAY_TASK_ID, \
         JOB_COMPLETION_INDEX, AWS_BATCH_JOB_ARRAY_INDEX); outside an array job give --shard I/N"
    )]
    NotSet,
    /// A variable is set but is not a non-negative integer.
    #[error("--shard auto: {var}={value:?} is not a non-negative integer")]
    NotANumber {
        /// The variable.
        var: &'static str,
        /// Its value.
        value: String,
    },
    /// The scheduler gives an index but not the count.
    #[error("--shard auto: {scheduler} gives the index ({var}) but not the number of tasks: add --shard-count N")]
    NeedCount {
        /// The scheduler's name.
        scheduler: &'static str,
        /// The index variable found.
        var: &'static str,
    },
    /// A Slurm array that does not run `0-(N-1)` with step 1, without `--shard-count`.
    #[error(
        "--shard auto: the Slurm array runs from {min} with step {step} ({count} tasks), so the task id is not \
         the shard index: add --shard-count N (then SLURM_ARRAY_TASK_ID is the index, 0 ≤ id < N)"
    )]
    SlurmArrayOffset {
        /// `SLURM_ARRAY_TASK_MIN`.
        min: usize,
        /// `SLURM_ARRAY_TASK_STEP`.
        step: usize,
        /// `SLURM_ARRAY_TASK_COUNT`.
        count: usize,
    },
    /// The index is not below the count.
    #[error("--shard auto: {var}={index} is not below the shard count {count}")]
    OutOfRange {
        /// The index variable.
        var: &'static str,
        /// Its value.
        index: usize,
        /// The count (from the scheduler or `--shard-count`).
        count: usize,
    },
    /// `--shard-count 0`.
    #[error("--shard-count must be at least 1")]
    ZeroCount,
}

/// The scheduler a shard was read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ShardSource {
    /// Given on the command line (`--shard I/N`), or the whole input (no `--shard`).
    Explicit,
    /// A Slurm array job.
    Slurm,
    /// A Kubernetes indexed Job.
    Kubernetes,
    /// An AWS Batch array job.
    AwsBatch,
}

/// The shard of this task from the environment `env` (a lookup, e.g. `std::env::var`), with
/// the count `count` given by `--shard-count` if any. See the module documentation.
pub fn shard_from_env(env: impl Fn(&str) -> Option<String>, count: Option<usize>) -> Result<(Shard, ShardSource), SchedulerError> {
    if count == Some(0) {
        return Err(SchedulerError::ZeroCount);
    }
    let number = |var: &'static str| -> Result<Option<usize>, SchedulerError> {
        match env(var) {
            None => Ok(None),
            Some(v) if v.trim().is_empty() => Ok(None),
            Some(v) => v.trim().parse().map(Some).map_err(|_| SchedulerError::NotANumber { var, value: v }),
        }
    };
    let within = |var: &'static str, index: usize, count: usize| {
        if index < count {
            Ok(Shard { index, count })
        } else {
            Err(SchedulerError::OutOfRange { var, index, count })
        }
    };
    const SLURM: &str = "SLURM_ARRAY_TASK_ID";
    if let Some(index) = number(SLURM)? {
        let shard = match count {
            Some(n) => within(SLURM, index, n)?,
            None => {
                let tasks = number("SLURM_ARRAY_TASK_COUNT")?.ok_or(SchedulerError::NeedCount {
                    scheduler: "Slurm",
                    var: SLURM,
                })?;
                let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
                let step = number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1);
                if min != 0 || step != 1 {
                    return Err(SchedulerError::SlurmArrayOffset { min, step, count: tasks });
                }
                within(SLURM, index, tasks)?
            }
        };
        return Ok((shard, ShardSource::Slurm));
    }
    for (var, scheduler, source) in [
        ("JOB_COMPLETION_INDEX", "a Kubernetes indexed Job", ShardSource::Kubernetes),
        ("AWS_BATCH_JOB_ARRAY_INDEX", "an AWS Batch array job", ShardSource::AwsBatch),
    ] {
        if let Some(index) = number(var)? {
            let n = count.ok_or(SchedulerError::NeedCount { scheduler, var })?;
            return Ok((within(var, index, n)?, source));
        }
    }
    Err(SchedulerError::NotSet)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| vars.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
    }

    fn shard(index: usize, count: usize) -> Shard {
        Shard { index, count }
    }

    #[test]
    fn slurm_array_from_zero() {
        let vars = [
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_STEP", "1"),
        ];
        assert_eq!(shard_from_env(env(&vars), None), Ok((shard(3, 4), ShardSource::Slurm)));
        // An explicit count wins (a re-submitted single index).
        assert_eq!(shard_from_env(env(&vars), Some(8)), Ok((shard(3, 8), ShardSource::Slurm)));
        assert!(matches!(
            shard_from_env(env(&vars), Some(3)),
            Err(SchedulerError::OutOfRange { index: 3, count: 3, .. })
        ));
    }

    #[test]
    fn slurm_single_index_resubmission_needs_the_count() {
        let vars = [
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "1"),
            ("SLURM_ARRAY_TASK_MIN", "2"),
            ("SLURM_ARRAY_TASK_MAX", "2"),
        ];
        assert_eq!(
            shard_from_env(env(&vars), None),
            Err(SchedulerError::SlurmArrayOffset { min: 2, step: 1, count: 1 })
        );
        assert_eq!(shard_from_env(env(&vars), Some(4)), Ok((shard(2, 4), ShardSource::Slurm)));
        let stepped = [
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ];
        assert!(matches!(
            shard_from_env(env(&stepped), None),
            Err(SchedulerError::SlurmArrayOffset { step: 2, .. })
        ));
    }

    #[test]
    fn kubernetes_and_aws_need_the_count() {
        let k8s = [("JOB_COMPLETION_INDEX", "5")];
        assert!(matches!(shard_from_env(env(&k8s), None), Err(SchedulerError::NeedCount { .. })));
        assert_eq!(shard_from_env(env(&k8s), Some(6)), Ok((shard(5, 6), ShardSource::Kubernetes)));
        let aws = [("AWS_BATCH_JOB_ARRAY_INDEX", "0")];
        assert_eq!(shard_from_env(env(&aws), Some(2)), Ok((shard(0, 2), ShardSource::AwsBatch)));
        // Slurm first.
        let both = [
            ("JOB_COMPLETION_INDEX", "1"),
            ("SLURM_ARRAY_TASK_ID", "0"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ];
        assert_eq!(shard_from_env(env(&both), None), Ok((shard(0, 2), ShardSource::Slurm)));
    }

    #[test]
    fn nothing_set_or_garbage_is_an_error() {
        assert_eq!(shard_from_env(env(&[]), None), Err(SchedulerError::NotSet));
        assert_eq!(shard_from_env(env(&[]), Some(4)), Err(SchedulerError::NotSet));
        assert_eq!(
            shard_from_env(env(&[("SLURM_ARRAY_TASK_ID", "")]), None),
            Err(SchedulerError::NotSet)
        );
        assert!(matches!(
            shard_from_env(env(&[("SLURM_ARRAY_TASK_ID", "x1")]), None),
            Err(SchedulerError::NotANumber { .. })
        ));
        assert!(matches!(
            shard_from_env(env(&[("JOB_COMPLETION_INDEX", "-1")]), Some(3)),
            Err(SchedulerError::NotANumber { .. })
        ));
        assert_eq!(
            shard_from_env(env(&[("JOB_COMPLETION_INDEX", "1")]), Some(0)),
            Err(SchedulerError::ZeroCount)
        );
    }
}
