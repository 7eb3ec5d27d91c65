//! Sparse symmetric positive-definite systems with a fixed sparsity pattern: the pattern and the
//! symbolic Cholesky factorisation are computed once, then every new set of values is factored
//! numerically and solved (faer's supernodal/simplicial sparse Cholesky).
//!
//! Values are given as a flat list parallel to the `(row, col)` entries passed at construction
//! (lower triangle, `row ≥ col`); duplicate entries are summed.
//!
//! Solves run sequentially (`Par::Seq`): every caller already runs them inside a parallel loop
//! (expressions, patches), and faer's parallel supernodal triangular solve was far slower with
//! a few right-hand sides (95k-vertex Laplacian, 3 columns: 0.021 s sequential, 0.51 s on the
//! 2-thread pool; `docs/performance.md`). The numeric factorisation keeps faer's global
//! parallelism.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat};
use faer::{Conj, Mat, Par, Side};

/// Errors of the sparse solver.
#[derive(Debug, thiserror::Error)]
pub enum SparseError {
    /// An entry lies outside the lower triangle of the `n × n` matrix, or faer refused the
    /// pattern or its symbolic factorisation; the value says which.
    #[error("sparse pattern: {0}")]
    Pattern(String),
    /// The numeric Cholesky factorisation failed: the matrix with these values is not
    /// (numerically) positive definite.
    #[error("the system matrix is not positive definite (the problem is under-constrained or degenerate)")]
    NotPositiveDefinite,
    /// The number of values differs from the number of entries the pattern was built from.
    #[error("{got} values for a pattern of {want} entries")]
    ValueCount {
        /// Number of values given.
        got: usize,
        /// Number of `(row, col)` entries of the pattern (duplicates counted).
        want: usize,
    },
    /// The factorisation's workspace could not be allocated.
    #[error("out of memory for the sparse factorisation")]
    OutOfMemory,
}

/// Which form of the factor to build: the supernodal one factors faster, the simplicial one
/// solves faster with a few right-hand sides (95k-vertex mesh Laplacian, 3 columns: factor
/// 0.11 vs 0.25 s, solve 0.021 vs 0.009 s, `docs/performance.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FactorUse {
    /// Factored often, solved a few times per factorisation: faer chooses (supernodal for
    /// large fill).
    Refactored,
    /// Factored once, solved many times (a per-model reconstruction, a per-target transfer
    /// system): simplicial.
    ManySolves,
}

/// A fixed sparsity pattern with its symbolic factorisation.
#[derive(Clone, Debug)]
pub struct SpdPattern {
    n: usize,
    entries: usize,
    symbolic: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    llt: Arc<SymbolicCholesky<usize>>,
}

/// A numeric factorisation, ready to solve.
#[derive(Clone, Debug)]
pub struct SpdFactor {
    symbolic: Arc<SymbolicCholesky<usize>>,
    values: Vec<f64>,
}

impl SpdPattern {
    /// The pattern of an `n × n` matrix from its lower-triangle entries `(row, col)`, `row ≥ col`,
    /// to be factored often ([`FactorUse::Refactored`]).
    pub fn new(n: usize, lower_entries: &[(usize, usize)]) -> Result<SpdPattern, SparseError> {
        SpdPattern::with_use(n, lower_entries, FactorUse::Refactored)
    }

    /// As [`Self::new`], the factor's form chosen for `usage`.
    pub fn with_use(n: usize, lower_entries: &[(usize, usize)], usage: FactorUse) -> Result<SpdPattern, SparseError> {
        let pairs: Vec<Pair<usize, usize>> = lower_entries.iter().map(|&(r, c)| Pair::new(r, c)).collect();
        if let Some(&(r, c)) = lower_entries.iter().find(|&&(r, c)| r < c || r >= n) {
            return Err(SparseError::Pattern(format!(
                "entry ({r}, {c}) is not in the lower triangle of a {n} × {n} matrix"
            )));
        }
        let (symbolic, argsort) =
            SymbolicSparseColMat::try_new_from_indices(n, n, &pairs).map_err(|e| SparseError::Pattern(format!("{e:?}")))?;
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: match usage {
                FactorUse::Refactored => SupernodalThreshold::AUTO,
                FactorUse::ManySolves => SupernodalThreshold::FORCE_SIMPLICIAL,
            },
            ..Default::default()
        };
        let llt = factorize_symbolic_cholesky(symbolic.as_ref(), Side::Lower, SymmetricOrdering::Amd, params)
            .map_err(|e| SparseError::Pattern(format!("{e:?}")))?;
        Ok(SpdPattern {
            n,
            entries: lower_entries.len(),
            symbolic,
            argsort,
            llt: Arc::new(llt),
        })
    }

    /// Size `n`.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Factors the matrix with these values (parallel to the construction entries).
    pub fn factor(&self, values: &[f64]) -> Result<SpdFactor, SparseError> {
        if values.len() != self.entries {
            return Err(SparseError::ValueCount {
                got: values.len(),
                want: self.entries,
            });
        }
        let mat = SparseColMat::new_from_argsort(self.symbolic.clone(), &self.argsort, values)
            .map_err(|e| SparseError::Pattern(format!("{e:?}")))?;
        let mut factor = Vec::new();
        factor.try_reserve_exact(self.llt.len_val()).map_err(|_| SparseError::OutOfMemory)?;
        factor.resize(self.llt.len_val(), 0.0);
        let par = faer::get_global_parallelism();
        let mut scratch = MemBuffer::try_new(self.llt.factorize_numeric_llt_scratch::<f64>(par, Default::default()))
            .map_err(|_| SparseError::OutOfMemory)?;
        self.llt
            .factorize_numeric_llt(
                &mut factor,
                mat.as_ref(),
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut scratch),
                Default::default(),
            )
            .map_err(|_| SparseError::NotPositiveDefinite)?;
        Ok(SpdFactor {
            symbolic: self.llt.clone(),
            values: factor,
        })
    }
}

