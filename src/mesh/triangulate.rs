//! Triangulation of polygon meshes (for export to triangle-only formats such as glTF).
//!
//! The default rule, [`TriangulationRule::Fan`], cuts polygon `(c_0, …, c_{n−1})` into the fan
//! `(c_0, c_i, c_{i+1})` for `i = 1 … n−2`; a quad `(a, b, c, d)` becomes `(a, b, c)`,
//! `(a, c, d)`, split along its first-to-third diagonal. It depends on the topology only, so
//! every shape of a blendshape rig is cut the same way — which an export of morph targets
//! needs. [`TriangulationRule::ShorterDiagonal`] instead splits each quad along its shorter
//! diagonal in the mesh's own points (ties → the fan split), which suits a single static mesh.
//! Polygons with more than four corners always use the fan, which is correct for convex (and
//! star-shaped around `c_0`) polygons. Triangles keep the corner order, hence the orientation,
//! of their polygon. A polygon with `n` corners gives `n − 2` triangles.

use super::{dot, sub, Mesh};

/// How polygons are cut into triangles (see the module documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TriangulationRule {
    /// Fan from the first corner; independent of point positions.
    #[default]
    Fan,
    /// Quads along their shorter diagonal; other polygons as [`TriangulationRule::Fan`].
    ShorterDiagonal,
}

/// A triangle of a triangulated mesh, with where it came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Triangle {
    /// Vertex indices, in the corner order of the source polygon.
    pub vertices: [u32; 3],
    /// Index of the source polygon, `0 … #F − 1`.
    pub face: u32,
    /// The triangle's corners as indices into [`Mesh::face_indices`] (and hence into
    /// `Uvs::corner_indices`): `mesh.face_indices[corners[k]] == vertices[k]`.
    pub corners: [u32; 3],
}

/// Number of triangles the mesh triangulates into: `Σ_f (#corners(f) − 2)`.
pub fn triangle_count(mesh: &Mesh) -> usize {
    mesh.faces().map(|f| f.len().saturating_sub(2)).sum()
}

/// `#T` triangles (vertex index triples) by the fan rule.
pub fn triangulate(mesh: &Mesh) -> Vec<[u32; 3]> {
    triangulate_with(mesh, TriangulationRule::Fan)
        .into_iter()
        .map(|t| t.vertices)
        .collect()
}

/// `#T` triangles by `rule`, each with its source polygon and corners. Triangles are grouped
/// by polygon, in polygon order. The mesh must be valid ([`Mesh::validate`]).
pub fn triangulate_with(mesh: &Mesh, rule: TriangulationRule) -> Vec<Triangle> {
    let mut out = Vec::with_capacity(triangle_count(mesh));
    for f in 0..mesh.n_faces() {
        let r = mesh.face_corners(f);
        let c0 = r.start as u32;
        let n = r.len() as u32;
        let split_other_diagonal = rule == TriangulationRule::ShorterDiagonal && n == 4 && {
            let p = |k: u32| mesh.points[mesh.face_indices[(c0 + k) as usize] as usize];
            let d02 = sub(p(2), p(0));
            let d13 = sub(p(3), p(1));
            dot(d13, d13) < dot(d02, d02)
        };
        // Fan around local corner `apex`, visiting the corners cyclically from there.
        let apex = if split_other_diagonal { 1 } else { 0 };
        for i in 1..n.saturating_sub(1) {
            let corners = [c0 + apex, c0 + (apex + i) % n, c0 + (apex + i + 1) % n];
            out.push(Triangle {
                vertices: corners.map(|c| mesh.face_indices[c as usize]),
                face: f as u32,
                corners,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::normals::polygon_area_vector;

    fn mixed() -> Mesh {
        let points = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
            [2.0, 1.0, 0.0],
            [1.5, 2.0, 0.0],
        ];
        Mesh::from_polygons(points, &[vec![0u32, 1, 4, 3], vec![3, 4, 6], vec![1, 2, 5, 6, 4]])
    }

    #[test]
    fn counts_and_fan_order() {
        let mesh = mixed();
        assert_eq!(triangle_count(&mesh), 2 + 1 + 3);
        let tris = triangulate(&mesh);
        assert_eq!(tris, vec![[0, 1, 4], [0, 4, 3], [3, 4, 6], [1, 2, 5], [1, 5, 6], [1, 6, 4]]);
    }

    #[test]
    fn sources_point_back_to_polygons_and_corners() {
        let mesh = mixed();
        let tris = triangulate_with(&mesh, TriangulationRule::Fan);
        assert_eq!(tris.iter().map(|t| t.face).collect::<Vec<_>>(), vec![0, 0, 1, 2, 2, 2]);
        for t in &tris {
            for k in 0..3 {
                assert_eq!(mesh.face_indices[t.corners[k] as usize], t.vertices[k]);
                assert!(mesh.face_corners(t.face as usize).contains(&(t.corners[k] as usize)));
            }
        }
        // Triangles keep orientation and cover the polygon: their areas add up.
        for f in 0..mesh.n_faces() {
            let whole = polygon_area_vector(&mesh.points, mesh.face(f));
            let parts: f64 = tris
                .iter()
                .filter(|t| t.face as usize == f)
                .map(|t| polygon_area_vector(&mesh.points, &t.vertices)[2])
                .sum();
            assert!((whole[2] - parts).abs() < 1e-12 && whole[2] > 0.0);
        }
    }

    #[test]
    fn shorter_diagonal_rule() {
        // A kite whose 0–2 diagonal is long and 1–3 diagonal short.
        let points = vec![[0.0, 0.0, 0.0], [2.0, -0.5, 0.0], [4.0, 0.0, 0.0], [2.0, 0.5, 0.0]];
        let mesh = Mesh::from_polygons(points, &[[0u32, 1, 2, 3]]);
        let fan = triangulate_with(&mesh, TriangulationRule::Fan);
        assert_eq!(fan.iter().map(|t| t.vertices).collect::<Vec<_>>(), vec![[0, 1, 2], [0, 2, 3]]);
        let short = triangulate_with(&mesh, TriangulationRule::ShorterDiagonal);
        assert_eq!(short.iter().map(|t| t.vertices).collect::<Vec<_>>(), vec![[1, 2, 3], [1, 3, 0]]);
        assert_eq!(short[1].corners, [1, 3, 0]);
        // Square: tie → same as the fan.
        let square = Mesh::from_polygons(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            &[[0u32, 1, 2, 3]],
        );
        assert_eq!(
            triangulate_with(&square, TriangulationRule::ShorterDiagonal),
            triangulate_with(&square, TriangulationRule::Fan)
        );
    }
}
