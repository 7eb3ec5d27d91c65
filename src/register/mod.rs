//! Registration: a neutral scan in any pose, scale, units and topology → the same face as a mesh
//! in the model template's topology, in the scan's own frame and units.
//!
//! * Same topology as the template: the robust similarity of [`crate::synth::align`] is all
//!   that is needed (synthesis does it itself); [`to_template`] only reports it.
//! * Another topology ([`register`]):
//!   1. [`init`]: the initial similarity model → scan, from landmarks ([`landmarks`], the
//!      `<scan>.landmarks.json` sidecar) or automatically (principal axes, the mean face, ICP over
//!      the 24 axis orientations, with a confidence score);
//!   2. [`identity::fit_to_scan`]: the global model's identity space fitted to the scan
//!      (model-based ICP) — the rest shape of the next step;
//!   3. [`nicp`]: optimal-step non-rigid ICP from that rest shape;
//!   4. [`fill`]: vertices without a trustworthy correspondence (holes, rejected) replaced by
//!      the identity-space fit of the rest, joined smoothly;
//!   5. [`quality`]: residuals, coverage, landmark error, distance to the identity space; a
//!      registration beyond the thresholds is refused with the numbers.
//!
//! Internally everything runs in the *model frame* (the template's millimetres): the scan's
//! closest points are mapped there by the inverse of the current similarity; every reported
//! length is in model-frame mm. Shapes: `#V` = template vertices, `#S` = scan vertices.

pub mod aggregate;
pub mod fill;
pub mod identity;
pub mod init;
pub mod landmarks;
pub mod nicp;
pub mod quality;
pub mod regional;
pub mod simulate;
pub mod surface;

use std::path::Path;
use std::time::Instant;

use crate::dataset::Units;
use crate::mesh::adjacency::boundary_vertices;
use crate::mesh::procrustes::{ProcrustesError, Similarity};
use crate::mesh::Mesh;
use crate::model::Model;
use crate::sparse::SparseError;

pub use init::{InitError, InitReport, InitSettings};
pub use landmarks::{read_landmarks, sidecar_path, LandmarkError, Landmarks, LANDMARKS_FORMAT, MIN_LANDMARKS};
pub use nicp::{LevelReport, NicpSettings};
pub use quality::{Quality, QualityThresholds};

/// The format tag of a registration report.
pub const REPORT_FORMAT: &str = "rigsynth.registration/1";

/// Settings of a registration (defaults documented in `docs/method.md`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegisterSettings {
    /// Units of the scan's coordinates (landmarks are converted to them; the automatic
    /// initialisation starts at the face size these units imply).
    pub scan_units: Units,
    /// Settings of the initial model → scan similarity ([`init`]): from landmarks or automatic.
    pub init: InitSettings,
    /// Rounds of the identity-space fit to the scan (0: start the non-rigid ICP from the mean
    /// face).
    pub model_fit_iterations: usize,
    /// Ridge weight of the identity fits (as `model::global_fit`; dimensionless).
    pub model_prior: f64,
    /// Weight of all landmarks together in the identity-space fit, relative to all accepted
    /// correspondences.
    pub model_landmark_weight: f64,
    /// Weight of the scan's point-to-point pull in the identity-space fit, relative to its
    /// point-to-plane term.
    pub model_point_weight: f64,
    /// Candidate ridge weights of the identity-space fit, chosen per scan by cross-validation
    /// over the landmarks (empty, or fewer than [`identity::MIN_CV_LANDMARKS`] landmarks:
    /// `model_prior` throughout).
    #[serde(default = "default_model_prior_candidates")]
    pub model_prior_candidates: Vec<f64>,
    /// Rounds of the identity-space fit after the cross-validated prior was chosen.
    #[serde(default = "default_model_prior_rounds")]
    pub model_prior_rounds: usize,
    /// Capture range of the identity-space fit (mm, model frame): correspondences up to this
    /// far are accepted (within the rule's adaptive threshold) in its first round.
    #[serde(default = "default_model_capture_mm")]
    pub model_capture_mm: f64,
    /// Factor by which the capture range shrinks per round towards the rule's floor (1: kept
    /// in every round; absent in older reports, which ran with 0.6).
    #[serde(default = "older_model_capture_decay")]
    pub model_capture_decay: f64,
    /// Settings of the regional identity fit ([`regional`]) that refines the global one patch
    /// by patch before the non-rigid ICP (absent in older reports: off).
    #[serde(default = "regional_off")]
    pub regional: regional::RegionalSettings,
    /// Settings of the optimal-step non-rigid ICP ([`nicp`]): stiffness schedule, correspondence
    /// rejection, landmark weight.
    pub nicp: NicpSettings,
    /// Rings by which the trusted region is shrunk around untrusted vertices before filling.
    pub trust_erosion_rings: usize,
    /// The quality gates beyond which a registration is refused ([`RegisterError::Quality`]).
    pub quality: QualityThresholds,
}

