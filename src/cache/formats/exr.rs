//! The `exr` cache format: the deltas as OpenEXR images, a vertex-animation texture (VAT)
//! and UV-space delta maps.
//!
//! Both files are single-part, scan-line, ZIP (lossless) compressed, `f32` channels, so values
//! read back bit-exact. Deltas are in the rig's units (recorded in the header attribute
//! `rigsynthUnits` and in the manifest).
//!
//! **VAT** (`<name>.vat.exr`): width `W = min(#V, 4096)`, `R = ceil(#V / W)` rows per
//! expression, height `#S · R`. Vertex `v` of expression `e` (model order, 0-based) is the pixel
//! `x = v mod W`, `y = e · R + floor(v / W)` (row 0 at the top). Channels `R`, `G`, `B`: the
//! position delta `f32(shape − neutral)` (x, y, z); `normal.R`, `normal.G`, `normal.B`: the
//! normal delta `f32(n_shape − n_neutral)`. Pixels past the last vertex of a block are 0.
//!
//! **UV maps** (`<name>.uvmaps.exr`, only when the template has UVs): width `S`, height
//! `#S · S`, one `S × S` tile per expression stacked top to bottom (tile `e` is rows
//! `e · S … (e + 1) · S − 1`). Inside a tile, pixel `(x, y)` samples `u = (x + ½) / S`,
//! `v = 1 − (y + ½) / S` (see [`crate::raster::uv`]). Channels `R`, `G`, `B`: the position delta
//! interpolated over the UV triangle, `A`: coverage (1 inside a UV triangle, 0 elsewhere).
//!
//! Header attributes: `rigsynthFormat` (`rigsynth.cache/1`), `rigsynthKind` (`vat` or
//! `uvmaps`), `rigsynthUnits`, `rigsynthVertices`, `rigsynthExpressions`,
//! `rigsynthRowsPerExpr` (VAT) / `rigsynthTileSize` (UV maps), and `rigsynthNames` (the
//! expression names, when they are all Latin-1, which EXR text requires).

use std::io::Cursor;
use std::path::{Path, PathBuf};

use exr::prelude::{
    AnyChannel, AnyChannels, AttributeValue, Encoding, FlatSamples, Image, Layer, LayerAttributes, SmallVec, Text, WritableImage,
};

use std::time::Instant;

use super::{BoxError, CacheWriter, FormatReport, ManifestSection, WrittenFile};
use crate::atomic;
use crate::cache::data::CacheData;
use crate::cache::manifest::Manifest;
use crate::cache::{CacheRequest, CACHE_FORMAT};
use crate::raster::uv::UvRaster;

/// Why an EXR file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ExrError {
    /// Writing the encoded file (atomically, through a temporary file) failed.
    #[error("{file}: cannot write: {source}")]
    Io {
        /// Path of the EXR file being written.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The `exr` crate could not encode the image in memory.
    #[error("{file}: cannot encode the EXR image: {source}")]
    Encode {
        /// Path of the EXR file being written.
        file: PathBuf,
        /// The `exr` crate's error.
        #[source]
        source: exr::error::Error,
    },
    /// The image would be taller than 2^30 pixels, or the UV maps would exceed
    /// [`MAX_UV_MAP_PIXELS`] pixels.
    #[error("{file}: the image would be {width} × {height} pixels, too large (use a smaller UV map size)")]
    TooLarge {
        /// Path of the EXR file that was not written.
        file: PathBuf,
        /// Image width the layout asked for, in pixels.
        width: usize,
        /// Image height the layout asked for, in pixels (saturated at `usize::MAX`).
        height: usize,
    },
    /// The requested UV-map tile size `S` is outside 1 … 8192 pixels.
    #[error("{file}: UV map size {size} is out of range (1 … 8192)")]
    BadSize {
        /// Path of the UV-map file that was not written.
        file: PathBuf,
        /// The requested tile size `S`, in pixels.
        size: usize,
    },
}

/// Maximum VAT width.
pub const MAX_VAT_WIDTH: usize = 4096;

/// Largest image side written (EXR itself allows `i32` coordinates).
const MAX_SIDE: usize = 1 << 30;

/// Most pixels in the UV-map image (`S² · #S`): 2^27 pixels of 4 `f32` channels are 2 GiB in
/// memory while encoding. 53 expressions at `S = 1024` fit; at 2048 they do not.
pub const MAX_UV_MAP_PIXELS: usize = 1 << 27;

/// Layout of the vertex-animation texture, as recorded in the manifest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VatLayout {
    /// File name inside the cache folder.
    pub file: String,
    /// Texture width `W` in pixels.
    pub width: usize,
    /// Rows per expression `R = ceil(#V / W)`.
    pub rows_per_expression: usize,
    /// Texture height `#S · R`.
    pub height: usize,
    /// `#V`.
    pub vertices: usize,
    /// `#S`.
    pub expressions: usize,
    /// Units of the position deltas.
    pub units: String,
    /// Channel names and meaning.
    pub channels: Vec<String>,
    /// The pixel of vertex `v` in expression `e`.
    pub pixel: String,
    /// Compression (lossless).
    pub compression: String,
}

