//! What an output folder holds, read for the review page: every cache (a sub-folder with a
//! `manifest.json`), its known files (the manifest's `outputs`) and QC figures, and the failed
//! scans the batch summaries (`.rigsynth-batch/shard-*.json`) report.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::confine;
use crate::pipeline::shard_summary::{ScanState, ShardSummary, DIR as BATCH_DIR};

/// One cache of the folder.
#[derive(Clone, Debug)]
pub struct CacheEntry {
    /// The cache name (its folder).
    pub name: String,
    /// The manifest, as JSON (read leniently: a page of an older or newer cache still shows).
    pub manifest: serde_json::Value,
    /// The files the manifest lists (relative, `/`-separated), and `manifest.json`: the only
    /// ones served.
    pub files: BTreeSet<String>,
}

impl CacheEntry {
    /// The shape names in cache order.
    pub fn shape_names(&self) -> Vec<String> {
        self.manifest["expressions"]
            .as_array()
            .map(|a| a.iter().filter_map(|e| e["name"].as_str().map(String::from)).collect())
            .unwrap_or_default()
    }

    /// The file of `kind` (`glb`, `preview`, …), if the cache has one.
    pub fn file_of_kind(&self, kind: &str) -> Option<String> {
        self.manifest["outputs"]
            .as_array()?
            .iter()
            .find(|o| o["kind"] == kind)
            .and_then(|o| o["path"].as_str().map(String::from))
    }

    /// QC figures, label and text, for the listing: alignment and global fit residuals,
    /// registration residuals, the fold guard, the expected error where the model has it.
    pub fn qc(&self) -> Vec<(String, String)> {
        let m = &self.manifest;
        let d = &m["diagnostics"];
        let mut out = Vec::new();
        let mm = |v: &serde_json::Value| v.as_f64().map(|x| format!("{x:.3} mm"));
        out.push(("method".into(), m["method"].as_str().unwrap_or("?").to_string()));
        if let Some(v) = mm(&d["alignment_rms_mm"]) {
            out.push(("alignment RMS".into(), v));
        }
        if let Some(v) = mm(&d["global_fit_rms_mm"]) {
            out.push(("global fit RMS".into(), v));
        }
        let reg = &m["registration"];
        if reg.is_object() {
            let method = reg["method"].as_str().unwrap_or("registered");
            let q = &reg["quality"];
            let text = match (q["result_to_scan_mean_mm"].as_f64(), q["result_to_scan_p95_mm"].as_f64()) {
                (Some(mean), Some(p95)) => format!("{method}: to scan {mean:.3} mm mean, {p95:.3} mm p95"),
                (Some(mean), None) => format!("{method}: to scan {mean:.3} mm mean"),
                _ => method.to_string(),
            };
            out.push(("registration".into(), text));
        }
        let folds: u64 = d["fold_guard"]
            .as_object()
            .map_or(0, |o| o.values().filter_map(|v| v.as_u64()).sum());
        let guarded = d["fold_guard"].as_object().map_or(0, |o| o.len());
        out.push((
            "fold guard".into(),
            if folds == 0 {
                "no folded triangles".into()
            } else {
                format!("{folds} folded triangles fixed in {guarded} shapes")
            },
        ));
        if let Some(e) = m["quality"]["expected_error"].as_object().filter(|e| !e.is_empty()) {
            let mut worst: Vec<(String, f64)> = e
                .iter()
                .filter_map(|(k, v)| v["position_mean_mm"].as_f64().map(|x| (k.clone(), x)))
                .collect();
            worst.sort_by(|a, b| b.1.total_cmp(&a.1));
            if !worst.is_empty() {
                let mean = worst.iter().map(|w| w.1).sum::<f64>() / worst.len() as f64;
                out.push((
                    "expected error".into(),
                    format!("{mean:.3} mm mean; worst {} {:.3} mm", worst[0].0, worst[0].1),
                ));
            }
        }
        if let Some(w) = m["quality"]["warning"].as_str() {
            out.push(("warning".into(), w.to_string()));
        }
        out
    }
}

/// A scan a batch could not turn into a cache.
#[derive(Clone, Debug, PartialEq)]
pub struct FailedScan {
    /// The scan.
    pub scan: String,
    /// The stage it failed in.
    pub stage: String,
    /// Why.
    pub reason: String,
}

/// Every cache directly inside `out`, by name. Folders without a readable manifest (a
/// temporary, something else) are left out.
pub fn caches(out: &Path) -> Vec<CacheEntry> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Vec::new();
    };
    let mut found: Vec<CacheEntry> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
        .filter_map(|e| {
            let name = e.file_name().to_str()?.to_string();
            if name.starts_with('.') {
                return None;
            }
            cache(out, &name)
        })
        .collect();
    found.sort_by(|a, b| a.name.cmp(&b.name));
    found
}

