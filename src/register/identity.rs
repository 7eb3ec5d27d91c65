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
    /// Standard deviation of each coefficient over the training identities (`r_id`).
    u_spread: Vec<f64>,
    /// `AᵀA` (`r_id × r_id`), computed on first use by [`IdentitySpace::posed_system`].
    gram: std::sync::OnceLock<Mat<f64>>,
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
        let u_bar: Vec<f64> = (0..r)
            .map(|c| (0..t.u_identity.nrows()).map(|i| t.u_identity[(i, c)]).sum::<f64>() / ni as f64)
            .collect();
        let u_spread = (0..r)
            .map(|c| {
                ((0..t.u_identity.nrows())
                    .map(|i| (t.u_identity[(i, c)] - u_bar[c]).powi(2))
                    .sum::<f64>()
                    / ni as f64)
                    .sqrt()
            })
            .collect();
        IdentitySpace {
            a,
            mean: model.global.mean.clone(),
            u_bar,
            u_spread,
            gram: std::sync::OnceLock::new(),
        }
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

    /// How far identity `u` lies from the training identities: the RMS over coefficients of
    /// `(u_c − ū_c) / σ_c`, `σ_c` the spread of the training identities' coefficient `c` (a
    /// training identity is ≈ 1 on average). `None` without spread (one training identity).
    pub fn plausibility(&self, u: &[f64]) -> Option<f64> {
        let (mut acc, mut count) = (0.0, 0usize);
        for (c, (&x, &s)) in u.iter().zip(&self.u_spread).enumerate() {
            if s > 1e-12 {
                acc += ((x - self.u_bar[c]) / s).powi(2);
                count += 1;
            }
        }
        (count > 0).then(|| (acc / count as f64).sqrt())
    }

    /// The basis `A` (`3#V × r_id`, rows `3v..3v+3` are vertex `v`'s x, y, z).
    pub fn basis(&self) -> &Mat<f64> {
        &self.a
    }

    /// The mean identity coefficients `ū`.
    pub fn mean_identity(&self) -> &[f64] {
        &self.u_bar
    }

    /// Weighted ridge fit of the identity to `target` (`#V` points, model frame) with per-vertex
    /// weights `weights` (`#V`, ≥ 0) and prior weight `prior` (dimensionless, as
    /// `model::global_fit`). Returns `ū` when no vertex has weight or the system is singular.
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

/// One constraint of [`IdentitySpace::fit_constraints_posed`] on template vertex `vertex`:
/// `weight · (nᵀ (S_v(u) − target))²` with a normal (point-to-plane), else
/// `weight · ‖S_v(u) − target‖²` (point-to-point).
#[derive(Clone, Copy, Debug)]
pub struct Constraint {
    /// Template vertex `v` (0-based, `< #V`) the constraint acts on; out of range: ignored.
    pub vertex: u32,
    /// Where `S_v(u)` should be, model frame (mm).
    pub target: [f64; 3],
    /// Unit normal `n` of the target surface (point-to-plane), or `None` (point-to-point).
    pub normal: Option<[f64; 3]>,
    /// Weight of the constraint (dimensionless, `≥ 0`); zero or non-finite: ignored.
    pub weight: f64,
}

/// One landmark's part of a [`PosedSystem`] (for the cross-validation): its normal-equation
/// terms and its rows `(coefficients, rhs)`, weight included in the terms only.
struct LandmarkTerm {
    ata: Mat<f64>,
    atb: Mat<f64>,
    rows: Vec<(Vec<f64>, f64)>,
}

/// The linearised system of [`IdentitySpace::fit_constraints_posed`]: unknowns `[u (r_id),
/// σ, ω (3), τ (3)]`, normal matrix and right-hand side, and the centre `c` of the rotation.
#[derive(Clone)]
pub struct PosedSystem {
    /// Normal matrix `AᵀA` of the weighted rows, `(r_id + 7) × (r_id + 7)`, without the ridge.
    pub ata: Mat<f64>,
    /// Right-hand side `Aᵀb`, `(r_id + 7) × 1`.
    pub atb: Mat<f64>,
    /// Centre `c` of the rotation and scale: the centroid of `S(u_now)`, model frame (mm).
    pub centre: [f64; 3],
    /// Number of usable constraints gathered (each 1 or 3 rows); 0: nothing to solve.
    pub rows: usize,
}

