//! A take as a USD layer over the cache's stage: `<take>.usda` sublayers the cache's USD file
//! (by a path relative to the take's folder) and overrides the SkelAnimation's
//! `blendShapeWeights` with the take's time samples. Time samples of a stronger layer replace
//! the weaker layer's, so the composed stage plays the take; the rig itself is not copied.
//!
//! The layer's own metadata is the stage's: `defaultPrim`, `metersPerUnit` and `upAxis` (the
//! cache's), `timeCodesPerSecond = framesPerSecond = fps`, `startTimeCode = 0`,
//! `endTimeCode = duration · fps`; frame `k` is at time code `t_k · fps`. The weights are in the
//! cache's `blendShapes` order, which is the manifest's expression order.

use std::io::{self, Write};
use std::path::Path;

use crate::atomic;
use crate::cache::formats::usda::usd_string;

/// What the layer needs to know about the cache's stage.
#[derive(Clone, Debug)]
pub struct UsdTarget<'a> {
    /// The cache's name (customLayerData).
    pub cache: &'a str,
    /// The sublayer's asset path, relative to the take's folder (`/`-separated).
    pub sublayer: &'a str,
    /// The SkelRoot prim path (the defaultPrim), e.g. `/anna`.
    pub root: &'a str,
    /// The SkelAnimation prim path, e.g. `/anna/Anim`.
    pub animation: &'a str,
    /// Metres per stage unit.
    pub meters_per_unit: f64,
}

/// The time code of `t` seconds at `fps`, to a millionth of a frame (so that a frame's time
/// code is the integer it is, not that integer's rounding noise).
pub fn time_code(t: f64, fps: f64) -> f64 {
    (t * fps * 1e6).round() / 1e6
}

/// A USD asset path literal: `@path@`, or `@@@path@@@` when the path holds an `@`.
fn asset_path(p: &str) -> String {
    if p.contains('@') {
        format!("@@@{p}@@@")
    } else {
        format!("@{p}@")
    }
}

/// Writes the take layer to `path` (atomically): `times` in seconds, `weights` one row of the
/// cache's shape weights per frame, `take` the take's name.
pub fn write_take_layer(path: &Path, target: &UsdTarget<'_>, take: &str, fps: f64, times: &[f64], weights: &[Vec<f32>]) -> io::Result<()> {
    let prims: Vec<&str> = target.animation.trim_start_matches('/').split('/').collect();
    let root = target.root.trim_start_matches('/');
    if prims.len() < 2 || prims[0] != root || prims.iter().any(|p| p.is_empty()) {
        return Err(io::Error::other(format!(
            "the cache's animation prim {} is not under its root {}",
            target.animation, target.root
        )));
    }
    atomic::write_with(path, |w| {
        writeln!(w, "#usda 1.0")?;
        writeln!(w, "(")?;
        writeln!(w, "    customLayerData = {{")?;
        writeln!(
            w,
            "        string generator = {}",
            usd_string(&format!("rigsynth {}", env!("CARGO_PKG_VERSION")))
        )?;
        writeln!(w, "        string rigsynthCache = {}", usd_string(target.cache))?;
        writeln!(w, "        string rigsynthTake = {}", usd_string(take))?;
        writeln!(w, "    }}")?;
        writeln!(w, "    defaultPrim = {}", usd_string(root))?;
        writeln!(
            w,
            "    doc = \"A take over a rigsynth rig: the SkelAnimation's blend shape weights over time.\""
        )?;
        writeln!(w, "    endTimeCode = {:?}", time_code(times.last().copied().unwrap_or(0.0), fps))?;
        writeln!(w, "    framesPerSecond = {fps:?}")?;
        writeln!(w, "    metersPerUnit = {:?}", target.meters_per_unit)?;
        writeln!(w, "    startTimeCode = 0")?;
        writeln!(w, "    subLayers = [")?;
        writeln!(w, "        {}", asset_path(target.sublayer))?;
        writeln!(w, "    ]")?;
        writeln!(w, "    timeCodesPerSecond = {fps:?}")?;
        writeln!(w, "    upAxis = \"Y\"")?;
        writeln!(w, ")")?;
        for (depth, prim) in prims.iter().enumerate() {
            let ind = "    ".repeat(depth);
            if depth == 0 {
                writeln!(w)?;
            }
            writeln!(w, "{ind}over {}", usd_string(prim))?;
            writeln!(w, "{ind}{{")?;
        }
        let ind = "    ".repeat(prims.len());
        writeln!(w, "{ind}float[] blendShapeWeights.timeSamples = {{")?;
        for (t, row) in times.iter().zip(weights) {
            write!(w, "{ind}    {:?}: [", time_code(*t, fps))?;
            for (j, x) in row.iter().enumerate() {
                if j > 0 {
                    w.write_all(b", ")?;
                }
                write!(w, "{x:?}")?;
            }
            writeln!(w, "],")?;
        }
        writeln!(w, "{ind}}}")?;
        for depth in (0..prims.len()).rev() {
            writeln!(w, "{}}}", "    ".repeat(depth))?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layer_overrides_the_animation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.usda");
        let target = UsdTarget {
            cache: "anna",
            sublayer: "../../anna/anna.usdc",
            root: "/anna",
            animation: "/anna/Anim",
            meters_per_unit: 0.001,
        };
        write_take_layer(&path, &target, "t", 30.0, &[0.0, 0.5], &[vec![0.0, 1.0], vec![0.5, 0.25]]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("@../../anna/anna.usdc@"));
        assert!(text.contains("over \"anna\"\n{\n    over \"Anim\"\n    {\n"));
        assert!(text.contains("            0.0: [0.0, 1.0],\n            15.0: [0.5, 0.25],\n"));
        assert!(text.contains("endTimeCode = 15.0"));
        let bad = UsdTarget {
            animation: "/bob/Anim",
            ..target
        };
        assert!(write_take_layer(&path, &bad, "t", 30.0, &[0.0], &[vec![0.0]]).is_err());
    }
}
