//! Takes: blend-shape weights over time that drive a cache (a performance captured with ARKit,
//! keyed by hand, or generated).
//!
//! A take is read from a Live Link Face CSV ([`live_link`]) or a `rigsynth.take/1` JSON file
//! ([`json`]) into a [`Take`]: the shape columns as the file names them, the frames' times in
//! seconds from the first frame, and one weight per column and frame. [`mapping`] maps the
//! columns onto a cache's shapes (by name, Live Link's capitalised names, and ARKit's names onto
//! ICT-named caches); [`gltf_take`] and [`usd_take`] write the animated rig; [`output`] writes a
//! take's folder atomically with its report `take.json`.
//!
//! ```text
//! TAKES/<take>/<take>.glb    the cache's glb with a glTF animation of the morph weights
//! TAKES/<take>/<take>.usda   a layer over the cache's USD: the SkelAnimation's
//!                            blendShapeWeights time samples of the take
//! TAKES/<take>/take.json     what was mapped, ignored and not driven (rigsynth.take-report/1)
//! ```

pub mod gltf_take;
pub mod json;
pub mod live_link;
pub mod mapping;
pub mod output;
pub mod usd_take;

use std::path::{Path, PathBuf};

/// Live Link Face's frame rate, the default for its timecodes' frame field.
pub const DEFAULT_FPS: f64 = 60.0;

/// A take: weights over time.
#[derive(Clone, Debug, PartialEq)]
pub struct Take {
    /// The file it was read from.
    pub source: PathBuf,
    /// Frames per second: the rate of the timecodes' frame field (CSV) or the file's `fps`
    /// (JSON); USD time codes are `time · fps`.
    pub fps: f64,
    /// The shape columns, as the file names them.
    pub columns: Vec<String>,
    /// Columns read and deliberately not used (timecode, `BlendShapeCount`, head and eye
    /// rotations), with the reason.
    pub ignored: Vec<(String, &'static str)>,
    /// `#F` frame times in seconds from the first frame (0 first), strictly increasing.
    pub times: Vec<f64>,
    /// `#F` frames of `#columns` weights each.
    pub weights: Vec<Vec<f32>>,
}

impl Take {
    /// Number of frames.
    pub fn n_frames(&self) -> usize {
        self.times.len()
    }

    /// Duration in seconds (last frame's time).
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }
}

/// Why a take could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum TakeError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The take file.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a valid take; `line` is 1-based when known.
    #[error("{file}{}: {what}", line.map(|l| format!(": line {l}")).unwrap_or_default())]
    Invalid {
        /// The take file.
        file: PathBuf,
        /// The line of the problem, when it has one.
        line: Option<u64>,
        /// What is wrong.
        what: String,
    },
    /// The take cannot drive the cache (no column maps onto a shape, two columns drive one).
    #[error("{take}: {what}")]
    Mapping {
        /// The take file.
        take: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The cache cannot be animated (no manifest, no glb or USD file, a malformed glb).
    #[error("{path}: {what}")]
    Cache {
        /// The cache file or folder.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// Writing the take's files failed.
    #[error("{path}: cannot write: {source}")]
    Write {
        /// The file or folder being written.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

impl TakeError {
    pub(crate) fn invalid(file: &Path, line: Option<u64>, what: impl Into<String>) -> TakeError {
        TakeError::Invalid {
            file: file.to_path_buf(),
            line,
            what: what.into(),
        }
    }
}

/// Reads a take: JSON when the content starts with `{` (after whitespace), Live Link Face CSV
/// otherwise. `fps` is the CSV timecodes' frame rate (ignored for JSON, which has its own).
pub fn read_take(path: &Path, fps: f64) -> Result<Take, TakeError> {
    let bytes = std::fs::read(path).map_err(|source| TakeError::Read {
        file: path.to_path_buf(),
        source,
    })?;
    let text = std::str::from_utf8(&bytes)
        .map_err(|e| TakeError::invalid(path, None, format!("not a text file (invalid UTF-8 at byte {})", e.valid_up_to())))?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim_start().starts_with('{') {
        json::parse_json_take(text, path)
    } else {
        live_link::parse_live_link(text, path, fps)
    }
}

/// The take's name from its file: the file stem, characters a cache name refuses replaced by
/// `_`.
pub fn take_name(path: &Path) -> String {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name: String = stem
        .chars()
        .map(|c| if c.is_alphanumeric() || "-_. ".contains(c) { c } else { '_' })
        .collect();
    let name = name.trim_start_matches('.').trim().to_string();
    if name.is_empty() {
        "take".to_string()
    } else {
        name
    }
}
