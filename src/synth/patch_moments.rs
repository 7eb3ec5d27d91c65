//! Closed-form sums over one patch's constrained vertices for the local solve's position term
//! (Eq. 14). Within one solve the targets do not change, so the position energy, its part of the
//! linear step's right-hand side and the Procrustes moments of the rotation step are low-order
//! polynomials in the coefficients `α` and the motion `(R, t)` whose coefficients are sums over
//! the vertices: computed once (per system, those of the rest shape and basis; per solve, those
//! with the targets), a round of the alternation costs `O(n²)` per patch instead of `O(#Vi · n)`.
//! At 95 000 vertices and 49 components the per-round sweeps over every vertex were most of the
//! local solves' time (`docs/performance.md`).
//!
//! Notation, per patch: constrained local vertices `a` with weights `w_a ≥ 0` (negative weights
//! count as 0, as in the normal matrix), rest points `m_a` (3, mm, local frame), basis rows `B_a`
//! (`3 × n`, mm per unit coefficient), targets `p_a` (3, mm, model frame); `W = Σ w_a`,
//! `m̄ = Σ w m / W`, `p̄ = Σ w p / W`, `x_a = m_a + B_a α`, `B̄ = Σ w B_a / W`. Sums are taken
//! about the centroids, so no large coordinate is squared and subtracted.

use faer::Mat;

use crate::mesh::procrustes::{Motion, PointMoments, ProcrustesError, Similarity};
use crate::synth::local_solve::{PatchConstraints, PatchModel};

/// The sums that depend on the rest shape and basis only.
#[derive(Clone, Debug)]
pub(crate) struct RestMoments {
    /// Constrained vertices with a positive weight.
    pub count: usize,
    /// `W`.
    pub weight: f64,
    /// `m̄` (mm).
    pub mean: [f64; 3],
    /// `Σ w ‖m_a − m̄‖²` (mm²).
    pub spread: f64,
    /// `Σ w B_a` (`3 × n`).
    pub basis_sum: Mat<f64>,
    /// `Σ w B_aᵀ m_a` (`n`).
    pub basis_rest: Vec<f64>,
    /// `Σ w (B_a − B̄)ᵀ (m_a − m̄)` (`n`).
    pub basis_rest_centred: Vec<f64>,
    /// `Σ w (B_a − B̄)ᵀ (B_a − B̄)` (`n × n`), from the Gram matrix `Σ w B_aᵀ B_a`.
    pub gram_centred: Mat<f64>,
}

/// The sums with the targets of one solve.
#[derive(Clone, Debug)]
pub(crate) struct TargetMoments {
    /// `p̄` (mm).
    pub mean: [f64; 3],
    /// `Σ w ‖p_a − p̄‖²` (mm²).
    pub spread: f64,
    /// `Σ w m_a (p_a − p̄)ᵀ`, `[k][l]`: rest coordinate `k`, target coordinate `l` (mm²).
    pub rest_cross: [[f64; 3]; 3],
    /// `n × 9`, column `3k + l`: `Σ w B_a[k, ·] (p_a − p̄)_l`.
    pub basis_cross: Mat<f64>,
}

/// The sums at one coefficient vector `α`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ShapeMoments {
    /// `x̄ = m̄ + B̄ α` (mm).
    pub mean: [f64; 3],
    /// `Σ w ‖x_a − x̄‖²` (mm²).
    pub spread: f64,
    /// `X = Σ w (x_a − x̄)(p_a − p̄)ᵀ`, `[k][l]` as in [`TargetMoments::rest_cross`] (mm²).
    pub cross: [[f64; 3]; 3],
}

