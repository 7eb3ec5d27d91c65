//! Mesh file readers and writers.
//!
//! [`read_mesh`] picks the reader from the file extension (case-insensitive): `.obj`
//! ([`obj`]), `.ply` ([`ply`]), `.gltf` / `.glb` ([`gltf`]). Every reader returns a mesh that
//! passed [`Mesh::validate`], or a [`MeshError`] naming the file and the problem; no reader
//! panics on malformed input.
//!
//! Coordinates are read as found in the file (no unit conversion, no transform): the caller
//! scales to millimetres. UVs follow the OBJ convention (origin at the bottom-left of the
//! texture); the glTF reader flips `v` accordingly.
//!
//! The GLB container ([`glb`]) is shared by the glTF reader and the cache's glTF writer.
//!
//! Writers ([`write_mesh`], [`obj::write_obj`], [`ply::write_ply`]) are atomic
//! ([`crate::atomic`]): a crash never leaves a half-written mesh under the final name.

pub mod glb;
pub mod gltf;
pub mod obj;
pub mod ply;

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use super::{Mesh, MeshError};

/// The mesh file formats rigsynth reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (text).
    Obj,
    /// Stanford PLY (ASCII, binary little- or big-endian).
    Ply,
    /// glTF 2.0 JSON (`.gltf`), buffers embedded as data URIs or in files next to it.
    Gltf,
    /// glTF 2.0 binary container (`.glb`).
    Glb,
}

impl MeshFormat {
    /// The format named by the extension of `path` (case-insensitive), if any.
    pub fn from_path(path: &Path) -> Option<MeshFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "obj" => Some(MeshFormat::Obj),
            "ply" => Some(MeshFormat::Ply),
            "gltf" => Some(MeshFormat::Gltf),
            "glb" => Some(MeshFormat::Glb),
            _ => None,
        }
    }
}

/// Reads a mesh, choosing the reader from the extension of `path`.
///
/// Errors: [`MeshError::UnsupportedFormat`] for another extension (checked before the file is
/// opened), [`MeshError::Io`] if the file cannot be read, and the reader's errors otherwise.
pub fn read_mesh(path: &Path) -> Result<Mesh, MeshError> {
    match MeshFormat::from_path(path) {
        Some(MeshFormat::Obj) => obj::read_obj(path),
        Some(MeshFormat::Ply) => ply::read_ply(path),
        Some(MeshFormat::Gltf | MeshFormat::Glb) => gltf::read_gltf(path),
        None => Err(MeshError::UnsupportedFormat { file: path.to_path_buf() }),
    }
}

/// Parses the content `data` of the mesh file `path` (already read, e.g. to be hashed from the
/// same bytes), choosing the reader from the extension of `path` as [`read_mesh`] does. A
/// `.gltf` file's external buffers are looked up in the folder of `path`.
pub fn parse_mesh(data: &[u8], path: &Path) -> Result<Mesh, MeshError> {
    match MeshFormat::from_path(path) {
        Some(MeshFormat::Obj) => obj::parse_obj(data, path),
        Some(MeshFormat::Ply) => ply::parse_ply(data, path),
        Some(MeshFormat::Gltf | MeshFormat::Glb) => gltf::parse_gltf(data, Some(gltf::buffer_folder(path)), path),
        None => Err(MeshError::UnsupportedFormat { file: path.to_path_buf() }),
    }
}

/// Writes `mesh` to `path` atomically. Only OBJ (`.obj`) is written for now; other extensions
/// give [`MeshError::UnsupportedFormat`]. The mesh is validated first, so no invalid file is
/// ever produced.
pub fn write_mesh(path: &Path, mesh: &Mesh) -> Result<(), MeshError> {
    match MeshFormat::from_path(path) {
        Some(MeshFormat::Obj) => obj::write_obj(path, mesh),
        _ => Err(MeshError::UnsupportedFormat { file: path.to_path_buf() }),
    }
}

/// The whole content of `path`, or [`MeshError::Io`]: a regular file (never a device or FIFO,
/// opened without blocking) of at most [`crate::confine::MAX_MESH_BYTES`].
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, MeshError> {
    crate::confine::read_regular(path, crate::confine::MAX_MESH_BYTES).map_err(|source| MeshError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// Writes a file atomically through [`crate::atomic::write_with`] (the one rule of the crate:
/// a temporary sibling `.<name>.tmp-<pid>`, fsynced, renamed over `path`, the folder fsynced;
/// on failure the temporary is removed and `path` is left untouched), with errors as
/// [`MeshError::Io`] naming `path`.
pub(crate) fn write_atomic<F>(path: &Path, body: F) -> Result<(), MeshError>
where
    F: FnOnce(&mut BufWriter<&File>) -> std::io::Result<()>,
{
    crate::atomic::write_with(path, body).map_err(|source| MeshError::Io {
        file: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn quad() -> Mesh {
        Mesh::from_polygons(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            &[[0u32, 1, 2, 3]],
        )
    }

    #[test]
    fn format_from_extension_is_case_insensitive() {
        assert_eq!(MeshFormat::from_path(Path::new("a/b.OBJ")), Some(MeshFormat::Obj));
        assert_eq!(MeshFormat::from_path(Path::new("b.Ply")), Some(MeshFormat::Ply));
        assert_eq!(MeshFormat::from_path(Path::new("b.glTF")), Some(MeshFormat::Gltf));
        assert_eq!(MeshFormat::from_path(Path::new("b.GLB")), Some(MeshFormat::Glb));
        assert_eq!(MeshFormat::from_path(Path::new("b.stl")), None);
        assert_eq!(MeshFormat::from_path(Path::new("obj")), None);
    }

    #[test]
    fn unsupported_extension_is_refused_with_the_file_name() {
        let err = read_mesh(Path::new("/nonexistent/face.stl")).unwrap_err();
        assert!(matches!(&err, MeshError::UnsupportedFormat { file } if file.ends_with("face.stl")));
        assert!(err.to_string().contains("face.stl"));
        let dir = tempfile::tempdir().unwrap();
        let err = write_mesh(&dir.path().join("q.ply"), &quad()).unwrap_err();
        assert!(matches!(err, MeshError::UnsupportedFormat { .. }));
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["missing.obj", "missing.ply", "missing.glb", "missing.gltf"] {
            let path = dir.path().join(name);
            let err = read_mesh(&path).unwrap_err();
            match &err {
                MeshError::Io { file, source } => {
                    assert_eq!(file, &path);
                    assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
                }
                other => panic!("{name}: expected Io, got {other:?}"),
            }
            assert!(err.to_string().contains(name));
        }
    }

    #[test]
    fn write_then_read_by_extension() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("Quad.OBJ");
        write_mesh(&path, &quad()).unwrap();
        assert_eq!(read_mesh(&path).unwrap(), quad());
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.obj");
        std::fs::write(&path, "old content").unwrap();
        write_atomic(&path, |w| w.write_all(b"new content")).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new content");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "only out.obj is left");
    }

    #[test]
    fn failed_atomic_write_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.obj");
        std::fs::write(&path, "old content").unwrap();
        let err = write_atomic(&path, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(matches!(err, MeshError::Io { .. }));
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old content");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "only out.obj is left");
    }

    #[test]
    fn write_to_a_missing_folder_fails_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/folder/q.obj");
        assert!(matches!(write_mesh(&path, &quad()), Err(MeshError::Io { .. })));
    }
}
