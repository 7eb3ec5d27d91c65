//! Regional identity fit (issue 14): the global identity fit refined patch by patch, as the
//! paper's local identity models refine the global one, before the non-rigid ICP starts from it.
//!
//! The shape is the global fit plus, per patch `p` of the model's layout, its own deviation
//! `d_p` (`r_id` coefficients) of the identity coefficients, blended by the patches' weights:
//!
//! `S_v(d) = S_v(u) + A_v Σ_p w_p(v) d_p`   (`A_v`: vertex `v`'s 3 rows of the identity basis,
//! `u` the global fit, `Σ_p w_p(v) = 1`; model frame, mm)
//!
//! fitted to the scan with the global fit's own terms — point-to-plane rows of every accepted
//! closest point (tangential motion free), a weak point-to-point pull, the landmarks
//! point-to-point — and two priors relative to the data's scale `s² = tr(G)/(K r_id)`: a ridge
//! `λ s² Σ_p ‖d_p‖²` (towards the global fit) and a coupling `μ s² Σ_{p~q} ‖d_p − d_q‖²` over
//! patches that share vertices. All patches share the global fit's frame: a patch cannot slide
//! on its own (independently fitted patches, each with its own rigid frame, disagreed in their
//! overlaps, `docs/method.md`). The normal equations are one `K r_id` system per round
//! (block-sparse: a patch is coupled to the few it overlaps; one numeric Cholesky factorisation on
//! a pattern analysed once, [`crate::sparse::SpdPattern`], the second round by PCG from it),
//! assembled from per-patch products of the constraint-weighted basis rows.
//!
//! Why not the global space alone: with 48 training identities it is 1.2 mm from a held-out
//! ICT face given the true correspondences, its patches together a few tenths of a mm; the
//! non-rigid ICP keeps much of its rest shape's layout far from the landmarks.

use faer::Mat;
use rayon::prelude::*;

use crate::mesh::normals::vertex_normals_for;
use crate::mesh::sub;
use crate::model::Model;
use crate::register::identity::IdentitySpace;
use crate::register::surface::{Rejection, Target};

/// Settings of the regional identity fit.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegionalSettings {
    /// Rounds (closest points + one linear solve); 0: off, the non-rigid ICP starts from the
    /// global fit.
    pub rounds: usize,
    /// Ridge `λ` on each patch's deviation from the global fit (relative to the data scale).
    pub prior: f64,
    /// Coupling `μ` between the deviations of patches that share vertices (relative).
    pub coupling: f64,
    /// Weight of the point-to-point pull relative to the point-to-plane rows.
    pub point_weight: f64,
    /// Weight of all landmarks together relative to all accepted correspondences (0.25: the
    /// global fit already placed the face by them; held lighter, the patches follow the scan
    /// between clicks instead of each click's noise, docs/method.md step 2b).
    pub landmark_weight: f64,
    /// Leading identity components each patch may deviate in (0: all).
    pub components: usize,
}

impl Default for RegionalSettings {
    fn default() -> Self {
        RegionalSettings {
            rounds: 2,
            prior: 1e-4,
            coupling: 0.1,
            point_weight: 0.2,
            landmark_weight: 0.25,
            components: 0,
        }
    }
}

/// The regional fit's result.
#[derive(Clone, Debug)]
pub struct RegionalFit {
    /// `#V` points of the fitted shape (model frame, mm).
    pub points: Vec<[f64; 3]>,
    /// Rounds run.
    pub rounds: usize,
    /// Mean distance of the accepted correspondences at the last round (mm).
    pub mean_distance_mm: f64,
}

