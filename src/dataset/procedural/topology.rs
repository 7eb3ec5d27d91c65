//! The template topology: a regular quad grid over the design domain with three one-cell-high
//! slits cut out (the two eye openings and the mouth line), and normalised grid UVs.
//!
//! Grid columns and rows are spaced uniformly in design coordinates except that a few knots are
//! snapped exactly onto anatomy (the midline, eye corners, mouth corners and the slit rows), so
//! the generated surface is the same function of design space at every resolution.

use super::kernels::piecewise;
use super::layout::*;
use crate::mesh::{Mesh, Uvs};

/// A slit: the cells of cell row `row` (between node rows `row` and `row + 1`) with columns
/// `i0 ..i1` are removed, so node columns `i0` and `i1` are the slit's corners.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Slit {
    pub row: usize,
    pub i0: usize,
    pub i1: usize,
}

impl Slit {
    /// True when cell `(i, j)` is removed.
    fn removes(&self, i: usize, j: usize) -> bool {
        j == self.row && i >= self.i0 && i < self.i1
    }
}

/// Smallest supported grid (columns and rows).
pub(crate) const MIN_SIDE: usize = 21;

/// The quad grid of the template.
#[derive(Clone, Debug)]
pub(crate) struct Grid {
    /// Number of node columns (odd: the centre column is the midline).
    pub nu: usize,
    /// Number of node rows.
    pub nv: usize,
    /// Design `s` of each node column.
    pub s: Vec<f64>,
    /// Design `t` of each node row (before the slit warps).
    pub t: Vec<f64>,
    /// Eye slits: `[left (+s), right (−s)]`.
    pub eyes: [Slit; 2],
    /// Mouth slit.
    pub mouth: Slit,
    /// Quads, counter-clockwise seen from outside, as vertex indices.
    pub quads: Vec<[u32; 4]>,
    /// Grid node `(i, j)` of each vertex.
    pub nodes: Vec<(u32, u32)>,
}

/// Ratio of design-unit sizes (vertical mm per design mm over horizontal), so that cells are
/// roughly square in millimetres on the front of the face.
const CELL_ASPECT: f64 = 1.15;

impl Grid {
    /// Grid with about `target` vertices.
    pub fn new(target: usize) -> Grid {
        let w = 2.0 * S_MAX;
        let h = T_MAX - T_MIN;
        // ds = CELL_ASPECT · dt, nu · nv ≈ target.
        let dt = (w * h / (CELL_ASPECT * target as f64)).sqrt();
        let nu = ((w / (CELL_ASPECT * dt)).round() as usize + 1).max(MIN_SIDE) | 1;
        let nv = ((target as f64 / nu as f64).round() as usize).max(MIN_SIDE);
        let c = (nu - 1) / 2;

        // Columns: knots at the midline, eye corners and mouth corners (mirrored).
        let ds = S_MAX / c as f64;
        let mut pos_knots: Vec<(usize, f64)> = vec![(c, 0.0)];
        let mut wanted = [EYE_IN[0], MOUTH_S, EYE_OUT[0]];
        wanted.sort_by(|a, b| a.partial_cmp(b).unwrap());
        for &sk in &wanted {
            let prev = pos_knots.last().unwrap().0;
            let i = (c as f64 + (sk / ds).round()) as usize;
            let i = i.max(prev + 1).min(nu - 2);
            if i > prev {
                pos_knots.push((i, sk));
            }
        }
        pos_knots.push((nu - 1, S_MAX));
        let mut col_knots: Vec<(f64, f64)> = pos_knots
            .iter()
            .rev()
            .filter(|k| k.0 != c)
            .map(|&(i, sv)| ((2 * c - i) as f64, -sv))
            .collect();
        col_knots.extend(pos_knots.iter().map(|&(i, sv)| (i as f64, sv)));
        let s: Vec<f64> = (0..nu).map(|i| piecewise(&col_knots, i as f64)).collect();
        let col_of = |sv: f64| pos_knots.iter().find(|k| k.1 == sv).map(|k| k.0).unwrap();

        // Rows: the mouth and eye slit cells are centred on their design lines.
        let dtn = h / (nv - 1) as f64;
        let row_of = |line: f64| (((line - T_MIN) / dtn) - 0.5).round().max(1.0) as usize;
        let jm = row_of(MOUTH_ROW).min(nv - 4);
        let je = row_of(EYE_ROW).max(jm + 2).min(nv - 3);
        let row_knots = vec![
            (0.0, T_MIN),
            (jm as f64, MOUTH_ROW - 0.5 * dtn),
            ((jm + 1) as f64, MOUTH_ROW + 0.5 * dtn),
            (je as f64, EYE_ROW - 0.5 * dtn),
            ((je + 1) as f64, EYE_ROW + 0.5 * dtn),
            ((nv - 1) as f64, T_MAX),
        ];
        let t: Vec<f64> = (0..nv).map(|j| piecewise(&row_knots, j as f64)).collect();

        let (ki, km, ko) = (col_of(EYE_IN[0]), col_of(MOUTH_S), col_of(EYE_OUT[0]));
        let mirror = |i: usize| 2 * c - i;
        let eyes = [
            Slit { row: je, i0: ki, i1: ko },
            Slit {
                row: je,
                i0: mirror(ko),
                i1: mirror(ki),
            },
        ];
        let mouth = Slit {
            row: jm,
            i0: mirror(km),
            i1: km,
        };

        let mut quads = Vec::with_capacity((nu - 1) * (nv - 1));
        let idx = |i: usize, j: usize| (j * nu + i) as u32;
        for j in 0..nv - 1 {
            for i in 0..nu - 1 {
                if eyes[0].removes(i, j) || eyes[1].removes(i, j) || mouth.removes(i, j) {
                    continue;
                }
                quads.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
        // Every node is used (slits are one cell high and away from the border), but re-index
        // generically in case that ever changes.
        let mut used = vec![false; nu * nv];
        for q in &quads {
            for &v in q {
                used[v as usize] = true;
            }
        }
        let mut remap = vec![u32::MAX; nu * nv];
        let mut nodes = Vec::with_capacity(nu * nv);
        for j in 0..nv {
            for i in 0..nu {
                let k = j * nu + i;
                if used[k] {
                    remap[k] = nodes.len() as u32;
                    nodes.push((i as u32, j as u32));
                }
            }
        }
        for q in &mut quads {
            for v in q.iter_mut() {
                *v = remap[*v as usize];
            }
        }
        Grid {
            nu,
            nv,
            s,
            t,
            eyes,
            mouth,
            quads,
            nodes,
        }
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.nodes.len()
    }

    /// Grid design position `(s, t)` of vertex `v` (before the slit warps).
    pub fn design(&self, v: usize) -> [f64; 2] {
        let (i, j) = self.nodes[v];
        [self.s[i as usize], self.t[j as usize]]
    }

    /// Vertex index of node `(i, j)`.
    pub fn vertex(&self, i: usize, j: usize) -> u32 {
        // All nodes are kept, so the index is the row-major node index.
        (j * self.nu + i) as u32
    }

    /// The mesh with the given points: quads plus per-corner UVs (one UV per vertex, the
    /// normalised grid position).
    pub fn mesh(&self, points: Vec<[f64; 3]>) -> Mesh {
        let mut m = Mesh::from_polygons(points, &self.quads);
        let coords = self
            .nodes
            .iter()
            .map(|&(i, j)| [i as f64 / (self.nu - 1) as f64, j as f64 / (self.nv - 1) as f64])
            .collect();
        m.uvs = Some(Uvs {
            coords,
            corner_indices: m.face_indices.clone(),
        });
        m
    }
}
