//! Training: a dataset becomes a global model, a patch layout, a marker set and one local model
//! per patch (paper §6.1, §6.2).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::time::Instant;

use crate::dataset::Dataset;
use crate::model::global::GlobalModel;
use crate::model::local::{train_local_models, LocalModelError};
use crate::model::markers::{choose_markers, DEFAULT_MARKER_COUNT};
use crate::model::patches::{automatic_labels, PatchError, PatchLayout, DEFAULT_OVERLAP, DEFAULT_PATCH_COUNT};
use crate::model::regression::{RegressionError, RegressionSettings};
use crate::model::tucker::{Truncation, TuckerError};
use crate::model::{Model, ModelInfo, MODEL_FORMAT};

/// Training settings (all have documented defaults).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainSettings {
    /// Automatic patch count (ignored when the dataset has an artist layout).
    pub patches: usize,
    /// Marker count (ignored when the dataset lists markers).
    pub markers: usize,
    /// Patch growth for overlap, fraction of the patch's vertex count (paper: 0.2).
    pub overlap: f64,
    /// Truncation of the global model.
    pub global_truncation: Truncation,
    /// Truncation of every local model.
    pub local_truncation: Truncation,
    /// Identities left out of training.
    pub exclude: Vec<String>,
    /// Candidate weights of the global fit's prior, scored by leave-one-identity-out
    /// ([`crate::model::prior`]); empty: no selection.
    #[serde(default = "default_prior_candidates")]
    pub global_prior_candidates: Vec<f64>,
    /// Identities left out in turn for that selection (0: no selection).
    #[serde(default = "default_prior_folds")]
    pub global_prior_folds: usize,
    /// Bring every training identity into the model frame first ([`crate::model::frame`]).
    #[serde(default = "default_true")]
    pub align_identities: bool,
    /// The regional regression (`local-regression`) and its selection.
    #[serde(default)]
    pub regression: RegressionSettings,
    /// Held-out validation of the whole method (`crate::eval::validate`, run by `train`).
    #[serde(default)]
    pub validation: crate::model::validation::ValidationSettings,
}

fn default_true() -> bool {
    true
}

fn default_prior_candidates() -> Vec<f64> {
    vec![1.0, 3.0, 10.0, 30.0, 100.0]
}

