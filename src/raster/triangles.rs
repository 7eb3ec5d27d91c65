//! A small software rasterizer of triangle meshes seen front-on, for the cache's contact sheet
//! and the evaluation's error heatmaps.
//!
//! Orthographic front view (looking along −Z, +X right, +Y up, [`View`]), back faces culled, a
//! z-buffer, pixel centres sampled. The surface is painted either Lambert-shaded by per-pixel
//! interpolated vertex normals (a key light from the upper left front plus ambient) or unshaded
//! through a colour map of a per-vertex scalar ([`Paint`]).

/// Orthographic front view of a `size × size` tile: screen = (centre-relative x, −y) · scale +
/// tile centre. `scale` is in pixels per model unit (mm).
pub struct View {
    /// Tile width and height in pixels.
    pub size: usize,
    /// Pixels per model unit.
    pub scale: f64,
    /// The model-space XY point at the tile's centre.
    pub centre: [f64; 2],
}

impl View {
    /// The view of a `size × size` tile framing the XY extent `lo … hi` (90 % of the tile).
    pub fn framing(size: usize, lo: [f64; 3], hi: [f64; 3]) -> View {
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        View {
            size,
            scale: if span > 0.0 && span.is_finite() {
                (size as f64 * 0.9) / span
            } else {
                1.0
            },
            centre: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
        }
    }

    fn project(&self, p: [f64; 3]) -> [f64; 3] {
        let h = self.size as f64 / 2.0;
        [
            h + (p[0] - self.centre[0]) * self.scale,
            h - (p[1] - self.centre[1]) * self.scale,
            p[2],
        ]
    }
}

/// How [`rasterize`] colours the surface.
pub enum Paint<'a> {
    /// `albedo` (0 … 1 per channel), Lambert-shaded by the interpolated vertex normals
    /// (`normals`, one per point).
    Lit {
        /// Per-vertex normals (need not be unit length).
        normals: &'a [[f64; 3]],
        /// Surface colour, 0 … 1 per channel.
        albedo: [f64; 3],
    },
    /// Unshaded: a per-vertex scalar, interpolated per pixel, through `map` (so the colours
    /// match a colour bar exactly).
    Scalar {
        /// One value per point.
        values: &'a [f64],
        /// Value → colour.
        map: &'a (dyn Fn(f64) -> [u8; 3] + Sync),
    },
}

/// Renders `points` (triangles indexing it; indices must be in range, as are those of a
/// validated mesh) into a `view.size²` RGB tile on `background`, row-major from the top: back
/// faces culled, z-buffer (larger z is nearer), pixel centres sampled.
pub fn rasterize(points: &[[f64; 3]], triangles: &[[u32; 3]], view: &View, background: [u8; 3], paint: &Paint<'_>) -> Vec<[u8; 3]> {
    let size = view.size;
    let mut color = vec![background; size * size];
    let mut depth = vec![f64::NEG_INFINITY; size * size];
    let light = {
        let l: [f64; 3] = [-0.35, 0.45, 1.0];
        let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        [l[0] / n, l[1] / n, l[2] / n]
    };
    for t in triangles {
        let p = t.map(|v| view.project(points[v as usize]));
        // Screen y points down, so a counter-clockwise (front-facing) triangle has negative area.
        let area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
        if area.is_nan() || area >= 0.0 {
            continue;
        }
        let lo_x = p.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
        let lo_y = p.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
        let hi_x = p
            .iter()
            .map(|q| q[0])
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min(size as f64 - 1.0);
        let hi_y = p
            .iter()
            .map(|q| q[1])
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min(size as f64 - 1.0);
        if hi_x < 0.0 || hi_y < 0.0 {
            continue;
        }
        for y in lo_y..=hi_y as usize {
            for x in lo_x..=hi_x as usize {
                let (qx, qy) = (x as f64 + 0.5, y as f64 + 0.5);
                let e = |a: [f64; 3], b: [f64; 3]| (b[0] - a[0]) * (qy - a[1]) - (b[1] - a[1]) * (qx - a[0]);
                let w = [e(p[1], p[2]) / area, e(p[2], p[0]) / area, e(p[0], p[1]) / area];
                if w.iter().any(|&wk| wk < 0.0) {
                    continue;
                }
                let z = w[0] * p[0][2] + w[1] * p[1][2] + w[2] * p[2][2];
                let i = y * size + x;
                if z <= depth[i] {
                    continue;
                }
                depth[i] = z;
                color[i] = match paint {
                    Paint::Lit { normals, albedo } => {
                        let mut n = [0.0; 3];
                        for k in 0..3 {
                            let nk = normals[t[k] as usize];
                            for c in 0..3 {
                                n[c] += w[k] * nk[c];
                            }
                        }
                        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                        let lambert = if len > 0.0 {
                            ((n[0] * light[0] + n[1] * light[1] + n[2] * light[2]) / len).max(0.0)
                        } else {
                            0.0
                        };
                        let shade = 0.18 + 0.82 * lambert;
                        albedo.map(|a| (a * shade * 255.0).round().clamp(0.0, 255.0) as u8)
                    }
                    Paint::Scalar { values, map } => map((0..3).map(|k| w[k] * values[t[k] as usize]).sum()),
                };
            }
        }
    }
    color
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn front_facing_triangle_is_shaded_back_facing_culled() {
        const SIZE: usize = 64;
        const BACKGROUND: [u8; 3] = [38, 40, 44];
        let view = View {
            size: SIZE,
            scale: 30.0,
            centre: [0.0, 0.0],
        };
        let points = vec![[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]];
        let normals = vec![[0.0, 0.0, 1.0]; 3];
        let lit = Paint::Lit {
            normals: &normals,
            albedo: [0.86, 0.78, 0.72],
        };
        let front = rasterize(&points, &[[0, 1, 2]], &view, BACKGROUND, &lit);
        let centre = front[(SIZE / 2) * SIZE + SIZE / 2];
        assert_ne!(centre, BACKGROUND);
        let back = rasterize(&points, &[[0, 2, 1]], &view, BACKGROUND, &lit);
        assert!(back.iter().all(|&c| c == BACKGROUND));
        // Unshaded scalar paint reads straight off the map.
        let map = |v: f64| [(v * 100.0) as u8, 0, 0];
        let values = [1.0, 1.0, 1.0];
        let flat = rasterize(
            &points,
            &[[0, 1, 2]],
            &view,
            BACKGROUND,
            &Paint::Scalar {
                values: &values,
                map: &map,
            },
        );
        assert_eq!(flat[(SIZE / 2) * SIZE + SIZE / 2], [100, 0, 0]);
    }
}
