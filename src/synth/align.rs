//! Bringing a user's neutral into the model frame and results back out:
//! a robust alignment over the vertices that barely move in any expression ([`crate::model::frame`]).
//!
//! `synth(move(x)) = move(synth(x))` holds because every result is mapped back with the inverse
//! of the transform estimated on the input.

use crate::mesh::procrustes::{ProcrustesError, RobustAlignment, Similarity};
use crate::model::Model;

/// The model's alignment weights ([`crate::model::frame::rigidity_weights`] of its per-vertex
/// expression motion).
pub fn rigidity_weights(model: &Model) -> Vec<f64> {
    crate::model::frame::rigidity_weights(&model.vertex_motion)
}

/// The transform taking `points` (a neutral in the template's topology, any pose, scale and
/// units) onto the model's template: robust, rigid near the template's size, a similarity far
/// from it ([`crate::model::frame::align_onto_template`]) — the frame the training identities
/// were brought into.
pub fn align_to_model(model: &Model, points: &[[f64; 3]]) -> Result<RobustAlignment, ProcrustesError> {
    crate::model::frame::align_onto_template(points, &model.template.points, &rigidity_weights(model))
}

/// Applies `t` to every point.
pub fn transform_points(t: &Similarity, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    points.iter().map(|&p| t.apply(p)).collect()
}
