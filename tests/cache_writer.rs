//! Writes blendshape caches and reads every file back with independent readers: the `gltf`
//! crate (and our own glTF reader), the `exr` crate (bit-exact), our OBJ reader, the `png`
//! crate, and SHA-256 over the files against the manifest. Also checks that failed writes leave
//! nothing behind.
//!
//! The caches are written to `$RIGSYNTH_CACHE_TEST_OUT` when it is set (and left there for
//! `tests/python/test_caches.py`, which validates them with usd-core and the Khronos glTF
//! validator), to a temporary folder otherwise:
//!
//! ```text
//! bash tests/tools/setup.sh
//! export RIGSYNTH_CACHE_TEST_OUT=$(mktemp -d)
//! cargo test --release --test cache_writer
//! .venv/bin/python -m pytest tests/python
//! ```
//!
//! The realistic case uses the ICT-FaceKit template at `../shared/data/ict-facekit` (relative
//! to the repository root) and is skipped with a message when it is absent.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use rigsynth::cache::data::CacheData;
use rigsynth::cache::manifest::{read_manifest, verify_cache, Manifest};
use rigsynth::cache::{write_cache, CacheError, CacheFormat, CacheRequest};
use rigsynth::dataset::Units;
use rigsynth::mesh::procrustes::Similarity;
use rigsynth::mesh::triangulate::{triangulate_with, TriangulationRule};
use rigsynth::mesh::{Mesh, Uvs};
use rigsynth::raster::uv::UvRaster;
use rigsynth::synth::local_solve::Energy;
use rigsynth::synth::{Method, Rig, RigShape};
use sha2::{Digest, Sha256};

/// Where caches meant for the Python validators go: `$RIGSYNTH_CACHE_TEST_OUT`, or a
/// temporary folder (removed when the guard drops).
fn out_root() -> (PathBuf, Option<tempfile::TempDir>) {
    match std::env::var_os("RIGSYNTH_CACHE_TEST_OUT") {
        Some(p) if !p.is_empty() => {
            let p = PathBuf::from(p);
            std::fs::create_dir_all(&p).unwrap();
            (p, None)
        }
        _ => {
            let t = tempfile::tempdir().unwrap();
            (t.path().to_path_buf(), Some(t))
        }
    }
}

/// An `n × n` vertex grid of quads in mm, a dome in z, with UVs in two islands (a seam down
/// the middle column: those vertices have two UVs each) when `uvs`.
fn grid_mesh(n: usize, uvs: bool) -> Mesh {
    let mut points = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (x, y) = (i as f64 * 10.0 - 50.0, j as f64 * 10.0 - 50.0);
            points.push([x, y, 30.0 - (x * x + y * y) / 200.0]);
        }
    }
    let mut quads = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let v = |i: usize, j: usize| (j * n + i) as u32;
            quads.push([v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)]);
        }
    }
    let mut mesh = Mesh::from_polygons(points, &quads);
    if uvs {
        // Left island: u in [0, 0.45]; right island: u in [0.55, 1]; the middle column is on both.
        let mid = (n - 1) / 2;
        let mut coords = Vec::new();
        let mut left = vec![u32::MAX; n * n];
        let mut right = vec![u32::MAX; n * n];
        for j in 0..n {
            for i in 0..n {
                let v = (j as f64) / (n - 1) as f64 * 0.9 + 0.05;
                if i <= mid {
                    left[j * n + i] = coords.len() as u32;
                    coords.push([i as f64 / mid as f64 * 0.45, v]);
                }
                if i >= mid {
                    right[j * n + i] = coords.len() as u32;
                    coords.push([0.55 + (i - mid) as f64 / (n - 1 - mid) as f64 * 0.45, v]);
                }
            }
        }
        let mut corner_indices = Vec::new();
        for (q, quad) in quads.iter().enumerate() {
            let on_left = q % (n - 1) < mid;
            for &v in quad {
                corner_indices.push(if on_left { left[v as usize] } else { right[v as usize] });
            }
        }
        mesh.uvs = Some(Uvs { coords, corner_indices });
    }
    mesh
}

fn shape(name: &str, points: Vec<[f64; 3]>) -> RigShape {
    RigShape {
        name: name.to_string(),
        points,
        solves: vec![(
            "local".to_string(),
            Energy {
                position: 1.5,
                overlap: 0.25,
                consistency: 0.0,
                prior: 0.125,
                total: 1.875,
            },
            7,
        )],
        fold_guard_triangles: 0,
    }
}

