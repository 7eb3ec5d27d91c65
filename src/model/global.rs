//! The global multilinear model (paper §6.1, Eq. 3): a Tucker decomposition of the whole-face
//! data tensor `#V·3 × #identities × #expressions`, mean-centred.

use crate::dataset::Dataset;
use crate::model::tucker::{hosvd, Truncation, Tucker, TuckerError};
use rayon::prelude::*;

/// `shape ≈ mean + W ×₂ u_id ×₃ u_exp` over the whole mesh.
#[derive(Clone, Debug)]
pub struct GlobalModel {
    /// `3 · #V` grand mean over all training shapes (mm, xyz interleaved).
    pub mean: Vec<f64>,
    /// The decomposition of the mean-free tensor (features = `3 · #V`).
    pub tucker: Tucker,
}

impl GlobalModel {
    /// Eq. 3: HOSVD of the dataset's full tensor after removing the grand mean.
    pub fn train(ds: &Dataset, truncation: Truncation) -> Result<GlobalModel, TuckerError> {
        GlobalModel::from_shapes(&ds.shapes, ds.n_vertices(), ds.n_identities(), ds.n_expressions(), truncation)
    }

    /// [`GlobalModel::train`] on a raw tensor: `shapes` holds `n_identities × n_expressions`
    /// shapes of `3 · n_vertices` values (identity-major, as [`Dataset::shapes`]).
    pub fn from_shapes(
        shapes: &[f32],
        n_vertices: usize,
        n_identities: usize,
        n_expressions: usize,
        truncation: Truncation,
    ) -> Result<GlobalModel, TuckerError> {
        let f = 3 * n_vertices;
        let count = n_identities * n_expressions;
        // Per feature, the sum over the shapes in their order; chunks of features in parallel.
        let mut mean = vec![0.0f64; f];
        let shapes_used = count.min(shapes.len() / f.max(1));
        let inv = 1.0 / count.max(1) as f64;
        const CHUNK: usize = 4096;
        mean.par_chunks_mut(CHUNK).enumerate().for_each(|(k, m)| {
            let (r0, len) = (k * CHUNK, m.len());
            for c in 0..shapes_used {
                for (m, x) in m.iter_mut().zip(&shapes[c * f + r0..c * f + r0 + len]) {
                    *m += *x as f64;
                }
            }
            m.iter_mut().for_each(|m| *m *= inv);
        });
        let tucker = hosvd(shapes, f, n_identities, n_expressions, Some(&mean), truncation)?;
        Ok(GlobalModel { mean, tucker })
    }

    /// Eq. 6: the shape `mean + W ×₂ u_id ×₃ u_exp` (`3 · #V` values, mm).
    pub fn pose(&self, u_id: &[f64], u_exp: &[f64]) -> Vec<f64> {
        let mut s = self.tucker.pose(u_id, u_exp);
        for (x, m) in s.iter_mut().zip(&self.mean) {
            *x += m;
        }
        s
    }

    /// The shape the model gives training identity `i` in training expression `e`.
    pub fn training_shape(&self, i: usize, e: usize) -> Vec<f64> {
        self.pose(&self.tucker.identity_row(i), &self.tucker.expression_row(e))
    }
}
