//! The patch layout (paper §6.2, Fig. 4): compact, connected vertex patches covering the face,
//! each grown by 20% into its neighbours for overlap, with smooth blend weights that fall to zero
//! at the grown patch's border (used by the reconstruction, [WBGB16]).
//!
//! A layout comes either from the dataset (an artist's per-vertex patch ids) or from
//! [`automatic_labels`]: farthest-point seeds under a geodesic metric stretched where the face
//! moves most (so moving regions get smaller patches), relaxed by a few geodesic Lloyd rounds.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::mesh::adjacency::{vertex_adjacency, VertexAdjacency};
use crate::mesh::{norm, sub, Mesh};

/// Default number of automatic patches (the paper's artist layout has a few dozen).
pub const DEFAULT_PATCH_COUNT: usize = 40;
/// Default growth of every patch, as a fraction of its vertex count (paper: 20%).
pub const DEFAULT_OVERLAP: f64 = 0.2;
/// How much motion stretches the layout metric: an edge at the most moving vertex counts
/// `1 + MOTION_DENSITY` times its length.
const MOTION_DENSITY: f64 = 2.0;
/// Geodesic Lloyd relaxation rounds of the automatic layout.
const LLOYD_ROUNDS: usize = 4;
/// The overlap band is at least this many median edge lengths wide.
pub const MIN_BAND_EDGES: f64 = 2.0;

/// One grown patch.
#[derive(Clone, Debug, PartialEq)]
pub struct Patch {
    /// Template vertex ids of the grown patch, ascending.
    pub vertices: Vec<u32>,
    /// Blend weight per vertex (parallel to `vertices`), normalised so that at every template
    /// vertex the weights of all patches containing it sum to 1.
    pub weights: Vec<f32>,
}

/// The patch layout of a model.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchLayout {
    /// Per template vertex, the id of the (un-grown) patch it belongs to.
    pub labels: Vec<u32>,
    /// The grown patches, indexed by patch id.
    pub patches: Vec<Patch>,
}

/// Errors of patch layouts.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PatchError {
    /// A layout's label list does not have one label per template vertex.
    #[error("the patch layout has {got} labels but the template has {want} vertices")]
    LabelCount {
        /// Number of labels given.
        got: usize,
        /// Vertices `#V` of the template.
        want: usize,
    },
    /// A patch id below the largest one labels no vertex (ids must be `0..n`, all used).
    #[error("patch ids must be 0..{count} with none missing; patch {missing} has no vertex")]
    MissingPatch {
        /// The first unused patch id.
        missing: usize,
        /// Number of patches `n` implied by the largest id.
        count: usize,
    },
    /// A patch labels fewer than 4 vertices (before growth).
    #[error("patch {patch} has only {count} vertices (at least 4 are needed)")]
    TooSmall {
        /// Id of the patch.
        patch: usize,
        /// Vertices it labels.
        count: usize,
    },
    /// An automatic layout was asked for more patches than `#V / 8` (or no connected part of the
    /// template is large enough for one).
    #[error("asked for {asked} patches but the template has only {vertices} vertices (a patch needs at least 8); use fewer --patches")]
    TooMany {
        /// Number of patches asked for.
        asked: usize,
        /// Vertices `#V` of the template.
        vertices: usize,
    },
    /// An automatic layout was asked for 0 patches.
    #[error("at least one patch is needed (--patches 0)")]
    ZeroPatches,

    /// The template has more connected parts large enough for a patch than patches were asked
    /// for (every such part needs one of its own).
    #[error("the template has {components} separate parts large enough for a patch, more than the {asked} patches asked for; use --patches {components} or more")]
    Components {
        /// Connected parts of at least `#V / (8 · asked)` (and 4) vertices.
        components: usize,
        /// Number of patches asked for.
        asked: usize,
    },
    /// A label is not below the template's vertex count (so ids cannot be `0..n` with none
    /// missing).
    #[error("patch id {id} is not below the vertex count {vertices}; ids must be 0..n with none missing")]
    LabelRange {
        /// The offending patch id.
        id: u32,
        /// Vertices `#V` of the template.
        vertices: usize,
    },
    /// The per-vertex motion given to the automatic layout does not have one value per template
    /// vertex.
    #[error("motion has {got} entries, the template {want} vertices")]
    MotionCount {
        /// Number of motion values given.
        got: usize,
        /// Vertices `#V` of the template.
        want: usize,
    },
}

