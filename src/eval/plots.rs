//! PNG plots of an evaluation (`eval --plots DIR`), as the paper's Fig. 10–14.
//!
//! * Bar charts ([`write_report_plots`]): `position_by_expression.png`,
//!   `normal_by_expression.png`, `position_by_identity.png`, `normal_by_identity.png` — one
//!   group per expression (identity), one bar per method of [`PLOT_METHODS`] present in the
//!   report, y axis in mm or degrees from 0, a legend, group labels under the axis (turned
//!   90° when they do not fit, cut with `..` past [`MAX_LABEL_CHARS`] characters).
//! * Error heatmaps ([`write_error_heatmap`], Fig. 14): the synthesized shapes front-on, one
//!   tile per method, each vertex coloured by its distance to the ground truth (mm) through
//!   the viridis colour map on a fixed scale `0 … max_mm`, and a colour bar.
//!
//! Everything is drawn into an RGB image with the built-in bitmap font and the triangle
//! rasterizer the cache's preview uses ([`crate::raster`]), so no system font or library is
//! needed. Files are written atomically; no error of the data panics.

use std::path::{Path, PathBuf};

use crate::atomic;
use crate::eval::report::{EvalReport, GroupErrors};
use crate::mesh::triangulate::triangulate;
use crate::mesh::{norm, sub, Mesh};
use crate::raster::font::{fit_label, text_width, GLYPH_HEIGHT};
use crate::raster::image::RgbImage;
use crate::raster::triangles::{rasterize, Paint, View};

/// The methods plotted, in bar (and tile) order.
pub const PLOT_METHODS: [&str; 5] = ["global-local", "global", "transfer", "local-regression", "copy-delta"];
/// Group labels longer than this (characters) are cut with `..`.
pub const MAX_LABEL_CHARS: usize = 20;

const WHITE: [u8; 3] = [255, 255, 255];
const INK: [u8; 3] = [30, 30, 30];
const GRID: [u8; 3] = [225, 225, 225];
/// Bar colours per method of [`PLOT_METHODS`] (blue, orange, green).
const SERIES: [[u8; 3]; 5] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189]];

/// Why a plot could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Writing the PNG file atomically failed (e.g. its folder does not exist or is read-only).
    #[error("{file}: cannot write: {source}")]
    Io {
        /// The PNG file that could not be written.
        file: PathBuf,
        /// The I/O error of the atomic write.
        #[source]
        source: std::io::Error,
    },
    /// The PNG encoder refused the image.
    #[error("{file}: cannot encode the PNG: {source}")]
    Encode {
        /// The PNG file being encoded.
        file: PathBuf,
        /// The encoder's error.
        #[source]
        source: png::EncodingError,
    },
    /// The image would have a side longer than 32768 pixels (too many groups or tiles).
    #[error("{file}: the plot would be {width} × {height} pixels, too large")]
    TooLarge {
        /// The PNG file that was not written.
        file: PathBuf,
        /// Image width the plot needs, in pixels.
        width: usize,
        /// Image height the plot needs, in pixels.
        height: usize,
    },
    /// The ground truth or a method's result of a heatmap has a point count other than the
    /// mesh's `#V`.
    #[error("{file}: {what} has {got} points, the mesh {want}")]
    Points {
        /// The heatmap PNG that was not written.
        file: PathBuf,
        /// Whose points are wrong: `the ground truth` or the method name.
        what: String,
        /// Points it has.
        got: usize,
        /// Vertices `#V` of the mesh.
        want: usize,
    },
    /// The heatmap mesh is unusable: a face refers to a vertex index `>= #V`.
    #[error("{file}: the mesh is invalid: {reason}")]
    Mesh {
        /// The heatmap PNG that was not written.
        file: PathBuf,
        /// What is wrong, with the offending face index.
        reason: String,
    },
}

/// A white `width × height` image, or [`PlotError::TooLarge`] naming `file`.
fn new_image(file: &Path, width: usize, height: usize) -> Result<RgbImage, PlotError> {
    RgbImage::new(width, height, WHITE).ok_or_else(|| PlotError::TooLarge {
        file: file.to_path_buf(),
        width,
        height,
    })
}

