//! The `preview` cache format: a contact sheet of the rig (`preview.png`), the neutral and
//! every shape, one tile each.
//!
//! Rendered with the software rasterizer of [`crate::raster::triangles`]: orthographic front
//! view (looking along −Z, +X right, +Y up), one common scale and centre for every tile (the
//! bounding box of all shapes, so tiles are comparable), back faces culled, a z-buffer,
//! per-pixel interpolated vertex normals with Lambert shading (a key light from the upper left
//! front plus ambient). Polygons are drawn as their fan triangles. Below each tile its label
//! (`neutral`, then the expression names) in the built-in bitmap font
//! ([`crate::raster::font`]), cut with `..` when too long. 8-bit RGB PNG.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::{BoxError, CacheWriter, FormatReport, ManifestSection, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::manifest::Manifest;
use crate::cache::CacheRequest;
use crate::mesh::triangulate::triangulate;
use crate::raster::font::{draw_text, fit_label, text_width, GLYPH_HEIGHT};
use crate::raster::image::RgbImage;
use crate::raster::triangles::{rasterize, Paint, View};

/// Why the preview could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    /// Writing `preview.png` (atomically) failed.
    #[error("{file}: cannot write: {source}")]
    Io {
        /// Path of the PNG file being written.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The `png` crate could not encode the image in memory.
    #[error("{file}: cannot encode the PNG: {source}")]
    Encode {
        /// Path of the PNG file being written.
        file: PathBuf,
        /// The `png` crate's error.
        #[source]
        source: png::EncodingError,
    },
    /// A side of the contact sheet would exceed [`crate::raster::image::MAX_SIDE`] pixels (too
    /// many shapes at the fixed tile size).
    #[error("{file}: the contact sheet would be {width} × {height} pixels, too large")]
    TooLarge {
        /// Path of the PNG file that was not written.
        file: PathBuf,
        /// Contact sheet width the layout asked for, in pixels.
        width: usize,
        /// Contact sheet height the layout asked for, in pixels.
        height: usize,
    },
}

/// Size of the contact sheet, for the manifest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PreviewLayout {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels, label strips included.
    pub height: usize,
    /// Tile (render) size in pixels, label strip excluded.
    pub tile: usize,
    /// Tiles per row.
    pub columns: usize,
    /// Tile labels in order (row by row): `neutral`, then the expressions.
    pub labels: Vec<String>,
}

impl ManifestSection for PreviewLayout {
    fn record(self: Box<Self>, manifest: &mut Manifest) {
        manifest.preview = Some(*self);
    }
}

/// The `preview` format (also `png`): `preview.png` (kind `preview`); manifest section
/// `preview`.
pub struct PreviewWriter;

impl CacheWriter for PreviewWriter {
    fn name(&self) -> &'static str {
        "preview"
    }

    fn aliases(&self) -> &'static [&'static str] {
        &["png"]
    }

    fn description(&self) -> &'static str {
        "contact sheet preview.png of the neutral and every shape"
    }

    fn in_default_set(&self) -> bool {
        true
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, _req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let file = "preview.png";
        let layout = write_preview(&dir.join(file), data)?;
        Ok(FormatReport {
            files: vec![WrittenFile::new(file, "preview")],
            steps: Vec::new(),
            section: Some(Box::new(layout)),
        })
    }
}

/// Render size of a tile in pixels.
const TILE: usize = 192;
/// Height of the label strip under a tile.
const LABEL: usize = GLYPH_HEIGHT + 6;
const BACKGROUND: [u8; 3] = [38, 40, 44];
const LABEL_COLOR: [u8; 3] = [230, 230, 230];
const ALBEDO: [f64; 3] = [0.86, 0.78, 0.72];

/// Renders the contact sheet of `data` and writes it to `path` as PNG.
pub fn write_preview(path: &Path, data: &CacheData<'_>) -> Result<PreviewLayout, PreviewError> {
    let count = data.n_shapes() + 1;
    let columns = (count as f64).sqrt().ceil().max(1.0) as usize;
    let rows = count.div_ceil(columns);
    let (width, height) = (columns * TILE, rows * (TILE + LABEL));
    let mut image = RgbImage::new(width, height, BACKGROUND).ok_or_else(|| PreviewError::TooLarge {
        file: path.to_path_buf(),
        width,
        height,
    })?;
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

    for (t, tile) in tiles.iter().enumerate() {
        let (ox, oy) = ((t % columns) * TILE, (t / columns) * (TILE + LABEL));
        image.blit(tile, TILE, ox, oy);
        let label = fit_label(&labels[t], TILE - 4);
        let lx = ox + (TILE - text_width(&label, 1)) / 2;
        draw_text(&label, lx, oy + TILE + 3, 1, |x, y| {
            if x < ox + TILE {
                image.set(x, y, LABEL_COLOR);
            }
        });
    }

    let png_bytes = image.encode_png().map_err(|source| PreviewError::Encode {
        file: path.to_path_buf(),
        source,
    })?;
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

/// Renders one shape into a `TILE × TILE` RGB tile with the preview's shading.
fn render_tile(points: &[[f64; 3]], normals: &[[f64; 3]], triangles: &[[u32; 3]], view: &View) -> Vec<[u8; 3]> {
    rasterize(points, triangles, view, BACKGROUND, &Paint::Lit { normals, albedo: ALBEDO })
}

#[cfg(test)]
mod tests {
    use super::*;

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