impl PatchLayout {
    /// Number of patches.
    pub fn n_patches(&self) -> usize {
        self.patches.len()
    }

    /// Grows each labelled patch by `overlap` (fraction of its vertex count) and computes blend
    /// weights. `labels`: one patch id per vertex of `mesh`, ids `0..n` all used.
    pub fn from_labels(mesh: &Mesh, labels: &[u32], overlap: f64) -> Result<PatchLayout, PatchError> {
        let nv = mesh.n_vertices();
        if labels.len() != nv {
            return Err(PatchError::LabelCount {
                got: labels.len(),
                want: nv,
            });
        }
        if let Some(&id) = labels.iter().find(|&&l| l as usize >= nv) {
            return Err(PatchError::LabelRange { id, vertices: nv });
        }
        let n = labels.iter().map(|&l| l as usize + 1).max().unwrap_or(0);
        let mut cores: Vec<Vec<u32>> = vec![Vec::new(); n];
        for (v, &l) in labels.iter().enumerate() {
            cores[l as usize].push(v as u32);
        }
        if let Some(missing) = cores.iter().position(|c| c.is_empty()) {
            return Err(PatchError::MissingPatch { missing, count: n });
        }
        if let Some(patch) = cores.iter().position(|c| c.len() < 4) {
            return Err(PatchError::TooSmall {
                patch,
                count: cores[patch].len(),
            });
        }
        let adj = vertex_adjacency(mesh);
        let graph = Graph::new(&adj, &mesh.points, None);
        let grown: Vec<(Vec<u32>, Vec<f64>)> = {
            use rayon::prelude::*;
            cores.par_iter().map(|core| grow_patch(&graph, core, overlap)).collect()
        };
        // Normalise weights per vertex across patches.
        let mut total = vec![0.0f64; nv];
        for (verts, w) in &grown {
            for (&v, &x) in verts.iter().zip(w) {
                total[v as usize] += x;
            }
        }
        let patches = grown
            .into_iter()
            .map(|(vertices, w)| {
                let weights = vertices.iter().zip(&w).map(|(&v, &x)| (x / total[v as usize]) as f32).collect();
                Patch { vertices, weights }
            })
            .collect();
        Ok(PatchLayout {
            labels: labels.to_vec(),
            patches,
        })
    }

    /// Pairs of patches `(i, j)`, `i < j`, that share at least one vertex, with the shared vertices.
    pub fn overlaps(&self) -> Vec<(usize, usize, Vec<u32>)> {
        let nv = self.labels.len();
        let mut owners: Vec<Vec<u32>> = vec![Vec::new(); nv];
        for (p, patch) in self.patches.iter().enumerate() {
            for &v in &patch.vertices {
                owners[v as usize].push(p as u32);
            }
        }
        let mut pairs: std::collections::BTreeMap<(usize, usize), Vec<u32>> = Default::default();
        for (v, own) in owners.iter().enumerate() {
            for a in 0..own.len() {
                for b in a + 1..own.len() {
                    let (i, j) = (own[a].min(own[b]) as usize, own[a].max(own[b]) as usize);
                    pairs.entry((i, j)).or_default().push(v as u32);
                }
            }
        }
        pairs.into_iter().map(|((i, j), v)| (i, j, v)).collect()
    }
}

/// The mesh graph with Euclidean edge lengths, optionally stretched by a per-vertex density.
struct Graph<'a> {
    adj: &'a VertexAdjacency,
    points: &'a [[f64; 3]],
    density: Option<&'a [f64]>,
    /// Median Euclidean edge length (mm).
    median_edge: f64,
}

