//! Weighted Procrustes alignment (Umeyama): the similarity or rigid motion that best maps one point
//! set onto another in the least-squares sense, and a robust variant that down-weights outliers.

use faer::Mat;

/// A similarity transform `x ↦ s · R · x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// Uniform scale `s > 0` (1 for a rigid motion).
    pub scale: f64,
    /// Rotation `R`, row-major 3 × 3, `det R = +1`.
    pub rotation: [[f64; 3]; 3],
    /// Translation `t` (same units as the target points).
    pub translation: [f64; 3],
}

impl Default for Similarity {
    fn default() -> Self {
        Similarity::identity()
    }
}

impl Similarity {
    /// The identity transform.
    pub fn identity() -> Similarity {
        Similarity {
            scale: 1.0,
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.0; 3],
        }
    }

    /// `R · x` (no scale, no translation): for directions and normals.
    #[inline]
    pub fn rotate(&self, x: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        [
            r[0][0] * x[0] + r[0][1] * x[1] + r[0][2] * x[2],
            r[1][0] * x[0] + r[1][1] * x[1] + r[1][2] * x[2],
            r[2][0] * x[0] + r[2][1] * x[1] + r[2][2] * x[2],
        ]
    }

    /// `Rᵀ · x`.
    #[inline]
    pub fn rotate_t(&self, x: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        [
            r[0][0] * x[0] + r[1][0] * x[1] + r[2][0] * x[2],
            r[0][1] * x[0] + r[1][1] * x[1] + r[2][1] * x[2],
            r[0][2] * x[0] + r[1][2] * x[1] + r[2][2] * x[2],
        ]
    }

    /// `Rᵀ (y − t)`: the inverse of a rigid motion (scale ignored).
    #[inline]
    pub fn inverse_rigid(&self, y: [f64; 3]) -> [f64; 3] {
        self.rotate_t([y[0] - self.translation[0], y[1] - self.translation[1], y[2] - self.translation[2]])
    }

    /// `s · R · x + t`.
    #[inline]
    pub fn apply(&self, x: [f64; 3]) -> [f64; 3] {
        let y = self.rotate(x);
        [
            self.scale * y[0] + self.translation[0],
            self.scale * y[1] + self.translation[1],
            self.scale * y[2] + self.translation[2],
        ]
    }

    /// `s · R · x` (a displacement: no translation).
    #[inline]
    pub fn apply_vector(&self, x: [f64; 3]) -> [f64; 3] {
        let y = self.rotate(x);
        [self.scale * y[0], self.scale * y[1], self.scale * y[2]]
    }

    /// The inverse transform `y ↦ R^T (y − t) / s`.
    pub fn inverse(&self) -> Similarity {
        let r = &self.rotation;
        let rt = [
            [r[0][0], r[1][0], r[2][0]],
            [r[0][1], r[1][1], r[2][1]],
            [r[0][2], r[1][2], r[2][2]],
        ];
        let inv = Similarity {
            scale: 1.0 / self.scale,
            rotation: rt,
            translation: [0.0; 3],
        };
        let t = inv.apply_vector(self.translation);
        Similarity {
            translation: [-t[0], -t[1], -t[2]],
            ..inv
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Similarity) -> Similarity {
        let mut rot = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                rot[i][j] = (0..3).map(|k| self.rotation[i][k] * other.rotation[k][j]).sum();
            }
        }
        Similarity {
            scale: self.scale * other.scale,
            rotation: rot,
            translation: self.apply(other.translation),
        }
    }

    /// Rotation angle of `R` in radians.
    pub fn rotation_angle(&self) -> f64 {
        let r = &self.rotation;
        (((r[0][0] + r[1][1] + r[2][2]) - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
    }
}

/// Which transforms [`procrustes`] may return.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    /// Rotation and translation.
    Rigid,
    /// Rotation, translation and uniform scale.
    Similarity,
}

/// Errors of the alignment.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ProcrustesError {
    /// Two inputs that must correspond point by point differ in length (source and target points,
    /// points and weights, or an instance and the reference).
    #[error("point sets differ in size ({src} vs {dst})")]
    SizeMismatch {
        /// Length of the source (or instance) point set.
        src: usize,
        /// Length of the set it should match: target points, weights or the reference.
        dst: usize,
    },
    /// Fewer than 3 points have a positive weight; the value is how many do.
    #[error("alignment needs at least 3 points with positive weight, got {0}")]
    TooFewPoints(usize),
    /// The weighted source points have (numerically) zero spread around their centroid.
    #[error("the source points are degenerate (all at one place)")]
    Degenerate,
    /// The SVD of the 3 × 3 cross-covariance failed to converge (e.g. on non-finite input).
    #[error("the 3 × 3 SVD did not converge")]
    Svd,
}

