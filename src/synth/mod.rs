//! Expression synthesis (paper §6): a full, identity-specific rig from one neutral.
//!
//! * [`align`]: input frame ↔ model frame (robust similarity).
//! * [`crate::model::global_fit`]: Eq. 4–6; the sampling of Eq. 7 is [`context`]'s.
//! * [`local_identity`]: local expression (Eq. 10) and identity (Eq. 11–12) models.
//! * [`local_solve`]: the energy of Eq. 13–16. [`reconstruct`]: the patch blend.
//! * [`fade`]: the local corrections confined to where the face moves; [`guard`]: no folds
//!   the training data does not show.
//! * [`transfer`]: the [SP04] baseline.
//! * [`context`]: what the methods share (per model, per target, the shared steps);
//!   [`methods`]: one file per method and ablation, and their registry.
//! * [`rig`]: the whole rig for one neutral, every expression in parallel.

pub mod align;
pub mod context;
pub mod fade;
pub mod guard;
pub mod local_identity;
pub mod local_solve;
pub mod methods;
pub(crate) mod patch_moments;
pub mod quality;
pub mod reconstruct;
pub mod rig;
pub mod transfer;

pub use context::{DenseConstraints, ExpressionForm, ExpressionResult, IdentityForm, ModelContext, TargetContext};
pub use methods::{finish_expression, start_expression, synthesize_expression, Method, SynthMethod};
pub use rig::{synthesize, Rig, RigShape};

use crate::mesh::procrustes::ProcrustesError;

/// Settings of the synthesis (all defaults documented in `docs/method.md`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SynthSettings {
    /// Weight of the identity prior of the global fit (Eq. 4), dimensionless; `None`: the
    /// model's own (chosen at training, `ModelInfo::global_prior`), else
    /// [`crate::model::global_fit::DEFAULT_GLOBAL_PRIOR`].
    pub global_prior: Option<f64>,
    /// Weight of the identity prior of the `global` [VT02] baseline's own fit; `None`: the
    /// model's validated one (`ModelInfo::validation`), else the same as `global_prior`.
    #[serde(default)]
    pub vt02_prior: Option<f64>,
    /// Weight of the prior of the per-patch identity fits (Eq. 11), dimensionless.
    pub identity_prior: f64,
    /// Keep the part of the target's neutral no training identity explains in every expression.
    pub keep_identity_residual: bool,
    /// What the dense sampling hands the local identity solve.
    pub dense_constraints: DenseConstraints,
    /// How the sparse step uses the local expression models.
    pub expression_form: ExpressionForm,
    /// How the local identity models (Eq. 12) are parametrised.
    pub identity_form: IdentityForm,
    /// Weight, relative to a marker, of the global model's coarse shape at every other vertex in
    /// the sparse step (0 = markers only, as in the paper).
    pub coarse_weight: f64,
    /// `global-local` only: below about this much motion of the global model (model mm) the
    /// local correction fades out to the coarse shape ([`fade`]); 0 = off.
    #[serde(default = "default_motion_fade")]
    pub motion_fade_mm: f64,
    /// `global-local` only: rounds of the fold guard ([`guard`]); 0 = off.
    #[serde(default = "default_fold_guard")]
    pub fold_guard_rounds: usize,
    /// The local solves (Eq. 13–16).
    pub solve: local_solve::SolveSettings,
}

fn default_motion_fade() -> f64 {
    fade::DEFAULT_MOTION_FADE_MM
}

fn default_fold_guard() -> usize {
    guard::DEFAULT_FOLD_GUARD_ROUNDS
}

impl Default for SynthSettings {
    fn default() -> Self {
        SynthSettings {
            global_prior: None,
            vt02_prior: None,
            identity_prior: local_identity::DEFAULT_IDENTITY_PRIOR,
            keep_identity_residual: true,
            dense_constraints: DenseConstraints::Motion,
            expression_form: ExpressionForm::Motion,
            identity_form: IdentityForm::Motion,
            coarse_weight: 1.0,
            motion_fade_mm: fade::DEFAULT_MOTION_FADE_MM,
            fold_guard_rounds: guard::DEFAULT_FOLD_GUARD_ROUNDS,
            solve: local_solve::SolveSettings::default(),
        }
    }
}

impl SynthSettings {
    /// The defaults with `model`'s validated values (`ModelInfo::validation`, chosen at
    /// training by held-out validation of `global-local`) in place.
    pub fn for_model(model: &crate::model::Model) -> SynthSettings {
        match model.info.validation.as_ref() {
            Some(v) => SynthSettings::with_tuned(&v.tuned),
            None => SynthSettings::default(),
        }
    }

