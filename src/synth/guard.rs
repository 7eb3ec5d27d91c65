//! The fold guard of `global-local` (an addition to the paper): no fold the training data does
//! not show.
//!
//! Under strong compression — the skin under the chin in jawOpen, an upper lid pushed down by
//! the brow — a patch's fit in its low-dimensional basis can fold a few triangles (measured: up
//! to 18 in one of 132 held-out shapes of a 20k-vertex procedural set, where neither the truth
//! nor deformation transfer folds any). Folds are not artifacts everywhere: lids close and lips
//! roll over, and the ICT-based data folds hundreds of triangles per expression, which
//! global-local rightly reproduces. So a fold is judged against the training data: a triangle
//! of the result turned more than 90° from the target's neutral, in an expression where no
//! training identity folds that triangle (`ModelInfo::training_folds`), and where the coarse
//! shape `t + e^k − e^n` does not fold it either, is an artifact. Around each, the patches'
//! weight in the reconstruction ([`crate::synth::reconstruct::Backdrop`]) is taken to zero
//! over a small region (its vertices and `core` rings, fading out over `fall` more rings) and
//! the shape is reconstructed again, so the coarse shape stands in there — up to `rounds` times
//! with growing regions.

use crate::mesh::adjacency::{vertex_adjacency, VertexAdjacency};
use crate::mesh::triangulate::triangulate;
use crate::mesh::{cross, dot, sub, Mesh};
use crate::synth::fade::smoothstep;

/// Default number of guard rounds (0 = off).
pub const DEFAULT_FOLD_GUARD_ROUNDS: usize = 3;

/// The template's triangles and vertex adjacency, built once per model.
#[derive(Clone, Debug)]
pub struct FoldGuard {
    triangles: Vec<[u32; 3]>,
    adjacency: VertexAdjacency,
}

impl FoldGuard {
    /// For `mesh`'s topology (its fan triangulation, as the evaluation uses).
    pub fn new(mesh: &Mesh) -> FoldGuard {
        FoldGuard {
            triangles: triangulate(mesh),
            adjacency: vertex_adjacency(mesh),
        }
    }

    /// Number of triangles.
    pub fn n_triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Indices of the triangles of `result` whose normal is turned more than 90° from the same
    /// triangle's in `neutral`, while `coarse`'s is not and `known[t]` is false (all `#V`
    /// points; `known`: one flag per triangle, the folds the training data shows). Degenerate
    /// triangles count as not folded.
    pub fn artifacts(&self, result: &[[f64; 3]], neutral: &[[f64; 3]], coarse: &[[f64; 3]], known: &[bool]) -> Vec<usize> {
        let normal = |p: &[[f64; 3]], t: &[u32; 3]| {
            let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
            cross(sub(b, a), sub(c, a))
        };
        self.triangles
            .iter()
            .enumerate()
            .filter(|&(i, t)| {
                !known.get(i).copied().unwrap_or(true) && {
                    let n = normal(neutral, t);
                    dot(normal(result, t), n) < 0.0 && dot(normal(coarse, t), n) >= 0.0
                }
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// Per vertex (`#V`), a weight in [0, 1]: 1 on the vertices of the `folded` triangles and
    /// `core` rings around them, then falling smoothly to 0 over `fall` more rings.
    pub fn region(&self, folded: &[usize], core: usize, fall: usize) -> Vec<f64> {
        let nv = self.adjacency.n_vertices();
        let mut ring = vec![usize::MAX; nv];
        let mut front: Vec<usize> = Vec::new();
        for &t in folded {
            for &v in &self.triangles[t] {
                if ring[v as usize] == usize::MAX {
                    ring[v as usize] = 0;
                    front.push(v as usize);
                }
            }
        }
        let last = core + fall;
        for r in 1..=last {
            let mut next = Vec::new();
            for &v in &front {
                for &u in self.adjacency.neighbors(v) {
                    if ring[u as usize] == usize::MAX {
                        ring[u as usize] = r;
                        next.push(u as usize);
                    }
                }
            }
            front = next;
        }
        ring.iter()
            .map(|&r| match r {
                usize::MAX => 0.0,
                r if r <= core => 1.0,
                r => smoothstep(1.0 - (r - core) as f64 / (fall + 1) as f64),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unknown_fold_is_found_a_known_one_kept_and_the_region_falls_off_with_the_rings() {
        let mesh = Mesh::quad_grid(10);
        let guard = FoldGuard::new(&mesh);
        let neutral = mesh.points.clone();
        let none = vec![false; guard.n_triangles()];
        assert!(guard.artifacts(&neutral, &neutral, &neutral, &none).is_empty());
        // Push one interior vertex far across its neighbours: the triangles around it fold.
        let mut result = neutral.clone();
        let v = 5 * 11 + 5;
        result[v][0] += 2.5;
        let folded = guard.artifacts(&result, &neutral, &neutral, &none);
        assert!(!folded.is_empty());
        // Folds the training data shows, or the coarse shape has too, are not artifacts.
        let mut known = none.clone();
        for &t in &folded {
            known[t] = true;
        }
        assert!(guard.artifacts(&result, &neutral, &neutral, &known).is_empty());
        assert!(guard.artifacts(&result, &neutral, &result, &none).is_empty());
        let w = guard.region(&folded, 1, 2);
        assert_eq!(w[v], 1.0);
        assert_eq!(w[0], 0.0, "a far corner is outside the region");
        let mut last = 1.0;
        // Along the row through v, away from it: non-increasing, reaching 0.
        for x in 5..11 {
            let u = 5 * 11 + x;
            assert!(w[u] <= last && (0.0..=1.0).contains(&w[u]), "{x}: {}", w[u]);
            last = w[u];
        }
        assert_eq!(last, 0.0);
    }
}