fn rig_from(neutral: Mesh, shapes: Vec<RigShape>) -> Rig {
    let mut seconds = std::collections::BTreeMap::new();
    seconds.insert("total".to_string(), 0.5);
    Rig {
        quality: Default::default(),
        method: Method::GLOBAL_LOCAL,
        neutral,
        shapes,
        alignment: Similarity::identity(),
        alignment_rms_mm: 0.1,
        global_fit_rms_mm: 0.2,
        seconds,
    }
}

/// Shapes that cover the interesting cases: sparse and dense motion, an unmoved shape, a
/// uniform translation, names that need sanitizing or collide once sanitized, non-ASCII.
fn grid_rig(n: usize, uvs: bool) -> Rig {
    let mesh = grid_mesh(n, uvs);
    let p = mesh.points.clone();
    let moved = |f: &dyn Fn(usize, [f64; 3]) -> [f64; 3]| p.iter().enumerate().map(|(i, &q)| f(i, q)).collect::<Vec<_>>();
    let mut jaw = shape(
        "jawOpen",
        moved(&|_, q| {
            if q[1] < 0.0 {
                [q[0], q[1] - 0.3 * (-q[1]), q[2] + 0.05 * q[1]]
            } else {
                q
            }
        }),
    );
    jaw.fold_guard_triangles = 3;
    let shapes = vec![
        jaw,
        shape(
            "mouthSmile L",
            moved(&|i, q| if i % 7 == 0 { [q[0] + 1.25, q[1] + 0.5, q[2]] } else { q }),
        ),
        shape("mouthSmile_L", moved(&|_, q| [q[0] * 1.01, q[1], q[2] + 0.001 * q[0]])),
        shape("nothing", p.clone()),
        shape("translate", moved(&|_, q| [q[0] + 1.0, q[1] + 2.0, q[2] + 3.0])),
        shape("3 sourire/é.v2", moved(&|i, q| if i == 0 { [q[0], q[1], q[2] + 4.0] } else { q })),
    ];
    rig_from(mesh, shapes)
}

/// The ICT-FaceKit template and its first `count` expression deltas (cm), if present.
fn ict_rig(count: usize) -> Option<Rig> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ict-facekit");
    let template = root.join("template.obj");
    let deltas = root.join("expression_deltas_skin_f32.bin");
    let meta = root.join("meta.json");
    if !template.exists() || !deltas.exists() || !meta.exists() {
        eprintln!(
            "SKIP: ICT-FaceKit data not found at {} — the realistic cache test is skipped",
            root.display()
        );
        return None;
    }
    let mesh = rigsynth::mesh::io::read_mesh(&template).unwrap();
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta).unwrap()).unwrap();
    let names: Vec<String> = meta["expression_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let bytes = std::fs::read(&deltas).unwrap();
    let nv = mesh.n_vertices();
    assert_eq!(
        bytes.len(),
        names.len() * nv * 3 * 4,
        "expression_deltas_skin_f32.bin is [53, 11248, 3] f32"
    );
    let f = |i: usize| f32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().unwrap()) as f64;
    let shapes = (0..count.min(names.len()))
        .map(|e| {
            let points = (0..nv).map(|v| {
                let o = (e * nv + v) * 3;
                let p = mesh.points[v];
                [p[0] + f(o), p[1] + f(o + 1), p[2] + f(o + 2)]
            });
            shape(&names[e], points.collect())
        })
        .collect();
    Some(rig_from(mesh, shapes))
}

fn all_formats() -> BTreeSet<CacheFormat> {
    CacheFormat::ALL.into_iter().collect()
}

// ---------------------------------------------------------------------------------------------
// Read-back checks.

fn sha256(path: &Path) -> String {
    hex::encode(Sha256::digest(std::fs::read(path).unwrap()))
}

