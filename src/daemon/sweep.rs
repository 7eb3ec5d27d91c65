//! Sweeping the temporaries a killed process left in the root: cache folders being written
//! (`out/.<name>.tmp-<pid>/`), replaced caches being removed (`out/.<name>.old-<pid>/`), and
//! files being written atomically (`failed/.<name>.error.json.tmp-<pid>`,
//! `journal/.<node>.json.tmp-<pid>`, …).
//!
//! Several daemons (one per farm node) may share a root, and a process id names a process on
//! one machine only, so a temporary is removed only when it is this node's: its pid is one this
//! node's journal recorded for an earlier run ([`super::journal::JournalFile::earlier_pids`]),
//! or it is this node's own journal temporary, and no process with that pid is running here.

use std::collections::BTreeSet;
use std::path::PathBuf;

use super::root::Root;
use crate::atomic::remove_any;
pub use crate::atomic::{alive, temp_pid};

/// Removes this node's temporaries of dead processes from the root's own folders (never the
/// ingest folders, whose dotfiles are the users'). `pids`: this node's earlier runs. Returns what
/// was removed and the pids that still have something left (removal failed).
pub fn sweep(root: &Root, node: &str, pids: &BTreeSet<u32>) -> (Vec<PathBuf>, BTreeSet<u32>) {
    let me = std::process::id();
    let journal_temp = format!(".{node}.json.tmp-");
    let mut removed = Vec::new();
    let mut left = BTreeSet::new();
    for dir in [&root.out, &root.failed, &root.done, &root.processing, &root.journal] {
        let Ok(entries) = std::fs::read_dir(dir) else { continue };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(pid) = temp_pid(&name) else { continue };
            let ours = pids.contains(&pid) || (dir == &root.journal && name.starts_with(&journal_temp));
            if pid == me || !ours {
                continue;
            }
            if alive(pid) {
                // Perhaps the pid was reused: try again later.
                left.insert(pid);
                continue;
            }
            match remove_any(&e.path()) {
                Ok(()) => removed.push(e.path()),
                Err(err) => {
                    tracing::warn!("{}: cannot remove a temporary left by process {pid}: {err}", e.path().display());
                    left.insert(pid);
                }
            }
        }
    }
    (removed, left)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn only_this_nodes_dead_temporaries_go() {
        assert_eq!(temp_pid(".anna.tmp-123"), Some(123));
        assert_eq!(temp_pid(".anna.obj.error.json.tmp-7"), Some(7));
        assert_eq!(temp_pid(".anna.old-9"), Some(9));
        assert_eq!(temp_pid("anna.tmp-9"), None);
        assert_eq!(temp_pid(".anna.tmp-"), None);
        assert_eq!(temp_pid(".anna.tmp-12x"), None);
        let d = tempfile::tempdir().unwrap();
        let root = Root::open(d.path()).unwrap();
        // A dead pid: a child that has exited and been reaped.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let live = std::process::id();
        let mk = |p: PathBuf| {
            std::fs::create_dir_all(&p).unwrap();
            std::fs::write(p.join("x.glb"), b"partial").unwrap();
        };
        mk(root.out.join(format!(".anna.tmp-{dead}")));
        mk(root.out.join(format!(".ben.old-{dead}")));
        mk(root.out.join(format!(".carl.tmp-{live}")));
        mk(root.out.join(".dora.tmp-999999999"));
        std::fs::write(root.failed.join(format!(".x.obj.error.json.tmp-{dead}")), b"{").unwrap();
        std::fs::write(root.journal.join(".n1.json.tmp-999999998"), b"{").unwrap();
        std::fs::write(root.journal.join(".n2.json.tmp-999999998"), b"{").unwrap();
        std::fs::write(root.ingest.join(format!(".upload.tmp-{dead}")), b"user's").unwrap();
        let (removed, left) = sweep(&root, "n1", &BTreeSet::from([dead]));
        assert_eq!(removed.len(), 4, "{removed:?}");
        assert!(left.is_empty());
        let names = |p: &Path| -> Vec<String> {
            std::fs::read_dir(p)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        };
        let mut out = names(&root.out);
        out.sort();
        assert_eq!(
            out,
            [format!(".carl.tmp-{live}"), ".dora.tmp-999999999".to_string()],
            "a live pid's and another node's stay"
        );
        assert!(names(&root.failed).is_empty());
        assert_eq!(
            names(&root.journal).iter().filter(|n| n.contains(".tmp-")).collect::<Vec<_>>(),
            [".n2.json.tmp-999999998"]
        );
        assert_eq!(names(&root.ingest).len(), 1, "ingest folders are never swept");
    }
}
