//! The error report written beside a failed scan: `failed/<name>.error.json`
//! (`schemas/error-report.schema.json`).

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::atomic;
use crate::pipeline::job::Stage;

/// Why the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FailureError {
    /// Writing `<name>.error.json` (atomically, through a temporary sibling) failed.
    #[error("{file}: cannot write the error report: {source}")]
    Write {
        /// Path of the report, `failed/<name>.error.json`.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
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
    /// What went wrong, human-readable (for an ingest entry refused as a scan: its path and why).
    pub error: String,
    /// When it failed, RFC 3339 UTC (`2026-12-14T13:55:55Z`).
    pub time: String,
    /// Version of the rigsynth that wrote the report (the crate version, e.g. `0.1.0`).
    pub rigsynth_version: String,
}

impl ErrorReport {
    /// The report of `scan` failing in `stage` with `error`, stamped now.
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
        let write = |source| FailureError::Write {
            file: path.to_path_buf(),
            source,
        };
        let mut text = serde_json::to_vec_pretty(self).map_err(|e| write(std::io::Error::other(e)))?;
        text.push(b'\n');
        atomic::write_file(path, &text).map_err(write)
    }
}

/// Longest scan name kept in `failed/`, bytes: `<name>.error.json` and its temporary
/// (`.<name>.error.json.tmp-<pid>`) must fit in a file name (255 bytes).
pub const MAX_FAILED_NAME: usize = 200;

/// The name a scan gets in `failed/`: its own, or — when longer than [`MAX_FAILED_NAME`] bytes
/// or not valid UTF-8 — a shortened one, `<start of the stem>~<8 hex digits of its SHA-256>.<ext>`,
/// so its report can be written beside it.
pub fn failed_name(name: &std::ffi::OsStr) -> String {
    use sha2::{Digest, Sha256};
    use std::os::unix::ffi::OsStrExt;
    let lossy = name.to_string_lossy();
    if name.to_str().is_some() && lossy.len() <= MAX_FAILED_NAME {
        return lossy.into_owned();
    }
    let clean: String = lossy
        .chars()
        .map(|c| {
            if c == char::REPLACEMENT_CHARACTER || c.is_control() {
                '_'
            } else {
                c
            }
        })
        .collect();
    let (stem, ext) = match clean.rsplit_once('.') {
        Some((s, e)) if !s.is_empty() && e.len() <= 8 => (s.to_string(), format!(".{e}")),
        _ => (clean.clone(), String::new()),
    };
    let tag = hex::encode(&Sha256::digest(name.as_bytes())[..4]);
    let room = MAX_FAILED_NAME - ext.len() - tag.len() - 1;
    let mut cut = String::new();
    for c in stem.chars() {
        if cut.len() + c.len_utf8() > room {
            break;
        }
        cut.push(c);
    }
    format!("{cut}~{tag}{ext}")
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
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn long_and_odd_names_get_a_short_valid_failed_name() {
        use std::ffi::OsStr;
        use std::os::unix::ffi::OsStrExt;
        assert_eq!(failed_name(OsStr::new("anna.obj")), "anna.obj");
        let long = format!("{}.obj", "é".repeat(125));
        let short = failed_name(OsStr::new(&long));
        assert!(
            short.len() <= MAX_FAILED_NAME && short.ends_with(".obj") && short.contains('~'),
            "{short}"
        );
        assert!(format!(".{short}.error.json.tmp-4194304").len() <= 255);
        assert_ne!(
            short,
            failed_name(OsStr::new(&format!("{}x.obj", "é".repeat(125)))),
            "distinct names stay distinct"
        );
        let odd = failed_name(OsStr::from_bytes(b"bad\xff\xfe.obj"));
        assert!(odd.starts_with("bad__~") && odd.ends_with(".obj"), "{odd}");
    }

    #[test]
    fn rfc3339_dates() {
        assert_eq!(rfc3339(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        assert_eq!(
            rfc3339(UNIX_EPOCH + Duration::from_secs(951_782_400 + 3661)),
            "2000-02-29T01:01:01Z"
        );
        assert_eq!(rfc3339(UNIX_EPOCH + Duration::from_secs(1_797_256_555)), "2026-12-14T13:55:55Z");
    }
}
