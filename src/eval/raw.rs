//! End-to-end evaluation from raw scans (issue 14): each held-out identity's neutral is made
//! into what a studio scanner delivers — another topology ([`subdivided`]: ~4× the triangles on
//! the same surface), 0.05 mm noise, a hole in the cheek, shuffled vertex and face order, in cm
//! and moved — with the model's landmarks "clicked" with noise, then registered onto the
//! template ([`crate::register::register`]) and synthesized from the registered neutral exactly
//! as a `synth` of that scan would. The rig is compared with the truth in the dataset's frame,
//! so the report's errors are the ones a studio sees from a raw scan; its `registration` block
//! holds the registered neutral's own errors.
//!
//! The scans may instead be files ([`read_scan`]: `<identity>.obj|ply|gltf|glb` in a folder,
//! with their `<scan>.landmarks.json` sidecars, in the frame of the dataset's truth): a
//! studio's own scans with their registered truth.
//!
//! The registration error is the registered neutral's vertex distance to the true neutral
//! (correspondence: sliding along the skin counts) and its distance to the true surface (fit
//! only), both mean over the model's evaluation vertices, mm. The vertex error is also split by
//! the distance of the vertex (on the true neutral) to the nearest of the model's landmark
//! vertices, at [`NEAR_LANDMARK_MM`]: near the clicks, correspondence is pinned by them; far from
//! them (the neck, the top of the forehead, the ears) only by the model and the stiffness.

use std::path::{Path, PathBuf};

use crate::dataset::{Dataset, Units};
use crate::mesh::io::{read_mesh, MeshFormat};
use crate::mesh::procrustes::Similarity;
use crate::mesh::{norm, sub, Mesh, MeshError};
use crate::model::Model;
use crate::register::simulate::{raw_scan, subdivided, RawScan};
use crate::register::surface::Surface;
use crate::register::{register, sidecar_landmarks, LandmarkError, Landmarks, RegisterError, RegisterSettings};

/// Evaluation vertices within this distance (mm, on the true neutral) of a model landmark vertex
/// count as near the landmarks in [`RegistrationEntry::vertex_error_near_landmarks_mm`].
pub const NEAR_LANDMARK_MM: f64 = 20.0;

/// How the raw scans are simulated.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RawScanSettings {
    /// Standard deviation of the scanner noise on every vertex (mm).
    pub noise_mm: f64,
    /// Radius of the hole cut into the cheek (mm; 0: none).
    pub hole_mm: f64,
    /// Standard deviation of the click noise on every landmark (mm, isotropic).
    pub landmark_noise_mm: f64,
    /// Units the scan is written in (its coordinates are scaled from mm accordingly).
    pub units: Units,
    /// Seed of the noise, the shuffle and the clicks (per identity `seed + index`).
    pub seed: u64,
    /// The landmarks clicked, by name (`None`: every landmark of the model; empty: none, so
    /// registration starts from its automatic alignment).
    #[serde(default)]
    pub landmark_names: Option<Vec<String>>,
}

impl Default for RawScanSettings {
    fn default() -> Self {
        RawScanSettings {
            noise_mm: 0.05,
            hole_mm: 8.0,
            landmark_noise_mm: 0.3,
            units: Units::Cm,
            seed: 1,
            landmark_names: None,
        }
    }
}

/// The raw scan of one identity's neutral: simulated ([`simulate_scan`]) or read from a file
/// ([`read_scan`]).
#[derive(Clone, Debug)]
pub struct SimulatedScan {
    /// The scan (another topology, scan frame and units).
    pub scan: Mesh,
    /// The model's landmarks as clicked on it (scan frame and units); `None` when none are
    /// clicked.
    pub landmarks: Option<Landmarks>,
    /// Units of the scan.
    pub units: Units,
    /// Scan frame → dataset frame (mm).
    pub to_dataset: Similarity,
    /// The file it was read from (`None`: simulated).
    pub file: Option<PathBuf>,
}

/// Why a scan of a scan folder could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScanFileError {
    /// The folder holds no scan of the identity.
    #[error("{folder}: no scan of identity {identity:?} (expected {identity}.obj, .ply, .gltf or .glb)")]
    Missing {
        /// The scan folder.
        folder: PathBuf,
        /// The identity.
        identity: String,
    },
    /// The folder holds several scans of the identity.
    #[error("{folder}: several scans of identity {identity:?} ({}): keep one", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", "))]
    Ambiguous {
        /// The scan folder.
        folder: PathBuf,
        /// The identity.
        identity: String,
        /// The candidate files.
        files: Vec<PathBuf>,
    },
    /// The scan file could not be read (the error names the file).
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// Its landmark sidecar is broken (the error names the file).
    #[error(transparent)]
    Landmarks(#[from] LandmarkError),
}

