//! The `usdc` cache format (also `usd`): the rig as OpenUSD's binary crate file
//! `<name>.usdc` — the same stage as the `.usda` (SkelRoot, Skeleton, SkelAnimation, Mesh with
//! BlendShapes; see [`super::usda`]), written by [`crate::cache::usd`].

use std::io;
use std::path::{Path, PathBuf};

use super::usda::UsdLayout;
use super::{BoxError, CacheWriter, FormatReport, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::usd::crate_writer::CrateWriter;
use crate::cache::usd::skel_stage::write_stage;
use crate::cache::CacheRequest;

/// Why a `.usdc` file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum UsdcError {
    /// Writing the crate file (atomically, through a temporary file) failed.
    #[error("{file}: cannot write: {source}")]
    Io {
        /// Path of the `.usdc` file being written.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: io::Error,
    },
}

/// The `usdc` format: `<name>.usdc` (kind `usdc`); manifest section `usd` (as `usda`).
pub struct UsdcWriter;

impl CacheWriter for UsdcWriter {
    fn name(&self) -> &'static str {
        "usdc"
    }

    fn aliases(&self) -> &'static [&'static str] {
        &["usd"]
    }

    fn description(&self) -> &'static str {
        "USD crate file <name>.usdc, the usda's stage in binary (input units)"
    }

    fn in_default_set(&self) -> bool {
        false
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let file = format!("{}.usdc", req.name);
        let layout = write_usdc(&dir.join(&file), data, &req.name)?;
        Ok(FormatReport {
            files: vec![WrittenFile::new(file, "usdc")],
            steps: Vec::new(),
            section: Some(Box::new(layout)),
        })
    }
}

/// Writes `data` as a crate file to `path` (atomically); `name` names the SkelRoot.
pub fn write_usdc(path: &Path, data: &CacheData<'_>, name: &str) -> Result<UsdLayout, UsdcError> {
    let mut layout = None;
    atomic::write_with(path, |w| {
        let mut cw = CrateWriter::new(w)?;
        layout = Some(write_stage(&mut cw, data, name)?);
        cw.finish()?;
        Ok(())
    })
    .map_err(|source| UsdcError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    layout.ok_or_else(|| UsdcError::Io {
        file: path.to_path_buf(),
        source: io::Error::other("nothing was written"),
    })
}
