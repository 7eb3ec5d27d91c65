//! The sparse sample (marker) set (paper §6.1.0.3): ~163 vertices over the moving face where the
//! coarse global-model motion is sampled, denser where the face moves most (mouth, eyes).

use crate::mesh::{norm, sub};

/// Default number of markers (the paper's mocap-inspired layout has 163).
pub const DEFAULT_MARKER_COUNT: usize = 163;
/// Floor of the motion weight, so that still regions still get a few markers.
const MOTION_FLOOR: f64 = 0.1;

/// Motion-weighted farthest-point sampling: repeatedly takes the candidate maximising
/// `distance to the chosen set × (MOTION_FLOOR + motion / max motion)`, starting from the most
/// moving vertex. Deterministic.
///
/// `points`: `#V` template points (mm); `motion`: `#V` per-vertex expression motion (mm);
/// `candidates`: the vertices that may be chosen (e.g. the face region), or all.
pub fn choose_markers(points: &[[f64; 3]], motion: &[f64], candidates: Option<&[u32]>, count: usize) -> Vec<u32> {
    let cand: Vec<usize> = match candidates {
        Some(c) => c.iter().map(|&v| v as usize).filter(|&v| v < points.len()).collect(),
        None => (0..points.len()).collect(),
    };
    if cand.is_empty() || count == 0 {
        return Vec::new();
    }
    let max_motion = cand.iter().map(|&v| motion[v]).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let weight: Vec<f64> = cand.iter().map(|&v| MOTION_FLOOR + motion[v] / max_motion).collect();
    let mut dist = vec![f64::INFINITY; cand.len()];
    let mut chosen = Vec::with_capacity(count.min(cand.len()));
    let mut next = (0..cand.len())
        .max_by(|&a, &b| weight[a].total_cmp(&weight[b]).then(b.cmp(&a)))
        .unwrap();
    while chosen.len() < count.min(cand.len()) {
        chosen.push(cand[next] as u32);
        let p = points[cand[next]];
        let mut best = (f64::NEG_INFINITY, 0usize);
        for (k, &v) in cand.iter().enumerate() {
            dist[k] = dist[k].min(norm(sub(points[v], p)));
            let score = dist[k] * weight[k];
            if score > best.0 {
                best = (score, k);
            }
        }
        if best.0 <= 0.0 {
            break; // every remaining candidate coincides with a chosen one
        }
        next = best.1;
    }
    chosen.sort_unstable();
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn denser_where_it_moves_and_deterministic() {
        let n = 50;
        let points: Vec<[f64; 3]> = (0..n * n).map(|k| [(k % n) as f64, (k / n) as f64, 0.0]).collect();
        let motion: Vec<f64> = points.iter().map(|p| if p[0] < 10.0 { 5.0 } else { 0.1 }).collect();
        let m = choose_markers(&points, &motion, None, 60);
        assert_eq!(m.len(), 60);
        let mut dedup = m.clone();
        dedup.dedup();
        assert_eq!(dedup.len(), 60);
        let left = m.iter().filter(|&&v| points[v as usize][0] < 10.0).count();
        // The moving fifth of the area gets far more than a fifth of the markers.
        assert!(left > 24, "{left}");
        assert_eq!(m, choose_markers(&points, &motion, None, 60));
        let only: Vec<u32> = (0..100).collect();
        assert!(choose_markers(&points, &motion, Some(&only), 10).iter().all(|v| *v < 100));
    }
}
