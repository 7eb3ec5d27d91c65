//! The watched root: its folders, claiming a scan, moving it on.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use crate::atomic;
use crate::mesh::io::MeshFormat;
use crate::pipeline::inputs::is_temporary;

/// Errors of the root's folders.
#[derive(Debug, thiserror::Error)]
pub enum RootError {
    /// A file-system operation on the root failed (creating or listing a folder, claiming,
    /// moving or syncing a scan or sidecar).
    #[error("{path}: {what}: {source}")]
    Io {
        /// The file or folder the operation was on.
        path: PathBuf,
        /// What was being done, e.g. `"cannot claim the scan"`.
        what: &'static str,
        /// The underlying I/O error.
        #[source]
        source: io::Error,
    },
}

fn io_err(path: &Path, what: &'static str) -> impl FnOnce(io::Error) -> RootError {
    let path = path.to_path_buf();
    move |source| RootError::Io { path, what, source }
}

/// A root folder holding `ingest/ processing/ done/ failed/ out/ journal/`.
#[derive(Clone, Debug)]
pub struct Root {
    /// The root itself.
    pub dir: PathBuf,
    /// The first ingest folder (`ingest/` by default).
    pub ingest: PathBuf,
    /// Every ingest folder: (path relative to the root, full path).
    pub ingest_folders: Vec<(PathBuf, PathBuf)>,
    /// `processing/`: claimed scans (and their sidecars) while the pipeline works on them.
    pub processing: PathBuf,
    /// `done/`: scans whose cache is complete in `out/`.
    pub done: PathBuf,
    /// `failed/`: scans that could not be processed, each with `<name>.error.json`.
    pub failed: PathBuf,
    /// `out/`: the caches, `out/<file stem>/`.
    pub out: PathBuf,
    /// `journal/`: one `<node>.json` journal and `<node>.lock` per daemon.
    pub journal: PathBuf,
}

/// A file seen in a folder: path, size, modification time.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Seen {
    /// Full path of the file.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// Its modification time, when the file system reports one.
    pub modified: Option<std::time::SystemTime>,
}

impl Root {
    /// The folders of `root` with the one ingest folder `ingest/`, created when missing.
    pub fn open(root: &Path) -> Result<Root, RootError> {
        Root::open_with(root, &[PathBuf::from("ingest")])
    }

    /// The folders of `root` with the ingest folders `ingest` (relative to the root, checked
    /// by [`super::config::WatchConfig::validate`]), created when missing.
    pub fn open_with(root: &Path, ingest: &[PathBuf]) -> Result<Root, RootError> {
        let ingest_folders: Vec<(PathBuf, PathBuf)> = ingest.iter().map(|rel| (rel.clone(), root.join(rel))).collect();
        let r = Root {
            dir: root.to_path_buf(),
            ingest: ingest_folders
                .first()
                .map(|(_, p)| p.clone())
                .unwrap_or_else(|| root.join("ingest")),
            ingest_folders,
            processing: root.join("processing"),
            done: root.join("done"),
            failed: root.join("failed"),
            out: root.join("out"),
            journal: root.join("journal"),
        };
        for d in r
            .ingest_folders
            .iter()
            .map(|(_, p)| p)
            .chain([&r.processing, &r.done, &r.failed, &r.out, &r.journal])
        {
            fs::create_dir_all(d).map_err(io_err(d, "cannot create the folder"))?;
        }
        Ok(r)
    }

    /// Creates the root's own folders that are missing (one was deleted, a share remounted);
    /// returns those created.
    pub fn ensure_folders(&self) -> Result<Vec<PathBuf>, RootError> {
        let mut made = Vec::new();
        for d in [&self.processing, &self.done, &self.failed, &self.out, &self.journal] {
            if fs::symlink_metadata(d).is_err() {
                fs::create_dir_all(d).map_err(io_err(d, "cannot create the folder"))?;
                made.push(d.clone());
            }
        }
        Ok(made)
    }

    /// The full path of the ingest folder `rel` (the first one when `rel` is not configured).
    pub fn ingest_dir(&self, rel: &Path) -> &Path {
        self.ingest_folders
            .iter()
            .find(|(r, _)| r == rel)
            .map(|(_, p)| p.as_path())
            .unwrap_or(&self.ingest)
    }

