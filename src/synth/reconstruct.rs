//! Mesh reconstruction from overlapping posed patches (paper §6.3.4, after [WBGB16]): every
//! vertex is the blend of its patches' positions with the layout's weights, which fall smoothly
//! to zero at each patch's border, so there are no seams.

use faer::Mat;

use crate::mesh::Mesh;
use crate::model::patches::PatchLayout;
use crate::sparse::{FactorUse, SparseError, SpdFactor, SpdPattern};

/// `x(v) = Σ_i w_i(v) x_i(v)` over the patches containing `v` (weights sum to 1).
///
/// `patch_points[i]`: the posed points of patch `i`, parallel to `layout.patches[i].vertices`.
/// Returns `#V` points.
pub fn blend_patches(layout: &PatchLayout, patch_points: &[Vec<[f64; 3]>], n_vertices: usize) -> Vec<[f64; 3]> {
    let mut out = vec![[0.0f64; 3]; n_vertices];
    let mut wsum = vec![0.0f64; n_vertices];
    for (patch, pts) in layout.patches.iter().zip(patch_points) {
        for ((&v, &w), p) in patch.vertices.iter().zip(&patch.weights).zip(pts) {
            let (v, w) = (v as usize, w as f64);
            for k in 0..3 {
                out[v][k] += w * p[k];
            }
            wsum[v] += w;
        }
    }
    for (o, w) in out.iter_mut().zip(&wsum) {
        if *w > 0.0 && (*w - 1.0).abs() > 1e-12 {
            for k in 0..3 {
                o[k] /= w;
            }
        }
    }
    out
}

/// A whole-mesh shape the patches are blended over ([`crate::synth::fade`]): at vertex `v` the
/// patches' blend gets weight `patch_weight[v]` ∈ [0, 1] and `points[v]` the rest; on an edge
/// the mean of its two vertices' weights. Both slices have `#V` entries (points in mm).
#[derive(Clone, Copy, Debug)]
pub struct Backdrop<'a> {
    /// `#V` points of the shape underneath, in mm (in `global-local`, the coarse shape of Eq. 7).
    pub points: &'a [[f64; 3]],
    /// `#V` weights ∈ [0, 1] of the patches' blend against `points` (1: the patches only, 0: `points`).
    pub patch_weight: &'a [f64],
}

impl Backdrop<'_> {
    /// `b + w (y − b)` per vertex: `y` (`#V` points) over the backdrop.
    pub fn over(&self, y: &[[f64; 3]]) -> Vec<[f64; 3]> {
        y.iter()
            .zip(self.points)
            .zip(self.patch_weight)
            .map(|((y, b), &w)| [b[0] + w * (y[0] - b[0]), b[1] + w * (y[1] - b[1]), b[2] + w * (y[2] - b[2])])
            .collect()
    }
}

/// Gradient-domain reconstruction from overlapping posed patches: the blend of the patches'
/// *edge vectors* (with the layout's weights), integrated in least squares and tied to the
/// position blend by a weak per-vertex anchor:
///
/// `min_x Σ_(a,b) ‖(x_a − x_b) − Σ_i ŵ_i(ab) (x_i(a) − x_i(b))‖² + μ Σ_v ‖x_v − y_v‖²`
///
/// with `y` = [`blend_patches`] and `ŵ_i(ab)` the mean of patch `i`'s weights at `a` and `b`,
/// normalised over the patches holding the whole edge. The gradient of a position blend
/// `Σ w_i x_i` is `Σ w_i ∇x_i + Σ ∇w_i (x_i − x̄)`: wherever neighbouring patches disagree, the
/// second term tilts the surface across the blend band, which is a normal error. Blending edge
/// vectors drops it; the anchor keeps the low frequencies (scales above ≈ `1/√μ` edges) of the
/// position blend. The matrix `L + μI` (uniform graph Laplacian) depends only on the topology:
/// it is factored once per model.
#[derive(Debug)]
pub struct GradientBlend {
    n_vertices: usize,
    /// Edges carrying a patch term.
    edges: Vec<[u32; 2]>,
    /// Per edge, `terms[offsets[e]..offsets[e + 1]]`.
    offsets: Vec<u32>,
    /// `(patch, local a, local b, normalised weight)`.
    terms: Vec<(u32, u32, u32, f64)>,
    anchor: f64,
    factor: SpdFactor,
}

