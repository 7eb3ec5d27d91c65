//! End-to-end evaluation from raw scans (issue 14): each held-out identity's neutral is made
//! into what a studio scanner delivers — another topology ([`subdivided`]: ~4× the triangles on
//! the same surface), 0.05 mm noise, a hole in the cheek, shuffled vertex and face order, in cm
//! and moved — with the model's landmarks "clicked" with noise, then registered onto the
//! template ([`crate::register::register`]) and synthesized from the registered neutral exactly
//! as a `synth` of that scan would. The rig is compared with the truth in the dataset's frame,
//! so the report's errors are the ones a studio sees from a raw scan; its `registration` block
//! holds the registered neutral's own errors.
//!
//! The registration error is the registered neutral's vertex distance to the true neutral
//! (correspondence: sliding along the skin counts) and its distance to the true surface (fit
//! only), both mean over the model's evaluation vertices, mm.

use crate::dataset::{Dataset, Units};
use crate::mesh::procrustes::Similarity;
use crate::mesh::{norm, sub, Mesh};
use crate::model::Model;
use crate::register::simulate::{raw_scan, subdivided, RawScan};
use crate::register::surface::Surface;
use crate::register::{register, Landmarks, RegisterError, RegisterSettings};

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

/// A simulated raw scan of one identity's neutral.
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
    /// Mean seconds per registration.
    pub seconds: f64,
    /// How the scans were made (`None` for scans given as files).
    pub simulated: Option<RawScanSettings>,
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
        RegistrationSummary {
            vertex_error_mm: mean(|e| e.vertex_error_mm),
            surface_error_mm: mean(|e| e.surface_error_mm),
            seconds: mean(|e| e.seconds),
            simulated,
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
    let entry = RegistrationEntry {
        identity: identity.to_string(),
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
