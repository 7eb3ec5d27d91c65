//! Errors of mesh reading, writing and validation. Every variant names the file.

use std::path::PathBuf;

/// What went wrong with a mesh file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: unsupported mesh format (expected .obj, .ply, .gltf or .glb)")]
    UnsupportedFormat { file: PathBuf },
    #[error("{file}: not a valid {format} file: {detail}")]
    Parse {
        file: PathBuf,
        format: &'static str,
        detail: String,
    },
    #[error("{file}: the mesh is empty (no vertices or no faces)")]
    Empty { file: PathBuf },
    #[error("{file}: vertex {vertex} has a NaN or infinite coordinate")]
    NonFinite { file: PathBuf, vertex: usize },
    #[error("{file}: face {face} refers to vertex {index}, but there are only {count} vertices")]
    IndexOutOfRange {
        file: PathBuf,
        face: usize,
        index: usize,
        count: usize,
    },
    #[error("{file}: malformed mesh: {what}")]
    Malformed { file: PathBuf, what: String },
}
