//! A take's folder `TAKES/<take>/`: written in a temporary sibling `.<take>.tmp-<pid>`, every
//! file fsynced, then renamed into place (replacing an earlier version), like a cache; and its
//! report `take.json` (`rigsynth.take-report/1`).
//!
//! The cache is checked first ([`crate::cache::manifest::verify_cache`]: every file's hash). The
//! glTF animation is written when the cache has a `.glb`, the USD layer when it has a USD file
//! (the `.usdc`, else the `.usda`, else the `.usdz`, sublayered by a relative path); a cache
//! with neither is refused.

use std::fs;
use std::path::{Component, Path, PathBuf};

use super::gltf_take::animate_glb;
use super::mapping::map_columns;
use super::usd_take::{write_take_layer, UsdTarget};
use super::{Take, TakeError};
use crate::atomic;
use crate::cache::manifest::{sha256_file, verify_cache, OutputFile};

/// The report's `format` tag.
pub const TAKE_REPORT_FORMAT: &str = "rigsynth.take-report/1";

/// A take column and the cache shapes it drives.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ColumnMap {
    /// The column, as the take names it.
    pub column: String,
    /// The cache's shapes it drives (its weight on each).
    pub shapes: Vec<String>,
}

/// A column read and not used, and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct IgnoredColumn {
    /// The column.
    pub column: String,
    /// Why it is not a shape.
    pub reason: String,
}

/// `TAKES/<take>/take.json`: what a take made of a cache.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct TakeReport {
    /// Always `rigsynth.take-report/1`.
    pub format: String,
    /// The take's name (the folder and file stem).
    pub take: String,
    /// The take file, as given.
    pub source: String,
    /// Frames per second (USD time codes per second).
    pub fps: f64,
    /// Number of frames.
    pub frames: usize,
    /// Duration in seconds (first frame at 0).
    pub seconds: f64,
    /// The cache's name.
    pub cache: String,
    /// The cache folder, as given.
    pub cache_dir: String,
    /// The files written (paths relative to the take's folder).
    pub files: Vec<OutputFile>,
    /// Every shape column and what it drives, in the take's order (unknown ones drive nothing).
    pub mapping: Vec<ColumnMap>,
    /// Shape columns that match no shape of the cache.
    pub unknown_columns: Vec<String>,
    /// Columns that are not shapes (timecode, head and eye rotations).
    pub ignored_columns: Vec<IgnoredColumn>,
    /// The cache's shapes no column drives (weight 0 throughout).
    pub undriven_shapes: Vec<String>,
    /// What was not written and why.
    pub notes: Vec<String>,
}

/// `to` relative to the folder `from` (both absolute, normalised), `/`-separated.
fn relative(from: &Path, to: &Path) -> String {
    let a: Vec<Component> = from.components().collect();
    let b: Vec<Component> = to.components().collect();
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut parts: Vec<String> = vec!["..".to_string(); a.len() - common];
    parts.extend(b[common..].iter().map(|c| c.as_os_str().to_string_lossy().into_owned()));
    parts.join("/")
}

fn write_err(path: &Path) -> impl Fn(std::io::Error) -> TakeError + '_ {
    move |source| TakeError::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// Clears what a killed run writing take `name` left in `takes`: its temporary folders
/// `.<name>.tmp-<pid>` (removed) and a replaced folder `.<name>.old-<pid>` (put back when the
/// take is missing, else removed), for pids no longer running on this host.
fn clear_leftovers(takes: &Path, name: &str, final_dir: &Path) {
    let Ok(entries) = fs::read_dir(takes) else { return };
    for e in entries.filter_map(|e| e.ok()) {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = atomic::temp_pid(&file) else { continue };
        let ours = file
            .strip_prefix('.')
            .and_then(|f| f.strip_prefix(name))
            .is_some_and(|rest| rest == format!(".tmp-{pid}") || rest == format!(".old-{pid}"));
        if !ours || atomic::alive(pid) {
            continue;
        }
        let path = e.path();
        let restored = file.contains(".old-") && !final_dir.exists() && fs::rename(&path, final_dir).is_ok();
        if !restored {
            if let Err(err) = fs::remove_dir_all(&path) {
                tracing::warn!(path = %path.display(), error = %err, "take: could not remove a killed run's leftover");
            }
        }
    }
}

