//! `rigsynth register`: a neutral scan in any pose, scale and topology → the same face in the
//! model template's topology (the scan's frame and units), with a JSON report beside it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use crate::cli::progress::spinner;
use crate::cli::synth::parse_units;
use rigsynth::dataset::Units;
use rigsynth::mesh::io::ply::write_ply;
use rigsynth::mesh::io::{read_mesh, write_mesh, MeshFormat};
use rigsynth::model::load_model;
use rigsynth::register::{
    read_landmarks, register, sidecar_landmarks, similarity_report, RegisterError, RegisterSettings, RegistrationReport,
};

#[derive(Debug, Args)]
pub struct RegisterArgs {
    /// The trained model file.
    #[arg(long)]
    pub model: PathBuf,
    /// The scan: any mesh (.obj, .ply, .gltf, .glb), any topology, pose, scale.
    #[arg(long)]
    pub scan: PathBuf,
    /// Landmarks (rigsynth.landmarks/1); default: <scan>.landmarks.json beside the scan, when
    /// present; without landmarks an automatic initialisation is tried.
    #[arg(long)]
    pub landmarks: Option<PathBuf>,
    /// The registered mesh (.obj or .ply); the report goes to <out>.report.json.
    #[arg(long, value_parser = parse_out)]
    pub out: PathBuf,
    /// Units of the scan's coordinates.
    #[arg(long, default_value = "mm", value_parser = parse_units)]
    pub units: Units,
}

/// An output mesh path: .obj or .ply (usage error otherwise).
fn parse_out(s: &str) -> Result<PathBuf, String> {
    let p = PathBuf::from(s);
    match MeshFormat::from_path(&p) {
        Some(MeshFormat::Obj | MeshFormat::Ply) => Ok(p),
        _ => Err(format!("{s:?}: the registered mesh is written as .obj or .ply")),
    }
}

/// `<out>.report.json` beside the registered mesh.
pub fn report_path(out: &Path) -> PathBuf {
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    out.with_file_name(format!("{name}.report.json"))
}

fn write_report(path: &Path, report: &RegistrationReport) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(report)?;
    rigsynth::atomic::write_file(path, text.as_bytes()).with_context(|| format!("{}: cannot write the report", path.display()))
}

pub fn run(a: RegisterArgs, quiet: bool) -> anyhow::Result<bool> {
    let t0 = Instant::now();
    let bar = spinner("loading the model", quiet);
    let model = load_model(&a.model, true)?;
    let scan = read_mesh(&a.scan)?;
    let landmarks = match &a.landmarks {
        Some(p) => Some(read_landmarks(p)?),
        None => sidecar_landmarks(&a.scan)?,
    };
    let settings = RegisterSettings {
        scan_units: a.units,
        ..Default::default()
    };
    let report_file = report_path(&a.out);
    bar.set_message("registering");
    let (mesh, report) = if scan.same_topology(&model.template) {
        let report = similarity_report(&model, &scan, &settings).with_context(|| format!("{}: cannot align the scan", a.scan.display()))?;
        (scan, report)
    } else {
        match register(&model, &scan, landmarks.as_ref(), &settings) {
            Ok(r) => (r.mesh, r.report),
            Err(e @ RegisterError::Quality { .. }) => {
                bar.finish_and_clear();
                if let Some(r) = e.report() {
                    write_report(&report_file, r)?;
                }
                eprintln!("error: {}: {e} (report: {})", a.scan.display(), report_file.display());
                return Ok(false);
            }
            Err(e) => return Err(anyhow::Error::new(e).context(format!("{}: cannot register the scan", a.scan.display()))),
        }
    };
    match MeshFormat::from_path(&a.out) {
        Some(MeshFormat::Ply) => write_ply(&a.out, &mesh)?,
        _ => write_mesh(&a.out, &mesh)?,
    }
    write_report(&report_file, &report)?;
    bar.finish_and_clear();
    let init = report.init.as_ref().map(|i| i.method.as_str()).unwrap_or("similarity");
    match &report.quality {
        Some(q) => say!(
            "wrote {} ({} vertices, init {init}; result→scan {:.3} mm mean / {:.3} mm p95, coverage {:.1}%) and {} in {:.2} s",
            a.out.display(),
            mesh.n_vertices(),
            q.result_to_scan_mean_mm,
            q.result_to_scan_p95_mm,
            100.0 * q.coverage,
            report_file.display(),
            t0.elapsed().as_secs_f64()
        ),
        None => say!(
            "wrote {} (already in the template's topology; similarity only) and {} in {:.2} s",
            a.out.display(),
            report_file.display(),
            t0.elapsed().as_secs_f64()
        ),
    }
    Ok(true)
}
