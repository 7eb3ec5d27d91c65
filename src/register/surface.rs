//! The scan as a target surface: its vertices in a kd-tree (kiddo), vertex normals, and which
//! vertices lie on a border (a boundary edge of the scan), for closest-point queries.
//!
//! A query returns the nearest scan vertex and the foot of the query point on that vertex's
//! tangent plane (a point-to-plane closest point: on a densely sampled scan this is within a
//! fraction of the vertex spacing of the true closest surface point, and it does not snap
//! registered vertices onto the scan's vertex grid).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::mesh::adjacency::{boundary_vertices, vertex_adjacency};
use crate::mesh::normals::vertex_normals_for;
use crate::mesh::procrustes::Similarity;
use crate::mesh::{add, dot, norm, scale, sub, Mesh};

/// A scan prepared for closest-point queries, in the frame it was built in.
pub struct Surface {
    /// `#S` scan points (this frame).
    pub points: Vec<[f64; 3]>,
    /// `#S` unit vertex normals (`[0, 0, 0]` where undefined, e.g. isolated vertices).
    pub normals: Vec<[f64; 3]>,
    /// `#S` flags: the vertex is on a boundary edge of the scan.
    pub border: Vec<bool>,
    /// `#S` outward directions at border vertices (in the tangent plane, away from the
    /// surface), divided by the tolerance (half the mean length of the vertex's edges); zero
    /// elsewhere. A query whose offset from the vertex has `offset · outward > 1` lies beyond
    /// the border.
    outward: Vec<[f64; 3]>,
    tree: ImmutableKdTree<f64, 3>,
}

/// The result of a closest-point query.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Nearest scan vertex.
    pub vertex: u32,
    /// Foot of the query on the vertex's tangent plane (the vertex itself if it has no normal).
    pub point: [f64; 3],
    /// Distance from the query to `point`.
    pub distance: f64,
    /// The scan normal there (unit, or zero).
    pub normal: [f64; 3],
    /// Not a valid target: the query lies beyond the scan's border (its nearest vertex is on a
    /// boundary edge and the query is outside by more than half an edge), or the vertex has no
    /// normal. A query just inside the rim of a hole (or of a lid or lip opening) keeps its
    /// target; one over the hole does not.
    pub border: bool,
}

impl Surface {
    /// Prepares `scan` with every point mapped by `to_frame` (e.g. scan → model frame).
    /// `None` for an empty scan or one too large for 32-bit item ids.
    pub fn new(scan: &Mesh, to_frame: &Similarity) -> Option<Surface> {
        let points: Vec<[f64; 3]> = scan.points.par_iter().map(|&p| to_frame.apply(p)).collect();
        if points.is_empty() {
            return None;
        }
        // Normals, kd-tree, borders and adjacency are independent: side by side.
        // Coordinates are finite (validated meshes), so none equals kiddo's reserved maximum.
        let ((normals, tree), (boundary, adj)) = rayon::join(
            || {
                rayon::join(
                    || vertex_normals_for(scan, &points),
                    || ImmutableKdTree::new_from_slice(&points).ok(),
                )
            },
            || rayon::join(|| boundary_vertices(scan), || vertex_adjacency(scan)),
        );
        let tree = tree?;
        let mut border = vec![false; points.len()];
        for &v in &boundary {
            border[v as usize] = true;
        }
        let mut outward = vec![[0.0; 3]; points.len()];
        for &v in &boundary {
            let v = v as usize;
            let (p, n) = (points[v], normals[v]);
            let (mut dir, mut len) = ([0.0; 3], 0.0);
            for &w in adj.neighbors(v) {
                let e = sub(p, points[w as usize]);
                len += norm(e);
                dir = add(dir, e);
            }
            let k = adj.degree(v).max(1) as f64;
            // Away from the neighbours, in the tangent plane.
            let dir = sub(dir, scale(n, dot(dir, n)));
            let l = norm(dir);
            let tol = 0.5 * len / k;
            if l > 0.0 && tol > 0.0 {
                outward[v] = scale(dir, 1.0 / (l * tol));
            }
        }
        for (b, n) in border.iter_mut().zip(&normals) {
            if *n == [0.0; 3] {
                *b = true;
            }
        }
        Some(Surface {
            points,
            normals,
            border,
            outward,
            tree,
        })
    }

    /// Number of scan vertices.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True for an empty scan.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest scan vertex to `q` and the point-to-plane foot.
    pub fn closest(&self, q: [f64; 3]) -> Hit {
        let nn = self.tree.query(&q).nearest_one::<SquaredEuclidean<f64>>().execute();
        let v = (nn.item as usize).min(self.points.len().saturating_sub(1));
        let (p, n) = (self.points[v], self.normals[v]);
        let d = sub(q, p);
        let point = if n == [0.0; 3] { p } else { sub(q, scale(n, dot(d, n))) };
        let beyond = self.border[v] && (n == [0.0; 3] || dot(d, self.outward[v]) > 1.0 || self.outward[v] == [0.0; 3]);
        Hit {
            vertex: v as u32,
            point,
            distance: norm(sub(q, point)),
            normal: n,
            border: beyond,
        }
    }

    /// Distance from `q` to the nearest scan vertex (no projection).
    pub fn vertex_distance(&self, q: [f64; 3]) -> f64 {
        let nn = self.tree.query(&q).nearest_one::<SquaredEuclidean<f64>>().execute();
        nn.distance.max(0.0).sqrt()
    }

    /// [`Surface::closest`] for every query, in parallel.
    pub fn closest_all(&self, queries: &[[f64; 3]]) -> Vec<Hit> {
        queries.par_iter().map(|&q| self.closest(q)).collect()
    }
}

