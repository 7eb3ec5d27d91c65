//! Face and vertex normals of polygon meshes.
//!
//! Polygon normals use Newell's method, written as the sum of the cross products of a fan
//! around the first corner, `Σ (p_i − p_0) × (p_{i+1} − p_0)`: for any polygon (planar or not,
//! convex or not) this is twice its vector area, so its length is twice the area (mm² when the
//! points are in mm) and its direction follows the counter-clockwise corner order. Measuring
//! from `p_0` instead of the origin keeps it accurate far from the origin.
//!
//! Vertex normals sum these unnormalised polygon vectors over the incident faces, i.e. they
//! are area-weighted, and normalise the sum. A vertex used by no face, or whose incident
//! faces cancel out or have zero area, gets `[0, 0, 0]`; callers must treat a zero normal as
//! "undefined". The same convention holds for degenerate faces in [`face_normals`].
//!
//! The `_for` variants take the points separately so the normals of any shape in the mesh's
//! topology (e.g. every expression of a dataset) can be computed without building a mesh.
//! Meshes are assumed valid ([`Mesh::validate`]); an index out of range panics.

use super::{add, cross, norm, scale, sub, Mesh};

/// Twice the vector area of `polygon` (vertex indices into `points`), by Newell's method.
/// Length: 2 × area (units²); `[0, 0, 0]` for fewer than 3 corners.
pub fn polygon_area_vector(points: &[[f64; 3]], polygon: &[u32]) -> [f64; 3] {
    let Some((&first, rest)) = polygon.split_first() else {
        return [0.0; 3];
    };
    let p0 = points[first as usize];
    let mut n = [0.0; 3];
    for w in rest.windows(2) {
        let a = sub(points[w[0] as usize], p0);
        let b = sub(points[w[1] as usize], p0);
        n = add(n, cross(a, b));
    }
    n
}

/// `v / |v|`, or `[0, 0, 0]` when `|v|` is zero or not finite.
fn normalized(v: [f64; 3]) -> [f64; 3] {
    let l = norm(v);
    if l > 0.0 && l.is_finite() {
        scale(v, 1.0 / l)
    } else {
        [0.0; 3]
    }
}

/// `#F` unit face normals of `mesh` (`[0, 0, 0]` for zero-area faces).
pub fn face_normals(mesh: &Mesh) -> Vec<[f64; 3]> {
    face_normals_for(mesh, &mesh.points)
}

/// `#F` unit face normals of the shape `points` (`#V` entries) in the topology of `mesh`.
pub fn face_normals_for(mesh: &Mesh, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    assert_eq!(points.len(), mesh.n_vertices(), "points must match the mesh's vertex count");
    mesh.faces().map(|f| normalized(polygon_area_vector(points, f))).collect()
}

/// `#V` unit, area-weighted vertex normals of `mesh` (`[0, 0, 0]` where undefined).
pub fn vertex_normals(mesh: &Mesh) -> Vec<[f64; 3]> {
    vertex_normals_for(mesh, &mesh.points)
}

/// `#V` unit, area-weighted vertex normals of the shape `points` (`#V` entries) in the
/// topology of `mesh` (`[0, 0, 0]` where undefined).
pub fn vertex_normals_for(mesh: &Mesh, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
    assert_eq!(points.len(), mesh.n_vertices(), "points must match the mesh's vertex count");
    let mut sums = vec![[0.0; 3]; points.len()];
    for f in mesh.faces() {
        let n = polygon_area_vector(points, f);
        for &v in f {
            sums[v as usize] = add(sums[v as usize], n);
        }
    }
    sums.into_iter().map(normalized).collect()
}

/// Unit, area-weighted vertex normals of the shape `points` (`#V` entries) at `vertices` only,
/// from the incident faces `vf` of `mesh` — the same values as [`vertex_normals_for`] there,
/// at the cost of those vertices' faces.
pub fn vertex_normals_at(mesh: &Mesh, vf: &crate::mesh::adjacency::VertexFaces, points: &[[f64; 3]], vertices: &[u32]) -> Vec<[f64; 3]> {
    vertices
        .iter()
        .map(|&v| {
            normalized(
                vf.faces(v as usize)
                    .iter()
                    .fold([0.0; 3], |acc, &f| add(acc, polygon_area_vector(points, mesh.face(f as usize)))),
            )
        })
        .collect()
}