/// Every file is listed with its size and hash; nothing else is in the folder.
fn check_manifest(dir: &Path, rig: &Rig, req: &CacheRequest) -> Manifest {
    let m = verify_cache(dir).unwrap();
    assert_eq!(m.format, "rigsynth.cache/1");
    assert_eq!(m.name, req.name);
    assert_eq!(m.units, req.units.as_str());
    assert_eq!(m.method, "global-local");
    assert_eq!(m.vertices, rig.neutral.n_vertices());
    let names: Vec<&str> = m.expressions.iter().map(|e| e.name.as_str()).collect();
    let want: Vec<&str> = rig.shapes.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, want, "expression names in model order, unchanged");
    for out in &m.outputs {
        let p = dir.join(&out.path);
        assert_eq!(sha256(&p), out.sha256, "{}", out.path);
        assert_eq!(std::fs::metadata(&p).unwrap().len(), out.bytes, "{}", out.path);
    }
    let mut on_disk = BTreeSet::new();
    for e in walk(dir) {
        on_disk.insert(e.strip_prefix(dir).unwrap().to_string_lossy().replace('\\', "/"));
    }
    let mut listed: BTreeSet<String> = m.outputs.iter().map(|o| o.path.clone()).collect();
    listed.insert("manifest.json".into());
    assert_eq!(on_disk, listed);
    assert_eq!(m.diagnostics.solves.len(), rig.shapes.len());
    let guarded: std::collections::BTreeMap<String, usize> = rig
        .shapes
        .iter()
        .filter(|s| s.fold_guard_triangles > 0)
        .map(|s| (s.name.clone(), s.fold_guard_triangles))
        .collect();
    assert_eq!(m.diagnostics.fold_guard, guarded, "the fold guard's counts are in the manifest");
    assert!(m.seconds.contains_key("synth.total") && m.seconds.contains_key("cache.total"));
    // Same through serde_json::Value, as an outside reader sees it.
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(v["format"], "rigsynth.cache/1");
    assert!(v["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .all(|o| o["sha256"].as_str().unwrap().len() == 64));
    m
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// The JSON chunk of a GLB, or the whole `.gltf`.
fn gltf_json(path: &Path) -> serde_json::Value {
    let bytes = std::fs::read(path).unwrap();
    if bytes.starts_with(b"glTF") {
        assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
        assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, bytes.len());
        assert_eq!(bytes.len() % 4, 0);
        let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(&bytes[16..20], b"JSON");
        let chunk = &bytes[20..20 + len];
        let bin_header = &bytes[20 + len..28 + len];
        assert_eq!(&bin_header[4..8], b"BIN\0");
        serde_json::from_slice(chunk).unwrap()
    } else {
        serde_json::from_slice(&bytes).unwrap()
    }
}

fn close32(a: f32, b: f32) -> bool {
    (a - b).abs() <= 2.0 * f32::EPSILON * a.abs().max(b.abs()).max(1e-30)
}

/// glTF read-back with the `gltf` crate: names, one name per target, every delta, positions,
/// normals, UVs, triangulation and the source-vertex map.
fn check_gltf(path: &Path, rig: &Rig, units: Units) {
    let mpu = units.to_mm() / 1000.0;
    let json = gltf_json(path);
    let names: Vec<String> = rig.shapes.iter().map(|s| s.name.clone()).collect();
    let mesh_json = &json["meshes"][0];
    let target_names: Vec<String> = serde_json::from_value(mesh_json["extras"]["targetNames"].clone()).unwrap();
    assert_eq!(target_names, names, "mesh.extras.targetNames in model order");
    let prim_names: Vec<String> = serde_json::from_value(mesh_json["primitives"][0]["extras"]["targetNames"].clone()).unwrap();
    assert_eq!(prim_names, names);
    assert_eq!(mesh_json["weights"].as_array().unwrap().len(), names.len());
    assert!(mesh_json["weights"].as_array().unwrap().iter().all(|w| w.as_f64() == Some(0.0)));

    let (doc, buffers, _) = gltf::import(path).unwrap();
    let gmesh = doc.meshes().next().unwrap();
    let prim = gmesh.primitives().next().unwrap();
    assert_eq!(prim.mode(), gltf::mesh::Mode::Triangles);
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    let n = positions.len();
    let source_index = mesh_json["primitives"][0]["extras"]["sourceVertexAccessor"].as_u64().unwrap() as usize;
    let source_acc = doc.accessors().nth(source_index).unwrap();
    let source: Vec<usize> = gltf::accessor::Iter::<u32>::new(source_acc, |b| Some(&buffers[b.index()][..]))
        .unwrap()
        .map(|v| v as usize)
        .collect();
    assert_eq!(source.len(), n);
    let neutral = &rig.neutral;
    for g in 0..n {
        let want = neutral.points[source[g]].map(|c| (c * mpu) as f32);
        assert_eq!(positions[g], want, "POSITION of glTF vertex {g}");
        let len = normals[g].iter().map(|c| c * c).sum::<f32>().sqrt();
        assert!((len - 1.0).abs() < 1e-5, "unit NORMAL");
    }
    // Triangles: the fan triangulation, corner by corner, with the corners' UVs.
    let indices: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    let tris = triangulate_with(neutral, TriangulationRule::Fan);
    assert_eq!(indices.len(), 3 * tris.len());
    let uvs: Option<Vec<[f32; 2]>> = reader.read_tex_coords(0).map(|t| t.into_f32().collect());
    assert_eq!(uvs.is_some(), neutral.uvs.is_some(), "TEXCOORD_0 exactly when the template has UVs");
    for (t, tri) in tris.iter().enumerate() {
        for k in 0..3 {
            let g = indices[3 * t + k] as usize;
            assert_eq!(source[g], tri.vertices[k] as usize, "triangle {t} corner {k}");
            if let (Some(uvs), Some(src)) = (&uvs, &neutral.uvs) {
                let c = src.coords[src.corner_indices[tri.corners[k] as usize] as usize];
                assert_eq!(uvs[g], [c[0] as f32, (1.0 - c[1]) as f32], "glTF v = 1 − v");
            }
        }
    }
    if neutral.uvs.is_some() {
        let unique: BTreeSet<(u32, u32)> = tris
            .iter()
            .flat_map(|t| (0..3).map(move |k| (t.vertices[k], t.corners[k])))
            .map(|(v, c)| (v, neutral.uvs.as_ref().unwrap().corner_indices[c as usize]))
            .collect();
        assert_eq!(n, unique.len(), "one glTF vertex per unique (vertex, uv) pair");
    }
    // Morph targets: one per name, every delta as written.
    let targets: Vec<_> = reader.read_morph_targets().collect();
    assert_eq!(targets.len(), names.len(), "one target per name");
    for (s, (dp, dn, _)) in targets.into_iter().enumerate() {
        let dp: Vec<[f32; 3]> = dp.unwrap().collect();
        let dn: Vec<[f32; 3]> = dn.unwrap().collect();
        assert_eq!((dp.len(), dn.len()), (n, n));
        for g in 0..n {
            let v = source[g];
            let want = [0, 1, 2].map(|k| ((rig.shapes[s].points[v][k] - neutral.points[v][k]) * mpu) as f32);
            for k in 0..3 {
                assert!(
                    close32(dp[g][k], want[k]),
                    "target {s} ({}) vertex {v}: {:?} vs {:?}",
                    names[s],
                    dp[g],
                    want
                );
            }
            let moved = [0, 1, 2].map(|k| normals[g][k] + dn[g][k]);
            let len = moved.iter().map(|c| c * c).sum::<f32>().sqrt();
            assert!((len - 1.0).abs() < 1e-4, "morphed normal is unit: {len}");
        }
    }
    // Our own reader sees the same mesh (UVs flipped back).
    let ours = rigsynth::mesh::io::gltf::read_gltf(path).unwrap();
    assert_eq!(ours.n_vertices(), n);
    assert_eq!(ours.n_faces(), tris.len());
    if let (Some(ou), Some(src)) = (&ours.uvs, &neutral.uvs) {
        let g = indices[0] as usize;
        let c = src.coords[src.corner_indices[tris[0].corners[0] as usize] as usize];
        let back = ou.coords[ou.corner_indices[0] as usize];
        assert!(
            (back[0] - c[0]).abs() < 1e-6 && (back[1] - c[1]).abs() < 1e-6,
            "uv {back:?} vs {c:?} (vertex {g})"
        );
    }
}

/// EXR VAT and UV maps read back bit-exact.
fn check_exr(dir: &Path, m: &Manifest, rig: &Rig, units: Units, uv_size: usize) {
    use exr::prelude::{read, ReadChannels, ReadLayers};
    let exr_info = m.exr.as_ref().unwrap();
    let vat = &exr_info.vat;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(dir.join(&vat.file))
        .unwrap();
    let layer = &image.layer_data;
    assert_eq!((layer.size.width(), layer.size.height()), (vat.width, vat.height));
    let nv = rig.neutral.n_vertices();
    assert_eq!(vat.width, nv.min(4096));
    assert_eq!(vat.rows_per_expression, nv.div_ceil(vat.width));
    assert_eq!(vat.height, vat.rows_per_expression * rig.shapes.len());
    let channel = |name: &str| -> Vec<f32> {
        let c = layer
            .channel_data
            .list
            .iter()
            .find(|c| c.name.to_string() == name)
            .unwrap_or_else(|| panic!("channel {name}"));
        match &c.sample_data {
            exr::prelude::FlatSamples::F32(v) => v.clone(),
            other => panic!("channel {name} is not f32: {other:?}"),
        }
    };
    let (r, g, b) = (channel("R"), channel("G"), channel("B"));
    let (nr, ng, nb) = (channel("normal.R"), channel("normal.G"), channel("normal.B"));
    let data = CacheData::new(rig, units).unwrap();
    let mut filled = vec![false; r.len()];
    for s in 0..rig.shapes.len() {
        for v in 0..nv {
            let i = (s * vat.rows_per_expression + v / vat.width) * vat.width + v % vat.width;
            let want = [0, 1, 2].map(|k| (rig.shapes[s].points[v][k] - rig.neutral.points[v][k]) as f32);
            assert_eq!(
                [r[i].to_bits(), g[i].to_bits(), b[i].to_bits()],
                want.map(f32::to_bits),
                "VAT shape {s} vertex {v}"
            );
            let wn = data.normal_delta_f32(s, v);
            assert_eq!(
                [nr[i].to_bits(), ng[i].to_bits(), nb[i].to_bits()],
                wn.map(f32::to_bits),
                "VAT normal shape {s} vertex {v}"
            );
            filled[i] = true;
        }
    }
    for (i, f) in filled.iter().enumerate() {
        if !f {
            assert_eq!([r[i], g[i], b[i]], [0.0; 3], "padding pixel {i} is zero");
        }
    }

    match (&exr_info.uv_maps, rig.neutral.uvs.is_some()) {
        (None, false) => assert!(!dir.join(format!("{}.uvmaps.exr", m.name)).exists()),
        (Some(uvm), true) => {
            assert_eq!(uvm.tile_size, uv_size);
            let image = read()
                .no_deep_data()
                .largest_resolution_level()
                .all_channels()
                .first_valid_layer()
                .all_attributes()
                .from_file(dir.join(&uvm.file))
                .unwrap();
            let layer = &image.layer_data;
            assert_eq!((layer.size.width(), layer.size.height()), (uv_size, uv_size * rig.shapes.len()));
            let get = |name: &str| -> Vec<f32> {
                match &layer
                    .channel_data
                    .list
                    .iter()
                    .find(|c| c.name.to_string() == name)
                    .unwrap()
                    .sample_data
                {
                    exr::prelude::FlatSamples::F32(v) => v.clone(),
                    _ => panic!("not f32"),
                }
            };
            let (r, g, b, a) = (get("R"), get("G"), get("B"), get("A"));
            let raster = UvRaster::new(&rig.neutral, uv_size).unwrap();
            let cov = raster.coverage();
            assert!(cov.contains(&1.0), "some texels are covered");
            let tile = uv_size * uv_size;
            for s in 0..rig.shapes.len() {
                let want = raster.rasterize(|v| data.delta(s, v));
                for i in 0..tile {
                    let j = s * tile + i;
                    assert_eq!(
                        [r[j].to_bits(), g[j].to_bits(), b[j].to_bits()],
                        want[i].map(f32::to_bits),
                        "UV map shape {s} texel {i}"
                    );
                    assert_eq!(a[j], cov[i]);
                }
                if rig.shapes[s].name == "translate" {
                    for i in (0..tile).filter(|&i| cov[i] == 1.0) {
                        let p = [r[s * tile + i], g[s * tile + i], b[s * tile + i]];
                        assert!(
                            (p[0] - 1.0).abs() < 1e-5 && (p[1] - 2.0).abs() < 1e-5 && (p[2] - 3.0).abs() < 1e-5,
                            "{p:?}"
                        );
                    }
                }
            }
        }
        (got, uvs) => panic!("uv maps {got:?} but template UVs: {uvs}"),
    }
}

fn check_objs(dir: &Path, m: &Manifest, rig: &Rig) {
    for (e, s) in m.expressions.iter().zip(&rig.shapes) {
        let obj = e.obj.as_ref().expect("OBJ listed");
        let mesh = rigsynth::mesh::io::read_mesh(&dir.join(obj)).unwrap();
        assert_eq!(mesh.points, s.points, "{obj}");
        assert!(mesh.same_topology(&rig.neutral));
    }
}

fn check_preview(dir: &Path, m: &Manifest, rig: &Rig) {
    let p = m.preview.as_ref().unwrap();
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(dir.join("preview.png")).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width as usize, info.height as usize), (p.width, p.height));
    assert_eq!(p.labels.len(), rig.shapes.len() + 1);
    // Every tile has shaded (non-background) pixels at its centre region.
    let rows = p.labels.len().div_ceil(p.columns);
    let tile_h = p.height / rows;
    for t in 0..p.labels.len() {
        let (ox, oy) = ((t % p.columns) * p.tile, (t / p.columns) * tile_h);
        let lit = (0..p.tile).flat_map(|y| (0..p.tile).map(move |x| (x, y))).any(|(x, y)| {
            let i = ((oy + y) * p.width + ox + x) * 3;
            buf[i..i + 3] != [38, 40, 44]
        });
        assert!(lit, "tile {t} ({}) shows the mesh", p.labels[t]);
    }
}