/// Weighted Procrustes (Umeyama 1991): the transform `T` minimising `Σ_j w_j ‖T(src_j) − dst_j‖²`.
///
/// `src`, `dst`: `#P` by 3 points; `weights`: `#P` non-negative weights, or `None` for all ones.
pub fn procrustes(src: &[[f64; 3]], dst: &[[f64; 3]], weights: Option<&[f64]>, motion: Motion) -> Result<Similarity, ProcrustesError> {
    if src.len() != dst.len() || weights.is_some_and(|w| w.len() != src.len()) {
        return Err(ProcrustesError::SizeMismatch {
            src: src.len(),
            dst: dst.len(),
        });
    }
    let w = |j: usize| weights.map_or(1.0, |w| w[j].max(0.0));
    let active = (0..src.len()).filter(|&j| w(j) > 0.0).count();
    if active < 3 {
        return Err(ProcrustesError::TooFewPoints(active));
    }
    let mut wsum = 0.0;
    let mut cs = [0.0; 3];
    let mut cd = [0.0; 3];
    for j in 0..src.len() {
        let wj = w(j);
        wsum += wj;
        for k in 0..3 {
            cs[k] += wj * src[j][k];
            cd[k] += wj * dst[j][k];
        }
    }
    for k in 0..3 {
        cs[k] /= wsum;
        cd[k] /= wsum;
    }
    // Cross-covariance Σ = Σ_j w_j (dst_j − cd)(src_j − cs)^T and source variance.
    let mut cov = [[0.0; 3]; 3];
    let mut var_src = 0.0;
    for j in 0..src.len() {
        let wj = w(j);
        if wj == 0.0 {
            continue;
        }
        let a = [src[j][0] - cs[0], src[j][1] - cs[1], src[j][2] - cs[2]];
        let b = [dst[j][0] - cd[0], dst[j][1] - cd[1], dst[j][2] - cd[2]];
        for r in 0..3 {
            for c in 0..3 {
                cov[r][c] += wj * b[r] * a[c];
            }
        }
        var_src += wj * (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    }
    PointMoments {
        count: active,
        weight: wsum,
        src_centroid: cs,
        dst_centroid: cd,
        covariance: cov,
        src_variance: var_src,
    }
    .transform(motion)
}

/// The weighted first and second moments of a correspondence set that Procrustes needs, so
/// that callers holding them in closed form (sums over many points kept per set, as the local
/// solve does) need not list the points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMoments {
    /// Number of points with positive weight.
    pub count: usize,
    /// `W = Σ_j w_j`.
    pub weight: f64,
    /// `c_s = Σ_j w_j src_j / W`.
    pub src_centroid: [f64; 3],
    /// `c_d = Σ_j w_j dst_j / W`.
    pub dst_centroid: [f64; 3],
    /// `Σ = Σ_j w_j (dst_j − c_d)(src_j − c_s)ᵀ`, row-major (`[r][c]`: dst coordinate `r`,
    /// src coordinate `c`).
    pub covariance: [[f64; 3]; 3],
    /// `Σ_j w_j ‖src_j − c_s‖²`.
    pub src_variance: f64,
}

impl PointMoments {
    /// The transform of [`procrustes`] for point sets with these moments.
    pub fn transform(&self, motion: Motion) -> Result<Similarity, ProcrustesError> {
        if self.count < 3 {
            return Err(ProcrustesError::TooFewPoints(self.count));
        }
        let (cs, cd) = (self.src_centroid, self.dst_centroid);
        let var_src = self.src_variance;
        if var_src.is_nan() || var_src <= f64::EPSILON * self.weight * (1.0 + cs.iter().map(|c| c * c).sum::<f64>()) {
            return Err(ProcrustesError::Degenerate);
        }
        let (rotation, trace_ds) = rotation_from_covariance(&self.covariance)?;
        let scale = match motion {
            Motion::Rigid => 1.0,
            Motion::Similarity => (trace_ds / var_src).max(f64::MIN_POSITIVE),
        };
        let mut t = Similarity {
            scale,
            rotation,
            translation: [0.0; 3],
        };
        let rc = t.apply_vector(cs);
        t.translation = [cd[0] - rc[0], cd[1] - rc[1], cd[2] - rc[2]];
        Ok(t)
    }
}