impl IdentitySpace {
    /// The coefficients of the linearised rows of one constraint (`1` row point-to-plane, `3`
    /// point-to-point) at the current shape `s0` around `c`: `(row, rhs)` pairs.
    fn posed_rows(&self, con: &Constraint, s0: &[[f64; 3]], c: [f64; 3], mut each: impl FnMut(&[f64], f64)) {
        let r = self.a.ncols();
        let v = con.vertex as usize;
        let d = [s0[v][0] - c[0], s0[v][1] - c[1], s0[v][2] - c[2]];
        let mut row = vec![0.0f64; r + 7];
        // A row `nᵀ (A_v u + σ d + ω × d + τ) = nᵀ (target − μ_v)` for direction `n`.
        let mut push = |n: [f64; 3]| {
            for (j, o) in row.iter_mut().enumerate().take(r) {
                *o = (0..3).map(|k| n[k] * self.a[(3 * v + k, j)]).sum();
            }
            row[r] = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
            // nᵀ (ω × d) = ω · (d × n).
            row[r + 1] = d[1] * n[2] - d[2] * n[1];
            row[r + 2] = d[2] * n[0] - d[0] * n[2];
            row[r + 3] = d[0] * n[1] - d[1] * n[0];
            row[r + 4..r + 7].copy_from_slice(&n);
            let rhs: f64 = (0..3).map(|k| n[k] * (con.target[k] - self.mean[3 * v + k])).sum();
            each(&row, rhs);
        };
        match con.normal {
            Some(n) => push(n),
            None => {
                push([1.0, 0.0, 0.0]);
                push([0.0, 1.0, 0.0]);
                push([0.0, 0.0, 1.0]);
            }
        }
    }

    fn usable(&self, con: &Constraint) -> bool {
        (con.vertex as usize) < self.a.nrows() / 3 && con.weight > 0.0 && con.weight.is_finite()
    }