/// The scan of `identity` in `folder`: the one file `<identity>.obj`, `.ply`, `.gltf` or `.glb`
/// (extension in any case) with the landmarks of its sidecar `<scan>.landmarks.json` when there
/// is one; its coordinates in `units`, in the frame of the identity's truth in the dataset
/// (so the registered neutral is compared with the truth as it is, without any alignment that
/// would hide a slide). Only the files named after the identity are read.
pub fn read_scan(folder: &Path, identity: &str, units: Units) -> Result<SimulatedScan, ScanFileError> {
    let files: Vec<PathBuf> = ["obj", "ply", "gltf", "glb", "OBJ", "PLY", "GLTF", "GLB"]
        .iter()
        .map(|ext| folder.join(format!("{identity}.{ext}")))
        .filter(|p| MeshFormat::from_path(p).is_some() && std::fs::symlink_metadata(p).is_ok())
        .collect();
    // On a case-insensitive file system the upper-case names are the same files.
    let mut unique: Vec<PathBuf> = Vec::new();
    for f in files {
        let canonical = std::fs::canonicalize(&f).unwrap_or_else(|_| f.clone());
        if !unique
            .iter()
            .any(|u| std::fs::canonicalize(u).unwrap_or_else(|_| u.clone()) == canonical)
        {
            unique.push(f);
        }
    }
    let file = match unique.len() {
        0 => {
            return Err(ScanFileError::Missing {
                folder: folder.to_path_buf(),
                identity: identity.to_string(),
            })
        }
        1 => unique.remove(0),
        _ => {
            return Err(ScanFileError::Ambiguous {
                folder: folder.to_path_buf(),
                identity: identity.to_string(),
                files: unique,
            })
        }
    };
    let scan = read_mesh(&file)?;
    let landmarks = sidecar_landmarks(&file)?;
    Ok(SimulatedScan {
        scan,
        landmarks,
        units,
        to_dataset: Similarity {
            scale: units.to_mm(),
            ..Similarity::identity()
        },
        file: Some(file),
    })
}

/// The registration of one identity's raw scan, as reported.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegistrationEntry {
    /// The identity.
    pub identity: String,
    /// Vertices of the raw scan.
    pub scan_vertices: usize,
    /// Landmarks clicked.
    pub landmarks: usize,
    /// How registration found its initial alignment: `landmarks` or `automatic`.
    #[serde(default)]
    pub init: String,
    /// The automatic alignment's confidence (fraction of the mean face within 3 mm of the scan
    /// with compatible normals); `None` with landmarks.
    #[serde(default)]
    pub init_confidence: Option<f64>,
    /// Whether every quality gate of the registration passed.
    pub accepted: bool,
    /// Mean vertex distance of the registered neutral to the true one (mm, evaluation vertices).
    pub vertex_error_mm: f64,
    /// Mean distance of the registered neutral's vertices to the true surface (mm).
    pub surface_error_mm: f64,
    /// [`Self::vertex_error_mm`] over the evaluation vertices within [`NEAR_LANDMARK_MM`] of a
    /// model landmark vertex (on the true neutral; every landmark of the model, clicked or not),
    /// mm; `None` when there are none (as in older reports).
    #[serde(default)]
    pub vertex_error_near_landmarks_mm: Option<f64>,
    /// [`Self::vertex_error_mm`] over the other evaluation vertices (mm); `None` when there are
    /// none.
    #[serde(default)]
    pub vertex_error_far_from_landmarks_mm: Option<f64>,
    /// Fraction of the evaluation vertices near the landmarks.
    #[serde(default)]
    pub near_landmarks_fraction: Option<f64>,
    /// The scan file (`None`: simulated).
    #[serde(default)]
    pub scan_file: Option<PathBuf>,
    /// Seconds the registration took.
    pub seconds: f64,
}

