//! The joint solve of all patches' rigid motions and coefficients (paper §6.3, Eq. 13–16):
//!
//! `min_{M_i, α_i}  E_P + E_O + E_C`, with each patch posed as `x_i = R_i (m_i + B_i α_i) + t_i`
//! (Eq. 9), where
//!
//! * `E_P = Σ_{v ∈ V^c} Σ_{i ∋ v} ‖v^c − x_i(v)‖²` (Eq. 14) — position constraints,
//! * `E_O = λ_O Σ_{v ∈ S} Σ_{(i,j) ∋ v} ‖x_i(v) − x_j(v)‖²` (Eq. 15) — overlap,
//! * `E_C = λ_C Σ_{v ∈ S} Σ_{(i,j) ∋ v} ‖α_i − α_j‖²` (Eq. 16) — subspace consistency.
//!
//! Solver: block-coordinate descent. With the rotations fixed, the energy is quadratic in all
//! coefficients and translations together: one sparse SPD system (blocks per patch, coupled
//! between overlapping patches), factored with faer's sparse Cholesky on a pattern whose symbolic
//! factorisation is computed once per model. With coefficients fixed, each rotation is a weighted
//! Procrustes problem. The energy never increases; we stop when it decreases by less than
//! `tolerance` (relative) or after `max_iterations` rounds.
//!
//! Two departures, documented in `docs/method.md`: (1) `E_O` is evaluated on at most
//! `overlap_samples` farthest-point samples per pair of patches, re-weighted to the pair's full
//! overlap, so the cost does not grow with mesh resolution; (2) optionally
//! (`reference_vertices`), the per-vertex sums of `E_O` and `E_C` are scaled by
//! `reference_vertices / #V`, for marker-only position terms.

use std::sync::OnceLock;

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::BlockStructure;
use faer::{Accum, Mat, Par};
use rayon::prelude::*;

use crate::mesh::procrustes::Similarity;
use crate::model::patches::PatchLayout;
use crate::sparse::{SparseError, SpdPattern};
use crate::synth::patch_moments::{is_whole, position_energy, position_rhs, rigid_with, RestMoments, ShapeMoments, TargetMoments};

/// The shapes at one coefficient state, as far as a round uses them.
struct ShapeState {
    /// Per patch, the sums over its constrained vertices.
    moments: Vec<ShapeMoments>,
    /// Per patch, its local points at its sample rows.
    samples: Vec<Vec<[f64; 3]>>,
}

/// Settings of the local solves.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveSettings {
    /// `λ_O` of Eq. 15 (paper: 0.1).
    pub lambda_overlap: f64,
    /// `λ_C` of Eq. 16 (paper: 0.3).
    pub lambda_consistency: f64,
    /// Iteration cap of the alternation.
    pub max_iterations: usize,
    /// Stop when the energy decreases by less than this fraction in one round.
    pub tolerance: f64,
    /// Overlap vertices sampled per pair of patches for `E_O`.
    pub overlap_samples: usize,
    /// When set, the per-vertex sums of `E_O` and `E_C` are scaled by `reference_vertices / #V`,
    /// so that `λ_O`, `λ_C` keep the balance against a fixed-size (marker-only) position term
    /// that they had at that resolution (the paper's data had 95 000 vertices). `None` (the
    /// default): plain per-vertex sums, right when the position terms are dense too.
    pub reference_vertices: Option<f64>,
    /// Weight of a weak pull of every patch's coefficients towards their prior (the mean training
    /// shape), relative to the position term's scale; keeps patches far from every constraint
    /// well-posed.
    pub prior_weight: f64,
    /// Reconstruction (§6.3.4): `> 0` selects the gradient-domain reconstruction
    /// ([`crate::synth::reconstruct::GradientBlend`]) with this anchor weight `μ` (per vertex,
    /// relative to one edge term); `0` the plain position blend of [WBGB16].
    pub blend_anchor: f64,
}

impl Default for SolveSettings {
    fn default() -> Self {
        SolveSettings {
            lambda_overlap: 0.1,
            lambda_consistency: 0.3,
            max_iterations: 12,
            tolerance: 1e-3,
            overlap_samples: 48,
            reference_vertices: None,
            prior_weight: 1e-4,
            blend_anchor: 0.1,
        }
    }
}

/// Errors of the local solve.
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    /// The sparse system of the linear step could not be factored (not positive definite), or
    /// the layout cache has no pattern for this block size.
    #[error("local solve: {0}")]
    Sparse(#[from] SparseError),
    /// A patch's basis has another number of columns than the first patch's: every patch of a
    /// solve shares one block size `n`.
    #[error("local solve: patch {patch} has a basis of {got} components, the solver was set up for {want}")]
    BasisSize {
        /// Index (0-based) of the first patch that differs.
        patch: usize,
        /// Number of basis columns of that patch.
        got: usize,
        /// Number of basis columns `n` of the first patch.
        want: usize,
    },
    /// The linear step's solution or the final energy is NaN or infinite.
    #[error("local solve: the result is not finite (diverged)")]
    NotFinite,
}

/// Conjugate-gradient iterations a later round may take with the first round's factorisation
/// before it factors its own matrix (a factorisation costs about as much as 4–6 of them).
const PCG_ITERATIONS: usize = 4;

/// One sampled overlap between patches `i < j`.
#[derive(Clone, Debug)]
pub struct OverlapPair {
    /// Index of the first patch (the smaller).
    pub i: usize,
    /// Index of the second patch (`j > i`).
    pub j: usize,
    /// Local vertex indices of the samples in patch `i`.
    pub a: Vec<u32>,
    /// Local vertex indices of the same samples in patch `j`, parallel to `a`.
    pub b: Vec<u32>,
    /// Weight of the pair: shared vertex count × `reference_vertices / #V`.
    pub measure: f64,
}

/// What the solves need from the patch layout only: sampled overlaps and, per block size, the
/// sparsity pattern with its symbolic factorisation. Built once per model.
#[derive(Debug)]
pub struct LayoutCache {
    /// Every pair of overlapping patches with its sampled shared vertices (at most
    /// `overlap_samples` each), the set `S` of Eq. 15–16.
    pub pairs: Vec<OverlapPair>,
    /// Number of patches.
    pub n_patches: usize,
    patterns: Vec<(usize, OnceLock<Result<SpdPattern, String>>)>,
    entries: Vec<(usize, OnceLock<Vec<(usize, usize)>>)>,
}

