//! File system events (inotify through `notify`) on the ingest folders: any event wakes the
//! daemon's loop at once, which then lists the folders; the size/mtime stability check still
//! decides when a scan is complete. Where events are not delivered (network shares) or the
//! watch cannot be set up (inotify limits), the loop's polling finds the scans anyway.

use std::path::PathBuf;

use crossbeam_channel::Sender;
use notify::{RecommendedWatcher, RecursiveMode, Watcher};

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
            if res.is_ok() {
                let _ = wake.try_send(());
            }
        };
        let mut watcher = match notify::recommended_watcher(handler) {
            Ok(w) => w,
            Err(e) => return (FsEvents { _watcher: None }, Some(format!("file system events unavailable ({e}); polling only"))),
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