    /// These settings for another model: every tunable value `overrides` sets (the command
    /// line's) kept, the others from `model`'s validated values (or the defaults); the rest of
    /// these settings unchanged. The daemon calls it when it switches to a new model file.
    pub fn retuned_for(&self, model: &crate::model::Model, overrides: &crate::model::validation::Tuned) -> SynthSettings {
        let validated = model.info.validation.as_ref().map(|v| v.tuned.clone()).unwrap_or_default();
        self.tuned(overrides, &validated)
    }

    /// The defaults with the values `t` sets in place.
    pub fn with_tuned(t: &crate::model::validation::Tuned) -> SynthSettings {
        SynthSettings::default().tuned(t, &crate::model::validation::Tuned::default())
    }

    /// These settings with every tunable value taken from `first`, else `then`, else the
    /// built-in default.
    fn tuned(&self, first: &crate::model::validation::Tuned, then: &crate::model::validation::Tuned) -> SynthSettings {
        let d = SynthSettings::default();
        let mut s = self.clone();
        s.global_prior = first.global_prior.or(then.global_prior).or(d.global_prior);
        s.vt02_prior = first.vt02_prior.or(then.vt02_prior).or(d.vt02_prior);
        s.identity_prior = first.identity_prior.or(then.identity_prior).unwrap_or(d.identity_prior);
        s.motion_fade_mm = first.motion_fade_mm.or(then.motion_fade_mm).unwrap_or(d.motion_fade_mm);
        s.coarse_weight = first.coarse_weight.or(then.coarse_weight).unwrap_or(d.coarse_weight);
        s.solve.lambda_overlap = first.lambda_overlap.or(then.lambda_overlap).unwrap_or(d.solve.lambda_overlap);
        s.solve.lambda_consistency = first
            .lambda_consistency
            .or(then.lambda_consistency)
            .unwrap_or(d.solve.lambda_consistency);
        s
    }
}

/// Errors of the synthesis.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// The neutral's vertex count differs from the model template's `#V` (a scan not yet
    /// registered to the template).
    #[error("the neutral has {got} vertices but the model's template has {want}: a scan in another topology needs registration first (`rigsynth::register::to_template`, `rigsynth register`; `synth` and `batch` do it themselves)")]
    VertexCount {
        /// Number of vertices of the neutral.
        got: usize,
        /// Number of vertices `#V` of the model's template.
        want: usize,
    },
    /// The neutral has the template's `#V` but other faces (face offsets or indices differ).
    #[error("the neutral's faces differ from the model template's: a scan in another topology needs registration first (`rigsynth::register::to_template`, `rigsynth register`)")]
    Topology,
    /// A coordinate of the neutral is NaN or infinite; the value is the first such vertex
    /// (0-based).
    #[error("the neutral has a NaN or infinite coordinate at vertex {0}")]
    NonFinite(usize),
    /// Faces of the neutral have no defined normal (zero area, or collapsed to a line).
    #[error("the neutral has {count} degenerate (zero-area) faces, e.g. face {first}")]
    DegenerateFaces {
        /// Number of degenerate faces.
        count: usize,
        /// Index (0-based) of the first degenerate face.
        first: usize,
    },
    /// A requested expression name is not one of the model's expressions.
    #[error("unknown expression {name:?} (the model has: {known})")]
    UnknownExpression {
        /// The name requested.
        name: String,
        /// The model's expression names, comma-separated, in model order.
        known: String,
    },
    /// A Procrustes alignment failed: the robust alignment of the neutral onto the model frame,
    /// or a patch's alignment in the local identity fit (Eq. 11).
    #[error("cannot align the neutral to the model: {0}")]
    Align(#[from] ProcrustesError),
    /// The global identity fit of the neutral (Eq. 4) failed.
    #[error("global fit: {0}")]
    GlobalFit(#[from] crate::model::global_fit::GlobalFitError),
    /// A joint local solve (Eq. 13–16) failed or diverged.
    #[error("{0}")]
    Solve(#[from] local_solve::SolveError),
    /// The deformation transfer baseline [SP04] could not be set up or solved.
    #[error("{0}")]
    Transfer(#[from] transfer::TransferError),
    /// `local-regression` was asked of a model that has no regional regression.
    #[error("this model has no regional regression (trained with it disabled, or before it existed): retrain it for local-regression, or pick another --method")]
    NoRegression,
    /// Internal error: a method used a per-target stage that was not prepared for it; the value
    /// names the stage.
    #[error("internal: {0} was not prepared for this method")]
    NotPrepared(&'static str),
    /// A synthesized shape has a NaN or infinite point.
    #[error("the result for expression {expression} is not finite (the solve diverged)")]
    NotFinite {
        /// Name of the expression whose result is not finite.
        expression: String,
    },
}

impl From<crate::sparse::SparseError> for SynthError {
    fn from(e: crate::sparse::SparseError) -> Self {
        SynthError::Solve(local_solve::SolveError::Sparse(e))
    }
}
