//! Polygon meshes: points, polygon faces (triangles, quads, n-gons kept as they are), optional UVs.
//!
//! Float type: every coordinate inside rigsynth is `f64`, in millimetres once a mesh has been
//! brought into the model frame. Files store `f32` (OBJ text, PLY, glTF) and are widened on read.
//!
//! Faces are stored compressed (CSR): polygon `f` has the corner vertex indices
//! `face_indices[face_offsets[f]..face_offsets[f + 1]]`, counter-clockwise seen from outside.

pub mod adjacency;
pub mod error;
pub mod io;
pub mod normals;
pub mod procrustes;
pub mod triangulate;

pub use error::MeshError;

/// Texture coordinates, indexed per face corner (as OBJ `vt` does), so UV seams survive.
#[derive(Clone, Debug, PartialEq)]
pub struct Uvs {
    /// `#UV` by 2 texture coordinates in [0, 1] (not enforced).
    pub coords: Vec<[f64; 2]>,
    /// One entry per face corner, parallel to [`Mesh::face_indices`]: index into `coords`.
    pub corner_indices: Vec<u32>,
}

/// A polygon mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    /// `#V` by 3 vertex positions (mm once in the model frame).
    pub points: Vec<[f64; 3]>,
    /// `#F + 1` offsets into `face_indices`; `face_offsets[0] == 0`.
    pub face_offsets: Vec<u32>,
    /// Corner vertex indices of all faces, concatenated.
    pub face_indices: Vec<u32>,
    /// Optional per-corner UVs.
    pub uvs: Option<Uvs>,
}

impl Mesh {
    /// A mesh from points and a list of polygons (each a slice of vertex indices).
    pub fn from_polygons<P: AsRef<[u32]>>(points: Vec<[f64; 3]>, polygons: &[P]) -> Mesh {
        let mut face_offsets = Vec::with_capacity(polygons.len() + 1);
        let mut face_indices = Vec::new();
        face_offsets.push(0);
        for p in polygons {
            face_indices.extend_from_slice(p.as_ref());
            face_offsets.push(face_indices.len() as u32);
        }
        Mesh {
            points,
            face_offsets,
            face_indices,
            uvs: None,
        }
    }

    /// A flat grid of `cells × cells` unit quads in the z = 0 plane, facing +z (counter-clockwise),
    /// over `(cells + 1)²` vertices; vertex `y (cells + 1) + x` at `(x, y, 0)`. For tests and
    /// examples.
    pub fn quad_grid(cells: usize) -> Mesh {
        let w = cells + 1;
        let points = (0..w * w).map(|k| [(k % w) as f64, (k / w) as f64, 0.0]).collect();
        let mut quads = Vec::with_capacity(cells * cells);
        for y in 0..cells {
            for x in 0..cells {
                let v = (y * w + x) as u32;
                quads.push([v, v + 1, v + 1 + w as u32, v + w as u32]);
            }
        }
        Mesh::from_polygons(points, &quads)
    }

    /// Number of vertices `#V`.
    pub fn n_vertices(&self) -> usize {
        self.points.len()
    }

    /// Number of polygons `#F`.
    pub fn n_faces(&self) -> usize {
        self.face_offsets.len().saturating_sub(1)
    }

    /// Corner vertex indices of face `f`.
    pub fn face(&self, f: usize) -> &[u32] {
        &self.face_indices[self.face_offsets[f] as usize..self.face_offsets[f + 1] as usize]
    }

    /// Iterator over all faces as index slices.
    pub fn faces(&self) -> impl Iterator<Item = &[u32]> + '_ {
        (0..self.n_faces()).map(move |f| self.face(f))
    }

    /// Corner range of face `f` into `face_indices` (and into `uvs.corner_indices`).
    pub fn face_corners(&self, f: usize) -> std::ops::Range<usize> {
        self.face_offsets[f] as usize..self.face_offsets[f + 1] as usize
    }

    /// True when `other` has the same vertex count and the same polygons (same order).
    pub fn same_topology(&self, other: &Mesh) -> bool {
        self.points.len() == other.points.len() && self.face_offsets == other.face_offsets && self.face_indices == other.face_indices
    }

    /// Same topology and UVs as `self`, other points. `points` must have `#V` entries.
    pub fn with_points(&self, points: Vec<[f64; 3]>) -> Mesh {
        debug_assert_eq!(points.len(), self.points.len());
        Mesh {
            points,
            face_offsets: self.face_offsets.clone(),
            face_indices: self.face_indices.clone(),
            uvs: self.uvs.clone(),
        }
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for an empty mesh.
    pub fn bounding_box(&self) -> Option<([f64; 3], [f64; 3])> {
        let first = *self.points.first()?;
        let mut lo = first;
        let mut hi = first;
        for p in &self.points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Some((lo, hi))
    }

    /// Checks the invariants a reader must guarantee: at least one vertex and one face,
    /// finite coordinates, faces of ≥ 3 corners with indices in range, consistent UV indexing.
    pub fn validate(&self, file: &std::path::Path) -> Result<(), MeshError> {
        let file = file.to_path_buf();
        if self.points.is_empty() || self.n_faces() == 0 {
            return Err(MeshError::Empty { file });
        }
        if let Some(v) = self.points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(MeshError::NonFinite { file, vertex: v });
        }
        if self.face_offsets.first() != Some(&0) || *self.face_offsets.last().unwrap() as usize != self.face_indices.len() {
            return Err(MeshError::Malformed {
                file,
                what: "face offsets do not cover the index list".into(),
            });
        }
        if self.face_offsets.windows(2).any(|w| w[0] > w[1]) {
            return Err(MeshError::Malformed {
                file,
                what: "face offsets are not ascending".into(),
            });
        }
        let nv = self.points.len() as u32;
        for f in 0..self.n_faces() {
            let face = self.face(f);
            if face.len() < 3 {
                return Err(MeshError::Malformed {
                    file,
                    what: format!("face {f} has {} corners (needs ≥ 3)", face.len()),
                });
            }
            if let Some(&i) = face.iter().find(|&&i| i >= nv) {
                return Err(MeshError::IndexOutOfRange {
                    file,
                    face: f,
                    index: i as usize,
                    count: nv as usize,
                });
            }
        }
        if let Some(uv) = &self.uvs {
            if uv.corner_indices.len() != self.face_indices.len() {
                return Err(MeshError::Malformed {
                    file,
                    what: "UV corner count differs from face corner count".into(),
                });
            }
            let n = uv.coords.len() as u32;
            if let Some(c) = uv.corner_indices.iter().position(|&i| i >= n) {
                return Err(MeshError::Malformed {
                    file,
                    what: format!("UV index {} out of range ({} UVs)", uv.corner_indices[c], n),
                });
            }
            if uv.coords.iter().any(|c| !c[0].is_finite() || !c[1].is_finite()) {
                return Err(MeshError::Malformed {
                    file,
                    what: "non-finite texture coordinate".into(),
                });
            }
        }
        Ok(())
    }
}

/// `a - b`.
#[inline]
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `a + b`.
#[inline]
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// `s · a`.
#[inline]
pub fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// Dot product.
#[inline]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// Cross product.
#[inline]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
/// Euclidean norm.
#[inline]
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// 3 × 3 matrix product `a · b` (row-major).
#[inline]
pub fn mat3_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    m
}

/// Transpose of a 3 × 3 matrix.
#[inline]
pub fn mat3_transpose(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    [
        [a[0][0], a[1][0], a[2][0]],
        [a[0][1], a[1][1], a[2][1]],
        [a[0][2], a[1][2], a[2][2]],
    ]
}