impl LayoutCache {
    /// Samples every overlap of `layout` (template points `points`, `#V` of them).
    pub fn new(layout: &PatchLayout, points: &[[f64; 3]], settings: &SolveSettings, block_sizes: &[usize]) -> LayoutCache {
        let density = settings.reference_vertices.map_or(1.0, |r| r / points.len().max(1) as f64);
        let pairs = layout
            .overlaps()
            .into_par_iter()
            .map(|(i, j, shared)| {
                let samples = farthest_samples(points, &shared, settings.overlap_samples);
                let local = |p: usize, v: u32| layout.patches[p].vertices.binary_search(&v).unwrap_or(0) as u32;
                OverlapPair {
                    i,
                    j,
                    a: samples.iter().map(|&v| local(i, v)).collect(),
                    b: samples.iter().map(|&v| local(j, v)).collect(),
                    measure: shared.len() as f64 * density,
                }
            })
            .collect();
        LayoutCache {
            pairs,
            n_patches: layout.n_patches(),
            patterns: block_sizes.iter().map(|&n| (n, OnceLock::new())).collect(),
            entries: block_sizes.iter().map(|&n| (n, OnceLock::new())).collect(),
        }
    }

    fn entries(&self, n: usize) -> Result<&Vec<(usize, usize)>, SparseError> {
        let slot = self
            .entries
            .iter()
            .find(|(k, _)| *k == n)
            .map(|(_, s)| s)
            .ok_or_else(|| SparseError::Pattern(format!("no pattern for blocks of {n} coefficients")))?;
        Ok(slot.get_or_init(|| block_entries(self.n_patches, n + 3, &self.pairs)))
    }

    fn pattern(&self, n: usize) -> Result<&SpdPattern, SparseError> {
        let entries = self.entries(n)?;
        let slot = self
            .patterns
            .iter()
            .find(|(k, _)| *k == n)
            .map(|(_, s)| s)
            .ok_or_else(|| SparseError::Pattern(format!("no pattern for blocks of {n} coefficients")))?;
        slot.get_or_init(|| SpdPattern::new(self.n_patches * (n + 3), entries).map_err(|e| e.to_string()))
            .as_ref()
            .map_err(|e| SparseError::Pattern(e.clone()))
    }
}

/// Lower-triangle entries of the block system, in the order values are assembled.
fn block_entries(n_patches: usize, d: usize, pairs: &[OverlapPair]) -> Vec<(usize, usize)> {
    let mut e = Vec::with_capacity(n_patches * d * (d + 1) / 2 + pairs.len() * d * d);
    for p in 0..n_patches {
        for c in 0..d {
            for r in c..d {
                e.push((p * d + r, p * d + c));
            }
        }
    }
    for pair in pairs {
        // Block (rows of j, columns of i), j > i.
        for c in 0..d {
            for r in 0..d {
                e.push((pair.j * d + r, pair.i * d + c));
            }
        }
    }
    e
}

/// Up to `k` of `verts`, spread out by farthest-point sampling (deterministic).
fn farthest_samples(points: &[[f64; 3]], verts: &[u32], k: usize) -> Vec<u32> {
    if verts.len() <= k {
        return verts.to_vec();
    }
    let mut dist = vec![f64::INFINITY; verts.len()];
    let mut chosen = Vec::with_capacity(k);
    let mut next = 0usize;
    for _ in 0..k {
        chosen.push(verts[next]);
        let p = points[verts[next] as usize];
        let mut best = (f64::NEG_INFINITY, 0);
        for (q, &v) in verts.iter().enumerate() {
            let d = crate::mesh::norm(crate::mesh::sub(points[v as usize], p));
            dist[q] = dist[q].min(d);
            if dist[q] > best.0 {
                best = (dist[q], q);
            }
        }
        next = best.1;
    }
    chosen
}

/// One patch's deformation model for a solve: `x(a) = R (mean(a) + basis(a) α) + t`.
#[derive(Clone, Debug)]
pub struct PatchModel {
    /// `3 · #Vi` rest shape in the patch's local frame (mm).
    pub mean: Vec<f64>,
    /// `3·#Vi × n` deformation basis (mm per unit coefficient).
    pub basis: Mat<f64>,
}

impl PatchModel {
    /// All local points `mean + basis · α`.
    ///
    /// Memory-bound at paper scale (a pass over the basis, 4 MB per patch at 95k vertices):
    /// columns with a zero coefficient are skipped (the identity step's prior is one-hot) and
    /// the rest are added four at a time, so the output is swept a quarter as often.
    pub fn shape(&self, alpha: &[f64]) -> Vec<[f64; 3]> {
        let mut flat = self.mean.clone();
        let used: Vec<(usize, f64)> = alpha.iter().copied().enumerate().filter(|&(_, w)| w != 0.0).collect();
        let col = |c: usize| self.basis.col_as_slice(c);
        for group in used.chunks(4) {
            if let [(c0, w0), (c1, w1), (c2, w2), (c3, w3)] = *group {
                let (b0, b1, b2, b3) = (col(c0), col(c1), col(c2), col(c3));
                for ((((f, x0), x1), x2), x3) in flat.iter_mut().zip(b0).zip(b1).zip(b2).zip(b3) {
                    *f += w0 * x0 + w1 * x1 + w2 * x2 + w3 * x3;
                }
            } else {
                for &(c, w) in group {
                    for (f, b) in flat.iter_mut().zip(col(c)) {
                        *f += w * b;
                    }
                }
            }
        }
        flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
    }
}

/// Per patch: the `3 × n` (weighted) sum of basis rows over a set of local vertices.
fn row_sum(basis: &Mat<f64>, locals: &[u32], weights: Option<&[f64]>) -> Mat<f64> {
    let mut s = Mat::<f64>::zeros(3, basis.ncols());
    for c in 0..basis.ncols() {
        let col = basis.col_as_slice(c);
        for (q, &a) in locals.iter().enumerate() {
            let w = weights.map_or(1.0, |w| w[q]);
            for k in 0..3 {
                s[(k, c)] += w * col[3 * a as usize + k];
            }
        }
    }
    s
}

