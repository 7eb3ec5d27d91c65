//! Which of a cache's shapes each take column drives.
//!
//! For each column, in order of preference:
//!
//! 1. a shape of the same name;
//! 2. Live Link Face's capitalised ARKit name with its first letter lowered (`EyeBlinkLeft` →
//!    `eyeBlinkLeft`), when the cache has that shape;
//! 3. an ARKit name (as written or so lowered) onto an ICT-named cache, by the name map of
//!    [`crate::cache::arkit`]: `eyeBlinkLeft` drives `eyeBlink_L`; ARKit's bilateral
//!    `browInnerUp` and `cheekPuff` drive both ICT halves with the same weight (the ARKit shape
//!    is the sum of the halves' deltas, so that is the ARKit shape at that weight).
//!
//! A column matching nothing is reported as unknown, never guessed; a shape no column drives
//! stays at weight 0 and is reported. Two columns driving the same shape are refused.

use crate::cache::arkit::{to_arkit, ARKIT_52};

/// The columns → shapes map of a take onto a cache.
#[derive(Clone, Debug, PartialEq)]
pub struct Mapping {
    /// Per take column, the cache shapes (indices) it drives (empty: unknown).
    pub drives: Vec<Vec<usize>>,
    /// Take columns that drive nothing, as named in the take.
    pub unknown: Vec<String>,
    /// Cache shapes no column drives (names), in cache order.
    pub undriven: Vec<String>,
}

impl Mapping {
    /// The cache's `#S` shape weights of one take frame (`row`: one weight per column).
    pub fn shape_weights(&self, row: &[f32], n_shapes: usize) -> Vec<f32> {
        let mut w = vec![0.0f32; n_shapes];
        for (c, shapes) in self.drives.iter().enumerate() {
            for &s in shapes {
                w[s] = row[c];
            }
        }
        w
    }
}

/// `name` with its first letter lowered.
fn lower_first(name: &str) -> String {
    let mut c = name.chars();
    match c.next() {
        Some(f) => f.to_lowercase().chain(c).collect(),
        None => String::new(),
    }
}

/// Maps `columns` onto `shapes` (the cache's shape names). Errors when two columns drive the
/// same shape: `(first column, second column, shape)`.
pub fn map_columns(columns: &[String], shapes: &[String]) -> Result<Mapping, (String, String, String)> {
    let arkit = to_arkit(shapes).ok().map(|(a, _)| a);
    let mut drives = Vec::with_capacity(columns.len());
    let mut driver: Vec<Option<usize>> = vec![None; shapes.len()];
    let mut unknown = Vec::new();
    for (c, col) in columns.iter().enumerate() {
        let lowered = lower_first(col);
        let by_name = [col.as_str(), lowered.as_str()]
            .into_iter()
            .find_map(|n| shapes.iter().position(|s| s == n))
            .map(|s| vec![s]);
        let by_arkit = || {
            let name = [col.as_str(), lowered.as_str()].into_iter().find(|n| ARKIT_52.contains(n))?;
            let a = arkit.as_ref()?.iter().find(|a| a.name == name)?;
            Some(a.sources.clone())
        };
        let targets = by_name.or_else(by_arkit).unwrap_or_default();
        if targets.is_empty() {
            unknown.push(col.clone());
        }
        for &s in &targets {
            if let Some(first) = driver[s] {
                return Err((columns[first].clone(), col.clone(), shapes[s].clone()));
            }
            driver[s] = Some(c);
        }
        drives.push(targets);
    }
    let undriven = shapes
        .iter()
        .zip(&driver)
        .filter(|(_, d)| d.is_none())
        .map(|(s, _)| s.clone())
        .collect();
    Ok(Mapping { drives, unknown, undriven })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn live_link_columns_drive_ict_and_arkit_caches() {
        let cols = names(&["EyeBlinkLeft", "CheekPuff", "JawOpen", "TongueOut", "mystery"]);
        let ict = names(&["eyeBlink_L", "cheekPuff_L", "cheekPuff_R", "jawOpen", "browDown_L"]);
        let m = map_columns(&cols, &ict).unwrap();
        assert_eq!(m.drives, [vec![0], vec![1, 2], vec![3], vec![], vec![]]);
        assert_eq!(m.unknown, ["TongueOut", "mystery"]);
        assert_eq!(m.undriven, ["browDown_L"]);
        assert_eq!(m.shape_weights(&[0.5, 0.25, 1.0, 0.9, 0.9], 5), [0.5, 0.25, 0.25, 1.0, 0.0]);

        let apple = names(&["eyeBlinkLeft", "cheekPuff", "jawOpen"]);
        let m = map_columns(&cols, &apple).unwrap();
        assert_eq!(m.drives, [vec![0], vec![1], vec![2], vec![], vec![]]);
        assert!(m.undriven.is_empty());
    }

    #[test]
    fn two_columns_for_one_shape_are_refused() {
        let e = map_columns(&names(&["jawOpen", "JawOpen"]), &names(&["jawOpen"])).unwrap_err();
        assert_eq!(e, ("jawOpen".into(), "JawOpen".into(), "jawOpen".into()));
    }
}