/// Refines the global fit `u` (its shape `S(u)` in the model frame, where `target` answers)
/// patch by patch under `model`'s patch layout. `landmarks`: `(template vertex, model-frame
/// point)`. Returns the global shape unchanged when a system cannot be solved.
pub fn fit(
    space: &IdentitySpace,
    model: &Model,
    u: &[f64],
    target: &Target<'_>,
    landmarks: &[(u32, [f64; 3])],
    rule: &Rejection,
    s: &RegionalSettings,
) -> RegionalFit {
    let (template, layout) = (&model.template, &model.layout);
    let base = space.shape(u);
    let n = base.len();
    let a = space.basis();
    let r = match s.components {
        0 => a.ncols(),
        c => c.min(a.ncols()),
    };
    let k = layout.patches.len();
    let mut points = base.clone();
    let mut report = RegionalFit {
        points: base.clone(),
        rounds: 0,
        mean_distance_mm: f64::NAN,
    };
    if s.rounds == 0 || k == 0 || r == 0 || a.nrows() != 3 * n {
        return report;
    }
    // Per vertex, the patches holding it and their weights.
    let mut member: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for (p, patch) in layout.patches.iter().enumerate() {
        for (&v, &w) in patch.vertices.iter().zip(&patch.weights) {
            if (v as usize) < n && w > 0.0 {
                member[v as usize].push((p, w as f64));
            }
        }
    }
    // The blocks of the normal equations: each patch with itself and with every patch it shares
    // vertices with (coupled), each with its shared vertices and their two weights.
    let mut shared: std::collections::BTreeMap<(usize, usize), Vec<(usize, f64, f64)>> = std::collections::BTreeMap::new();
    for (v, m) in member.iter().enumerate() {
        for &(p, wp) in m {
            for &(q, wq) in m {
                if p <= q {
                    shared.entry((p, q)).or_default().push((v, wp, wq));
                }
            }
        }
    }
    if (0..k).any(|p| !shared.contains_key(&(p, p))) {
        // A patch without vertices would leave its unknowns out of every equation.
        return report;
    }
    let blocks: Vec<(&(usize, usize), &Vec<(usize, f64, f64)>)> = shared.iter().collect();
    // The normal equations' sparsity: one dense r × r block per patch and per pair of
    // coupled patches (lower triangle), with its symbolic factorisation, for the whole fit.
    let dim = k * r;
    let (mut entries, mut offsets, mut diagonal_offsets) = (Vec::new(), Vec::with_capacity(blocks.len()), vec![0; k]);
    for &(&(p, q), _) in &blocks {
        offsets.push(entries.len());
        if p == q {
            diagonal_offsets[p] = entries.len();
        }
        for i in 0..r {
            if p == q {
                entries.extend((0..=i).map(|j| (p * r + i, p * r + j)));
            } else {
                entries.extend((0..r).map(|j| (q * r + j, p * r + i)));
            }
        }
    }
    let Ok(pattern) = crate::sparse::SpdPattern::new(dim, &entries) else {
        return report;
    };
    let mut factor: Option<crate::sparse::SpdFactor> = None;
    for _ in 0..s.rounds {
        let normals = vertex_normals_for(template, &points);
        let corr = target.correspond(&points, &normals, rule);
        let wl = crate::register::identity::landmark_weight(s.landmark_weight, &corr.valid, landmarks.len());
        // Per vertex: the 3 × 3 weight H_v of its constraints and H_v-weighted residual h_v
        // against the global shape (the unknowns are the deviations from it).
        let mut h = vec![[[0.0f64; 3]; 3]; n];
        let mut res = vec![[0.0f64; 3]; n];
        for v in 0..n {
            if !corr.valid[v] {
                continue;
            }
            let hit = &corr.hits[v];
            let d = sub(hit.point, base[v]);
            let nn = hit.normal;
            for i in 0..3 {
                for j in 0..3 {
                    let w = nn[i] * nn[j] + if i == j { s.point_weight } else { 0.0 };
                    h[v][i][j] += w;
                    res[v][i] += w * d[j];
                }
            }
        }
        for &(l, p) in landmarks {
            let l = l as usize;
            if l < n {
                let d = sub(p, base[l]);
                for i in 0..3 {
                    h[l][i][i] += wl;
                    res[l][i] += wl * d[i];
                }
            }
        }
        // Z_v = Lᵀ A_v with H_v = L Lᵀ (3 × r; zero without constraints), so that
        // A_vᵀ H_v A_v = Z_vᵀ Z_v; each block of G one product of gathered rows.
        let lt: Vec<Option<[[f64; 3]; 3]>> = h.par_iter().map(cholesky3).collect();
        let zmat = Mat::<f64>::from_fn(3 * n, r, |row, c| {
            let (v, i) = (row / 3, row % 3);
            lt[v].map_or(0.0, |l| (i..3).map(|m| l[m][i] * a[(3 * v + m, c)]).sum())
        });
        let products: Vec<Mat<f64>> = blocks
            .par_iter()
            .map(|&(&(p, q), list)| {
                let gather = |second: bool| {
                    Mat::<f64>::from_fn(3 * list.len(), r, |row, c| {
                        let (v, wp, wq) = list[row / 3];
                        (if second { wq } else { wp }) * zmat[(3 * v + row % 3, c)]
                    })
                };
                let zp = gather(false);
                if p == q {
                    zp.transpose() * &zp
                } else {
                    zp.transpose() * gather(true)
                }
            })
            .collect();
        // The lower triangle of G in the pattern's order: each block's products, then the ridge
        // on the diagonal and the coupling between the blocks of coupled patches.
        let mut values = vec![0.0; entries.len()];
        for ((&(&(p, q), _), product), &offset) in blocks.iter().zip(&products).zip(&offsets) {
            for i in 0..r {
                if p == q {
                    for j in 0..=i {
                        values[offset + i * (i + 1) / 2 + j] = product[(i, j)];
                    }
                } else {
                    for j in 0..r {
                        values[offset + i * r + j] = product[(i, j)];
                    }
                }
            }
        }
        let diagonal = |p: usize, c: usize| diagonal_offsets[p] + c * (c + 1) / 2 + c;
        let scale = (0..k)
            .flat_map(|p| (0..r).map(move |c| (p, c)))
            .map(|(p, c)| values[diagonal(p, c)])
            .sum::<f64>()
            / dim as f64;
        if !(scale > 0.0 && scale.is_finite()) {
            break;
        }
        for p in 0..k {
            for c in 0..r {
                values[diagonal(p, c)] += s.prior * scale;
            }
        }
        for (&(&(p, q), _), &offset) in blocks.iter().zip(&offsets) {
            if p == q {
                continue;
            }
            for c in 0..r {
                values[diagonal(p, c)] += s.coupling * scale;
                values[diagonal(q, c)] += s.coupling * scale;
                values[offset + c * r + c] -= s.coupling * scale;
            }
        }
        let mut b = Mat::<f64>::zeros(dim, 1);
        for (v, m) in member.iter().enumerate() {
            if res[v] == [0.0; 3] {
                continue;
            }
            for &(p, w) in m {
                for c in 0..r {
                    b[(p * r + c, 0)] += w * (0..3).map(|i| a[(3 * v + i, c)] * res[v][i]).sum::<f64>();
                }
            }
        }
        // The first round's factorisation preconditions the later rounds' conjugate gradients
        // (their systems differ only by the correspondences); a fresh one when they stall.
        let mut d = None;
        if let Some(f) = &factor {
            let mut x = b.clone();
            f.solve_in_place(&mut x);
            if crate::sparse::pcg(&entries, &values, &b, f, &mut x, PCG_ITERATIONS).1 {
                d = Some(x);
            }
        }
        if d.is_none() {
            let Ok(f) = pattern.factor(&values) else { break };
            let mut x = b.clone();
            f.solve_in_place(&mut x);
            d = Some(x);
            factor = Some(f);
        }
        let Some(d) = d.filter(|d| (0..dim).all(|i| d[(i, 0)].is_finite())) else {
            break;
        };
        points = (0..n)
            .into_par_iter()
            .map(|v| {
                let mut p = base[v];
                for &(patch, w) in &member[v] {
                    for (i, pi) in p.iter_mut().enumerate() {
                        *pi += w * (0..r).map(|c| a[(3 * v + i, c)] * d[(patch * r + c, 0)]).sum::<f64>();
                    }
                }
                p
            })
            .collect();
        report.rounds += 1;
        report.mean_distance_mm = corr.mean_valid_distance();
    }
    report.points = points;
    report
}

/// Most conjugate-gradient iterations of a later round before it is factored afresh.
const PCG_ITERATIONS: usize = 20;

/// Lower Cholesky factor `L` of a 3 × 3 symmetric positive semi-definite `h` (`h = L Lᵀ`);
/// `None` for a zero or indefinite matrix.
fn cholesky3(h: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let mut l = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..=i {
            let s = h[i][j] - (0..j).map(|m| l[i][m] * l[j][m]).sum::<f64>();
            if i == j {
                if s <= 1e-12 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Some(l)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky3_reproduces_its_matrix() {
        let h = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let l = cholesky3(&h).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let x: f64 = (0..3).map(|m| l[i][m] * l[j][m]).sum();
                assert!((x - h[i][j]).abs() < 1e-12);
            }
        }
        assert!(cholesky3(&[[0.0; 3]; 3]).is_none());
    }
}