    /// The normal equations of the Gauss–Newton step of identity and pose under `constraints`,
    /// linearised at `S(u_now)` (see [`IdentitySpace::fit_constraints_posed`]).
    ///
    /// Vertex `v`'s rows are `nᵀ J_v` with `J_v = [A_v, P_v]` (`3 × (r_id + 7)`: its identity
    /// block and the pose block `P_v = [d, −[d]ₓ, I]`, `d = S_v(u_now) − c`), so the system is
    /// `Σ_v J_vᵀ M_v J_v` with `M_v = p_v I + Σ w n nᵀ` (`p_v` the summed point-to-point
    /// weights, the sum over its point-to-plane constraints), and the right-hand side
    /// `Σ_v J_vᵀ m_v`, `m_v = Σ w N (t − μ_v)` (`N` = `n nᵀ` or `I`). Built blockwise instead of
    /// row by row: the identity block as `p̂ AᵀA` (the product computed once per space, `p̂`
    /// the median `p_v`) corrected by the vertices whose `p_v` differs, plus `BᵀB` of the
    /// point-to-plane rows `B = nᵀ A_v`; the pose blocks from `Q_v = M_v P_v` (one `r_id × 7`
    /// product). The same sums as the rows' `AᵀA`, in another order.
    pub fn posed_system(&self, constraints: &[Constraint], u_now: &[f64]) -> PosedSystem {
        let r = self.a.ncols();
        let cols = r + 7;
        let s0 = self.shape(u_now);
        let nv = s0.len();
        let mut c = [0.0f64; 3];
        for p in &s0 {
            for k in 0..3 {
                c[k] += p[k] / nv.max(1) as f64;
            }
        }
        // Per vertex: point-to-point weight, summed plane outer products, right-hand side.
        let mut point = vec![0.0f64; nv];
        let mut plane_outer = vec![[0.0f64; 6]; nv];
        let mut m = vec![[0.0f64; 3]; nv];
        let mut planes: Vec<(usize, [f64; 3])> = Vec::new();
        let mut count = 0;
        for con in constraints.iter().filter(|c| self.usable(c)) {
            let v = con.vertex as usize;
            let w = con.weight;
            let e = [
                con.target[0] - self.mean[3 * v],
                con.target[1] - self.mean[3 * v + 1],
                con.target[2] - self.mean[3 * v + 2],
            ];
            match con.normal {
                Some(n) => {
                    let ne = n[0] * e[0] + n[1] * e[1] + n[2] * e[2];
                    for k in 0..3 {
                        m[v][k] += w * n[k] * ne;
                    }
                    let o = &mut plane_outer[v];
                    let pairs = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)];
                    for (slot, (i, j)) in pairs.into_iter().enumerate() {
                        o[slot] += w * n[i] * n[j];
                    }
                    let sw = w.sqrt();
                    planes.push((v, [sw * n[0], sw * n[1], sw * n[2]]));
                }
                None => {
                    point[v] += w;
                    for k in 0..3 {
                        m[v][k] += w * e[k];
                    }
                }
            }
            count += 1;
        }
        let mut ata = Mat::<f64>::zeros(cols, cols);
        let mut atb = Mat::<f64>::zeros(cols, 1);
        if count > 0 && r > 0 {
            self.identity_block(&point, &planes, &mut ata);
            // Q_v = M_v P_v (3 × 7 per vertex, stacked), then Aᵀ Q and Σ P_vᵀ Q_v.
            let mut q = Mat::<f64>::zeros(3 * nv, 7);
            let mut mm = Mat::<f64>::zeros(3 * nv, 1);
            let mut pose = [[0.0f64; 7]; 7];
            let mut pose_rhs = [0.0f64; 7];
            for v in 0..nv {
                let o = plane_outer[v];
                let pv = point[v];
                if pv == 0.0 && o == [0.0; 6] {
                    continue;
                }
                let mv = [[pv + o[0], o[1], o[3]], [o[1], pv + o[2], o[4]], [o[3], o[4], pv + o[5]]];
                let d = [s0[v][0] - c[0], s0[v][1] - c[1], s0[v][2] - c[2]];
                let pmat = pose_block(d);
                let mut qv = [[0.0f64; 7]; 3];
                for i in 0..3 {
                    for j in 0..7 {
                        qv[i][j] = (0..3).map(|k| mv[i][k] * pmat[k][j]).sum();
                        q[(3 * v + i, j)] = qv[i][j];
                    }
                    mm[(3 * v + i, 0)] = m[v][i];
                }
                for i in 0..7 {
                    for j in 0..7 {
                        pose[i][j] += (0..3).map(|k| pmat[k][i] * qv[k][j]).sum::<f64>();
                    }
                    pose_rhs[i] += (0..3).map(|k| pmat[k][i] * m[v][k]).sum::<f64>();
                }
            }
            let cross = self.a.transpose() * &q;
            let rhs_id = self.a.transpose() * &mm;
            for i in 0..r {
                for j in 0..7 {
                    ata[(i, r + j)] = cross[(i, j)];
                    ata[(r + j, i)] = cross[(i, j)];
                }
                atb[(i, 0)] = rhs_id[(i, 0)];
            }
            for i in 0..7 {
                for j in 0..7 {
                    ata[(r + i, r + j)] = pose[i][j];
                }
                atb[(r + i, 0)] = pose_rhs[i];
            }
        }
        PosedSystem {
            ata,
            atb,
            centre: c,
            rows: count,
        }
    }

    /// Adds the identity block `Σ_v p_v A_vᵀ A_v + BᵀB` of [`IdentitySpace::posed_system`] to
    /// `ata`'s top-left `r_id × r_id`: `p̂ AᵀA` with `p̂` the median of `point` (`#V`
    /// point-to-point weights), plus `(p_v − p̂) A_vᵀA_v` of the vertices that differ from it
    /// (so the work follows the smaller of the accepted and rejected sets), plus the
    /// point-to-plane rows `B` (`planes`: vertex and `√w n`).
    fn identity_block(&self, point: &[f64], planes: &[(usize, [f64; 3])], ata: &mut Mat<f64>) {
        use faer::linalg::matmul::triangular::{matmul, BlockStructure};
        use faer::{Accum, Par};
        let r = self.a.ncols();
        // The products' lower triangles, accumulated, then mirrored into `ata`.
        let mut block = Mat::<f64>::zeros(r, r);
        let lower = |dst: &mut Mat<f64>, rows: faer::MatRef<'_, f64>, alpha: f64| {
            matmul(
                dst.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                rows.transpose(),
                BlockStructure::Rectangular,
                rows,
                BlockStructure::Rectangular,
                alpha,
                Par::Seq,
            )
        };
        let mut sorted = point.to_vec();
        let mid = sorted.len() / 2;
        let p_hat = if sorted.is_empty() {
            0.0
        } else {
            *sorted.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        if p_hat != 0.0 {
            let g = self.gram.get_or_init(|| self.a.transpose() * &self.a);
            for i in 0..r {
                for j in 0..=i {
                    block[(i, j)] += p_hat * g[(i, j)];
                }
            }
        }
        // The vertices off the median, split by the sign of their correction.
        for sign in [1.0, -1.0] {
            let off: Vec<(usize, f64)> = point
                .iter()
                .enumerate()
                .filter(|(_, &p)| (p - p_hat) * sign > 0.0)
                .map(|(v, &p)| (v, ((p - p_hat) * sign).sqrt()))
                .collect();
            if off.is_empty() {
                continue;
            }
            let rows = Mat::<f64>::from_fn(3 * off.len(), r, |i, j| off[i / 3].1 * self.a[(3 * off[i / 3].0 + i % 3, j)]);
            lower(&mut block, rows.as_ref(), sign);
        }
        if !planes.is_empty() {
            let mut b = Mat::<f64>::zeros(planes.len(), r);
            for j in 0..r {
                let col = self.a.col_as_slice(j);
                for (i, &(v, n)) in planes.iter().enumerate() {
                    b[(i, j)] = n[0] * col[3 * v] + n[1] * col[3 * v + 1] + n[2] * col[3 * v + 2];
                }
            }
            lower(&mut block, b.as_ref(), 1.0);
        }
        for i in 0..r {
            for j in 0..=i {
                ata[(i, j)] += block[(i, j)];
                if i != j {
                    ata[(j, i)] += block[(i, j)];
                }
            }
        }
    }

    /// Solves a [`PosedSystem`] with the ridge `λ s² ‖u − ū‖²` on the identity only (`s²` the
    /// mean identity diagonal; the pose is free up to a 1e-9 relative damping). Returns the
    /// unknowns `[u, σ, ω, τ]`; `None` when singular.
    pub fn solve_posed(&self, sys: &PosedSystem, prior: f64) -> Option<Vec<f64>> {
        let r = self.a.ncols();
        let cols = r + 7;
        if sys.rows == 0 || r == 0 {
            return None;
        }
        let s2 = (0..r).map(|j| sys.ata[(j, j)]).sum::<f64>() / r as f64;
        if !(s2 > 0.0 && s2.is_finite()) {
            return None;
        }
        let (mut ata, mut atb) = (sys.ata.clone(), sys.atb.clone());
        let lambda = prior.max(1e-9) * s2;
        for j in 0..r {
            ata[(j, j)] += lambda;
            atb[(j, 0)] += lambda * self.u_bar[j];
        }
        for j in r..cols {
            ata[(j, j)] += 1e-9 * ata[(j, j)].max(1e-12);
        }
        let x = ata.llt(Side::Lower).ok()?.solve(&atb);
        let x: Vec<f64> = (0..cols).map(|j| x[(j, 0)]).collect();
        x.iter().all(|v| v.is_finite()).then_some(x)
    }

    /// The similarity `δ(x) = c + (1 + σ) R(ω) (x − c) + τ` of a solution of [`solve_posed`].
    fn posed_delta(&self, x: &[f64], c: [f64; 3]) -> crate::mesh::procrustes::Similarity {
        use crate::mesh::procrustes::{axis_angle, Similarity};
        let r = self.a.ncols();
        let w = [x[r + 1], x[r + 2], x[r + 3]];
        let angle = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        let rotation = if angle > 1e-15 {
            axis_angle(w, angle)
        } else {
            Similarity::identity().rotation
        };
        let scale = (1.0 + x[r]).clamp(0.5, 2.0);
        let rc = Similarity {
            scale,
            rotation,
            translation: [0.0; 3],
        }
        .apply(c);
        Similarity {
            scale,
            rotation,
            translation: [c[0] - rc[0] + x[r + 4], c[1] - rc[1] + x[r + 5], c[2] - rc[2] + x[r + 6]],
        }
    }

    /// One Gauss–Newton step of the identity *and* a small similarity together under
    /// `constraints` (in the current placement's frame): the placed shape is `δ(S(u))`,
    /// `δ(x) = c + (1 + σ) R(ω) (x − c) + τ`, linearised at `δ = id` around the current shape
    /// `S(u_now)` (`c` its centroid). Returns `(u, δ)`; `None` when there are no constraints or
    /// the system is singular.
    pub fn fit_constraints_posed(
        &self,
        constraints: &[Constraint],
        u_now: &[f64],
        prior: f64,
    ) -> Option<(Vec<f64>, crate::mesh::procrustes::Similarity)> {
        let sys = self.posed_system(constraints, u_now);
        let x = self.solve_posed(&sys, prior)?;
        Some((x[..self.a.ncols()].to_vec(), self.posed_delta(&x, sys.centre)))
    }

    /// Cross-validation of the identity prior over the landmarks: the surface rows `surface`
    /// and landmark rows `landmarks` linearised at `S(u_now)`; per fold (landmark `i` in fold
    /// `i mod folds`) the step is solved without the fold's landmarks and the distance of each
    /// withheld landmark from its target measured. Returns the mean withheld distance per
    /// candidate prior (model mm).
    pub fn landmark_cv(
        &self,
        surface: &[Constraint],
        landmarks: &[Constraint],
        u_now: &[f64],
        candidates: &[f64],
        folds: usize,
    ) -> Vec<f64> {
        let base = self.posed_system(surface, u_now);
        let s0 = self.shape(u_now);
        let c = base.centre;
        let cols = self.a.ncols() + 7;
        // Each landmark's own contribution to the normal equations, and its rows.
        let per: Vec<LandmarkTerm> = landmarks
            .iter()
            .filter(|l| self.usable(l))
            .map(|l| {
                let (mut ata, mut atb, mut rows) = (Mat::<f64>::zeros(cols, cols), Mat::<f64>::zeros(cols, 1), Vec::new());
                self.posed_rows(l, &s0, c, |row, rhs| {
                    for i in 0..cols {
                        for j in 0..cols {
                            ata[(i, j)] += l.weight * row[i] * row[j];
                        }
                        atb[(i, 0)] += l.weight * row[i] * rhs;
                    }
                    rows.push((row.to_vec(), rhs));
                });
                LandmarkTerm { ata, atb, rows }
            })
            .collect();
        let folds = folds.clamp(2, per.len().max(2));
        candidates
            .iter()
            .map(|&prior| {
                let (mut sum, mut count) = (0.0, 0usize);
                for f in 0..folds {
                    let mut sys = PosedSystem {
                        rows: base.rows + 1,
                        ..base.clone()
                    };
                    for (i, t) in per.iter().enumerate() {
                        if i % folds != f {
                            sys.ata += &t.ata;
                            sys.atb += &t.atb;
                        }
                    }
                    let Some(x) = self.solve_posed(&sys, prior) else {
                        return f64::INFINITY;
                    };
                    for t in per.iter().enumerate().filter(|(i, _)| i % folds == f).map(|(_, t)| t) {
                        let d2: f64 = t
                            .rows
                            .iter()
                            .map(|(row, rhs)| (row.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() - rhs).powi(2))
                            .sum();
                        sum += d2.sqrt();
                        count += 1;
                    }
                }
                sum / count.max(1) as f64
            })
            .collect()
    }
}

