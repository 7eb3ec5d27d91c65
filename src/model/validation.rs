//! What training's held-out validation of the whole method chose and measured (stored in the
//! model; computed by [`crate::eval::validate`], which needs the synthesis).

use std::collections::BTreeMap;

use crate::model::expected::ExpectedError;

/// Settings of `global-local` chosen by validation; `None` leaves the built-in default.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Tuned {
    /// Weight of the global fit's identity prior (Eq. 4).
    pub global_prior: Option<f64>,
    /// Weight of the per-patch identity fits' prior (Eq. 11).
    pub identity_prior: Option<f64>,
    /// The `global` [VT02] baseline's own identity prior.
    #[serde(default)]
    pub vt02_prior: Option<f64>,
    /// Motion fade (mm).
    pub motion_fade_mm: Option<f64>,
    /// Coarse-shape weight of the sparse step.
    pub coarse_weight: Option<f64>,
    /// λ_O (Eq. 15).
    pub lambda_overlap: Option<f64>,
    /// λ_C (Eq. 16).
    pub lambda_consistency: Option<f64>,
}

/// One scored candidate.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ValidationCandidate {
    /// Method name.
    pub method: String,
    /// Its settings (for `global-local`).
    pub settings: Tuned,
    /// Mean held-out position error (mm) over the held-out identities and scored expressions.
    pub position_error_mm: f64,
    /// Mean held-out normal error (degrees).
    pub normal_error_deg: f64,
    /// `position / position_copy + normal / normal_copy` (dimensionless; the copy of the mean
    /// motion scores 2).
    pub score: f64,
}

/// What validation chose and measured.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ValidationInfo {
    /// Identities held out in turn (each scored by a model trained without it).
    pub identities: Vec<String>,
    /// Expressions scored.
    pub expressions: Vec<String>,
    /// The chosen `global-local` settings.
    pub tuned: Tuned,
    /// The method chosen as the default.
    pub method: String,
    /// Every candidate, in the order tried (the first rows: `copy-delta`, `local-regression`).
    pub candidates: Vec<ValidationCandidate>,
    /// Per scored expression: the held-out error of `global-local` with the chosen settings.
    pub global_local_expected_error: BTreeMap<String, ExpectedError>,
    /// Seconds validation took.
    pub seconds: f64,
    /// Vertices of the (simplified) training set the validation ran on, when fewer than the
    /// model's (`None`: the model's own resolution).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertices: Option<usize>,
}

/// Default [`ValidationSettings::max_vertices`]: the ICT-FaceKit face's resolution, where
/// the full validation was measured (`docs/performance.md`).
pub const DEFAULT_MAX_VERTICES: usize = 12_000;

/// Settings of the validation at training.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ValidationSettings {
    /// Identities held out in turn (0: no validation; the default method is then
    /// `local-regression` when trained).
    pub folds: usize,
    /// Expressions scored (the most moving ones).
    pub max_expressions: usize,
    /// Above this many vertices the validation runs on a copy of the training set simplified
    /// to about this many of its own vertices ([`crate::dataset::decimate`]); the model itself
    /// is trained at full resolution (0: always at full resolution).
    pub max_vertices: usize,
    /// Candidate values per setting, tried one setting at a time (coordinate descent from
    /// the defaults).
    pub global_prior: Vec<f64>,
    /// Candidate priors of the `global` [VT02] baseline's own fit.
    pub vt02_prior: Vec<f64>,
    /// Candidate priors of the per-patch identity fits (Eq. 11; dimensionless).
    pub identity_prior: Vec<f64>,
    /// Candidate motion fades (model mm; 0: off): below about this much global-model motion the
    /// local correction fades out to the coarse shape.
    pub motion_fade_mm: Vec<f64>,
    /// Candidate weights of the coarse shape at non-marker vertices in the sparse step, relative
    /// to a marker (0: markers only, as in the paper).
    pub coarse_weight: Vec<f64>,
    /// Candidate overlap weights `λ_O` (Eq. 15; paper 0.1).
    pub lambda_overlap: Vec<f64>,
    /// Candidate subspace-consistency weights `λ_C` (Eq. 16; paper 0.3).
    pub lambda_consistency: Vec<f64>,
}

impl Default for ValidationSettings {
    fn default() -> Self {
        ValidationSettings {
            folds: 3,
            max_expressions: 5,
            max_vertices: DEFAULT_MAX_VERTICES,
            global_prior: vec![1.0, 3.0, 10.0, 30.0],
            vt02_prior: vec![0.03, 0.1, 0.3, 1.0, 3.0, 10.0],
            identity_prior: vec![0.1, 0.3, 1.0],
            motion_fade_mm: vec![0.0, 1.0, 2.0],
            coarse_weight: vec![0.3, 1.0, 3.0],
            lambda_overlap: vec![0.03, 0.1, 0.3],
            lambda_consistency: vec![0.1, 0.3, 1.0],
        }
    }
}
