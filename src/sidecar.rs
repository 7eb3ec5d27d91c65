//! The sidecar naming rule, shared by registration (landmarks) and the daemon (jobs, carried
//! sidecars): the sidecar of kind `kind` for a scan `<dir>/<name>` is `<dir>/<name>.<kind>.json`.

use std::path::{Path, PathBuf};

/// The sidecar of kind `kind` for the scan `scan` (any folder): `<dir>/<scan file name>.<kind>.json`.
pub fn sidecar_path(scan: &Path, kind: &str) -> PathBuf {
    let name = scan.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    scan.with_file_name(format!("{name}.{kind}.json"))
}