    /// Every visible, non-temporary file in `dir` (scans and sidecars), sorted by path.
    pub fn files_in(dir: &Path) -> Result<Vec<Seen>, RootError> {
        let mut out = Vec::new();
        for entry in fs::read_dir(dir).map_err(io_err(dir, "cannot list the folder"))? {
            let entry = entry.map_err(io_err(dir, "cannot list the folder"))?;
            let name = entry.file_name();
            if is_temporary(&name.to_string_lossy()) || name.to_str().is_none() {
                continue;
            }
            let Ok(meta) = entry.metadata() else { continue };
            if meta.is_file() {
                out.push(Seen {
                    path: entry.path(),
                    bytes: meta.len(),
                    modified: meta.modified().ok(),
                });
            }
        }
        out.sort_by(|a, b| a.path.cmp(&b.path));
        Ok(out)
    }

    /// Entries of `dir` that look like scans (a mesh extension, not temporary) but cannot be
    /// taken as one: symbolic links, folders, FIFOs, sockets, devices, and names that are not
    /// valid UTF-8. Each with the reason, sorted by path.
    pub fn unusable_in(dir: &Path) -> Result<Vec<(PathBuf, String)>, RootError> {
        let mut out = Vec::new();
        for entry in fs::read_dir(dir).map_err(io_err(dir, "cannot list the folder"))? {
            let entry = entry.map_err(io_err(dir, "cannot list the folder"))?;
            let name = entry.file_name();
            let lossy = name.to_string_lossy();
            let path = entry.path();
            if is_temporary(&lossy)
                || MeshFormat::from_path(&path).is_none()
                || super::sidecar::KINDS.iter().any(|k| lossy.ends_with(&format!(".{k}.json")))
            {
                continue;
            }
            let Ok(meta) = entry.metadata() else { continue };
            let why = if name.to_str().is_none() {
                "its name is not valid UTF-8 (rename it)".to_string()
            } else if meta.is_file() {
                continue;
            } else if meta.file_type().is_symlink() {
                "it is a symbolic link; the daemon takes only regular files (copy the scan into the folder instead of linking it)"
                    .to_string()
            } else {
                format!("it is {}, not a scan file", crate::confine::kind_of(&meta))
            };
            out.push((path, why));
        }
        out.sort();
        Ok(out)
    }

    /// Moves the sidecars of the scan `from` (`<scan>.job.json`, `<scan>.landmarks.json`)
    /// beside `to`, named after `to`. Missing sidecars are skipped.
    pub fn move_sidecars(from: &Path, to: &Path) -> Result<(), RootError> {
        for (kind, side) in super::sidecar::sidecars_of(from) {
            let dest = super::sidecar::sidecar_path(to, kind);
            match fs::rename(&side, &dest) {
                Ok(()) => atomic::sync_parent(&dest).map_err(io_err(&dest, "cannot sync the folder"))?,
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(io_err(&side, "cannot move the sidecar")(e)),
            }
        }
        Ok(())
    }

