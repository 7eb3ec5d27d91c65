//! The folds the training data shows: per expression, the template triangles that turn more
//! than 90° from their own neutral in at least one training identity (closing lids, rolling
//! lips). Synthesis uses them to tell a fold the data knows from an artifact of a patch fit
//! (`synth::guard`).

use std::collections::BTreeMap;

use rayon::prelude::*;

use crate::dataset::Dataset;
use crate::mesh::{cross, dot, sub};

/// Per expression name (the neutral's list is empty), the ascending indices into `triangles`
/// (the template's fan triangulation) of the triangles some identity of `ds` folds in it.
pub fn training_folds(ds: &Dataset, triangles: &[[u32; 3]]) -> BTreeMap<String, Vec<u32>> {
    training_fold_counts(ds, triangles)
        .into_iter()
        .map(|(name, list)| (name, list.into_iter().map(|(t, _)| t).collect()))
        .collect()
}

/// As [`training_folds`], each triangle with the number of training identities that fold it.
pub fn training_fold_counts(ds: &Dataset, triangles: &[[u32; 3]]) -> BTreeMap<String, Vec<(u32, u32)>> {
    let normals = |i: usize, e: usize| -> Vec<[f64; 3]> {
        let s = ds.shape(i, e);
        let p = |v: u32| [s[3 * v as usize] as f64, s[3 * v as usize + 1] as f64, s[3 * v as usize + 2] as f64];
        triangles
            .iter()
            .map(|t| cross(sub(p(t[1]), p(t[0])), sub(p(t[2]), p(t[0]))))
            .collect()
    };
    let per_identity: Vec<Vec<Vec<bool>>> = (0..ds.n_identities())
        .into_par_iter()
        .map(|i| {
            let n = normals(i, ds.neutral);
            (0..ds.n_expressions())
                .map(|e| {
                    if e == ds.neutral {
                        Vec::new()
                    } else {
                        normals(i, e).iter().zip(&n).map(|(a, b)| dot(*a, *b) < 0.0).collect()
                    }
                })
                .collect()
        })
        .collect();
    ds.expressions
        .iter()
        .enumerate()
        .map(|(e, name)| {
            let folds = if e == ds.neutral {
                Vec::new()
            } else {
                (0..triangles.len())
                    .filter_map(|t| {
                        let n = per_identity.iter().filter(|f| f[e][t]).count() as u32;
                        (n > 0).then_some((t as u32, n))
                    })
                    .collect()
            };
            (name.clone(), folds)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Units;
    use crate::mesh::Mesh;

    #[test]
    fn a_triangle_folded_by_one_identity_is_listed_for_that_expression_only() {
        let mesh = Mesh::quad_grid(2);
        let triangles = crate::mesh::triangulate::triangulate(&mesh);
        let flat: Vec<f32> = mesh.points.iter().flat_map(|p| p.iter().map(|&c| c as f32)).collect();
        // Identity 1, expression 1: the centre vertex pushed across its neighbours.
        let mut folded = flat.clone();
        folded[3 * 4] += 2.5;
        let mut shapes = Vec::new();
        for (i, e) in [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)] {
            shapes.extend_from_slice(if (i, e) == (1, 1) { &folded } else { &flat });
        }
        let ds = Dataset {
            root: None,
            units: Units::Mm,
            template: mesh,
            identities: vec!["a".into(), "b".into()],
            expressions: vec!["neutral".into(), "x".into(), "y".into()],
            neutral: 0,
            shapes,
            landmarks: Default::default(),
            markers: None,
            patches: None,
            eval_vertices: None,
        };
        let f = training_folds(&ds, &triangles);
        assert!(f["neutral"].is_empty() && f["y"].is_empty());
        assert!(!f["x"].is_empty());
        for &t in &f["x"] {
            assert!(triangles[t as usize].contains(&4));
        }
    }
}
