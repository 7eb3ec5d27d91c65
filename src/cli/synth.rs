//! `rigsynth synth`: one neutral in, a full rig out.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use crate::cli::progress::spinner;
use rigsynth::cache::arkit::NameSet;
use rigsynth::cache::CacheFormat;
use rigsynth::dataset::Units;
use rigsynth::model::load_model;
use rigsynth::pipeline::job::{cache_name, run_job_named, JobSettings};
use rigsynth::pipeline::options::JobOptions;
use rigsynth::synth::{ExpressionForm, IdentityForm, Method, ModelContext, SynthSettings};

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// The trained model file.
    #[arg(long)]
    pub model: PathBuf,
    /// The neutral face (.obj, .ply, .gltf, .glb), in any rigid pose, scale and units: a mesh in
    /// the model template's topology, or any other mesh (a raw scan), which is registered onto the
    /// template first, guided by <neutral>.landmarks.json beside it when present.
    #[arg(long)]
    pub neutral: PathBuf,
    /// Output folder; the rig goes to OUT/<name>/ (see --name).
    #[arg(long)]
    pub out: PathBuf,
    /// The cache's name: its folder OUT/<name>/ and its files' stems [default: the neutral's
    /// file stem, e.g. `anna` for anna.obj]. Needed when neutrals share a file name, such as a
    /// dataset's `<identity>/neutral.obj`.
    #[arg(long, value_parser = parse_cache_name)]
    pub name: Option<String>,
    #[command(flatten)]
    pub job: JobFlags,
}

/// A `--name`: a valid cache name (not empty, no `/`, not starting with `.`, ≤ 200 bytes).
fn parse_cache_name(s: &str) -> Result<String, String> {
    rigsynth::cache::names::check_cache_name(s)
        .map(|()| s.to_string())
        .map_err(|why| format!("{s:?} cannot be a cache name: {why}"))
}

/// What every front door (synth, batch, watch) asks of a job.
#[derive(Debug, Args)]
pub struct JobFlags {
    // Synthesis method: the help lists the method registry.
    #[arg(long, value_parser = parse_method, help = method_help())]
    pub method: Option<Method>,
    /// Only these expressions (comma-separated model names); default: all but the neutral.
    #[arg(long, value_delimiter = ',')]
    pub expressions: Vec<String>,
    // Cache formats, comma-separated: the help lists the cache's format registry.
    #[arg(long, help = formats_help(), value_parser = parse_formats)]
    pub formats: Option<String>,
    /// Units of the scans' coordinates: mm, cm or m (recorded in the caches: glTF is written in
    /// metres, USD with metersPerUnit) [default: mm].
    #[arg(long, value_parser = parse_units)]
    pub units: Option<Units>,
    /// Shape names in the cache: ict (the model's, `eyeBlink_L`) or arkit (Apple ARKit's 52,
    /// `eyeBlinkLeft`; ICT's split browInnerUp and cheekPuff halves combined) [default: ict].
    #[arg(long, value_parser = parse_names)]
    pub names: Option<NameSet>,
    #[command(flatten)]
    pub tuning: SynthFlags,
}

/// The `--formats` help, from the cache's format registry: "Cache formats, comma-separated:
/// glb, gltf, usda, exr, obj, preview (the manifest is always written) [default:
/// glb,usda,exr,preview]".
fn formats_help() -> String {
    let names: Vec<&str> = CacheFormat::ALL.iter().map(|f| f.name()).collect();
    let default: Vec<&str> = CacheFormat::default_set().iter().map(|f| f.name()).collect();
    format!(
        "Cache formats, comma-separated: {} (the manifest is always written) [default: {}]",
        names.join(", "),
        default.join(",")
    )
}

/// The `--method` help, from the method registry.
fn method_help() -> String {
    format!(
        "Synthesis method: {} [default: the one the model's training chose, see `model info`]",
        Method::names().join(", ")
    )
}

/// A `--formats` list, checked against the format registry (a usage error, exit 2, lists the
/// accepted names).
pub fn parse_formats(s: &str) -> Result<String, String> {
    CacheFormat::parse_list(s).map(|_| s.to_string()).map_err(|e| e.to_string())
}

