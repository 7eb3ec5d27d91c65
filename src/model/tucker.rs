//! Higher-order SVD (Tucker decomposition) of a 3-mode data tensor — paper Eq. 3 and Eq. 8.
//!
//! The tensor `D` has modes (features, identities, expressions): features are the `3 · #V`
//! interleaved coordinates of a mesh or patch. It is stored flat as a column-major
//! `F × (#I · #E)` matrix whose column `i · #E + e` is the shape of identity `i` in expression `e`
//! (the layout of [`crate::dataset::Dataset::shapes`]).
//!
//! We never form the `F × F` vertex-mode matrix `U_vertices`. The identity and expression factors
//! come from the eigen-decompositions of the small Gram matrices of the mode-2 and mode-3
//! unfoldings, accumulated block of rows by block of rows, and what is kept is the core already
//! multiplied by `U_vertices`:
//!
//! `W = C ×₁ U_vertices = D ×₂ U_idᵀ ×₃ U_expᵀ`, so `D ≈ W ×₂ U_id ×₃ U_exp`,
//!
//! exact at full rank. Peak memory is the input plus `W` plus one block of rows.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

use crate::model::buffer::Floats;

/// Rows of the tensor processed at once (bounds temporary memory to `ROW_BLOCK · #I · #E` f64).
const ROW_BLOCK: usize = 2048;

/// How many components each mode keeps.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Truncation {
    /// Keep the fewest leading identity components whose squared singular values reach this
    /// fraction of the total (1.0 keeps every component with a non-zero singular value).
    pub identity_energy: f64,
    /// The same for the expression mode.
    pub expression_energy: f64,
}

impl Default for Truncation {
    fn default() -> Self {
        Truncation {
            identity_energy: 1.0,
            expression_energy: 1.0,
        }
    }
}

/// A Tucker decomposition with the vertex mode folded into the core.
#[derive(Clone, Debug)]
pub struct Tucker {
    /// Feature count `F` (3 · vertices).
    pub n_features: usize,
    /// `#I × r_id` orthonormal identity factor `U_identities` (rows: training identities).
    pub u_identity: Mat<f64>,
    /// `#E × r_exp` orthonormal expression factor `U_expressions` (rows: expressions).
    pub u_expression: Mat<f64>,
    /// Singular values of the identity-mode unfolding, all of them, descending (units of `D`).
    pub sv_identity: Vec<f64>,
    /// Singular values of the expression-mode unfolding, descending.
    pub sv_expression: Vec<f64>,
    /// `W = C ×₁ U_vertices`, shape `r_id × r_exp × F`, stored so that `W[a]` is a column-major
    /// `F × r_exp` matrix: element `(f, b, a)` at `(a · r_exp + b) · F + f`.
    pub core: Floats,
}

/// Errors of the decomposition.
#[derive(Debug, thiserror::Error)]
pub enum TuckerError {
    /// The data's length is not the product of the stated tensor dimensions.
    #[error("tensor size {len} is not F·#I·#E = {f}·{i}·{e}")]
    Shape {
        /// Number of values in the data.
        len: usize,
        /// Features `F` per shape (`3#V`, or `3#Vi` for a patch).
        f: usize,
        /// Identities `#I`.
        i: usize,
        /// Expressions `#E`.
        e: usize,
    },
    /// The symmetric eigen-decomposition of a mode's Gram matrix did not converge (e.g. on
    /// non-finite data).
    #[error("the eigen-decomposition of the {mode} Gram matrix failed")]
    Eigen {
        /// Which mode: `"identity"` or `"expression"`.
        mode: &'static str,
    },
}

impl Tucker {
    /// Identity rank `r_id`.
    pub fn rank_identity(&self) -> usize {
        self.u_identity.ncols()
    }
    /// Expression rank `r_exp`.
    pub fn rank_expression(&self) -> usize {
        self.u_expression.ncols()
    }

    /// `W[a]` as an `F × r_exp` matrix (identity component `a`).
    pub fn core_slice(&self, a: usize) -> &[f32] {
        let n = self.n_features * self.rank_expression();
        &self.core[a * n..(a + 1) * n]
    }

