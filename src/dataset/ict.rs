//! A realistic dataset assembled from the ICT-FaceKit skin model (MIT), when its files are
//! present (`../shared/data/ict-facekit` in this repository's layout): random identities from its
//! 100 PCA identity modes, and *identity-specific* expressions of our own devising.
//!
//! ICT-FaceKit's expression deltas are the same for every identity, so they alone carry no
//! identity-specific expression. Identity `i`'s version of expression `e` is built as
//!
//! `δ_{i,e}(v) = s_i(v) · J_i(v) · δ_e(v) + κ_i · b(‖δ_e(v)‖) · n_i(v)`,
//! `b(m) = 10 mm · (m/10 mm)² / (1 + (m/10 mm)²)`
//!
//! * `J_i(v)`: the local deformation gradient from the generic neutral to identity `i`'s neutral
//!   (least squares over the vertex's two-ring), its stretches clamped to [1/1.5, 1.5] — the
//!   expression follows the person's anatomy. (A one-ring gradient with free stretch, as first
//!   written, amplified the motion of the thin inner lips up to 5×: jawOpen moved a lip vertex
//!   82 mm for one identity and 4 mm for another.);
//! * `s_i(v) = 1 + Σ_r a_{i,r} φ_r(v)`: regional expressiveness (mouth, eyes, brows; smooth
//!   masks around the Multi-PIE landmarks) whose amplitudes `a_{i,r} = 0.3 tanh(w_{i,r})` are tied
//!   to the identity's own shape coefficients, so they are predictable from the neutral;
//! * a bulge along the identity's normal `n_i` growing with the square of the motion and
//!   saturating at 10 mm · κ_i (≤ 1.5 mm; unbounded, as first written, a 40 mm jaw motion
//!   bulged 24 mm), with `κ_i = 0.15 tanh(w_{i,3})` — non-linear in the motion, and
//!   identity-dependent.
//!
//! Units: the files are in cm; the dataset is in mm.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::dataset::ict_laws::{mechanics, mechanics_shape, tissue_shape, tissue_thickness, IctLaw, IdentityShape};
use crate::dataset::{Dataset, Units};
use crate::mesh::adjacency::vertex_adjacency;
use crate::mesh::io::read_mesh;
use crate::mesh::normals::vertex_normals_for;

/// The expressions used by default (ARKit names from ICT's `meta.json`), the paper's 24 in count.
pub const DEFAULT_EXPRESSIONS: [&str; 23] = [
    "jawOpen",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthPucker",
    "mouthFunnel",
    "browInnerUp_L",
    "browInnerUp_R",
    "browDown_L",
    "browDown_R",
    "eyeBlink_L",
    "eyeBlink_R",
    "cheekPuff_L",
    "cheekPuff_R",
    "noseSneer_L",
    "noseSneer_R",
    "mouthFrown_L",
    "mouthFrown_R",
    "mouthStretch_L",
    "mouthStretch_R",
    "jawLeft",
    "jawRight",
    "browOuterUp_L",
    "eyeSquint_R",
];

/// Errors of assembling the ICT dataset.
#[derive(Debug, thiserror::Error)]
pub enum IctError {
    /// A file of the ICT-FaceKit folder could not be read: its path and the I/O error.
    #[error("{0}: cannot read: {1}")]
    Io(PathBuf, std::io::Error),
    /// A file has unexpected content (a binary array of the wrong size, `meta.json` not JSON or
    /// without 68 landmarks and 53 expressions, an unknown expression asked for): the path and
    /// what is wrong.
    #[error("{0}: {1}")]
    Invalid(PathBuf, String),
    /// The template mesh `template.obj` could not be read.
    #[error("{0}")]
    Mesh(#[from] crate::mesh::MeshError),
}

/// The default location relative to the repository root.
pub fn default_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/ict-facekit")
}

/// True when the ICT files are present in `dir`.
pub fn available(dir: &Path) -> bool {
    [
        "template.obj",
        "meta.json",
        "identity_modes_skin_f32.bin",
        "expression_deltas_skin_f32.bin",
    ]
    .iter()
    .all(|f| dir.join(f).is_file())
}

