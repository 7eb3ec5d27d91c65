//! Aggregation of the template's edge graph into clusters, for the stiff levels of the non-rigid
//! ICP (coarse-to-fine): there one affine transform per cluster is solved instead of one per
//! vertex. Plain aggregation as in algebraic multigrid, written here because it is a few dozen
//! lines over our own edge list and no maintained crate offers it on a mesh graph: every vertex
//! whose 1-ring is still free founds a cluster with that ring, the rest join the cluster they
//! share most edges with. Deterministic (vertex order), every cluster connected.
//!
//! A graph is `n` nodes with unique undirected weighted edges; the clusters of a graph are the
//! nodes of the next one, with the summed weights of the edges between them, so `passes`
//! aggregations give clusters of a few (1 pass: ≈ 5–8) or a few dozen (2 passes) vertices.

/// An undirected graph with weighted edges.
#[derive(Clone, Debug, PartialEq)]
pub struct Graph {
    /// Number of nodes.
    pub n: usize,
    /// Unique edges `[a, b]`, `a < b`, sorted.
    pub edges: Vec<[u32; 2]>,
    /// Weight of each edge (the number of template edges it stands for).
    pub weights: Vec<f64>,
}

/// The template's vertices grouped into clusters, and the graph of the clusters.
#[derive(Clone, Debug, PartialEq)]
pub struct Clusters {
    /// Cluster of each template vertex (`#V`, values `< graph.n`).
    pub of: Vec<u32>,
    /// Number of template vertices in each cluster (`graph.n`).
    pub members: Vec<f64>,
    /// The clusters' graph: an edge wherever template edges join two clusters, weighted by
    /// their count.
    pub graph: Graph,
}

impl Graph {
    /// The graph of `n` vertices with unit-weight `edges` (`[a, b]`, `a < b`, unique).
    pub fn unit(n: usize, edges: Vec<[u32; 2]>) -> Graph {
        let weights = vec![1.0; edges.len()];
        Graph { n, edges, weights }
    }

    /// Each node's neighbours with the weight of the edge (adjacency lists).
    fn neighbours(&self) -> Vec<Vec<(u32, f64)>> {
        let mut adj = vec![Vec::new(); self.n];
        for (&[a, b], &w) in self.edges.iter().zip(&self.weights) {
            adj[a as usize].push((b, w));
            adj[b as usize].push((a, w));
        }
        adj
    }

    /// One aggregation: the cluster of each node and the number of clusters.
    fn aggregate(&self) -> (Vec<u32>, usize) {
        const FREE: u32 = u32::MAX;
        let adj = self.neighbours();
        let mut of = vec![FREE; self.n];
        let mut count = 0u32;
        // Roots: a node whose whole 1-ring is free takes it.
        for i in 0..self.n {
            if of[i] == FREE && adj[i].iter().all(|&(j, _)| of[j as usize] == FREE) {
                of[i] = count;
                for &(j, _) in &adj[i] {
                    of[j as usize] = count;
                }
                count += 1;
            }
        }
        // The others join the neighbouring cluster they are most strongly tied to. Each has a
        // clustered neighbour: had its whole ring been free at its turn, it would be a root.
        for i in 0..self.n {
            if of[i] != FREE {
                continue;
            }
            let mut ties: Vec<(u32, f64)> = Vec::new();
            for &(j, w) in &adj[i] {
                let c = of[j as usize];
                if c == FREE {
                    continue;
                }
                match ties.iter_mut().find(|(tc, _)| *tc == c) {
                    Some(t) => t.1 += w,
                    None => ties.push((c, w)),
                }
            }
            let best = ties
                .iter()
                .copied()
                .reduce(|b, t| if t.1 > b.1 || (t.1 == b.1 && t.0 < b.0) { t } else { b });
            of[i] = match best {
                Some((c, _)) => c,
                None => {
                    count += 1;
                    count - 1
                }
            };
        }
        (of, count as usize)
    }

    /// The graph of the clusters `of` (`count` of them): summed weights between clusters.
    fn quotient(&self, of: &[u32], count: usize) -> Graph {
        let mut pairs: Vec<([u32; 2], f64)> = self
            .edges
            .iter()
            .zip(&self.weights)
            .filter_map(|(&[a, b], &w)| {
                let (ca, cb) = (of[a as usize], of[b as usize]);
                (ca != cb).then(|| ([ca.min(cb), ca.max(cb)], w))
            })
            .collect();
        pairs.sort_by_key(|x| x.0);
        let mut edges: Vec<[u32; 2]> = Vec::new();
        let mut weights: Vec<f64> = Vec::new();
        for (e, w) in pairs {
            if edges.last() == Some(&e) {
                *weights.last_mut().unwrap_or(&mut 0.0) += w;
            } else {
                edges.push(e);
                weights.push(w);
            }
        }
        Graph { n: count, edges, weights }
    }
}

