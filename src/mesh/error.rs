//! Errors of mesh reading, writing and validation. Every variant names the file.

use std::path::PathBuf;

/// What went wrong with a mesh file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read (or, by a writer, written); `source` is the I/O error.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// Path of the mesh file, as given.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The extension is none of `.obj`, `.ply`, `.gltf`, `.glb` (checked before the file is opened).
    #[error("{file}: unsupported mesh format (expected .obj, .ply, .gltf or .glb)")]
    UnsupportedFormat {
        /// Path of the mesh file, as given.
        file: PathBuf,
    },
    /// The file's content is not valid in its format (syntax, truncated data, unsupported feature).
    #[error("{file}: not a valid {format} file: {detail}")]
    Parse {
        /// Path of the mesh file, as given.
        file: PathBuf,
        /// Name of the format the reader expected: `"OBJ"`, `"PLY"` or `"glTF"`.
        format: &'static str,
        /// What the reader found wrong, human-readable.
        detail: String,
    },
    /// The mesh has no vertices or no faces.
    #[error("{file}: the mesh is empty (no vertices or no faces)")]
    Empty {
        /// Path of the mesh file, as given.
        file: PathBuf,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{file}: vertex {vertex} has a NaN or infinite coordinate")]
    NonFinite {
        /// Path of the mesh file, as given.
        file: PathBuf,
        /// Index (0-based) of the first vertex with a non-finite coordinate.
        vertex: usize,
    },
    /// A face refers to a vertex index `≥ #V`.
    #[error("{file}: face {face} refers to vertex {index}, but there are only {count} vertices")]
    IndexOutOfRange {
        /// Path of the mesh file, as given.
        file: PathBuf,
        /// Index (0-based) of the offending face.
        face: usize,
        /// The out-of-range vertex index (0-based) it refers to.
        index: usize,
        /// Number of vertices `#V` of the mesh.
        count: usize,
    },
    /// The mesh breaks another invariant of [`crate::mesh::Mesh::validate`]: face offsets, faces of fewer
    /// than 3 corners, UV indexing or non-finite texture coordinates.
    #[error("{file}: malformed mesh: {what}")]
    Malformed {
        /// Path of the mesh file, as given.
        file: PathBuf,
        /// Which invariant is broken, human-readable.
        what: String,
    },
}
