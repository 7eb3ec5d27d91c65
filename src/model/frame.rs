//! The model frame: every training identity and every new neutral is brought onto the template
//! by the same robust alignment over the vertices that barely move, so that what the model
//! learns about a face (and what the regional regression reads off a neutral) is its shape, not
//! where the scanner put it.
//!
//! The alignment is rigid: a face's size is part of its identity (a larger head moves its jaw
//! further), and a similarity would normalise it away. A face far from the template's size
//! (more than [`MAX_RIGID_SCALE`]× larger or smaller) is in other units: when a unit factor
//! ([`UNIT_FACTORS`]: metres, centimetres, inches, feet … to mm) brings it within that band the
//! factor is applied exactly and the rest is rigid; only a scale no unit explains is estimated
//! (a similarity), losing the face's own size.

use crate::dataset::Dataset;
use crate::mesh::procrustes::{robust_procrustes, Motion, ProcrustesError, RobustAlignment};
use rayon::prelude::*;

/// Beyond this scale ratio to the template the face is taken to be in other units.
pub const MAX_RIGID_SCALE: f64 = 1.5;

/// Factors from the units scanners write to the template's (mm): m, dm, cm, mm, µm-ish and
/// inches, feet, and their inverses.
pub const UNIT_FACTORS: [f64; 11] = [1000.0, 100.0, 10.0, 0.1, 0.01, 0.001, 25.4, 304.8, 1.0 / 25.4, 1.0 / 304.8, 2.54];

/// Weight of vertex `v` in the alignment: `1 / (1 + (motion_v / m₀)²)` with `m₀` the 25th
/// percentile of the per-vertex expression motion (`#V` values, mm), so the skull-fixed parts
/// (forehead, nose bridge, temples) dominate and the jaw and lips barely count.
pub fn rigidity_weights(motion: &[f32]) -> Vec<f64> {
    let mut sorted: Vec<f32> = motion.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let m0 = (sorted.get(sorted.len() / 4).copied().unwrap_or(1.0) as f64).max(1e-3);
    motion.iter().map(|&m| 1.0 / (1.0 + (m as f64 / m0).powi(2))).collect()
}

/// The transform taking `points` (`#V`, any pose and units) onto `template` (`#V`, mm):
/// robust similarity, replaced by the robust rigid alignment when the similarity's scale is
/// within [`MAX_RIGID_SCALE`] of 1.
pub fn align_onto_template(points: &[[f64; 3]], template: &[[f64; 3]], weights: &[f64]) -> Result<RobustAlignment, ProcrustesError> {
    let similar = robust_procrustes(points, template, Some(weights), Motion::Similarity, 10)?;
    let s = similar.transform.scale;
    let within = |x: f64| (1.0 / MAX_RIGID_SCALE..=MAX_RIGID_SCALE).contains(&x);
    if within(s) {
        return robust_procrustes(points, template, Some(weights), Motion::Rigid, 10);
    }
    let unit = UNIT_FACTORS
        .iter()
        .copied()
        .filter(|&f| within(s / f))
        .min_by(|a, b| (s / a).ln().abs().total_cmp(&(s / b).ln().abs()));
    match unit {
        Some(f) => {
            let scaled: Vec<[f64; 3]> = points.iter().map(|p| [p[0] * f, p[1] * f, p[2] * f]).collect();
            let mut rigid = robust_procrustes(&scaled, template, Some(weights), Motion::Rigid, 10)?;
            rigid.transform.scale = f;
            Ok(rigid)
        }
        None => Ok(similar),
    }
}

/// Moves every identity of `ds` (all its expressions with it) by the alignment of its neutral
/// onto the template ([`align_onto_template`], weights from `motion`, `#V` mm). Identities
/// whose alignment fails (degenerate neutral) are left as they are. Returns the RMS distance,
/// per identity, its neutral moved (mm).
pub fn align_identities(ds: &mut Dataset, motion: &[f32]) -> Vec<f64> {
    let weights = rigidity_weights(motion);
    let nv = ds.n_vertices();
    let ne = ds.n_expressions();
    let template = ds.template.points.clone();
    let neutral_e = ds.neutral;
    // The identities are independent: in parallel, each on its own `#E · 3#V` slice.
    ds.shapes
        .par_chunks_mut((ne * 3 * nv).max(1))
        .map(|shapes| {
            let neutral: Vec<[f64; 3]> = {
                let s = &shapes[neutral_e * 3 * nv..(neutral_e + 1) * 3 * nv];
                (0..nv)
                    .map(|v| [s[3 * v] as f64, s[3 * v + 1] as f64, s[3 * v + 2] as f64])
                    .collect()
            };
            let Ok(a) = align_onto_template(&neutral, &template, &weights) else {
                return 0.0;
            };
            let t = a.transform;
            let mut sq = 0.0;
            for e in 0..ne {
                let o = e * 3 * nv;
                for v in 0..nv {
                    let p = [shapes[o + 3 * v] as f64, shapes[o + 3 * v + 1] as f64, shapes[o + 3 * v + 2] as f64];
                    let q = t.apply(p);
                    if e == neutral_e {
                        sq += (0..3).map(|k| (q[k] - p[k]).powi(2)).sum::<f64>();
                    }
                    for k in 0..3 {
                        shapes[o + 3 * v + k] = q[k] as f32;
                    }
                }
            }
            (sq / nv.max(1) as f64).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::procrustes::{axis_angle, Similarity};

    fn cloud() -> Vec<[f64; 3]> {
        (0..60)
            .map(|i| {
                let t = i as f64 * 0.37;
                [40.0 * t.sin(), 30.0 * (1.3 * t).cos(), 20.0 * (0.7 * t).sin() + 0.5 * t]
            })
            .collect()
    }

    #[test]
    fn size_is_kept_near_the_template_and_units_are_undone_far_from_it() {
        let template = cloud();
        let w = vec![1.0; template.len()];
        for (scale, expect_rigid) in [(1.2, true), (0.8, true), (4.0, false), (0.02, false)] {
            let m = Similarity {
                scale,
                rotation: axis_angle([0.2, 1.0, 0.1], 0.7),
                translation: [5.0, -3.0, 40.0],
            };
            let moved: Vec<[f64; 3]> = template.iter().map(|&p| m.apply(p)).collect();
            let a = align_onto_template(&moved, &template, &w).unwrap();
            if expect_rigid {
                assert!((a.transform.scale - 1.0).abs() < 1e-12, "scale {scale}: rigid expected");
            } else {
                assert!(
                    (a.transform.scale * scale - 1.0).abs() < 1e-6,
                    "scale {scale}: similarity expected, got {}",
                    a.transform.scale
                );
            }
        }
        // A face 1.2× the template's size written in cm comes back 1.2× the template's size.
        let m = Similarity {
            scale: 0.12,
            rotation: axis_angle([1.0, 0.2, 0.0], -1.1),
            translation: [1.0, 2.0, 3.0],
        };
        let moved: Vec<[f64; 3]> = template.iter().map(|&p| m.apply(p)).collect();
        let a = align_onto_template(&moved, &template, &w).unwrap();
        assert_eq!(a.transform.scale, 10.0);
    }
}
