//! `rigsynth eval`: held-out errors of every method, as a JSON report.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::cli::progress::spinner;
use crate::cli::synth::{parse_method, SynthFlags};
use rigsynth::dataset::load_dataset;
use rigsynth::eval::evaluate;
use rigsynth::model::load_model;
use rigsynth::synth::Method;

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The trained model file.
    #[arg(long)]
    pub model: PathBuf,
    /// The dataset holding the held-out identities' ground truth.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Identities to evaluate (comma-separated; they should have been left out of training).
    #[arg(long, value_delimiter = ',', required = true)]
    pub identities: Vec<String>,
    /// The report to write (JSON).
    #[arg(long)]
    pub report: PathBuf,
    /// Methods to evaluate (default: all, ablations included).
    #[arg(long, value_delimiter = ',', value_parser = parse_method)]
    pub methods: Vec<Method>,
    #[command(flatten)]
    pub tuning: SynthFlags,
}

pub fn run(a: EvalArgs, quiet: bool) -> anyhow::Result<bool> {
    let t0 = Instant::now();
    a.tuning.settings()?;
    let bar = spinner("loading", quiet);
    let model = load_model(&a.model, false)?;
    let ds = load_dataset(&a.dataset)?;
    let methods = if a.methods.is_empty() { Method::ALL.to_vec() } else { a.methods.clone() };
    bar.set_message(format!("evaluating {} identities", a.identities.len()));
    let settings = a.tuning.settings()?;
    let report = evaluate(&model, &ds, &a.identities, &methods, &settings)?;
    bar.finish_and_clear();
    rigsynth::atomic::write_file(&a.report, serde_json::to_string_pretty(&report)?.as_bytes())?;
    for w in &report.warnings {
        eprintln!("WARNING: {w}");
    }
    println!("{:<28} {:>12} {:>12} {:>8}", "method", "position mm", "normal deg", "flipped");
    for m in &methods {
        if let Some(r) = report.methods.get(m.name()) {
            println!("{:<28} {:>12.3} {:>12.2} {:>8}", m.name(), r.position_error_mm, r.normal_error_deg, r.flipped_triangles);
        }
    }
    println!("report: {} ({:.1} s)", a.report.display(), t0.elapsed().as_secs_f64());
    Ok(true)
}