/// The pose block `P = [d, −[d]ₓ, I]` (`3 × 7`) of a vertex at `d` from the centre: row `k` holds
/// the coefficients of `[σ, ω, τ]` in coordinate `k` of `σ d + ω × d + τ`.
fn pose_block(d: [f64; 3]) -> [[f64; 7]; 3] {
    [
        [d[0], 0.0, d[2], -d[1], 1.0, 0.0, 0.0],
        [d[1], -d[2], 0.0, d[0], 0.0, 1.0, 0.0],
        [d[2], d[1], -d[0], 0.0, 0.0, 0.0, 1.0],
    ]
}

/// Weights and rounds of [`fit_to_scan`].
#[derive(Clone, Copy, Debug)]
pub struct ScanFitWeights<'a> {
    /// Ridge weight of the identity (dimensionless, as `model::global_fit`) for the first
    /// `iterations` rounds.
    pub prior: f64,
    /// All landmarks together, relative to all accepted correspondences.
    pub landmark_weight: f64,
    /// The surface's point-to-point pull relative to its point-to-plane term.
    pub point_weight: f64,
    /// Rounds (correspondences + Gauss–Newton step) at `prior` before the cross-validation.
    pub iterations: usize,
    /// Candidate priors for the landmark cross-validation after those rounds (empty: none).
    pub prior_candidates: &'a [f64],
    /// Rounds at the chosen prior.
    pub prior_rounds: usize,
    /// Capture range: the adaptive rejection threshold never goes below this (mm) in round 0…
    pub capture_mm: f64,
    /// … and below `capture_mm · capture_decay^round` in later rounds (never below the rule's
    /// own floor; 1: the same range in every round).
    pub capture_decay: f64,
}