/// The report's `registration` block of an end-to-end evaluation.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegistrationSummary {
    /// Mean over identities of [`RegistrationEntry::vertex_error_mm`].
    pub vertex_error_mm: f64,
    /// Mean over identities of [`RegistrationEntry::surface_error_mm`].
    pub surface_error_mm: f64,
    /// Mean over the identities that have one of
    /// [`RegistrationEntry::vertex_error_near_landmarks_mm`].
    #[serde(default)]
    pub vertex_error_near_landmarks_mm: Option<f64>,
    /// Mean over the identities that have one of
    /// [`RegistrationEntry::vertex_error_far_from_landmarks_mm`].
    #[serde(default)]
    pub vertex_error_far_from_landmarks_mm: Option<f64>,
    /// Mean seconds per registration.
    pub seconds: f64,
    /// How the scans were made (`None` for scans given as files).
    pub simulated: Option<RawScanSettings>,
    /// The folder the scans were read from (`None`: simulated).
    #[serde(default)]
    pub scan_folder: Option<PathBuf>,
    /// Per identity, in the report's order.
    pub identities: Vec<RegistrationEntry>,
    /// The identities whose raw scan registration refused (left out of the evaluation, named in
    /// the report's `warnings` too), in evaluation order. Absent in older reports.
    #[serde(default)]
    pub failures: Vec<RegistrationFailure>,
}

/// An identity whose raw scan could not be registered.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegistrationFailure {
    /// The identity.
    pub identity: String,
    /// Why (the registration's error, naming the identity).
    pub error: String,
}

impl RegistrationSummary {
    /// The summary of `entries`.
    pub fn new(simulated: Option<RawScanSettings>, identities: Vec<RegistrationEntry>) -> RegistrationSummary {
        let n = identities.len().max(1) as f64;
        let mean = |f: fn(&RegistrationEntry) -> f64| identities.iter().map(f).sum::<f64>() / n;
        let mean_some = |f: fn(&RegistrationEntry) -> Option<f64>| {
            let v: Vec<f64> = identities.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        RegistrationSummary {
            vertex_error_mm: mean(|e| e.vertex_error_mm),
            surface_error_mm: mean(|e| e.surface_error_mm),
            vertex_error_near_landmarks_mm: mean_some(|e| e.vertex_error_near_landmarks_mm),
            vertex_error_far_from_landmarks_mm: mean_some(|e| e.vertex_error_far_from_landmarks_mm),
            seconds: mean(|e| e.seconds),
            simulated,
            scan_folder: None,
            identities,
            failures: Vec::new(),
        }
    }
}

/// The raw scan of `neutral` (`#V` points of `template`'s topology, dataset frame, mm), the
/// `index`-th identity evaluated, with `model`'s landmarks clicked on it.
pub fn simulate_scan(model: &Model, template: &Mesh, neutral: &[[f64; 3]], index: u64, s: &RawScanSettings) -> SimulatedScan {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let clean = template.with_points(neutral.to_vec());
    let hole = (s.hole_mm > 0.0).then(|| (cheek(model, neutral), s.hole_mm));
    let seed = s.seed.wrapping_add(index);
    let raw = raw_scan(
        &subdivided(&clean),
        &RawScan {
            noise: s.noise_mm,
            hole,
            extra_geometry: false,
            shuffle: true,
            seed,
        },
    );
    // mm → scan units, turned 20° about y and 10° about x, moved.
    let k = 1.0 / s.units.to_mm();
    let (a, b) = (20f64.to_radians(), 10f64.to_radians());
    let ry = [[a.cos(), 0.0, a.sin()], [0.0, 1.0, 0.0], [-a.sin(), 0.0, a.cos()]];
    let rx = [[1.0, 0.0, 0.0], [0.0, b.cos(), -b.sin()], [0.0, b.sin(), b.cos()]];
    let mut rotation = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            rotation[i][j] = (0..3).map(|m| rx[i][m] * ry[m][j]).sum();
        }
    }
    let to_scan = Similarity {
        scale: k,
        rotation,
        translation: [30.0 * k, -20.0 * k, 100.0 * k],
    };
    let scan = raw.with_points(raw.points.iter().map(|&p| to_scan.apply(p)).collect());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_c11c);
    let click = Normal::new(0.0, s.landmark_noise_mm.max(0.0)).ok();
    let points = model
        .info
        .landmarks
        .iter()
        .filter(|(name, &v)| (v as usize) < neutral.len() && s.landmark_names.as_ref().is_none_or(|names| names.contains(name)))
        .map(|(name, &v)| {
            (
                name.clone(),
                to_scan.apply(neutral[v as usize].map(|x| x + click.as_ref().map_or(0.0, |c| c.sample(&mut rng)))),
            )
        })
        .collect::<std::collections::BTreeMap<String, [f64; 3]>>();
    let landmarks = (!points.is_empty()).then_some(Landmarks {
        file: None,
        units: s.units,
        points,
    });
    SimulatedScan {
        scan,
        landmarks,
        units: s.units,
        to_dataset: to_scan.inverse(),
        file: None,
    }
}