/// Which local vertices of a patch carry position constraints (Eq. 14), and with what weight.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchConstraints {
    /// Local vertex indices.
    pub locals: Vec<u32>,
    /// Weight per constrained vertex (1 for the paper's unweighted `E_P`).
    pub weights: Vec<f64>,
}

impl PatchConstraints {
    /// Every listed vertex with weight 1.
    pub fn uniform(locals: Vec<u32>) -> PatchConstraints {
        let weights = vec![1.0; locals.len()];
        PatchConstraints { locals, weights }
    }
}

/// `Σ_a w_a B_aᵀ B_a` over the constrained vertices `c` (`n × n`; negative weights count as 0).
///
/// Most weights share one value `w₀` (the coarse weight; the markers are heavier), so the sum is
/// `w₀ BᵀB` over the constrained rows, read in place when they are the whole patch, plus
/// `Σ (w_a − w₀) B_aᵀ B_a` over the few heavier ones; each product fills only its lower
/// triangle (half the flops). At 95 000 vertices this is most of a local system's set-up.
fn weighted_gram(basis: &Mat<f64>, c: &PatchConstraints) -> Mat<f64> {
    let n = basis.ncols();
    let w: Vec<f64> = c.weights.iter().map(|w| w.max(0.0)).collect();
    let base = w.iter().copied().fold(f64::INFINITY, f64::min);
    let mut g = Mat::<f64>::zeros(n, n);
    if w.is_empty() {
        return g;
    }
    let heavier: Vec<usize> = (0..w.len()).filter(|&q| w[q] > base).collect();
    let whole = is_whole(basis.nrows(), c);
    let lower = |dst: &mut Mat<f64>, rows: faer::MatRef<'_, f64>, alpha: f64, accum: Accum| {
        faer::linalg::matmul::triangular::matmul(
            dst.as_mut(),
            BlockStructure::TriangularLower,
            accum,
            rows.transpose(),
            BlockStructure::Rectangular,
            rows,
            BlockStructure::Rectangular,
            alpha,
            Par::Seq,
        )
    };
    if heavier.len() * 2 > w.len() {
        // Weights of many values: one product of the rows scaled by √w.
        let rows = scaled_rows(basis, &c.locals, &w.iter().map(|w| w.sqrt()).collect::<Vec<_>>());
        lower(&mut g, rows.as_ref(), 1.0, Accum::Replace);
    } else {
        if base > 0.0 {
            if whole {
                lower(&mut g, basis.as_ref(), base, Accum::Replace);
            } else {
                lower(&mut g, gather_rows(basis, &c.locals).as_ref(), base, Accum::Replace);
            }
        }
        if !heavier.is_empty() {
            let locals: Vec<u32> = heavier.iter().map(|&q| c.locals[q]).collect();
            let scale: Vec<f64> = heavier.iter().map(|&q| (w[q] - base).sqrt()).collect();
            lower(&mut g, scaled_rows(basis, &locals, &scale).as_ref(), 1.0, Accum::Add);
        }
    }
    for col in 0..n {
        for r in 0..col {
            g[(r, col)] = g[(col, r)];
        }
    }
    g
}

/// [`gather_rows`] with vertex `q`'s three rows multiplied by `scale[q]`.
fn scaled_rows(basis: &Mat<f64>, locals: &[u32], scale: &[f64]) -> Mat<f64> {
    let mut rows = gather_rows(basis, locals);
    for c in 0..rows.ncols() {
        for (r, &s) in rows.col_as_slice_mut(c).chunks_exact_mut(3).zip(scale) {
            r.iter_mut().for_each(|x| *x *= s);
        }
    }
    rows
}

/// The `3·|locals| × n` matrix of basis rows at `locals`.
fn gather_rows(basis: &Mat<f64>, locals: &[u32]) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(3 * locals.len(), basis.ncols());
    for c in 0..basis.ncols() {
        let src = basis.col_as_slice(c);
        for (dst, &a) in out.col_as_slice_mut(c).chunks_exact_mut(3).zip(locals) {
            let a = 3 * a as usize;
            dst.copy_from_slice(&src[a..a + 3]);
        }
    }
    out
}

/// Everything about one solve set-up that does not change with the constraint positions:
/// bases, which vertices are constrained, and the rotation-free parts of the normal matrix.
pub struct LocalSystem<'a> {
    cache: &'a LayoutCache,
    /// Per patch, its deformation model (Eq. 9); every basis has the same `n` columns.
    pub patches: Vec<PatchModel>,
    /// Per patch, the constrained local vertices and their weights.
    pub constrained: Vec<PatchConstraints>,
    n: usize,
    gram: Vec<Mat<f64>>,
    /// Per patch, the target-independent sums over its constrained vertices (Eq. 14 in closed
    /// form, [`crate::synth::patch_moments`]).
    moments: Vec<RestMoments>,
    /// Per patch, the local vertices used by its overlap samples, with their rest points and
    /// basis rows: the only places a round evaluates the shapes at.
    samples: Vec<PatchModel>,
    /// Per pair, the positions of its samples `a` in `samples[i]` and `b` in `samples[j]`.
    pair_pos: Vec<(Vec<u32>, Vec<u32>)>,
    /// Per pair, `K^{kl} = Σ_v B_j(b_v, k)ᵀ B_i(a_v, l)` (`n × n`, index `3k + l`), so that the
    /// rotated coupling `Σ_v B_j(b_v)ᵀ Q B_i(a_v) = Σ_kl Q_kl K^{kl}` costs `9 n²` per round.
    pair_cross: Vec<Vec<Mat<f64>>>,
    pair_gram: Vec<(Mat<f64>, Mat<f64>)>,
    pair_sum: Vec<(Mat<f64>, Mat<f64>)>,
    prior_scale: f64,
}

/// The solution of one solve.
#[derive(Clone, Debug)]
pub struct LocalSolution {
    /// Per patch rigid motion `M_i` (scale 1).
    pub motions: Vec<Similarity>,
    /// Per patch coefficients `α_i`.
    pub coefficients: Vec<Vec<f64>>,
    /// The energy terms at the solution (Eq. 13).
    pub energy: Energy,
    /// Rounds of the alternation.
    pub iterations: usize,
}