/// Encodes `img` as PNG and writes it to `path` atomically.
fn write_png(img: &RgbImage, path: &Path) -> Result<(), PlotError> {
    let bytes = img.encode_png().map_err(|source| PlotError::Encode {
        file: path.to_path_buf(),
        source,
    })?;
    atomic::write_file(path, &bytes).map_err(|source| PlotError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// A "nice" tick step (1, 2 or 5 × 10^k) giving about five ticks up to `max` (> 0).
fn tick_step(max: f64) -> f64 {
    let raw = max / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    mag * if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    }
}

/// `v` with as many decimals as `step` needs.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    format!("{v:.decimals$}")
}

/// One data series of a bar chart: a legend name and one value per group (NaN: no bar).
pub struct Series<'a> {
    /// The name shown in the legend (a method of [`PLOT_METHODS`] in the report plots).
    pub name: &'a str,
    /// One value per group, in the order of the chart's groups, in the y axis' unit (mm or
    /// degrees in the report plots); not finite, not above 0 or missing: no bar.
    pub values: Vec<f64>,
}

/// Writes a grouped bar chart to `path`: `groups` along x, one bar per series in each group,
/// values on a linear y axis from 0 labelled `y_label` (with its unit, e.g. `position error
/// (mm)`). Negative or non-finite values draw no bar. Returns the image size in pixels
/// (width, height).
pub fn write_bar_chart(
    path: &Path,
    title: &str,
    y_label: &str,
    x_label: &str,
    groups: &[String],
    series: &[Series<'_>],
) -> Result<(usize, usize), PlotError> {
    const BAR: usize = 12;
    const GAP: usize = 12;
    const PLOT_H: usize = 300;
    const LEFT: usize = 72;
    const RIGHT: usize = 24;
    let top = 16 + 2 * GLYPH_HEIGHT + 12 + series.len().max(1) * (GLYPH_HEIGHT + 6);
    let labels: Vec<String> = groups
        .iter()
        .map(|g| {
            if g.chars().count() > MAX_LABEL_CHARS {
                fit_label(g, text_width(&"x".repeat(MAX_LABEL_CHARS), 1))
            } else {
                g.clone()
            }
        })
        .collect();
    let group_w = series.len().max(1) * BAR + GAP;
    let rotate = labels.iter().any(|l| text_width(l, 1) + 4 > group_w);
    let label_h = if rotate {
        labels.iter().map(|l| text_width(l, 1)).max().unwrap_or(0)
    } else {
        GLYPH_HEIGHT
    };
    let bottom = 8 + label_h + 12 + GLYPH_HEIGHT + 8;
    let width = (LEFT + groups.len() * group_w + GAP + RIGHT)
        .max(LEFT + RIGHT + text_width(title, 2))
        .max(360);
    let height = top + PLOT_H + bottom;
    let mut img = new_image(path, width, height)?;

    let max = series
        .iter()
        .flat_map(|s| s.values.iter())
        .copied()
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold(0.0, f64::max);
    let step = if max > 0.0 { tick_step(max) } else { 1.0 };
    let y_max = if max > 0.0 { (max / step).ceil() * step } else { 1.0 };
    let (x0, y0) = (LEFT, top + PLOT_H); // the axes' origin (pixel)
    let to_px = |v: f64| ((v / y_max) * PLOT_H as f64).round().clamp(0.0, PLOT_H as f64) as usize;

    img.text(title, (width.saturating_sub(text_width(title, 2))) / 2, 8, 2, INK);
    // Grid and y ticks.
    let n_ticks = (y_max / step).round() as usize;
    for k in 0..=n_ticks {
        let v = k as f64 * step;
        let y = y0 - to_px(v);
        img.fill(x0, y, width - RIGHT, y + 1, GRID);
        img.fill(x0 - 4, y, x0, y + 1, INK);
        let l = tick_label(v, step);
        img.text(
            &l,
            (x0 - 6).saturating_sub(text_width(&l, 1)),
            y.saturating_sub(GLYPH_HEIGHT / 2),
            1,
            INK,
        );
    }
    img.text_up(y_label, 8, top + (PLOT_H + text_width(y_label, 1)) / 2, INK);
    // Bars.
    for (g, label) in labels.iter().enumerate() {
        let gx = x0 + GAP + g * group_w;
        for (s, ser) in series.iter().enumerate() {
            let v = ser.values.get(g).copied().unwrap_or(f64::NAN);
            if v.is_finite() && v > 0.0 {
                let bx = gx + s * BAR;
                img.fill(bx, y0 - to_px(v), bx + BAR - 1, y0, SERIES[s % SERIES.len()]);
            }
        }
        let cx = gx + (series.len().max(1) * BAR) / 2;
        if rotate {
            img.text_up(label, cx.saturating_sub(GLYPH_HEIGHT / 2), y0 + 8 + text_width(label, 1), INK);
        } else {
            img.text(label, cx.saturating_sub(text_width(label, 1) / 2), y0 + 8, 1, INK);
        }
    }
    // Axes.
    img.fill(x0, top, x0 + 1, y0 + 1, INK);
    img.fill(x0, y0, width - RIGHT, y0 + 1, INK);
    img.text(
        x_label,
        x0 + (width - RIGHT - x0).saturating_sub(text_width(x_label, 1)) / 2,
        y0 + 8 + label_h + 12,
        1,
        INK,
    );
    // Legend (top right, under the title).
    let legend_w = series.iter().map(|s| text_width(s.name, 1)).max().unwrap_or(0) + 18;
    let lx = (width - RIGHT).saturating_sub(legend_w);
    for (s, ser) in series.iter().enumerate() {
        let ly = 16 + 2 * GLYPH_HEIGHT + 8 + s * (GLYPH_HEIGHT + 6);
        img.fill(lx, ly, lx + 10, ly + GLYPH_HEIGHT, SERIES[s % SERIES.len()]);
        img.text(ser.name, lx + 16, ly, 1, INK);
    }
    write_png(&img, path)?;
    Ok((width, height))
}

/// Writes the four bar charts of `report` into `dir` (which must exist):
/// `{position,normal}_by_{expression,identity}.png`, with the methods of [`PLOT_METHODS`]
/// present in the report. Returns the files written (none when no such method is present).
pub fn write_report_plots(dir: &Path, report: &EvalReport) -> Result<Vec<PathBuf>, PlotError> {
    let methods: Vec<&str> = PLOT_METHODS.iter().copied().filter(|m| report.methods.contains_key(*m)).collect();
    if methods.is_empty() {
        return Ok(Vec::new());
    }
    let mut written = Vec::new();
    type Pick = fn(&GroupErrors) -> f64;
    let quantities: [(&str, &str, &str, Pick); 2] = [
        ("position", "position error", "mm", |g| g.position_error_mm),
        ("normal", "normal error", "degrees", |g| g.normal_error_deg),
    ];
    for by in ["expression", "identity"] {
        // Groups in the report's order, then any other key found in a method.
        let mut groups: Vec<String> = if by == "expression" {
            report.expressions.clone()
        } else {
            report.identities.clone()
        };
        for m in &methods {
            let r = &report.methods[*m];
            let map = if by == "expression" { &r.per_expression } else { &r.per_identity };
            for k in map.keys() {
                if !groups.contains(k) {
                    groups.push(k.clone());
                }
            }
        }
        for (file_key, what, unit, pick) in quantities {
            let series: Vec<Series<'_>> = methods
                .iter()
                .map(|m| {
                    let r = &report.methods[*m];
                    let map = if by == "expression" { &r.per_expression } else { &r.per_identity };
                    Series {
                        name: m,
                        values: groups.iter().map(|g| map.get(g).map(pick).unwrap_or(f64::NAN)).collect(),
                    }
                })
                .collect();
            let path = dir.join(format!("{file_key}_by_{by}.png"));
            let title = format!("mean {what} by {by}");
            write_bar_chart(&path, &title, &format!("{what} ({unit})"), by, &groups, &series)?;
            written.push(path);
        }
    }
    Ok(written)
}

/// Viridis control points (0, 1/8, …, 1).
const VIRIDIS: [[f64; 3]; 9] = [
    [68.0, 1.0, 84.0],
    [71.0, 44.0, 122.0],
    [59.0, 81.0, 139.0],
    [44.0, 113.0, 142.0],
    [33.0, 144.0, 141.0],
    [39.0, 173.0, 129.0],
    [92.0, 200.0, 99.0],
    [170.0, 220.0, 50.0],
    [253.0, 231.0, 37.0],
];

/// The viridis colour of `t` in `0 … 1` (clamped; NaN maps to the low end).
pub fn viridis(t: f64) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [0, 1, 2].map(|c| (a[c] + f * (b[c] - a[c])).round().clamp(0.0, 255.0) as u8)
}