impl RestMoments {
    /// The sums of `patch` over its constrained vertices `c`; `gram` is `Σ w B_aᵀ B_a`.
    pub fn new(patch: &PatchModel, c: &PatchConstraints, gram: &Mat<f64>) -> RestMoments {
        let n = patch.basis.ncols();
        let m = |a: usize| [patch.mean[3 * a], patch.mean[3 * a + 1], patch.mean[3 * a + 2]];
        let (mut count, mut weight, mut sum) = (0usize, 0.0f64, [0.0f64; 3]);
        for (&a, &w) in c.locals.iter().zip(&c.weights) {
            let w = w.max(0.0);
            if w > 0.0 {
                count += 1;
            }
            weight += w;
            let x = m(a as usize);
            for k in 0..3 {
                sum[k] += w * x[k];
            }
        }
        let mean = if weight > 0.0 { sum.map(|s| s / weight) } else { [0.0; 3] };
        let mut spread = 0.0;
        for (&a, &w) in c.locals.iter().zip(&c.weights) {
            let x = m(a as usize);
            for k in 0..3 {
                spread += w.max(0.0) * (x[k] - mean[k]).powi(2);
            }
        }
        // `Σ w B_a` and `Σ w B_aᵀ m_a` in one pass over each basis column.
        let mut basis_sum = Mat::<f64>::zeros(3, n);
        let mut basis_rest = vec![0.0f64; n];
        let whole = is_whole(patch.mean.len(), c);
        for col in 0..n {
            let b = patch.basis.col_as_slice(col);
            let (mut s0, mut s1, mut s2, mut r) = (0.0, 0.0, 0.0, 0.0);
            let mut add = |b: &[f64], m: &[f64], w: f64| {
                let (b0, b1, b2) = (w * b[0], w * b[1], w * b[2]);
                s0 += b0;
                s1 += b1;
                s2 += b2;
                r += b0 * m[0] + b1 * m[1] + b2 * m[2];
            };
            if whole {
                for ((b, m), &w) in b.chunks_exact(3).zip(patch.mean.chunks_exact(3)).zip(&c.weights) {
                    add(b, m, w.max(0.0));
                }
            } else {
                for (&a, &w) in c.locals.iter().zip(&c.weights) {
                    let a = 3 * a as usize;
                    add(&b[a..a + 3], &patch.mean[a..a + 3], w.max(0.0));
                }
            }
            basis_sum[(0, col)] = s0;
            basis_sum[(1, col)] = s1;
            basis_sum[(2, col)] = s2;
            basis_rest[col] = r;
        }
        // Σ w (B_a − B̄)ᵀ (m_a − m̄) = Σ w B_aᵀ m_a − (Σ w B_a)ᵀ m̄ (the other terms vanish).
        let basis_rest_centred = (0..n)
            .map(|col| basis_rest[col] - (0..3).map(|k| basis_sum[(k, col)] * mean[k]).sum::<f64>())
            .collect();
        let gram_centred = Mat::from_fn(n, n, |r, col| {
            let outer = if weight > 0.0 {
                (0..3).map(|k| basis_sum[(k, r)] * basis_sum[(k, col)]).sum::<f64>() / weight
            } else {
                0.0
            };
            gram[(r, col)] - outer
        });
        RestMoments {
            count,
            weight,
            mean,
            spread,
            basis_sum,
            basis_rest,
            basis_rest_centred,
            gram_centred,
        }
    }

    /// The sums at coefficients `alpha` (`n`) against the targets `t`.
    pub fn at(&self, t: &TargetMoments, alpha: &[f64]) -> ShapeMoments {
        let n = alpha.len();
        let mut mean = self.mean;
        if self.weight > 0.0 {
            for k in 0..3 {
                mean[k] += (0..n).map(|c| self.basis_sum[(k, c)] * alpha[c]).sum::<f64>() / self.weight;
            }
        }
        let mut spread = self.spread;
        for r in 0..n {
            spread += 2.0 * alpha[r] * self.basis_rest_centred[r];
            spread += alpha[r] * (0..n).map(|c| self.gram_centred[(r, c)] * alpha[c]).sum::<f64>();
        }
        // Σ w (x_a − x̄)(p_a − p̄)ᵀ = Σ w x_a (p_a − p̄)ᵀ, as Σ w (p_a − p̄) = 0.
        let mut cross = t.rest_cross;
        for (kl, slot) in cross.iter_mut().flatten().enumerate() {
            *slot += t.basis_cross.col_as_slice(kl).iter().zip(alpha).map(|(b, a)| b * a).sum::<f64>();
        }
        ShapeMoments {
            mean,
            spread: spread.max(0.0),
            cross,
        }
    }
}