/// Fewest landmarks for which the prior is cross-validated.
pub const MIN_CV_LANDMARKS: usize = 10;

/// Folds of the landmark cross-validation.
const CV_FOLDS: usize = 5;

/// One candidate of the prior's cross-validation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PriorScore {
    /// The candidate ridge weight (dimensionless, as [`ScanFitWeights::prior`]).
    pub prior: f64,
    /// Mean distance of the withheld landmarks from their targets (model mm).
    pub withheld_mm: f64,
}

/// The result of [`fit_to_scan`].
pub struct ScanFit {
    /// `#V` points of the fitted identity, placed by `placement` (model frame).
    pub points: Vec<[f64; 3]>,
    /// Identity coefficients.
    pub u: Vec<f64>,
    /// Similarity placing `S(u)` onto the scan (model frame → model frame).
    pub placement: crate::mesh::procrustes::Similarity,
    /// Rounds actually run (fewer than planned when a step was singular).
    pub iterations: usize,
    /// The prior of the last rounds.
    pub prior: f64,
    /// The cross-validation (empty when not run).
    pub prior_cv: Vec<PriorScore>,
}

/// The weight of each of `landmarks` landmarks so that together they weigh `relative` times
/// the accepted correspondences (`valid`, one per template vertex; at least a tenth of the
/// vertices count, so a scan with few accepted ones does not hand the fit to the clicks).
pub fn landmark_weight(relative: f64, valid: &[bool], landmarks: usize) -> f64 {
    if landmarks == 0 {
        return 0.0;
    }
    let n_valid = valid.iter().filter(|&&v| v).count();
    relative * n_valid.max(valid.len() / 10) as f64 / landmarks as f64
}

