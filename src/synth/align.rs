//! Bringing a user's neutral into the model frame and results back out:
//! a robust similarity transform over the vertices that barely move in any expression.
//!
//! `synth(move(x)) = move(synth(x))` holds because every result is mapped back with the inverse
//! of the transform estimated on the input.

use crate::mesh::procrustes::{robust_procrustes, Motion, ProcrustesError, RobustAlignment, Similarity};
use crate::model::Model;

/// Weight of vertex `v` in the alignment: `1 / (1 + (motion_v / m₀)²)` with `m₀` the 25th
/// percentile of the model's per-vertex expression motion, so the skull-fixed parts (forehead,
/// nose bridge, temples) dominate and the jaw and lips barely count.
pub fn rigidity_weights(model: &Model) -> Vec<f64> {
    let mut sorted: Vec<f32> = model.vertex_motion.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let m0 = (sorted.get(sorted.len() / 4).copied().unwrap_or(1.0) as f64).max(1e-3);
    model.vertex_motion.iter().map(|&m| 1.0 / (1.0 + (m as f64 / m0).powi(2))).collect()
}

/// The similarity taking `points` (a neutral in the template's topology, any pose, scale and
/// units) onto the model's template, estimated with outlier down-weighting.
pub fn align_to_model(model: &Model, points: &[[f64; 3]]) -> Result<RobustAlignment, ProcrustesError> {
    let w = rigidity_weights(model);
    robust_procrustes(points, &model.template.points, Some(&w), Motion::Similarity, 10)
}

/// Applies `t` to every point.
pub fn transform_points(t: &Similarity, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    points.iter().map(|&p| t.apply(p)).collect()
}
