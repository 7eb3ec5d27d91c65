//! Held-out evaluation: each named identity's neutral goes in, every other expression is
//! synthesized with each method and compared with the dataset's own mesh.

use std::collections::BTreeMap;
use std::time::Instant;

use rayon::prelude::*;

use crate::dataset::Dataset;
use crate::eval::metrics::{Evaluator, ShapeErrors};
use crate::eval::raw::{read_scan, register_scan, simulate_scan, RawScanSettings, RegistrationFailure, RegistrationSummary};
use crate::eval::report::{Accumulator, EvalReport};
use crate::model::Model;
use crate::synth::{synthesize_expression, ModelContext, TargetContext};
use crate::synth::{Method, SynthError, SynthSettings};

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// An identity to evaluate is not in the dataset; the value is its name.
    #[error("identity {0:?} is not in the dataset")]
    UnknownIdentity(String),
    /// An expression of the dataset is not among the model's; the value is its name.
    #[error("the dataset's expression {0:?} is not one of the model's")]
    UnknownExpression(String),
    /// The dataset's template and the model's have different vertex counts.
    #[error("the dataset has {dataset} vertices, the model {model}: different topology")]
    Topology {
        /// Vertices of the dataset's template.
        dataset: usize,
        /// Vertices `#V` of the model's template.
        model: usize,
    },
    /// The vertex counts agree but the faces differ from the model template's.
    #[error("the dataset's faces differ from the model template's: different topology")]
    Faces,
    /// The list of identities to evaluate is empty.
    #[error("no identities to evaluate")]
    NoIdentities,
    /// The raw scan of one evaluated identity could not be registered (end-to-end mode).
    #[error("identity {identity}: registration of its raw scan failed: {source}")]
    Register {
        /// Name of the identity whose raw scan was registered.
        identity: String,
        /// Why registration failed.
        #[source]
        source: crate::register::RegisterError,
    },
    /// The scan of one evaluated identity could not be read from the scan folder.
    #[error("identity {identity}: {source}")]
    Scan {
        /// Name of the identity whose scan was read.
        identity: String,
        /// Why (naming the folder or the file).
        #[source]
        source: crate::eval::raw::ScanFileError,
    },
    /// Synthesis failed for one evaluated identity.
    #[error("identity {identity}: {source}")]
    Synth {
        /// Name of the identity whose neutral was synthesized from.
        identity: String,
        /// Why synthesis failed.
        #[source]
        source: SynthError,
    },
}

/// One identity's raw results: per method, per expression errors.
pub type IdentityResults = Vec<(Method, String, ShapeErrors)>;

/// The shapes of one (identity, expression) pair kept for a heatmap
/// ([`crate::eval::plots::write_error_heatmap`]); points in the dataset's frame (mm).
#[derive(Clone, Debug)]
pub struct KeptShapes {
    /// Name of the identity (its neutral went in).
    pub identity: String,
    /// Name of the synthesized expression.
    pub expression: String,
    /// The dataset's ground truth, `#V` points.
    pub truth: Vec<[f64; 3]>,
    /// Per method (in the order of `methods`): its name and synthesized points (`#V`).
    pub results: Vec<(String, Vec<[f64; 3]>)>,
}

/// Evaluates `methods` on `identities` of `ds` with `model`.
pub fn evaluate(
    model: &Model,
    ds: &Dataset,
    identities: &[String],
    methods: &[Method],
    settings: &SynthSettings,
) -> Result<EvalReport, EvalError> {
    evaluate_keeping(model, ds, identities, methods, settings, &[]).map(|(r, _)| r)
}

/// Where each evaluated identity's neutral comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum NeutralInput {
    /// The dataset's own neutral, in the template's topology (the paper's §7 protocol).
    Clean,
    /// A raw scan simulated from it and registered onto the template first
    /// ([`crate::eval::raw`]): the report then holds the errors a studio sees from a raw scan
    /// and a `registration` block.
    RawScans(RawScanSettings),
    /// Each identity's scan read from a folder ([`crate::eval::raw::read_scan`]: its
    /// `<identity>.obj|ply|gltf|glb` with an optional landmark sidecar, in the frame of the
    /// identity's truth, coordinates in `units`) and registered onto the template first, as
    /// `RawScans` does with a simulated one.
    ScanFolder {
        /// The folder of scans.
        folder: std::path::PathBuf,
        /// Units of the scans' coordinates.
        units: crate::dataset::Units,
    },
}

/// As [`evaluate`], also keeping the synthesized shapes of the `keep` (identity, expression)
/// pairs (pairs not evaluated are ignored), in the order of `keep`.
pub fn evaluate_keeping(
    model: &Model,
    ds: &Dataset,
    identities: &[String],
    methods: &[Method],
    settings: &SynthSettings,
    keep: &[(String, String)],
) -> Result<(EvalReport, Vec<KeptShapes>), EvalError> {
    evaluate_from(model, ds, identities, methods, settings, keep, &NeutralInput::Clean)
}

