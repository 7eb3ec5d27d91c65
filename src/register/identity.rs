//! The global model's identity space at the neutral expression, for registration: the mean
//! face, and weighted ridge fits of an identity to a partial set of template vertices (holes,
//! rejected correspondences get weight 0).
//!
//! Shape of identity `u` (`r_id` coefficients): `S(u) = A u + μ`, `A = W ×₃ u_exp^neutral`
//! (`3#V × r_id`), `μ` the model mean; model frame, mm. The fit is Eq. 4 with per-vertex
//! weights: `u = argmin Σ_v w_v ‖S_v(u) − t_v‖² + λ s_w² ‖u − ū‖²`, `s_w² = tr(AᵀWA)/r_id`.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

use crate::model::Model;

/// The identity space of a model (built once per registration).
pub struct IdentitySpace {
    /// `3#V × r_id`.
    a: Mat<f64>,
    /// `3#V` model mean.
    mean: Vec<f64>,
    /// Mean training identity (`r_id`).
    u_bar: Vec<f64>,
}

impl IdentitySpace {
    /// Solves the normal equations `(AᵀWA + λI) u = AᵀWb + λ ū` with `λ = prior · mean diag(AᵀWA)`
    /// (`ata`, `atb`: `r × r`, `r × 1`); the mean identity `ū` when the system is degenerate or
    /// the solution not finite.
    fn ridge_solve(&self, mut ata: Mat<f64>, mut atb: Mat<f64>, prior: f64) -> Vec<f64> {
        let r = ata.nrows();
        let s2 = (0..r).map(|c| ata[(c, c)]).sum::<f64>() / r.max(1) as f64;
        if !(s2 > 0.0 && s2.is_finite()) {
            return self.u_bar.clone();
        }
        let lambda = prior.max(1e-9) * s2;
        for c in 0..r {
            ata[(c, c)] += lambda;
            atb[(c, 0)] += lambda * self.u_bar[c];
        }
        match ata.llt(Side::Lower) {
            Ok(llt) => {
                let u = llt.solve(&atb);
                let u: Vec<f64> = (0..r).map(|c| u[(c, 0)]).collect();
                if u.iter().all(|x| x.is_finite()) {
                    u
                } else {
                    self.u_bar.clone()
                }
            }
            Err(_) => self.u_bar.clone(),
        }
    }

    /// The neutral-expression identity basis of `model`.
    pub fn new(model: &Model) -> IdentitySpace {
        let t = &model.global.tucker;
        let a = t.contract_expression(&t.expression_row(model.info.neutral));
        let r = t.rank_identity();
        let ni = t.u_identity.nrows().max(1);
        let u_bar = (0..r).map(|c| (0..t.u_identity.nrows()).map(|i| t.u_identity[(i, c)]).sum::<f64>() / ni as f64).collect();
        IdentitySpace { a, mean: model.global.mean.clone(), u_bar }
    }

    /// `#V` points of `S(u)`.
    pub fn shape(&self, u: &[f64]) -> Vec<[f64; 3]> {
        let mut s = self.mean.clone();
        for (c, &w) in u.iter().enumerate() {
            for (o, x) in s.iter_mut().zip(self.a.col_as_slice(c)) {
                *o += w * x;
            }
        }
        s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
    }

    /// The mean training identity's neutral face (`S(ū)`).
    pub fn mean_face(&self) -> Vec<[f64; 3]> {
        self.shape(&self.u_bar)
    }

    /// The mean identity coefficients `ū`.
    pub fn mean_identity(&self) -> &[f64] {
        &self.u_bar
    }

