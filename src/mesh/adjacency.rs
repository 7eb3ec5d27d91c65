//! Connectivity of polygon meshes: edges, vertex–vertex adjacency, boundaries, vertex–face
//! incidence.
//!
//! An edge joins two consecutive corners of a polygon (the last corner is joined to the first).
//! Edges are undirected and stored as `[a, b]` with `a < b`; an edge between a vertex and itself
//! (a polygon repeating a vertex) is ignored. Lists are in increasing order and free of
//! duplicates. Compressed (CSR) tables store the list of vertex `v` at
//! `list[offsets[v]..offsets[v + 1]]`, with `offsets` of length `#V + 1`.
//! The mesh is assumed valid ([`Mesh::validate`]); an index out of range panics.

use super::Mesh;

/// Builds CSR `(offsets, values)` over `n_vertices` items from `(vertex, value)` pairs:
/// each list sorted, duplicates removed.
fn csr_from_pairs(n_vertices: usize, mut pairs: Vec<(u32, u32)>) -> (Vec<u32>, Vec<u32>) {
    pairs.sort_unstable();
    pairs.dedup();
    let mut offsets = vec![0u32; n_vertices + 1];
    for &(v, _) in &pairs {
        offsets[v as usize + 1] += 1;
    }
    for i in 0..n_vertices {
        offsets[i + 1] += offsets[i];
    }
    (offsets, pairs.into_iter().map(|(_, x)| x).collect())
}

/// Vertex–vertex adjacency in CSR form (see [`vertex_adjacency`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VertexAdjacency {
    /// `#V + 1` offsets into `neighbors`; `offsets[0] == 0`.
    pub offsets: Vec<u32>,
    /// The sorted neighbour lists of all vertices, concatenated (`2 · #E` entries).
    pub neighbors: Vec<u32>,
}

impl VertexAdjacency {
    /// Number of vertices `#V`.
    pub fn n_vertices(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// The sorted neighbours of vertex `v`.
    pub fn neighbors(&self, v: usize) -> &[u32] {
        &self.neighbors[self.offsets[v] as usize..self.offsets[v + 1] as usize]
    }

    /// Number of neighbours of vertex `v`.
    pub fn degree(&self, v: usize) -> usize {
        (self.offsets[v + 1] - self.offsets[v]) as usize
    }
}

/// Vertex–face incidence in CSR form (see [`vertex_faces`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VertexFaces {
    /// `#V + 1` offsets into `faces`; `offsets[0] == 0`.
    pub offsets: Vec<u32>,
    /// The sorted incident face lists of all vertices, concatenated.
    pub faces: Vec<u32>,
}

impl VertexFaces {
    /// Number of vertices `#V`.
    pub fn n_vertices(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// The sorted indices of the faces using vertex `v`.
    pub fn faces(&self, v: usize) -> &[u32] {
        &self.faces[self.offsets[v] as usize..self.offsets[v + 1] as usize]
    }
}

/// Every directed polygon edge as an undirected `[min, max]` pair, self-loops dropped,
/// in face order (one entry per face side, so shared edges appear once per face).
fn face_sides(mesh: &Mesh) -> impl Iterator<Item = [u32; 2]> + '_ {
    mesh.faces().flat_map(|f| {
        let n = f.len();
        (0..n).filter_map(move |i| {
            let (a, b) = (f[i], f[(i + 1) % n]);
            (a != b).then(|| [a.min(b), a.max(b)])
        })
    })
}

/// Vertex–vertex adjacency: for each of the `#V` vertices, the sorted vertices it shares a
/// polygon edge with (polygon diagonals are not edges). Isolated vertices have empty lists.
pub fn vertex_adjacency(mesh: &Mesh) -> VertexAdjacency {
    let pairs = face_sides(mesh).flat_map(|[a, b]| [(a, b), (b, a)]).collect();
    let (offsets, neighbors) = csr_from_pairs(mesh.n_vertices(), pairs);
    VertexAdjacency { offsets, neighbors }
}

/// Vertex–face incidence: for each of the `#V` vertices, the sorted indices of the polygons
/// using it (each polygon once, even if it repeats the vertex).
pub fn vertex_faces(mesh: &Mesh) -> VertexFaces {
    let pairs = (0..mesh.n_faces())
        .flat_map(|f| mesh.face(f).iter().map(move |&v| (v, f as u32)))
        .collect();
    let (offsets, faces) = csr_from_pairs(mesh.n_vertices(), pairs);
    VertexFaces { offsets, faces }
}