fn check_usda_text(dir: &Path, m: &Manifest) {
    let text = std::fs::read_to_string(dir.join(format!("{}.usda", m.name))).unwrap();
    assert!(text.starts_with("#usda 1.0"));
    let usd = m.usd.as_ref().unwrap();
    assert!(text.contains(&format!("defaultPrim = \"{}\"", &usd.root[1..])));
    assert!(text.contains("upAxis = \"Y\""));
    let names: BTreeSet<&String> = usd.blend_shapes.iter().collect();
    assert_eq!(names.len(), m.expressions.len(), "USD names are unique");
    for (e, n) in m.expressions.iter().zip(&usd.blend_shapes) {
        assert_eq!(&e.usd_name, n);
        assert!(n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') && !n.starts_with(|c: char| c.is_ascii_digit()));
        assert!(text.contains(&format!("def BlendShape \"{n}\"")));
    }
}

/// Writes a cache and runs every read-back check on it.
fn write_and_check(out: &Path, rig: &Rig, req: &CacheRequest) -> Manifest {
    let result = write_cache(out, rig, req).unwrap();
    let dir = out.join(&req.name);
    assert_eq!(result.dir, dir);
    let m = check_manifest(&dir, rig, req);
    let mut returned = result.manifest.clone();
    if let Some(g) = returned.gltf.as_mut() {
        assert_eq!(g.source_vertex.len(), g.vertices);
        g.source_vertex.clear(); // not stored in the manifest (it is in the glTF file)
    }
    assert_eq!(m, returned, "the manifest on disk is the one returned");
    let has = |f: &str| req.formats.contains(&CacheFormat::parse(f).unwrap());
    if has("glb") {
        check_gltf(&dir.join(format!("{}.glb", req.name)), rig, req.units);
    }
    if has("gltf") {
        check_gltf(&dir.join(format!("{}.gltf", req.name)), rig, req.units);
    }
    if has("exr") {
        check_exr(&dir, &m, rig, req.units, req.uv_map_size);
    }
    if has("obj") {
        check_objs(&dir, &m, rig);
    }
    if has("preview") {
        check_preview(&dir, &m, rig);
    }
    if has("usda") {
        check_usda_text(&dir, &m);
    }
    no_temporaries(out);
    m
}

fn no_temporaries(out: &Path) {
    for e in std::fs::read_dir(out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            !(name.starts_with('.') && (name.contains(".tmp-") || name.contains(".old-"))),
            "leftover {name}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Tests.

#[test]
fn grid_cache_with_uvs_round_trips() {
    let (out, _guard) = out_root();
    let rig = grid_rig(11, true);
    let mut req = CacheRequest::new("grid");
    req.formats = all_formats();
    req.model_id = Some("test-model".into());
    req.model_hash = Some("0".repeat(64));
    req.extra = serde_json::json!({"registration": {"rms_mm": 0.42}, "note": "grid"});
    req.uv_map_size = 64;
    let m = write_and_check(&out, &rig, &req);
    assert_eq!(m.registration, Some(serde_json::json!({"rms_mm": 0.42})));
    let g = m.gltf.as_ref().unwrap();
    assert!(
        g.vertices > rig.neutral.n_vertices(),
        "split at the UV seam: {} glTF vertices",
        g.vertices
    );
    assert!(g.sparse_attributes > 0, "few-vertex shapes are sparse");
    assert!(m.usd.as_ref().unwrap().sparse_shapes > 0);
    let usd_names = &m.usd.as_ref().unwrap().blend_shapes;
    assert_eq!(
        usd_names,
        &[
            "jawOpen",
            "mouthSmile_L",
            "mouthSmile_L_2",
            "nothing",
            "translate",
            "_3_sourire___v2"
        ]
    );
    // OBJ names are file-system safe.
    assert_eq!(m.expressions[5].obj.as_deref(), Some("shapes/3 sourire_é.v2.obj"));
    // Files are listed format by format in registry order, and every step is timed.
    let mut kinds: Vec<&str> = m.outputs.iter().map(|o| o.kind.as_str()).collect();
    kinds.dedup();
    assert_eq!(
        kinds,
        [
            "glb",
            "gltf",
            "gltf-bin",
            "usda",
            "usdc",
            "vat-exr",
            "uvmaps-exr",
            "obj",
            "preview",
            "usdz"
        ]
    );
    let steps: Vec<&str> = m.seconds.keys().filter_map(|k| k.strip_prefix("cache.")).collect();
    assert_eq!(
        steps,
        [
            "glb",
            "gltf",
            "hash",
            "obj",
            "preview",
            "total",
            "usda",
            "usdc",
            "usdz",
            "uvmaps_exr",
            "vat_exr"
        ]
    );
}

#[test]
fn grid_cache_without_uvs_in_metres_round_trips() {
    let (out, _guard) = out_root();
    let mut rig = grid_rig(6, false);
    for s in std::iter::once(&mut rig.neutral.points).chain(rig.shapes.iter_mut().map(|s| &mut s.points)) {
        for p in s.iter_mut() {
            *p = p.map(|c| c / 1000.0);
        }
    }
    let mut req = CacheRequest::new("grid nouv m-é");
    req.formats = all_formats();
    req.units = Units::M;
    let m = write_and_check(&out, &rig, &req);
    assert!(m.exr.as_ref().unwrap().uv_maps.is_none());
    assert_eq!(m.meters_per_unit, 1.0);
}

#[test]
fn ict_cache_round_trips() {
    let Some(rig) = ict_rig(53) else { return };
    assert!(rig.shapes.len() >= 24);
    let (out, _guard) = out_root();
    let mut req = CacheRequest::new("ict");
    req.formats = CacheFormat::parse_list("default,obj,usdc,usdz").unwrap();
    req.units = Units::Cm;
    req.input_file = Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ict-facekit/template.obj"));
    let m = write_and_check(&out, &rig, &req);
    let input = m.input.as_ref().unwrap();
    assert_eq!(input.file, "template.obj");
    assert_eq!(input.sha256, sha256(req.input_file.as_ref().unwrap()));
    assert_eq!(m.vertices, 11248);
    assert_eq!(m.faces, 11144);
    assert!(m.has_uvs);
}

#[test]
fn default_formats_and_names() {
    let req = CacheRequest::new("x");
    assert_eq!(req.formats, CacheFormat::default_set());
    assert_eq!(req.units, Units::Mm);
    let set = CacheFormat::parse_list("glb,gltf,usda,exr,obj").unwrap();
    assert_eq!(set.len(), 5);
    assert!(CacheFormat::parse_list("glb,stl").is_err());
}

#[test]
fn failed_writes_leave_nothing_behind() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path();
    let rig = grid_rig(5, true);
    let listing = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };

    // Bad names are refused before anything is written.
    for bad in ["", ".hidden", "a/b", "..", "x\0y"] {
        let r = write_cache(out, &rig, &CacheRequest::new(bad));
        assert!(matches!(r, Err(CacheError::InvalidName { .. })), "{bad:?}: {r:?}");
    }
    // Bad rigs are refused.
    let mut short = rig.clone();
    short.shapes[2].points.pop();
    assert!(matches!(
        write_cache(out, &short, &CacheRequest::new("a")),
        Err(CacheError::Data(_))
    ));
    let mut nan = rig.clone();
    nan.shapes[1].points[3][1] = f64::NAN;
    let e = write_cache(out, &nan, &CacheRequest::new("a")).unwrap_err();
    assert!(e.to_string().contains("mouthSmile L"), "the error names the shape: {e}");
    let mut none = rig.clone();
    none.shapes.clear();
    assert!(write_cache(out, &none, &CacheRequest::new("a")).is_err());
    let mut broken = rig.clone();
    broken.neutral.face_indices[0] = 1000;
    assert!(write_cache(out, &broken, &CacheRequest::new("a")).is_err());
    assert!(listing(out).is_empty(), "{:?}", listing(out));

    // A failure after every format was written (the input file cannot be hashed) removes the
    // temporary folder.
    let mut req = CacheRequest::new("rig");
    req.formats = all_formats();
    req.input_file = Some(out.join("missing-scan.obj"));
    let e = write_cache(out, &rig, &req).unwrap_err();
    assert!(e.to_string().contains("missing-scan.obj"), "the error names the file: {e}");
    assert!(listing(out).is_empty(), "{:?}", listing(out));

    // A bad UV map size fails in the EXR writer, after glTF and USD were written.
    let mut req = CacheRequest::new("rig");
    req.uv_map_size = 0;
    let e = write_cache(out, &rig, &req).unwrap_err();
    assert!(e.to_string().contains("rig.uvmaps.exr"), "{e}");
    assert!(listing(out).is_empty(), "{:?}", listing(out));

    // An existing cache survives a failed rewrite unchanged …
    let good = write_cache(out, &rig, &CacheRequest::new("rig")).unwrap();
    let before = read_manifest(&good.dir.join("manifest.json")).unwrap();
    let mut req = CacheRequest::new("rig");
    req.input_file = Some(out.join("missing-scan.obj"));
    assert!(write_cache(out, &rig, &req).is_err());
    assert_eq!(verify_cache(&good.dir).unwrap(), before);
    assert_eq!(listing(out), ["rig"]);

    // … and is replaced whole by a successful one (no leftovers, old files gone).
    let mut other = grid_rig(5, true);
    other.shapes.truncate(2);
    let mut req = CacheRequest::new("rig");
    req.formats = CacheFormat::parse_list("usda").unwrap();
    let new = write_cache(out, &other, &req).unwrap();
    let after = verify_cache(&new.dir).unwrap();
    assert_eq!(after.expressions.len(), 2);
    assert!(!new.dir.join("rig.glb").exists());
    assert_eq!(listing(out), ["rig"]);
    assert_eq!(listing(&new.dir), ["manifest.json", "rig.usda"]);

    // The output folder must be a folder.
    let file = out.join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    assert!(matches!(
        write_cache(&file, &rig, &CacheRequest::new("r")),
        Err(CacheError::Io { .. })
    ));
}

#[test]
fn truncated_or_corrupted_files_are_rejected_by_readers() {
    let tmp = tempfile::tempdir().unwrap();
    let rig = grid_rig(6, true);
    let mut req = CacheRequest::new("t");
    req.formats = CacheFormat::parse_list("glb").unwrap();
    let out = write_cache(tmp.path(), &rig, &req).unwrap();
    let glb = std::fs::read(out.dir.join("t.glb")).unwrap();
    for cut in [0, 11, 12, 20, glb.len() / 3, glb.len() / 2, glb.len() - 4, glb.len() - 1] {
        let r = rigsynth::mesh::io::gltf::parse_gltf(&glb[..cut], None, Path::new("cut.glb"));
        assert!(r.is_err(), "a GLB cut at {cut} of {} bytes must be rejected", glb.len());
    }
    // A file whose bytes changed no longer matches its manifest.
    let mut bad = glb.clone();
    let last = bad.len() - 1;
    bad[last] ^= 1;
    std::fs::write(out.dir.join("t.glb"), &bad).unwrap();
    assert!(verify_cache(&out.dir).is_err());
}

#[test]
fn usdz_alone_packages_the_same_crate_file_as_usdc_writes() {
    // Without usdc the package's layer is built in memory: it must be the very bytes the usdc
    // format writes (the crate writer is deterministic), with the preview after it.
    let tmp = tempfile::tempdir().unwrap();
    let rig = grid_rig(6, true);
    let mut both = CacheRequest::new("both");
    both.formats = CacheFormat::parse_list("usdc,preview").unwrap();
    write_cache(tmp.path(), &rig, &both).unwrap();
    let mut alone = CacheRequest::new("both");
    alone.formats = CacheFormat::parse_list("usdz,preview").unwrap();
    let other = tmp.path().join("other");
    write_cache(&other, &rig, &alone).unwrap();
    let usdc = std::fs::read(tmp.path().join("both/both.usdc")).unwrap();
    assert_eq!(&usdc[..8], b"PXR-USDC");
    let usdz = std::fs::read(other.join("both/both.usdz")).unwrap();
    // The first local header: "PK\3\4", name length at 26, extra length at 28, data after.
    assert_eq!(&usdz[..4], b"PK\x03\x04");
    let name_len = u16::from_le_bytes([usdz[26], usdz[27]]) as usize;
    let extra_len = u16::from_le_bytes([usdz[28], usdz[29]]) as usize;
    assert_eq!(&usdz[30..30 + name_len], b"both.usdc");
    let start = 30 + name_len + extra_len;
    assert_eq!(start % 64, 0, "the layer's data is 64-byte aligned");
    assert_eq!(&usdz[start..start + usdc.len()], &usdc[..], "the packaged layer is the usdc");
    let png = std::fs::read(other.join("both/preview.png")).unwrap();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(&usdz[..])).unwrap();
    assert_eq!(zip.len(), 2, "the usdc and the preview");
    let mut packaged = Vec::new();
    std::io::Read::read_to_end(&mut zip.by_name("preview.png").unwrap(), &mut packaged).unwrap();
    assert_eq!(packaged, png, "the preview is packaged");
}
