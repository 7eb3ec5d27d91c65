//! Command-line inputs → the sorted list of scans of a batch run, and its shards.
//!
//! An input is
//! * a file: taken as a scan, whatever its extension (an unsupported one fails as that scan);
//! * a folder: every mesh file directly inside it (`.obj`, `.ply`, `.gltf`, `.glb`; not
//!   recursive; dotfiles and temporary names `*.part`, `*.tmp` ignored);
//! * a list file, `@list.txt` or any existing `*.txt` file: one path per line, relative paths
//!   relative to the list file's folder, blank lines and lines starting with `#` ignored; each
//!   line is a file or a folder as above (a list file does not include other list files).
//!
//! The scans are de-duplicated and sorted by path; shard `I/N` is the scans whose index in that
//! order is `I` modulo `N`. Every task of a farm job must therefore get the same inputs, spelled
//! the same way (the same command line), for the shards to partition them.

use std::path::{Path, PathBuf};

use crate::mesh::io::MeshFormat;

/// Why the inputs could not be expanded.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// A list file (`@list.txt` or an existing `*.txt`) could not be read: missing, not a
    /// regular file, larger than [`crate::confine::MAX_SMALL_BYTES`] (16 MiB) or not UTF-8.
    #[error("{file}: cannot read the list file: {source}")]
    List {
        /// The list file, as given (without the `@`).
        file: PathBuf,
        /// The I/O error of reading it.
        #[source]
        source: std::io::Error,
    },
    /// A folder input (given or named in a list file) could not be listed.
    #[error("{dir}: cannot list the folder: {source}")]
    Folder {
        /// The folder, as given or as resolved against the list file's folder.
        dir: PathBuf,
        /// The I/O error of listing it or reading one of its entries.
        #[source]
        source: std::io::Error,
    },
    /// The `--shard` value is not `I/N` with `0 ≤ I < N`; the value is the text given.
    #[error("invalid shard {0:?}: expected I/N with 0 ≤ I < N, e.g. 0/4")]
    Shard(String),
}

/// A deterministic subset of the inputs: index `index` of `count` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which shard this is, `0 ≤ index < count`: it holds the scans at positions `index`,
    /// `index + count`, … of the sorted list.
    pub index: usize,
    /// How many shards the inputs are split into (at least 1).
    pub count: usize,
}

impl Shard {
    /// The whole input: shard 0 of 1.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` (0 ≤ I < N).
    pub fn parse(s: &str) -> Result<Shard, InputError> {
        let bad = || InputError::Shard(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// Whether the scan at `position` of the sorted list belongs to this shard.
    pub fn contains(self, position: usize) -> bool {
        position % self.count == self.index
    }
}

/// Whether a file name is a temporary or hidden one that is never taken from a folder.
pub fn is_temporary(name: &str) -> bool {
    name.starts_with('.') || name.ends_with(".part") || name.ends_with(".tmp")
}

/// Expands `inputs` (see the module documentation) into sorted, de-duplicated scan paths.
pub fn expand(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, InputError> {
    let mut scans = Vec::new();
    for input in inputs {
        let text = input.to_string_lossy();
        if let Some(list) = text.strip_prefix('@') {
            expand_list(Path::new(list), &mut scans)?;
        } else if input.is_file() && input.extension().is_some_and(|e| e.eq_ignore_ascii_case("txt")) {
            expand_list(input, &mut scans)?;
        } else {
            expand_one(input, &mut scans)?;
        }
    }
    scans.sort();
    scans.dedup();
    Ok(scans)
}

/// The scans of `scans` (sorted, as from [`expand`]) that belong to `shard`.
pub fn shard(scans: &[PathBuf], shard: Shard) -> Vec<PathBuf> {
    scans
        .iter()
        .enumerate()
        .filter(|(i, _)| shard.contains(*i))
        .map(|(_, p)| p.clone())
        .collect()
}

fn expand_list(list: &Path, scans: &mut Vec<PathBuf>) -> Result<(), InputError> {
    let text = crate::confine::read_text(list, crate::confine::MAX_SMALL_BYTES).map_err(|source| InputError::List {
        file: list.to_path_buf(),
        source,
    })?;
    let base = list.parent().unwrap_or(Path::new(""));
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')) {
        let p = Path::new(line);
        let p = if p.is_absolute() { p.to_path_buf() } else { base.join(p) };
        expand_one(&p, scans)?;
    }
    Ok(())
}

fn expand_one(input: &Path, scans: &mut Vec<PathBuf>) -> Result<(), InputError> {
    if !input.is_dir() {
        // A file, or a path that does not exist: it fails as that scan, naming it.
        scans.push(input.to_path_buf());
        return Ok(());
    }
    let folder = |source| InputError::Folder {
        dir: input.to_path_buf(),
        source,
    };
    for entry in std::fs::read_dir(input).map_err(folder)? {
        let entry = entry.map_err(folder)?;
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if is_temporary(&name) || MeshFormat::from_path(&path).is_none() || !path.is_file() {
            continue;
        }
        scans.push(path);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_partition() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
        for bad in ["3/3", "1/0", "x/2", "1", "-1/2"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let scans: Vec<PathBuf> = (0..10).map(|i| PathBuf::from(format!("s{i:02}.obj"))).collect();
        let mut all: Vec<PathBuf> = (0..3).flat_map(|i| shard(&scans, Shard { index: i, count: 3 })).collect();
        all.sort();
        assert_eq!(all, scans);
    }

    #[test]
    fn folders_and_lists_expand_sorted_without_temporaries() {
        let d = tempfile::tempdir().unwrap();
        for f in ["b.obj", "a.ply", ".hidden.obj", "c.obj.part", "notes.md"] {
            std::fs::write(d.path().join(f), b"x").unwrap();
        }
        let list = d.path().join("list.txt");
        std::fs::write(&list, "# scans\n\nb.obj\nmissing.obj\n").unwrap();
        let got = expand(&[d.path().to_path_buf(), PathBuf::from(format!("@{}", list.display()))]).unwrap();
        let want: Vec<PathBuf> = ["a.ply", "b.obj", "missing.obj"].iter().map(|f| d.path().join(f)).collect();
        assert_eq!(got, want);
        assert!(matches!(
            expand(&[PathBuf::from("@/nonexistent/list.txt")]),
            Err(InputError::List { .. })
        ));
    }
}