/// The rotation `R = U · diag(1, 1, det(U V^T)) · V^T` maximising `tr(R^T Σ)` for the 3 × 3
/// cross-covariance `Σ = U S V^T`, and `tr(S D)` (needed for the optimal scale).
fn rotation_from_covariance(cov: &[[f64; 3]; 3]) -> Result<([[f64; 3]; 3], f64), ProcrustesError> {
    let m = Mat::<f64>::from_fn(3, 3, |i, j| cov[i][j]);
    let svd = m.svd().map_err(|_| ProcrustesError::Svd)?;
    let u = svd.U();
    let v = svd.V();
    let s = svd.S().column_vector();
    let det_uv = det3(&u) * det3(&v);
    let d = if det_uv < 0.0 { -1.0 } else { 1.0 };
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = u[(i, 0)] * v[(j, 0)] + u[(i, 1)] * v[(j, 1)] + d * u[(i, 2)] * v[(j, 2)];
        }
    }
    Ok((r, s[0] + s[1] + d * s[2]))
}

fn det3(m: &faer::MatRef<'_, f64>) -> f64 {
    m[(0, 0)] * (m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)]) - m[(0, 1)] * (m[(1, 0)] * m[(2, 2)] - m[(1, 2)] * m[(2, 0)])
        + m[(0, 2)] * (m[(1, 0)] * m[(2, 1)] - m[(1, 1)] * m[(2, 0)])
}

/// Result of [`robust_procrustes`].
#[derive(Clone, Debug)]
pub struct RobustAlignment {
    /// The transform mapping `src` onto `dst`.
    pub transform: Similarity,
    /// Final per-point weights in [0, 1] (prior weight × robust weight); 0 marks an outlier.
    pub weights: Vec<f64>,
    /// Residual distance per point after alignment (units of `dst`).
    pub residuals: Vec<f64>,
    /// Robust scale of the residuals (1.4826 · median), units of `dst`.
    pub sigma: f64,
}

/// Procrustes with outlier down-weighting: iteratively reweighted least squares with Tukey's
/// biweight on the residuals, threshold `4.685 · σ` where `σ = 1.4826 · median residual`.
///
/// `prior`: `#P` weights of how much each point should count (e.g. inverse expression motion),
/// or `None`. `iterations`: IRLS rounds (8 is plenty).
pub fn robust_procrustes(
    src: &[[f64; 3]],
    dst: &[[f64; 3]],
    prior: Option<&[f64]>,
    motion: Motion,
    iterations: usize,
) -> Result<RobustAlignment, ProcrustesError> {
    let n = src.len();
    let prior_w: Vec<f64> = match prior {
        Some(p) if p.len() == n => p.iter().map(|w| w.max(0.0)).collect(),
        Some(p) => return Err(ProcrustesError::SizeMismatch { src: n, dst: p.len() }),
        None => vec![1.0; n],
    };
    let mut weights = prior_w.clone();
    let mut transform = procrustes(src, dst, Some(&weights), motion)?;
    let mut residuals = vec![0.0; n];
    let mut sigma = 0.0;
    for _ in 0..iterations {
        for j in 0..n {
            let p = transform.apply(src[j]);
            residuals[j] = ((p[0] - dst[j][0]).powi(2) + (p[1] - dst[j][1]).powi(2) + (p[2] - dst[j][2]).powi(2)).sqrt();
        }
        let mut active: Vec<f64> = (0..n).filter(|&j| prior_w[j] > 0.0).map(|j| residuals[j]).collect();
        if active.is_empty() {
            break;
        }
        let mid = active.len() / 2;
        let median = *active.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
        // Never let σ collapse below a tiny fraction of the point spread: exact data stays exact.
        let spread = bbox_diagonal(dst).max(f64::MIN_POSITIVE);
        sigma = (1.4826 * median).max(1e-9 * spread);
        let c = 4.685 * sigma;
        for j in 0..n {
            let u = residuals[j] / c;
            let tukey = if u < 1.0 { (1.0 - u * u).powi(2) } else { 0.0 };
            weights[j] = prior_w[j] * tukey;
        }
        match procrustes(src, dst, Some(&weights), motion) {
            Ok(t) => transform = t,
            Err(ProcrustesError::TooFewPoints(_)) => break,
            Err(e) => return Err(e),
        }
    }
    for j in 0..n {
        let p = transform.apply(src[j]);
        residuals[j] = ((p[0] - dst[j][0]).powi(2) + (p[1] - dst[j][1]).powi(2) + (p[2] - dst[j][2]).powi(2)).sqrt();
    }
    Ok(RobustAlignment {
        transform,
        weights,
        residuals,
        sigma,
    })
}