/// Angle between two directions in degrees (0 when either is zero).
pub fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let (la, lb) = (crate::mesh::norm(a), crate::mesh::norm(b));
    if la == 0.0 || lb == 0.0 {
        return 0.0;
    }
    (crate::mesh::dot(a, b) / (la * lb)).clamp(-1.0, 1.0).acos().to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12)
    }

    /// A flat 2×2 grid of quads in the plane z = 5, far from the origin, plus an unused vertex.
    fn flat_grid() -> Mesh {
        let mut points = Vec::new();
        for j in 0..3 {
            for i in 0..3 {
                points.push([1e6 + i as f64, -2e6 + j as f64, 5.0]);
            }
        }
        points.push([0.0, 0.0, 0.0]);
        let q = |i: u32, j: u32| [j * 3 + i, j * 3 + i + 1, (j + 1) * 3 + i + 1, (j + 1) * 3 + i];
        Mesh::from_polygons(points, &[q(0, 0), q(1, 0), q(0, 1), q(1, 1)])
    }

    #[test]
    fn flat_square_normals_are_plus_z_and_minus_z_when_reversed() {
        let mesh = flat_grid();
        for n in face_normals(&mesh) {
            assert!(close(n, [0.0, 0.0, 1.0]), "{n:?}");
        }
        let vn = vertex_normals(&mesh);
        for n in &vn[..9] {
            assert!(close(*n, [0.0, 0.0, 1.0]), "{n:?}");
        }
        assert_eq!(vn[9], [0.0, 0.0, 0.0], "an isolated vertex has no normal");

        let reversed: Vec<Vec<u32>> = mesh.faces().map(|f| f.iter().rev().copied().collect()).collect();
        let flipped = Mesh::from_polygons(mesh.points.clone(), &reversed);
        for n in &vertex_normals(&flipped)[..9] {
            assert!(close(*n, [0.0, 0.0, -1.0]), "{n:?}");
        }
    }

    #[test]
    fn area_vector_length_is_twice_the_area() {
        let points = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 3.0, 0.0], [0.0, 3.0, 0.0], [1.0, 4.0, 0.0]];
        assert!(close(polygon_area_vector(&points, &[0, 1, 2, 3]), [0.0, 0.0, 12.0]));
        // Pentagon: 6 (rectangle) + 1 (roof triangle) = 7.
        assert!(close(polygon_area_vector(&points, &[0, 1, 2, 4, 3]), [0.0, 0.0, 14.0]));
        assert_eq!(polygon_area_vector(&points, &[0, 1]), [0.0; 3]);
    }

    #[test]
    fn vertex_normals_are_area_weighted() {
        // Vertex 0 is shared by a large face in the xy plane and a small face in the xz plane.
        let points = vec![[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]];
        let mesh = Mesh::from_polygons(points, &[[0u32, 1, 2], [0, 4, 3]]);
        let n = vertex_normals(&mesh)[0];
        // Area vectors: (0, 0, 9) and (0, 1, 0) → normalised (0, 1, 9)/√82.
        let s = 82f64.sqrt();
        assert!(close(n, [0.0, 1.0 / s, 9.0 / s]), "{n:?}");
    }

    #[test]
    fn cube_corner_normals_point_outwards_and_other_shapes_work() {
        let points: Vec<[f64; 3]> = (0..8)
            .map(|i| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64])
            .collect();
        // Counter-clockwise seen from outside.
        let faces = [
            [0u32, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let cube = Mesh::from_polygons(points.clone(), &faces);
        let vn = vertex_normals(&cube);
        let c = 1.0 / 3f64.sqrt();
        for (i, n) in vn.iter().enumerate() {
            let expect = [points[i][0] * 2.0 - 1.0, points[i][1] * 2.0 - 1.0, points[i][2] * 2.0 - 1.0];
            assert!(close(*n, scale(expect, c)), "vertex {i}: {n:?}");
        }
        // The same topology, another shape: stretched along x the face normals do not change.
        let stretched: Vec<[f64; 3]> = points.iter().map(|p| [p[0] * 10.0, p[1], p[2]]).collect();
        assert_eq!(face_normals_for(&cube, &stretched), face_normals(&cube));
        assert_ne!(vertex_normals_for(&cube, &stretched), vn);
    }

    #[test]
    fn degenerate_face_has_zero_normal() {
        let mesh = Mesh::from_polygons(vec![[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]], &[[0u32, 1, 2]]);
        assert_eq!(face_normals(&mesh), vec![[0.0; 3]]);
        assert_eq!(vertex_normals(&mesh), vec![[0.0; 3]; 3]);
    }
}