impl GradientBlend {
    /// Builds and factors the system for `layout` on `mesh`'s topology with anchor weight `anchor`
    /// (`μ`, relative to one edge term; > 0).
    pub fn new(layout: &PatchLayout, mesh: &Mesh, anchor: f64) -> Result<GradientBlend, SparseError> {
        let nv = mesh.n_vertices();
        let mut member: Vec<Vec<(u32, u32, f64)>> = vec![Vec::new(); nv];
        for (p, patch) in layout.patches.iter().enumerate() {
            for (q, (&v, &w)) in patch.vertices.iter().zip(&patch.weights).enumerate() {
                member[v as usize].push((p as u32, q as u32, w as f64));
            }
        }
        let mut edges = Vec::new();
        let mut offsets = vec![0u32];
        let mut terms = Vec::new();
        for [a, b] in crate::mesh::adjacency::edges(mesh) {
            let start = terms.len();
            let mut total = 0.0;
            for &(p, qa, wa) in &member[a as usize] {
                if let Some(&(_, qb, wb)) = member[b as usize].iter().find(|m| m.0 == p) {
                    let w = 0.5 * (wa + wb);
                    terms.push((p, qa, qb, w));
                    total += w;
                }
            }
            let count = terms.len() - start;
            if count == 0 {
                continue;
            }
            for t in &mut terms[start..] {
                t.3 = if total > 0.0 { t.3 / total } else { 1.0 / count as f64 };
            }
            edges.push([a, b]);
            offsets.push(terms.len() as u32);
        }
        let mut entries: Vec<(usize, usize)> = (0..nv).map(|v| (v, v)).collect();
        let mut values: Vec<f64> = vec![anchor; nv];
        for &[a, b] in &edges {
            let (a, b) = (a as usize, b as usize);
            values[a] += 1.0;
            values[b] += 1.0;
            entries.push((a.max(b), a.min(b)));
            values.push(-1.0);
        }
        let factor = SpdPattern::with_use(nv, &entries, FactorUse::ManySolves)?.factor(&values)?;
        Ok(GradientBlend {
            n_vertices: nv,
            edges,
            offsets,
            terms,
            anchor,
            factor,
        })
    }

    /// The reconstruction from `patch_points` (as for [`blend_patches`]); returns `#V` points.
    pub fn blend(&self, layout: &PatchLayout, patch_points: &[Vec<[f64; 3]>]) -> Vec<[f64; 3]> {
        self.blend_over(layout, patch_points, None)
    }

