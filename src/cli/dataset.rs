//! `rigsynth dataset synth` and `rigsynth dataset check`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::cli::progress::spinner;
use rigsynth::dataset::procedural::{generate, GeneratorConfig};
use rigsynth::dataset::stats::{expression_identity_variation_mm, expression_motion_mm, identity_spread_mm};
use rigsynth::dataset::{check_dataset, write_dataset};

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Generate a procedural dataset of faces (identities × expressions) in the rigsynth.dataset/1 layout.
    Synth(SynthArgs),
    /// Validate a dataset folder and print a summary; exit 1 when there are problems.
    Check(CheckArgs),
    /// Assemble a realistic dataset from ICT-FaceKit's skin model (random identities from its PCA
    /// modes, identity-specific expressions; see docs/results.md).
    Ict(IctArgs),
}

#[derive(Debug, Args)]
pub struct IctArgs {
    /// The ICT-FaceKit folder (template.obj, meta.json, *_f32.bin) [default: $RIGSYNTH_ICT, else
    /// ../shared/data/ict-facekit from the working folder, else beside the repository the
    /// binary was built from].
    #[arg(long)]
    pub ict: Option<PathBuf>,
    /// The expressions besides the neutral: `default` (23, the ones the results tables use),
    /// `all` (every one of ICT-FaceKit's 53), or a comma list of ICT names (`jawOpen,eyeBlink_L`).
    #[arg(long, default_value = "default")]
    pub expressions: String,
    /// Output folder (must not exist, or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of random identities.
    #[arg(long, default_value_t = 40)]
    pub identities: usize,
    /// Random seed.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// The law that makes the identity-specific expressions (docs/results.md: the families).
    #[arg(long, value_enum, default_value_t = rigsynth::dataset::ict_laws::IctLaw::Anatomy)]
    pub law: rigsynth::dataset::ict_laws::IctLaw,
}

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Output folder (must not exist, or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of identities.
    #[arg(long, default_value_t = GeneratorConfig::default().identities)]
    pub identities: usize,
    /// Number of expressions, neutral included.
    #[arg(long, default_value_t = GeneratorConfig::default().expressions)]
    pub expressions: usize,
    /// Approximate vertex count of every mesh.
    #[arg(long, default_value_t = GeneratorConfig::default().vertices)]
    pub vertices: usize,
    /// Random seed (same seed, same dataset).
    #[arg(long, default_value_t = GeneratorConfig::default().seed)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The dataset folder (with dataset.json).
    pub dir: PathBuf,
}