/// How closest-point correspondences are rejected (lengths in model-frame mm).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rejection {
    /// Never accept a correspondence farther than this.
    pub max_distance_mm: f64,
    /// The adaptive threshold `median_factor × median distance` never goes below this.
    pub min_distance_mm: f64,
    /// Adaptive threshold: this many times the median distance of the candidates.
    pub median_factor: f64,
    /// Largest angle between the registered surface's normal and the scan's (degrees).
    pub max_normal_angle_deg: f64,
}

impl Default for Rejection {
    fn default() -> Self {
        Rejection {
            max_distance_mm: 20.0,
            min_distance_mm: 3.0,
            median_factor: 3.0,
            max_normal_angle_deg: 60.0,
        }
    }
}

/// Closest points of a set of query points, with the verdict of [`Rejection`].
pub struct Correspondences {
    /// One hit per query (model frame).
    pub hits: Vec<Hit>,
    /// Accepted: not on a scan border, normals compatible, within `threshold`.
    pub valid: Vec<bool>,
    /// The distance threshold used (mm, model frame).
    pub threshold: f64,
}

impl Correspondences {
    /// Fraction of queries accepted.
    pub fn valid_fraction(&self) -> f64 {
        self.valid.iter().filter(|&&v| v).count() as f64 / self.valid.len().max(1) as f64
    }
    /// Mean distance over the accepted queries (mm).
    pub fn mean_valid_distance(&self) -> f64 {
        let (s, n) = self
            .hits
            .iter()
            .zip(&self.valid)
            .filter(|(_, &v)| v)
            .fold((0.0, 0usize), |(s, n), (h, _)| (s + h.distance, n + 1));
        if n == 0 {
            f64::NAN
        } else {
            s / n as f64
        }
    }
}

/// The scan surface seen from the model frame: queries and answers in model coordinates.
pub struct Target<'a> {
    /// The scan surface, in the scan's frame and units.
    pub surface: &'a Surface,
    /// Model frame → scan frame.
    pub to_scan: Similarity,
    to_model: Similarity,
}

impl<'a> Target<'a> {
    /// The scan `surface` seen through `to_scan` (model frame → scan frame).
    pub fn new(surface: &'a Surface, to_scan: Similarity) -> Target<'a> {
        Target {
            surface,
            to_scan,
            to_model: to_scan.inverse(),
        }
    }

    /// The closest scan point of a model-frame query, in the model frame.
    pub fn closest(&self, q: [f64; 3]) -> Hit {
        let h = self.surface.closest(self.to_scan.apply(q));
        Hit {
            point: self.to_model.apply(h.point),
            distance: h.distance / self.to_scan.scale,
            normal: self.to_model.rotate(h.normal),
            ..h
        }
    }

    /// Closest points of `points` (model frame) with unit `normals` (zero: unknown, not
    /// checked), and which are accepted under `rule`.
    pub fn correspond(&self, points: &[[f64; 3]], normals: &[[f64; 3]], rule: &Rejection) -> Correspondences {
        let hits: Vec<Hit> = points.par_iter().map(|&q| self.closest(q)).collect();
        let cos_max = rule.max_normal_angle_deg.to_radians().cos();
        let compatible: Vec<bool> = hits
            .iter()
            .zip(normals)
            .map(|(h, n)| !h.border && (*n == [0.0; 3] || dot(*n, h.normal) >= cos_max) && h.distance <= rule.max_distance_mm)
            .collect();
        let mut d: Vec<f64> = hits.iter().zip(&compatible).filter(|(_, &c)| c).map(|(h, _)| h.distance).collect();
        let median = if d.is_empty() {
            rule.max_distance_mm
        } else {
            let mid = d.len() / 2;
            *d.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
        };
        let threshold = (rule.median_factor * median).max(rule.min_distance_mm).min(rule.max_distance_mm);
        let valid = hits.iter().zip(&compatible).map(|(h, &c)| c && h.distance <= threshold).collect();
        Correspondences { hits, valid, threshold }
    }
}

/// A kd-tree over an arbitrary point set (e.g. the registered result, for scan → result
/// distances).
pub struct PointIndex {
    tree: ImmutableKdTree<f64, 3>,
}

impl PointIndex {
    /// Indexes `points` (finite); `None` when empty or too many for 32-bit item ids.
    pub fn new(points: &[[f64; 3]]) -> Option<PointIndex> {
        if points.is_empty() {
            return None;
        }
        Some(PointIndex {
            tree: ImmutableKdTree::new_from_slice(points).ok()?,
        })
    }

    /// `(index, distance)` of the nearest point.
    pub fn nearest(&self, q: [f64; 3]) -> (usize, f64) {
        let nn = self.tree.query(&q).nearest_one::<SquaredEuclidean<f64>>().execute();
        (nn.item as usize, nn.distance.max(0.0).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_points_on_a_grid_project_onto_the_plane_and_flag_the_border() {
        let grid = Mesh::quad_grid(10);
        let s = Surface::new(&grid, &Similarity::identity()).unwrap();
        let h = s.closest([4.3, 5.2, 2.0]);
        assert_eq!(s.points[h.vertex as usize], [4.0, 5.0, 0.0]);
        assert!((h.point[0] - 4.3).abs() < 1e-12 && (h.point[1] - 5.2).abs() < 1e-12 && h.point[2].abs() < 1e-12);
        assert!((h.distance - 2.0).abs() < 1e-12 && !h.border);
        assert!(s.closest([-0.6, 5.0, 1.0]).border, "beyond the border");
        assert!(!s.closest([0.2, 5.0, 1.0]).border, "just inside the rim");
        let idx = PointIndex::new(&s.points).unwrap();
        assert_eq!(idx.nearest([10.2, 10.1, 0.0]).0, 120);
    }
}