/// Fits the identity space to the scan (model-based ICP). Per round: closest points of the
/// current shape, then one Gauss–Newton step of the identity and a small similarity together
/// ([`IdentitySpace::fit_constraints_posed`]) under point-to-plane rows for every accepted
/// correspondence, a weak point-to-point pull and the landmarks point-to-point.
///
/// The ridge weight matters most for a face the model has not seen: too weak and the few
/// training identities are bent to wrong correspondences, too strong and the face stays near
/// the mean — and where the balance lies depends on the model (how many identities, how far
/// the face). So after `iterations` rounds at `prior`, the prior is chosen for *this* scan by
/// cross-validation over the landmarks (the only true correspondences there are): the last
/// round's system is re-solved without each fold of landmarks, for every candidate, and the
/// candidate placing the withheld landmarks best wins; `prior_rounds` more rounds follow at it.
/// `landmarks`: `(template vertex, model-frame point)`.
pub fn fit_to_scan(
    space: &IdentitySpace,
    template: &crate::mesh::Mesh,
    target: &crate::register::surface::Target<'_>,
    landmarks: &[(u32, [f64; 3])],
    rule: &crate::register::surface::Rejection,
    weights: &ScanFitWeights<'_>,
) -> ScanFit {
    use crate::mesh::procrustes::Similarity;
    let n = template.n_vertices();
    let mut u = space.mean_identity().to_vec();
    let mut placement = Similarity::identity();
    let mut prior = weights.prior;
    let mut prior_cv = Vec::new();
    let mut done = 0;
    let cross_validate = !weights.prior_candidates.is_empty() && landmarks.len() >= MIN_CV_LANDMARKS;
    let total = weights.iterations + if cross_validate { weights.prior_rounds } else { 0 };
    for it in 0..total {
        // Wide acceptance (the initial alignment may be a few mm off, and a neck held at
        // another angle than the mean face's lies farther than the rule's floor from it).
        let rule = &crate::register::surface::Rejection {
            min_distance_mm: rule.min_distance_mm.max(weights.capture_mm * weights.capture_decay.powi(it as i32)),
            ..*rule
        };
        let placed: Vec<[f64; 3]> = space.shape(&u).into_iter().map(|p| placement.apply(p)).collect();
        let normals = crate::mesh::normals::vertex_normals_for(template, &placed);
        let corr = target.correspond(&placed, &normals, rule);
        let wl = landmark_weight(weights.landmark_weight, &corr.valid, landmarks.len());
        // In the placement's frame: point-to-plane rows for the surface (tangential motion is
        // free, so the landmarks and the prior can move the face along the surface in one
        // step), a weak point-to-point pull, and the landmarks point-to-point.
        let inv = placement.inverse();
        let mut surface = Vec::with_capacity(2 * n);
        for (v, h) in corr.hits.iter().enumerate() {
            if !corr.valid[v] {
                continue;
            }
            let t = inv.apply(h.point);
            let normal = (h.normal != [0.0; 3]).then(|| inv.rotate(h.normal));
            surface.push(Constraint {
                vertex: v as u32,
                target: t,
                normal,
                weight: 1.0,
            });
            surface.push(Constraint {
                vertex: v as u32,
                target: t,
                normal: None,
                weight: weights.point_weight,
            });
        }
        let marks: Vec<Constraint> = landmarks
            .iter()
            .map(|&(l, p)| Constraint {
                vertex: l,
                target: inv.apply(p),
                normal: None,
                weight: wl,
            })
            .collect();
        if cross_validate && it == weights.iterations {
            let cv = space.landmark_cv(&surface, &marks, &u, weights.prior_candidates, CV_FOLDS);
            prior_cv = weights
                .prior_candidates
                .iter()
                .zip(&cv)
                .map(|(&prior, &withheld_mm)| PriorScore { prior, withheld_mm })
                .collect();
            if let Some(best) = prior_cv
                .iter()
                .filter(|s| s.withheld_mm.is_finite())
                .min_by(|a, b| a.withheld_mm.total_cmp(&b.withheld_mm))
            {
                prior = best.prior;
            }
        }
        let mut cs = surface;
        cs.extend(marks);
        match space.fit_constraints_posed(&cs, &u, prior) {
            Some((nu, delta)) => {
                u = nu;
                placement = placement.compose(&delta);
            }
            None => break,
        }
        done += 1;
    }
    let points = space.shape(&u).into_iter().map(|p| placement.apply(p)).collect();
    ScanFit {
        points,
        u,
        placement,
        iterations: done,
        prior,
        prior_cv,
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::procedural::{generate, GeneratorConfig};
    use crate::mesh::procrustes::{axis_angle, Similarity};
    use crate::model::{train, TrainSettings};

    fn space() -> (Model, IdentitySpace) {
        let ds = generate(&GeneratorConfig {
            identities: 8,
            expressions: 2,
            vertices: 1000,
            seed: 5,
        })
        .unwrap();
        let model = train(
            &ds,
            &TrainSettings {
                patches: 4,
                ..Default::default()
            },
        )
        .unwrap();
        let space = IdentitySpace::new(&model);
        (model, space)
    }

    fn training_u(model: &Model, j: usize) -> Vec<f64> {
        let t = &model.global.tucker;
        (0..t.rank_identity()).map(|c| t.u_identity[(j, c)]).collect()
    }

    #[test]
    fn the_blockwise_system_equals_the_sum_over_its_rows() {
        let (model, space) = space();
        let u_now = training_u(&model, 2);
        let shape = space.shape(&u_now);
        let nv = shape.len();
        // Mixed constraints: point-to-plane and point-to-point at most vertices, several on one
        // vertex, heavy landmarks, a rejected band (no constraint), an ignored out-of-range one.
        let mut cs = Vec::new();
        for (v, p) in shape.iter().enumerate() {
            if v % 7 == 3 {
                continue;
            }
            let f = v as f64;
            let t = [p[0] + (0.3 * f).sin(), p[1] + (0.7 * f).cos(), p[2] + 0.1 * (1.3 * f).sin()];
            let n0 = [(0.2 * f).sin(), (0.5 * f).cos(), 1.0];
            let n = crate::mesh::scale(n0, 1.0 / crate::mesh::norm(n0));
            cs.push(Constraint {
                vertex: v as u32,
                target: t,
                normal: Some(n),
                weight: 1.0,
            });
            cs.push(Constraint {
                vertex: v as u32,
                target: t,
                normal: None,
                weight: 0.2,
            });
            if v % 97 == 0 {
                cs.push(Constraint {
                    vertex: v as u32,
                    target: [t[0] + 1.0, t[1], t[2]],
                    normal: None,
                    weight: 40.0,
                });
            }
        }
        cs.push(Constraint {
            vertex: nv as u32 + 5,
            target: [0.0; 3],
            normal: None,
            weight: 1.0,
        });
        let sys = space.posed_system(&cs, &u_now);
        // The reference: every row written out.
        let cols = space.a.ncols() + 7;
        let (mut ata, mut atb, mut rows) = (Mat::<f64>::zeros(cols, cols), Mat::<f64>::zeros(cols, 1), 0);
        for con in cs.iter().filter(|c| space.usable(c)) {
            space.posed_rows(con, &shape, sys.centre, |row, b| {
                for i in 0..cols {
                    for j in 0..cols {
                        ata[(i, j)] += con.weight * row[i] * row[j];
                    }
                    atb[(i, 0)] += con.weight * row[i] * b;
                }
            });
            rows += 1;
        }
        assert_eq!(sys.rows, rows);
        let scale = (0..cols).map(|i| ata[(i, i)].abs()).fold(0.0, f64::max);
        for i in 0..cols {
            for j in 0..cols {
                assert!(
                    (sys.ata[(i, j)] - ata[(i, j)]).abs() <= 1e-10 * scale,
                    "ata ({i}, {j}): {} vs {}",
                    sys.ata[(i, j)],
                    ata[(i, j)]
                );
            }
            let bs = (0..cols).map(|k| atb[(k, 0)].abs()).fold(0.0, f64::max);
            assert!((sys.atb[(i, 0)] - atb[(i, 0)]).abs() <= 1e-10 * bs, "atb {i}");
        }
    }

    #[test]
    fn gauss_newton_recovers_identity_and_pose() {
        let (model, space) = space();
        let u_true = training_u(&model, 3);
        let delta = Similarity {
            scale: 1.02,
            rotation: axis_angle([0.3, 1.0, -0.2], 0.03),
            translation: [1.5, -0.7, 2.0],
        };
        let target: Vec<[f64; 3]> = space.shape(&u_true).into_iter().map(|p| delta.apply(p)).collect();
        let cs: Vec<Constraint> = target
            .iter()
            .enumerate()
            .map(|(v, &t)| Constraint {
                vertex: v as u32,
                target: t,
                normal: None,
                weight: 1.0,
            })
            .collect();
        let (mut u, mut placement) = (space.mean_identity().to_vec(), Similarity::identity());
        for _ in 0..8 {
            let inv = placement.inverse();
            let local: Vec<Constraint> = cs
                .iter()
                .map(|c| Constraint {
                    target: inv.apply(c.target),
                    ..*c
                })
                .collect();
            let (nu, d) = space.fit_constraints_posed(&local, &u, 1e-9).unwrap();
            u = nu;
            placement = placement.compose(&d);
        }
        let worst = space
            .shape(&u)
            .into_iter()
            .zip(&target)
            .map(|(p, t)| crate::mesh::norm(crate::mesh::sub(placement.apply(p), *t)))
            .fold(0.0, f64::max);
        assert!(worst < 1e-3, "worst {worst} mm");
    }

    #[test]
    fn plausibility_is_one_over_the_training_identities_and_grows_outside() {
        let (model, space) = space();
        let z2: f64 = (0..model.n_identities())
            .map(|j| space.plausibility(&training_u(&model, j)).unwrap().powi(2))
            .sum::<f64>()
            / model.n_identities() as f64;
        assert!((z2 - 1.0).abs() < 1e-9, "{z2}");
        let far: Vec<f64> = space
            .mean_identity()
            .iter()
            .zip(&space.u_spread)
            .map(|(m, s)| m + 10.0 * s)
            .collect();
        assert!((space.plausibility(&far).unwrap() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn landmark_cross_validation_prefers_a_weak_prior_for_a_face_the_space_holds() {
        // A training identity, exact landmarks and surface: nothing to regularise against.
        let (model, space) = space();
        let u_true = training_u(&model, 5);
        let truth = space.shape(&u_true);
        let surface: Vec<Constraint> = truth
            .iter()
            .enumerate()
            .step_by(3)
            .map(|(v, &t)| Constraint {
                vertex: v as u32,
                target: t,
                normal: None,
                weight: 1.0,
            })
            .collect();
        let marks: Vec<Constraint> = model
            .info
            .landmarks
            .values()
            .map(|&v| Constraint {
                vertex: v,
                target: truth[v as usize],
                normal: None,
                weight: 10.0,
            })
            .collect();
        let cv = space.landmark_cv(&surface, &marks, space.mean_identity(), &[1e-4, 1e-2, 1.0], 5);
        assert!(cv[0] < cv[1] && cv[1] < cv[2], "{cv:?}");
        assert!(cv[0] < 0.05, "{cv:?}");
    }
}