/// Layout of the UV-space delta maps, as recorded in the manifest.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UvMapLayout {
    /// File name inside the cache folder.
    pub file: String,
    /// Tile size `S` (tile = `S × S` pixels).
    pub tile_size: usize,
    /// Image width (`S`).
    pub width: usize,
    /// Image height (`#S · S`).
    pub height: usize,
    /// `#S`.
    pub expressions: usize,
    /// Units of the deltas.
    pub units: String,
    /// Channel names and meaning.
    pub channels: Vec<String>,
    /// Where expression `e` and texture coordinate `(u, v)` are.
    pub pixel: String,
    /// Compression (lossless).
    pub compression: String,
}

/// The EXR layouts, the manifest's `exr` section.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ExrInfo {
    /// The vertex-animation texture.
    pub vat: VatLayout,
    /// Present when the template has UVs.
    pub uv_maps: Option<UvMapLayout>,
}

impl ManifestSection for ExrInfo {
    fn record(self: Box<Self>, manifest: &mut Manifest) {
        manifest.exr = Some(*self);
    }
}

/// The `exr` format: `<name>.vat.exr` (kind `vat-exr`, timed as `vat_exr`) and, when the
/// template has UVs, `<name>.uvmaps.exr` (kind `uvmaps-exr`, timed as `uvmaps_exr`) with tiles
/// of [`CacheRequest::uv_map_size`]; manifest section `exr`.
pub struct ExrWriter;

impl CacheWriter for ExrWriter {
    fn name(&self) -> &'static str {
        "exr"
    }

    fn description(&self) -> &'static str {
        "OpenEXR vertex-animation texture <name>.vat.exr and UV-space delta maps <name>.uvmaps.exr (template with UVs only)"
    }

    fn in_default_set(&self) -> bool {
        true
    }

    fn write(&self, dir: &Path, data: &CacheData<'_>, req: &CacheRequest) -> Result<FormatReport, BoxError> {
        let mut report = FormatReport::default();
        let t = Instant::now();
        let file = format!("{}.vat.exr", req.name);
        let vat = write_vat(&dir.join(&file), data)?;
        report.files.push(WrittenFile::new(file, "vat-exr"));
        report.steps.push(("vat_exr", t.elapsed().as_secs_f64()));
        let t = Instant::now();
        let file = format!("{}.uvmaps.exr", req.name);
        let uv_maps = write_uv_maps(&dir.join(&file), data, req.uv_map_size)?;
        if uv_maps.is_some() {
            report.files.push(WrittenFile::new(file, "uvmaps-exr"));
            report.steps.push(("uvmaps_exr", t.elapsed().as_secs_f64()));
        }
        report.section = Some(Box::new(ExrInfo { vat, uv_maps }));
        Ok(report)
    }
}

/// VAT width for `n_vertices`: `min(#V, 4096)`, at least 1.
pub fn vat_width(n_vertices: usize) -> usize {
    n_vertices.clamp(1, MAX_VAT_WIDTH)
}

