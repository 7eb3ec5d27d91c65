//! Noticing a new model at the daemon's model path: the file's identity (device, inode), size
//! and times are compared every poll; once a change has held still for the stability period the
//! file is loaded and verified by its content hash ([`crate::model::load_model`] with
//! `verify`). The daemon then switches between jobs ([`super::watch`]); a file that cannot be
//! loaded (half-copied, truncated, damaged) is refused, and the model in use — held in memory,
//! never mapped — is kept.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::model::{load_model, Model, ModelFileError};

/// What identifies one version of a file on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Signature {
    dev: u64,
    ino: u64,
    len: u64,
    mtime: (i64, i64),
    ctime: (i64, i64),
}

fn signature(path: &Path) -> Option<Signature> {
    let m = std::fs::metadata(path).ok()?;
    Some(Signature {
        dev: m.dev(),
        ino: m.ino(),
        len: m.len(),
        mtime: (m.mtime(), m.mtime_nsec()),
        ctime: (m.ctime(), m.ctime_nsec()),
    })
}

/// Watches one model file.
#[derive(Debug)]
pub struct ModelWatch {
    path: PathBuf,
    stable: Duration,
    /// The version loaded (or found unchanged in content).
    current: Option<Signature>,
    /// The last version refused.
    refused: Option<Signature>,
    /// A change seen, and since when it holds still.
    settling: Option<(Signature, Instant)>,
}

impl ModelWatch {
    /// Watches `path`, whose current version is the one loaded.
    pub fn new(path: &Path, stable: Duration) -> ModelWatch {
        ModelWatch {
            path: path.to_path_buf(),
            stable,
            current: signature(path),
            refused: None,
            settling: None,
        }
    }

    /// The watched model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Called every poll: `Some` with the loaded (verified) model, or why it was refused, when the
    /// file changed and then held still for the stability period; `None` otherwise (also while
    /// the file is missing: the model in use stays).
    pub fn poll(&mut self, now: Instant) -> Option<Result<Model, ModelFileError>> {
        let sig = signature(&self.path)?;
        if Some(sig) == self.current || Some(sig) == self.refused {
            self.settling = None;
            return None;
        }
        match self.settling {
            Some((s, since)) if s == sig => {
                if now.duration_since(since) < self.stable {
                    return None;
                }
                self.settling = None;
                let loaded = load_model(&self.path, true);
                // The file may have changed while it was read: then it is looked at again.
                let after = signature(&self.path);
                match (&loaded, after == Some(sig)) {
                    (Ok(_), true) => self.current = Some(sig),
                    (Err(_), true) => self.refused = Some(sig),
                    _ => return None,
                }
                Some(loaded)
            }
            _ => {
                self.settling = Some((sig, now));
                None
            }
        }
    }

    /// When a settling change becomes due, if it holds still.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.settling.map(|(_, since)| since + self.stable)
    }
}