fn read_f32(path: &Path, count: usize) -> Result<Vec<f32>, IctError> {
    let bytes = std::fs::read(path).map_err(|e| IctError::Io(path.to_path_buf(), e))?;
    if bytes.len() != 4 * count {
        return Err(IctError::Invalid(
            path.to_path_buf(),
            format!("expected {} bytes, found {}", 4 * count, bytes.len()),
        ));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// `DIR/meta.json`, parsed: its path and content.
fn read_meta(dir: &Path) -> Result<(PathBuf, serde_json::Value), IctError> {
    let meta_path = dir.join("meta.json");
    let text = std::fs::read_to_string(&meta_path).map_err(|e| IctError::Io(meta_path.clone(), e))?;
    let meta = serde_json::from_str(&text).map_err(|e| IctError::Invalid(meta_path.clone(), e.to_string()))?;
    Ok((meta_path, meta))
}

fn meta_expression_names(meta: &serde_json::Value) -> Vec<String> {
    meta["expression_names"]
        .as_array()
        .map(|a| a.iter().filter_map(|x| x.as_str().map(String::from)).collect())
        .unwrap_or_default()
}

/// Every expression ICT-FaceKit in `dir` has (its 53 `meta.json` names, in its order).
pub fn expression_names(dir: &Path) -> Result<Vec<String>, IctError> {
    let (path, meta) = read_meta(dir)?;
    let names = meta_expression_names(&meta);
    if names.is_empty() {
        return Err(IctError::Invalid(path, "no expression_names".into()));
    }
    Ok(names)
}

/// Where the ICT-FaceKit data is looked for when no folder is named, in order: `$RIGSYNTH_ICT`,
/// `../shared/data/ict-facekit` from the working folder, the same beside the repository the
/// binary was built from.
pub fn candidate_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = std::env::var_os("RIGSYNTH_ICT").filter(|d| !d.is_empty()) {
        dirs.push(PathBuf::from(d));
    }
    dirs.push(PathBuf::from("../shared/data/ict-facekit"));
    dirs.push(default_dir());
    dirs
}

/// Assembles `n_identities` random identities (seeded) × (neutral + `expressions`) by the
/// anatomy law.
pub fn assemble(dir: &Path, n_identities: usize, expressions: &[&str], seed: u64) -> Result<Dataset, IctError> {
    assemble_with(dir, n_identities, expressions, seed, IctLaw::Anatomy)
}

/// [`assemble`] with the expressions made by `law` ([`crate::dataset::ict_laws`]); identities
/// are named by the law's prefix.
pub fn assemble_with(dir: &Path, n_identities: usize, expressions: &[&str], seed: u64, law: IctLaw) -> Result<Dataset, IctError> {
    let mut template = read_mesh(&dir.join("template.obj"))?;
    let nv = template.n_vertices();
    let (meta_path, meta) = read_meta(dir)?;
    let names = meta_expression_names(&meta);
    let lms: Vec<u32> = meta["landmarks_multipie68"]
        .as_array()
        .map(|a| a.iter().filter_map(|x| x.as_u64().map(|v| v as u32)).collect())
        .unwrap_or_default();
    let face_end = meta["face_region_vertices"][1].as_u64().unwrap_or(nv as u64 - 1) as usize;
    if lms.len() != 68 || names.len() != 53 {
        return Err(IctError::Invalid(meta_path, "expected 68 landmarks and 53 expression names".into()));
    }
    let modes = read_f32(&dir.join("identity_modes_skin_f32.bin"), 100 * nv * 3)?;
    let deltas = read_f32(&dir.join("expression_deltas_skin_f32.bin"), 53 * nv * 3)?;
    let expr_idx: Vec<usize> = expressions
        .iter()
        .map(|e| {
            names
                .iter()
                .position(|n| n == e)
                .ok_or_else(|| IctError::Invalid(meta_path.clone(), format!("no expression {e}")))
        })
        .collect::<Result<_, _>>()?;
    // Everything in mm.
    for p in &mut template.points {
        *p = p.map(|c| c * 10.0);
    }
    let generic: Vec<[f64; 3]> = template.points.clone();
    let adj = vertex_adjacency(&template);
    let two_rings: Vec<Vec<u32>> = (0..nv)
        .map(|v| {
            let mut ring: Vec<u32> = adj
                .neighbors(v)
                .iter()
                .flat_map(|&w| std::iter::once(w).chain(adj.neighbors(w as usize).iter().copied()))
                .filter(|&w| w as usize != v)
                .collect();
            ring.sort_unstable();
            ring.dedup();
            ring
        })
        .collect();
    // Regional masks around landmark groups: mouth 48–67, eyes 36–47, brows 17–26.
    let region = |ids: std::ops::Range<usize>, radius: f64| -> Vec<f64> {
        let pts: Vec<[f64; 3]> = ids.map(|k| generic[lms[k] as usize]).collect();
        generic
            .iter()
            .map(|p| {
                let d = pts
                    .iter()
                    .map(|q| crate::mesh::norm(crate::mesh::sub(*p, *q)))
                    .fold(f64::INFINITY, f64::min);
                (-(d / radius).powi(2)).exp()
            })
            .collect()
    };
    let masks = [region(48..68, 25.0), region(36..48, 20.0), region(17..27, 20.0)];
    let generic_normals = vertex_normals_for(&template, &generic);
    let ne = expressions.len() + 1;
    let mut shapes = vec![0f32; n_identities * ne * 3 * nv];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in 0..n_identities {
        let w: Vec<f64> = (0..100).map(|_| StandardNormal.sample(&mut rng)).collect();
        let mut neutral = generic.clone();
        for (j, wj) in w.iter().enumerate() {
            let m = &modes[j * nv * 3..(j + 1) * nv * 3];
            for v in 0..nv {
                for k in 0..3 {
                    neutral[v][k] += 10.0 * wj * m[3 * v + k] as f64;
                }
            }
        }
        let normals = vertex_normals_for(&template, &neutral);
        let amp: Vec<f64> = (0..nv)
            .map(|v| 1.0 + (0..3).map(|r| 0.3 * w[r].tanh() * masks[r][v]).sum::<f64>())
            .collect();
        let kappa = 0.15 * w[3].tanh();
        let jac: Vec<[[f64; 3]; 3]> = (0..nv)
            .map(|v| clamp_stretch(local_gradient(&generic, &neutral, &two_rings[v], v), MAX_STRETCH))
            .collect();
        let base = (i * ne) * 3 * nv;
        for v in 0..nv {
            for k in 0..3 {
                shapes[base + 3 * v + k] = neutral[v][k] as f32;
            }
        }
        let shape_of = IdentityShape {
            generic: &generic,
            neutral: &neutral,
            normals: &normals,
            generic_normals: &generic_normals,
            two_rings: &two_rings,
            landmarks: &lms,
        };
        let thickness = (law == IctLaw::Tissue).then(|| tissue_thickness(&shape_of));
        let mech = (law == IctLaw::Mechanics).then(|| mechanics(&shape_of));
        for (slot, &e) in expr_idx.iter().enumerate() {
            let d = &deltas[e * nv * 3..(e + 1) * nv * 3];
            let o = base + (slot + 1) * 3 * nv;
            let raw: Vec<[f64; 3]> = (0..nv)
                .map(|v| [10.0 * d[3 * v] as f64, 10.0 * d[3 * v + 1] as f64, 10.0 * d[3 * v + 2] as f64])
                .collect();
            let mapped = |v: usize| -> [f64; 3] {
                let (j, de) = (&jac[v], raw[v]);
                [0, 1, 2].map(|k| j[k][0] * de[0] + j[k][1] * de[1] + j[k][2] * de[2])
            };
            let shape: Vec<[f64; 3]> = match law {
                IctLaw::Anatomy => (0..nv)
                    .map(|v| {
                        let de = raw[v];
                        let mag2 = de[0] * de[0] + de[1] * de[1] + de[2] * de[2];
                        let jd = mapped(v);
                        [0, 1, 2].map(|k| neutral[v][k] + amp[v] * jd[k] + kappa * bulge_mm(mag2) * normals[v][k])
                    })
                    .collect(),
                IctLaw::Tissue => {
                    let de: Vec<[f64; 3]> = (0..nv).map(mapped).collect();
                    tissue_shape(&shape_of, thickness.as_deref().unwrap_or(&[]), &de)
                }
                IctLaw::Mechanics => {
                    let de: Vec<[f64; 3]> = (0..nv).map(mapped).collect();
                    let z: f64 = StandardNormal.sample(&mut rng);
                    let gain = 1.0 + 0.08 * z;
                    match &mech {
                        Some(m) => mechanics_shape(&shape_of, m, expressions[slot], &raw, &de, gain),
                        None => de,
                    }
                }
            };
            for (v, x) in shape.iter().enumerate() {
                for k in 0..3 {
                    shapes[o + 3 * v + k] = x[k] as f32;
                }
            }
        }
    }
    let mut landmarks = BTreeMap::new();
    for (k, &v) in lms.iter().enumerate() {
        landmarks.insert(format!("multipie{k:02}"), v);
    }
    let mut exprs = vec!["neutral".to_string()];
    exprs.extend(expressions.iter().map(|s| s.to_string()));
    Ok(Dataset {
        root: None,
        units: Units::Mm,
        template,
        identities: (0..n_identities).map(|i| format!("{}{i:03}", law.prefix())).collect(),
        expressions: exprs,
        neutral: 0,
        shapes,
        landmarks,
        patches: None,
        markers: None,
        eval_vertices: Some((0..=face_end.min(nv - 1) as u32).collect()),
    })
}

/// Largest stretch (and inverse of the smallest) of the anatomy's deformation gradient.
const MAX_STRETCH: f64 = 1.5;

/// The bulge `b(m)` for a motion of squared length `m2` (mm²): `m²/10` for small motions,
/// saturating at 10 mm.
fn bulge_mm(m2: f64) -> f64 {
    let x = m2 / 100.0;
    10.0 * x / (1.0 + x)
}

/// `J` with the stretches of its polar decomposition `J = R S` clamped to `[1/max, max]`:
/// `J V diag(clamp(σ)/σ) Vᵀ`, `JᵀJ = V diag(σ²) Vᵀ`. `J` itself when the decomposition fails.
fn clamp_stretch(j: [[f64; 3]; 3], max: f64) -> [[f64; 3]; 3] {
    let jtj = faer::Mat::<f64>::from_fn(3, 3, |r, c| (0..3).map(|k| j[k][r] * j[k][c]).sum());
    let Ok(evd) = jtj.self_adjoint_eigen(faer::Side::Lower) else {
        return j;
    };
    let (s, v) = (evd.S().column_vector(), evd.U());
    let f: Vec<f64> = (0..3)
        .map(|k| {
            let sigma = s[k].max(0.0).sqrt();
            if sigma > 1e-12 {
                sigma.clamp(1.0 / max, max) / sigma
            } else {
                1.0
            }
        })
        .collect();
    // M = V diag(f) Vᵀ; result J M.
    let m = |r: usize, c: usize| (0..3).map(|k| v[(r, k)] * f[k] * v[(c, k)]).sum::<f64>();
    let mut out = [[0.0; 3]; 3];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, o) in row.iter_mut().enumerate() {
            *o = (0..3).map(|k| j[r][k] * m(k, c)).sum();
        }
    }
    out
}