impl Default for RegisterSettings {
    fn default() -> Self {
        RegisterSettings {
            scan_units: Units::Mm,
            init: InitSettings::default(),
            model_fit_iterations: 12,
            model_prior: 0.01,
            model_landmark_weight: 1.0,
            model_point_weight: 0.2,
            model_prior_candidates: default_model_prior_candidates(),
            model_prior_rounds: default_model_prior_rounds(),
            model_capture_mm: default_model_capture_mm(),
            model_capture_decay: 1.0,
            regional: regional::RegionalSettings::default(),
            nicp: NicpSettings::default(),
            trust_erosion_rings: 1,
            quality: QualityThresholds::default(),
        }
    }
}

fn default_model_prior_candidates() -> Vec<f64> {
    vec![1e-4, 1e-3, 1e-2, 1e-1]
}

fn default_model_prior_rounds() -> usize {
    6
}

fn default_model_capture_mm() -> f64 {
    8.0
}

/// Reports written before the capture range was a setting shrank it by 0.6 per round.
fn older_model_capture_decay() -> f64 {
    0.6
}

/// Reports written before the regional fit existed ran without it.
fn regional_off() -> regional::RegionalSettings {
    regional::RegionalSettings {
        rounds: 0,
        ..Default::default()
    }
}

/// A similarity as stored in reports.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TransformReport {
    /// Uniform scale `s > 0`: scan units per model-frame mm for the model → scan transform.
    pub scale: f64,
    /// Row-major 3 × 3.
    pub rotation: [[f64; 3]; 3],
    /// Translation `t`, in the target frame's units (the scan's for model → scan).
    pub translation: [f64; 3],
}

impl From<&Similarity> for TransformReport {
    fn from(t: &Similarity) -> Self {
        TransformReport {
            scale: t.scale,
            rotation: t.rotation,
            translation: t.translation,
        }
    }
}

/// Seconds of one stage.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageTime {
    /// Name of the stage: `"prepare"`, `"init"`, `"model_fit"`, `"nicp"` (with its parts
    /// `"nicp.factor_solve"` and `"nicp.correspond"`), `"fill"`, `"quality"`, or `"similarity"`.
    pub stage: String,
    /// Wall-clock time of the stage, seconds.
    pub seconds: f64,
}

