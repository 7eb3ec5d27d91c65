//! `rigsynth synth`: one neutral in, a full rig out.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use crate::cli::progress::spinner;
use rigsynth::mesh::io::{read_mesh, write_mesh};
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
    /// Output formats, comma-separated. Available now: obj.
    #[arg(long, value_delimiter = ',', default_value = "obj")]
    pub formats: Vec<String>,
    /// Weight of the overlap term λ_O (paper Eq. 15).
    #[arg(long, default_value_t = SynthSettings::default().solve.lambda_overlap)]
    pub lambda_overlap: f64,
    /// Weight of the subspace-consistency term λ_C (paper Eq. 16).
    #[arg(long, default_value_t = SynthSettings::default().solve.lambda_consistency)]
    pub lambda_consistency: f64,
}

pub fn parse_method(s: &str) -> Result<Method, String> {
    Method::parse(s).ok_or_else(|| format!("unknown method {s:?} (use {})", Method::ALL.map(|m| m.name()).join(", ")))
}

pub fn run(a: SynthArgs, quiet: bool) -> anyhow::Result<bool> {
    for f in &a.formats {
        if f != "obj" {
            anyhow::bail!("unknown or not yet available output format {f:?} (available: obj)");
        }
    }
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
    let dir = write_outputs(&a.out, &name, &rig, &model.info.id(), &a.neutral)?;
    bar.finish_and_clear();
    println!("wrote {} shapes to {} ({:.2} s, method {})", rig.shapes.len(), dir.display(), t0.elapsed().as_secs_f64(), a.method.name());
    Ok(true)
}

/// Writes `OUT/<name>/shapes/<expr>.obj` and `OUT/<name>/synth.json` into a temporary folder
/// that is renamed into place when complete.
fn write_outputs(out: &Path, name: &str, rig: &rigsynth::synth::Rig, model_id: &str, input: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create the output folder", out.display()))?;
    let dir = out.join(name);
    let tmp = rigsynth::atomic::temp_sibling(&dir);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    let result = (|| -> anyhow::Result<()> {
        std::fs::create_dir_all(tmp.join("shapes"))?;
        for s in &rig.shapes {
            write_mesh(&tmp.join("shapes").join(format!("{}.obj", s.name)), &rig.neutral.with_points(s.points.clone()))?;
        }
        let summary = serde_json::json!({
            "format": "rigsynth.synth-summary/1",
            "input": input.display().to_string(),
            "model": model_id,
            "method": rig.method.name(),
            "expressions": rig.shapes.iter().map(|s| s.name.clone()).collect::<Vec<_>>(),
            "seconds": rig.seconds,
            "alignment": {"scale": rig.alignment.scale, "rotation": rig.alignment.rotation, "translation": rig.alignment.translation, "rms_mm": rig.alignment_rms_mm},
            "global_fit_rms_mm": rig.global_fit_rms_mm,
            "solves": rig.shapes.iter().map(|s| serde_json::json!({"expression": s.name, "stages": s.solves.iter().map(|(stage, e, it)| serde_json::json!({"stage": stage, "energy": e, "iterations": it})).collect::<Vec<_>>()})).collect::<Vec<_>>(),
        });
        rigsynth::atomic::write_file(&tmp.join("synth.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
        rigsynth::atomic::sync_parent(&tmp.join("shapes").join("x"))?;
        if dir.exists() {
            let old = out.join(format!(".{name}.old-{}", std::process::id()));
            std::fs::rename(&dir, &old)?;
            rigsynth::atomic::commit(&tmp, &dir)?;
            std::fs::remove_dir_all(&old)?;
        } else {
            rigsynth::atomic::commit(&tmp, &dir)?;
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    Ok(dir)
}