    /// `W ×₃ u_exp`: the `F × r_id` matrix mapping identity coefficients to a shape of the
    /// expression with coefficients `u_exp` (`r_exp` entries) — Eq. 4 / Eq. 10 / Eq. 11.
    pub fn contract_expression(&self, u_exp: &[f64]) -> Mat<f64> {
        contract_expression(&self.core, self.n_features, self.rank_identity(), self.rank_expression(), u_exp)
    }

    /// `W ×₂ u_id ×₃ u_exp`: one shape (`F` values) — Eq. 6.
    pub fn pose(&self, u_id: &[f64], u_exp: &[f64]) -> Vec<f64> {
        let a = self.contract_expression(u_exp);
        let mut out = vec![0.0; self.n_features];
        for (c, &w) in u_id.iter().enumerate() {
            let col = a.col_as_slice(c);
            for (o, x) in out.iter_mut().zip(col) {
                *o += w * x;
            }
        }
        out
    }

    /// Row `e` of `U_expressions` (the coefficients of training expression `e`).
    pub fn expression_row(&self, e: usize) -> Vec<f64> {
        (0..self.rank_expression()).map(|b| self.u_expression[(e, b)]).collect()
    }

    /// Row `i` of `U_identities` (the coefficients of training identity `i`).
    pub fn identity_row(&self, i: usize) -> Vec<f64> {
        (0..self.rank_identity()).map(|a| self.u_identity[(i, a)]).collect()
    }

    /// Expression `e` of every training identity, `W ×₂ U_id ×₃ u_exp^e`: an `F × #I` matrix whose
    /// column `i` is identity `i`'s (mean-free, projected) shape in expression `e`.
    pub fn reconstruct_expression(&self, e: usize) -> Mat<f64> {
        let a = self.contract_expression(&self.expression_row(e));
        let mut out = Mat::<f64>::zeros(self.n_features, self.u_identity.nrows());
        matmul(out.as_mut(), Accum::Replace, a.as_ref(), self.u_identity.transpose(), 1.0, Par::Seq);
        out
    }

    /// The whole tensor `W ×₂ U_id ×₃ U_exp` back in the input layout (for tests and checks).
    pub fn reconstruct(&self) -> Vec<f32> {
        let (ni, ne, f) = (self.u_identity.nrows(), self.u_expression.nrows(), self.n_features);
        let mut out = vec![0f32; f * ni * ne];
        for e in 0..ne {
            let m = self.reconstruct_expression(e);
            for i in 0..ni {
                for (d, s) in out[(i * ne + e) * f..(i * ne + e + 1) * f].iter_mut().zip(m.col_as_slice(i)) {
                    *d = *s as f32;
                }
            }
        }
        out
    }
}

/// `W ×₃ u_exp` for a core stored as in [`Tucker::core`]: an `F × r_id` matrix.
pub fn contract_expression(core: &[f32], f: usize, r_id: usize, r_exp: usize, u_exp: &[f64]) -> Mat<f64> {
    // One identity column per task: the same sums in the same order as serially.
    let cols: Vec<Vec<f64>> = (0..r_id)
        .into_par_iter()
        .map(|a| {
            let block = &core[a * f * r_exp..(a + 1) * f * r_exp];
            let mut col = vec![0.0f64; f];
            for (b, &w) in u_exp.iter().enumerate().take(r_exp) {
                if w == 0.0 {
                    continue;
                }
                for (o, x) in col.iter_mut().zip(&block[b * f..(b + 1) * f]) {
                    *o += w * *x as f64;
                }
            }
            col
        })
        .collect();
    Mat::from_fn(f, r_id, |i, a| cols[a][i])
}

/// The feature rows `rows` of [`contract_expression`] (`rows.len() × r_id`), at their cost only.
pub fn contract_expression_rows(core: &[f32], f: usize, r_id: usize, r_exp: usize, u_exp: &[f64], rows: &[usize]) -> Mat<f64> {
    let cols: Vec<Vec<f64>> = (0..r_id)
        .into_par_iter()
        .map(|a| {
            let block = &core[a * f * r_exp..(a + 1) * f * r_exp];
            rows.iter()
                .map(|&i| {
                    u_exp
                        .iter()
                        .enumerate()
                        .take(r_exp)
                        .map(|(b, &w)| w * block[b * f + i] as f64)
                        .sum()
                })
                .collect()
        })
        .collect();
    Mat::from_fn(rows.len(), r_id, |k, a| cols[a][k])
}

