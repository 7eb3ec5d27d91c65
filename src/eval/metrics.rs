//! Error metrics of a synthesized shape against the ground truth (paper §7.3).

use crate::mesh::normals::{face_normals_for, vertex_normals_for};
use crate::mesh::triangulate::triangulate;
use crate::mesh::{cross, dot, norm, sub, Mesh};

/// Errors of one shape.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShapeErrors {
    /// Mean Euclidean vertex distance (mm) over the evaluated vertices.
    pub position_error_mm: f64,
    /// Mean angle between vertex normals (degrees) over the evaluated vertices.
    pub normal_error_deg: f64,
    /// Triangles whose normal is turned more than 90° from the ground truth's.
    pub flipped_triangles: usize,
    /// Of those, the ones also turned more than 90° from the input neutral's: folds the method
    /// introduced (a triangle the ground truth itself folds, e.g. in a closing lid, and the
    /// result leaves unfolded is not one). Only set by [`Evaluator::errors_with_neutral`].
    pub introduced_flips: usize,
}

/// Precomputed topology for repeated evaluation.
pub struct Evaluator<'m> {
    mesh: &'m Mesh,
    triangles: Vec<[u32; 3]>,
    vertices: Vec<u32>,
}

impl<'m> Evaluator<'m> {
    /// `mesh`: the topology; `vertices`: the evaluated vertices (all when empty).
    pub fn new(mesh: &'m Mesh, vertices: &[u32]) -> Evaluator<'m> {
        let vertices = if vertices.is_empty() {
            (0..mesh.n_vertices() as u32).collect()
        } else {
            vertices.to_vec()
        };
        Evaluator {
            mesh,
            triangles: triangulate(mesh),
            vertices,
        }
    }

    /// Errors of `result` against `truth` (both `#V` points, same units, mm for the report).
    pub fn errors(&self, result: &[[f64; 3]], truth: &[[f64; 3]]) -> ShapeErrors {
        let n = self.vertices.len().max(1) as f64;
        let position = self
            .vertices
            .iter()
            .map(|&v| norm(sub(result[v as usize], truth[v as usize])))
            .sum::<f64>()
            / n;
        let nr = vertex_normals_for(self.mesh, result);
        let nt = vertex_normals_for(self.mesh, truth);
        let normal = self
            .vertices
            .iter()
            .map(|&v| angle_deg(nr[v as usize], nt[v as usize]))
            .sum::<f64>()
            / n;
        let flipped = self
            .triangles
            .iter()
            .filter(|t| {
                let tri = |p: &[[f64; 3]]| cross(sub(p[t[1] as usize], p[t[0] as usize]), sub(p[t[2] as usize], p[t[0] as usize]));
                dot(tri(result), tri(truth)) < 0.0
            })
            .count();
        ShapeErrors {
            position_error_mm: position,
            normal_error_deg: normal,
            flipped_triangles: flipped,
            introduced_flips: 0,
        }
    }

    /// [`Evaluator::errors`] plus the flips introduced against the input `neutral` (`#V`).
    pub fn errors_with_neutral(&self, result: &[[f64; 3]], truth: &[[f64; 3]], neutral: &[[f64; 3]]) -> ShapeErrors {
        let tri = |p: &[[f64; 3]], t: &[u32; 3]| cross(sub(p[t[1] as usize], p[t[0] as usize]), sub(p[t[2] as usize], p[t[0] as usize]));
        let introduced = self
            .triangles
            .iter()
            .filter(|t| {
                let r = tri(result, t);
                dot(r, tri(truth, t)) < 0.0 && dot(r, tri(neutral, t)) < 0.0
            })
            .count();
        ShapeErrors {
            introduced_flips: introduced,
            ..self.errors(result, truth)
        }
    }

    /// Triangles of `result` turned more than 90° from those of `reference` (e.g. the neutral):
    /// a flip test that needs no ground truth.
    pub fn flipped_against(&self, result: &[[f64; 3]], reference: &[[f64; 3]]) -> usize {
        self.errors(result, reference).flipped_triangles
    }
}

pub use crate::mesh::normals::angle_deg;

/// Unit normals per polygon of `points` in the topology of `mesh` (re-exported for callers).
pub fn polygon_normals(mesh: &Mesh, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    face_normals_for(mesh, points)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 × 2-cell grid (unit cells) with vertex `v` moved by `dx` along x.
    fn grid(v: usize, dx: f64) -> (Mesh, Vec<[f64; 3]>) {
        let mesh = Mesh::quad_grid(2);
        let mut p = mesh.points.clone();
        p[v][0] += dx;
        (mesh, p)
    }

    #[test]
    fn a_fold_only_the_truth_has_is_flipped_but_not_introduced() {
        let (mesh, neutral) = grid(4, 0.0);
        let ev = Evaluator::new(&mesh, &[]);
        // The centre vertex dragged across a neighbour folds the triangles around it.
        let (_, folded) = grid(4, 1.8);
        let truth_folds = ev.errors_with_neutral(&neutral, &folded, &neutral);
        assert!(truth_folds.flipped_triangles > 0);
        assert_eq!(truth_folds.introduced_flips, 0);
        let result_folds = ev.errors_with_neutral(&folded, &neutral, &neutral);
        assert_eq!(result_folds.introduced_flips, result_folds.flipped_triangles);
        assert!(result_folds.introduced_flips > 0);
    }
}
