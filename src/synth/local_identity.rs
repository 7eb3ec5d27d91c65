//! Local identity models (paper §6.2.2, Eq. 11–12), built once per target: per patch, the
//! target's own neutral patch is fitted in the local model's identity mode, and the fitted
//! identity is posed into every expression, giving a basis whose coefficients mean "how much of
//! expression e" in every patch.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rayon::prelude::*;

use crate::mesh::procrustes::{procrustes, Motion, ProcrustesError, Similarity};
use crate::model::Model;
use crate::synth::local_solve::PatchModel;

/// Default weight of the pull of per-patch identity coefficients towards the mean identity
/// (chosen by held-out error with the motion fade on, `docs/results.md`).
pub const DEFAULT_IDENTITY_PRIOR: f64 = 0.3;

/// The target's local identity model of one patch.
#[derive(Clone, Debug)]
pub struct LocalIdentity {
    /// `#I` identity coefficients `u_id_i^t` (Eq. 11).
    pub u: Vec<f64>,
    /// The model for the solve: `mean = m_i + r_i`, `basis[:, e] = P_i[e] u` (Eq. 12); in motion
    /// form `mean = m_i + r_i + P_i[neutral] u`, `basis[:, e] = (P_i[e] − P_i[neutral]) u`.
    pub model: PatchModel,
    /// The rigid motion taking the model frame of this patch onto the target's neutral patch.
    pub frame: Similarity,
    /// RMS of the neutral residual `r_i` the identity mode does not explain (mm).
    pub residual_rms_mm: f64,
    /// The target's neutral patch in the local model's frame (`3 · #Vi`, mm).
    pub local_neutral: Vec<f64>,
}

/// Builds every patch's local identity model from the target's neutral `target` (`#V` points,
/// model frame). With `keep_residual`, the part of the target's neutral patch that no training
/// identity explains (`r_i`) is kept in the patch's rest shape, so the target's own detail is
/// carried into every expression and the neutral is reproduced exactly.
///
/// `motion_form`: the basis holds the fitted identity's *motions* `(P_i[e] − P_i[neutral]) u`
/// (the neutral column is zero) and the rest shape is the target's own neutral patch, so the
/// coefficients mean "how much of expression e's motion" and the basis has no direction that
/// rescales the patch's identity shape (`Σ_e α_e ≠ 1` in the paper's form). Without it: the
/// paper's Eq. 12, basis `P_i[e] u`, rest `m_i` (+ `r_i`).
pub fn local_identity_models(
    model: &Model,
    target: &[[f64; 3]],
    prior: f64,
    keep_residual: bool,
    motion_form: bool,
) -> Result<Vec<LocalIdentity>, ProcrustesError> {
    let ni = model.n_identities();
    let ne = model.n_expressions();
    let neutral = model.info.neutral;
    model
        .layout
        .patches
        .par_iter()
        .zip(&model.local)
        .map(|(patch, local)| {
            let nvp = patch.vertices.len();
            let f = 3 * nvp;
            let mean: Vec<[f64; 3]> = local
                .mean
                .chunks_exact(3)
                .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
                .collect();
            let pts: Vec<[f64; 3]> = patch.vertices.iter().map(|&v| target[v as usize]).collect();
            // Rigidly into the local model's frame.
            let to_local = procrustes(&pts, &mean, None, Motion::Rigid)?;
            let local_pts: Vec<f64> = pts.iter().flat_map(|&p| to_local.apply(p)).collect();
            let block = |e: usize| MatBlock {
                data: local.expression_block(e, ni),
                rows: f,
                cols: ni,
            };
            // Eq. 11: min ‖P[n] u − (t − m)‖² + λ s² ‖u − ū‖².
            let a = block(neutral).to_mat();
            let mut rhs = Mat::<f64>::zeros(f, 1);
            for k in 0..f {
                rhs[(k, 0)] = local_pts[k] - local.mean[k] as f64;
            }
            let mut ata = a.transpose() * &a;
            let mut atb = a.transpose() * &rhs;
            let s2 = (0..ni).map(|c| ata[(c, c)]).sum::<f64>() / ni.max(1) as f64;
            let lam = prior * s2.max(f64::MIN_POSITIVE);
            for c in 0..ni {
                ata[(c, c)] += lam;
                atb[(c, 0)] += lam / ni as f64;
            }
            let u: Vec<f64> = match ata.llt(Side::Lower) {
                Ok(l) => {
                    let x = l.solve(&atb);
                    (0..ni).map(|c| x[(c, 0)]).collect()
                }
                Err(_) => vec![1.0 / ni as f64; ni],
            };
            // Eq. 12: basis column e = P[e] u.
            let mut basis = Mat::<f64>::zeros(f, ne);
            for e in 0..ne {
                let b = local.expression_block(e, ni);
                let col = basis.col_as_slice_mut(e);
                for (j, &w) in u.iter().enumerate() {
                    for (o, x) in col.iter_mut().zip(&b[j * f..(j + 1) * f]) {
                        *o += w * *x as f64;
                    }
                }
            }
            let mut rest: Vec<f64> = local.mean.iter().map(|&x| x as f64).collect();
            let mut acc = 0.0;
            let fitted = basis.col_as_slice(neutral);
            for k in 0..f {
                let r = local_pts[k] - rest[k] - fitted[k];
                acc += r * r;
                if keep_residual {
                    rest[k] += r;
                }
            }
            if motion_form {
                let fitted: Vec<f64> = basis.col_as_slice(neutral).to_vec();
                for e in 0..ne {
                    for (o, x) in basis.col_as_slice_mut(e).iter_mut().zip(&fitted) {
                        *o -= *x;
                    }
                }
                for (o, x) in rest.iter_mut().zip(&fitted) {
                    *o += *x;
                }
            }
            Ok(LocalIdentity {
                u,
                model: PatchModel { mean: rest, basis },
                frame: to_local.inverse(),
                residual_rms_mm: (acc / nvp.max(1) as f64).sqrt(),
                local_neutral: local_pts,
            })
        })
        .collect()
}