/// The terms of Eq. 13 at the solution (mm², except `E_C`, in squared coefficients).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Energy {
    /// `E_P` (Eq. 14): weighted squared distances of the constrained vertices to their targets
    /// (mm²).
    pub position: f64,
    /// `E_O` (Eq. 15), `λ_O` included: squared distances between the overlapping patches at the
    /// sampled vertices, re-weighted to each pair's full overlap (mm²).
    pub overlap: f64,
    /// `E_C` (Eq. 16), `λ_C` included: `‖α_i − α_j‖²` per overlapping pair times its overlap
    /// measure (squared coefficients).
    pub consistency: f64,
    /// The weak pull of the coefficients towards their prior (`prior_weight` times the position
    /// term's scale, mm²); not in the paper.
    pub prior: f64,
    /// `position + overlap + consistency + prior`, the value the solver minimises.
    pub total: f64,
}

impl<'a> LocalSystem<'a> {
    /// Precomputes the rotation-free parts of the normal matrix for these bases and constraint
    /// vertex sets. All bases must have the same number of columns `n` (a block size the cache
    /// was built for).
    pub fn new(
        cache: &'a LayoutCache,
        patches: Vec<PatchModel>,
        constrained: Vec<PatchConstraints>,
    ) -> Result<LocalSystem<'a>, SolveError> {
        let n = patches.first().map_or(0, |p| p.basis.ncols());
        if let Some(p) = patches.iter().position(|p| p.basis.ncols() != n) {
            return Err(SolveError::BasisSize {
                patch: p,
                got: patches[p].basis.ncols(),
                want: n,
            });
        }
        let gram: Vec<Mat<f64>> = patches
            .par_iter()
            .zip(&constrained)
            .map(|(p, c)| weighted_gram(&p.basis, c))
            .collect();
        let moments: Vec<RestMoments> = patches
            .par_iter()
            .zip(&constrained)
            .zip(&gram)
            .map(|((p, c), g)| RestMoments::new(p, c, g))
            .collect();
        let mut sample_locals: Vec<Vec<u32>> = vec![Vec::new(); patches.len()];
        for q in &cache.pairs {
            sample_locals[q.i].extend(&q.a);
            sample_locals[q.j].extend(&q.b);
        }
        for l in &mut sample_locals {
            l.sort_unstable();
            l.dedup();
        }
        let pos = |p: usize, a: u32| sample_locals[p].binary_search(&a).unwrap_or(0) as u32;
        let pair_pos: Vec<(Vec<u32>, Vec<u32>)> = cache
            .pairs
            .iter()
            .map(|q| {
                (
                    q.a.iter().map(|&a| pos(q.i, a)).collect(),
                    q.b.iter().map(|&b| pos(q.j, b)).collect(),
                )
            })
            .collect();
        // Each patch's model restricted to its sample vertices.
        let samples: Vec<PatchModel> = patches
            .par_iter()
            .zip(sample_locals)
            .map(|(p, l)| PatchModel {
                mean: l.iter().flat_map(|&a| (0..3).map(move |k| p.mean[3 * a as usize + k])).collect(),
                basis: gather_rows(&p.basis, &l),
            })
            .collect();
        // The pair products read the (small) sample rows, not the whole bases.
        let pair_rows: Vec<(Mat<f64>, Mat<f64>)> = cache
            .pairs
            .par_iter()
            .zip(&pair_pos)
            .map(|(q, pp)| (gather_rows(&samples[q.i].basis, &pp.0), gather_rows(&samples[q.j].basis, &pp.1)))
            .collect();
        let pair_gram = pair_rows
            .par_iter()
            .map(|(ai, aj)| {
                let mut gi = Mat::<f64>::zeros(n, n);
                let mut gj = Mat::<f64>::zeros(n, n);
                matmul(gi.as_mut(), Accum::Replace, ai.transpose(), ai.as_ref(), 1.0, Par::Seq);
                matmul(gj.as_mut(), Accum::Replace, aj.transpose(), aj.as_ref(), 1.0, Par::Seq);
                (gi, gj)
            })
            .collect();
        // All nine `K^{kl}` of a pair from one product of the coordinate-stacked rows
        // (`k × 3n`: column `l·n + c` holds coordinate `l` of basis column `c`).
        let pair_cross = pair_rows
            .par_iter()
            .map(|(ai, aj)| {
                let rows = ai.nrows() / 3;
                let stack = |m: &Mat<f64>| {
                    let mut s = Mat::<f64>::zeros(rows, 3 * n);
                    for lc in 0..3 * n {
                        let from = m.col_as_slice(lc % n).iter().skip(lc / n).step_by(3);
                        s.col_as_slice_mut(lc).iter_mut().zip(from).for_each(|(d, x)| *d = *x);
                    }
                    s
                };
                let (si, sj) = (stack(ai), stack(aj));
                let mut all = Mat::<f64>::zeros(3 * n, 3 * n);
                matmul(all.as_mut(), Accum::Replace, sj.transpose(), si.as_ref(), 1.0, Par::Seq);
                (0..9)
                    .map(|kl| all.as_ref().submatrix((kl / 3) * n, (kl % 3) * n, n, n).to_owned())
                    .collect()
            })
            .collect();
        let pair_sum = cache
            .pairs
            .iter()
            .zip(&pair_pos)
            .map(|(q, pp)| (row_sum(&samples[q.i].basis, &pp.0, None), row_sum(&samples[q.j].basis, &pp.1, None)))
            .collect();
        // Scale of the prior: the mean diagonal of the position term's normal matrix (or, with no
        // constraints at all, the mean squared basis column norm per vertex).
        let diag: f64 = gram.iter().map(|g| (0..n).map(|c| g[(c, c)]).sum::<f64>()).sum();
        let prior_scale = if diag > 0.0 {
            diag / (n * patches.len()).max(1) as f64
        } else {
            let (mut acc, mut cnt) = (0.0, 0usize);
            for p in &patches {
                for c in 0..n {
                    acc += p.basis.col_as_slice(c).iter().map(|x| x * x).sum::<f64>();
                    cnt += p.basis.nrows() / 3;
                }
            }
            if cnt > 0 && acc > 0.0 {
                acc / cnt as f64
            } else {
                1.0
            }
        };
        Ok(LocalSystem {
            cache,
            patches,
            constrained,
            n,
            gram,
            moments,
            samples,
            pair_pos,
            pair_cross,
            pair_gram,
            pair_sum,
            prior_scale,
        })
    }

    /// Solves for the motions and coefficients given the constraint positions (`targets[i]`
    /// parallel to `constrained[i]`, mm), initial motions `init`, and per patch prior
    /// coefficients `priors` (the start value, and the target of the weak prior pull).
    pub fn solve(
        &self,
        targets: &[Vec<[f64; 3]>],
        init: &[Similarity],
        priors: &[Vec<f64>],
        s: &SolveSettings,
    ) -> Result<LocalSolution, SolveError> {
        let np = self.patches.len();
        let n = self.n;
        let d = n + 3;
        let pattern = self.cache.pattern(n)?;
        let mut motions: Vec<Similarity> = init.to_vec();
        let mut coefficients: Vec<Vec<f64>> = priors.to_vec();
        let eps = s.prior_weight * self.prior_scale;
        let tm = self.target_moments(targets);
        let mut state = self.state(&tm, &coefficients);
        let mut energy = self.energy(&tm, &state, &motions, &coefficients, priors, s, eps);
        let mut iterations = 0;
        let entries = self.cache.entries(n)?;
        let mut values = vec![0.0f64; entries.len()];
        // The first round's factorisation preconditions the later rounds' systems, which differ
        // only by the patches' new rotations: conjugate gradients from the last solution while
        // that converges within a few iterations, else a fresh factorisation.
        let mut last: Option<(crate::sparse::SpdFactor, Mat<f64>)> = None;
        for _ in 0..s.max_iterations {
            iterations += 1;
            // 1. Coefficients and translations, rotations fixed: one sparse SPD solve.
            let rhs = self.assemble(&tm, &motions, priors, s, eps, &mut values);
            let mut solved = None;
            if let Some((f, x)) = &last {
                let mut z = x.clone();
                if crate::sparse::pcg(entries, &values, &rhs, f, &mut z, PCG_ITERATIONS).1 {
                    solved = Some(z);
                }
            }
            let z = match solved {
                Some(z) => {
                    if let Some((_, x)) = &mut last {
                        x.copy_from(&z);
                    }
                    z
                }
                None => {
                    let factor = pattern.factor(&values)?;
                    let mut z = rhs;
                    factor.solve_in_place(&mut z);
                    last = Some((factor, z.clone()));
                    z
                }
            };
            if (0..z.nrows()).any(|r| !z[(r, 0)].is_finite()) {
                return Err(SolveError::NotFinite);
            }
            for p in 0..np {
                coefficients[p] = (0..n).map(|c| z[(p * d + c, 0)]).collect();
                motions[p].translation = [z[(p * d + n, 0)], z[(p * d + n + 1, 0)], z[(p * d + n + 2, 0)]];
            }
            // 2. Rotations (and translations), coefficients fixed: per-patch Procrustes. The
            // patches move simultaneously against their neighbours' previous poses, which can
            // (rarely) raise the energy: then the state after step 1 is kept and we stop.
            state = self.state(&tm, &coefficients);
            let after_linear = self.energy(&tm, &state, &motions, &coefficients, priors, s, eps);
            let posed: Vec<Vec<[f64; 3]>> = self.pose_overlaps(&motions, &state.samples);
            let rotated: Vec<Similarity> = (0..np)
                .into_par_iter()
                .map(|p| self.best_motion(p, &tm, &state, &posed, s).unwrap_or(motions[p]))
                .collect();
            let e = self.energy(&tm, &state, &rotated, &coefficients, priors, s, eps);
            if e.total > after_linear.total {
                energy = after_linear;
                break;
            }
            motions = rotated;
            let decrease = (energy.total - e.total) / energy.total.max(f64::MIN_POSITIVE);
            energy = e;
            if decrease < s.tolerance {
                break;
            }
        }
        if !energy.total.is_finite() {
            return Err(SolveError::NotFinite);
        }
        Ok(LocalSolution {
            motions,
            coefficients,
            energy,
            iterations,
        })
    }

    /// Per patch, the sums with the targets of one solve.
    fn target_moments(&self, targets: &[Vec<[f64; 3]>]) -> Vec<TargetMoments> {
        self.patches
            .par_iter()
            .zip(&self.constrained)
            .zip(&self.moments)
            .zip(targets)
            .map(|(((p, c), m), t)| TargetMoments::new(p, c, m, t))
            .collect()
    }

    /// What a round needs of the shapes at `coefficients`: per patch, the sums over its
    /// constrained vertices and its points at the overlap samples.
    fn state(&self, tm: &[TargetMoments], coefficients: &[Vec<f64>]) -> ShapeState {
        let (moments, samples) = self
            .moments
            .par_iter()
            .zip(tm)
            .zip(&self.samples)
            .zip(coefficients)
            .map(|(((m, t), rows), a)| (m.at(t, a), rows.shape(a)))
            .unzip();
        ShapeState { moments, samples }
    }

    /// Fills `values` (the block pattern) and returns the right-hand side for fixed rotations.
    fn assemble(
        &self,
        tm: &[TargetMoments],
        motions: &[Similarity],
        priors: &[Vec<f64>],
        s: &SolveSettings,
        eps: f64,
        values: &mut [f64],
    ) -> Mat<f64> {
        let np = self.patches.len();
        let n = self.n;
        let d = n + 3;
        // Dense diagonal blocks and rhs per patch.
        let mut diag: Vec<Mat<f64>> = (0..np).map(|_| Mat::<f64>::zeros(d, d)).collect();
        let mut rhs = Mat::<f64>::zeros(np * d, 1);
        for p in 0..np {
            let r = &motions[p];
            let h = &mut diag[p];
            let rt = rotation_t(r);
            let srt = mul_nx3_3x3(&self.moments[p].basis_sum, &rt); // (Σ B)ᵀ Rᵀ, n × 3.
            for a in 0..n {
                for b in 0..n {
                    h[(a, b)] += self.gram[p][(a, b)];
                }
                h[(a, a)] += eps;
                for k in 0..3 {
                    h[(a, n + k)] += srt[(a, k)];
                    h[(n + k, a)] += srt[(a, k)];
                }
            }
            let nc: f64 = self.constrained[p].weights.iter().sum();
            // A weak pull of the translation towards its current value keeps a patch without
            // constraints (and without an overlap path to one) well-posed.
            let eps_t = s.prior_weight * nc.max(1.0);
            for k in 0..3 {
                h[(n + k, n + k)] += nc + eps_t;
                rhs[(p * d + n + k, 0)] += eps_t * r.translation[k];
            }
            // Position rhs `[Σ Bᵀ (Rᵀ p − m); Σ (p − R m)]` from the sums (the translation is an
            // unknown of this same system, its coupling `Bᵀ Rᵀ t` is in the matrix).
            let mut coef = vec![0.0f64; n];
            let mut tr = [0.0f64; 3];
            position_rhs(&self.moments[p], &tm[p], r, &mut coef, &mut tr);
            for c in 0..n {
                rhs[(p * d + c, 0)] += coef[c] + eps * priors[p][c];
            }
            for k in 0..3 {
                rhs[(p * d + n + k, 0)] += tr[k];
            }
        }
        // Overlap pairs: diagonal contributions, coupling blocks, rhs.
        let lo = s.lambda_overlap;
        let lc = s.lambda_consistency;
        let couplings: Vec<Mat<f64>> = self
            .cache
            .pairs
            .par_iter()
            .enumerate()
            .map(|(q, pair)| {
                let w = lo * pair.measure / pair.a.len().max(1) as f64;
                let (ri, rj) = (&motions[pair.i], &motions[pair.j]);
                let qm = crate::mesh::mat3_mul(&rotation_t(rj), &ri.rotation); // R_jᵀ R_i
                                                                               // Σ_v B_j(b_v)ᵀ Q B_i(a_v) = Σ_kl Q_kl K^{kl}.
                let mut hji = Mat::<f64>::zeros(d, d);
                let mut aa = Mat::<f64>::zeros(n, n);
                for (kl, km) in self.pair_cross[q].iter().enumerate() {
                    let qkl = qm[kl / 3][kl % 3];
                    for c in 0..n {
                        for (o, x) in aa.col_as_slice_mut(c).iter_mut().zip(km.col_as_slice(c)) {
                            *o += qkl * x;
                        }
                    }
                }
                let (si, sj) = &self.pair_sum[q];
                let sjrt = mul_nx3_3x3(sj, &rotation_t(rj)); // n × 3: (Σ B_j)ᵀ R_jᵀ
                let ris = mul_3x3_3xn(&ri.rotation, si); // 3 × n: R_i Σ B_i
                let cnt = pair.a.len() as f64;
                for r in 0..n {
                    for c in 0..n {
                        hji[(r, c)] = -w * aa[(r, c)];
                    }
                    hji[(r, r)] -= lc * pair.measure;
                    for k in 0..3 {
                        hji[(r, n + k)] = -w * sjrt[(r, k)];
                        hji[(n + k, r)] = -w * ris[(k, r)];
                    }
                }
                for k in 0..3 {
                    hji[(n + k, n + k)] = -w * cnt;
                }
                hji
            })
            .collect();
        let mut gsum: Vec<Vec<f64>> = self.samples.iter().map(|t| vec![0.0; t.mean.len()]).collect();
        for (q, pair) in self.cache.pairs.iter().enumerate() {
            let w = lo * pair.measure / pair.a.len().max(1) as f64;
            let (ri, rj) = (&motions[pair.i], &motions[pair.j]);
            let (gi, gj) = &self.pair_gram[q];
            let (si, sj) = &self.pair_sum[q];
            let cnt = pair.a.len() as f64;
            for (p, g, sm, r) in [(pair.i, gi, si, ri), (pair.j, gj, sj, rj)] {
                let h = &mut diag[p];
                let srt = mul_nx3_3x3(sm, &rotation_t(r));
                for a in 0..n {
                    for b in 0..n {
                        h[(a, b)] += w * g[(a, b)];
                    }
                    h[(a, a)] += lc * pair.measure;
                    for k in 0..3 {
                        h[(a, n + k)] += w * srt[(a, k)];
                        h[(n + k, a)] += w * srt[(a, k)];
                    }
                }
                for k in 0..3 {
                    h[(n + k, n + k)] += w * cnt;
                }
            }
            // rhs: g_i −= w Σ J_iᵀ (c_i − c_j), g_j += w Σ J_jᵀ (c_i − c_j), c = R m; the basis
            // part gathered per patch over its sample rows, then one product per patch.
            let (ti, tj) = (&self.samples[pair.i], &self.samples[pair.j]);
            let (pa, pb) = &self.pair_pos[q];
            for (&a, &b) in pa.iter().zip(pb) {
                let (a, b) = (a as usize, b as usize);
                let ci = ri.rotate([ti.mean[3 * a], ti.mean[3 * a + 1], ti.mean[3 * a + 2]]);
                let cj = rj.rotate([tj.mean[3 * b], tj.mean[3 * b + 1], tj.mean[3 * b + 2]]);
                let diff = [ci[0] - cj[0], ci[1] - cj[1], ci[2] - cj[2]];
                let li = ri.rotate_t(diff);
                let lj = rj.rotate_t(diff);
                for k in 0..3 {
                    gsum[pair.i][3 * a + k] -= w * li[k];
                    gsum[pair.j][3 * b + k] += w * lj[k];
                    rhs[(pair.i * d + n + k, 0)] -= w * diff[k];
                    rhs[(pair.j * d + n + k, 0)] += w * diff[k];
                }
            }
        }
        for (p, gp) in gsum.iter().enumerate() {
            if gp.is_empty() {
                continue;
            }
            let mut out = Mat::<f64>::zeros(n, 1);
            matmul(
                out.as_mut(),
                Accum::Replace,
                self.samples[p].basis.transpose(),
                faer::MatRef::from_column_major_slice(gp, gp.len(), 1),
                1.0,
                Par::Seq,
            );
            for c in 0..n {
                rhs[(p * d + c, 0)] += out[(c, 0)];
            }
        }
        // Write values in pattern order: diagonal lower triangles, then pair blocks.
        let mut o = 0;
        for h in &diag {
            for c in 0..d {
                for r in c..d {
                    values[o] = h[(r, c)];
                    o += 1;
                }
            }
        }
        for h in &couplings {
            for c in 0..d {
                for r in 0..d {
                    values[o] = h[(r, c)];
                    o += 1;
                }
            }
        }
        rhs
    }

    /// Current posed positions of every patch at its overlap samples: `posed[q]` holds the
    /// samples of pair `q` as `[x_i(a) for each sample] ++ [x_j(b) for each sample]`;
    /// `samples[p]` are patch `p`'s local points at its sample rows.
    fn pose_overlaps(&self, motions: &[Similarity], samples: &[Vec<[f64; 3]>]) -> Vec<Vec<[f64; 3]>> {
        self.cache
            .pairs
            .iter()
            .zip(&self.pair_pos)
            .map(|(q, (pa, pb))| {
                let mut v: Vec<[f64; 3]> = pa.iter().map(|&a| motions[q.i].apply(samples[q.i][a as usize])).collect();
                v.extend(pb.iter().map(|&b| motions[q.j].apply(samples[q.j][b as usize])));
                v
            })
            .collect()
    }

    /// The rigid motion of patch `p` best matching its constraints and its neighbours' current
    /// positions in the overlaps (weighted Procrustes, the constraints through their sums).
    fn best_motion(
        &self,
        p: usize,
        tm: &[TargetMoments],
        state: &ShapeState,
        posed: &[Vec<[f64; 3]>],
        s: &SolveSettings,
    ) -> Option<Similarity> {
        let shape = &state.samples[p];
        let mut src = Vec::new();
        let mut dst = Vec::new();
        let mut w = Vec::new();
        for (q, pair) in self.cache.pairs.iter().enumerate() {
            let k = pair.a.len();
            let wq = s.lambda_overlap * pair.measure / k.max(1) as f64;
            let (pa, pb) = &self.pair_pos[q];
            if pair.i == p {
                for (t, &a) in pa.iter().enumerate() {
                    src.push(shape[a as usize]);
                    dst.push(posed[q][k + t]);
                    w.push(wq);
                }
            } else if pair.j == p {
                for (t, &b) in pb.iter().enumerate() {
                    src.push(shape[b as usize]);
                    dst.push(posed[q][t]);
                    w.push(wq);
                }
            }
        }
        rigid_with(&self.moments[p], &tm[p], &state.moments[p], &src, &dst, &w).ok()
    }

    /// The energy terms for a state.
    #[allow(clippy::too_many_arguments)]
    fn energy(
        &self,
        tm: &[TargetMoments],
        state: &ShapeState,
        motions: &[Similarity],
        coefficients: &[Vec<f64>],
        priors: &[Vec<f64>],
        s: &SolveSettings,
        eps: f64,
    ) -> Energy {
        let mut e = Energy::default();
        for p in 0..self.patches.len() {
            e.position += position_energy(&self.moments[p], &tm[p], &state.moments[p], &motions[p]);
            e.prior += eps * coefficients[p].iter().zip(&priors[p]).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        }
        for (pair, (pa, pb)) in self.cache.pairs.iter().zip(&self.pair_pos) {
            let w = s.lambda_overlap * pair.measure / pair.a.len().max(1) as f64;
            for (&a, &b) in pa.iter().zip(pb) {
                let xi = motions[pair.i].apply(state.samples[pair.i][a as usize]);
                let xj = motions[pair.j].apply(state.samples[pair.j][b as usize]);
                e.overlap += w * dist2(xi, xj);
            }
            e.consistency += s.lambda_consistency
                * pair.measure
                * coefficients[pair.i]
                    .iter()
                    .zip(&coefficients[pair.j])
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>();
        }
        e.total = e.position + e.overlap + e.consistency + e.prior;
        e
    }

    /// Every patch posed at the solution: `x_i` at all its vertices.
    pub fn pose_patches(&self, sol: &LocalSolution) -> Vec<Vec<[f64; 3]>> {
        self.patches
            .par_iter()
            .enumerate()
            .map(|(p, patch)| {
                patch
                    .shape(&sol.coefficients[p])
                    .into_iter()
                    .map(|x| sol.motions[p].apply(x))
                    .collect()
            })
            .collect()
    }
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

