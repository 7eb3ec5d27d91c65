//! `rigsynth demo`: the README's main job, on the embedded procedural default — generate faces,
//! train, synthesize a full rig for a held-out identity, write its caches, and report the
//! held-out errors of the three methods.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use crate::cli::progress::spinner;
use rigsynth::cache::{write_cache, CacheRequest};
use rigsynth::dataset::procedural::{generate, GeneratorConfig};
use rigsynth::dataset::write_dataset;
use rigsynth::eval::evaluate;
use rigsynth::model::{save_model, train, TrainSettings};
use rigsynth::pipeline::stages::export::manifest_extra;
use rigsynth::synth::rig::expression_indices;
use rigsynth::synth::{synthesize, Method, ModelContext, SynthSettings};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Where everything goes (created; must not hold an earlier demo's dataset).
    #[arg(long, default_value = "rigsynth-demo")]
    pub out: PathBuf,
    /// Identities to generate (the last 4 are held out).
    #[arg(long, default_value_t = 30)]
    pub identities: usize,
    /// Expressions to generate, neutral included.
    #[arg(long, default_value_t = 21)]
    pub expressions: usize,
    /// Approximate vertex count.
    #[arg(long, default_value_t = 8000)]
    pub vertices: usize,
}

pub fn run(a: DemoArgs, quiet: bool) -> anyhow::Result<bool> {
    if a.identities < 8 {
        anyhow::bail!("--identities must be at least 8 (4 are held out)");
    }
    let t0 = Instant::now();
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create", a.out.display()))?;
    let bar = spinner("generating procedural faces", quiet);
    let ds = generate(&GeneratorConfig {
        identities: a.identities,
        expressions: a.expressions,
        vertices: a.vertices,
        seed: 1,
    })?;
    let ds_dir = a.out.join("dataset");
    if !ds_dir.exists() {
        bar.set_message("writing the dataset");
        write_dataset(&ds, &ds_dir)?;
    }
    let held: Vec<String> = ds.identities[ds.n_identities() - 4..].to_vec();
    bar.set_message("training the global-local model");
    let mut model = train(
        &ds,
        &TrainSettings {
            exclude: held.clone(),
            ..Default::default()
        },
    )?;
    let model_path = a.out.join("model.rsm");
    save_model(&mut model, &model_path)?;
    bar.set_message("evaluating on held-out identities");
    let settings = SynthSettings::default();
    let mut methods = vec![Method::default_for(&model)];
    for m in [Method::GLOBAL_LOCAL, Method::GLOBAL, Method::TRANSFER, Method::COPY_DELTA] {
        if !methods.contains(&m) {
            methods.push(m);
        }
    }
    let report = evaluate(&model, &ds, &held, &methods, &settings)?;
    let report_path = a.out.join("report.json");
    rigsynth::atomic::write_file(&report_path, serde_json::to_string_pretty(&report)?.as_bytes())?;
    bar.set_message(format!("synthesizing the rig of {}", held[0]));
    let ctx = ModelContext::new(&model, &settings.solve, settings.coarse_weight);
    let i = ds.identities.iter().position(|x| *x == held[0]).context("held-out identity")?;
    let neutral = ds.template.with_points(ds.shape_points(i, ds.neutral));
    let rig = synthesize(
        &ctx,
        &neutral,
        &expression_indices(&model, &[])?,
        Method::default_for(&model),
        &settings,
    )?;
    let rigs = a.out.join("rigs");
    std::fs::create_dir_all(&rigs)?;
    let request = CacheRequest {
        input_file: Some(ds_dir.join(&held[0]).join("neutral.obj")),
        model_id: Some(model.info.id()),
        model_hash: Some(model.info.content_hash.clone()),
        extra: manifest_extra(&rig, None),
        ..CacheRequest::new(held[0].clone())
    };
    let cache = write_cache(&rigs, &rig, &request)?;
    bar.finish_and_clear();

    say!(
        "rigsynth demo — {} identities × {} expressions × {} vertices (procedural), {} held out",
        ds.n_identities(),
        ds.n_expressions(),
        ds.n_vertices(),
        held.len()
    );
    say!("  dataset: {}", ds_dir.display());
    say!("  model:   {} ({})", model_path.display(), model.info.id());
    say!(
        "  rig of {}: {} ({} shapes: glb, usda, vat.exr, preview.png, manifest.json)",
        held[0],
        cache.dir.display(),
        rig.shapes.len()
    );
    say!("  report:  {}", report_path.display());
    say!();
    say!(
        "  held-out errors over {} identities × {} expressions:",
        held.len(),
        report.expressions.len()
    );
    say!(
        "  {:<18} {:>14} {:>14} {:>10}",
        "method",
        "position (mm)",
        "normal (deg)",
        "flipped"
    );
    for &m in &methods {
        let r = &report.methods[m.name()];
        say!(
            "  {:<18} {:>14.3} {:>14.2} {:>10}",
            m.name(),
            r.position_error_mm,
            r.normal_error_deg,
            r.flipped_triangles
        );
    }
    say!();
    say!("  done in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(true)
}