/// As [`evaluate_keeping`], each identity's neutral taken from `input`. Synthesized shapes are
/// compared with the truth in the dataset's frame.
pub fn evaluate_from(
    model: &Model,
    ds: &Dataset,
    identities: &[String],
    methods: &[Method],
    settings: &SynthSettings,
    keep: &[(String, String)],
    input: &NeutralInput,
) -> Result<(EvalReport, Vec<KeptShapes>), EvalError> {
    // The inputs checked before the context is built.
    resolve(model, ds, identities)?;
    let ctx = ModelContext::new(model, &settings.solve, settings.coarse_weight);
    evaluate_in(&ctx, ds, identities, methods, settings, keep, input)
}

/// The inputs checked against the model: per dataset expression `(dataset index, model
/// index)`, and the dataset index of every identity named.
type Resolved = (Vec<(usize, usize)>, Vec<usize>);

fn resolve(model: &Model, ds: &Dataset, identities: &[String]) -> Result<Resolved, EvalError> {
    if identities.is_empty() {
        return Err(EvalError::NoIdentities);
    }
    if ds.n_vertices() != model.n_vertices() {
        return Err(EvalError::Topology {
            dataset: ds.n_vertices(),
            model: model.n_vertices(),
        });
    }
    if ds.template.face_indices != model.template.face_indices || ds.template.face_offsets != model.template.face_offsets {
        return Err(EvalError::Faces);
    }
    let mut expr_map = Vec::new();
    for (de, name) in ds.expressions.iter().enumerate() {
        let me = model
            .info
            .expressions
            .iter()
            .position(|e| e == name)
            .ok_or_else(|| EvalError::UnknownExpression(name.clone()))?;
        expr_map.push((de, me));
    }
    let id_idx: Vec<usize> = identities
        .iter()
        .map(|id| {
            ds.identities
                .iter()
                .position(|x| x == id)
                .ok_or_else(|| EvalError::UnknownIdentity(id.clone()))
        })
        .collect::<Result<_, _>>()?;
    Ok((expr_map, id_idx))
}