/// The 3 × 3 map `J` minimising `Σ_w ‖J (p_w − p_v) − (q_w − q_v)‖² + ‖J − I‖²·ε` over `ring`.
fn local_gradient(p: &[[f64; 3]], q: &[[f64; 3]], ring: &[u32], v: usize) -> [[f64; 3]; 3] {
    // Normal equations: J (Σ a aᵀ + εI) = Σ b aᵀ + εI.
    let mut aa = [[0.0; 3]; 3];
    let mut ba = [[0.0; 3]; 3];
    let mut scale = 0.0;
    for &w in ring {
        let a = crate::mesh::sub(p[w as usize], p[v]);
        let b = crate::mesh::sub(q[w as usize], q[v]);
        for r in 0..3 {
            for c in 0..3 {
                aa[r][c] += a[r] * a[c];
                ba[r][c] += b[r] * a[c];
            }
        }
        scale += crate::mesh::dot(a, a);
    }
    let eps = 0.05 * scale.max(1e-9) / 3.0;
    for r in 0..3 {
        aa[r][r] += eps;
        ba[r][r] += eps;
    }
    let m = faer::Mat::<f64>::from_fn(3, 3, |r, c| aa[r][c]);
    let inv = match m.llt(faer::Side::Lower) {
        Ok(l) => {
            use faer::linalg::solvers::Solve;
            l.solve(faer::Mat::<f64>::identity(3, 3))
        }
        Err(_) => return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    };
    let mut j = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            j[r][c] = (0..3).map(|k| ba[r][k] * inv[(k, c)]).sum();
        }
    }
    j
}

#[cfg(test)]
mod stretch_tests {
    use super::*;
    use crate::mesh::procrustes::axis_angle;

    #[test]
    fn stretches_are_clamped_and_the_rotation_kept() {
        let r = axis_angle([0.2, 1.0, -0.4], 0.7);
        // J = R · diag(3, 1.2, 0.2) (a stretch along x, a squash along z).
        let d = [3.0, 1.2, 0.2];
        let j: [[f64; 3]; 3] = std::array::from_fn(|a| std::array::from_fn(|b| r[a][b] * d[b]));
        let c = clamp_stretch(j, 1.5);
        let want = [1.5, 1.2, 1.0 / 1.5];
        for a in 0..3 {
            for b in 0..3 {
                assert!((c[a][b] - r[a][b] * want[b]).abs() < 1e-9, "{c:?}");
            }
        }
        assert!((bulge_mm(4.0) - 0.04 / 1.04 * 10.0).abs() < 1e-12);
        assert!(bulge_mm(1e6) < 10.0);
    }
}