/// A point on the +x cheek: the evaluation vertex nearest to the face's centre moved 35% of
/// its half-width towards +x (dataset frame, mm).
fn cheek(model: &Model, neutral: &[[f64; 3]]) -> [f64; 3] {
    let face: Vec<[f64; 3]> = model
        .eval_vertices
        .iter()
        .filter_map(|&v| neutral.get(v as usize).copied())
        .collect();
    let n = face.len().max(1) as f64;
    let c = face
        .iter()
        .fold([0.0; 3], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n, a[2] + p[2] / n]);
    let half = face.iter().map(|p| (p[0] - c[0]).abs()).fold(0.0, f64::max);
    let aim = [c[0] + 0.35 * half, c[1], c[2]];
    face.into_iter()
        .min_by(|p, q| norm(sub(*p, aim)).total_cmp(&norm(sub(*q, aim))))
        .unwrap_or(c)
}

/// Registers `scan` (with its landmarks) onto `model`'s template and measures the registered
/// neutral against `truth` (`#V` points, dataset frame, mm): the registered neutral (template
/// topology, scan frame and units) and its entry.
pub fn register_scan(
    model: &Model,
    ds: &Dataset,
    identity: &str,
    scan: &SimulatedScan,
    truth: &[[f64; 3]],
) -> Result<(Mesh, RegistrationEntry), RegisterError> {
    let settings = RegisterSettings {
        scan_units: scan.units,
        ..Default::default()
    };
    let reg = register(model, &scan.scan, scan.landmarks.as_ref(), &settings)?;
    let registered: Vec<[f64; 3]> = reg.mesh.points.iter().map(|&p| scan.to_dataset.apply(p)).collect();
    let surface = Surface::new(&ds.template.with_points(truth.to_vec()), &Similarity::identity());
    let face = &model.eval_vertices;
    let n = face.len().max(1) as f64;
    let vertex_error_mm = face
        .iter()
        .map(|&v| norm(sub(registered[v as usize], truth[v as usize])))
        .sum::<f64>()
        / n;
    let surface_error_mm = match &surface {
        Some(s) => face.iter().map(|&v| s.closest(registered[v as usize]).distance).sum::<f64>() / n,
        None => f64::NAN,
    };
    let near = near_landmarks(model, truth);
    let mean_over = |pick: bool| {
        let errors: Vec<f64> = face
            .iter()
            .zip(&near)
            .filter(|(_, &n)| n == pick)
            .map(|(&v, _)| norm(sub(registered[v as usize], truth[v as usize])))
            .collect();
        (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64)
    };
    let entry = RegistrationEntry {
        identity: identity.to_string(),
        vertex_error_near_landmarks_mm: mean_over(true),
        vertex_error_far_from_landmarks_mm: mean_over(false),
        near_landmarks_fraction: (!face.is_empty()).then(|| near.iter().filter(|&&b| b).count() as f64 / n),
        scan_file: scan.file.clone(),
        scan_vertices: scan.scan.n_vertices(),
        landmarks: scan.landmarks.as_ref().map_or(0, |l| l.points.len()),
        init: reg.report.init.as_ref().map_or_else(String::new, |i| i.method.clone()),
        init_confidence: reg.report.init.as_ref().and_then(|i| i.confidence),
        accepted: reg.report.accepted,
        vertex_error_mm,
        surface_error_mm,
        seconds: reg.report.seconds_total,
    };
    Ok((reg.mesh, entry))
}

/// Per evaluation vertex of `model` (in its order): within [`NEAR_LANDMARK_MM`] of one of the
/// model's landmark vertices on `truth` (`#V` points, mm).
fn near_landmarks(model: &Model, truth: &[[f64; 3]]) -> Vec<bool> {
    let marks: Vec<[f64; 3]> = model
        .info
        .landmarks
        .values()
        .filter_map(|&v| truth.get(v as usize).copied())
        .collect();
    let Some(index) = crate::register::surface::PointIndex::new(&marks) else {
        return vec![false; model.eval_vertices.len()];
    };
    model
        .eval_vertices
        .iter()
        .map(|&v| truth.get(v as usize).is_some_and(|&p| index.nearest(p).1 <= NEAR_LANDMARK_MM))
        .collect()
}
