//! `rigsynth eval`: held-out errors of every method, as a JSON report.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::cli::progress::spinner;
use crate::cli::synth::{parse_method, SynthFlags};
use rigsynth::dataset::load_dataset;
use rigsynth::eval::plots::{default_heatmap_pairs, heatmap_file_name, write_error_heatmap, write_report_plots, PLOT_METHODS};
use rigsynth::eval::raw::RawScanSettings;
use rigsynth::eval::{evaluate_from, NeutralInput};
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
    // Methods to evaluate: the help lists the registry.
    #[arg(long, value_delimiter = ',', value_parser = parse_method, help = methods_help())]
    pub methods: Vec<Method>,
    /// Also write PNG plots into this folder (created): bar charts of the errors per
    /// expression and per identity, and error heatmaps of a few shapes.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// End to end from raw scans: each identity's neutral is first made into a simulated raw scan
    /// (another topology on the same surface, 0.05 mm noise, an 8 mm hole in the cheek, shuffled,
    /// in cm and moved) with the model's landmarks clicked on it, registered onto the template,
    /// and the rig synthesized from the registered neutral; the report adds a `registration`
    /// block (the registered neutrals' own errors).
    #[arg(long)]
    pub raw_scans: bool,
    /// With --raw-scans: standard deviation of the landmark click noise (mm).
    #[arg(long, default_value_t = 0.3, requires = "raw_scans")]
    pub landmark_noise_mm: f64,
    /// With --raw-scans: click only these landmarks (comma-separated model landmark names;
    /// `none`: no landmarks, the automatic alignment). Default: every landmark of the model.
    /// docs/method.md lists a 15-point minimal set for ICT-FaceKit's Multi-PIE landmarks.
    #[arg(long, value_delimiter = ',', requires = "raw_scans")]
    pub landmarks: Option<Vec<String>>,
    /// With --raw-scans: seed of the scan noise, shuffle and clicks.
    #[arg(long, default_value_t = 1, requires = "raw_scans")]
    pub raw_seed: u64,
    /// End to end from scan files: each identity's scan is `<identity>.obj` (or .ply, .gltf,
    /// .glb) in this folder, with its `<scan>.landmarks.json` sidecar when it has one, in the
    /// frame of the identity's truth in the dataset; registered, synthesized and compared as
    /// with --raw-scans (the report's `registration` block names the folder and each file).
    #[arg(long, conflicts_with = "raw_scans")]
    pub scans: Option<PathBuf>,
    /// With --scans: units of the scans' coordinates (mm, cm or m).
    #[arg(long, value_parser = crate::cli::synth::parse_units, default_value = "mm", requires = "scans")]
    pub units: rigsynth::dataset::Units,
    #[command(flatten)]
    pub tuning: SynthFlags,
}