/// Writes the take folder `takes_dir/<name>/` for `take` over the cache `cache_dir`; returns its
/// report (also written as `take.json`) and the folder.
pub fn write_take(take: &Take, name: &str, cache_dir: &Path, takes_dir: &Path) -> Result<(TakeReport, PathBuf), TakeError> {
    let cache_err = |what: String| TakeError::Cache {
        path: cache_dir.to_path_buf(),
        what,
    };
    let manifest = verify_cache(cache_dir).map_err(|e| cache_err(format!("not a valid cache: {e}")))?;
    let shapes: Vec<String> = manifest.expressions.iter().map(|e| e.name.clone()).collect();
    let mapping = map_columns(&take.columns, &shapes).map_err(|(a, b, s)| TakeError::Mapping {
        take: take.source.clone(),
        what: format!("columns {a:?} and {b:?} both drive the cache's shape {s:?}"),
    })?;
    if mapping.drives.iter().all(Vec::is_empty) {
        return Err(TakeError::Mapping {
            take: take.source.clone(),
            what: format!(
                "no column drives a shape of the cache {} (columns: {}; shapes: {})",
                manifest.name,
                take.columns.iter().take(6).cloned().collect::<Vec<_>>().join(", "),
                shapes.iter().take(6).cloned().collect::<Vec<_>>().join(", ")
            ),
        });
    }
    let weights: Vec<Vec<f32>> = take.weights.iter().map(|row| mapping.shape_weights(row, shapes.len())).collect();
    let kind_file = |kind: &str| manifest.outputs.iter().find(|o| o.kind == kind).map(|o| cache_dir.join(&o.path));
    let glb = kind_file("glb");
    let usd = ["usdc", "usda", "usdz"].into_iter().find_map(kind_file);
    if glb.is_none() && (usd.is_none() || manifest.usd.is_none()) {
        return Err(cache_err(
            "it has neither a .glb nor a USD file to animate (write it with --formats glb,usdc)".into(),
        ));
    }

    fs::create_dir_all(takes_dir).map_err(write_err(takes_dir))?;
    let takes_abs = fs::canonicalize(takes_dir).map_err(write_err(takes_dir))?;
    let final_dir = takes_abs.join(name);
    clear_leftovers(&takes_abs, name, &final_dir);
    let tmp = takes_abs.join(format!(".{name}.tmp-{}", std::process::id()));
    if fs::symlink_metadata(&tmp).is_ok() {
        fs::remove_dir_all(&tmp).map_err(write_err(&tmp))?;
    }
    fs::create_dir(&tmp).map_err(write_err(&tmp))?;
    let result = (|| -> Result<TakeReport, TakeError> {
        let mut files = Vec::new();
        let mut notes = Vec::new();
        if let Some(glb) = &glb {
            let bytes = fs::read(glb).map_err(|source| TakeError::Read { file: glb.clone(), source })?;
            let times: Vec<f32> = take.times.iter().map(|&t| t as f32).collect();
            let out = animate_glb(&bytes, name, &times, &weights).map_err(|what| TakeError::Cache { path: glb.clone(), what })?;
            let file = format!("{name}.glb");
            atomic::write_file(&tmp.join(&file), &out).map_err(write_err(&tmp.join(&file)))?;
            files.push((file, "glb"));
        } else {
            notes.push("the cache has no .glb: no glTF animation written".to_string());
        }
        match (&usd, &manifest.usd) {
            (Some(usd), Some(layout)) => {
                let usd_abs = fs::canonicalize(usd).map_err(|source| TakeError::Read { file: usd.clone(), source })?;
                let sublayer = relative(&final_dir, &usd_abs);
                let target = UsdTarget {
                    cache: &manifest.name,
                    sublayer: &sublayer,
                    root: &layout.root,
                    animation: &layout.animation,
                    meters_per_unit: layout.meters_per_unit,
                };
                let file = format!("{name}.usda");
                let path = tmp.join(&file);
                write_take_layer(&path, &target, name, take.fps, &take.times, &weights).map_err(write_err(&path))?;
                files.push((file, "usda"));
            }
            _ => notes.push("the cache has no USD file: no USD take written".to_string()),
        }
        let mut outputs = Vec::new();
        for (file, kind) in files {
            let (bytes, sha256) = sha256_file(&tmp.join(&file)).map_err(|e| TakeError::Write {
                path: tmp.join(&file),
                source: std::io::Error::other(e.to_string()),
            })?;
            outputs.push(OutputFile {
                path: file,
                kind: kind.to_string(),
                bytes,
                sha256,
            });
        }
        let report = TakeReport {
            format: TAKE_REPORT_FORMAT.to_string(),
            take: name.to_string(),
            source: take.source.display().to_string(),
            fps: take.fps,
            frames: take.n_frames(),
            seconds: take.duration(),
            cache: manifest.name.clone(),
            cache_dir: cache_dir.display().to_string(),
            files: outputs,
            mapping: take
                .columns
                .iter()
                .zip(&mapping.drives)
                .map(|(c, d)| ColumnMap {
                    column: c.clone(),
                    shapes: d.iter().map(|&s| shapes[s].clone()).collect(),
                })
                .collect(),
            unknown_columns: mapping.unknown.clone(),
            ignored_columns: take
                .ignored
                .iter()
                .map(|(c, r)| IgnoredColumn {
                    column: c.clone(),
                    reason: r.to_string(),
                })
                .collect(),
            undriven_shapes: mapping.undriven.clone(),
            notes,
        };
        let json = serde_json::to_vec_pretty(&report).map_err(|e| TakeError::Write {
            path: tmp.join("take.json"),
            source: std::io::Error::other(e),
        })?;
        atomic::write_file(&tmp.join("take.json"), &json).map_err(write_err(&tmp.join("take.json")))?;
        atomic::sync_file(&tmp).map_err(write_err(&tmp))?;
        crate::cache::install(&tmp, &final_dir).map_err(|e| TakeError::Write {
            path: final_dir.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        Ok(report)
    })();
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
    }
    result.map(|r| (r, final_dir))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths() {
        assert_eq!(
            relative(Path::new("/a/takes/t"), Path::new("/a/out/anna/anna.usdc")),
            "../../out/anna/anna.usdc"
        );
        assert_eq!(relative(Path::new("/a/t"), Path::new("/a/t/x.usda")), "x.usda");
    }
}