/// As [`evaluate_from`], in an existing context of the model: a search over settings that leave
/// the context alone builds it once. A context built with other solve settings or another
/// coarse weight than `settings` is not used: a fresh one is built for the call.
pub fn evaluate_in(
    ctx: &ModelContext<'_>,
    ds: &Dataset,
    identities: &[String],
    methods: &[Method],
    settings: &SynthSettings,
    keep: &[(String, String)],
    input: &NeutralInput,
) -> Result<(EvalReport, Vec<KeptShapes>), EvalError> {
    let fresh;
    let ctx = if ctx.solve == settings.solve && ctx.coarse_weight == settings.coarse_weight {
        ctx
    } else {
        tracing::debug!("evaluation: the context was built with other settings, building one");
        fresh = ModelContext::new(ctx.model, &settings.solve, settings.coarse_weight);
        &fresh
    };
    let model = ctx.model;
    let (expr_map, id_idx) = resolve(model, ds, identities)?;
    let mut warnings = Vec::new();
    for id in identities {
        if model.info.identities.contains(id) {
            let w = format!("identity {id} was in the model's training set: its errors measure reconstruction, not synthesis");
            tracing::warn!("{w}");
            warnings.push(w);
        }
    }
    let evaluator = Evaluator::new(&ds.template, &model.eval_vertices);
    let mut seconds: BTreeMap<String, f64> = BTreeMap::new();
    let mut acc: BTreeMap<Method, Accumulator> = methods.iter().map(|&m| (m, Accumulator::default())).collect();
    let mut kept: Vec<KeptShapes> = Vec::new();
    let mut evaluated_expressions = Vec::new();
    for (&(de, me), name) in expr_map.iter().zip(&ds.expressions) {
        if de != ds.neutral && me != model.info.neutral {
            evaluated_expressions.push((de, me, name.clone()));
        }
    }
    let mut registrations = Vec::new();
    let (mut failures, mut first_failure, mut evaluated) = (Vec::new(), None, Vec::new());
    let task = crate::progress::Task::begin("evaluating identities", identities.len());
    for (k, (id, &i)) in identities.iter().zip(&id_idx).enumerate() {
        let t0 = Instant::now();
        let neutral = ds.shape_points(i, ds.neutral);
        // The neutral synthesis starts from (in its own frame) and the map of that frame back
        // to the dataset's.
        let scan = match input {
            NeutralInput::Clean => None,
            NeutralInput::RawScans(s) => Some(simulate_scan(model, &ds.template, &neutral, k as u64, s)),
            NeutralInput::ScanFolder { folder, units } => Some(read_scan(folder, id, *units).map_err(|source| EvalError::Scan {
                identity: id.clone(),
                source,
            })?),
        };
        let (input_neutral, to_dataset) = match scan {
            None => (neutral.clone(), None),
            Some(scan) => {
                let (registered, entry) = match register_scan(model, ds, id, &scan, &neutral) {
                    Ok(r) => r,
                    Err(source) => {
                        // A refused registration (an unsure automatic alignment, a failed
                        // gate) is this identity's failure: reported, and the others go on.
                        let e = EvalError::Register {
                            identity: id.clone(),
                            source,
                        };
                        tracing::warn!("{e}: left out of the evaluation");
                        failures.push(RegistrationFailure {
                            identity: id.clone(),
                            error: e.to_string(),
                        });
                        warnings.push(format!("{e}: left out of the evaluation"));
                        first_failure.get_or_insert(e);
                        task.inc();
                        continue;
                    }
                };
                tracing::info!(identity = %id, vertex_error_mm = entry.vertex_error_mm, surface_error_mm = entry.surface_error_mm, "registered its raw scan");
                registrations.push(entry);
                (registered.points, Some(scan.to_dataset))
            }
        };
        let target = TargetContext::new(ctx, &input_neutral, methods, settings).map_err(|source| EvalError::Synth {
            identity: id.clone(),
            source,
        })?;
        for (stage, s) in &target.seconds {
            *seconds.entry(stage.clone()).or_default() += s;
        }
        let jobs: Vec<(Method, usize, usize, String)> = methods
            .iter()
            .flat_map(|&m| evaluated_expressions.iter().map(move |(de, me, n)| (m, *de, *me, n.clone())))
            .collect();
        type JobResult = (Method, String, ShapeErrors, Vec<(String, f64)>, Option<Vec<[f64; 3]>>);
        let results: Vec<JobResult> = jobs
            .par_iter()
            .map(|(m, de, me, name)| {
                let r = synthesize_expression(ctx, &target, *me, *m, settings)?;
                let mut out = target.to_input_frame(&r.points);
                if let Some(t) = &to_dataset {
                    out.iter_mut().for_each(|p| *p = t.apply(*p));
                }
                let truth = ds.shape_points(i, *de);
                let e = evaluator.errors_with_neutral(&out, &truth, &neutral);
                let keep_it = keep.iter().any(|(ki, ke)| ki == id && ke == name);
                Ok((*m, name.clone(), e, r.seconds, keep_it.then_some(out)))
            })
            .collect::<Result<_, SynthError>>()
            .map_err(|source| EvalError::Synth {
                identity: id.clone(),
                source,
            })?;
        for (m, name, e, secs, out) in results {
            if let Some(a) = acc.get_mut(&m) {
                a.add(id, &name, &e);
            }
            if let Some(points) = out {
                let k = match kept.iter().position(|k| &k.identity == id && k.expression == name) {
                    Some(k) => k,
                    None => {
                        let de = evaluated_expressions.iter().find(|x| x.2 == name).map_or(ds.neutral, |x| x.0);
                        kept.push(KeptShapes {
                            identity: id.clone(),
                            expression: name.clone(),
                            truth: ds.shape_points(i, de),
                            results: Vec::new(),
                        });
                        kept.len() - 1
                    }
                };
                kept[k].results.push((m.name().to_string(), points));
            }
            for (stage, s) in secs {
                *seconds.entry(format!("{}/{}", m.name(), stage)).or_default() += s;
            }
        }
        tracing::info!(identity = %id, seconds = t0.elapsed().as_secs_f64(), "evaluated");
        evaluated.push(id.clone());
        task.inc();
    }
    drop(task);
    if evaluated.is_empty() {
        if let Some(e) = first_failure {
            return Err(e);
        }
    }
    kept.sort_by_key(|k| keep.iter().position(|(i, e)| *i == k.identity && *e == k.expression));
    let report = EvalReport {
        methods: acc.iter().map(|(m, a)| (m.name().to_string(), a.finish())).collect(),
        identities: evaluated,
        expressions: evaluated_expressions.into_iter().map(|x| x.2).collect(),
        model: model.info.id(),
        seconds,
        warnings,
        registration: match input {
            NeutralInput::Clean => None,
            NeutralInput::RawScans(s) => Some(RegistrationSummary {
                failures,
                ..RegistrationSummary::new(Some(s.clone()), registrations)
            }),
            NeutralInput::ScanFolder { folder, .. } => Some(RegistrationSummary {
                failures,
                scan_folder: Some(folder.clone()),
                ..RegistrationSummary::new(None, registrations)
            }),
        },
    };
    Ok((report, kept))
}