pub fn run(a: EvalArgs, quiet: bool) -> anyhow::Result<bool> {
    let t0 = Instant::now();
    a.tuning.settings()?;
    // Fail now, not after the evaluation, if the report cannot be written.
    let parent = a
        .report
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    if !parent.is_dir() {
        anyhow::bail!(
            "{}: cannot write the report: folder {} does not exist",
            a.report.display(),
            parent.display()
        );
    }
    let bar = spinner("loading", quiet);
    let model = load_model(&a.model, true)?;
    let ds = load_dataset(&a.dataset)?;
    let methods = if a.methods.is_empty() {
        Method::available_for(&model)
    } else {
        a.methods.clone()
    };
    bar.set_message(format!("evaluating {} identities", a.identities.len()));
    let settings = a.tuning.settings_for(&model)?;
    // Heatmaps of the first identity's jawOpen / mouthSmile_L / browInnerUp (else its first
    // three evaluated expressions).
    let keep = match &a.plots {
        Some(_) => {
            let evaluated: Vec<String> = ds
                .expressions
                .iter()
                .enumerate()
                .filter(|(e, n)| *e != ds.neutral && model.info.expressions.get(model.info.neutral) != Some(*n))
                .map(|(_, n)| n.clone())
                .collect();
            default_heatmap_pairs(&a.identities, &evaluated)
        }
        None => Vec::new(),
    };
    let input = if a.raw_scans {
        if !(a.landmark_noise_mm.is_finite() && a.landmark_noise_mm >= 0.0) {
            anyhow::bail!("--landmark-noise-mm must be a finite number ≥ 0, not {}", a.landmark_noise_mm);
        }
        let landmark_names = match &a.landmarks {
            Some(names) if names.iter().any(|n| n == "none") => Some(Vec::new()),
            Some(names) => {
                if let Some(bad) = names.iter().find(|n| !model.info.landmarks.contains_key(n.as_str())) {
                    anyhow::bail!(
                        "--landmarks: {bad:?} is not a landmark of the model {} (it has: {})",
                        a.model.display(),
                        model.info.landmarks.keys().cloned().collect::<Vec<_>>().join(", ")
                    );
                }
                Some(names.clone())
            }
            None => None,
        };
        NeutralInput::RawScans(RawScanSettings {
            landmark_noise_mm: a.landmark_noise_mm,
            seed: a.raw_seed,
            landmark_names,
            ..Default::default()
        })
    } else if let Some(folder) = &a.scans {
        if !folder.is_dir() {
            anyhow::bail!("--scans {}: not a folder", folder.display());
        }
        NeutralInput::ScanFolder {
            folder: folder.clone(),
            units: a.units,
        }
    } else {
        NeutralInput::Clean
    };
    let (report, kept) = evaluate_from(&model, &ds, &a.identities, &methods, &settings, &keep, &input)?;
    bar.finish_and_clear();
    rigsynth::atomic::write_file(&a.report, serde_json::to_string_pretty(&report)?.as_bytes())
        .map_err(|e| anyhow::anyhow!("{}: cannot write the report: {e}", a.report.display()))?;
    let mut plot_files = None;
    if let Some(dir) = &a.plots {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: cannot create the plots folder: {e}", dir.display()))?;
        let mut files = write_report_plots(dir, &report)?;
        for k in &kept {
            let results: Vec<(&str, Vec<[f64; 3]>)> = PLOT_METHODS
                .iter()
                .filter_map(|m| k.results.iter().find(|(n, _)| n == m).map(|(n, p)| (n.as_str(), p.clone())))
                .collect();
            if results.is_empty() {
                continue;
            }
            let path = dir.join(heatmap_file_name(&k.identity, &k.expression));
            let title = format!("{} {}: position error", k.identity, k.expression);
            write_error_heatmap(&path, &title, &ds.template, &k.truth, &results, None)?;
            files.push(path);
        }
        plot_files = Some((files.len(), dir.clone()));
    }
    for w in &report.warnings {
        eprintln!("WARNING: {w}");
    }
    say!(
        "{:<28} {:>12} {:>12} {:>8} {:>11}",
        "method",
        "position mm",
        "normal deg",
        "flipped",
        "introduced"
    );
    for m in &methods {
        if let Some(r) = report.methods.get(m.name()) {
            say!(
                "{:<28} {:>12.3} {:>12.2} {:>8} {:>11}",
                m.name(),
                r.position_error_mm,
                r.normal_error_deg,
                r.flipped_triangles,
                r.introduced_flips
            );
        }
    }
    if let Some(r) = &report.registration {
        say!(
            "registered raw scans: vertex error {:.3} mm, surface error {:.3} mm, {:.1} s each ({} identities)",
            r.vertex_error_mm,
            r.surface_error_mm,
            r.seconds,
            r.identities.len()
        );
        if let (Some(near), Some(far)) = (r.vertex_error_near_landmarks_mm, r.vertex_error_far_from_landmarks_mm) {
            say!(
                "  vertex error within {} mm of a landmark {near:.3} mm, farther {far:.3} mm",
                rigsynth::eval::raw::NEAR_LANDMARK_MM
            );
        }
    }
    if let Some((n, dir)) = plot_files {
        say!("plots: {n} PNG files in {}", dir.display());
    }
    say!("report: {} ({:.1} s)", a.report.display(), t0.elapsed().as_secs_f64());
    Ok(true)
}

/// The `--methods` help, from the method registry.
fn methods_help() -> String {
    format!(
        "Methods to evaluate, comma-separated: {} [default: all, ablations included]",
        Method::names().join(", ")
    )
}
