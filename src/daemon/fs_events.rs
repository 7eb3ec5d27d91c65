//! File system events (inotify through `notify`) on the ingest folders: any event wakes the
//! daemon's loop at once, which then lists the folders; the size/mtime stability check still
//! decides when a scan is complete. Where events are not delivered (network shares) or the
//! watch cannot be set up (inotify limits), the loop's polling finds the scans anyway.

use std::path::PathBuf;

use crossbeam_channel::Sender;
use notify::{RecommendedWatcher, RecursiveMode, Watcher};

/// Whether an event may mean a new or changed scan. Opening, reading and closing without
/// writing do not: the daemon's own listing of a folder opens it, and waking on that would make
/// the loop list again at once, for ever (an idle daemon kept both cores busy that way).
pub fn wakes(kind: &notify::EventKind) -> bool {
    use notify::event::{AccessKind, AccessMode, EventKind};
    match kind {
        EventKind::Access(AccessKind::Close(AccessMode::Write)) => true,
        EventKind::Access(_) => false,
        _ => true,
    }
}

/// The watch; events stop when it is dropped.
pub struct FsEvents {
    _watcher: Option<RecommendedWatcher>,
}

impl FsEvents {
    /// Watches `folders` (not recursively); every event sends on `wake` (without blocking:
    /// a pending wake-up covers many events). Returns the watch and a warning when events are
    /// unavailable for some folder.
    pub fn start(folders: &[PathBuf], wake: Sender<()>) -> (FsEvents, Option<String>) {
        let handler = move |res: notify::Result<notify::Event>| {
            if res.is_ok_and(|e| wakes(&e.kind)) {
                let _ = wake.try_send(());
            }
        };
        let mut watcher = match notify::recommended_watcher(handler) {
            Ok(w) => w,
            Err(e) => {
                return (
                    FsEvents { _watcher: None },
                    Some(format!("file system events unavailable ({e}); polling only")),
                )
            }
        };
        let mut warning = None;
        for f in folders {
            if let Err(e) = watcher.watch(f, RecursiveMode::NonRecursive) {
                warning = Some(format!("{}: no file system events ({e}); polling only", f.display()));
            }
        }
        (FsEvents { _watcher: Some(watcher) }, warning)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use notify::event::{AccessKind, AccessMode, CreateKind, EventKind, ModifyKind, RenameMode};

    #[test]
    fn only_changes_wake_the_loop() {
        assert!(!wakes(&EventKind::Access(AccessKind::Open(AccessMode::Any))));
        assert!(!wakes(&EventKind::Access(AccessKind::Close(AccessMode::Read))));
        assert!(!wakes(&EventKind::Access(AccessKind::Read)));
        assert!(wakes(&EventKind::Access(AccessKind::Close(AccessMode::Write))));
        assert!(wakes(&EventKind::Create(CreateKind::File)));
        assert!(wakes(&EventKind::Modify(ModifyKind::Name(RenameMode::To))));
        assert!(wakes(&EventKind::Any));
    }
}
