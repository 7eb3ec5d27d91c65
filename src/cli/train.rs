//! `rigsynth train`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::cli::progress::spinner;
use rigsynth::dataset::load_dataset;
use rigsynth::eval::validate::train_validated_owned;
use rigsynth::model::tucker::Truncation;
use rigsynth::model::{save_model, TrainSettings};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The dataset folder.
    #[arg(long)]
    pub dataset: PathBuf,
    /// The model file to write (conventionally .rsm; it is a safetensors file).
    #[arg(long)]
    pub out: PathBuf,
    /// Identities to leave out of training (for held-out evaluation), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub exclude: Vec<String>,
    /// Number of automatic patches (ignored when the dataset has a patch layout).
    #[arg(long, default_value_t = TrainSettings::default().patches, value_parser = crate::cli::synth::at_least_one)]
    pub patches: usize,
    /// Number of markers (ignored when the dataset lists markers).
    #[arg(long, default_value_t = TrainSettings::default().markers)]
    pub markers: usize,
    /// Patch growth for overlap, as a fraction of each patch's vertices.
    #[arg(long, default_value_t = TrainSettings::default().overlap, value_parser = overlap_fraction)]
    pub overlap: f64,
    /// Energy kept by the global model's identity and expression modes (1 = full rank).
    #[arg(long, default_value_t = 1.0, value_parser = energy_fraction)]
    pub global_energy: f64,
    /// Energy kept by every local model's identity and expression modes (1 = full rank).
    #[arg(long, default_value_t = 1.0, value_parser = energy_fraction)]
    pub local_energy: f64,
    /// Identities left out in turn to choose the global fit's prior (0: no choice; synthesis
    /// then uses its default).
    #[arg(long, default_value_t = TrainSettings::default().global_prior_folds)]
    pub prior_folds: usize,
    /// Identities held out in turn by the validation of the whole method, which chooses the
    /// default method and global-local's settings (0: no validation).
    #[arg(long, default_value_t = TrainSettings::default().validation.folds)]
    pub validation_folds: usize,
    /// Expressions scored by that validation (the most moving).
    #[arg(long, default_value_t = TrainSettings::default().validation.max_expressions, value_parser = crate::cli::synth::at_least_one)]
    pub validation_expressions: usize,
    /// Above this many vertices, the validation runs on a copy of the training set simplified
    /// to about this many of its own vertices; the model itself is trained at full resolution
    /// (0: always at full resolution).
    #[arg(long, default_value_t = TrainSettings::default().validation.max_vertices)]
    pub validation_vertices: usize,
    /// Train no regional regression (the model then has no local-regression).
    #[arg(long)]
    pub no_regression: bool,
    /// Expressions the regression's selection scores (the most moving; 0: all).
    #[arg(long, default_value_t = TrainSettings::default().regression.max_expressions)]
    pub regression_expressions: usize,
    /// Identities the regression's selection scores (spread over the training set; 0: all).
    #[arg(long, default_value_t = TrainSettings::default().regression.max_identities)]
    pub regression_identities: usize,
    /// Above this many mesh vertices, the regression's selection scores vertices spread so
    /// that their prediction needs about this many (0: every evaluated vertex).
    #[arg(long, default_value_t = TrainSettings::default().regression.max_vertices)]
    pub regression_vertices: usize,
}

/// A fraction in (0, 1].
fn energy_fraction(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("expected a fraction in (0, 1], got {s:?}")),
    }
}

/// A growth fraction in [0, 2].
fn overlap_fraction(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=2.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a fraction in [0, 2], got {s:?}")),
    }
}

pub fn run(a: TrainArgs, quiet: bool) -> anyhow::Result<bool> {
    let t0 = Instant::now();
    let bar = spinner("reading the dataset", quiet);
    let ds = load_dataset(&a.dataset)?;
    let dataset_name = a.dataset.display().to_string();
    let settings = TrainSettings {
        patches: a.patches,
        markers: a.markers,
        overlap: a.overlap,
        global_truncation: Truncation {
            identity_energy: a.global_energy,
            expression_energy: a.global_energy,
        },
        local_truncation: Truncation {
            identity_energy: a.local_energy,
            expression_energy: a.local_energy,
        },
        exclude: a.exclude.clone(),
        global_prior_folds: a.prior_folds,
        ..TrainSettings::default()
    };
    let mut settings = settings;
    settings.validation.folds = a.validation_folds;
    settings.validation.max_expressions = a.validation_expressions;
    settings.validation.max_vertices = a.validation_vertices;
    settings.regression.enabled = !a.no_regression;
    settings.regression.max_expressions = a.regression_expressions;
    settings.regression.max_identities = a.regression_identities;
    settings.regression.max_vertices = a.regression_vertices;
    bar.set_message("training");
    // The dataset is consumed: aligned in place, and freed before the model file is assembled.
    let mut model = train_validated_owned(ds, &settings).map_err(|e| anyhow::anyhow!("{dataset_name}: cannot train: {e}"))?;
    bar.set_message("writing the model");
    save_model(&mut model, &a.out)?;
    bar.finish_and_clear();
    let g = &model.global.tucker;
    say!(
        "wrote {} ({}): {} identities × {} expressions, {} vertices; global ranks {} × {}; {} patches; {} markers ({:.1} s)",
        a.out.display(),
        model.info.id(),
        model.n_identities(),
        model.n_expressions(),
        model.n_vertices(),
        g.rank_identity(),
        g.rank_expression(),
        model.layout.n_patches(),
        model.markers.len(),
        t0.elapsed().as_secs_f64()
    );
    if !a.exclude.is_empty() {
        say!("held out: {}", a.exclude.join(", "));
    }
    if let Some(p) = model.info.global_prior {
        let scores: Vec<String> = model
            .info
            .global_prior_scores
            .iter()
            .map(|c| format!("{}: {:.3} mm", c.prior, c.held_out_mm))
            .collect();
        say!(
            "global prior {p} (leave-one-identity-out coarse-motion error: {})",
            scores.join(", ")
        );
    }
    for line in crate::cli::choices::choice_lines(&model) {
        say!("{line}");
    }
    Ok(true)
}