fn bbox_diagonal(p: &[[f64; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for x in p {
        for k in 0..3 {
            lo[k] = lo[k].min(x[k]);
            hi[k] = hi[k].max(x[k]);
        }
    }
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt()
}

/// Result of [`generalized_procrustes`].
#[derive(Clone, Debug)]
pub struct GeneralizedAlignment {
    /// The mean shape, `#P` points, in the frame of the reference.
    pub mean: Vec<[f64; 3]>,
    /// Per instance, the transform taking the instance onto `mean`.
    pub transforms: Vec<Similarity>,
}

/// Generalized Procrustes analysis: aligns every instance (each `#P` points in correspondence)
/// to their common mean, alternating "align all to the mean" and "recompute the mean".
///
/// The gauge (where the mean sits) is fixed by aligning the mean onto `reference` (`#P` points,
/// e.g. the template's points) after every round, so the result lives in the reference's frame.
/// `weights`: optional `#P` point weights. Stops after `max_rounds` or when the mean moves less
/// than `1e-9` of its size.
pub fn generalized_procrustes(
    instances: &[Vec<[f64; 3]>],
    reference: &[[f64; 3]],
    weights: Option<&[f64]>,
    motion: Motion,
    max_rounds: usize,
) -> Result<GeneralizedAlignment, ProcrustesError> {
    let np = reference.len();
    if let Some(bad) = instances.iter().find(|x| x.len() != np) {
        return Err(ProcrustesError::SizeMismatch { src: bad.len(), dst: np });
    }
    let mut mean: Vec<[f64; 3]> = reference.to_vec();
    let mut transforms = vec![Similarity::identity(); instances.len()];
    let size = bbox_diagonal(reference).max(f64::MIN_POSITIVE);
    for _ in 0..max_rounds.max(1) {
        let mut acc = vec![[0.0f64; 3]; np];
        for (x, t) in instances.iter().zip(transforms.iter_mut()) {
            *t = procrustes(x, &mean, weights, motion)?;
            for (a, p) in acc.iter_mut().zip(x) {
                let q = t.apply(*p);
                a[0] += q[0];
                a[1] += q[1];
                a[2] += q[2];
            }
        }
        let inv = 1.0 / instances.len().max(1) as f64;
        let new_mean: Vec<[f64; 3]> = acc.iter().map(|a| [a[0] * inv, a[1] * inv, a[2] * inv]).collect();
        // Fix the gauge: rigidly (no scale, so the mean cannot shrink) onto the reference.
        let g = procrustes(&new_mean, reference, weights, Motion::Rigid)?;
        let new_mean: Vec<[f64; 3]> = new_mean.iter().map(|&p| g.apply(p)).collect();
        let moved = new_mean
            .iter()
            .zip(&mean)
            .map(|(a, b)| crate::mesh::norm(crate::mesh::sub(*a, *b)))
            .fold(0.0, f64::max);
        mean = new_mean;
        if moved < 1e-9 * size {
            break;
        }
    }
    for (x, t) in instances.iter().zip(transforms.iter_mut()) {
        *t = procrustes(x, &mean, weights, motion)?;
    }
    Ok(GeneralizedAlignment { mean, transforms })
}

/// A rotation matrix from a unit axis and an angle (radians), row-major.
pub fn axis_angle(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let (x, y, z) = (axis[0] / n, axis[1] / n, axis[2] / n);
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_similarity(rng: &mut ChaCha8Rng) -> Similarity {
        let axis = [rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5];
        Similarity {
            scale: rng.random_range(0.2..5.0),
            rotation: axis_angle(axis, rng.random_range(-3.1..3.1)),
            translation: [
                rng.random_range(-500.0..500.0),
                rng.random_range(-500.0..500.0),
                rng.random_range(-500.0..500.0),
            ],
        }
    }

    fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| {
                [
                    rng.random_range(-100.0..100.0),
                    rng.random_range(-80.0..80.0),
                    rng.random_range(-30.0..30.0),
                ]
            })
            .collect()
    }

    #[test]
    fn recovers_random_similarities_at_several_sizes() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for &n in &[3usize, 10, 100, 10_000] {
            for _ in 0..10 {
                let truth = random_similarity(&mut rng);
                let src = random_points(&mut rng, n);
                let dst: Vec<_> = src.iter().map(|&p| truth.apply(p)).collect();
                let est = procrustes(&src, &dst, None, Motion::Similarity).unwrap();
                let tol = 1e-9 * (n as f64).sqrt() * 1000.0;
                assert!((est.scale - truth.scale).abs() < 1e-9 * truth.scale, "n={n}");
                for (a, b) in src.iter().map(|&p| est.apply(p)).zip(&dst) {
                    assert!(crate::mesh::norm(crate::mesh::sub(a, *b)) < tol, "n={n}");
                }
                for i in 0..3 {
                    for j in 0..3 {
                        assert!((est.rotation[i][j] - truth.rotation[i][j]).abs() < 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn rigid_keeps_unit_scale_and_proper_rotation() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = Similarity {
            scale: 1.0,
            ..random_similarity(&mut rng)
        };
        let src = random_points(&mut rng, 50);
        // A mirrored target must still give a proper rotation (det = +1).
        let dst: Vec<_> = src.iter().map(|&p| truth.apply([p[0], p[1], -p[2]])).collect();
        let est = procrustes(&src, &dst, None, Motion::Rigid).unwrap();
        assert_eq!(est.scale, 1.0);
        let r = est.rotation;
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        assert!((det - 1.0).abs() < 1e-12);
    }

    #[test]
    fn inverse_and_compose_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let t = random_similarity(&mut rng);
        let id = t.inverse().compose(&t);
        let p = [1.0, 2.0, 3.0];
        let q = id.apply(p);
        assert!(crate::mesh::norm(crate::mesh::sub(p, q)) < 1e-9);
    }

    #[test]
    fn robust_ignores_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let truth = random_similarity(&mut rng);
        let src = random_points(&mut rng, 400);
        let mut dst: Vec<_> = src.iter().map(|&p| truth.apply(p)).collect();
        for p in dst.iter_mut().take(80) {
            p[0] += rng.random_range(50.0..300.0);
            p[2] -= rng.random_range(50.0..300.0);
        }
        let plain = procrustes(&src, &dst, None, Motion::Similarity).unwrap();
        let robust = robust_procrustes(&src, &dst, None, Motion::Similarity, 10).unwrap();
        let err = |t: &Similarity| {
            src[80..]
                .iter()
                .zip(&dst[80..])
                .map(|(&a, &b)| crate::mesh::norm(crate::mesh::sub(t.apply(a), b)))
                .fold(0.0, f64::max)
        };
        assert!(err(&plain) > 1.0);
        assert!(err(&robust.transform) < 1e-6, "robust error {}", err(&robust.transform));
        assert!(robust.weights[..80].iter().all(|&w| w == 0.0));
    }

    #[test]
    fn refuses_degenerate_input() {
        let p = vec![[1.0, 1.0, 1.0]; 5];
        assert_eq!(procrustes(&p, &p, None, Motion::Rigid), Err(ProcrustesError::Degenerate));
        assert_eq!(
            procrustes(&p[..2], &p[..2], None, Motion::Rigid),
            Err(ProcrustesError::TooFewPoints(2))
        );
        assert!(matches!(
            procrustes(&p, &p[..2], None, Motion::Rigid),
            Err(ProcrustesError::SizeMismatch { .. })
        ));
    }
    #[test]
    fn generalized_procrustes_undoes_random_similarities() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for &n in &[5usize, 60, 2000] {
            let base = random_points(&mut rng, n);
            let truths: Vec<Similarity> = (0..12).map(|_| random_similarity(&mut rng)).collect();
            let instances: Vec<Vec<[f64; 3]>> = truths.iter().map(|t| base.iter().map(|&p| t.apply(p)).collect()).collect();
            let gpa = generalized_procrustes(&instances, &base, None, Motion::Similarity, 20).unwrap();
            for (x, t) in instances.iter().zip(&gpa.transforms) {
                for (p, q) in x.iter().zip(&base) {
                    assert!(crate::mesh::norm(crate::mesh::sub(t.apply(*p), *q)) < 1e-7, "n={n}");
                }
            }
            for (m, q) in gpa.mean.iter().zip(&base) {
                assert!(crate::mesh::norm(crate::mesh::sub(*m, *q)) < 1e-7);
            }
        }
    }
}