/// `passes` aggregations of `graph` (0: every vertex its own cluster).
pub fn clusters(graph: &Graph, passes: usize) -> Clusters {
    let mut of: Vec<u32> = (0..graph.n as u32).collect();
    let mut current = graph.clone();
    for _ in 0..passes {
        let (step, count) = current.aggregate();
        for c in of.iter_mut() {
            *c = step[*c as usize];
        }
        current = current.quotient(&step, count);
    }
    let mut members = vec![0.0; current.n];
    for &c in &of {
        members[c as usize] += 1.0;
    }
    Clusters {
        of,
        members,
        graph: current,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An `m × m` grid of vertices joined to their right and upper neighbours and one diagonal.
    fn grid(m: usize) -> Graph {
        let mut edges = Vec::new();
        for j in 0..m {
            for i in 0..m {
                let v = (j * m + i) as u32;
                if i + 1 < m {
                    edges.push([v, v + 1]);
                }
                if j + 1 < m {
                    edges.push([v, v + m as u32]);
                }
                if i + 1 < m && j + 1 < m {
                    edges.push([v, v + m as u32 + 1]);
                }
            }
        }
        edges.sort_unstable();
        Graph::unit(m * m, edges)
    }

    /// Whether the template vertices of every cluster are joined by the template's own edges.
    fn connected(graph: &Graph, of: &[u32], count: usize) -> bool {
        let adj = graph.neighbours();
        (0..count as u32).all(|c| {
            let members: Vec<usize> = (0..graph.n).filter(|&i| of[i] == c).collect();
            let Some(&start) = members.first() else { return false };
            let mut seen = vec![false; graph.n];
            let mut stack = vec![start];
            seen[start] = true;
            let mut reached = 1;
            while let Some(i) = stack.pop() {
                for &(j, _) in &adj[i] {
                    let j = j as usize;
                    if of[j] == c && !seen[j] {
                        seen[j] = true;
                        reached += 1;
                        stack.push(j);
                    }
                }
            }
            reached == members.len()
        })
    }

    #[test]
    fn clusters_cover_every_vertex_are_connected_and_keep_the_edge_weight() {
        let g = grid(40);
        for passes in 0..3 {
            let c = clusters(&g, passes);
            assert_eq!(c.of.len(), g.n);
            assert!(c.of.iter().all(|&x| (x as usize) < c.graph.n));
            assert_eq!(c.members.iter().sum::<f64>() as usize, g.n);
            assert!(c.members.iter().all(|&m| m >= 1.0));
            assert!(connected(&g, &c.of, c.graph.n), "{passes} passes");
            // The clusters' edges carry exactly the template edges that cross clusters.
            let crossing = g.edges.iter().filter(|&&[a, b]| c.of[a as usize] != c.of[b as usize]).count();
            assert_eq!(c.graph.weights.iter().sum::<f64>() as usize, crossing);
            assert!(c.graph.edges.windows(2).all(|w| w[0] < w[1]));
        }
        let (one, two) = (clusters(&g, 1).graph.n, clusters(&g, 2).graph.n);
        assert_eq!(clusters(&g, 0).graph, g);
        // A 1-ring of this grid has 6 neighbours: clusters of about 5–10 vertices, then more.
        assert!((g.n / 10..=g.n / 4).contains(&one), "{one} clusters of {}", g.n);
        assert!(two < one / 3, "{two} after {one}");
    }

    #[test]
    fn isolated_vertices_and_separate_pieces_get_their_own_clusters() {
        // A path 0–1–2, an isolated vertex 3, an edge 4–5.
        let g = Graph::unit(6, vec![[0, 1], [1, 2], [4, 5]]);
        let c = clusters(&g, 1);
        assert_eq!(c.of[0], c.of[1]);
        assert_eq!(c.of[1], c.of[2]);
        assert_eq!(c.of[4], c.of[5]);
        let distinct: std::collections::BTreeSet<u32> = c.of.iter().copied().collect();
        assert_eq!(distinct.len(), 3);
        assert!(c.graph.edges.is_empty());
    }
}
