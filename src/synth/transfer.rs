//! Deformation transfer (Sumner & Popović 2004, [SP04]), the paper's second baseline: the
//! deformation of the global model's neutral into its expression `k` (per-triangle deformation
//! gradients) is transferred onto the target's neutral.
//!
//! Per triangle `j` of the target, `T_j(x) = [x₁−x₀, x₂−x₀] · V_j⁺` with `V_j⁺` the pseudo-inverse
//! of the target neutral's edge matrix (the gradient form of [SP04], which needs no fourth
//! vertex); the source gradient is `S_j = [d₁−d₀, d₂−d₀, n_d] · [s₁−s₀, s₂−s₀, n_s]⁻¹` as in
//! [SP04]. We minimise `Σ_j area_j ‖T_j(x) − S_j‖²_F + ε Σ_v ‖x_v − a_v‖²` where the tiny anchor
//! term (`a` = the target plus the global model's motion) fixes the free translation. The normal
//! matrix depends only on the target: it is factored once, and every expression costs one
//! back-substitution with three right-hand sides.

use faer::Mat;

use crate::mesh::triangulate::triangulate;
use crate::mesh::{cross, norm, sub, Mesh};
use crate::sparse::{SparseError, SpdFactor, SpdPattern};

/// Weight of the anchor term relative to the mean diagonal of the gradient term.
const ANCHOR_WEIGHT: f64 = 1e-4;

/// Errors of the transfer.
#[derive(Debug, thiserror::Error)]
pub enum TransferError {
    /// The sparse system of the transfer (gradient and anchor terms, `#V × #V`) could not be
    /// set up or factored.
    #[error("deformation transfer: {0}")]
    Sparse(#[from] SparseError),
    /// Every triangle of the target neutral has zero area (below 1e-12 mm²); the value is the
    /// index of one of them (triangle 0).
    #[error("deformation transfer: every triangle of the neutral is degenerate (zero area), e.g. {0}")]
    Degenerate(usize),
}

/// The factored transfer system of one target.
pub struct TransferSolver {
    triangles: Vec<[u32; 3]>,
    /// Per triangle: `sqrt(area) · V⁺` rows (2 × 3) of the target neutral.
    grads: Vec<[[f64; 3]; 2]>,
    sqrt_area: Vec<f64>,
    /// Per triangle: the inverse of the source neutral's frame `[s₁−s₀, s₂−s₀, n_s]`.
    source_inv: Vec<[[f64; 3]; 3]>,
    anchor: f64,
    factor: SpdFactor,
    n_vertices: usize,
}

impl TransferSolver {
    /// Factors the system for target neutral `target` and source neutral `source` (both `#V`
    /// points in the topology of `mesh`).
    pub fn new(mesh: &Mesh, target: &[[f64; 3]], source: &[[f64; 3]]) -> Result<TransferSolver, TransferError> {
        let triangles = triangulate(mesh);
        let nv = mesh.n_vertices();
        let mut grads = Vec::with_capacity(triangles.len());
        let mut sqrt_area = Vec::with_capacity(triangles.len());
        let mut source_inv = Vec::with_capacity(triangles.len());
        let mut degenerate = 0usize;
        for t in triangles.iter() {
            let p = |k: usize| target[t[k] as usize];
            let (e1, e2) = (sub(p(1), p(0)), sub(p(2), p(0)));
            let area = 0.5 * norm(cross(e1, e2));
            if area.is_nan() || area <= 1e-12 {
                // A zero-area triangle (a quad with three collinear corners) carries no
                // gradient: weight 0; the anchor term keeps the system solvable.
                grads.push([[0.0; 3]; 2]);
                sqrt_area.push(0.0);
                source_inv.push([[0.0; 3]; 3]);
                degenerate += 1;
                continue;
            }
            // V⁺ = (VᵀV)⁻¹ Vᵀ for V = [e1 e2] (3 × 2).
            let (a, b, c) = (crate::mesh::dot(e1, e1), crate::mesh::dot(e1, e2), crate::mesh::dot(e2, e2));
            let det = a * c - b * b;
            let inv = [[c / det, -b / det], [-b / det, a / det]];
            let mut g = [[0.0; 3]; 2];
            for r in 0..2 {
                for k in 0..3 {
                    g[r][k] = inv[r][0] * e1[k] + inv[r][1] * e2[k];
                }
            }
            grads.push(g);
            sqrt_area.push(area.sqrt());
            let s = |k: usize| source[t[k] as usize];
            source_inv.push(invert3(&frame(s(0), s(1), s(2))).unwrap_or([[0.0; 3]; 3]));
        }
        if degenerate == triangles.len() {
            return Err(TransferError::Degenerate(0));
        }
        if degenerate > 0 {
            tracing::debug!(degenerate, "deformation transfer: zero-area triangles ignored");
        }
        // Normal matrix L = AᵀA (+ ε I), lower triangle.
        let mut entries: Vec<(usize, usize)> = (0..nv).map(|v| (v, v)).collect();
        let mut values: Vec<f64> = vec![0.0; nv];
        for (j, t) in triangles.iter().enumerate() {
            let coef = vertex_gradients(&grads[j]);
            let w = sqrt_area[j] * sqrt_area[j];
            for x in 0..3 {
                for y in 0..3 {
                    let (vx, vy) = (t[x] as usize, t[y] as usize);
                    if vx < vy {
                        continue;
                    }
                    let dotp: f64 = (0..3).map(|d| coef[x][d] * coef[y][d]).sum::<f64>() * w;
                    if vx == vy {
                        values[vx] += dotp;
                    } else {
                        entries.push((vx, vy));
                        values.push(dotp);
                    }
                }
            }
        }
        let mean_diag = values[..nv].iter().sum::<f64>() / nv.max(1) as f64;
        let anchor = ANCHOR_WEIGHT * mean_diag.max(f64::MIN_POSITIVE);
        for v in values.iter_mut().take(nv) {
            *v += anchor;
        }
        let pattern = SpdPattern::new(nv, &entries)?;
        let factor = pattern.factor(&values)?;
        Ok(TransferSolver {
            triangles,
            grads,
            sqrt_area,
            source_inv,
            anchor,
            factor,
            n_vertices: nv,
        })
    }