fn file_name(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Common header attributes.
fn attributes(data: &CacheData<'_>, kind: &str) -> LayerAttributes {
    let mut a = LayerAttributes {
        software_name: Some(Text::from(format!("rigsynth {}", env!("CARGO_PKG_VERSION")).as_str())),
        ..LayerAttributes::default()
    };
    a.other
        .insert(Text::from("rigsynthFormat"), AttributeValue::Text(Text::from(CACHE_FORMAT)));
    a.other.insert(Text::from("rigsynthKind"), AttributeValue::Text(Text::from(kind)));
    a.other
        .insert(Text::from("rigsynthUnits"), AttributeValue::Text(Text::from(data.units.as_str())));
    a.other
        .insert(Text::from("rigsynthVertices"), AttributeValue::I32(data.n_vertices() as i32));
    a.other
        .insert(Text::from("rigsynthExpressions"), AttributeValue::I32(data.n_shapes() as i32));
    let names: Option<Vec<Text>> = data.names.iter().map(Text::new_or_none).collect();
    if let Some(names) = names {
        a.other.insert(Text::from("rigsynthNames"), AttributeValue::TextVector(names));
    }
    a
}

/// Encodes `layer` and writes it to `path` atomically.
fn write_layer(path: &Path, layer: Layer<AnyChannels<FlatSamples>>) -> Result<u64, ExrError> {
    let mut bytes = Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .to_buffered(&mut bytes)
        .map_err(|source| ExrError::Encode {
            file: path.to_path_buf(),
            source,
        })?;
    let bytes = bytes.into_inner();
    atomic::write_file(path, &bytes).map_err(|source| ExrError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    Ok(bytes.len() as u64)
}

fn channel(name: &str, values: Vec<f32>) -> AnyChannel<FlatSamples> {
    AnyChannel::new(name, FlatSamples::F32(values))
}

/// Writes the vertex-animation texture of `data` to `path`.
pub fn write_vat(path: &Path, data: &CacheData<'_>) -> Result<VatLayout, ExrError> {
    let nv = data.n_vertices();
    let ns = data.n_shapes();
    let width = vat_width(nv);
    let rows = nv.div_ceil(width).max(1);
    let height = rows.checked_mul(ns).filter(|&h| h <= MAX_SIDE).ok_or(ExrError::TooLarge {
        file: path.to_path_buf(),
        width,
        height: rows.saturating_mul(ns),
    })?;
    let n = width * height;
    let mut pos = [vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    let mut nrm = [vec![0f32; n], vec![0f32; n], vec![0f32; n]];
    for s in 0..ns {
        for v in 0..nv {
            let i = (s * rows + v / width) * width + v % width;
            let d = data.delta_f32(s, v);
            let e = data.normal_delta_f32(s, v);
            for k in 0..3 {
                pos[k][i] = d[k];
                nrm[k][i] = e[k];
            }
        }
    }
    let [px, py, pz] = pos;
    let [nx, ny, nz] = nrm;
    let channels = AnyChannels::sort(SmallVec::from_vec(vec![
        channel("R", px),
        channel("G", py),
        channel("B", pz),
        channel("normal.R", nx),
        channel("normal.G", ny),
        channel("normal.B", nz),
    ]));
    let mut attrs = attributes(data, "vat");
    attrs
        .other
        .insert(Text::from("rigsynthRowsPerExpr"), AttributeValue::I32(rows as i32));
    let layer = Layer::new((width, height), attrs, Encoding::SMALL_LOSSLESS, channels);
    write_layer(path, layer)?;
    Ok(VatLayout {
        file: file_name(path),
        width,
        rows_per_expression: rows,
        height,
        vertices: nv,
        expressions: ns,
        units: data.units.as_str().to_string(),
        channels: ["R", "G", "B", "normal.R", "normal.G", "normal.B"].map(String::from).to_vec(),
        pixel: "vertex v of expression e: x = v mod width, y = e * rows_per_expression + floor(v / width), row 0 at the top; R,G,B = position delta (x, y, z) in units; normal.R,G,B = normal delta".into(),
        compression: "ZIP (16 scan lines), lossless".into(),
    })
}

/// Writes the UV-space delta maps of `data` (tiles of `size × size`) to `path`. Returns
/// `Ok(None)`, writing nothing, when the template has no UVs.
pub fn write_uv_maps(path: &Path, data: &CacheData<'_>, size: usize) -> Result<Option<UvMapLayout>, ExrError> {
    if !(1..=8192).contains(&size) {
        return Err(ExrError::BadSize {
            file: path.to_path_buf(),
            size,
        });
    }
    if data.mesh().uvs.is_none() {
        return Ok(None);
    }
    let ns = data.n_shapes();
    let height = size
        .checked_mul(ns)
        .filter(|&h| h <= MAX_SIDE && h.saturating_mul(size) <= MAX_UV_MAP_PIXELS)
        .ok_or(ExrError::TooLarge {
            file: path.to_path_buf(),
            width: size,
            height: size.saturating_mul(ns),
        })?;
    let Some(raster) = UvRaster::new(data.mesh(), size) else {
        return Ok(None);
    };
    let tile = size * size;
    let mut rgb = [vec![0f32; tile * ns], vec![0f32; tile * ns], vec![0f32; tile * ns]];
    let coverage = raster.coverage();
    let mut alpha = Vec::with_capacity(tile * ns);
    for s in 0..ns {
        let img = raster.rasterize(|v| data.delta(s, v));
        for (i, p) in img.iter().enumerate() {
            for k in 0..3 {
                rgb[k][s * tile + i] = p[k];
            }
        }
        alpha.extend_from_slice(&coverage);
    }
    let [r, g, b] = rgb;
    let channels = AnyChannels::sort(SmallVec::from_vec(vec![
        channel("R", r),
        channel("G", g),
        channel("B", b),
        channel("A", alpha),
    ]));
    let mut attrs = attributes(data, "uvmaps");
    attrs.other.insert(Text::from("rigsynthTileSize"), AttributeValue::I32(size as i32));
    let layer = Layer::new((size, height), attrs, Encoding::SMALL_LOSSLESS, channels);
    write_layer(path, layer)?;
    Ok(Some(UvMapLayout {
        file: file_name(path),
        tile_size: size,
        width: size,
        height,
        expressions: ns,
        units: data.units.as_str().to_string(),
        channels: ["R", "G", "B", "A"].map(String::from).to_vec(),
        pixel: "expression e, texture coordinate (u, v) (origin bottom left): x = floor(u * tile_size), y = e * tile_size + floor((1 - v) * tile_size), row 0 at the top; R,G,B = position delta in units interpolated over the UV triangle, A = coverage".into(),
        compression: "ZIP (16 scan lines), lossless".into(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vat_width_is_capped() {
        assert_eq!(vat_width(0), 1);
        assert_eq!(vat_width(100), 100);
        assert_eq!(vat_width(11248), 4096);
        assert_eq!(11248usize.div_ceil(vat_width(11248)), 3);
    }
}
