//! Global model fitting and posing (paper §6.1.0.1–2, Eq. 4–6).

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rayon::prelude::*;

use crate::model::global::GlobalModel;
use crate::model::Model;

/// Default weight of the identity prior in the global fit (chosen by held-out error, see
/// `docs/results.md`).
pub const DEFAULT_GLOBAL_PRIOR: f64 = 30.0;

/// The target's identity in the global model.
#[derive(Clone, Debug)]
pub struct GlobalFit {
    /// `r_id` identity coefficients `u_id^t`.
    pub u_identity: Vec<f64>,
    /// RMS distance between the target neutral and the fitted model neutral (mm).
    pub rms_residual_mm: f64,
    /// `W ×₂ u_id^t`: the `3#V × r_exp` matrix mapping expression coefficients to this
    /// identity's shape (minus the mean), built once per target so that posing an expression
    /// is one matrix–vector product.
    pub identity_core: Mat<f64>,
}

/// Errors of the fit.
#[derive(Debug, thiserror::Error)]
pub enum GlobalFitError {
    /// The target neutral's vertex count differs from the model's `#V`.
    #[error("the neutral has {got} vertices, the model {want}")]
    VertexCount {
        /// Vertices of the target neutral.
        got: usize,
        /// Vertices `#V` of the model.
        want: usize,
    },
    /// The regularised normal equations `AᵀA + λ s² I` of Eq. 4 are not positive definite (e.g.
    /// a zero prior with a rank-deficient `A`, or a non-finite target).
    #[error("the global fit's normal equations are singular")]
    Singular,
}

/// Eq. 4 with a prior: `u = argmin ‖A u + μ − t‖² + λ · s² · ‖u − ū‖²`, where
/// `A = W ×₃ u_exp^neutral` (`3#V × r_id`), `μ` the model mean, `ū` the mean training identity
/// row of `U_id`, and `s² = tr(AᵀA) / r_id` makes `λ` (`prior`) dimensionless.
///
/// A new person lies outside the training span; the prior keeps the fit from chasing the part
/// of the neutral no training identity explains (which would distort every posed expression).
pub fn fit_identity(model: &Model, target: &[[f64; 3]], prior: f64) -> Result<GlobalFit, GlobalFitError> {
    fit_identity_in(&model.global, model.info.neutral, target, prior)
}

/// [`fit_identity`] in a global model alone (`neutral`: the index of the neutral expression).
pub fn fit_identity_in(global: &GlobalModel, neutral: usize, target: &[[f64; 3]], prior: f64) -> Result<GlobalFit, GlobalFitError> {
    let nv = global.mean.len() / 3;
    if target.len() != nv {
        return Err(GlobalFitError::VertexCount {
            got: target.len(),
            want: nv,
        });
    }
    let t = &global.tucker;
    let a = t.contract_expression(&t.expression_row(neutral));
    let r = t.rank_identity();
    let ni = t.u_identity.nrows();
    let u_bar: Vec<f64> = (0..r)
        .map(|c| (0..ni).map(|i| t.u_identity[(i, c)]).sum::<f64>() / ni as f64)
        .collect();
    let mut rhs = Mat::<f64>::zeros(3 * nv, 1);
    for v in 0..nv {
        for k in 0..3 {
            rhs[(3 * v + k, 0)] = target[v][k] - global.mean[3 * v + k];
        }
    }
    let mut ata = a.transpose() * &a;
    let mut atb = a.transpose() * &rhs;
    let s2 = (0..r).map(|c| ata[(c, c)]).sum::<f64>() / r.max(1) as f64;
    for c in 0..r {
        ata[(c, c)] += prior * s2;
        atb[(c, 0)] += prior * s2 * u_bar[c];
    }
    let llt = ata.llt(Side::Lower).map_err(|_| GlobalFitError::Singular)?;
    let u = llt.solve(&atb);
    let u_identity: Vec<f64> = (0..r).map(|c| u[(c, 0)]).collect();
    let identity_core = identity_core(global, &u_identity);
    let fitted = pose_with(global, &identity_core, neutral);
    let mut acc = 0.0;
    for v in 0..nv {
        for k in 0..3 {
            acc += (fitted[3 * v + k] - target[v][k]).powi(2);
        }
    }
    Ok(GlobalFit {
        u_identity,
        rms_residual_mm: (acc / nv as f64).sqrt(),
        identity_core,
    })
}

/// `Σ_a u_a W[a]`: the core contracted with the identity coefficients (`3#V × r_exp`).
fn identity_core(global: &GlobalModel, u: &[f64]) -> Mat<f64> {
    let t = &global.tucker;
    let (f, r_exp) = (t.n_features, t.rank_expression());
    // Column by column (in parallel): each column is summed over the identity coefficients while
    // it stays in cache, in the same order as a pass per coefficient would (same bits).
    let cols: Vec<Vec<f64>> = (0..r_exp)
        .into_par_iter()
        .map(|b| {
            let mut col = vec![0.0f64; f];
            for (a, &w) in u.iter().enumerate() {
                let block = &t.core_slice(a)[b * f..(b + 1) * f];
                for (o, x) in col.iter_mut().zip(block) {
                    *o += w * *x as f64;
                }
            }
            col
        })
        .collect();
    let mut out = Mat::<f64>::zeros(f, r_exp);
    for (b, col) in cols.iter().enumerate() {
        out.col_as_slice_mut(b).copy_from_slice(col);
    }
    out
}

/// `mean + (W ×₂ u) · u_exp^e`, `3#V` values.
fn pose_with(global: &GlobalModel, identity_core: &Mat<f64>, e: usize) -> Vec<f64> {
    let u_exp = global.tucker.expression_row(e);
    let mut s = global.mean.clone();
    for (b, &w) in u_exp.iter().enumerate() {
        for (o, x) in s.iter_mut().zip(identity_core.col_as_slice(b)) {
            *o += w * x;
        }
    }
    s
}

/// Eq. 6: the global model's shape of the fitted identity in expression `e`, as `#V` points.
pub fn pose_expression(model: &Model, fit: &GlobalFit, e: usize) -> Vec<[f64; 3]> {
    pose_expression_in(&model.global, fit, e)
}

/// [`pose_expression`] in a global model alone.
pub fn pose_expression_in(global: &GlobalModel, fit: &GlobalFit, e: usize) -> Vec<[f64; 3]> {
    pose_with(global, &fit.identity_core, e)
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}