impl SpdFactor {
    /// Solves `A X = B` in place; `rhs` is `n × k`. Sequential (the module's first comment).
    pub fn solve_in_place(&self, rhs: &mut Mat<f64>) {
        let mut scratch = MemBuffer::new(self.symbolic.solve_in_place_scratch::<f64>(rhs.ncols(), Par::Seq));
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(&mut scratch));
    }
}

/// `A x` for the symmetric matrix with lower-triangle `entries`/`values` (`x`: `n × k`).
pub fn matvec(entries: &[(usize, usize)], values: &[f64], x: &Mat<f64>) -> Mat<f64> {
    let mut y = Mat::<f64>::zeros(x.nrows(), x.ncols());
    for (&(r, c), &v) in entries.iter().zip(values) {
        for k in 0..x.ncols() {
            y[(r, k)] += v * x[(c, k)];
            if r != c {
                y[(c, k)] += v * x[(r, k)];
            }
        }
    }
    y
}

/// Solves `A x = b` by conjugate gradients preconditioned with the factorisation `pre` of a
/// nearby matrix (in the non-rigid ICP: the same stiffness level with a slightly different set
/// of accepted correspondences; in the local solve: the previous round's rotations), from `x`
/// (warm start). Every column separately; stops at a relative
/// residual of `1e-10` or after `max_iterations`. Returns the iterations of the slowest column
/// and whether every column converged.
pub fn pcg(
    entries: &[(usize, usize)],
    values: &[f64],
    b: &Mat<f64>,
    pre: &crate::sparse::SpdFactor,
    x: &mut Mat<f64>,
    max_iterations: usize,
) -> (usize, bool) {
    let (n, m) = (b.nrows(), b.ncols());
    let ax = matvec(entries, values, x);
    let mut r = Mat::<f64>::from_fn(n, m, |i, k| b[(i, k)] - ax[(i, k)]);
    let mut z = r.clone();
    pre.solve_in_place(&mut z);
    let mut p = z.clone();
    let dotc = |a: &Mat<f64>, c: &Mat<f64>, k: usize| (0..n).map(|i| a[(i, k)] * c[(i, k)]).sum::<f64>();
    let mut rz: Vec<f64> = (0..m).map(|k| dotc(&r, &z, k)).collect();
    let bnorm: Vec<f64> = (0..m).map(|k| dotc(b, b, k).sqrt().max(f64::MIN_POSITIVE)).collect();
    let mut done = vec![false; m];
    let mut iterations = 0;
    for it in 0..=max_iterations {
        for k in 0..m {
            if !done[k] && dotc(&r, &r, k).sqrt() <= 1e-10 * bnorm[k] {
                done[k] = true;
            }
        }
        if done.iter().all(|&d| d) || it == max_iterations {
            break;
        }
        iterations = it + 1;
        let ap = matvec(entries, values, &p);
        for k in 0..m {
            if done[k] {
                continue;
            }
            let pap = dotc(&p, &ap, k);
            if pap.is_nan() || pap <= 0.0 {
                done[k] = true;
                continue;
            }
            let alpha = rz[k] / pap;
            for i in 0..n {
                x[(i, k)] += alpha * p[(i, k)];
                r[(i, k)] -= alpha * ap[(i, k)];
            }
        }
        z.copy_from(&r);
        pre.solve_in_place(&mut z);
        for k in 0..m {
            if done[k] {
                continue;
            }
            let rz_new = dotc(&r, &z, k);
            let beta = rz_new / rz[k].max(f64::MIN_POSITIVE);
            rz[k] = rz_new;
            for i in 0..n {
                p[(i, k)] = z[(i, k)] + beta * p[(i, k)];
            }
        }
    }
    (iterations, done.iter().all(|&d| d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_tridiagonal_system_and_refactors() {
        let n = 50;
        let mut entries = Vec::new();
        for i in 0..n {
            entries.push((i, i));
            if i + 1 < n {
                entries.push((i + 1, i));
            }
        }
        let p = SpdPattern::new(n, &entries).unwrap();
        for shift in [2.5, 4.0] {
            let values: Vec<f64> = entries.iter().map(|&(r, c)| if r == c { shift } else { -1.0 }).collect();
            let f = p.factor(&values).unwrap();
            let x_true: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
            let mut b = Mat::<f64>::zeros(n, 1);
            for i in 0..n {
                b[(i, 0)] = shift * x_true[i] - if i > 0 { x_true[i - 1] } else { 0.0 } - if i + 1 < n { x_true[i + 1] } else { 0.0 };
            }
            f.solve_in_place(&mut b);
            for i in 0..n {
                assert!((b[(i, 0)] - x_true[i]).abs() < 1e-12);
            }
        }
        // Duplicates are summed; an indefinite matrix is refused.
        let values: Vec<f64> = entries.iter().map(|&(r, c)| if r == c { -1.0 } else { 0.0 }).collect();
        assert!(matches!(p.factor(&values), Err(SparseError::NotPositiveDefinite)));
        assert!(matches!(SpdPattern::new(3, &[(0, 1)]), Err(SparseError::Pattern(_))));
    }
}