pub fn run(cmd: DatasetCommand, quiet: bool) -> anyhow::Result<bool> {
    match cmd {
        DatasetCommand::Synth(a) => {
            let t0 = Instant::now();
            let cfg = GeneratorConfig {
                identities: a.identities,
                expressions: a.expressions,
                vertices: a.vertices,
                seed: a.seed,
            };
            let bar = spinner("generating faces", quiet);
            let ds = generate(&cfg).context("cannot generate the dataset")?;
            bar.set_message(format!("writing {} meshes", ds.n_identities() * ds.n_expressions()));
            write_dataset(&ds, &a.out)?;
            bar.finish_and_clear();
            say!(
                "wrote {}: {} identities × {} expressions, {} vertices, {} faces ({:.1} s)",
                a.out.display(),
                ds.n_identities(),
                ds.n_expressions(),
                ds.n_vertices(),
                ds.template.n_faces(),
                t0.elapsed().as_secs_f64()
            );
            Ok(true)
        }
        DatasetCommand::Ict(a) => {
            use rigsynth::dataset::ict;
            const FILES: &str = "template.obj, meta.json, identity_modes_skin_f32.bin, expression_deltas_skin_f32.bin";
            let dir = match &a.ict {
                Some(d) if ict::available(d) => d.clone(),
                Some(d) => anyhow::bail!("{}: no ICT-FaceKit data ({FILES})", d.display()),
                None => {
                    let tried = ict::candidate_dirs();
                    match tried.iter().find(|d| ict::available(d)) {
                        Some(d) => d.clone(),
                        None => anyhow::bail!(
                            "no ICT-FaceKit data ({FILES}) in {}; name the folder with --ict",
                            tried.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
                        ),
                    }
                }
            };
            let all = ict::expression_names(&dir)?;
            let wanted: Vec<String> = match a.expressions.as_str() {
                "default" => ict::DEFAULT_EXPRESSIONS.iter().map(|s| s.to_string()).collect(),
                "all" => all.clone(),
                list => list.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect(),
            };
            if let Some(bad) = wanted.iter().find(|w| !all.contains(w)) {
                anyhow::bail!(
                    "--expressions: {bad:?} is not an ICT-FaceKit expression of {} (it has: {})",
                    dir.display(),
                    all.join(", ")
                );
            }
            let wanted: Vec<&str> = wanted.iter().map(String::as_str).collect();
            let bar = spinner("assembling", quiet);
            let ds = ict::assemble_with(&dir, a.identities, &wanted, a.seed, a.law)?;
            write_dataset(&ds, &a.out)?;
            bar.finish_and_clear();
            say!(
                "wrote {}: {} identities × {} expressions, {} vertices (ICT-FaceKit skin, mm)",
                a.out.display(),
                ds.n_identities(),
                ds.n_expressions(),
                ds.n_vertices()
            );
            Ok(true)
        }
        DatasetCommand::Check(a) => {
            let bar = spinner("reading the dataset", quiet);
            let out = check_dataset(&a.dir);
            bar.finish_and_clear();
            if let Some(ds) = &out.dataset {
                say!("dataset {}", a.dir.display());
                say!("  units on disk: {} (shown in mm)", ds.units.as_str());
                say!(
                    "  identities: {}   expressions: {} (neutral: {})",
                    ds.n_identities(),
                    ds.n_expressions(),
                    ds.expressions.get(ds.neutral).map_or("(not found)", String::as_str)
                );
                say!(
                    "  template: {} vertices, {} faces, UVs: {}",
                    ds.n_vertices(),
                    ds.template.n_faces(),
                    if ds.template.uvs.is_some() { "yes" } else { "no" }
                );
                if let Some((lo, hi)) = ds.template.bounding_box() {
                    say!(
                        "  bounding box: [{:.1}, {:.1}, {:.1}] – [{:.1}, {:.1}, {:.1}] mm (size {:.1} × {:.1} × {:.1})",
                        lo[0],
                        lo[1],
                        lo[2],
                        hi[0],
                        hi[1],
                        hi[2],
                        hi[0] - lo[0],
                        hi[1] - lo[1],
                        hi[2] - lo[2]
                    );
                }
                say!(
                    "  landmarks: {}   markers: {}   eval vertices: {}   patch layout: {}",
                    ds.landmarks.len(),
                    ds.markers.as_ref().map_or("automatic".to_string(), |m| m.len().to_string()),
                    ds.eval_vertices.as_ref().map_or("all".to_string(), |m| m.len().to_string()),
                    ds.patches.as_ref().map_or("automatic".to_string(), |p| format!(
                        "{} patches",
                        p.iter().max().map_or(0, |m| m + 1)
                    ))
                );
                if out.problems.is_empty() {
                    say!("  identity spread (RMS from the mean neutral): {:.2} mm", identity_spread_mm(ds));
                    let motion = expression_motion_mm(ds);
                    let var = expression_identity_variation_mm(ds);
                    say!("  {:<20} {:>12} {:>22}", "expression", "motion (mm)", "between identities (mm)");
                    for (e, name) in ds.expressions.iter().enumerate() {
                        if e != ds.neutral {
                            say!("  {:<20} {:>12.2} {:>22.2}", name, motion[e], var[e]);
                        }
                    }
                }
            }
            if out.problems.is_empty() {
                say!("no problems found");
                Ok(true)
            } else {
                eprintln!("{} problem(s):", out.problems.len());
                for p in &out.problems {
                    eprintln!("  - {p}");
                }
                Ok(false)
            }
        }
    }
}