impl<'a> Graph<'a> {
    fn new(adj: &'a VertexAdjacency, points: &'a [[f64; 3]], density: Option<&'a [f64]>) -> Graph<'a> {
        let mut lens: Vec<f64> = (0..points.len())
            .flat_map(|v| {
                adj.neighbors(v)
                    .iter()
                    .filter(move |&&w| (w as usize) > v)
                    .map(move |&w| norm(sub(points[v], points[w as usize])))
            })
            .collect();
        let median_edge = if lens.is_empty() {
            0.0
        } else {
            let mid = lens.len() / 2;
            *lens.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
        };
        Graph {
            adj,
            points,
            density,
            median_edge,
        }
    }

    fn len(&self, a: usize, b: usize) -> f64 {
        let l = norm(sub(self.points[a], self.points[b]));
        match self.density {
            Some(d) => l * 0.5 * (d[a] + d[b]),
            None => l,
        }
    }

    /// Multi-source Dijkstra: lowers `dist` from `sources` (distance 0), writing `label` of the
    /// source into `owner`. Only vertices with `allowed(v)` are entered.
    fn dijkstra(&self, sources: &[(u32, u32)], dist: &mut [f64], owner: &mut [u32], allowed: impl Fn(usize) -> bool) {
        let mut heap = BinaryHeap::new();
        for &(s, l) in sources {
            dist[s as usize] = 0.0;
            owner[s as usize] = l;
            heap.push(Item(0.0, s));
        }
        while let Some(Item(d, v)) = heap.pop() {
            let v = v as usize;
            if d > dist[v] {
                continue;
            }
            for &w in self.adj.neighbors(v) {
                let w = w as usize;
                if !allowed(w) {
                    continue;
                }
                let nd = d + self.len(v, w);
                if nd < dist[w] {
                    dist[w] = nd;
                    owner[w] = owner[v];
                    heap.push(Item(nd, w as u32));
                }
            }
        }
    }
}

#[derive(PartialEq)]
struct Item(f64, u32);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

/// Grows `core` by `overlap · |core|` vertices in order of geodesic distance — and at least to a
/// band [`MIN_BAND_EDGES`] median edge lengths wide, so that blends stay smooth on coarse
/// meshes where 20% of a patch is less than one ring — and gives every
/// vertex of the grown patch the weight `smoothstep(d_out / (2 h))`, where `d_out` is its
/// geodesic distance to the nearest vertex outside the grown patch and `h` the growth width.
fn grow_patch(g: &Graph<'_>, core: &[u32], overlap: f64) -> (Vec<u32>, Vec<f64>) {
    let nv = g.points.len();
    let target = core.len() + (overlap * core.len() as f64).ceil() as usize;
    let min_width = MIN_BAND_EDGES * g.median_edge;
    // Distances from the core, visiting vertices in increasing order until `target` are taken.
    let mut dist = vec![f64::INFINITY; nv];
    let mut inside = vec![false; nv];
    let mut heap = BinaryHeap::new();
    for &v in core {
        dist[v as usize] = 0.0;
        heap.push(Item(0.0, v));
    }
    let mut taken = Vec::with_capacity(target);
    let mut width = 0.0f64;
    while let Some(Item(d, v)) = heap.pop() {
        let vu = v as usize;
        if d > dist[vu] || inside[vu] {
            continue;
        }
        if taken.len() >= target && d >= min_width {
            break;
        }
        inside[vu] = true;
        taken.push(v);
        width = width.max(d);
        for &w in g.adj.neighbors(vu) {
            let nd = d + g.len(vu, w as usize);
            if nd < dist[w as usize] {
                dist[w as usize] = nd;
                heap.push(Item(nd, w));
            }
        }
    }
    taken.sort_unstable();
    // Distance to the outside, measured inside the patch from its outer neighbours.
    let mut d_out = vec![f64::INFINITY; nv];
    let mut owner = vec![0u32; nv];
    let mut sources = Vec::new();
    for &v in &taken {
        for &w in g.adj.neighbors(v as usize) {
            if !inside[w as usize] && d_out[w as usize] != 0.0 {
                d_out[w as usize] = 0.0;
                sources.push((w, 0));
            }
        }
    }
    g.dijkstra(&sources, &mut d_out, &mut owner, |w| inside[w]);
    let band = 2.0 * width.max(f64::MIN_POSITIVE);
    let weights = taken
        .iter()
        .map(|&v| {
            let x = (d_out[v as usize] / band).min(1.0);
            // smoothstep; an isolated patch (no outside) has d_out = ∞ → weight 1.
            (x * x * (3.0 - 2.0 * x)).max(1e-6)
        })
        .collect();
    (taken, weights)
}

/// An automatic layout: `count` compact, connected patches of roughly even size under a metric
/// stretched by `motion` (per-vertex expression motion, mm), so that moving regions get more,
/// smaller patches. Returns one label per vertex.
pub fn automatic_labels(mesh: &Mesh, motion: &[f64], count: usize) -> Result<Vec<u32>, PatchError> {
    automatic_labels_from(mesh, motion, count, None)
}

/// [`automatic_labels`] with the farthest-point seeding started at vertex `start` (when it lies
/// in a large component) instead of the most moving vertex: another layout of the same density,
/// its borders elsewhere (the regional regression averages several, [`crate::model::regression`]).
pub fn automatic_labels_from(mesh: &Mesh, motion: &[f64], count: usize, start: Option<usize>) -> Result<Vec<u32>, PatchError> {
    let nv = mesh.n_vertices();
    if motion.len() != nv {
        return Err(PatchError::MotionCount {
            got: motion.len(),
            want: nv,
        });
    }
    if count == 0 {
        return Err(PatchError::ZeroPatches);
    }
    if count * 8 > nv {
        return Err(PatchError::TooMany {
            asked: count,
            vertices: nv,
        });
    }
    let adj = vertex_adjacency(mesh);
    let max_motion = motion.iter().cloned().fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let density: Vec<f64> = motion.iter().map(|m| 1.0 + MOTION_DENSITY * m / max_motion).collect();
    let graph = Graph::new(&adj, &mesh.points, Some(&density));
    // Farthest-point seeds; start at the most moving vertex.
    // Connected components: every large one gets patches; tiny ones (stray vertices, a loose
    // triangle) join the patch of their nearest vertex afterwards.
    let comps = components(&adj, nv);
    let n_comps = comps.iter().map(|&c| c as usize + 1).max().unwrap_or(0);
    let mut comp_size = vec![0usize; n_comps];
    comps.iter().for_each(|&c| comp_size[c as usize] += 1);
    let min_size = (nv / (8 * count)).max(4);
    let big: Vec<bool> = comps.iter().map(|&c| comp_size[c as usize] >= min_size).collect();
    let n_big = comp_size.iter().filter(|&&s| s >= min_size).count();
    if n_big == 0 {
        return Err(PatchError::TooMany {
            asked: count,
            vertices: nv,
        });
    }
    if n_big > count {
        return Err(PatchError::Components {
            components: n_big,
            asked: count,
        });
    }
    let first = match start {
        Some(s) if s < nv && big[s] => s,
        _ => (0..nv)
            .filter(|&v| big[v])
            .max_by(|&a, &b| motion[a].total_cmp(&motion[b]).then(b.cmp(&a)))
            .unwrap_or(0),
    };
    let mut seeds = vec![first as u32];
    let mut dist = vec![f64::INFINITY; nv];
    let mut owner = vec![0u32; nv];
    graph.dijkstra(&[(first as u32, 0)], &mut dist, &mut owner, |w| big[w]);
    while seeds.len() < count {
        // Unreached large components come first (their distance is infinite).
        let Some(far) = (0..nv)
            .filter(|&v| big[v])
            .max_by(|&a, &b| dist[a].total_cmp(&dist[b]).then(b.cmp(&a)))
        else {
            break;
        };
        if dist[far] == 0.0 {
            break; // every vertex is a seed already
        }
        let l = seeds.len() as u32;
        seeds.push(far as u32);
        graph.dijkstra(&[(far as u32, l)], &mut dist, &mut owner, |w| big[w]);
    }
    let mut labels = assign(&graph, &seeds, nv, &big);
    for _ in 0..LLOYD_ROUNDS {
        // Move each seed to the region vertex nearest the region's centroid.
        let k = seeds.len();
        let mut sum = vec![[0.0f64; 3]; k];
        let mut cnt = vec![0usize; k];
        for v in (0..nv).filter(|&v| big[v]) {
            let l = labels[v] as usize;
            for a in 0..3 {
                sum[l][a] += mesh.points[v][a];
            }
            cnt[l] += 1;
        }
        let mut best = vec![(f64::INFINITY, u32::MAX); k];
        for v in (0..nv).filter(|&v| big[v]) {
            let l = labels[v] as usize;
            let c = [sum[l][0] / cnt[l] as f64, sum[l][1] / cnt[l] as f64, sum[l][2] / cnt[l] as f64];
            let d = norm(sub(mesh.points[v], c));
            if d < best[l].0 {
                best[l] = (d, v as u32);
            }
        }
        seeds = best
            .iter()
            .zip(&seeds)
            .map(|(b, &old)| if b.1 == u32::MAX { old } else { b.1 })
            .collect();
        labels = assign(&graph, &seeds, nv, &big);
    }
    // Tiny components: the label of the nearest vertex of a large one.
    let big_vertices: Vec<usize> = (0..nv).filter(|&v| big[v]).collect();
    for v in (0..nv).filter(|&v| !big[v]) {
        let nearest = big_vertices
            .iter()
            .min_by(|&&a, &&b| norm(sub(mesh.points[a], mesh.points[v])).total_cmp(&norm(sub(mesh.points[b], mesh.points[v]))))
            .copied()
            .unwrap_or(0);
        labels[v] = labels[nearest];
    }
    // Relabel densely (a region can vanish only if two seeds coincide) and order by first vertex.
    let mut map = vec![u32::MAX; labels.iter().map(|&l| l as usize + 1).max().unwrap_or(0)];
    let mut next = 0u32;
    for l in labels.iter_mut() {
        if map[*l as usize] == u32::MAX {
            map[*l as usize] = next;
            next += 1;
        }
        *l = map[*l as usize];
    }
    Ok(labels)
}

/// Geodesic Voronoi regions of `seeds` over the vertices with `big[v]` (every large component
/// holds a seed); other vertices keep label 0 until the caller assigns them.
fn assign(graph: &Graph<'_>, seeds: &[u32], nv: usize, big: &[bool]) -> Vec<u32> {
    let mut dist = vec![f64::INFINITY; nv];
    let mut owner = vec![u32::MAX; nv];
    let sources: Vec<(u32, u32)> = seeds.iter().enumerate().map(|(l, &s)| (s, l as u32)).collect();
    graph.dijkstra(&sources, &mut dist, &mut owner, |w| big[w]);
    owner.iter().map(|&o| if o == u32::MAX { 0 } else { o }).collect()
}

/// Connected component id of every vertex (over polygon edges).
fn components(adj: &VertexAdjacency, nv: usize) -> Vec<u32> {
    let mut comp = vec![u32::MAX; nv];
    let mut next = 0u32;
    let mut stack = Vec::new();
    for s in 0..nv {
        if comp[s] != u32::MAX {
            continue;
        }
        comp[s] = next;
        stack.push(s);
        while let Some(v) = stack.pop() {
            for &w in adj.neighbors(v) {
                if comp[w as usize] == u32::MAX {
                    comp[w as usize] = next;
                    stack.push(w as usize);
                }
            }
        }
        next += 1;
    }
    comp
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An `n × n` quad grid over [0, 100]² mm.
    pub(crate) fn grid(n: usize) -> Mesh {
        let mut m = Mesh::quad_grid(n - 1);
        let step = 100.0 / (n - 1) as f64;
        m.points.iter_mut().for_each(|p| *p = [p[0] * step, p[1] * step, 0.0]);
        m
    }

    fn connected(mesh: &Mesh, verts: &[u32]) -> bool {
        let adj = vertex_adjacency(mesh);
        let set: std::collections::HashSet<u32> = verts.iter().copied().collect();
        let mut seen = std::collections::HashSet::new();
        let mut stack = vec![verts[0]];
        while let Some(v) = stack.pop() {
            if !seen.insert(v) {
                continue;
            }
            for &w in adj.neighbors(v as usize) {
                if set.contains(&w) && !seen.contains(&w) {
                    stack.push(w);
                }
            }
        }
        seen.len() == verts.len()
    }

    #[test]
    fn automatic_layout_is_connected_even_and_denser_where_it_moves() {
        let mesh = grid(100);
        // Motion concentrated in the left third.
        let motion: Vec<f64> = mesh.points.iter().map(|p| if p[0] < 33.0 { 10.0 } else { 0.0 }).collect();
        let labels = automatic_labels(&mesh, &motion, 24).unwrap();
        let layout = PatchLayout::from_labels(&mesh, &labels, DEFAULT_OVERLAP).unwrap();
        assert_eq!(layout.n_patches(), 24);
        let mut left = 0;
        for p in 0..layout.n_patches() {
            let core: Vec<u32> = (0..labels.len() as u32).filter(|&v| labels[v as usize] == p as u32).collect();
            assert!(connected(&mesh, &core), "patch {p} not connected");
            let cx: f64 = core.iter().map(|&v| mesh.points[v as usize][0]).sum::<f64>() / core.len() as f64;
            if cx < 33.0 {
                left += 1;
            }
            // Grown by about 20%.
            let grown = layout.patches[p].vertices.len() as f64 / core.len() as f64;
            assert!((1.19..1.9).contains(&grown), "patch {p} grew {grown}");
        }
        // The left third has a third of the area but should get clearly more than a third of patches.
        assert!(left >= 11, "only {left} of 24 patches in the moving third");
    }

    #[test]
    fn weights_sum_to_one_and_vanish_at_borders() {
        let mesh = grid(40);
        let motion = vec![1.0; mesh.n_vertices()];
        let labels = automatic_labels(&mesh, &motion, 9).unwrap();
        let layout = PatchLayout::from_labels(&mesh, &labels, DEFAULT_OVERLAP).unwrap();
        let mut total = vec![0.0f64; mesh.n_vertices()];
        for p in &layout.patches {
            for (&v, &w) in p.vertices.iter().zip(&p.weights) {
                total[v as usize] += w as f64;
            }
        }
        assert!(total.iter().all(|t| (t - 1.0).abs() < 1e-5));
        // A vertex on the border of a grown patch (next to an outside vertex) has a small weight
        // relative to the patch's interior.
        let adj = vertex_adjacency(&mesh);
        for p in &layout.patches {
            let set: std::collections::HashSet<u32> = p.vertices.iter().copied().collect();
            let raw_max = p.weights.iter().cloned().fold(0.0f32, f32::max);
            for (&v, &w) in p.vertices.iter().zip(&p.weights) {
                let border = adj.neighbors(v as usize).iter().any(|w| !set.contains(w));
                if border {
                    assert!(w < 0.5 * raw_max, "border weight {w} vs max {raw_max}");
                }
            }
        }
        assert!(!layout.overlaps().is_empty());
    }

    #[test]
    fn bad_artist_layouts_are_refused() {
        let mesh = grid(10);
        assert_eq!(
            PatchLayout::from_labels(&mesh, &[0; 5], 0.2),
            Err(PatchError::LabelCount { got: 5, want: 100 })
        );
        let mut labels = vec![0u32; 100];
        labels[50..].iter_mut().for_each(|l| *l = 2);
        assert_eq!(
            PatchLayout::from_labels(&mesh, &labels, 0.2),
            Err(PatchError::MissingPatch { missing: 1, count: 3 })
        );
        assert!(matches!(
            automatic_labels(&mesh, &vec![0.0; 100], 50),
            Err(PatchError::TooMany { .. })
        ));
    }

    #[test]
    fn several_components_and_stray_vertices_are_handled() {
        // Two grids side by side (two components) plus two vertices no face uses.
        let a = grid(30);
        let mut points = a.points.clone();
        points.extend(a.points.iter().map(|p| [p[0] + 300.0, p[1], p[2]]));
        points.push([1000.0, 0.0, 0.0]);
        points.push([-1000.0, 0.0, 0.0]);
        let n = a.n_vertices() as u32;
        let mut faces: Vec<Vec<u32>> = a.faces().map(|f| f.to_vec()).collect();
        faces.extend(a.faces().map(|f| f.iter().map(|&v| v + n).collect::<Vec<u32>>()));
        let mesh = Mesh::from_polygons(points, &faces);
        let motion = vec![1.0; mesh.n_vertices()];
        let labels = automatic_labels(&mesh, &motion, 6).unwrap();
        let layout = PatchLayout::from_labels(&mesh, &labels, DEFAULT_OVERLAP).unwrap();
        assert_eq!(layout.n_patches(), 6);
        // Both components have patches of their own.
        assert!(labels[..n as usize]
            .iter()
            .any(|&l| !labels[n as usize..2 * n as usize].contains(&l)));
        // Too few patches for the parts is a clear error, not a panic.
        assert!(matches!(
            automatic_labels(&mesh, &motion, 1),
            Err(PatchError::Components { components: 2, asked: 1 })
        ));
        assert_eq!(automatic_labels(&mesh, &motion, 0), Err(PatchError::ZeroPatches));
        let mut bad = labels.clone();
        bad[0] = u32::MAX;
        assert!(matches!(
            PatchLayout::from_labels(&mesh, &bad, 0.2),
            Err(PatchError::LabelRange { .. })
        ));
    }
}