/// What a registration did and how good it is (`<out>.report.json`, manifest
/// `diagnostics.registration`). Lengths in model-frame mm.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegistrationReport {
    /// Always [`REPORT_FORMAT`].
    pub format: String,
    /// "similarity" (the scan already has the template's topology) or "nicp".
    pub method: String,
    /// Passed every quality gate.
    pub accepted: bool,
    /// Number of vertices `#S` of the input scan.
    pub scan_vertices: usize,
    /// Number of faces of the input scan (polygons as read, not triangles).
    pub scan_faces: usize,
    /// Scan vertices on a border (never used as targets).
    pub scan_border_vertices: usize,
    /// Number of vertices `#V` of the model template (and of the registered mesh).
    pub template_vertices: usize,
    /// How the initial similarity was found and how confident it is; `None` for `"similarity"`.
    pub init: Option<InitReport>,
    /// Model frame → scan frame.
    pub transform: TransformReport,
    /// Scan millimetres (in `settings.scan_units`) per model-frame millimetre.
    pub scan_mm_per_model_mm: f64,
    /// Same topology: RMS of the similarity over the rigid vertices (model mm).
    pub similarity_rms_mm: Option<f64>,
    /// Rounds of the identity-space fit.
    pub model_fit_iterations: usize,
    /// The identity prior the fit ended with (chosen by cross-validation when there were
    /// candidates and enough landmarks).
    #[serde(default)]
    pub model_prior: Option<f64>,
    /// The cross-validation: mean distance (model mm) of withheld landmarks per candidate prior.
    #[serde(default)]
    pub model_prior_cv: Vec<identity::PriorScore>,
    /// Per stiffness level of the non-rigid ICP.
    pub nicp_levels: Vec<LevelReport>,
    /// Non-rigid ICP iterations over all levels.
    pub iterations: usize,
    /// The measured quality of the result (model mm); `None` for `"similarity"`.
    pub quality: Option<Quality>,
    /// The quality gates that failed (empty when accepted).
    pub failures: Vec<String>,
    /// Seconds per stage, in order.
    pub stages: Vec<StageTime>,
    /// Wall-clock time of the whole registration, seconds.
    pub seconds_total: f64,
    /// The settings the registration ran with.
    pub settings: RegisterSettings,
}

/// A registered scan.
#[derive(Clone, Debug)]
pub struct Registration {
    /// The scan in the template's topology (and UVs), in the scan's frame and units.
    pub mesh: Mesh,
    /// What the registration did and its quality (accepted: every gate passed).
    pub report: RegistrationReport,
}