    /// As [`Self::blend`], the patches blended over `backdrop` when given: edge vectors
    /// `w_ab g_patches + (1 − w_ab)(b_a − b_b)`, anchored to the position blend over the backdrop
    /// — so a change of weight across the surface tilts nothing.
    pub fn blend_over(&self, layout: &PatchLayout, patch_points: &[Vec<[f64; 3]>], backdrop: Option<&Backdrop<'_>>) -> Vec<[f64; 3]> {
        let mut y = blend_patches(layout, patch_points, self.n_vertices);
        if let Some(b) = backdrop {
            y = b.over(&y);
        }
        let mut rhs = Mat::<f64>::from_fn(self.n_vertices, 3, |v, k| self.anchor * y[v][k]);
        for (e, &[a, b]) in self.edges.iter().enumerate() {
            let mut g = [0.0f64; 3];
            for &(p, qa, qb, w) in &self.terms[self.offsets[e] as usize..self.offsets[e + 1] as usize] {
                let (pa, pb) = (patch_points[p as usize][qa as usize], patch_points[p as usize][qb as usize]);
                for k in 0..3 {
                    g[k] += w * (pa[k] - pb[k]);
                }
            }
            if let Some(bd) = backdrop {
                let (a, b) = (a as usize, b as usize);
                let w = 0.5 * (bd.patch_weight[a] + bd.patch_weight[b]);
                for k in 0..3 {
                    g[k] = w * g[k] + (1.0 - w) * (bd.points[a][k] - bd.points[b][k]);
                }
            }
            for k in 0..3 {
                rhs[(a as usize, k)] += g[k];
                rhs[(b as usize, k)] -= g[k];
            }
        }
        self.factor.solve_in_place(&mut rhs);
        (0..self.n_vertices).map(|v| [rhs[(v, 0)], rhs[(v, 1)], rhs[(v, 2)]]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(mesh: &Mesh) -> PatchLayout {
        // Four quadrant patches on a grid.
        let w = (mesh.n_vertices() as f64).sqrt() as usize;
        let labels: Vec<u32> = (0..mesh.n_vertices())
            .map(|k| (2 * ((k / w) * 2 / w) + (k % w) * 2 / w) as u32)
            .collect();
        PatchLayout::from_labels(mesh, &labels, 0.2).unwrap()
    }

    fn surface(p: [f64; 3]) -> [f64; 3] {
        [p[0], p[1], 0.3 * (p[0] * 0.4).sin() * (p[1] * 0.3).cos()]
    }

    #[test]
    fn gradient_blend_reproduces_agreeing_patches() {
        let mesh = Mesh::quad_grid(16);
        let layout = layout(&mesh);
        let truth: Vec<[f64; 3]> = mesh.points.iter().map(|&p| surface(p)).collect();
        let patches: Vec<Vec<[f64; 3]>> = layout
            .patches
            .iter()
            .map(|p| p.vertices.iter().map(|&v| truth[v as usize]).collect())
            .collect();
        let g = GradientBlend::new(&layout, &mesh, 0.1).unwrap();
        for (a, b) in g.blend(&layout, &patches).iter().zip(&truth) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-9, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn gradient_blend_removes_the_tilt_of_a_disagreeing_patch() {
        // One patch offset by a constant: the position blend tilts the surface across the
        // blend band, the gradient blend keeps every edge vector (the offset is integrated away
        // towards the anchor's mean).
        let mesh = Mesh::quad_grid(16);
        let layout = layout(&mesh);
        let truth: Vec<[f64; 3]> = mesh.points.iter().map(|&p| surface(p)).collect();
        let patches: Vec<Vec<[f64; 3]>> = layout
            .patches
            .iter()
            .enumerate()
            .map(|(i, p)| {
                p.vertices
                    .iter()
                    .map(|&v| {
                        let t = truth[v as usize];
                        if i == 0 {
                            [t[0], t[1], t[2] + 0.5]
                        } else {
                            t
                        }
                    })
                    .collect()
            })
            .collect();
        let edge_err = |x: &[[f64; 3]]| {
            crate::mesh::adjacency::edges(&mesh)
                .iter()
                .map(|&[a, b]| {
                    let (a, b) = (a as usize, b as usize);
                    (0..3)
                        .map(|k| ((x[a][k] - x[b][k]) - (truth[a][k] - truth[b][k])).powi(2))
                        .sum::<f64>()
                })
                .sum::<f64>()
        };
        let positions = blend_patches(&layout, &patches, mesh.n_vertices());
        let gradient = GradientBlend::new(&layout, &mesh, 0.1).unwrap().blend(&layout, &patches);
        assert!(
            edge_err(&gradient) < 0.2 * edge_err(&positions),
            "{} vs {}",
            edge_err(&gradient),
            edge_err(&positions)
        );
    }
}