    /// Weighted ridge fit of the identity to `target` (`#V` points, model frame) with per-vertex
    /// weights `weights` (`#V`, ≥ 0) and prior weight `prior` (dimensionless, as
    /// `synth::global_fit`). Returns `ū` when no vertex has weight or the system is singular.
    pub fn fit(&self, target: &[[f64; 3]], weights: &[f64], prior: f64) -> Vec<f64> {
        let r = self.a.ncols();
        let f = self.a.nrows();
        if target.len() * 3 != f || weights.len() * 3 != f || r == 0 {
            return self.u_bar.clone();
        }
        let wa = Mat::<f64>::from_fn(f, r, |i, c| weights[i / 3].max(0.0) * self.a[(i, c)]);
        let mut rhs = Mat::<f64>::zeros(f, 1);
        for (v, t) in target.iter().enumerate() {
            for k in 0..3 {
                rhs[(3 * v + k, 0)] = weights[v].max(0.0) * (t[k] - self.mean[3 * v + k]);
            }
        }
        let ata = self.a.transpose() * &wa;
        let atb = self.a.transpose() * &rhs;
        self.ridge_solve(ata, atb, prior)
    }
}

/// One constraint of [`IdentitySpace::fit_constraints`] on template vertex `vertex`:
/// `weight · (nᵀ (S_v(u) − target))²` with a normal (point-to-plane), else
/// `weight · ‖S_v(u) − target‖²` (point-to-point).
#[derive(Clone, Copy, Debug)]
pub struct Constraint {
    pub vertex: u32,
    pub target: [f64; 3],
    pub normal: Option<[f64; 3]>,
    pub weight: f64,
}

impl IdentitySpace {
    /// The ridge fit of the identity under `constraints`: `argmin Σ constraints + λ s² ‖u − ū‖²`,
    /// `s² = tr(normal matrix)/r_id`. `ū` when there are none or the system is singular.
    pub fn fit_constraints(&self, constraints: &[Constraint], prior: f64) -> Vec<f64> {
        let r = self.a.ncols();
        let nv = self.a.nrows() / 3;
        let mut rows: Vec<f64> = Vec::new();
        let mut rhs: Vec<f64> = Vec::new();
        let mut w: Vec<f64> = Vec::new();
        for c in constraints {
            let v = c.vertex as usize;
            if v >= nv || c.weight.is_nan() || c.weight <= 0.0 {
                continue;
            }
            match c.normal {
                Some(n) => {
                    rows.extend((0..r).map(|j| (0..3).map(|k| n[k] * self.a[(3 * v + k, j)]).sum::<f64>()));
                    rhs.push((0..3).map(|k| n[k] * (c.target[k] - self.mean[3 * v + k])).sum());
                    w.push(c.weight);
                }
                None => {
                    for k in 0..3 {
                        rows.extend((0..r).map(|j| self.a[(3 * v + k, j)]));
                        rhs.push(c.target[k] - self.mean[3 * v + k]);
                        w.push(c.weight);
                    }
                }
            }
        }
        let m = w.len();
        if m == 0 || r == 0 {
            return self.u_bar.clone();
        }
        let a = Mat::<f64>::from_fn(m, r, |i, j| rows[i * r + j]);
        let wa = Mat::<f64>::from_fn(m, r, |i, j| w[i] * rows[i * r + j]);
        let b = Mat::<f64>::from_fn(m, 1, |i, _| w[i] * rhs[i]);
        let ata = a.transpose() * &wa;
        let atb = a.transpose() * &b;
        self.ridge_solve(ata, atb, prior)
    }
}

/// Weights and rounds of [`fit_to_scan`].
#[derive(Clone, Copy, Debug)]
pub struct ScanFitWeights {
    /// Ridge weight of the identity (dimensionless, as `synth::global_fit`).
    pub prior: f64,
    /// All landmarks together, relative to all accepted correspondences.
    pub landmark_weight: f64,
    /// The surface's point-to-point pull relative to its point-to-plane term.
    pub point_weight: f64,
    pub iterations: usize,
}

/// The result of [`fit_to_scan`].
pub struct ScanFit {
    /// `#V` points of the fitted identity, placed by `placement` (model frame).
    pub points: Vec<[f64; 3]>,
    /// Identity coefficients.
    pub u: Vec<f64>,
    /// Similarity placing `S(u)` onto the scan (model frame → model frame).
    pub placement: crate::mesh::procrustes::Similarity,
    pub iterations: usize,
}

