//! The global-local multilinear model (paper §6.1, §6.2): training and the model file.
//!
//! * [`tucker`]: HOSVD of a 3-mode tensor (Eq. 3, Eq. 8).
//! * [`global`]: the whole-face multilinear model.
//! * [`patches`]: the patch layout with overlap and blend weights.
//! * [`markers`]: the sparse sample vertices.
//! * [`local`]: the per-patch multilinear models.
//! * [`train`]: dataset → [`Model`]; [`file`]: the versioned, memory-mappable model file.

pub mod buffer;
pub mod expected;
pub mod file;
pub mod folds;
pub mod frame;
pub mod global;
pub mod global_fit;
pub mod local;
pub mod markers;
pub mod patches;
pub mod prior;
pub mod regression;
pub mod train;
pub mod tucker;
pub mod validation;

use std::collections::BTreeMap;

use crate::mesh::Mesh;

pub use file::{load_model, parse_model, save_model, ModelFileError, MODEL_FORMAT};
pub use train::{train, TrainError, TrainSettings};

/// Everything about a model that is not a big array: names, settings, provenance.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ModelInfo {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// rigsynth version that trained the model.
    pub rigsynth_version: String,
    /// Units of every length in the model: always "mm".
    pub units: String,
    /// Training identities, in tensor order.
    pub identities: Vec<String>,
    /// Expressions, in tensor order.
    pub expressions: Vec<String>,
    /// Index of the neutral expression.
    pub neutral: usize,
    /// Named template vertices.
    pub landmarks: BTreeMap<String, u32>,
    /// Identities of the dataset left out of training (`train --exclude`).
    pub excluded_identities: Vec<String>,
    /// Settings the model was trained with.
    pub settings: TrainSettings,
    /// Where the patch layout and markers came from: "dataset" or "automatic".
    pub patch_source: String,
    /// Where the markers (Eq. 7's sparse samples) came from: "dataset" (the dataset's
    /// `markers`) or "automatic" ([`markers::choose_markers`]).
    pub marker_source: String,
    /// Per patch: kept local (identity, expression) ranks.
    pub local_ranks: Vec<(usize, usize)>,
    /// Seconds per training stage.
    pub seconds: BTreeMap<String, f64>,
    /// The global fit's prior weight chosen by leave-one-identity-out at training
    /// ([`prior`]); `None` for models trained without the selection (synthesis then uses
    /// `model::global_fit::DEFAULT_GLOBAL_PRIOR`).
    #[serde(default)]
    pub global_prior: Option<f64>,
    /// The selection's scores.
    #[serde(default)]
    pub global_prior_scores: Vec<prior::PriorCandidate>,
    /// Per expression: the template triangles (fan triangulation) some training identity folds
    /// (turned > 90° from its own neutral) — [`folds`]; the fold guard of synthesis keeps
    /// these. `None` for models trained before it existed (the guard is then off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_folds: Option<BTreeMap<String, Vec<u32>>>,
    /// Per expression, parallel to `training_folds`: how many training identities fold each
    /// listed triangle (`None` for models trained before it existed: every listed fold counts
    /// as known).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training_fold_counts: Option<BTreeMap<String, Vec<u32>>>,
    /// The method `synth` uses when none is asked for, chosen at training by held-out
    /// validation (`None`: `local-regression` when trained, else `global-local`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub default_method: Option<String>,
    /// Training's held-out validation of the whole method ([`validation`]); `None` when it
    /// was not run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<validation::ValidationInfo>,
    /// The regional regression's selection (`local-regression`, [`regression`]); `None` for
    /// models trained without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regression: Option<regression::RegressionInfo>,
    /// RMS distance the training identities' neutrals moved when brought into the model frame
    /// ([`frame::align_identities`]), mm; empty when they were not aligned.
    #[serde(default)]
    pub identity_alignment_mm: Vec<f64>,
    /// sha256 (hex) of the model content; filled in when saved or loaded.
    #[serde(default)]
    pub content_hash: String,
}

impl ModelInfo {
    /// Short model id: "rsm-" and the first 12 hex digits of the content hash.
    pub fn id(&self) -> String {
        format!("rsm-{}", &self.content_hash.get(..12).unwrap_or(&self.content_hash))
    }
}

/// A trained global-local model.
#[derive(Clone, Debug)]
pub struct Model {
    /// Everything that is not an array: names, settings, selections, the content hash (the
    /// file's `rigsynth` metadata).
    pub info: ModelInfo,
    /// Topology, UVs, and the template points (mm).
    pub template: Mesh,
    /// The global multilinear model.
    pub global: global::GlobalModel,
    /// The patch layout.
    pub layout: patches::PatchLayout,
    /// One local model per patch.
    pub local: Vec<local::LocalModel>,
    /// Sparse sample vertices (Eq. 7).
    pub markers: Vec<u32>,
    /// Vertices errors are measured on.
    pub eval_vertices: Vec<u32>,
    /// `#V` RMS expression motion per vertex over the training data (mm): small values mark
    /// the vertices that barely move, used to align new faces to the model frame.
    pub vertex_motion: Vec<f32>,
    /// Region labels of the regional regression, per layout `#V` values (empty without it).
    pub regression_labels: Vec<Vec<u32>>,
}

impl Model {
    /// Number of template vertices.
    pub fn n_vertices(&self) -> usize {
        self.template.n_vertices()
    }
    /// Number of training identities.
    pub fn n_identities(&self) -> usize {
        self.info.identities.len()
    }
    /// Number of expressions.
    pub fn n_expressions(&self) -> usize {
        self.info.expressions.len()
    }
}