/// The cache `name` in `out`, when it is one (a valid cache name with a manifest).
pub fn cache(out: &Path, name: &str) -> Option<CacheEntry> {
    crate::cache::names::check_cache_name(name).ok()?;
    let dir = out.join(name);
    let text = confine::read_text(&dir.join("manifest.json"), confine::MAX_SMALL_BYTES).ok()?;
    let manifest: serde_json::Value = serde_json::from_str(&text).ok()?;
    let mut files: BTreeSet<String> = manifest["outputs"]
        .as_array()?
        .iter()
        .filter_map(|o| o["path"].as_str().map(String::from))
        .collect();
    files.insert("manifest.json".into());
    Some(CacheEntry {
        name: name.to_string(),
        manifest,
        files,
    })
}

/// The path of the known file `file` of cache `name`, when it is one the manifest lists (and
/// stays inside the cache folder).
pub fn known_file(out: &Path, name: &str, file: &str) -> Option<PathBuf> {
    let entry = cache(out, name)?;
    if !entry.files.contains(file) {
        return None;
    }
    confine::resolve_inside(&out.join(name), Path::new(file)).ok()
}

/// A take of a cache (`rigsynth animate`'s default folder `OUT/<cache>-takes/<take>/`).
#[derive(Clone, Debug, PartialEq)]
pub struct TakeEntry {
    /// The take's name (its folder).
    pub name: String,
    /// Its animated glb (relative to the take folder), if it has one.
    pub glb: Option<String>,
    /// Number of frames.
    pub frames: u64,
    /// Duration in seconds.
    pub seconds: f64,
    /// The files its report lists, and `take.json`: the only ones served.
    pub files: BTreeSet<String>,
}

/// The folder of cache `name`'s takes.
fn takes_dir(out: &Path, name: &str) -> PathBuf {
    out.join(format!("{name}-takes"))
}

/// Take `take` of cache `name`, when its report says it drives that cache.
pub fn take(out: &Path, name: &str, take: &str) -> Option<TakeEntry> {
    crate::cache::names::check_cache_name(name).ok()?;
    crate::cache::names::check_cache_name(take).ok()?;
    if take.starts_with('.') {
        return None;
    }
    let dir = takes_dir(out, name).join(take);
    let text = confine::read_text(&dir.join("take.json"), confine::MAX_SMALL_BYTES).ok()?;
    let r: serde_json::Value = serde_json::from_str(&text).ok()?;
    if r["format"] != crate::take::output::TAKE_REPORT_FORMAT || r["cache"] != name {
        return None;
    }
    let mut files: BTreeSet<String> = r["files"]
        .as_array()?
        .iter()
        .filter_map(|o| o["path"].as_str().map(String::from))
        .collect();
    let glb = r["files"]
        .as_array()?
        .iter()
        .find(|o| o["kind"] == "glb")
        .and_then(|o| o["path"].as_str().map(String::from));
    files.insert("take.json".into());
    Some(TakeEntry {
        name: take.to_string(),
        glb,
        frames: r["frames"].as_u64().unwrap_or(0),
        seconds: r["seconds"].as_f64().unwrap_or(0.0),
        files,
    })
}

/// Every take of cache `name`, by name.
pub fn takes(out: &Path, name: &str) -> Vec<TakeEntry> {
    let Ok(entries) = std::fs::read_dir(takes_dir(out, name)) else {
        return Vec::new();
    };
    let mut found: Vec<TakeEntry> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
        .filter_map(|e| take(out, name, e.file_name().to_str()?))
        .collect();
    found.sort_by(|a, b| a.name.cmp(&b.name));
    found
}

/// The path of the known file `file` of take `take` of cache `name`: one its report lists (and
/// inside the take folder).
pub fn known_take_file(out: &Path, name: &str, take_name: &str, file: &str) -> Option<PathBuf> {
    let entry = take(out, name, take_name)?;
    if !entry.files.contains(file) {
        return None;
    }
    confine::resolve_inside(&takes_dir(out, name).join(take_name), Path::new(file)).ok()
}

/// The failed scans of the batch summaries in `out` (every shard's), in scan order.
pub fn batch_failures(out: &Path) -> Vec<FailedScan> {
    let Ok(entries) = std::fs::read_dir(out.join(BATCH_DIR)) else {
        return Vec::new();
    };
    let mut failed: Vec<FailedScan> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("shard-") && n.ends_with(".json"))
        })
        .filter_map(|p| ShardSummary::read(&p).ok())
        .flat_map(|s| s.scans)
        .filter(|r| r.state == ScanState::Failed)
        .map(|r| FailedScan {
            scan: r.scan.display().to_string(),
            stage: r.stage.unwrap_or_default(),
            reason: r.error.unwrap_or_default(),
        })
        .collect();
    failed.sort_by(|a, b| a.scan.cmp(&b.scan));
    failed.dedup();
    failed
}