impl JobFlags {
    /// The job options the flags set (unset flags leave lower layers in charge).
    pub fn options(&self) -> JobOptions {
        JobOptions {
            method: self.method,
            expressions: (!self.expressions.is_empty()).then(|| self.expressions.clone()),
            formats: self.formats.as_ref().map(|f| f.split(',').map(|x| x.trim().to_string()).collect()),
            units: self.units,
            names: self.names,
        }
    }

    /// Checks the flags that need no model (formats, tuning); call before loading anything.
    pub fn validate(&self) -> anyhow::Result<()> {
        if let Some(f) = &self.formats {
            CacheFormat::parse_list(f)?;
        }
        self.tuning.settings()?;
        Ok(())
    }

    /// The job settings for `model` (resolves the expression names).
    pub fn job_settings(&self, model: &rigsynth::model::Model) -> anyhow::Result<JobSettings> {
        Ok(self
            .options()
            .settings(model, &self.tuning.settings_for(model)?, std::path::Path::new("the command line"))?)
    }
}

/// The synthesis settings a user may change (defaults in docs/method.md).
#[derive(Debug, Args)]
pub struct SynthFlags {
    /// Weight of the overlap term λ_O (paper Eq. 15) [default: the model's validated value,
    /// else 0.1; likewise for every tunable below, see `model info`].
    #[arg(long, value_parser = non_negative)]
    pub lambda_overlap: Option<f64>,
    /// Weight of the subspace-consistency term λ_C (paper Eq. 16).
    #[arg(long, value_parser = non_negative)]
    pub lambda_consistency: Option<f64>,
    /// Weight of the identity prior of the global fit (Eq. 4).
    #[arg(long, value_parser = non_negative)]
    pub global_prior: Option<f64>,
    /// Weight of the identity prior of the per-patch identity fits (Eq. 11).
    #[arg(long, value_parser = non_negative)]
    pub identity_prior: Option<f64>,
    /// Weight of the global model's coarse shape at non-marker vertices in the sparse step
    /// (0 = markers only, as in the paper).
    #[arg(long, value_parser = non_negative)]
    pub coarse_weight: Option<f64>,
    /// Local expression models fitted to the coarse motion ("motion") or to absolute positions
    /// as in the paper ("absolute").
    #[arg(long, default_value = "motion", value_parser = ["motion", "absolute"])]
    pub expression_form: String,
    /// Local identity models (Eq. 12) as the fitted identity's motions from the target's own
    /// neutral ("motion") or as its absolute shapes as in the paper ("absolute").
    #[arg(long, default_value = "motion", value_parser = ["motion", "absolute"])]
    pub identity_form: String,
    /// Reconstruction from the patches: anchor weight μ of the gradient-domain blend (patch edge
    /// vectors blended and integrated, tied to the position blend by μ per vertex); 0 = the
    /// paper's position blend.
    #[arg(long, default_value_t = SynthSettings::default().solve.blend_anchor, value_parser = non_negative)]
    pub blend_anchor: f64,
    /// global-local: below about this much motion of the global model (mm) the local
    /// correction fades out to the coarse shape, so still skin stays still; 0 = off.
    #[arg(long, value_parser = non_negative)]
    pub motion_fade: Option<f64>,
    /// global-local: rounds of the fold guard (where the result folds a triangle that no
    /// training identity folds in that expression, nor the coarse shape, the coarse shape
    /// stands in around it); 0 = off.
    #[arg(long, default_value_t = SynthSettings::default().fold_guard_rounds)]
    pub fold_guard: usize,
    /// Iteration cap of the local solves.
    #[arg(long, default_value_t = SynthSettings::default().solve.max_iterations, value_parser = at_least_one)]
    pub max_iterations: usize,
}

impl SynthFlags {
    /// Validated settings over the built-in defaults (checks the flags; see
    /// [`Self::settings_for`] for a model's).
    pub fn settings(&self) -> anyhow::Result<SynthSettings> {
        self.apply(SynthSettings::default())
    }

    /// Validated settings for `model`: its validated values ([`SynthSettings::for_model`]),
    /// then the flags given.
    pub fn settings_for(&self, model: &rigsynth::model::Model) -> anyhow::Result<SynthSettings> {
        self.apply(SynthSettings::for_model(model))
    }