fn default_prior_folds() -> usize {
    5
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            patches: DEFAULT_PATCH_COUNT,
            markers: DEFAULT_MARKER_COUNT,
            overlap: DEFAULT_OVERLAP,
            global_truncation: Truncation::default(),
            local_truncation: Truncation::default(),
            exclude: Vec::new(),
            global_prior_candidates: default_prior_candidates(),
            global_prior_folds: default_prior_folds(),
            align_identities: true,
            regression: RegressionSettings::default(),
            validation: Default::default(),
        }
    }
}

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// An identity to exclude is not in the dataset; the value is its name.
    #[error("--exclude names identity {0:?}, which the dataset does not have")]
    UnknownExclude(String),
    /// After exclusions the dataset has fewer than 2 identities or 2 expressions.
    #[error("training needs at least 2 identities and 2 expressions, got {identities} × {expressions}")]
    TooSmall {
        /// Identities left for training.
        identities: usize,
        /// Expressions of the dataset (neutral included).
        expressions: usize,
    },
    /// The HOSVD of the global model (Eq. 3) failed.
    #[error("global model: {0}")]
    Global(#[from] TuckerError),
    /// The dataset's patch layout is invalid, or no automatic one could be built (§6.2).
    #[error("patch layout: {0}")]
    Patches(#[from] PatchError),
    /// Training a patch's local model (Eq. 8) failed.
    #[error("local models: {0}")]
    Local(#[from] LocalModelError),
    /// The regional regression (`local-regression`) could not be set up or selected.
    #[error("regional regression: {0}")]
    Regression(#[from] RegressionError),
    /// A marker of the dataset is not a template vertex index.
    #[error("marker {marker} is not a template vertex (the template has {vertices})")]
    Marker {
        /// The offending marker (0-based vertex index).
        marker: u32,
        /// Vertices `#V` of the template.
        vertices: usize,
    },
}

/// The dataset without the identities named in `exclude`.
pub fn without_identities(ds: &Dataset, exclude: &[String]) -> Result<Dataset, TrainError> {
    for x in exclude {
        if !ds.identities.contains(x) {
            return Err(TrainError::UnknownExclude(x.clone()));
        }
    }
    let keep: Vec<usize> = (0..ds.n_identities()).filter(|&i| !exclude.contains(&ds.identities[i])).collect();
    let n = 3 * ds.n_vertices() * ds.n_expressions();
    let mut shapes = Vec::with_capacity(keep.len() * n);
    for &i in &keep {
        shapes.extend_from_slice(&ds.shapes[i * n..(i + 1) * n]);
    }
    Ok(Dataset {
        identities: keep.iter().map(|&i| ds.identities[i].clone()).collect(),
        shapes,
        ..ds.clone_without_shapes()
    })
}

/// Per-vertex RMS, over identities and non-neutral expressions, of the motion from the
/// identity's neutral (mm). `#V` values.
pub fn vertex_motion(ds: &Dataset) -> Vec<f64> {
    let nv = ds.n_vertices();
    let mut acc = vec![0.0f64; nv];
    let mut count = 0usize;
    for i in 0..ds.n_identities() {
        let n = ds.shape(i, ds.neutral);
        for e in (0..ds.n_expressions()).filter(|&e| e != ds.neutral) {
            let s = ds.shape(i, e);
            for v in 0..nv {
                let d: f64 = (0..3).map(|a| (s[3 * v + a] as f64 - n[3 * v + a] as f64).powi(2)).sum();
                acc[v] += d;
            }
            count += 1;
        }
    }
    acc.iter().map(|a| (a / count.max(1) as f64).sqrt()).collect()
}

/// Trains the global-local model on `ds` (minus `settings.exclude`).
pub fn train(ds: &Dataset, settings: &TrainSettings) -> Result<Model, TrainError> {
    train_from(Cow::Borrowed(ds), settings)
}

/// As [`train`]; an owned `ds` has its identities aligned in place instead of in a copy (at
/// paper scale the dataset is 1.4 GB, and the copy was the difference between the in-memory
/// and the from-files peak).
pub fn train_from(ds: Cow<'_, Dataset>, settings: &TrainSettings) -> Result<Model, TrainError> {
    let mut seconds = BTreeMap::new();
    let mut clock = Instant::now();
    // One unit per stage timed below (motion … training_folds).
    let task = crate::progress::Task::begin("training", 9);
    let mut lap = |name: &str, seconds: &mut BTreeMap<String, f64>| {
        seconds.insert(name.to_string(), clock.elapsed().as_secs_f64());
        clock = Instant::now();
        task.inc();
    };
    let ds = if settings.exclude.is_empty() {
        ds
    } else {
        Cow::Owned(without_identities(&ds, &settings.exclude)?)
    };
    if ds.n_identities() < 2 || ds.n_expressions() < 2 {
        return Err(TrainError::TooSmall {
            identities: ds.n_identities(),
            expressions: ds.n_expressions(),
        });
    }
    let nv = ds.n_vertices();
    let motion = vertex_motion(&ds);
    lap("motion", &mut seconds);
    let mut identity_alignment_mm = Vec::new();
    let held = if settings.align_identities {
        // A copy only when `ds` is borrowed.
        let mut aligned = ds.into_owned();
        let m32: Vec<f32> = motion.iter().map(|&m| m as f32).collect();
        identity_alignment_mm = crate::model::frame::align_identities(&mut aligned, &m32);
        Cow::Owned(aligned)
    } else {
        ds
    };
    let ds: &Dataset = &held;
    lap("align_identities", &mut seconds);
    tracing::info!(
        vertices = nv,
        identities = ds.n_identities(),
        expressions = ds.n_expressions(),
        "training the global model"
    );
    let global = GlobalModel::train(ds, settings.global_truncation)?;
    lap("global", &mut seconds);

    let (labels, patch_source) = match &ds.patches {
        Some(l) => (l.clone(), "dataset"),
        None => (automatic_labels(&ds.template, &motion, settings.patches)?, "automatic"),
    };
    let layout = PatchLayout::from_labels(&ds.template, &labels, settings.overlap)?;
    lap("patches", &mut seconds);
    tracing::info!(patches = layout.n_patches(), source = patch_source, "patch layout");

    let eval_vertices: Vec<u32> = ds
        .eval_vertices
        .clone()
        .filter(|v| !v.is_empty())
        .unwrap_or_else(|| (0..nv as u32).collect());
    let (markers, marker_source) = match &ds.markers {
        Some(m) => (m.clone(), "dataset"),
        None => (
            choose_markers(&ds.template.points, &motion, Some(&eval_vertices), settings.markers),
            "automatic",
        ),
    };
    if let Some(&marker) = markers.iter().find(|&&m| m as usize >= nv) {
        return Err(TrainError::Marker { marker, vertices: nv });
    }
    lap("markers", &mut seconds);

    tracing::info!(patches = layout.n_patches(), "training local models");
    let local = train_local_models(ds, &layout, settings.local_truncation)?;
    lap("local", &mut seconds);

    tracing::info!(
        folds = settings.global_prior_folds,
        "choosing the global prior (leave one identity out)"
    );
    let global_prior_scores = crate::model::prior::score_priors(
        ds,
        settings.global_truncation,
        &eval_vertices,
        &settings.global_prior_candidates,
        settings.global_prior_folds,
    );
    let global_prior = crate::model::prior::best_prior(&global_prior_scores);
    lap("global_prior", &mut seconds);

    let fold_counts = crate::model::folds::training_fold_counts(ds, &crate::mesh::triangulate::triangulate(&ds.template));
    let training_folds = fold_counts
        .iter()
        .map(|(k, l)| (k.clone(), l.iter().map(|x| x.0).collect()))
        .collect();
    let training_fold_counts = fold_counts
        .into_iter()
        .map(|(k, l)| (k, l.into_iter().map(|x| x.1).collect()))
        .collect();
    lap("training_folds", &mut seconds);

    // The shapes are not read past this point: an owned dataset (1.4 GB at paper scale) is
    // dropped before the regression's selection, once the peak of a paper-scale `train`.
    let template = ds.template.clone();
    let (identities, expressions, neutral, landmarks) = (ds.identities.clone(), ds.expressions.clone(), ds.neutral, ds.landmarks.clone());
    drop(held);

    let (regression_labels, regression) = if settings.regression.enabled && identities.len() >= 3 {
        tracing::info!("choosing the regional regression (exact leave one identity out)");
        let (labels, info) = crate::model::regression::choose(
            &global,
            &template,
            &motion,
            &eval_vertices,
            &expressions,
            neutral,
            &settings.regression,
        )?;
        (labels, Some(info))
    } else {
        (Vec::new(), None)
    };
    lap("regression", &mut seconds);

    let info = ModelInfo {
        format: MODEL_FORMAT.to_string(),
        rigsynth_version: env!("CARGO_PKG_VERSION").to_string(),
        units: "mm".to_string(),
        identities,
        expressions,
        neutral,
        landmarks,
        excluded_identities: settings.exclude.clone(),
        settings: settings.clone(),
        patch_source: patch_source.to_string(),
        marker_source: marker_source.to_string(),
        local_ranks: local.iter().map(|l| (l.rank_identity, l.rank_expression)).collect(),
        seconds,
        global_prior,
        global_prior_scores,
        training_folds: Some(training_folds),
        training_fold_counts: Some(training_fold_counts),
        default_method: None,
        validation: None,
        regression,
        identity_alignment_mm,
        content_hash: String::new(),
    };
    Ok(Model {
        info,
        template,
        global,
        layout,
        local,
        markers,
        eval_vertices,
        vertex_motion: motion.iter().map(|&m| m as f32).collect(),
        regression_labels,
    })
}
