//! A coarser copy of a dataset on a subset of its own vertices, for choices that rank the same
//! at a lower resolution (training's held-out validation at paper scale, `eval::validate`).
//!
//! The template is simplified by edge collapse (meshoptimizer's quadric simplifier, the
//! `meshopt` crate) on the mean training neutral; the simplifier only ever keeps original
//! vertices, so every shape of every identity is the original data at the kept vertices — no
//! resampling. Landmarks, markers and the mesh border are locked (never collapsed), so the
//! global model sees the same markers and the face keeps its outline. Per-corner UVs are
//! dropped (nothing scored needs them); the artist patch layout, evaluation vertices and
//! landmarks are carried over on the kept vertices.

use std::collections::BTreeMap;

use meshopt::SimplifyOptions;

use crate::dataset::Dataset;
use crate::mesh::triangulate::triangulate;
use crate::mesh::Mesh;

/// Errors of the decimation.
#[derive(Debug, thiserror::Error)]
pub enum DecimateError {
    /// The template triangulates to no triangles.
    #[error("the dataset has no triangles to simplify")]
    Empty,
    /// The simplifier kept fewer than one triangle or 4 vertices.
    #[error("simplifying {from} vertices towards {target} kept only {kept} triangles")]
    Degenerate {
        /// Vertices `#V` of the full template.
        from: usize,
        /// The vertex count asked for (`max_vertices`).
        target: usize,
        /// Triangles the simplifier kept.
        kept: usize,
    },
}

/// The dataset on about `max_vertices` of its vertices (itself, cloned, when it has no more).
/// Returns the coarse dataset and, per coarse vertex, its index in `ds`.
pub fn decimate(ds: &Dataset, max_vertices: usize) -> Result<(Dataset, Vec<u32>), DecimateError> {
    let nv = ds.n_vertices();
    if nv <= max_vertices {
        return Ok((ds.clone(), (0..nv as u32).collect()));
    }
    let triangles = triangulate(&ds.template);
    if triangles.is_empty() {
        return Err(DecimateError::Empty);
    }
    let indices: Vec<u32> = triangles.iter().flatten().copied().collect();
    // Mean training neutral (mm), f32 as the simplifier wants.
    let mut mean = vec![[0f32; 3]; nv];
    for i in 0..ds.n_identities() {
        for (m, c) in mean.iter_mut().zip(ds.shape(i, ds.neutral).chunks_exact(3)) {
            for k in 0..3 {
                m[k] += c[k] / ds.n_identities() as f32;
            }
        }
    }
    let mut lock = vec![false; nv];
    for &v in ds.landmarks.values().chain(ds.markers.iter().flatten()) {
        if let Some(l) = lock.get_mut(v as usize) {
            *l = true;
        }
    }
    // Vertices in use (isolated ones cannot be kept by a triangle simplifier).
    let used = |idx: &[u32]| -> Vec<u32> {
        let mut seen = vec![false; nv];
        for &v in idx {
            seen[v as usize] = true;
        }
        (0..nv as u32).filter(|&v| seen[v as usize]).collect()
    };
    // The index target: triangles scale with vertices; refine once or twice on what it gave.
    let mut target = (indices.len() as f64 * max_vertices as f64 / nv as f64) as usize / 3 * 3;
    let mut simplified = Vec::new();
    for _ in 0..4 {
        simplified = meshopt::simplify_with_locks_decoder(&indices, &mean, &lock, target.max(3), 1.0, SimplifyOptions::LockBorder, None);
        let kept = used(&simplified).len();
        if kept <= max_vertices + max_vertices / 10 || kept == 0 {
            break;
        }
        target = (target as f64 * max_vertices as f64 / kept as f64) as usize / 3 * 3;
    }
    let keep = used(&simplified);
    if simplified.len() < 3 || keep.len() < 4 {
        return Err(DecimateError::Degenerate {
            from: nv,
            target: max_vertices,
            kept: simplified.len() / 3,
        });
    }
    let mut new_of = vec![u32::MAX; nv];
    for (n, &v) in keep.iter().enumerate() {
        new_of[v as usize] = n as u32;
    }
    let remap = |v: u32| new_of.get(v as usize).copied().filter(|&n| n != u32::MAX);
    let polygons: Vec<[u32; 3]> = simplified
        .chunks_exact(3)
        .map(|t| [new_of[t[0] as usize], new_of[t[1] as usize], new_of[t[2] as usize]])
        .collect();
    let points: Vec<[f64; 3]> = keep.iter().map(|&v| ds.template.points[v as usize]).collect();
    let template = Mesh::from_polygons(points, &polygons);
    let mut shapes = Vec::with_capacity(ds.n_identities() * ds.n_expressions() * 3 * keep.len());
    for i in 0..ds.n_identities() {
        for e in 0..ds.n_expressions() {
            let s = ds.shape(i, e);
            for &v in &keep {
                shapes.extend_from_slice(&s[3 * v as usize..3 * v as usize + 3]);
            }
        }
    }
    let subset = |list: &Option<Vec<u32>>| -> Option<Vec<u32>> {
        list.as_ref()
            .map(|l| l.iter().filter_map(|&v| remap(v)).collect::<Vec<u32>>())
            .filter(|l| !l.is_empty())
    };
    let landmarks: BTreeMap<String, u32> = ds.landmarks.iter().filter_map(|(k, &v)| remap(v).map(|n| (k.clone(), n))).collect();
    let out = Dataset {
        template,
        shapes,
        landmarks,
        patches: ds.patches.as_ref().map(|p| keep.iter().map(|&v| p[v as usize]).collect()),
        markers: subset(&ds.markers),
        eval_vertices: subset(&ds.eval_vertices),
        ..ds.clone_without_shapes()
    };
    Ok((out, keep))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::procedural::{generate, GeneratorConfig};

    #[test]
    fn keeps_original_vertices_locks_and_data() {
        let ds = generate(&GeneratorConfig {
            identities: 4,
            expressions: 3,
            vertices: 3000,
            ..GeneratorConfig::default()
        })
        .unwrap();
        let (small, keep) = decimate(&ds, 800).unwrap();
        assert!(
            small.n_vertices() <= 880 && small.n_vertices() >= 400,
            "{} vertices",
            small.n_vertices()
        );
        assert_eq!(keep.len(), small.n_vertices());
        assert!(keep.windows(2).all(|w| w[0] < w[1]));
        for (name, &v) in &ds.landmarks {
            assert_eq!(keep[small.landmarks[name] as usize], v, "landmark {name} kept in place");
        }
        for i in 0..ds.n_identities() {
            for e in 0..ds.n_expressions() {
                for (n, &v) in keep.iter().enumerate() {
                    assert_eq!(
                        &small.shape(i, e)[3 * n..3 * n + 3],
                        &ds.shape(i, e)[3 * v as usize..3 * v as usize + 3]
                    );
                }
            }
        }
        assert!(small
            .template
            .faces()
            .all(|f| f.len() == 3 && f.iter().all(|&v| (v as usize) < small.n_vertices())));
        let (same, all) = decimate(&ds, 5000).unwrap();
        assert_eq!(same.n_vertices(), ds.n_vertices());
        assert_eq!(all.len(), ds.n_vertices());
    }
}
