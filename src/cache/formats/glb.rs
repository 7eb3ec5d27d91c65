//! The `glb` cache format, `<name>.glb`: the rig's glTF 2.0 document and buffer
//! ([`super::gltf`], which describes both) in a GLB container ([`crate::mesh::io::glb`], the
//! container the glTF reader reads).

use std::path::Path;

use super::gltf::{build, GltfError, GltfLayout};
use super::{BoxError, CacheWriter, FormatReport, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::CacheRequest;
use crate::mesh::io::glb;

/// The `glb` format: `<name>.glb` (kind `glb`); manifest section `gltf`.
pub struct GlbWriter;

impl CacheWriter for GlbWriter {
    fn name(&self) -> &'static str {
        "glb"
    }

    fn description(&self) -> &'static str {
        "glTF 2.0 binary <name>.glb (metres, morph targets)"
    }

    fn in_default_set(&self) -> bool {
        true
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let file = format!("{}.glb", req.name);
        let layout = write_glb(&dir.join(&file), data, &req.name)?;
        Ok(FormatReport {
            files: vec![WrittenFile::new(file, "glb")],
            steps: Vec::new(),
            section: Some(Box::new(layout)),
        })
    }
}

/// Writes `data` as a binary glTF (`.glb`) to `path`; `name` names the mesh, node and scene.
pub fn write_glb(path: &Path, data: &CacheData<'_>, name: &str) -> Result<GltfLayout, GltfError> {
    let (doc, bin, layout) = build(data, name, None);
    let json = serde_json::to_vec(&doc).map_err(|source| GltfError::Json {
        file: path.to_path_buf(),
        source,
    })?;
    let bytes = glb::glb_bytes(&json, Some(&bin[..]).filter(|b| !b.is_empty())).map_err(|e| GltfError::TooLarge {
        file: path.to_path_buf(),
        bytes: e.bytes,
    })?;
    atomic::write_file(path, &bytes).map_err(|source| GltfError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    Ok(layout)
}