impl TargetMoments {
    /// The sums with `targets` (parallel to `c.locals`, mm) for `patch`.
    pub fn new(patch: &PatchModel, c: &PatchConstraints, rest: &RestMoments, targets: &[[f64; 3]]) -> TargetMoments {
        let n = patch.basis.ncols();
        let mut sum = [0.0f64; 3];
        for (p, &w) in targets.iter().zip(&c.weights) {
            for k in 0..3 {
                sum[k] += w.max(0.0) * p[k];
            }
        }
        let mean = if rest.weight > 0.0 {
            sum.map(|s| s / rest.weight)
        } else {
            [0.0; 3]
        };
        // Weighted centred targets, one row per constrained vertex.
        let centred: Vec<[f64; 3]> = targets
            .iter()
            .zip(&c.weights)
            .map(|(p, &w)| {
                let w = w.max(0.0);
                [w * (p[0] - mean[0]), w * (p[1] - mean[1]), w * (p[2] - mean[2])]
            })
            .collect();
        let mut spread = 0.0;
        let mut rest_cross = [[0.0f64; 3]; 3];
        for ((&a, q), (p, &w)) in c.locals.iter().zip(&centred).zip(targets.iter().zip(&c.weights)) {
            let a = a as usize;
            for l in 0..3 {
                spread += w.max(0.0) * (p[l] - mean[l]).powi(2);
            }
            for k in 0..3 {
                for l in 0..3 {
                    rest_cross[k][l] += patch.mean[3 * a + k] * q[l];
                }
            }
        }
        // One sweep over the basis, nine sums per coefficient (in memory order when the
        // constrained vertices are the whole patch).
        let whole = is_whole(patch.mean.len(), c);
        let mut basis_cross = Mat::<f64>::zeros(n, 9);
        for col in 0..n {
            let b = patch.basis.col_as_slice(col);
            let mut acc = [0.0f64; 9];
            let mut add = |b: &[f64], q: &[f64; 3]| {
                for k in 0..3 {
                    for l in 0..3 {
                        acc[3 * k + l] += b[k] * q[l];
                    }
                }
            };
            if whole {
                for (b, q) in b.chunks_exact(3).zip(&centred) {
                    add(b, q);
                }
            } else {
                for (&a, q) in c.locals.iter().zip(&centred) {
                    let a = 3 * a as usize;
                    add(&b[a..a + 3], q);
                }
            }
            for (kl, v) in acc.into_iter().enumerate() {
                basis_cross[(col, kl)] = v;
            }
        }
        TargetMoments {
            mean,
            spread,
            rest_cross,
            basis_cross,
        }
    }
}

/// Whether the constrained vertices are every vertex of a patch with `rows = 3 · #Vi`, in order.
pub(crate) fn is_whole(rows: usize, c: &PatchConstraints) -> bool {
    c.locals.len() * 3 == rows && c.locals.iter().enumerate().all(|(q, &a)| q == a as usize)
}

/// `Σ w ‖R x_a + t − p_a‖²` for the motion `m` (rotation and translation; mm²).
pub(crate) fn position_energy(rest: &RestMoments, t: &TargetMoments, s: &ShapeMoments, m: &Similarity) -> f64 {
    if rest.weight <= 0.0 {
        return 0.0;
    }
    // Σ w ‖R x̃ − p̃‖² + W ‖R x̄ + t − p̄‖², with Σ w p̃ᵀ R x̃ = Σ_kl R_lk X_kl.
    let r = &m.rotation;
    let trace: f64 = (0..3)
        .flat_map(|k| (0..3).map(move |l| (k, l)))
        .map(|(k, l)| r[l][k] * s.cross[k][l])
        .sum();
    let spread = (s.spread + t.spread - 2.0 * trace).max(0.0);
    let c = m.apply(s.mean);
    spread + rest.weight * ((c[0] - t.mean[0]).powi(2) + (c[1] - t.mean[1]).powi(2) + (c[2] - t.mean[2]).powi(2))
}

/// The position term's part of the linear step's right-hand side for the rotation `r`:
/// `Σ w B_aᵀ (Rᵀ p_a − m_a)` added to `coef` (`n`) and `Σ w (p_a − R m_a)` to `translation`.
pub(crate) fn position_rhs(rest: &RestMoments, t: &TargetMoments, r: &Similarity, coef: &mut [f64], translation: &mut [f64; 3]) {
    if rest.weight <= 0.0 {
        return;
    }
    let rot = &r.rotation;
    // Σ w B_a[k, c] p_a,l = basis_cross[c, 3k + l] + basis_sum[k, c] p̄_l.
    let rp = r.rotate_t(t.mean);
    for (c, out) in coef.iter_mut().enumerate() {
        let mut v = -rest.basis_rest[c];
        for k in 0..3 {
            v += rest.basis_sum[(k, c)] * rp[k];
            for l in 0..3 {
                v += rot[l][k] * t.basis_cross[(c, 3 * k + l)];
            }
        }
        *out += v;
    }
    let rm = r.rotate(rest.mean);
    for k in 0..3 {
        translation[k] += rest.weight * (t.mean[k] - rm[k]);
    }
}

