//! The `obj` cache format: the neutral the shapes belong to, `<name>.obj`, and one Wavefront
//! OBJ per expression, `shapes/<expr>.obj`, each the template's polygons (and UVs) with the
//! shape's points in the rig's units, written by the mesh writer
//! ([`crate::mesh::io::obj::write_obj`]).
//!
//! File stems are the expression names made file-system safe and unique, also on
//! case-insensitive file systems ([`crate::cache::names::unique_file_stems`]); the manifest
//! records each expression's file (`expressions[k].obj`).

use std::path::{Path, PathBuf};

use super::{BoxError, CacheWriter, FormatReport, ManifestSection, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::manifest::Manifest;
use crate::cache::names::unique_file_stems;
use crate::cache::CacheRequest;
use crate::mesh::io::obj::write_obj;

/// The `shapes/` folder could not be made or synced.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {what}: {source}")]
pub struct ShapesFolderError {
    /// The folder.
    pub path: PathBuf,
    /// What failed.
    pub what: &'static str,
    /// Why.
    #[source]
    pub source: std::io::Error,
}

/// Per expression (model order), its OBJ file: recorded as `expressions[k].obj`.
#[derive(Debug)]
struct ObjPaths(Vec<String>);

impl ManifestSection for ObjPaths {
    fn record(self: Box<Self>, manifest: &mut Manifest) {
        for (entry, path) in manifest.expressions.iter_mut().zip(self.0) {
            entry.obj = Some(path);
        }
    }
}

/// The `obj` format: the neutral `<name>.obj`, then `shapes/<expr>.obj` per expression (kind
/// `obj`), in model order; fills the manifest's `expressions[k].obj`.
pub struct ObjWriter;

impl CacheWriter for ObjWriter {
    fn name(&self) -> &'static str {
        "obj"
    }

    fn description(&self) -> &'static str {
        "Wavefront OBJ: the neutral <name>.obj and one per expression, shapes/<expr>.obj (input units)"
    }

    fn in_default_set(&self) -> bool {
        false
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let rig = data.rig;
        // The base mesh the shapes are deltas from: without it an OBJ-only cache cannot be
        // rebuilt into a rig.
        let neutral = format!("{}.obj", req.name);
        write_obj(&dir.join(&neutral), &rig.neutral)?;
        let shapes_dir = dir.join("shapes");
        let folder_err = |what| {
            let path = shapes_dir.clone();
            move |source| ShapesFolderError { path, what, source }
        };
        std::fs::create_dir(&shapes_dir).map_err(folder_err("cannot create the folder"))?;
        let mut files = Vec::with_capacity(data.n_shapes());
        for (s, stem) in unique_file_stems(&data.names).iter().enumerate() {
            let file = format!("shapes/{stem}.obj");
            let mesh = rig.neutral.with_points(rig.shapes[s].points.clone());
            write_obj(&dir.join(&file), &mesh)?;
            files.push(file);
        }
        atomic::sync_file(&shapes_dir).map_err(folder_err("cannot sync the folder"))?;
        Ok(FormatReport {
            files: std::iter::once(&neutral)
                .chain(&files)
                .map(|f| WrittenFile::new(f.clone(), "obj"))
                .collect(),
            steps: Vec::new(),
            section: Some(Box::new(ObjPaths(files))),
        })
    }
}
