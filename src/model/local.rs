//! Local multilinear models (paper §6.2, Eq. 8): one per patch, built from every training
//! instance of the patch rigidly aligned (generalized Procrustes) to the patch mean.
//!
//! What is kept per patch is what the synthesis needs to form, without further decomposition,
//! both slices of the local model:
//!
//! * the mean patch shape `m_i` (model frame), and
//! * the mean-free, aligned local tensor projected onto the kept Tucker ranks,
//!   `P_i = D_i ×₂ (U_id U_idᵀ) ×₃ (U_exp U_expᵀ) = C_i ×₁ U_vertices_i ×₂ U_identities_i ×₃ U_expressions_i`,
//!   indexed by *training identity* and *training expression*.
//!
//! The local expression model of expression `k` (Eq. 10) is then the `3·#Vi × #I` block
//! `P_i[k]`: its coefficients mean "how much of training identity j" in every patch, so the
//! subspace-consistency term (Eq. 16) compares like with like across patches. The local identity
//! model (Eq. 11–12) is `Σ_j u_j P_i[:, j, :]`, `3·#Vi × #E`, whose coefficients mean "how much of
//! expression e" in every patch.

use rayon::prelude::*;

use crate::dataset::Dataset;
use crate::mesh::procrustes::{generalized_procrustes, Motion, ProcrustesError};
use crate::model::buffer::Floats;
use crate::model::patches::PatchLayout;
use crate::model::tucker::{hosvd, Truncation, TuckerError};

/// Rounds of generalized Procrustes per patch.
const GPA_ROUNDS: usize = 8;

/// The local multilinear model of one patch.
#[derive(Clone, Debug)]
pub struct LocalModel {
    /// `m_i`: `3 · #Vi` mean patch shape, xyz interleaved, mm, in the model frame.
    pub mean: Floats,
    /// `P_i`: `#E × #I × 3·#Vi`; block `e` is the column-major `3·#Vi × #I` local expression basis
    /// of expression `e` (element `(f, j, e)` at `(e · #I + j) · 3·#Vi + f`).
    pub tensor: Floats,
    /// Kept identity rank of the local Tucker decomposition.
    pub rank_identity: usize,
    /// Kept expression rank.
    pub rank_expression: usize,
    /// Fraction of the local tensor's energy the kept ranks retain (1 at full rank).
    pub energy: f64,
}

/// Errors of local model training.
#[derive(Debug, thiserror::Error)]
pub enum LocalModelError {
    /// The generalized Procrustes alignment of a patch's instances (Eq. 8) failed.
    #[error("patch {patch}: Procrustes alignment failed: {source}")]
    Align {
        /// Index of the patch in the layout.
        patch: usize,
        /// Why the alignment failed.
        #[source]
        source: ProcrustesError,
    },
    /// The HOSVD of a patch's local tensor failed.
    #[error("patch {patch}: {source}")]
    Tucker {
        /// Index of the patch in the layout.
        patch: usize,
        /// Why the decomposition failed.
        #[source]
        source: TuckerError,
    },
}

impl LocalModel {
    /// Number of features `3 · #Vi`.
    pub fn n_features(&self) -> usize {
        self.mean.len()
    }
    /// The local expression basis of expression `e` (Eq. 10): `3·#Vi × #I`, column-major.
    pub fn expression_block(&self, e: usize, n_identities: usize) -> &[f32] {
        let n = self.n_features() * n_identities;
        &self.tensor[e * n..(e + 1) * n]
    }
}

/// Trains the local model of every patch of `layout` (in parallel over patches).
pub fn train_local_models(ds: &Dataset, layout: &PatchLayout, truncation: Truncation) -> Result<Vec<LocalModel>, LocalModelError> {
    let template = &ds.template.points;
    (0..layout.n_patches())
        .into_par_iter()
        .map(|p| train_patch(ds, template, &layout.patches[p].vertices, p, truncation))
        .collect()
}

fn train_patch(
    ds: &Dataset,
    template: &[[f64; 3]],
    verts: &[u32],
    patch: usize,
    truncation: Truncation,
) -> Result<LocalModel, LocalModelError> {
    let (ni, ne) = (ds.n_identities(), ds.n_expressions());
    let nvp = verts.len();
    let f = 3 * nvp;
    let instances: Vec<Vec<[f64; 3]>> = (0..ni * ne)
        .map(|c| {
            let s = ds.shape(c / ne, c % ne);
            verts
                .iter()
                .map(|&v| {
                    let v = v as usize;
                    [s[3 * v] as f64, s[3 * v + 1] as f64, s[3 * v + 2] as f64]
                })
                .collect()
        })
        .collect();
    let reference: Vec<[f64; 3]> = verts.iter().map(|&v| template[v as usize]).collect();
    let gpa = generalized_procrustes(&instances, &reference, None, Motion::Rigid, GPA_ROUNDS)
        .map_err(|source| LocalModelError::Align { patch, source })?;
    let mean: Vec<f64> = gpa.mean.iter().flat_map(|p| *p).collect();
    // Aligned, mean-free local tensor D_i in the Tucker layout (identity-major columns).
    let mut data = vec![0f32; f * ni * ne];
    for (c, (x, t)) in instances.iter().zip(&gpa.transforms).enumerate() {
        let dst = &mut data[c * f..(c + 1) * f];
        for (k, p) in x.iter().enumerate() {
            let q = t.apply(*p);
            for a in 0..3 {
                dst[3 * k + a] = (q[a] - mean[3 * k + a]) as f32;
            }
        }
    }
    let tucker = hosvd(&data, f, ni, ne, None, truncation).map_err(|source| LocalModelError::Tucker { patch, source })?;
    let full = tucker.rank_identity() == ni && tucker.rank_expression() == ne;
    let total: f64 = tucker.sv_identity.iter().map(|s| s * s).sum();
    let kept_id: f64 = tucker.sv_identity.iter().take(tucker.rank_identity()).map(|s| s * s).sum();
    let kept_exp: f64 = tucker.sv_expression.iter().take(tucker.rank_expression()).map(|s| s * s).sum();
    let energy = if total > 0.0 {
        (kept_id / total).min(kept_exp / total)
    } else {
        1.0
    };
    // Expression-major P_i. At full rank the projection is the identity: keep the data itself.
    let mut tensor = vec![0f32; f * ni * ne];
    for e in 0..ne {
        if full {
            for j in 0..ni {
                tensor[(e * ni + j) * f..(e * ni + j + 1) * f].copy_from_slice(&data[(j * ne + e) * f..(j * ne + e + 1) * f]);
            }
        } else {
            let m = tucker.reconstruct_expression(e);
            for j in 0..ni {
                for (d, s) in tensor[(e * ni + j) * f..(e * ni + j + 1) * f].iter_mut().zip(m.col_as_slice(j)) {
                    *d = *s as f32;
                }
            }
        }
    }
    Ok(LocalModel {
        mean: Floats::owned(mean.iter().map(|&x| x as f32).collect()),
        tensor: Floats::owned(tensor),
        rank_identity: tucker.rank_identity(),
        rank_expression: tucker.rank_expression(),
        energy,
    })
}