/// The rigid motion minimising `Σ w ‖M x_a − p_a‖²` over the constrained vertices plus
/// `Σ_j v_j ‖M src_j − dst_j‖²` over the extra points (the overlap samples).
pub(crate) fn rigid_with(
    rest: &RestMoments,
    t: &TargetMoments,
    s: &ShapeMoments,
    src: &[[f64; 3]],
    dst: &[[f64; 3]],
    weights: &[f64],
) -> Result<Similarity, ProcrustesError> {
    let own = if rest.weight > 0.0 { rest.weight } else { 0.0 };
    let mut weight = own;
    let mut cs = [own * s.mean[0], own * s.mean[1], own * s.mean[2]];
    let mut cd = [own * t.mean[0], own * t.mean[1], own * t.mean[2]];
    let mut count = if own > 0.0 { rest.count } else { 0 };
    for ((a, b), &w) in src.iter().zip(dst).zip(weights) {
        let w = w.max(0.0);
        if w > 0.0 {
            count += 1;
        }
        weight += w;
        for k in 0..3 {
            cs[k] += w * a[k];
            cd[k] += w * b[k];
        }
    }
    if weight <= 0.0 {
        return Err(ProcrustesError::TooFewPoints(0));
    }
    let cs = cs.map(|v| v / weight);
    let cd = cd.map(|v| v / weight);
    let mut covariance = [[0.0f64; 3]; 3];
    let mut src_variance = 0.0;
    if own > 0.0 {
        let (ds, dd) = (crate::mesh::sub(s.mean, cs), crate::mesh::sub(t.mean, cd));
        for r in 0..3 {
            for c in 0..3 {
                covariance[r][c] += s.cross[c][r] + own * dd[r] * ds[c];
            }
        }
        src_variance += s.spread + own * (ds[0] * ds[0] + ds[1] * ds[1] + ds[2] * ds[2]);
    }
    for ((a, b), &w) in src.iter().zip(dst).zip(weights) {
        let w = w.max(0.0);
        let (ds, dd) = (crate::mesh::sub(*a, cs), crate::mesh::sub(*b, cd));
        for r in 0..3 {
            for c in 0..3 {
                covariance[r][c] += w * dd[r] * ds[c];
            }
        }
        src_variance += w * (ds[0] * ds[0] + ds[1] * ds[1] + ds[2] * ds[2]);
    }
    PointMoments {
        count,
        weight,
        src_centroid: cs,
        dst_centroid: cd,
        covariance,
        src_variance,
    }
    .transform(Motion::Rigid)
}

#[cfg(test)]
mod tests {
    //! The closed forms against the sums written out over the vertices: a patch of 9 vertices,
    //! 6 of them constrained with unequal weights, 3 coefficients, a rotated and moved target.
    use super::*;
    use crate::mesh::procrustes::procrustes;

    fn case() -> (PatchModel, PatchConstraints, Vec<[f64; 3]>, Vec<f64>, Similarity) {
        let mean: Vec<f64> = (0..27).map(|i| ((i * 37 % 17) as f64 - 8.0) * 1.3).collect();
        let basis = Mat::from_fn(27, 3, |r, c| (((r * 11 + c * 5) % 13) as f64 - 6.0) * 0.2);
        let patch = PatchModel { mean, basis };
        let c = PatchConstraints {
            locals: vec![0, 2, 3, 5, 7, 8],
            weights: vec![1.0, 0.5, 2.0, 0.1, 1.0, 0.7],
        };
        let targets = c
            .locals
            .iter()
            .map(|&a| {
                let a = a as f64;
                [100.0 + 3.0 * a, -50.0 + a * a * 0.4, 80.0 - 2.0 * a]
            })
            .collect();
        let (co, si) = (0.4f64.cos(), 0.4f64.sin());
        let m = Similarity {
            scale: 1.0,
            rotation: [[co, 0.0, si], [0.0, 1.0, 0.0], [-si, 0.0, co]],
            translation: [95.0, -48.0, 83.0],
        };
        (patch, c, targets, vec![0.6, -1.1, 0.3], m)
    }

    fn gram(patch: &PatchModel, c: &PatchConstraints) -> Mat<f64> {
        let n = patch.basis.ncols();
        Mat::from_fn(n, n, |i, j| {
            c.locals
                .iter()
                .zip(&c.weights)
                .map(|(&a, &w)| {
                    (0..3)
                        .map(|k| w * patch.basis[(3 * a as usize + k, i)] * patch.basis[(3 * a as usize + k, j)])
                        .sum::<f64>()
                })
                .sum()
        })
    }

