//! `rigsynth model info`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use rigsynth::model::load_model;

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Print what a model file holds; with --verify, recompute its content hash.
    Info(InfoArgs),
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The model file.
    pub model: PathBuf,
    /// Recompute the content hash and fail if it differs.
    #[arg(long)]
    pub verify: bool,
    /// Print the model's metadata as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: ModelCommand) -> anyhow::Result<bool> {
    let ModelCommand::Info(a) = cmd;
    let model = load_model(&a.model, a.verify)?;
    if a.json {
        out!("{}", serde_json::to_string_pretty(&model.info)?);
        return Ok(true);
    }
    let g = &model.global.tucker;
    out!("model {} ({})", a.model.display(), model.info.id());
    out!(
        "  format {}, trained by rigsynth {}",
        model.info.format,
        model.info.rigsynth_version
    );
    out!(
        "  {} vertices, {} faces, UVs: {}",
        model.n_vertices(),
        model.template.n_faces(),
        if model.template.uvs.is_some() { "yes" } else { "no" }
    );
    out!(
        "  {} identities × {} expressions (neutral: {})",
        model.n_identities(),
        model.n_expressions(),
        model.info.expressions[model.info.neutral]
    );
    out!("  global ranks: identity {}, expression {}", g.rank_identity(), g.rank_expression());
    out!(
        "  {} patches ({}), {} markers ({})",
        model.layout.n_patches(),
        model.info.patch_source,
        model.markers.len(),
        model.info.marker_source
    );
    if !model.info.excluded_identities.is_empty() {
        out!("  held out: {}", model.info.excluded_identities.join(", "));
    }
    out!("  expressions: {}", model.info.expressions.join(", "));
    match model.info.global_prior {
        Some(p) => out!("  global prior λ = {p} (chosen at training by leave-one-identity-out)"),
        None => out!("  global prior: not chosen at training (synthesis uses its default)"),
    }
    match &model.info.training_folds {
        Some(f) => out!(
            "  training folds: {} triangle folds over {} expressions (kept by the fold guard)",
            f.values().map(Vec::len).sum::<usize>(),
            f.values().filter(|v| !v.is_empty()).count()
        ),
        None => out!("  training folds: not recorded (model from before the fold guard; the guard is off)"),
    }
    for line in crate::cli::choices::choice_lines(&model) {
        out!("  {line}");
    }
    let landmarks: Vec<&str> = model.info.landmarks.keys().map(|k| k.as_str()).collect();
    out!(
        "  landmarks ({}, the names a <scan>.landmarks.json may use): {}",
        landmarks.len(),
        if landmarks.is_empty() {
            "none".to_string()
        } else {
            landmarks.join(", ")
        }
    );
    if a.verify {
        out!("  content hash verified: {}", model.info.content_hash);
    }
    Ok(true)
}
