//! What a killed batch run leaves in its output folder, cleared by the next run of the same
//! shard (a requeued or re-submitted task): cache folders being written
//! (`OUT/.<name>.tmp-<pid>/`), replaced caches being removed (`OUT/.<name>.old-<pid>/`) and
//! summary temporaries (`OUT/.rigsynth-batch/.shard-<I>-of-<N>.json.tmp-<pid>`).
//!
//! A batch task owns the cache names of its shard (the shards partition the input list), so
//! these can only be an earlier run's — unless that run still goes on, which is checked for
//! this machine only (a pid names a process on one machine): a temporary whose pid is alive
//! here is left alone. A replaced cache whose new one never arrived (killed between the two
//! renames of the install) is moved back to its name rather than removed, so nothing finished
//! is lost; the run then finds it and skips or replaces it as usual.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use crate::atomic::{alive, remove_any, temp_pid};

/// Clears the leftovers of `names` (cache names) and of this shard's summary `summary` (its
/// file name, `shard-<I>-of-<N>.json`) in `out`; returns the paths removed or restored. Failures are logged and skipped (the run then fails
/// or succeeds on its own terms; a stray temporary never breaks it).
pub fn clear(out: &Path, names: &[String], summary: &str) -> Vec<PathBuf> {
    let me = std::process::id();
    let wanted: HashSet<&str> = names.iter().map(String::as_str).collect();
    let mut cleared = Vec::new();
    let mut visit = |dir: &Path, keep: &dyn Fn(&str) -> Option<bool>| {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for e in entries.flatten() {
            let file = e.file_name().to_string_lossy().into_owned();
            let Some(pid) = temp_pid(&file) else { continue };
            if pid == me || alive(pid) {
                continue;
            }
            // Some(true): a replaced cache `.<name>.old-<pid>`; Some(false): a temporary.
            let Some(old) = keep(&file) else { continue };
            let path = e.path();
            let result = if old {
                let name = file[1..file.len() - format!(".old-{pid}").len()].to_string();
                let target = dir.join(&name);
                if std::fs::symlink_metadata(&target).is_err() {
                    std::fs::rename(&path, &target).map(|()| {
                        tracing::warn!("{}: restored the cache a killed run had moved aside", target.display());
                    })
                } else {
                    remove_any(&path)
                }
            } else {
                remove_any(&path)
            };
            match result {
                Ok(()) => cleared.push(path),
                Err(err) => tracing::warn!("{}: cannot clear what a killed run left: {err}", path.display()),
            }
        }
    };
    visit(out, &|file: &str| {
        let pid_len = file.rsplit_once('-').map_or(0, |(_, p)| p.len() + 1);
        let stem = &file[1..file.len() - pid_len];
        if let Some(name) = stem.strip_suffix(".tmp") {
            wanted.contains(name).then_some(false)
        } else if let Some(name) = stem.strip_suffix(".old") {
            wanted.contains(name).then_some(true)
        } else {
            None
        }
    });
    let summary_temp = format!(".{summary}.tmp-");
    visit(&out.join(super::shard_summary::DIR), &|file: &str| {
        file.starts_with(&summary_temp).then_some(false)
    });
    cleared
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clears_only_dead_runs_of_this_shards_names() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        let mkdir = |p: &str| {
            std::fs::create_dir_all(out.join(p)).unwrap();
            std::fs::write(out.join(p).join("f"), p).unwrap();
        };
        // A dead pid: a child that has exited and been reaped.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let live = std::process::id(); // our own: never touched
        mkdir(&format!(".anna.tmp-{dead}"));
        mkdir(&format!(".ben.old-{dead}")); // ben/ missing: restored
        mkdir(&format!(".carl.old-{dead}"));
        mkdir("carl"); // carl/ present: the old one removed
        mkdir(&format!(".dora.tmp-{dead}")); // not this shard's name
        mkdir(&format!(".anna.tmp-{live}"));
        mkdir(&format!(".rigsynth-batch/.shard-0-of-2.json.tmp-{dead}"));
        mkdir(&format!(".rigsynth-batch/.shard-1-of-2.json.tmp-{dead}")); // another shard's
        let names = vec!["anna".to_string(), "ben".to_string(), "carl".to_string()];
        let cleared = clear(out, &names, "shard-0-of-2.json");
        assert_eq!(cleared.len(), 4, "{cleared:?}");
        assert!(!out.join(format!(".anna.tmp-{dead}")).exists());
        assert_eq!(std::fs::read_to_string(out.join("ben/f")).unwrap(), format!(".ben.old-{dead}"));
        assert_eq!(std::fs::read_to_string(out.join("carl/f")).unwrap(), "carl");
        assert!(!out.join(format!(".carl.old-{dead}")).exists());
        assert!(out.join(format!(".dora.tmp-{dead}")).exists());
        assert!(out.join(format!(".anna.tmp-{live}")).exists());
        assert!(!out.join(format!(".rigsynth-batch/.shard-0-of-2.json.tmp-{dead}")).exists());
        assert!(out.join(format!(".rigsynth-batch/.shard-1-of-2.json.tmp-{dead}")).exists());
    }
}