/// All `#E` unique undirected edges `[a, b]`, `a < b`, sorted, each with the number of polygon
/// sides using it (1 on a boundary, 2 inside a manifold surface, more if non-manifold).
pub fn edges_with_face_counts(mesh: &Mesh) -> Vec<([u32; 2], u32)> {
    let mut sides: Vec<[u32; 2]> = face_sides(mesh).collect();
    sides.sort_unstable();
    let mut out: Vec<([u32; 2], u32)> = Vec::new();
    for e in sides {
        match out.last_mut() {
            Some((last, count)) if *last == e => *count += 1,
            _ => out.push((e, 1)),
        }
    }
    out
}

/// All `#E` unique undirected edges `[a, b]`, `a < b`, sorted.
pub fn edges(mesh: &Mesh) -> Vec<[u32; 2]> {
    edges_with_face_counts(mesh).into_iter().map(|(e, _)| e).collect()
}

/// Boundary edges (used by exactly one polygon side), `[a, b]` with `a < b`, sorted.
pub fn boundary_edges(mesh: &Mesh) -> Vec<[u32; 2]> {
    edges_with_face_counts(mesh)
        .into_iter()
        .filter(|&(_, c)| c == 1)
        .map(|(e, _)| e)
        .collect()
}

/// Vertices on a boundary edge, sorted, without duplicates.
pub fn boundary_vertices(mesh: &Mesh) -> Vec<u32> {
    let mut v: Vec<u32> = boundary_edges(mesh).into_iter().flatten().collect();
    v.sort_unstable();
    v.dedup();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An `n × n` grid of quads over `(n + 1)²` vertices, vertex `j (n + 1) + i` at `(i, j)`.
    fn grid(n: u32) -> Mesh {
        Mesh::quad_grid(n as usize)
    }

    #[test]
    fn quad_grid_adjacency() {
        let mesh = grid(2);
        let adj = vertex_adjacency(&mesh);
        assert_eq!(adj.n_vertices(), 9);
        assert_eq!(
            adj.neighbors(4),
            &[1, 3, 5, 7],
            "the centre sees its 4 axis neighbours, no diagonals"
        );
        assert_eq!(adj.neighbors(0), &[1, 3]);
        assert_eq!(adj.neighbors(1), &[0, 2, 4]);
        assert_eq!(adj.degree(8), 2);
        assert_eq!(adj.offsets.len(), 10);
        assert_eq!(adj.neighbors.len(), 2 * edges(&mesh).len());
        for v in 0..9 {
            assert!(adj.neighbors(v).windows(2).all(|w| w[0] < w[1]), "sorted, no duplicates");
            for &u in adj.neighbors(v) {
                assert!(adj.neighbors(u as usize).contains(&(v as u32)), "symmetric");
            }
        }
    }

    #[test]
    fn quad_grid_edges_and_boundary() {
        let n = 3;
        let mesh = grid(n);
        let e = edges(&mesh);
        assert_eq!(e.len(), (2 * n * (n + 1)) as usize);
        assert!(e.windows(2).all(|w| w[0] < w[1]) && e.iter().all(|[a, b]| a < b));
        let b = boundary_edges(&mesh);
        assert_eq!(b.len(), (4 * n) as usize);
        let bv = boundary_vertices(&mesh);
        assert_eq!(bv.len(), (4 * n) as usize);
        assert!(!bv.contains(&5) && !bv.contains(&6) && !bv.contains(&9) && !bv.contains(&10));
        let counts = edges_with_face_counts(&mesh);
        assert!(counts.iter().all(|&(_, c)| c == 1 || c == 2));
        assert_eq!(counts.iter().find(|(e, _)| *e == [5, 6]).unwrap().1, 2);
    }

    #[test]
    fn vertex_face_incidence() {
        let mesh = grid(2);
        let vf = vertex_faces(&mesh);
        assert_eq!(vf.faces(4), &[0, 1, 2, 3]);
        assert_eq!(vf.faces(0), &[0]);
        assert_eq!(vf.faces(1), &[0, 1]);
        assert_eq!(vf.faces(8), &[3]);
    }

    #[test]
    fn closed_surface_has_no_boundary_and_isolated_vertices_are_empty() {
        // Tetrahedron plus an unused vertex 4, and a degenerate face repeating a vertex.
        let points = vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [9.0; 3]];
        let mesh = Mesh::from_polygons(points, &[[0u32, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]]);
        assert!(boundary_edges(&mesh).is_empty());
        assert_eq!(edges(&mesh).len(), 6);
        let adj = vertex_adjacency(&mesh);
        assert_eq!(adj.neighbors(4), &[] as &[u32]);
        assert_eq!(adj.neighbors(3), &[0, 1, 2]);
        let deg = Mesh::from_polygons(vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], &[[0u32, 1, 1, 2]]);
        assert_eq!(edges(&deg), vec![[0, 1], [0, 2], [1, 2]]);
        assert_eq!(vertex_faces(&deg).faces(1), &[0]);
    }
}