/// Fits the identity space to the scan (model-based ICP): alternately closest points of the
/// current shape, a similarity placing the shape onto them, and a weighted identity fit.
/// `landmarks`: `(template vertex, model-frame point)`.
pub fn fit_to_scan(
    space: &IdentitySpace,
    template: &crate::mesh::Mesh,
    target: &crate::register::surface::Target<'_>,
    landmarks: &[(u32, [f64; 3])],
    rule: &crate::register::surface::Rejection,
    weights: &ScanFitWeights,
) -> ScanFit {
    let ScanFitWeights { prior, landmark_weight, point_weight, iterations } = *weights;
    use crate::mesh::procrustes::{procrustes, Motion, Similarity};
    let mut u = space.mean_identity().to_vec();
    let mut placement = Similarity::identity();
    let n = template.n_vertices();
    let mut done = 0;
    for it in 0..iterations {
        // Wide acceptance first (the initial alignment may be a few mm off), then the rule's.
        let rule = &crate::register::surface::Rejection { min_distance_mm: rule.min_distance_mm.max(8.0 * 0.6f64.powi(it as i32)), ..*rule };
        let placed: Vec<[f64; 3]> = space.shape(&u).into_iter().map(|p| placement.apply(p)).collect();
        let normals = crate::mesh::normals::vertex_normals_for(template, &placed);
        let corr = target.correspond(&placed, &normals, rule);
        let n_valid = corr.valid.iter().filter(|&&v| v).count();
        let wl = if landmarks.is_empty() { 0.0 } else { landmark_weight * n_valid.max(n / 10) as f64 / landmarks.len() as f64 };
        // In the placement's frame: point-to-plane rows for the surface (tangential motion is
        // free, so the landmarks and the prior can move the face along the surface in one
        // step), a weak point-to-point pull, and the landmarks point-to-point.
        let inv = placement.inverse();
        let mut cs = Vec::with_capacity(2 * n_valid + landmarks.len());
        for (v, h) in corr.hits.iter().enumerate() {
            if !corr.valid[v] {
                continue;
            }
            let t = inv.apply(h.point);
            let normal = (h.normal != [0.0; 3]).then(|| inv.rotate(h.normal));
            cs.push(Constraint { vertex: v as u32, target: t, normal, weight: 1.0 });
            cs.push(Constraint { vertex: v as u32, target: t, normal: None, weight: point_weight });
        }
        for &(l, p) in landmarks {
            cs.push(Constraint { vertex: l, target: inv.apply(p), normal: None, weight: wl });
        }
        u = space.fit_constraints(&cs, prior);
        // The placement of the new shape (point-to-point: landmarks and the weak surface pull).
        let shape = space.shape(&u);
        let (mut src, mut dst, mut w) = (Vec::new(), Vec::new(), Vec::new());
        for c in &cs {
            if c.normal.is_none() && (c.vertex as usize) < n {
                src.push(shape[c.vertex as usize]);
                dst.push(placement.apply(c.target));
                w.push(c.weight);
            }
        }
        match procrustes(&src, &dst, Some(&w), Motion::Similarity) {
            Ok(t) => placement = t,
            Err(_) => break,
        }
        done += 1;
    }
    let points = space.shape(&u).into_iter().map(|p| placement.apply(p)).collect();
    ScanFit { points, u, placement, iterations: done }
}

/// The identity fit of a registered shape `points` (`#V`, model frame) over the vertices with
/// positive `weights`: similarity placement and identity, alternated `rounds` times.
pub fn fit_to_points(space: &IdentitySpace, points: &[[f64; 3]], weights: &[f64], prior: f64, rounds: usize) -> Vec<[f64; 3]> {
    use crate::mesh::procrustes::{procrustes, Motion, Similarity};
    // The identity first, in the frame the points are in (the identity space has its own size
    // and position modes), then the placement, alternated.
    let mut placement = Similarity::identity();
    let mut u = space.fit(points, weights, prior);
    for _ in 1..rounds.max(1) {
        let shape = space.shape(&u);
        if let Ok(t) = procrustes(&shape, points, Some(weights), Motion::Similarity) {
            placement = t;
        }
        let inv = placement.inverse();
        let local: Vec<[f64; 3]> = points.iter().map(|&p| inv.apply(p)).collect();
        u = space.fit(&local, weights, prior);
    }
    space.shape(&u).into_iter().map(|p| placement.apply(p)).collect()
}