    /// Puts the claimed scan `scan` (in `processing/`) back into the folder `dir` under its
    /// own name, with its sidecars — exclusively: when that name is taken (a new scan of the
    /// same name, or another daemon putting it back first) nothing moves and `Ok(false)`.
    pub fn put_back(scan: &Path, dir: &Path) -> Result<bool, RootError> {
        let Some(name) = scan.file_name() else { return Ok(false) };
        let target = dir.join(name);
        Root::move_sidecars(scan, &target)?;
        match fs::hard_link(scan, &target) {
            Ok(()) => {}
            Err(e) if matches!(e.kind(), io::ErrorKind::AlreadyExists | io::ErrorKind::NotFound) => return Ok(false),
            Err(e) => return Err(io_err(scan, "cannot put the scan back")(e)),
        }
        match fs::remove_file(scan) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err(scan, "cannot remove the scan from processing")(e)),
        }
        atomic::sync_parent(&target).map_err(io_err(&target, "cannot sync the folder"))?;
        atomic::sync_parent(scan).map_err(io_err(scan, "cannot sync the processing folder"))?;
        Ok(true)
    }

    /// The scans in `dir`: visible, non-temporary files with a mesh extension, sorted by path.
    /// Other files (sidecars, notes) are left alone.
    pub fn scans_in(dir: &Path) -> Result<Vec<Seen>, RootError> {
        let mut out = Vec::new();
        for entry in fs::read_dir(dir).map_err(io_err(dir, "cannot list the folder"))? {
            let entry = entry.map_err(io_err(dir, "cannot list the folder"))?;
            let path = entry.path();
            if is_temporary(&entry.file_name().to_string_lossy()) || MeshFormat::from_path(&path).is_none() {
                continue;
            }
            // A file that vanished between the listing and here was claimed by someone else.
            let Ok(meta) = entry.metadata() else { continue };
            if meta.is_file() {
                out.push(Seen {
                    path,
                    bytes: meta.len(),
                    modified: meta.modified().ok(),
                });
            }
        }
        out.sort_by(|a, b| a.path.cmp(&b.path));
        Ok(out)
    }

    /// Claims `scan` (in `ingest/`): links it as `processing/<name>` — which fails when that
    /// name exists, so two daemons never both claim it — then removes it from `ingest/`.
    /// `Ok(None)`: another daemon claimed it first, or a scan of that name is in processing.
    pub fn claim(&self, scan: &Path) -> Result<Option<PathBuf>, RootError> {
        let Some(name) = scan.file_name() else { return Ok(None) };
        let target = self.processing.join(name);
        match fs::hard_link(scan, &target) {
            Ok(()) => {}
            Err(e) if matches!(e.kind(), io::ErrorKind::AlreadyExists | io::ErrorKind::NotFound) => return Ok(None),
            Err(e) if e.kind() == io::ErrorKind::Unsupported => {
                // A file system without hard links: rename, after checking the name is free.
                if fs::symlink_metadata(&target).is_ok() {
                    return Ok(None);
                }
                match fs::rename(scan, &target) {
                    Ok(()) => {}
                    Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
                    Err(e) => return Err(io_err(scan, "cannot claim the scan")(e)),
                }
            }
            Err(e) => return Err(io_err(scan, "cannot claim the scan")(e)),
        }
        match fs::remove_file(scan) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => {
                // The ingest folder is read-only (or the file protected): undo the link, so the
                // scan stays in exactly one folder.
                let _ = fs::remove_file(&target);
                return Err(io_err(scan, "cannot remove the claimed scan from its ingest folder")(e));
            }
        }
        atomic::sync_parent(&target).map_err(io_err(&target, "cannot sync the processing folder"))?;
        Ok(Some(target))
    }

    /// A free name for `file_name` in `dir`: the name itself, or `<stem>.<n>.<ext>`.
    pub fn free_name(dir: &Path, file_name: &str) -> PathBuf {
        let first = dir.join(file_name);
        if fs::symlink_metadata(&first).is_err() {
            return first;
        }
        let (stem, ext) = match file_name.rsplit_once('.') {
            Some((s, e)) if !s.is_empty() => (s, format!(".{e}")),
            _ => (file_name, String::new()),
        };
        (1u64..)
            .map(|n| dir.join(format!("{stem}.{n}{ext}")))
            .find(|p| fs::symlink_metadata(p).is_err())
            .unwrap_or(first)
    }

    /// Moves `from` to `to` durably.
    pub fn move_to(from: &Path, to: &Path) -> Result<(), RootError> {
        fs::rename(from, to).map_err(io_err(from, "cannot move the scan"))?;
        atomic::sync_parent(to).map_err(io_err(to, "cannot sync the folder"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn claim_moves_once_and_refuses_a_taken_name() {
        let d = tempfile::tempdir().unwrap();
        let r = Root::open(d.path()).unwrap();
        let scan = r.ingest.join("a.obj");
        fs::write(&scan, b"v 0 0 0\n").unwrap();
        fs::write(r.ingest.join("b.obj.part"), b"x").unwrap();
        assert_eq!(Root::scans_in(&r.ingest).unwrap().len(), 1);
        let claimed = r.claim(&scan).unwrap().unwrap();
        assert_eq!(claimed, r.processing.join("a.obj"));
        assert!(!scan.exists());
        assert_eq!(r.claim(&scan).unwrap(), None, "already claimed");
        fs::write(&scan, b"again").unwrap();
        assert_eq!(r.claim(&scan).unwrap(), None, "name in processing");
        assert!(scan.exists());
        fs::write(r.done.join("a.obj"), b"old").unwrap();
        assert_eq!(Root::free_name(&r.done, "a.obj"), r.done.join("a.1.obj"));
    }
}
