//! Writing a dataset folder in the `rigsynth.dataset/1` layout, atomically: everything goes into
//! a temporary sibling folder that is renamed into place when complete.

use std::fs;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::dataset::format::{DatasetJson, PatchesJson, PATCHES_FORMAT};
use crate::dataset::{Dataset, DATASET_FORMAT};
use crate::mesh::io::write_mesh;

/// Errors of [`write_dataset`].
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The target path exists and is not an empty folder (or cannot be listed); the value is
    /// the path.
    #[error("{0}: exists and is not an empty folder; choose a new --out")]
    Exists(PathBuf),
    /// Creating, writing, syncing or renaming a file or folder failed; nothing is left at the
    /// target path.
    #[error("{file}: cannot write: {message}")]
    Io {
        /// The file or folder that failed (often inside the temporary sibling folder).
        file: PathBuf,
        /// The error's message (I/O, mesh writer or JSON).
        message: String,
    },
}

/// Writes `ds` (in mm) to `dir`, which must not exist or be empty: `dataset.json`,
/// `template.obj`, `<identity>/<expression>.obj`, and `patches.json` when there is a layout.
pub fn write_dataset(ds: &Dataset, dir: &Path) -> Result<(), WriteError> {
    if dir.exists() && fs::read_dir(dir).map(|mut d| d.next().is_some()).unwrap_or(true) {
        return Err(WriteError::Exists(dir.to_path_buf()));
    }
    let io = |file: &Path, e: &dyn std::fmt::Display| WriteError::Io {
        file: file.to_path_buf(),
        message: e.to_string(),
    };
    let tmp = crate::atomic::temp_sibling(dir);
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, &e))?;
    }
    let result = (|| {
        fs::create_dir_all(&tmp).map_err(|e| io(&tmp, &e))?;
        for id in &ds.identities {
            fs::create_dir(tmp.join(id)).map_err(|e| io(&tmp.join(id), &e))?;
        }
        write_mesh(&tmp.join("template.obj"), &ds.template).map_err(|e| io(&tmp.join("template.obj"), &e))?;
        let ne = ds.n_expressions();
        (0..ds.n_identities() * ne).into_par_iter().try_for_each(|c| {
            let (i, e) = (c / ne, c % ne);
            let path = tmp.join(&ds.identities[i]).join(format!("{}.obj", ds.expressions[e]));
            write_mesh(&path, &ds.template.with_points(ds.shape_points(i, e))).map_err(|err| io(&path, &err))
        })?;
        let mut meta = DatasetJson {
            format: DATASET_FORMAT.to_string(),
            units: "mm".to_string(),
            neutral: ds.expressions[ds.neutral].clone(),
            expressions: ds.expressions.clone(),
            identities: ds.identities.clone(),
            template: Some("template.obj".to_string()),
            landmarks: (!ds.landmarks.is_empty()).then(|| ds.landmarks.clone()),
            patches: None,
            markers: ds.markers.clone(),
            eval_vertices: ds.eval_vertices.clone(),
        };
        if let Some(labels) = &ds.patches {
            let p = PatchesJson {
                format: PATCHES_FORMAT.to_string(),
                labels: labels.clone(),
                names: None,
            };
            let path = tmp.join("patches.json");
            crate::atomic::write_file(&path, &serde_json::to_vec(&p).map_err(|e| io(&path, &e))?).map_err(|e| io(&path, &e))?;
            meta.patches = Some("patches.json".to_string());
        }
        let path = tmp.join("dataset.json");
        let text = serde_json::to_vec_pretty(&meta).map_err(|e| io(&path, &e))?;
        crate::atomic::write_file(&path, &text).map_err(|e| io(&path, &e))?;
        for id in &ds.identities {
            crate::atomic::sync_parent(&tmp.join(id).join("x")).map_err(|e| io(&tmp.join(id), &e))?;
        }
        if dir.exists() {
            fs::remove_dir(dir).map_err(|e| io(dir, &e))?;
        }
        crate::atomic::commit(&tmp, dir).map_err(|e| io(dir, &e))
    })();
    if result.is_err() && tmp.exists() {
        let _ = fs::remove_dir_all(&tmp);
    }
    result
}