    #[test]
    fn closed_forms_equal_the_sums_over_the_vertices() {
        let (patch, c, targets, alpha, m) = case();
        let rest = RestMoments::new(&patch, &c, &gram(&patch, &c));
        let tm = TargetMoments::new(&patch, &c, &rest, &targets);
        let sm = rest.at(&tm, &alpha);
        let shape = patch.shape(&alpha);
        let x: Vec<[f64; 3]> = c.locals.iter().map(|&a| shape[a as usize]).collect();
        // Energy.
        let direct: f64 = x
            .iter()
            .zip(&targets)
            .zip(&c.weights)
            .map(|((x, p), w)| {
                let y = m.apply(*x);
                w * ((y[0] - p[0]).powi(2) + (y[1] - p[1]).powi(2) + (y[2] - p[2]).powi(2))
            })
            .sum();
        let closed = position_energy(&rest, &tm, &sm, &m);
        assert!((closed - direct).abs() <= 1e-9 * direct, "energy {closed} vs {direct}");
        // Right-hand side.
        let (mut coef, mut tr) = (vec![0.0; 3], [0.0; 3]);
        position_rhs(&rest, &tm, &m, &mut coef, &mut tr);
        let over = |f: &dyn Fn(usize, [f64; 3], f64) -> f64| -> f64 {
            c.locals
                .iter()
                .zip(&targets)
                .zip(&c.weights)
                .map(|((&a, p), &w)| f(a as usize, *p, w))
                .sum()
        };
        let rest_point = |a: usize| [patch.mean[3 * a], patch.mean[3 * a + 1], patch.mean[3 * a + 2]];
        for col in 0..3 {
            let want = over(&|a, p, w| {
                let local = m.rotate_t(p);
                (0..3)
                    .map(|k| w * patch.basis[(3 * a + k, col)] * (local[k] - patch.mean[3 * a + k]))
                    .sum::<f64>()
            });
            assert!(
                (coef[col] - want).abs() <= 1e-9 * want.abs().max(1.0),
                "rhs {col}: {} vs {want}",
                coef[col]
            );
        }
        for k in 0..3 {
            let want = over(&|a, p, w| w * (p[k] - m.rotate(rest_point(a))[k]));
            assert!(
                (tr[k] - want).abs() <= 1e-9 * want.abs().max(1.0),
                "translation rhs {k}: {} vs {want}",
                tr[k]
            );
        }
        // Procrustes with two extra weighted points, against the explicit point lists.
        let extra_src = [[1.0, 2.0, 3.0], [-4.0, 0.5, 2.0]];
        let extra_dst = [[101.0, -47.0, 84.0], [96.0, -49.0, 81.0]];
        let extra_w = [0.3, 0.8];
        let got = rigid_with(&rest, &tm, &sm, &extra_src, &extra_dst, &extra_w).unwrap();
        let src: Vec<[f64; 3]> = x.iter().copied().chain(extra_src).collect();
        let dst: Vec<[f64; 3]> = targets.iter().copied().chain(extra_dst).collect();
        let w: Vec<f64> = c.weights.iter().copied().chain(extra_w).collect();
        let want = procrustes(&src, &dst, Some(&w), Motion::Rigid).unwrap();
        for r in 0..3 {
            for k in 0..3 {
                assert!(
                    (got.rotation[r][k] - want.rotation[r][k]).abs() < 1e-9,
                    "rotation {got:?} vs {want:?}"
                );
            }
            assert!(
                (got.translation[r] - want.translation[r]).abs() < 1e-7,
                "translation {got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn a_patch_without_constraints_contributes_nothing() {
        let (patch, _, _, alpha, m) = case();
        let c = PatchConstraints {
            locals: vec![],
            weights: vec![],
        };
        let rest = RestMoments::new(&patch, &c, &Mat::zeros(3, 3));
        let tm = TargetMoments::new(&patch, &c, &rest, &[]);
        let sm = rest.at(&tm, &alpha);
        assert_eq!(position_energy(&rest, &tm, &sm, &m), 0.0);
        let (mut coef, mut tr) = (vec![0.0; 3], [0.0; 3]);
        position_rhs(&rest, &tm, &m, &mut coef, &mut tr);
        assert_eq!((coef, tr), (vec![0.0; 3], [0.0; 3]));
        let three = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let moved = three.map(|p| m.apply(p));
        let got = rigid_with(&rest, &tm, &sm, &three, &moved, &[1.0; 3]).unwrap();
        assert!((got.translation[0] - m.translation[0]).abs() < 1e-9);
    }
}
