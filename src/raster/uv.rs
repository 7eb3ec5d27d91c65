//! Rasterizing per-vertex values over a mesh's UV layout (texture space), for UV-space delta
//! maps (the cache's `<name>.uvmaps.exr`).
//!
//! The raster is `size × size` pixels, row-major, row 0 at the top of the texture: pixel
//! `(x, y)` samples the texture coordinate `u = (x + ½) / size`, `v = 1 − (y + ½) / size` (UVs
//! in the OBJ convention, origin bottom left). Triangles are the fan triangulation of the
//! polygons with their per-corner UVs; a pixel whose sample point lies inside (or on an edge
//! of) a triangle gets the barycentric interpolation of that triangle's vertex values. Where
//! UV triangles overlap, the later triangle (in face order) wins. UV triangles of zero area are
//! skipped; samples outside `[0, 1]²` are never taken, so UVs outside it are clipped.
//!
//! The pixel → (triangle, weights) assignment depends on the topology and UVs only, so it is
//! computed once ([`UvRaster::new`]) and reused for every shape ([`UvRaster::rasterize`]).

use crate::mesh::triangulate::{triangulate_with, TriangulationRule};
use crate::mesh::Mesh;

/// What one covered pixel samples: three vertices and their barycentric weights (sum 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvSample {
    /// The covering triangle's vertices.
    pub vertices: [u32; 3],
    /// Their barycentric weights at the pixel centre.
    pub weights: [f64; 3],
}

/// The UV-space sampling pattern of a mesh.
#[derive(Clone, Debug)]
pub struct UvRaster {
    /// Width and height in pixels.
    pub size: usize,
    /// `size²` pixels, row-major from the top; `None` where no triangle covers the pixel.
    pub samples: Vec<Option<UvSample>>,
}

impl UvRaster {
    /// The raster of `mesh`'s UV layout at `size × size`; `None` when the mesh has no UVs.
    pub fn new(mesh: &Mesh, size: usize) -> Option<UvRaster> {
        let uvs = mesh.uvs.as_ref()?;
        let mut samples = vec![None; size * size];
        let s = size as f64;
        for t in triangulate_with(mesh, TriangulationRule::Fan) {
            // Corners in pixel units (x right, y down).
            let p: [[f64; 2]; 3] = t.corners.map(|c| {
                let uv = uvs.coords[uvs.corner_indices[c as usize] as usize];
                [uv[0] * s, (1.0 - uv[1]) * s]
            });
            let area = edge(p[0], p[1], p[2]);
            if area.is_nan() || area.abs() <= 1e-12 {
                continue;
            }
            let lo_x = p.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min);
            let hi_x = p.iter().map(|q| q[0]).fold(f64::NEG_INFINITY, f64::max);
            let lo_y = p.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min);
            let hi_y = p.iter().map(|q| q[1]).fold(f64::NEG_INFINITY, f64::max);
            let x0 = (lo_x - 0.5).ceil().max(0.0) as usize;
            let y0 = (lo_y - 0.5).ceil().max(0.0) as usize;
            let x1 = ((hi_x - 0.5).floor().min(s - 1.0)).max(-1.0);
            let y1 = ((hi_y - 0.5).floor().min(s - 1.0)).max(-1.0);
            if x1 < 0.0 || y1 < 0.0 {
                continue;
            }
            for y in y0..=(y1 as usize) {
                for x in x0..=(x1 as usize) {
                    let q = [x as f64 + 0.5, y as f64 + 0.5];
                    let w = [edge(p[1], p[2], q) / area, edge(p[2], p[0], q) / area, edge(p[0], p[1], q) / area];
                    if w.iter().all(|&wk| wk >= -1e-9) {
                        samples[y * size + x] = Some(UvSample {
                            vertices: t.vertices,
                            weights: w,
                        });
                    }
                }
            }
        }
        Some(UvRaster { size, samples })
    }

    /// `size²` coverage values: 1 where a triangle covers the pixel, 0 elsewhere.
    pub fn coverage(&self) -> Vec<f32> {
        self.samples.iter().map(|s| if s.is_some() { 1.0 } else { 0.0 }).collect()
    }

    /// `size²` interpolated values of the per-vertex function `value` (evaluated in `f64`,
    /// rounded to `f32` at the end); `[0, 0, 0]` on uncovered pixels.
    pub fn rasterize(&self, value: impl Fn(usize) -> [f64; 3]) -> Vec<[f32; 3]> {
        self.samples
            .iter()
            .map(|s| match s {
                None => [0.0; 3],
                Some(s) => {
                    let mut acc = [0.0f64; 3];
                    for k in 0..3 {
                        let d = value(s.vertices[k] as usize);
                        for c in 0..3 {
                            acc[c] += s.weights[k] * d[c];
                        }
                    }
                    acc.map(|c| c as f32)
                }
            })
            .collect()
    }
}

/// Twice the signed area of the triangle `(a, b, c)` (positive when counter-clockwise in
/// x-right, y-up axes; in our y-down pixel axes the sign flips, which the barycentric ratios
/// do not care about).
#[inline]
fn edge(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Uvs;

    /// One quad covering the whole texture, UVs = xy.
    fn square() -> Mesh {
        let mut m = Mesh::from_polygons(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            &[[0u32, 1, 2, 3]],
        );
        m.uvs = Some(Uvs {
            coords: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            corner_indices: vec![0, 1, 2, 3],
        });
        m
    }

    #[test]
    fn full_square_covers_everything_and_interpolates_linearly() {
        let mesh = square();
        let r = UvRaster::new(&mesh, 16).unwrap();
        assert!(r.coverage().iter().all(|&c| c == 1.0));
        // value = the vertex's position: interpolation reproduces (u, v) at each pixel centre.
        let img = r.rasterize(|v| mesh.points[v]);
        for y in 0..16 {
            for x in 0..16 {
                let p = img[y * 16 + x];
                let (u, v) = ((x as f64 + 0.5) / 16.0, 1.0 - (y as f64 + 0.5) / 16.0);
                assert!((p[0] as f64 - u).abs() < 1e-6 && (p[1] as f64 - v).abs() < 1e-6, "{x} {y} {p:?}");
            }
        }
    }

    #[test]
    fn lower_left_triangle_covers_half_and_no_uvs_gives_none() {
        let mut mesh = square();
        mesh.face_offsets = vec![0, 3];
        mesh.face_indices = vec![0, 1, 3];
        mesh.uvs.as_mut().unwrap().corner_indices = vec![0, 1, 3];
        let r = UvRaster::new(&mesh, 8).unwrap();
        // Bottom-left (row 7, column 0) covered, top-right (row 0, column 7) not.
        assert!(r.samples[7 * 8].is_some());
        assert!(r.samples[7].is_none());
        let covered = r.coverage().iter().filter(|&&c| c == 1.0).count();
        assert_eq!(covered, 36, "8·9/2 pixel centres on or below the diagonal");
        mesh.uvs = None;
        assert!(UvRaster::new(&mesh, 8).is_none());
    }
}