/// HOSVD of the tensor `data` (`F × #I × #E`, layout above) after subtracting `mean` (`F` values,
/// or `None`) from every column.
pub fn hosvd(
    data: &[f32],
    n_features: usize,
    n_identities: usize,
    n_expressions: usize,
    mean: Option<&[f64]>,
    truncation: Truncation,
) -> Result<Tucker, TuckerError> {
    let (f, ni, ne) = (n_features, n_identities, n_expressions);
    if data.len() != f * ni * ne || mean.is_some_and(|m| m.len() != f) {
        return Err(TuckerError::Shape {
            len: data.len(),
            f,
            i: ni,
            e: ne,
        });
    }
    // 1. Gram matrices of the identity and expression unfoldings, accumulated over row blocks
    //    in order (the sums' order fixes their bits); the two Gram matrices side by side.
    let mut g_id = Mat::<f64>::zeros(ni, ni);
    let mut g_exp = Mat::<f64>::zeros(ne, ne);
    let mut block = Mat::<f64>::zeros(0, 0);
    for r0 in (0..f).step_by(ROW_BLOCK) {
        let rows = ROW_BLOCK.min(f - r0);
        load_block(data, f, ni * ne, mean, r0, rows, &mut block);
        let b = block.as_ref();
        rayon::join(
            || {
                for e in 0..ne {
                    // X_e: rows × #I, the columns i·#E + e.
                    let x = strided_cols(b, e, ne, ni);
                    matmul(g_id.as_mut(), Accum::Add, x.transpose(), x, 1.0, Par::Seq);
                }
            },
            || {
                for i in 0..ni {
                    let y = b.subcols(i * ne, ne);
                    matmul(g_exp.as_mut(), Accum::Add, y.transpose(), y, 1.0, Par::Seq);
                }
            },
        );
    }
    let (u_id, sv_id) = leading_eigenvectors(&g_id, truncation.identity_energy).ok_or(TuckerError::Eigen { mode: "identity" })?;
    let (u_exp, sv_exp) = leading_eigenvectors(&g_exp, truncation.expression_energy).ok_or(TuckerError::Eigen { mode: "expression" })?;
    let (r_id, r_exp) = (u_id.ncols(), u_exp.ncols());

    // 2. W = D ×₂ U_idᵀ ×₃ U_expᵀ, per row block: Z_i = D_i U_exp, then W = [vec Z_i] U_id.
    //    The blocks are independent (each writes its own rows of every core column): in
    //    parallel, each column of the core cut into its blocks' rows.
    let mut core = vec![0f32; r_id * r_exp * f];
    let n_blocks = f.div_ceil(ROW_BLOCK);
    // Per block: its index and its rows of every core column.
    let mut work: Vec<(usize, Vec<&mut [f32]>)> = (0..n_blocks).map(|k| (k, Vec::with_capacity(r_id * r_exp))).collect();
    for column in core.chunks_mut(f.max(1)) {
        for (k, rows) in column.chunks_mut(ROW_BLOCK).enumerate() {
            work[k].1.push(rows);
        }
    }
    // One contiguous run of blocks per thread, each with one set of buffers (a block's buffer
    // is ~20 MB at paper scale: allocated once per thread, not once per block or rayon split).
    let per_thread = n_blocks.div_ceil(rayon::current_num_threads().max(1)).max(1);
    work.par_chunks_mut(per_thread).for_each(|run| {
        let (mut block, mut z, mut w) = (Mat::<f64>::zeros(0, 0), Mat::<f64>::zeros(0, 0), Mat::<f64>::zeros(0, 0));
        for (k, dst) in run.iter_mut() {
            let r0 = *k * ROW_BLOCK;
            let rows = ROW_BLOCK.min(f - r0);
            load_block(data, f, ni * ne, mean, r0, rows, &mut block);
            z.resize_with(rows * r_exp, ni, |_, _| 0.0);
            for i in 0..ni {
                let y = block.as_ref().subcols(i * ne, ne);
                // Column i of z holds the rows × r_exp block Z_i, column-major.
                let zi = faer::MatMut::from_column_major_slice_mut(z.col_as_slice_mut(i), rows, r_exp);
                matmul(zi, Accum::Replace, y, u_exp.as_ref(), 1.0, Par::Seq);
            }
            w.resize_with(rows * r_exp, r_id, |_, _| 0.0);
            matmul(w.as_mut(), Accum::Replace, z.as_ref(), u_id.as_ref(), 1.0, Par::Seq);
            // dst[a·r_exp + b]: this block's rows of core column (a, b).
            for a in 0..r_id {
                let src = w.col_as_slice(a);
                for b in 0..r_exp {
                    for (d, s) in dst[a * r_exp + b].iter_mut().zip(&src[b * rows..(b + 1) * rows]) {
                        *d = *s as f32;
                    }
                }
            }
        }
    });
    Ok(Tucker {
        n_features: f,
        u_identity: u_id,
        u_expression: u_exp,
        sv_identity: sv_id,
        sv_expression: sv_exp,
        core: Floats::owned(core),
    })
}

