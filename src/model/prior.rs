//! The global fit's prior weight (Eq. 4's `λ`), chosen per model at training time by
//! leave-one-identity-out: how strongly a new face's identity should be pulled towards the mean
//! depends on the data — on how much of a person's expressions their neutral predicts. Where
//! it predicts much (anatomy-driven motion), a weak prior follows the face; where it predicts
//! little (idiosyncratic style), a strong prior keeps the population's motion. Measured on
//! held-out faces: the ICT-based data wants λ ≈ 1–3, the procedural faces λ ≈ 30–100
//! (`docs/results.md`).
//!
//! Per fold, one training identity `h` is left out, the global model is trained on the others
//! (at up to 8 000 of the evaluation vertices, evenly subsampled),
//! `h`'s neutral is fitted with every candidate `λ`, and the coarse motion of Eq. 7 at every
//! vertex, `t + e^{k} − e^{n}`, is compared with `h`'s own expressions (mean vertex distance
//! over the evaluation vertices, mm, averaged over expressions and folds). The candidate with
//! the lowest error is stored in the model (`ModelInfo::global_prior`) and used by synthesis
//! unless `--global-prior` says otherwise.

use crate::dataset::Dataset;
use crate::model::global::GlobalModel;
use crate::model::global_fit::{fit_identity_in, pose_expression_in};
use crate::model::tucker::Truncation;
use rayon::prelude::*;

/// One candidate of the leave-one-identity-out selection.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PriorCandidate {
    /// The candidate prior weight `λ` of Eq. 4 (dimensionless, relative to `s²`).
    pub prior: f64,
    /// Mean vertex distance (mm) of the coarse motion from the left-out identities' expressions.
    pub held_out_mm: f64,
}

/// Most vertices the selection works on: the evaluation vertices are subsampled evenly down to
/// this many (the choice is about identities and expressions, not resolution; at 95k vertices
/// the full-resolution folds took 79 s and pushed the peak to 7.3 GB, subsampled 4.3 s).
const MAX_VERTICES: usize = 8000;

/// The folds' identities: `folds` of the `n` training identities, evenly spread.
fn fold_identities(n: usize, folds: usize) -> Vec<usize> {
    let k = folds.min(n);
    (0..k).map(|f| ((f * n + n / 2) / k.max(1)).min(n - 1)).collect()
}

/// Scores every candidate prior by leave-one-identity-out over `folds` identities of `ds` (the
/// training data, excluded identities already removed). Needs at least 3 identities (a model
/// of 2 from the rest); returns an empty list otherwise or when there are no candidates.
pub fn score_priors(ds: &Dataset, truncation: Truncation, eval_vertices: &[u32], candidates: &[f64], folds: usize) -> Vec<PriorCandidate> {
    let ni = ds.n_identities();
    if ni < 3 || candidates.is_empty() || folds == 0 {
        return Vec::new();
    }
    // The vertices scored (and the only ones the folds' models hold).
    let stride = eval_vertices.len().div_ceil(MAX_VERTICES).max(1);
    let verts: Vec<usize> = eval_vertices
        .iter()
        .step_by(stride)
        .map(|&v| v as usize)
        .filter(|&v| v < ds.n_vertices())
        .collect();
    let ns = verts.len();
    if ns == 0 {
        return Vec::new();
    }
    let ne = ds.n_expressions();
    let sub = |i: usize, e: usize| -> Vec<[f64; 3]> {
        let s = ds.shape(i, e);
        verts
            .iter()
            .map(|&v| [s[3 * v] as f64, s[3 * v + 1] as f64, s[3 * v + 2] as f64])
            .collect()
    };
    // Per fold, each candidate's error (`None`: its fit failed), the folds in parallel and
    // summed in fold order below.
    let per_fold: Vec<Option<Vec<Option<f64>>>> = fold_identities(ni, folds)
        .into_par_iter()
        .map(|h| {
            let mut shapes = Vec::with_capacity((ni - 1) * ne * 3 * ns);
            for i in (0..ni).filter(|&i| i != h) {
                for e in 0..ne {
                    shapes.extend(sub(i, e).iter().flat_map(|p| p.map(|c| c as f32)));
                }
            }
            // A fold whose model cannot be trained is left out of the choice, never fails training.
            let global = match GlobalModel::from_shapes(&shapes, ns, ni - 1, ne, truncation) {
                Ok(g) => g,
                Err(e) => {
                    tracing::warn!(identity = %ds.identities[h], "global prior: fold skipped: {e}");
                    return None;
                }
            };
            drop(shapes);
            let neutral = sub(h, ds.neutral);
            let truths: Vec<(usize, Vec<[f64; 3]>)> = (0..ne).filter(|&e| e != ds.neutral).map(|e| (e, sub(h, e))).collect();
            let mut errors = Vec::with_capacity(candidates.len());
            for &prior in candidates {
                let Ok(fit) = fit_identity_in(&global, ds.neutral, &neutral, prior) else {
                    errors.push(None);
                    continue;
                };
                let n_pose = pose_expression_in(&global, &fit, ds.neutral);
                let mut err = 0.0;
                for (e, truth) in &truths {
                    let k = pose_expression_in(&global, &fit, *e);
                    let d: f64 = (0..ns)
                        .map(|v| {
                            let g = [
                                neutral[v][0] + k[v][0] - n_pose[v][0],
                                neutral[v][1] + k[v][1] - n_pose[v][1],
                                neutral[v][2] + k[v][2] - n_pose[v][2],
                            ];
                            crate::mesh::norm(crate::mesh::sub(g, truth[v]))
                        })
                        .sum();
                    err += d / ns as f64;
                }
                errors.push(Some(err / truths.len().max(1) as f64));
            }
            Some(errors)
        })
        .collect();
    let mut sums = vec![0.0f64; candidates.len()];
    let mut count = 0usize;
    for errors in per_fold.into_iter().flatten() {
        for (s, e) in sums.iter_mut().zip(errors) {
            match e {
                Some(e) => *s += e,
                None => *s = f64::INFINITY,
            }
        }
        count += 1;
    }
    if count == 0 {
        return Vec::new();
    }
    candidates
        .iter()
        .zip(&sums)
        .map(|(&prior, &s)| PriorCandidate {
            prior,
            held_out_mm: s / count as f64,
        })
        .collect()
}

/// The candidate with the lowest held-out error (`None` for an empty or all-infinite list).
pub fn best_prior(scores: &[PriorCandidate]) -> Option<f64> {
    scores
        .iter()
        .filter(|c| c.held_out_mm.is_finite())
        .min_by(|a, b| a.held_out_mm.total_cmp(&b.held_out_mm))
        .map(|c| c.prior)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_are_spread_and_distinct() {
        assert_eq!(fold_identities(34, 5), vec![3, 10, 17, 23, 30]);
        assert_eq!(fold_identities(3, 5), vec![0, 1, 2]);
    }
}