fn rotation_t(s: &Similarity) -> [[f64; 3]; 3] {
    crate::mesh::mat3_transpose(&s.rotation)
}

/// `(S)ᵀ · M` for a `3 × n` matrix `S` and a 3 × 3 `M`: an `n × 3` matrix.
fn mul_nx3_3x3(s: &Mat<f64>, m: &[[f64; 3]; 3]) -> Mat<f64> {
    Mat::from_fn(s.ncols(), 3, |c, k| (0..3).map(|l| s[(l, c)] * m[l][k]).sum())
}

/// `M · S` for a 3 × 3 `M` and a `3 × n` `S`.
fn mul_3x3_3xn(m: &[[f64; 3]; 3], s: &Mat<f64>) -> Mat<f64> {
    Mat::from_fn(3, s.ncols(), |k, c| (0..3).map(|l| m[k][l] * s[(l, c)]).sum())
}

#[cfg(test)]
mod tests {
    //! Eq. 13–16 on a small case: the solver's energy terms against the equations written out
    //! directly, and its linear step (coefficients and translations, rotations fixed) against
    //! the gradient of that direct energy, which must vanish at the step's result.
    use super::*;
    use crate::model::patches::Patch;

    /// Two patches on a 4 × 3 grid sharing its middle column (vertices 4..8 of 0..12).
    fn case() -> (PatchLayout, Vec<[f64; 3]>, Vec<PatchModel>, Vec<Vec<[f64; 3]>>, Vec<Similarity>) {
        let points: Vec<[f64; 3]> = (0..12)
            .map(|k| [(k / 4) as f64 * 10.0, (k % 4) as f64 * 10.0, ((k * 7) % 5) as f64])
            .collect();
        let verts = [(0..8).collect::<Vec<u32>>(), (4..12).collect::<Vec<u32>>()];
        let patches = verts
            .iter()
            .map(|v| Patch {
                vertices: v.clone(),
                weights: vec![1.0; v.len()],
            })
            .collect();
        let labels = (0..12).map(|k| if k < 6 { 0 } else { 1 }).collect();
        let layout = PatchLayout { labels, patches };
        let models: Vec<PatchModel> = verts
            .iter()
            .enumerate()
            .map(|(p, v)| PatchModel {
                mean: v.iter().flat_map(|&i| points[i as usize]).collect(),
                basis: Mat::from_fn(3 * v.len(), 2, |r, c| (((r * 13 + c * 7 + p * 3) % 11) as f64 - 5.0) * 0.3),
            })
            .collect();
        let targets: Vec<Vec<[f64; 3]>> = verts
            .iter()
            .map(|v| {
                v.iter()
                    .map(|&i| {
                        let q = points[i as usize];
                        [q[0] + 1.0 + 0.1 * i as f64, q[1] - 0.5, q[2] + 0.2 * (i % 3) as f64]
                    })
                    .collect()
            })
            .collect();
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let rot = Similarity {
            scale: 1.0,
            rotation: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.5, 0.0, -0.2],
        };
        (layout, points, models, targets, vec![rot, Similarity::identity()])
    }

    /// Eq. 14–16 (and the small prior) term by term, straight from their definitions: every
    /// shared vertex of the overlap, `E_C` summed per shared vertex.
    fn direct(
        models: &[PatchModel],
        layout: &PatchLayout,
        targets: &[Vec<[f64; 3]>],
        m: &[Similarity],
        alpha: &[Vec<f64>],
        priors: &[Vec<f64>],
        s: &SolveSettings,
        eps: f64,
    ) -> [f64; 4] {
        let x = |p: usize, local: usize| -> [f64; 3] {
            let b = &models[p].basis;
            let y: [f64; 3] = std::array::from_fn(|a| {
                models[p].mean[3 * local + a] + (0..b.ncols()).map(|c| b[(3 * local + a, c)] * alpha[p][c]).sum::<f64>()
            });
            m[p].apply(y)
        };
        let d2 = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
        let mut e_p = 0.0;
        for p in 0..2 {
            for (local, t) in targets[p].iter().enumerate() {
                e_p += d2(x(p, local), *t);
            }
        }
        let (mut e_o, mut e_c) = (0.0, 0.0);
        for v in 4..8u32 {
            let (a, b) = (
                layout.patches[0].vertices.binary_search(&v).unwrap(),
                layout.patches[1].vertices.binary_search(&v).unwrap(),
            );
            e_o += s.lambda_overlap * d2(x(0, a), x(1, b));
            e_c += s.lambda_consistency * alpha[0].iter().zip(&alpha[1]).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        }
        let prior: f64 = (0..2)
            .map(|p| eps * alpha[p].iter().zip(&priors[p]).map(|(a, b)| (a - b).powi(2)).sum::<f64>())
            .sum();
        [e_p, e_o, e_c, prior]
    }

    #[test]
    fn energy_terms_match_eq_14_to_16_and_the_linear_step_zeroes_their_gradient() {
        let (layout, points, models, targets, motions) = case();
        let s = SolveSettings::default();
        let cache = LayoutCache::new(&layout, &points, &s, &[2]);
        let constrained = (0..2)
            .map(|p| PatchConstraints::uniform((0..layout.patches[p].vertices.len() as u32).collect()))
            .collect();
        let sys = LocalSystem::new(&cache, models.clone(), constrained).unwrap();
        let eps = s.prior_weight * sys.prior_scale;
        let priors = vec![vec![0.1, -0.2], vec![0.0, 0.3]];
        // Values at an arbitrary state.
        let alpha = vec![vec![0.7, -0.4], vec![0.2, 0.9]];
        let tm = sys.target_moments(&targets);
        let state = sys.state(&tm, &alpha);
        let e = sys.energy(&tm, &state, &motions, &alpha, &priors, &s, eps);
        let d = direct(&models, &layout, &targets, &motions, &alpha, &priors, &s, eps);
        for (got, want, name) in [
            (e.position, d[0], "E_P"),
            (e.overlap, d[1], "E_O"),
            (e.consistency, d[2], "E_C"),
            (e.prior, d[3], "prior"),
        ] {
            assert!((got - want).abs() <= 1e-9 * want.abs().max(1.0), "{name}: solver {got}, Eq. {want}");
        }
        assert!(d[1] > 0.0 && d[2] > 0.0);
        // The linear step: coefficients and translations minimising E with rotations fixed.
        let mut values = vec![0.0f64; cache.entries(2).unwrap().len()];
        let mut z = sys.assemble(&tm, &motions, &priors, &s, eps, &mut values);
        cache.pattern(2).unwrap().factor(&values).unwrap().solve_in_place(&mut z);
        let unpack = |z: &[f64]| -> (Vec<Vec<f64>>, Vec<Similarity>) {
            let a = (0..2).map(|p| vec![z[p * 5], z[p * 5 + 1]]).collect();
            let m = (0..2)
                .map(|p| Similarity {
                    translation: [z[p * 5 + 2], z[p * 5 + 3], z[p * 5 + 4]],
                    ..motions[p]
                })
                .collect();
            (a, m)
        };
        let zv: Vec<f64> = (0..10).map(|r| z[(r, 0)]).collect();
        // The linear step also pulls each translation weakly towards its current value
        // (`prior_weight · #constraints`, keeping an unconstrained patch well-posed).
        let total = |z: &[f64]| -> f64 {
            let (a, m) = unpack(z);
            let pull: f64 = (0..2)
                .map(|p| {
                    s.prior_weight
                        * 8.0
                        * (0..3)
                            .map(|k| (m[p].translation[k] - motions[p].translation[k]).powi(2))
                            .sum::<f64>()
                })
                .sum();
            direct(&models, &layout, &targets, &m, &a, &priors, &s, eps).iter().sum::<f64>() + pull
        };
        let h = 1e-5;
        let grad = |z: &[f64], k: usize| -> f64 {
            let (mut up, mut dn) = (z.to_vec(), z.to_vec());
            up[k] += h;
            dn[k] -= h;
            (total(&up) - total(&dn)) / (2.0 * h)
        };
        // Scale: the gradient at a displaced state.
        let off: Vec<f64> = zv.iter().map(|x| x + 0.5).collect();
        let scale = (0..10).map(|k| grad(&off, k).abs()).fold(0.0, f64::max);
        assert!(scale > 1.0);
        for k in 0..10 {
            assert!(
                grad(&zv, k).abs() < 1e-5 * scale,
                "∂E/∂z[{k}] = {} at the linear step's result (scale {scale})",
                grad(&zv, k)
            );
        }
        // And the step lowered the direct energy from the state it started at.
        let start: Vec<f64> = (0..2)
            .flat_map(|p| priors[p].iter().copied().chain(motions[p].translation))
            .collect();
        assert!(total(&zv) < total(&start));
    }
}