/// Copies rows `r0..r0+rows` of the `f × cols` column-major f32 matrix `data`, minus `mean`, into
/// `out` (resized to `rows × cols`).
fn load_block(data: &[f32], f: usize, cols: usize, mean: Option<&[f64]>, r0: usize, rows: usize, out: &mut Mat<f64>) {
    out.resize_with(rows, cols, |_, _| 0.0);
    for c in 0..cols {
        let src = &data[c * f + r0..c * f + r0 + rows];
        let dst = out.col_as_slice_mut(c);
        match mean {
            Some(m) => {
                for ((d, s), mu) in dst.iter_mut().zip(src).zip(&m[r0..r0 + rows]) {
                    *d = *s as f64 - mu;
                }
            }
            None => {
                for (d, s) in dst.iter_mut().zip(src) {
                    *d = *s as f64;
                }
            }
        }
    }
}

/// The `count` columns `first, first + step, …` of `m`, as a strided view.
fn strided_cols(m: MatRef<'_, f64>, first: usize, step: usize, count: usize) -> MatRef<'_, f64> {
    let sub = m.subcols(first, m.ncols() - first);
    let col_stride = sub.col_stride() * step as isize;
    // SAFETY: every column first + k·step (k < count) lies inside `m`; rows and row stride unchanged.
    unsafe { MatRef::from_raw_parts(sub.as_ptr(), sub.nrows(), count, sub.row_stride(), col_stride) }
}

/// Eigenvectors of the symmetric PSD `g` for the largest eigenvalues, as many as reach `energy`
/// of the trace (ignoring numerically zero eigenvalues), with all singular values `sqrt(λ)` in
/// descending order. Eigenvector signs are fixed (largest-magnitude entry positive) so that the
/// factors are reproducible.
fn leading_eigenvectors(g: &Mat<f64>, energy: f64) -> Option<(Mat<f64>, Vec<f64>)> {
    let n = g.nrows();
    if n == 0 {
        return Some((Mat::zeros(0, 0), vec![]));
    }
    let evd = g.self_adjoint_eigen(Side::Lower).ok()?;
    let s = evd.S().column_vector();
    let u = evd.U();
    // faer returns ascending eigenvalues.
    let order: Vec<usize> = (0..n).rev().collect();
    let lambdas: Vec<f64> = order.iter().map(|&k| s[k].max(0.0)).collect();
    let total: f64 = lambdas.iter().sum();
    let max = lambdas.first().copied().unwrap_or(0.0);
    let nonzero = lambdas
        .iter()
        .take_while(|&&l| l > 1e-12 * max.max(f64::MIN_POSITIVE))
        .count()
        .max(1);
    let mut keep = nonzero;
    if energy < 1.0 {
        let mut acc = 0.0;
        for (k, l) in lambdas.iter().enumerate() {
            acc += l;
            if acc >= energy * total {
                keep = (k + 1).min(nonzero);
                break;
            }
        }
    }
    let mut out = Mat::<f64>::zeros(n, keep);
    for (c, &k) in order.iter().take(keep).enumerate() {
        let col = u.col(k);
        let mut big = 0;
        for r in 0..n {
            if col[r].abs() > col[big].abs() {
                big = r;
            }
        }
        let sign = if col[big] < 0.0 { -1.0 } else { 1.0 };
        for r in 0..n {
            out[(r, c)] = sign * col[r];
        }
    }
    Some((out, lambdas.iter().map(|l| l.sqrt()).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_tensor(rng: &mut ChaCha8Rng, f: usize, ni: usize, ne: usize) -> Vec<f32> {
        (0..f * ni * ne).map(|_| rng.random_range(-50.0f32..50.0)).collect()
    }

    fn orthonormal(u: &Mat<f64>) -> f64 {
        let g = u.transpose() * u;
        let mut worst = 0.0f64;
        for i in 0..g.nrows() {
            for j in 0..g.ncols() {
                let want = if i == j { 1.0 } else { 0.0 };
                worst = worst.max((g[(i, j)] - want).abs());
            }
        }
        worst
    }

    #[test]
    fn full_rank_reconstructs_exactly_with_orthonormal_factors() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        // Sizes straddle the row block so that block accumulation is exercised.
        for &(f, ni, ne) in &[(30usize, 4usize, 3usize), (300, 12, 7), (3 * 2048 + 17, 9, 5)] {
            let data = random_tensor(&mut rng, f, ni, ne);
            let mean: Vec<f64> = (0..f).map(|r| r as f64 * 0.01).collect();
            let t = hosvd(&data, f, ni, ne, Some(&mean), Truncation::default()).unwrap();
            assert_eq!(t.rank_identity(), ni);
            assert_eq!(t.rank_expression(), ne);
            assert!(orthonormal(&t.u_identity) < 1e-10);
            assert!(orthonormal(&t.u_expression) < 1e-10);
            let rec = t.reconstruct();
            let scale = 50.0 * (ni * ne) as f64;
            for c in 0..ni * ne {
                for r in 0..f {
                    let want = data[c * f + r] as f64 - mean[r];
                    let got = rec[c * f + r] as f64;
                    assert!((want - got).abs() < 1e-5 * scale, "f={f} ({r},{c}): {want} vs {got}");
                }
            }
            assert!(t.sv_identity.windows(2).all(|w| w[0] >= w[1]));
        }
    }

    #[test]
    fn truncation_keeps_the_dominant_modes() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (f, ni, ne) = (200, 10, 6);
        // A rank-(2, 2) tensor plus tiny noise.
        let a: Vec<Vec<f64>> = (0..4).map(|_| (0..f).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
        let ci: Vec<[f64; 2]> = (0..ni)
            .map(|_| [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)])
            .collect();
        let ce: Vec<[f64; 2]> = (0..ne)
            .map(|_| [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)])
            .collect();
        let mut data = vec![0f32; f * ni * ne];
        for i in 0..ni {
            for e in 0..ne {
                for r in 0..f {
                    let mut v = 0.0;
                    for p in 0..2 {
                        for q in 0..2 {
                            v += a[p * 2 + q][r] * ci[i][p] * ce[e][q];
                        }
                    }
                    data[(i * ne + e) * f + r] = (v + rng.random_range(-1e-4..1e-4)) as f32;
                }
            }
        }
        let t = hosvd(
            &data,
            f,
            ni,
            ne,
            None,
            Truncation {
                identity_energy: 0.9999,
                expression_energy: 0.9999,
            },
        )
        .unwrap();
        assert_eq!((t.rank_identity(), t.rank_expression()), (2, 2));
        let rec = t.reconstruct();
        let err = data.iter().zip(&rec).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(err < 1e-2, "err {err}");
    }

    #[test]
    fn contracting_a_few_rows_gives_those_rows_of_the_full_contraction() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (f, r_id, r_exp) = (40, 3, 4);
        let core: Vec<f32> = (0..f * r_id * r_exp).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let u = [0.3, -1.2, 0.0, 2.0];
        let full = contract_expression(&core, f, r_id, r_exp, &u);
        let rows = [0usize, 7, 39, 7];
        let some = contract_expression_rows(&core, f, r_id, r_exp, &u, &rows);
        for (k, &i) in rows.iter().enumerate() {
            for a in 0..r_id {
                assert!((some[(k, a)] - full[(i, a)]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn refuses_wrong_shape() {
        assert!(matches!(
            hosvd(&[0.0; 10], 3, 2, 2, None, Truncation::default()),
            Err(TuckerError::Shape { .. })
        ));
    }
}
