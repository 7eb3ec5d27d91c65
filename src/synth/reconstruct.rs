//! Mesh reconstruction from overlapping posed patches (paper §6.3.4, after [WBGB16]): every
//! vertex is the blend of its patches' positions with the layout's weights, which fall smoothly
//! to zero at each patch's border, so there are no seams.

use crate::model::patches::PatchLayout;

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
