//! `rigsynth synth`: one neutral in, a full rig out.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use crate::cli::progress::spinner;
use rigsynth::cache::{write_cache, CacheFormat, CacheRequest};
use rigsynth::dataset::Units;
use rigsynth::mesh::io::read_mesh;
use rigsynth::model::load_model;
use rigsynth::synth::rig::expression_indices;
use rigsynth::synth::{synthesize, Method, ModelContext, SynthSettings};

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// The trained model file.
    #[arg(long)]
    pub model: PathBuf,
    /// The neutral face: a mesh in the model template's topology (.obj, .ply, .gltf, .glb), in any
    /// rigid pose, scale and units.
    #[arg(long)]
    pub neutral: PathBuf,
    /// Output folder; the rig goes to OUT/<name of the neutral file>/.
    #[arg(long)]
    pub out: PathBuf,
    /// Synthesis method.
    #[arg(long, default_value = "global-local", value_parser = parse_method)]
    pub method: Method,
    /// Only these expressions (comma-separated model names); default: all.
    #[arg(long, value_delimiter = ',')]
    pub expressions: Vec<String>,
    /// Cache formats, comma-separated: glb, gltf, usda, exr, obj, preview (the manifest is
    /// always written).
    #[arg(long, default_value = "glb,usda,exr,preview")]
    pub formats: String,
    /// Units of the neutral's coordinates (recorded in the caches: glTF is written in metres,
    /// USD with metersPerUnit).
    #[arg(long, default_value = "mm", value_parser = parse_units)]
    pub units: Units,
    /// Weight of the overlap term λ_O (paper Eq. 15).
    #[arg(long, default_value_t = SynthSettings::default().solve.lambda_overlap)]
    pub lambda_overlap: f64,
    /// Weight of the subspace-consistency term λ_C (paper Eq. 16).
    #[arg(long, default_value_t = SynthSettings::default().solve.lambda_consistency)]
    pub lambda_consistency: f64,
}

pub fn parse_units(s: &str) -> Result<Units, String> {
    Units::parse(s).ok_or_else(|| format!("unknown units {s:?} (use mm, cm or m)"))
}

pub fn parse_method(s: &str) -> Result<Method, String> {
    Method::parse(s).ok_or_else(|| format!("unknown method {s:?} (use {})", Method::ALL.map(|m| m.name()).join(", ")))
}

pub fn run(a: SynthArgs, quiet: bool) -> anyhow::Result<bool> {
    let formats = CacheFormat::parse_list(&a.formats)?;
    let t0 = Instant::now();
    let bar = spinner("loading the model", quiet);
    let model = load_model(&a.model, false)?;
    let neutral = read_mesh(&a.neutral)?;
    let mut settings = SynthSettings::default();
    settings.solve.lambda_overlap = a.lambda_overlap;
    settings.solve.lambda_consistency = a.lambda_consistency;
    let expressions = expression_indices(&model, &a.expressions)?;
    bar.set_message(format!("synthesizing {} expressions", expressions.len()));
    let ctx = ModelContext::new(&model, &settings.solve, settings.coarse_weight);
    let rig = synthesize(&ctx, &neutral, &expressions, a.method, &settings).with_context(|| format!("{}: cannot synthesize", a.neutral.display()))?;
    bar.set_message("writing");
    let name = a.neutral.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "rig".into());
    let request = CacheRequest {
        formats,
        units: a.units,
        input_file: Some(a.neutral.clone()),
        model_id: Some(model.info.id()),
        model_hash: Some(model.info.content_hash.clone()),
        extra: diagnostics(&rig),
        ..CacheRequest::new(name)
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let dir = write_cache(&a.out, &rig, &request)?.dir;
    bar.finish_and_clear();
    println!("wrote {} shapes to {} ({:.2} s, method {})", rig.shapes.len(), dir.display(), t0.elapsed().as_secs_f64(), a.method.name());
    Ok(true)
}

/// The solver diagnostics and alignment of a rig, as recorded in the cache manifest.
pub fn diagnostics(rig: &rigsynth::synth::Rig) -> serde_json::Value {
    serde_json::json!({
        "alignment": {"scale": rig.alignment.scale, "rotation": rig.alignment.rotation, "translation": rig.alignment.translation, "rms_mm": rig.alignment_rms_mm},
        "global_fit_rms_mm": rig.global_fit_rms_mm,
        "solves": rig.shapes.iter().map(|s| serde_json::json!({
            "expression": s.name,
            "stages": s.solves.iter().map(|(stage, e, it)| serde_json::json!({"stage": stage, "energy": e, "iterations": it})).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}