/// Why a scan could not be registered.
#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    /// The scan has no vertices or no faces.
    #[error("the scan is empty (no vertices or no faces)")]
    Empty,
    /// A scan in another topology has fewer than [`MIN_SCAN_VERTICES`] vertices; the value is how
    /// many it has.
    #[error("the scan has {0} vertices: too few for a face scan (at least {MIN_SCAN_VERTICES})")]
    TooFewVertices(usize),
    /// A scan coordinate is NaN or infinite; the value is the first such vertex.
    #[error("the scan has a NaN or infinite coordinate at vertex {0}")]
    NonFinite(usize),
    /// A face has fewer than 3 corners or a vertex index out of range; the value is the face.
    #[error("the scan has a face with an index out of range (face {0})")]
    BadFace(usize),
    /// The landmarks could not be read or resolved against the model.
    #[error("{0}")]
    Landmarks(#[from] LandmarkError),
    /// No initial model → scan similarity was found (from landmarks or automatically).
    #[error("initial alignment: {0}")]
    Init(#[from] InitError),
    /// The robust similarity of a same-topology scan onto the model failed.
    #[error("cannot align the scan to the model: {0}")]
    Align(#[from] ProcrustesError),
    /// A sparse factorisation of the non-rigid ICP or of the fill failed.
    #[error("the non-rigid registration failed: {0}")]
    Sparse(#[from] SparseError),
    /// The registration ran but failed a quality gate of [`QualityThresholds`].
    #[error("registration refused: {}", .failures.join("; "))]
    Quality {
        /// The gates that failed, each with its measured value and threshold.
        failures: Vec<String>,
        /// The full report of the refused registration (also given by [`RegisterError::report`]).
        report: Box<RegistrationReport>,
    },
}

impl RegisterError {
    /// The report of a registration refused by a quality gate.
    pub fn report(&self) -> Option<&RegistrationReport> {
        match self {
            RegisterError::Quality { report, .. } => Some(report),
            _ => None,
        }
    }
}

/// Fewest vertices a scan in another topology may have.
pub const MIN_SCAN_VERTICES: usize = 100;

fn check_scan(scan: &Mesh, min_vertices: usize) -> Result<(), RegisterError> {
    if scan.points.is_empty() || scan.n_faces() == 0 {
        return Err(RegisterError::Empty);
    }
    if scan.n_vertices() < min_vertices {
        return Err(RegisterError::TooFewVertices(scan.n_vertices()));
    }
    if let Some(v) = scan.points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(RegisterError::NonFinite(v));
    }
    let nv = scan.points.len() as u32;
    if let Some(f) = (0..scan.n_faces()).find(|&f| scan.face(f).len() < 3 || scan.face(f).iter().any(|&i| i >= nv)) {
        return Err(RegisterError::BadFace(f));
    }
    Ok(())
}

fn face_region(model: &Model) -> Vec<u32> {
    if model.eval_vertices.is_empty() {
        (0..model.n_vertices() as u32).collect()
    } else {
        model
            .eval_vertices
            .iter()
            .copied()
            .filter(|&v| (v as usize) < model.n_vertices())
            .collect()
    }
}

/// Registers `scan` (any topology, pose, scale) onto the template of `model`, guided by
/// `landmarks` if given. Returns the mesh in template topology in the scan's frame and units.
pub fn register(
    model: &Model,
    scan: &Mesh,
    landmarks: Option<&Landmarks>,
    settings: &RegisterSettings,
) -> Result<Registration, RegisterError> {
    check_scan(scan, MIN_SCAN_VERTICES)?;
    let t_all = Instant::now();
    let mut stages = Vec::new();
    let stage = |stages: &mut Vec<StageTime>, name: &str, seconds: f64| {
        stages.push(StageTime {
            stage: name.to_string(),
            seconds,
        })
    };
    let template = &model.template;

    let t = Instant::now();
    let resolved = match landmarks {
        Some(l) => l.resolve(model, settings.scan_units)?,
        None => Vec::new(),
    };
    let (surface, (space, mean_face)) = rayon::join(
        || surface::Surface::new(scan, &Similarity::identity()),
        || {
            let space = identity::IdentitySpace::new(model);
            let mean_face = space.mean_face();
            (space, mean_face)
        },
    );
    let surface = surface.ok_or(RegisterError::Empty)?;
    stage(&mut stages, "prepare", t.elapsed().as_secs_f64());

    let weights = identity::ScanFitWeights {
        prior: settings.model_prior,
        landmark_weight: settings.model_landmark_weight,
        point_weight: settings.model_point_weight,
        iterations: settings.model_fit_iterations,
        prior_candidates: &settings.model_prior_candidates,
        prior_rounds: settings.model_prior_rounds,
        capture_mm: settings.model_capture_mm,
        capture_decay: settings.model_capture_decay,
    };
    let t = Instant::now();
    // Without landmarks the alignment's confidence is measured on identity-space fits, of which
    // the chosen one is the registration's own (the same start, weights and target).
    let (mut to_scan, init_report, prefit) = if resolved.is_empty() {
        let (t, report, fit) = init::automatic(
            template,
            &mean_face,
            &face_region(model),
            scan,
            &surface,
            settings.scan_units.to_mm(),
            &settings.init,
            &|start| {
                let target = surface::Target::new(&surface, *start);
                let fit = identity::fit_to_scan(&space, template, &target, &[], &settings.nicp.rejection, &weights);
                (fit.placement, fit.points.clone(), fit)
            },
        )?;
        (t, report, Some(fit))
    } else {
        let (t, report) = init::from_landmarks(&mean_face, &resolved, &surface, settings.scan_units.to_mm(), &settings.init)?;
        (t, report, None)
    };
    stage(&mut stages, "init", t.elapsed().as_secs_f64());

    // Landmarks in the model frame of the initial alignment.
    let t = Instant::now();
    let to_model = to_scan.inverse();
    let lm_model: Vec<(u32, [f64; 3])> = resolved.iter().map(|(_, v, p)| (*v, to_model.apply(*p))).collect();
    let target = surface::Target::new(&surface, to_scan);
    // The non-rigid ICP's systems depend on the template only: built meanwhile, on the cores
    // the fit's serial steps leave idle.
    let build_systems = || {
        let t = Instant::now();
        nicp::NicpSystems::new(template, &settings.nicp).map(|s| (s, t.elapsed().as_secs_f64()))
    };
    let (fit, systems) = match prefit {
        Some(fit) => (fit, build_systems()),
        None => rayon::join(
            || identity::fit_to_scan(&space, template, &target, &lm_model, &settings.nicp.rejection, &weights),
            build_systems,
        ),
    };
    let (systems, systems_s) = systems?;
    // Absorb the fit's placement into the model → scan similarity, so the model frame stays the
    // identity space's frame.
    let placement_inv = fit.placement.inverse();
    let rest: Vec<[f64; 3]> = fit.points.iter().map(|&p| placement_inv.apply(p)).collect();
    to_scan = to_scan.compose(&fit.placement);
    let to_model = to_scan.inverse();
    let lm_model: Vec<(u32, [f64; 3])> = resolved.iter().map(|(_, v, p)| (*v, to_model.apply(*p))).collect();
    let target = surface::Target::new(&surface, to_scan);
    stage(&mut stages, "model_fit", t.elapsed().as_secs_f64());

    let t = Instant::now();
    let rest = if settings.regional.rounds > 0 {
        regional::fit(
            &space,
            model,
            &fit.u,
            &target,
            &lm_model,
            &settings.nicp.rejection,
            &settings.regional,
        )
        .points
    } else {
        rest
    };
    stage(&mut stages, "regional_fit", t.elapsed().as_secs_f64());

    let t = Instant::now();
    let result = nicp::nicp(template, &rest, &target, &lm_model, &[], &settings.nicp, &systems)?;
    stage(&mut stages, "nicp", t.elapsed().as_secs_f64());
    stage(&mut stages, "nicp.systems", systems_s);
    stage(&mut stages, "nicp.factor_solve", result.solve_seconds);
    stage(&mut stages, "nicp.correspond", result.query_seconds);

    let t = Instant::now();
    let n = model.n_vertices();
    let trusted0: Vec<bool> = (0..n).map(|v| result.final_correspondences.valid[v]).collect();
    let trusted = fill::erode(template, &trusted0, settings.trust_erosion_rings);
    let w: Vec<f64> = trusted.iter().map(|&t| if t { 1.0 } else { 0.0 }).collect();
    let model_fit = identity::fit_to_points(&space, &result.points, &w, settings.model_prior, 3);
    let points = fill::fill_untrusted(template, &result.points, &model_fit, &trusted)?;
    stage(&mut stages, "fill", t.elapsed().as_secs_f64());

    let t = Instant::now();
    let face = face_region(model);
    let q = quality::measure(&quality::Measure {
        template,
        result: &points,
        trusted: &trusted,
        face: &face,
        model_fit: &model_fit,
        landmarks: &lm_model,
        target: &target,
        identity_z: space.plausibility(&fit.u),
    });
    let failures = settings.quality.failures(&q);
    stage(&mut stages, "quality", t.elapsed().as_secs_f64());

    let mesh = template.with_points(points.iter().map(|&p| to_scan.apply(p)).collect());
    let report = RegistrationReport {
        format: REPORT_FORMAT.into(),
        method: "nicp".into(),
        accepted: failures.is_empty(),
        scan_vertices: scan.n_vertices(),
        scan_faces: scan.n_faces(),
        scan_border_vertices: surface.border.iter().filter(|&&b| b).count(),
        template_vertices: n,
        init: Some(init_report),
        transform: (&to_scan).into(),
        scan_mm_per_model_mm: to_scan.scale * settings.scan_units.to_mm(),
        similarity_rms_mm: None,
        model_fit_iterations: fit.iterations,
        model_prior: Some(fit.prior),
        model_prior_cv: fit.prior_cv.clone(),
        iterations: result.levels.iter().map(|l| l.iterations).sum(),
        nicp_levels: result.levels,
        quality: Some(q),
        failures: failures.clone(),
        stages,
        seconds_total: t_all.elapsed().as_secs_f64(),
        settings: settings.clone(),
    };
    if !failures.is_empty() {
        return Err(RegisterError::Quality {
            failures,
            report: Box::new(report),
        });
    }
    Ok(Registration { mesh, report })
}

/// The report of a scan already in the template's topology: the robust similarity synthesis
/// uses (`synth::align::align_to_model`), model → scan.
pub fn similarity_report(model: &Model, scan: &Mesh, settings: &RegisterSettings) -> Result<RegistrationReport, RegisterError> {
    check_scan(scan, 3)?;
    let t = Instant::now();
    let a = crate::synth::align::align_to_model(model, &scan.points)?;
    let rigid: Vec<f64> = a
        .residuals
        .iter()
        .zip(&a.weights)
        .filter(|(_, &w)| w > 0.0)
        .map(|(r, _)| r * r)
        .collect();
    let rms_mm = (rigid.iter().sum::<f64>() / rigid.len().max(1) as f64).sqrt();
    Ok(similarity_report_from(
        model,
        scan,
        &a.transform,
        rms_mm,
        t.elapsed().as_secs_f64(),
        settings,
    ))
}

/// [`similarity_report`] from an alignment already computed (by synthesis, which aligns every
/// neutral: the pipeline does not align a same-topology scan twice): `to_model` maps the scan
/// into the model frame, `rms_mm` is the RMS residual over its rigid vertices (mm, model
/// frame), `seconds` the time the alignment took.
pub fn similarity_report_from(
    model: &Model,
    scan: &Mesh,
    to_model: &Similarity,
    rms_mm: f64,
    seconds: f64,
    settings: &RegisterSettings,
) -> RegistrationReport {
    let to_scan = to_model.inverse();
    RegistrationReport {
        format: REPORT_FORMAT.into(),
        method: "similarity".into(),
        accepted: true,
        scan_vertices: scan.n_vertices(),
        scan_faces: scan.n_faces(),
        scan_border_vertices: boundary_vertices(scan).len(),
        template_vertices: model.n_vertices(),
        init: None,
        transform: (&to_scan).into(),
        scan_mm_per_model_mm: to_scan.scale * settings.scan_units.to_mm(),
        similarity_rms_mm: Some(rms_mm),
        model_fit_iterations: 0,
        model_prior: None,
        model_prior_cv: Vec::new(),
        nicp_levels: Vec::new(),
        iterations: 0,
        quality: None,
        failures: Vec::new(),
        stages: vec![StageTime {
            stage: "similarity".into(),
            seconds,
        }],
        seconds_total: seconds,
        settings: settings.clone(),
    }
}

/// The landmarks of the sidecar `<scan>.landmarks.json` beside `scan_path`: `None` when there
/// is none, an error when it is broken or is not a regular file (a link could lead anywhere).
pub fn sidecar_landmarks(scan_path: &Path) -> Result<Option<Landmarks>, LandmarkError> {
    let sidecar = sidecar_path(scan_path);
    match std::fs::symlink_metadata(&sidecar) {
        Ok(m) if m.file_type().is_symlink() => Err(LandmarkError::NotRegular { file: sidecar }),
        Ok(m) if m.is_file() => read_landmarks(&sidecar).map(Some),
        Ok(_) => Err(LandmarkError::NotRegular { file: sidecar }),
        Err(_) => Ok(None),
    }
}

/// What synthesis calls on every scan: a scan in the template's topology is returned as it is
/// (with the similarity's report); any other is registered, with the landmarks of its sidecar
/// `<scan>.landmarks.json` (beside `scan_path`) when there is one. A broken sidecar is an error,
/// not ignored.
pub fn to_template(
    model: &Model,
    mesh: &Mesh,
    scan_path: &Path,
    settings: &RegisterSettings,
) -> Result<(Mesh, Option<RegistrationReport>), RegisterError> {
    if mesh.same_topology(&model.template) {
        return to_template_with(model, mesh, None, settings);
    }
    let lm = sidecar_landmarks(scan_path)?;
    to_template_with(model, mesh, lm.as_ref(), settings)
}

/// [`to_template`] with the landmarks already read (e.g. by a daemon's ingest stage, with
/// [`sidecar_landmarks`]); they are not used for a scan in the template's topology.
pub fn to_template_with(
    model: &Model,
    mesh: &Mesh,
    landmarks: Option<&Landmarks>,
    settings: &RegisterSettings,
) -> Result<(Mesh, Option<RegistrationReport>), RegisterError> {
    if mesh.same_topology(&model.template) {
        let report = similarity_report(model, mesh, settings)?;
        return Ok((mesh.clone(), Some(report)));
    }
    let reg = register(model, mesh, landmarks, settings)?;
    Ok((reg.mesh, Some(reg.report)))
}