    /// The tunable values given on the command line (`None`: the model's).
    pub fn overrides(&self) -> rigsynth::model::validation::Tuned {
        rigsynth::model::validation::Tuned {
            global_prior: self.global_prior,
            vt02_prior: None,
            identity_prior: self.identity_prior,
            motion_fade_mm: self.motion_fade,
            coarse_weight: self.coarse_weight,
            lambda_overlap: self.lambda_overlap,
            lambda_consistency: self.lambda_consistency,
        }
    }

    fn apply(&self, mut s: SynthSettings) -> anyhow::Result<SynthSettings> {
        for (name, v) in [
            ("--lambda-overlap", self.lambda_overlap.unwrap_or(0.0)),
            ("--lambda-consistency", self.lambda_consistency.unwrap_or(0.0)),
            ("--global-prior", self.global_prior.unwrap_or(0.0)),
            ("--identity-prior", self.identity_prior.unwrap_or(0.0)),
            ("--coarse-weight", self.coarse_weight.unwrap_or(0.0)),
            ("--blend-anchor", self.blend_anchor),
            ("--motion-fade", self.motion_fade.unwrap_or(0.0)),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                anyhow::bail!("{name} must be a finite number ≥ 0, got {v}");
            }
        }
        if self.max_iterations == 0 {
            anyhow::bail!("--max-iterations must be at least 1");
        }
        s.solve.lambda_overlap = self.lambda_overlap.unwrap_or(s.solve.lambda_overlap);
        s.solve.lambda_consistency = self.lambda_consistency.unwrap_or(s.solve.lambda_consistency);
        s.solve.max_iterations = self.max_iterations;
        s.solve.blend_anchor = self.blend_anchor;
        s.global_prior = self.global_prior.or(s.global_prior);
        s.identity_prior = self.identity_prior.unwrap_or(s.identity_prior);
        s.coarse_weight = self.coarse_weight.unwrap_or(s.coarse_weight);
        s.motion_fade_mm = self.motion_fade.unwrap_or(s.motion_fade_mm);
        s.fold_guard_rounds = self.fold_guard;
        s.expression_form = if self.expression_form == "absolute" {
            ExpressionForm::Absolute
        } else {
            ExpressionForm::Motion
        };
        s.identity_form = if self.identity_form == "absolute" {
            IdentityForm::Absolute
        } else {
            IdentityForm::Motion
        };
        Ok(s)
    }
}

/// A finite number ≥ 0 (usage error otherwise).
pub fn non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("expected a finite number ≥ 0, got {s:?}")),
    }
}

/// A whole number ≥ 1 (usage error otherwise).
pub fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(v) if v >= 1 => Ok(v),
        _ => Err(format!("expected a whole number ≥ 1, got {s:?}")),
    }
}

pub fn parse_units(s: &str) -> Result<Units, String> {
    Units::parse(s).ok_or_else(|| format!("unknown units {s:?} (use mm, cm or m)"))
}

pub fn parse_names(s: &str) -> Result<NameSet, String> {
    NameSet::parse(s).ok_or_else(|| format!("unknown name set {s:?} (use {})", NameSet::ACCEPTED))
}

pub fn parse_method(s: &str) -> Result<Method, String> {
    Method::parse(s).ok_or_else(|| format!("unknown method {s:?} (use {})", Method::names().join(", ")))
}

pub fn run(a: SynthArgs, quiet: bool) -> anyhow::Result<bool> {
    a.job.validate()?;
    let t0 = Instant::now();
    let bar = spinner("loading the model", quiet);
    let model = load_model(&a.model, true)?;
    let job = a.job.job_settings(&model)?;
    bar.set_message(format!("synthesizing {} expressions", job.expressions.len()));
    let ctx = ModelContext::new(&model, &job.synth.solve, job.synth.coarse_weight);
    let name = match a.name {
        Some(n) => n,
        None => cache_name(&a.neutral)?,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create the output folder", a.out.display()))?;
    let cache = run_job_named(&ctx, &a.neutral, &name, &a.out, &job)?;
    let dir = cache.dir;
    bar.finish_and_clear();
    say!(
        "wrote {} shapes to {} ({:.2} s, method {})",
        cache.manifest.expressions.len(),
        dir.display(),
        t0.elapsed().as_secs_f64(),
        job.method.name()
    );
    Ok(true)
}