    /// Transfers the deformation `source neutral → deformed` (`#V` points) onto the target;
    /// `anchor`: `#V` points the result is (very weakly) pulled towards. Returns `#V` points.
    pub fn transfer(&self, deformed: &[[f64; 3]], anchor: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let nv = self.n_vertices;
        let mut rhs = Mat::<f64>::zeros(nv, 3);
        for (j, t) in self.triangles.iter().enumerate() {
            let d = |k: usize| deformed[t[k] as usize];
            let w_frame = frame(d(0), d(1), d(2));
            // S = W · V_s⁻¹ (3 × 3).
            let s = crate::mesh::mat3_mul(&w_frame, &self.source_inv[j]);
            let coef = vertex_gradients(&self.grads[j]);
            let w = self.sqrt_area[j] * self.sqrt_area[j];
            for (x, &v) in t.iter().enumerate() {
                for c in 0..3 {
                    // Row c of T_j is Σ_v x_{v,c} coef[v]; residual against row c of S.
                    let dotp: f64 = (0..3).map(|k| coef[x][k] * s[c][k]).sum();
                    rhs[(v as usize, c)] += w * dotp;
                }
            }
        }
        for v in 0..nv {
            for c in 0..3 {
                rhs[(v, c)] += self.anchor * anchor[v][c];
            }
        }
        self.factor.solve_in_place(&mut rhs);
        (0..nv).map(|v| [rhs[(v, 0)], rhs[(v, 1)], rhs[(v, 2)]]).collect()
    }
}

/// The gradient coefficient (a 3-vector) of each corner: corner 1 → row 0 of `V⁺`, corner 2 →
/// row 1, corner 0 → minus their sum.
fn vertex_gradients(g: &[[f64; 3]; 2]) -> [[f64; 3]; 3] {
    [[-g[0][0] - g[1][0], -g[0][1] - g[1][1], -g[0][2] - g[1][2]], g[0], g[1]]
}

/// `[e1, e2, n]` as columns, with [SP04]'s fourth-vertex direction `n = e1 × e2 / sqrt(‖e1 × e2‖)`.
fn frame(p0: [f64; 3], p1: [f64; 3], p2: [f64; 3]) -> [[f64; 3]; 3] {
    let (e1, e2) = (sub(p1, p0), sub(p2, p0));
    let c = cross(e1, e2);
    let l = norm(c).sqrt().max(1e-300);
    let n = [c[0] / l, c[1] / l, c[2] / l];
    [[e1[0], e2[0], n[0]], [e1[1], e2[1], n[1]], [e1[2], e2[2], n[2]]]
}

fn invert3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.abs() < 1e-300 {
        return None;
    }
    let i = 1.0 / det;
    Some([
        [
            (m[1][1] * m[2][2] - m[1][2] * m[2][1]) * i,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * i,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * i,
        ],
        [
            (m[1][2] * m[2][0] - m[1][0] * m[2][2]) * i,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * i,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * i,
        ],
        [
            (m[1][0] * m[2][1] - m[1][1] * m[2][0]) * i,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * i,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * i,
        ],
    ])
}
