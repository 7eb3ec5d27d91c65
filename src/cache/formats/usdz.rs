//! The `usdz` cache format: `<name>.usdz`, the package the USDZ specification defines — a zip
//! archive whose entries are stored (not compressed, not encrypted), each entry's data 64-byte
//! aligned, the first entry the default layer: `<name>.usdc` (the crate file of
//! [`super::usdc`]), then `preview.png` when the cache has one. The zip itself is the `zip`
//! crate's (alignment padding in the local header's extra field, timestamps 1980-01-01 so the
//! bytes depend on the content only).
//!
//! When the cache also writes `usdc`, its file is packaged as it is; otherwise the crate file
//! is built in memory for the package.

use std::fs::File;
use std::io::{self, Cursor, Read, Write};
use std::path::{Path, PathBuf};

use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, DateTime, ZipWriter};

use super::{BoxError, CacheWriter, FormatReport, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::usd::crate_writer::CrateWriter;
use crate::cache::usd::skel_stage::write_stage;
use crate::cache::CacheRequest;

/// Alignment of every entry's data in the package (USDZ specification).
pub const ALIGNMENT: u16 = 64;

/// Why a `.usdz` package could not be written.
#[derive(Debug, thiserror::Error)]
pub enum UsdzError {
    /// Writing the package (atomically, through a temporary file) failed.
    #[error("{file}: cannot write: {source}")]
    Io {
        /// Path of the `.usdz` file being written.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: io::Error,
    },
    /// Reading a file of the cache to package failed.
    #[error("{file}: cannot read it into the usdz package: {source}")]
    Read {
        /// The cache file.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: io::Error,
    },
}

/// The `usdz` format: `<name>.usdz` (kind `usdz`).
pub struct UsdzWriter;

impl CacheWriter for UsdzWriter {
    fn name(&self) -> &'static str {
        "usdz"
    }

    fn description(&self) -> &'static str {
        "USDZ package <name>.usdz: the usdc stage and the preview, stored, 64-byte aligned"
    }

    fn in_default_set(&self) -> bool {
        false
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let file = format!("{}.usdz", req.name);
        write_usdz(dir, &dir.join(&file), data, &req.name)?;
        Ok(FormatReport {
            files: vec![WrittenFile::new(file, "usdz")],
            steps: Vec::new(),
            section: None,
        })
    }
}

/// The entries of the package: (name in the archive, bytes).
fn entries(dir: &Path, data: &CacheData<'_>, name: &str) -> Result<Vec<(String, Vec<u8>)>, UsdzError> {
    let read = |file: PathBuf| -> Result<Option<Vec<u8>>, UsdzError> {
        match File::open(&file) {
            Ok(mut f) => {
                let mut bytes = Vec::new();
                f.read_to_end(&mut bytes).map_err(|source| UsdzError::Read { file, source })?;
                Ok(Some(bytes))
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(UsdzError::Read { file, source }),
        }
    };
    let layer = format!("{name}.usdc");
    let crate_bytes = match read(dir.join(&layer))? {
        Some(bytes) => bytes,
        None => {
            let mut cw = CrateWriter::new(Cursor::new(Vec::new())).map_err(|source| UsdzError::Io {
                file: dir.join(format!("{name}.usdz")),
                source,
            })?;
            let built = write_stage(&mut cw, data, name).and_then(|_| cw.finish());
            built
                .map_err(|source| UsdzError::Io {
                    file: dir.join(format!("{name}.usdz")),
                    source,
                })?
                .0
                .into_inner()
        }
    };
    let mut out = vec![(layer, crate_bytes)];
    if let Some(png) = read(dir.join("preview.png"))? {
        out.push(("preview.png".to_string(), png));
    }
    Ok(out)
}

/// Writes the package `path` (atomically) from the cache folder `dir` and `data`.
pub fn write_usdz(dir: &Path, path: &Path, data: &CacheData<'_>, name: &str) -> Result<(), UsdzError> {
    let entries = entries(dir, data, name)?;
    atomic::write_with(path, |w| {
        let mut zip = ZipWriter::new(w);
        for (entry, bytes) in &entries {
            let options = SimpleFileOptions::default()
                .compression_method(CompressionMethod::Stored)
                .last_modified_time(DateTime::default())
                .unix_permissions(0o644)
                .large_file(bytes.len() as u64 >= u64::from(u32::MAX))
                .with_alignment(ALIGNMENT);
            zip.start_file(entry.as_str(), options).map_err(io::Error::other)?;
            zip.write_all(bytes)?;
        }
        zip.finish().map_err(io::Error::other)?;
        Ok(())
    })
    .map_err(|source| UsdzError::Io {
        file: path.to_path_buf(),
        source,
    })
}
