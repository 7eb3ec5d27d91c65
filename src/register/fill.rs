//! Filling what the scan does not show (holes, rejected correspondences) from the global model.
//!
//! Given the registered points `r`, the global model's identity fit `f` to the trusted ones, and
//! which vertices are trusted, the result keeps `r` where trusted and is `f + d` elsewhere, with
//! the offset field `d = r − f` known on the trusted vertices and extended harmonically (graph
//! Laplacian, `Σ_{j ~ i} (d_i − d_j) = 0`) over the untrusted ones: the hole gets the model's
//! face shape, moved smoothly so that it joins the registered surface without a step. A region
//! with no trusted vertex around it falls back to the plain model fit (`d → 0`, a tiny
//! regulariser).

use faer::Mat;

use crate::mesh::adjacency::vertex_adjacency;
use crate::mesh::Mesh;
use crate::sparse::{SparseError, SpdPattern};

/// `#V` points: `registered` where `trusted`, the model fit plus the harmonic offset elsewhere.
pub fn fill_untrusted(
    template: &Mesh,
    registered: &[[f64; 3]],
    model_fit: &[[f64; 3]],
    trusted: &[bool],
) -> Result<Vec<[f64; 3]>, SparseError> {
    let n = template.n_vertices();
    let unknown: Vec<usize> = (0..n).filter(|&v| !trusted[v]).collect();
    let mut out = registered.to_vec();
    if unknown.is_empty() {
        return Ok(out);
    }
    let mut slot = vec![usize::MAX; n];
    for (k, &v) in unknown.iter().enumerate() {
        slot[v] = k;
    }
    let adj = vertex_adjacency(template);
    let eps = 1e-3;
    let mut entries = Vec::new();
    let mut values = Vec::new();
    let mut rhs = Mat::<f64>::zeros(unknown.len(), 3);
    for (k, &v) in unknown.iter().enumerate() {
        let nb = adj.neighbors(v);
        entries.push((k, k));
        values.push(nb.len() as f64 + eps);
        for &w in nb {
            let w = w as usize;
            if trusted[w] {
                for c in 0..3 {
                    rhs[(k, c)] += registered[w][c] - model_fit[w][c];
                }
            } else if slot[w] < k {
                entries.push((k, slot[w]));
                values.push(-1.0);
            }
        }
    }
    let pattern = SpdPattern::new(unknown.len(), &entries)?;
    pattern.factor(&values)?.solve_in_place(&mut rhs);
    for (k, &v) in unknown.iter().enumerate() {
        for c in 0..3 {
            out[v][c] = model_fit[v][c] + rhs[(k, c)];
        }
    }
    Ok(out)
}

/// Trusted vertices shrunk by `rings` rings of neighbours of untrusted ones (correspondences at
/// the rim of a hole are the least reliable).
pub fn erode(template: &Mesh, trusted: &[bool], rings: usize) -> Vec<bool> {
    let adj = vertex_adjacency(template);
    let mut t = trusted.to_vec();
    for _ in 0..rings {
        let prev = t.clone();
        for (v, tv) in t.iter_mut().enumerate() {
            if *tv && adj.neighbors(v).iter().any(|&w| !prev[w as usize]) {
                *tv = false;
            }
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hole_gets_the_model_shape_shifted_by_the_surrounding_offset() {
        let grid = Mesh::quad_grid(8);
        let n = grid.n_vertices();
        let model: Vec<[f64; 3]> = grid.points.iter().map(|p| [p[0], p[1], (p[0] * 0.3).sin()]).collect();
        // Registered = model + 2 in z everywhere, but the middle is garbage and untrusted.
        let mut reg: Vec<[f64; 3]> = model.iter().map(|p| [p[0], p[1], p[2] + 2.0]).collect();
        let trusted: Vec<bool> = grid
            .points
            .iter()
            .map(|p| !((3.0..=5.0).contains(&p[0]) && (3.0..=5.0).contains(&p[1])))
            .collect();
        for v in 0..n {
            if !trusted[v] {
                reg[v][2] = 100.0;
            }
        }
        let out = fill_untrusted(&grid, &reg, &model, &trusted).unwrap();
        for v in 0..n {
            assert!((out[v][2] - (model[v][2] + 2.0)).abs() < 1e-2, "vertex {v}: {:?}", out[v]);
        }
        let eroded = erode(&grid, &trusted, 1);
        // 3 × 3 untrusted plus their 12 axis neighbours (quad grids have no diagonal edges).
        assert_eq!(eroded.iter().filter(|&&t| !t).count(), 21);
    }
}