/// The `q`-quantile (0 … 1) of the finite values (nearest rank), or `None` when there are none.
fn quantile(values: impl Iterator<Item = f64>, q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let k = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    Some(v[k])
}

/// Tile render size of a heatmap, in pixels.
const HEAT_TILE: usize = 320;
const HEAT_BACKGROUND: [u8; 3] = [255, 255, 255];

/// Writes an error heatmap (Fig. 14) to `path`: per entry of `results` (a method name and its
/// synthesized points, `#V` each, mm) a front-on tile of the synthesized shape with every
/// vertex coloured by its distance to `truth` (`#V` points, mm) through [`viridis`] on the
/// fixed scale `0 … max_mm` (default: the 99th percentile of all the distances), unshaded so
/// that colours read directly off the colour bar at the right. `title` goes on top (e.g.
/// `id016 jawOpen`). All tiles share one view framing every shape. Returns the scale used (mm).
pub fn write_error_heatmap(
    path: &Path,
    title: &str,
    mesh: &Mesh,
    truth: &[[f64; 3]],
    results: &[(&str, Vec<[f64; 3]>)],
    max_mm: Option<f64>,
) -> Result<f64, PlotError> {
    let n = mesh.n_vertices();
    let bad = |what: &str, got: usize| PlotError::Points {
        file: path.to_path_buf(),
        what: what.to_string(),
        got,
        want: n,
    };
    if truth.len() != n {
        return Err(bad("the ground truth", truth.len()));
    }
    for (name, pts) in results {
        if pts.len() != n {
            return Err(bad(name, pts.len()));
        }
    }
    if let Some(&i) = mesh.face_indices.iter().find(|&&i| i as usize >= n) {
        return Err(PlotError::Mesh {
            file: path.to_path_buf(),
            reason: format!("face index {i} out of range ({n} vertices)"),
        });
    }
    let errors: Vec<Vec<f64>> = results
        .iter()
        .map(|(_, pts)| pts.iter().zip(truth).map(|(p, t)| norm(sub(*p, *t))).collect())
        .collect();
    let scale = match max_mm {
        Some(m) if m.is_finite() && m > 0.0 => m,
        _ => quantile(errors.iter().flatten().copied(), 0.99).filter(|m| *m > 0.0).unwrap_or(1.0),
    };
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in results.iter().flat_map(|(_, pts)| pts.iter()).chain(truth) {
        if p.iter().all(|c| c.is_finite()) {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
    }
    if lo[0] > hi[0] {
        (lo, hi) = ([0.0; 3], [0.0; 3]);
    }
    let view = View::framing(HEAT_TILE, lo, hi);
    let triangles = triangulate(mesh);

    const TITLE_H: usize = 16 + 2 * GLYPH_HEIGHT;
    const LABEL_H: usize = GLYPH_HEIGHT + 12;
    const BAR_W: usize = 16;
    let bar_area = 24 + BAR_W + 8 + text_width("000.00 mm", 1) + 12;
    let width = (results.len().max(1) * HEAT_TILE + bar_area).max(text_width(title, 2) + 16);
    let height = TITLE_H + HEAT_TILE + LABEL_H;
    let mut img = new_image(path, width, height)?;
    img.text(title, 8, 8, 2, INK);
    let map = move |v: f64| viridis(v / scale);
    for (t, ((name, pts), err)) in results.iter().zip(&errors).enumerate() {
        let tile = rasterize(pts, &triangles, &view, HEAT_BACKGROUND, &Paint::Scalar { values: err, map: &map });
        let ox = t * HEAT_TILE;
        img.blit(&tile, HEAT_TILE, ox, TITLE_H);
        let label = fit_label(name, HEAT_TILE - 8);
        img.text(
            &label,
            ox + (HEAT_TILE - text_width(&label, 1)) / 2,
            TITLE_H + HEAT_TILE + 6,
            1,
            INK,
        );
    }
    // Colour bar: low at the bottom, ticks at 0, ½ and 1 of the scale.
    let bx = results.len().max(1) * HEAT_TILE + 24;
    let (by0, by1) = (TITLE_H + 16, TITLE_H + HEAT_TILE - 16);
    let bar_h = by1 - by0;
    for y in by0..by1 {
        let c = viridis((by1 - 1 - y) as f64 / (bar_h - 1) as f64);
        img.fill(bx, y, bx + BAR_W, y + 1, c);
    }
    for k in 0..=2 {
        let v = scale * k as f64 / 2.0;
        let y = by1 - 1 - (bar_h - 1) * k / 2;
        img.fill(bx + BAR_W, y, bx + BAR_W + 4, y + 1, INK);
        img.text(&format!("{v:.2} mm"), bx + BAR_W + 8, y.saturating_sub(GLYPH_HEIGHT / 2), 1, INK);
    }
    img.text("error", bx, by0 - GLYPH_HEIGHT - 8, 1, INK);
    write_png(&img, path)?;
    Ok(scale)
}

/// The (identity, expression) pairs worth a heatmap: the first identity × `jawOpen`,
/// `mouthSmile_L`, `browInnerUp` where evaluated, else the first three expressions.
pub fn default_heatmap_pairs(identities: &[String], expressions: &[String]) -> Vec<(String, String)> {
    let Some(id) = identities.first() else { return Vec::new() };
    let preferred: Vec<&String> = ["jawOpen", "mouthSmile_L", "browInnerUp"]
        .iter()
        .filter_map(|p| expressions.iter().find(|e| e == p))
        .collect();
    let chosen: Vec<&String> = if preferred.is_empty() {
        expressions.iter().take(3).collect()
    } else {
        preferred
    };
    chosen.into_iter().map(|e| (id.clone(), e.clone())).collect()
}

/// File name of a heatmap: `heatmap_<identity>_<expression>.png`, characters other than ASCII
/// letters, digits, `-`, `_` and `.` replaced by `_`.
pub fn heatmap_file_name(identity: &str, expression: &str) -> String {
    let clean = |s: &str| {
        s.chars()
            .map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' })
            .collect::<String>()
    };
    format!("heatmap_{}_{}.png", clean(identity), clean(expression))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::report::MethodReport;

    fn decode(path: &Path) -> (usize, usize, Vec<u8>) {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width as usize, info.height as usize, buf)
    }

    fn report() -> EvalReport {
        let mut r = EvalReport {
            expressions: vec!["jawOpen".into(), "mouthSmile_L".into(), "aVeryLongExpressionNameIndeed".into()],
            identities: vec!["id1".into(), "id2".into()],
            ..Default::default()
        };
        for (k, m) in ["global-local", "global"].iter().enumerate() {
            let mut mr = MethodReport::default();
            for (i, e) in r.expressions.iter().enumerate() {
                mr.per_expression.insert(
                    e.clone(),
                    GroupErrors {
                        position_error_mm: 1.0 + i as f64 + k as f64,
                        normal_error_deg: 3.0 * (1 + k) as f64,
                    },
                );
            }
            for id in &r.identities {
                mr.per_identity.insert(
                    id.clone(),
                    GroupErrors {
                        position_error_mm: 0.5 + k as f64,
                        normal_error_deg: 2.0,
                    },
                );
            }
            r.methods.insert(m.to_string(), mr);
        }
        r.methods.insert("ablation-sparse-identity".into(), MethodReport::default());
        r
    }

    #[test]
    fn bar_charts_are_valid_pngs_with_bars() {
        let d = tempfile::tempdir().unwrap();
        let files = write_report_plots(d.path(), &report()).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "position_by_expression.png",
                "normal_by_expression.png",
                "position_by_identity.png",
                "normal_by_identity.png"
            ]
        );
        let groups: Vec<String> = report().expressions;
        let series = [
            Series {
                name: "global-local",
                values: vec![1.0, 2.0, 3.0],
            },
            Series {
                name: "global",
                values: vec![2.0, f64::NAN, 4.0],
            },
        ];
        let p = d.path().join("chart.png");
        let (w, h) = write_bar_chart(&p, "t", "position error (mm)", "expression", &groups, &series).unwrap();
        let (dw, dh, px) = decode(&p);
        assert_eq!((dw, dh), (w, h));
        assert!(w >= 360 && h > 300);
        let colored = |c: [u8; 3]| px.chunks_exact(3).filter(|p| *p == c).count();
        assert!(colored(SERIES[0]) > 100, "global-local bars");
        assert!(colored(SERIES[1]) > 100, "global bars");
        assert_eq!(colored(SERIES[2]), 0, "no third series");
    }

    fn grid(k: usize) -> Mesh {
        Mesh::quad_grid(k)
    }

    #[test]
    fn heatmap_of_zero_error_is_the_low_colour() {
        let d = tempfile::tempdir().unwrap();
        let mesh = grid(4);
        let truth = mesh.points.clone();
        let p = d.path().join("heat.png");
        let results = [
            ("global-local", truth.clone()),
            ("global", truth.iter().map(|q| [q[0], q[1], q[2] + q[0]]).collect()),
        ];
        let scale = write_error_heatmap(&p, "zero", &mesh, &truth, &results[..1], Some(2.0)).unwrap();
        assert_eq!(scale, 2.0);
        let (w, h, px) = decode(&p);
        assert_eq!(h, 16 + 2 * GLYPH_HEIGHT + HEAT_TILE + GLYPH_HEIGHT + 12);
        assert!(w >= HEAT_TILE);
        // The tile's centre lies on the mesh.
        let at = |x: usize, y: usize| [px[(y * w + x) * 3], px[(y * w + x) * 3 + 1], px[(y * w + x) * 3 + 2]];
        let centre_y = 16 + 2 * GLYPH_HEIGHT + HEAT_TILE / 2;
        assert_eq!(at(HEAT_TILE / 2, centre_y), viridis(0.0));
        let low = px.chunks_exact(3).filter(|c| *c == viridis(0.0)).count();
        assert!(low > HEAT_TILE * HEAT_TILE / 2, "{low} low-colour pixels");
        // Two methods: the second's errors grow to 4 mm along x, clamped to the top colour.
        let p2 = d.path().join("heat2.png");
        write_error_heatmap(&p2, "ramp", &mesh, &truth, &results, Some(2.0)).unwrap();
        let (w2, _, px2) = decode(&p2);
        assert!(w2 >= 2 * HEAT_TILE);
        assert!(px2.chunks_exact(3).filter(|c| *c == viridis(1.0)).count() > 1000);
    }

    #[test]
    fn errors_are_returned() {
        let d = tempfile::tempdir().unwrap();
        let missing = d.path().join("no/such/dir");
        assert!(matches!(write_report_plots(&missing, &report()), Err(PlotError::Io { .. })));
        let mesh = grid(2);
        let truth = mesh.points.clone();
        let r = write_error_heatmap(&missing.join("h.png"), "x", &mesh, &truth, &[("global", truth.clone())], None);
        assert!(matches!(r, Err(PlotError::Io { .. })));
        let r = write_error_heatmap(
            &d.path().join("h.png"),
            "x",
            &mesh,
            &truth,
            &[("global", truth[1..].to_vec())],
            None,
        );
        assert!(matches!(r, Err(PlotError::Points { .. })));
        // A report with none of the plotted methods writes nothing.
        assert!(write_report_plots(d.path(), &EvalReport::default()).unwrap().is_empty());
    }

    #[test]
    fn ticks_pairs_and_names() {
        assert_eq!(tick_step(4.3), 1.0);
        assert_eq!(tick_step(0.9), 0.2);
        assert_eq!(tick_label(0.4, 0.2), "0.4");
        assert_eq!(quantile([3.0, 1.0, f64::NAN, 2.0].into_iter(), 0.99), Some(3.0));
        let ex: Vec<String> = ["a", "jawOpen", "b"].iter().map(|s| s.to_string()).collect();
        assert_eq!(
            default_heatmap_pairs(&["i".into()], &ex),
            [("i".to_string(), "jawOpen".to_string())]
        );
        assert_eq!(default_heatmap_pairs(&["i".into()], &ex[..1]).len(), 1);
        assert_eq!(heatmap_file_name("id 1", "a/b"), "heatmap_id_1_a_b.png");
    }
}
