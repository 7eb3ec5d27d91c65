//! A contact sheet of the rig (`preview.png`): the neutral and every shape, one tile each.
//!
//! A small software rasterizer: orthographic front view (looking along −Z, +X right, +Y up),
//! one common scale and centre for every tile (the bounding box of all shapes, so tiles are
//! comparable), back faces culled, a z-buffer, per-pixel interpolated vertex normals with
//! Lambert shading (a key light from the upper left front plus ambient). Polygons are drawn as
//! their fan triangles. Below each tile its label (`neutral`, then the expression names) in
//! the built-in bitmap font ([`super::font`]), cut with `..` when too long. 8-bit RGB PNG.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::data::CacheData;
use super::font::{draw_text, text_width, ADVANCE, GLYPH_HEIGHT};
use crate::atomic;
use crate::mesh::triangulate::triangulate;

/// Why the preview could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    #[error("{file}: cannot write: {source}")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: cannot encode the PNG: {source}")]
    Encode {
        file: PathBuf,
        #[source]
        source: png::EncodingError,
    },
    #[error("{file}: the contact sheet would be {width} × {height} pixels, too large")]
    TooLarge { file: PathBuf, width: usize, height: usize },
}

/// Size of the contact sheet, for the manifest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PreviewLayout {
    /// Image width and height in pixels.
    pub width: usize,
    pub height: usize,
    /// Tile (render) size in pixels, label strip excluded.
    pub tile: usize,
    /// Tiles per row.
    pub columns: usize,
    /// Tile labels in order (row by row): `neutral`, then the expressions.
    pub labels: Vec<String>,
}

/// Render size of a tile in pixels.
const TILE: usize = 192;
/// Height of the label strip under a tile.
const LABEL: usize = GLYPH_HEIGHT + 6;
const BACKGROUND: [u8; 3] = [38, 40, 44];
const LABEL_COLOR: [u8; 3] = [230, 230, 230];
const ALBEDO: [f64; 3] = [0.86, 0.78, 0.72];
/// Largest image side.
const MAX_SIDE: usize = 32768;

/// Renders the contact sheet of `data` and writes it to `path` as PNG.
pub fn write_preview(path: &Path, data: &CacheData<'_>) -> Result<PreviewLayout, PreviewError> {
    let count = data.n_shapes() + 1;
    let columns = (count as f64).sqrt().ceil().max(1.0) as usize;
    let rows = count.div_ceil(columns);
    let (width, height) = (columns * TILE, rows * (TILE + LABEL));
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(PreviewError::TooLarge {
            file: path.to_path_buf(),
            width,
            height,
        });
    }
    let triangles = triangulate(data.mesh());
    let (lo, hi) = data.extent();
    let view = View::framing(TILE, lo, hi);
    let mut labels = vec!["neutral".to_string()];
    labels.extend(data.names.iter().cloned());
    let tiles: Vec<Vec<[u8; 3]>> = (0..count)
        .into_par_iter()
        .map(|t| {
            let (points, normals) = if t == 0 {
                (&data.rig.neutral.points, &data.neutral_normals)
            } else {
                (&data.rig.shapes[t - 1].points, &data.shape_normals[t - 1])
            };
            render_tile(points, normals, &triangles, &view)
        })
        .collect();

    let mut image = vec![BACKGROUND; width * height];
    for (t, tile) in tiles.iter().enumerate() {
        let (ox, oy) = ((t % columns) * TILE, (t / columns) * (TILE + LABEL));
        for y in 0..TILE {
            image[(oy + y) * width + ox..][..TILE].copy_from_slice(&tile[y * TILE..][..TILE]);
        }
        let label = fit_label(&labels[t], TILE - 4);
        let lx = ox + (TILE - text_width(&label, 1)) / 2;
        draw_text(&label, lx, oy + TILE + 3, 1, |x, y| {
            if x < ox + TILE && y < height {
                image[y * width + x] = LABEL_COLOR;
            }
        });
    }

    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let encode = |e| PreviewError::Encode {
            file: path.to_path_buf(),
            source: e,
        };
        let mut w = enc.write_header().map_err(encode)?;
        let flat: Vec<u8> = image.iter().flatten().copied().collect();
        w.write_image_data(&flat).map_err(encode)?;
        w.finish().map_err(encode)?;
    }
    atomic::write_file(path, &png_bytes).map_err(|source| PreviewError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    Ok(PreviewLayout {
        width,
        height,
        tile: TILE,
        columns,
        labels,
    })
}

/// `label`, cut to at most `max_width` pixels (ending in `..` when cut).
pub(crate) fn fit_label(label: &str, max_width: usize) -> String {
    if text_width(label, 1) <= max_width {
        return label.to_string();
    }
    let keep = (max_width + 1) / ADVANCE;
    let mut s: String = label.chars().take(keep.saturating_sub(2)).collect();
    s.push_str("..");
    s
}

/// Orthographic front view of a `size × size` tile: screen = (centre-relative x, −y) · scale +
/// tile centre. `scale` is in pixels per model unit (mm).
pub(crate) struct View {
    pub size: usize,
    pub scale: f64,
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
pub(crate) enum Paint<'a> {
    /// The preview's albedo, Lambert-shaded by the interpolated vertex normals (`normals`).
    Lit { normals: &'a [[f64; 3]] },
    /// Unshaded: a per-vertex scalar, interpolated per pixel, through `map` (so the colours
    /// match a colour bar exactly).
    Scalar {
        values: &'a [f64],
        map: &'a (dyn Fn(f64) -> [u8; 3] + Sync),
    },
}

/// Renders one shape into a `TILE × TILE` RGB tile with the preview's shading.
fn render_tile(points: &[[f64; 3]], normals: &[[f64; 3]], triangles: &[[u32; 3]], view: &View) -> Vec<[u8; 3]> {
    rasterize(points, triangles, view, BACKGROUND, &Paint::Lit { normals })
}

/// Renders `points` (triangles indexing it; indices must be in range, as are those of a
/// validated mesh) into a `view.size²` RGB tile on `background`: back faces culled, z-buffer
/// (larger z is nearer), pixel centres sampled.
pub(crate) fn rasterize(points: &[[f64; 3]], triangles: &[[u32; 3]], view: &View, background: [u8; 3], paint: &Paint<'_>) -> Vec<[u8; 3]> {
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
                    Paint::Lit { normals } => {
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
                        ALBEDO.map(|a| (a * shade * 255.0).round().clamp(0.0, 255.0) as u8)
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
    fn labels_are_cut_to_fit() {
        assert_eq!(fit_label("jawOpen", 188), "jawOpen");
        let long = "a".repeat(100);
        let cut = fit_label(&long, 188);
        assert!(text_width(&cut, 1) <= 188, "{}", text_width(&cut, 1));
        assert!(cut.ends_with(".."));
    }

    #[test]
    fn front_facing_triangle_is_shaded_back_facing_culled() {
        let view = View {
            size: TILE,
            scale: 100.0,
            centre: [0.0, 0.0],
        };
        let points = vec![[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]];
        let normals = vec![[0.0, 0.0, 1.0]; 3];
        let front = render_tile(&points, &normals, &[[0, 1, 2]], &view);
        let centre = front[(TILE / 2) * TILE + TILE / 2];
        assert_ne!(centre, BACKGROUND);
        let back = render_tile(&points, &normals, &[[0, 2, 1]], &view);
        assert!(back.iter().all(|&c| c == BACKGROUND));
    }
}
