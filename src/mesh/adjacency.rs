//! Vertex–vertex adjacency from polygon edges (CSR).

use crate::mesh::Mesh;

/// For each vertex, its neighbours along polygon edges: sorted, without duplicates.
#[derive(Clone, Debug, PartialEq)]
pub struct VertexAdjacency {
    /// `#V + 1` offsets into `neighbors`.
    pub offsets: Vec<u32>,
    /// Concatenated neighbour lists.
    pub neighbors: Vec<u32>,
}

impl VertexAdjacency {
    /// Builds the adjacency of `mesh` (every polygon contributes its boundary edges).
    pub fn new(mesh: &Mesh) -> VertexAdjacency {
        let nv = mesh.n_vertices();
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nv];
        for f in mesh.faces() {
            for k in 0..f.len() {
                let (a, b) = (f[k], f[(k + 1) % f.len()]);
                if a != b {
                    lists[a as usize].push(b);
                    lists[b as usize].push(a);
                }
            }
        }
        let mut offsets = Vec::with_capacity(nv + 1);
        let mut neighbors = Vec::new();
        offsets.push(0);
        for l in &mut lists {
            l.sort_unstable();
            l.dedup();
            neighbors.extend_from_slice(l);
            offsets.push(neighbors.len() as u32);
        }
        VertexAdjacency { offsets, neighbors }
    }

    /// Neighbours of vertex `v`.
    pub fn neighbors(&self, v: usize) -> &[u32] {
        &self.neighbors[self.offsets[v] as usize..self.offsets[v + 1] as usize]
    }
}
