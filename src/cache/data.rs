//! The rig as every cache writer sees it: checked once, with vertex normals and per-shape deltas.
//!
//! Every length here is in the rig's (input) units, `units`; writers that need another unit
//! (glTF wants metres) scale with [`CacheData::meters_per_unit`]. Deltas are defined once, so
//! all formats agree on them: the position delta of shape `s` at vertex `v` is
//! `rig.shapes[s].points[v] − rig.neutral.points[v]` computed in `f64`, then rounded to `f32`
//! by the writer (after scaling, for glTF).
//!
//! Normals are the area-weighted vertex normals of the polygon mesh
//! ([`vertex_normals_for`]), unit length. Where a normal is undefined (a vertex on no face or
//! on zero-area faces only) the neutral gets `+Z` and a shape gets the neutral's normal, so
//! every normal written is a unit vector and an undefined shape normal has a zero delta.

use std::path::Path;

use crate::dataset::Units;
use crate::mesh::normals::vertex_normals_for;
use crate::mesh::{sub, Mesh};
use crate::synth::rig::Rig;

/// Why a rig cannot be written as a cache.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The rig's neutral mesh fails [`Mesh::validate`]; the value says which check.
    #[error("the rig's neutral mesh is invalid: {0}")]
    Neutral(#[from] crate::mesh::MeshError),
    /// The rig has no expression shape (`#S = 0`).
    #[error("the rig has no shapes")]
    NoShapes,
    /// A shape's point count differs from the neutral's `#V`.
    #[error("shape {index} ({name:?}) has {got} points, the neutral has {want}")]
    PointCount {
        /// Index (0-based) of the shape in the rig.
        index: usize,
        /// Expression name of the shape.
        name: String,
        /// Number of points the shape has.
        got: usize,
        /// Number of vertices `#V` of the neutral.
        want: usize,
    },
    /// A shape has a NaN or infinite coordinate.
    #[error("shape {index} ({name:?}): vertex {vertex} has a NaN or infinite coordinate")]
    NonFinite {
        /// Index (0-based) of the shape in the rig.
        index: usize,
        /// Expression name of the shape.
        name: String,
        /// Index (0-based) of the first vertex with a non-finite coordinate.
        vertex: usize,
    },
    /// The neutral has more than 2^31 − 1 vertices or face-corner indices (the formats index with
    /// `i32`); the value is `#V`.
    #[error("the rig has {0} vertices; caches support at most 2^31 − 1")]
    TooLarge(usize),
}

/// A checked rig with normals, borrowed by every writer.
#[derive(Debug)]
pub struct CacheData<'a> {
    /// The rig (points in `units`).
    pub rig: &'a Rig,
    /// Units of the rig's points.
    pub units: Units,
    /// `#S` expression names, in model order, unchanged.
    pub names: Vec<String>,
    /// `#V` unit vertex normals of the neutral.
    pub neutral_normals: Vec<[f64; 3]>,
    /// `#S` × `#V` unit vertex normals of every shape.
    pub shape_normals: Vec<Vec<[f64; 3]>>,
}

impl<'a> CacheData<'a> {
    /// Checks `rig` (valid neutral mesh, ≥ 1 shape, every shape `#V` finite points) and computes
    /// the normals.
    pub fn new(rig: &'a Rig, units: Units) -> Result<CacheData<'a>, DataError> {
        let mesh = &rig.neutral;
        mesh.validate(Path::new("<rig neutral>"))?;
        let nv = mesh.n_vertices();
        if nv > i32::MAX as usize || mesh.face_indices.len() > i32::MAX as usize {
            return Err(DataError::TooLarge(nv));
        }
        if rig.shapes.is_empty() {
            return Err(DataError::NoShapes);
        }
        for (index, s) in rig.shapes.iter().enumerate() {
            if s.points.len() != nv {
                return Err(DataError::PointCount {
                    index,
                    name: s.name.clone(),
                    got: s.points.len(),
                    want: nv,
                });
            }
            if let Some(vertex) = s.points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
                return Err(DataError::NonFinite {
                    index,
                    name: s.name.clone(),
                    vertex,
                });
            }
        }
        let neutral_normals: Vec<[f64; 3]> = vertex_normals_for(mesh, &mesh.points)
            .into_iter()
            .map(|n| if n == [0.0; 3] { [0.0, 0.0, 1.0] } else { n })
            .collect();
        let shape_normals = rig
            .shapes
            .iter()
            .map(|s| {
                vertex_normals_for(mesh, &s.points)
                    .into_iter()
                    .zip(&neutral_normals)
                    .map(|(n, &n0)| if n == [0.0; 3] { n0 } else { n })
                    .collect()
            })
            .collect();
        Ok(CacheData {
            rig,
            units,
            names: rig.shapes.iter().map(|s| s.name.clone()).collect(),
            neutral_normals,
            shape_normals,
        })
    }

    /// The neutral mesh (topology, UVs, points in `units`).
    pub fn mesh(&self) -> &Mesh {
        &self.rig.neutral
    }

    /// Number of vertices `#V`.
    pub fn n_vertices(&self) -> usize {
        self.rig.neutral.n_vertices()
    }

    /// Number of shapes `#S`.
    pub fn n_shapes(&self) -> usize {
        self.rig.shapes.len()
    }

    /// Metres per unit of the rig's points (0.001 for mm).
    pub fn meters_per_unit(&self) -> f64 {
        self.units.to_mm() / 1000.0
    }

    /// Position delta of shape `s` at vertex `v`, in `units`, `f64`.
    #[inline]
    pub fn delta(&self, s: usize, v: usize) -> [f64; 3] {
        sub(self.rig.shapes[s].points[v], self.rig.neutral.points[v])
    }

    /// Position delta of shape `s` at vertex `v` as written to files in the rig's units
    /// (USD, EXR): [`CacheData::delta`] rounded to `f32`.
    #[inline]
    pub fn delta_f32(&self, s: usize, v: usize) -> [f32; 3] {
        self.delta(s, v).map(|c| c as f32)
    }

    /// Normal delta (shape normal − neutral normal, unitless) of shape `s` at vertex `v`, `f32`.
    #[inline]
    pub fn normal_delta_f32(&self, s: usize, v: usize) -> [f32; 3] {
        sub(self.shape_normals[s][v], self.neutral_normals[v]).map(|c| c as f32)
    }

    /// Bounding box `(min, max)` over the neutral and every shape, in `units`.
    pub fn extent(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let all = std::iter::once(&self.rig.neutral.points).chain(self.rig.shapes.iter().map(|s| &s.points));
        for points in all {
            for p in points {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        (lo, hi)
    }
}
