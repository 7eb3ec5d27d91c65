//! The error report written beside a failed scan: `failed/<name>.error.json`
//! (`schemas/error-report.schema.json`).

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::atomic;
use crate::pipeline::job::Stage;

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FailureError {
    #[error("{file}: cannot write the error report: {source}")]
    Write { file: PathBuf, #[source] source: std::io::Error },
}

/// What `<name>.error.json` holds.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ErrorReport {
    /// Always `rigsynth.error/1`.
    pub format: String,
    /// The scan's file name (as in `failed/`).
    pub scan: String,
    /// The stage that failed ([`Stage::name`]).
    pub stage: String,
    pub error: String,
    /// When it failed, RFC 3339 UTC (`2026-12-14T13:55:55Z`).
    pub time: String,
    pub rigsynth_version: String,
}

impl ErrorReport {
    pub fn new(scan: &str, stage: Stage, error: &str) -> ErrorReport {
        ErrorReport {
            format: "rigsynth.error/1".into(),
            scan: scan.into(),
            stage: stage.name().into(),
            error: error.into(),
            time: rfc3339(SystemTime::now()),
            rigsynth_version: env!("CARGO_PKG_VERSION").into(),
        }
    }

    /// Writes the report to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<(), FailureError> {
        let write = |source| FailureError::Write { file: path.to_path_buf(), source };
        let mut text = serde_json::to_vec_pretty(self).map_err(|e| write(std::io::Error::other(e)))?;
        text.push(b'\n');
        atomic::write_file(path, &text).map_err(write)
    }
}

/// `t` as RFC 3339 UTC with second precision.
pub fn rfc3339(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem / 60 % 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn rfc3339_dates() {
        assert_eq!(rfc3339(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(UNIX_EPOCH + Duration::from_secs(951_782_400 + 3661)), "2000-02-29T01:01:01Z");
        assert_eq!(rfc3339(UNIX_EPOCH + Duration::from_secs(1_797_256_555)), "2026-12-14T13:55:55Z");
    }
}