/// A column-major f32 block viewed as a matrix.
struct MatBlock<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
}

impl MatBlock<'_> {
    fn to_mat(&self) -> Mat<f64> {
        Mat::from_fn(self.rows, self.cols, |r, c| self.data[c * self.rows + r] as f64)
    }
}

/// The local expression model of expression `e` for every patch (Eq. 10): rest shape `m_i`,
/// basis `P_i[e]` (`3·#Vi × #I`, one column per training identity).
pub fn local_expression_models(model: &Model, e: usize) -> Vec<PatchModel> {
    let ni = model.n_identities();
    model
        .local
        .par_iter()
        .map(|local| {
            let f = local.n_features();
            PatchModel {
                mean: local.mean.iter().map(|&x| x as f64).collect(),
                basis: MatBlock {
                    data: local.expression_block(e, ni),
                    rows: f,
                    cols: ni,
                }
                .to_mat(),
            }
        })
        .collect()
}

/// The local expression model of expression `e` in *motion form*: rest shape the target's own
/// neutral patch (`local_neutrals[i]`, local frame), basis `P_i[e] − P_i[neutral]` — each
/// training identity's motion from its neutral into `e`. Coefficients still mean "how much of
/// training identity j", but the solve matches the coarse motion instead of the training
/// identities' absolute shape, so the target keeps its identity through the sparse step.
pub fn local_expression_motion_models(model: &Model, e: usize, local_neutrals: &[Vec<f64>]) -> Vec<PatchModel> {
    let ni = model.n_identities();
    let n = model.info.neutral;
    model
        .local
        .par_iter()
        .zip(local_neutrals)
        .map(|(local, rest)| {
            let f = local.n_features();
            let (be, bn) = (local.expression_block(e, ni), local.expression_block(n, ni));
            PatchModel {
                mean: rest.clone(),
                basis: Mat::from_fn(f, ni, |r, c| (be[c * f + r] - bn[c * f + r]) as f64),
            }
        })
        .collect()
}
