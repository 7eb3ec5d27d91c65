//! Held-out validation of the whole method at training: identities left out in turn (each
//! scored by a model trained without it), their rigs synthesized and scored against their own
//! shapes — the final shapes, not a proxy. Chooses `global-local`'s settings (coordinate
//! descent over global prior, identity prior, motion fade, coarse weight, λ_O, λ_C, from the
//! defaults) and the default method (`global-local` so tuned, or `local-regression`), by
//! `position / position_copy + normal / normal_copy`, the copy being `copy-delta` on the same
//! folds: both errors count, each relative to what no model gives.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::time::Instant;

use rayon::prelude::*;

use crate::dataset::decimate::{decimate, DecimateError};
use crate::dataset::Dataset;
use crate::eval::run::{evaluate_in, EvalError, NeutralInput};
use crate::model::expected::ExpectedError;
use crate::model::regression::spread;
use crate::model::train::{train, train_from, without_identities, TrainError, TrainSettings};
use crate::model::validation::{Tuned, ValidationCandidate, ValidationInfo};
use crate::model::Model;
use crate::synth::{Method, ModelContext, SynthSettings};

/// Errors of the validation.
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// Training failed: the full model's or a fold model's (trained without one identity).
    #[error("validation: training without {identity}: {source}")]
    Train {
        /// The held-out identity of the fold, or `"(none)"` for the full model.
        identity: String,
        /// Why training failed.
        #[source]
        source: TrainError,
    },
    /// Scoring a fold (synthesizing the held-out identity's expressions) failed.
    #[error("validation: {0}")]
    Eval(#[from] EvalError),
    /// Simplifying the training set to the validation's resolution failed.
    #[error("validation: simplifying the training set: {0}")]
    Decimate(#[from] DecimateError),
}

/// Trains on `ds` (minus `settings.exclude`), then validates ([`validate`]) unless
/// `settings.validation.folds` is 0 or the set is too small, storing the choice in the model.
///
/// Above `settings.validation.max_vertices` the validation runs on a copy of the training set
/// simplified to about that many of its own vertices ([`decimate`]; its fold models, its
/// regression and its candidates all at that resolution); the model itself is trained, and its
/// regression chosen, at full resolution. `docs/results.md` shows that the simplified scores
/// rank global-local's candidates as the full ones do.
pub fn train_validated(ds: &Dataset, settings: &TrainSettings) -> Result<Model, ValidateError> {
    train_validated_from(Cow::Borrowed(ds), settings)
}

/// As [`train_validated`], consuming `ds`: with a simplified validation the full model is
/// trained from `ds` itself, its identities aligned in place rather than in a copy
/// ([`train_from`]). Same model, same validation.
pub fn train_validated_owned(ds: Dataset, settings: &TrainSettings) -> Result<Model, ValidateError> {
    train_validated_from(Cow::Owned(ds), settings)
}

fn train_validated_from(ds: Cow<'_, Dataset>, settings: &TrainSettings) -> Result<Model, ValidateError> {
    let failed = |source| ValidateError::Train {
        identity: "(none)".into(),
        source,
    };
    let subset = match settings.exclude.is_empty() {
        true => None,
        false => Some(without_identities(&ds, &settings.exclude).map_err(failed)?),
    };
    let train_ds = subset.as_ref().unwrap_or(&ds);
    let validating = settings.validation.folds > 0 && train_ds.n_identities() >= 4;
    let max_v = settings.validation.max_vertices;
    if !(validating && max_v > 0 && train_ds.n_vertices() > max_v) {
        let mut model = train(&ds, settings).map_err(failed)?;
        if validating {
            let t0 = Instant::now();
            let info = validate(subset.as_ref().unwrap_or(&ds), &model, settings)?;
            model.info.default_method = Some(info.method.clone());
            model.info.seconds.insert("validation".into(), t0.elapsed().as_secs_f64());
            model.info.validation = Some(info);
        }
        return Ok(model);
    }
    // The validation on the simplified copy first, its models dropped before the full model is
    // trained (they would sit beside it: at paper scale the peak was the full model with the
    // fold models' memory still held), then the full model from `ds` (an owned `ds` aligned in
    // place), with its own regression selection: the region count that predicts best depends
    // on the resolution, `docs/results.md`.
    let t0 = Instant::now();
    tracing::info!(vertices = max_v, "simplifying the training set for the validation");
    let (small_ds, _) = decimate(train_ds, max_v)?;
    tracing::info!(
        from = train_ds.n_vertices(),
        to = small_ds.n_vertices(),
        "validating on a simplified copy of the training set"
    );
    let info = validate_simplified(&small_ds, settings)?;
    drop(small_ds);
    let validation_s = t0.elapsed().as_secs_f64();
    drop(subset);
    let mut model = train_from(ds, settings).map_err(failed)?;
    model.info.default_method = Some(info.method.clone());
    model.info.validation = Some(info);
    model.info.seconds.insert("validation".into(), validation_s);
    Ok(model)
}

/// The validation on the simplified copy `small_ds` of the training set: the copy's own model
/// (its regression chosen at that resolution) and its folds.
fn validate_simplified(small_ds: &Dataset, settings: &TrainSettings) -> Result<ValidationInfo, ValidateError> {
    let mut small_settings = TrainSettings {
        exclude: Vec::new(),
        ..settings.clone()
    };
    small_settings.regression.expected = false;
    let small = train(small_ds, &small_settings).map_err(|source| ValidateError::Train {
        identity: "(none)".into(),
        source,
    })?;
    let mut info = validate(small_ds, &small, &small_settings)?;
    info.vertices = Some(small_ds.n_vertices());
    Ok(info)
}

/// The dataset with only the neutral and `keep` expressions (names).
fn with_expressions(ds: &Dataset, keep: &[String]) -> Dataset {
    let idx: Vec<usize> = (0..ds.n_expressions())
        .filter(|&e| e == ds.neutral || keep.contains(&ds.expressions[e]))
        .collect();
    let mut shapes = Vec::with_capacity(ds.n_identities() * idx.len() * 3 * ds.n_vertices());
    for i in 0..ds.n_identities() {
        for &e in &idx {
            shapes.extend_from_slice(ds.shape(i, e));
        }
    }
    let mut out = ds.clone_without_shapes();
    out.expressions = idx.iter().map(|&e| ds.expressions[e].clone()).collect();
    out.neutral = idx.iter().position(|&e| e == ds.neutral).unwrap_or(0);
    out.shapes = shapes;
    out
}

/// Validation of `model` (trained on `ds`, the training identities only).
pub fn validate(ds: &Dataset, model: &Model, settings: &TrainSettings) -> Result<ValidationInfo, ValidateError> {
    let t0 = Instant::now();
    let v = &settings.validation;
    // The scored expressions: the most moving (by the model's mean motion).
    let mut motion: Vec<(usize, f64)> = (0..ds.n_expressions())
        .filter(|&e| e != ds.neutral)
        .map(|e| {
            let m: f64 = (0..ds.n_identities().min(8))
                .map(|i| {
                    ds.shape(i, e)
                        .iter()
                        .zip(ds.shape(i, ds.neutral))
                        .map(|(x, y)| ((x - y) as f64).powi(2))
                        .sum::<f64>()
                })
                .sum();
            (e, m)
        })
        .collect();
    motion.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut expressions: Vec<String> = motion
        .iter()
        .take(v.max_expressions.max(1))
        .map(|x| ds.expressions[x.0].clone())
        .collect();
    expressions.sort();
    let scored = with_expressions(ds, &expressions);
    let held: Vec<String> = spread(ds.n_identities(), v.folds)
        .into_iter()
        .map(|i| ds.identities[i].clone())
        .collect();

    // One model per held-out identity, the regression fixed to the full model's choice.
    let mut fold_settings = settings.clone();
    fold_settings.exclude = Vec::new();
    fold_settings.validation.folds = 0;
    fold_settings.global_prior_folds = 0;
    if let Some(r) = &model.info.regression {
        fold_settings.regression.region_candidates = vec![r.regions];
        fold_settings.regression.ridge_candidates = vec![r.ridge];
        fold_settings.regression.expected = false;
    } else {
        fold_settings.regression.enabled = false;
    }
    // The fold models side by side: each training has serial steps (the alignment, the
    // decompositions) that leave a core idle when they run one after the other. Each is
    // deterministic whatever the threads do.
    let task = crate::progress::Task::begin("validation: a model per held-out identity", held.len());
    let folds: Vec<Model> = held
        .par_iter()
        .map(|h| {
            tracing::info!(identity = %h, "validation: training without it");
            let failed = |source| ValidateError::Train {
                identity: h.clone(),
                source,
            };
            let sub = without_identities(ds, std::slice::from_ref(h)).map_err(failed)?;
            let m = train(&sub, &fold_settings).map_err(failed)?;
            task.inc();
            Ok(m)
        })
        .collect::<Result<_, ValidateError>>()?;
    drop(task);

    // Per fold, per method: (position, normal), and per expression per fold.
    type Scores = (f64, f64, BTreeMap<String, Vec<(f64, f64)>>);
    // Per fold, the model context of the last settings scored: most candidates change settings
    // the context does not depend on, so it is built again only when the solve settings or the
    // coarse weight change. Every fold's context is held through the search (the candidates
    // are scored over all folds in turn): a few tens of MB each at the validation's default
    // resolution, more when `max_vertices` is 0 on a large mesh.
    let mut contexts: Vec<Option<ModelContext<'_>>> = folds.iter().map(|_| None).collect();
    let mut run = |methods: &[Method], s: &SynthSettings| -> Result<Vec<Scores>, ValidateError> {
        let mut acc: Vec<Scores> = methods.iter().map(|_| (0.0, 0.0, BTreeMap::new())).collect();
        // The folds scored side by side (the same reasons as their training), summed in fold
        // order.
        let reports = folds
            .par_iter()
            .zip(&held)
            .zip(contexts.par_iter_mut())
            .map(|((fm, h), slot)| {
                // The old context is dropped before its replacement is built.
                if !matches!(slot, Some(c) if c.solve == s.solve && c.coarse_weight == s.coarse_weight) {
                    *slot = None;
                }
                let ctx = slot.get_or_insert_with(|| ModelContext::new(fm, &s.solve, s.coarse_weight));
                evaluate_in(ctx, &scored, std::slice::from_ref(h), methods, s, &[], &NeutralInput::Clean).map(|r| r.0)
            })
            .collect::<Result<Vec<_>, EvalError>>()?;
        for report in reports {
            for (k, m) in methods.iter().enumerate() {
                if let Some(r) = report.methods.get(m.name()) {
                    acc[k].0 += r.position_error_mm / held.len() as f64;
                    acc[k].1 += r.normal_error_deg / held.len() as f64;
                    for (e, g) in &r.per_expression {
                        acc[k]
                            .2
                            .entry(e.clone())
                            .or_default()
                            .push((g.position_error_mm, g.normal_error_deg));
                    }
                }
            }
        }
        Ok(acc)
    };
    let tuned_settings = SynthSettings::with_tuned;
    let defaults = SynthSettings::default();
    let mut current = Tuned {
        global_prior: model.info.global_prior.or(Some(crate::model::global_fit::DEFAULT_GLOBAL_PRIOR)),
        vt02_prior: None,
        identity_prior: Some(defaults.identity_prior),
        motion_fade_mm: Some(defaults.motion_fade_mm),
        coarse_weight: Some(defaults.coarse_weight),
        lambda_overlap: Some(defaults.solve.lambda_overlap),
        lambda_consistency: Some(defaults.solve.lambda_consistency),
    };
    let has_regression = model.info.regression.is_some();
    let mut first: Vec<Method> = vec![Method::COPY_DELTA, Method::GLOBAL_LOCAL];
    if has_regression {
        first.push(Method::LOCAL_REGRESSION);
    }
    let base = run(&first, &tuned_settings(&current))?;
    let (cp, cn) = (base[0].0.max(1e-12), base[0].1.max(1e-12));
    let score = |p: f64, n: f64| p / cp + n / cn;
    let mut candidates = vec![ValidationCandidate {
        method: Method::COPY_DELTA.name().into(),
        settings: Tuned::default(),
        position_error_mm: cp,
        normal_error_deg: cn,
        score: 2.0,
    }];
    if has_regression {
        let r = &base[2];
        candidates.push(ValidationCandidate {
            method: Method::LOCAL_REGRESSION.name().into(),
            settings: Tuned::default(),
            position_error_mm: r.0,
            normal_error_deg: r.1,
            score: score(r.0, r.1),
        });
    }
    let mut best_score = score(base[1].0, base[1].1);
    let mut best_per_expression = base[1].2.clone();
    candidates.push(ValidationCandidate {
        method: Method::GLOBAL_LOCAL.name().into(),
        settings: current.clone(),
        position_error_mm: base[1].0,
        normal_error_deg: base[1].1,
        score: best_score,
    });
    type Field = fn(&mut Tuned) -> &mut Option<f64>;
    let fields: [(Field, &Vec<f64>); 6] = [
        (|t| &mut t.global_prior, &v.global_prior),
        (|t| &mut t.identity_prior, &v.identity_prior),
        (|t| &mut t.motion_fade_mm, &v.motion_fade_mm),
        (|t| &mut t.coarse_weight, &v.coarse_weight),
        (|t| &mut t.lambda_overlap, &v.lambda_overlap),
        (|t| &mut t.lambda_consistency, &v.lambda_consistency),
    ];
    for (field, grid) in fields {
        let mut best_value = *field(&mut current.clone());
        for &x in grid {
            if Some(x) == *field(&mut current.clone()) || !(x.is_finite() && x >= 0.0) {
                continue;
            }
            let mut t = current.clone();
            *field(&mut t) = Some(x);
            let r = run(&[Method::GLOBAL_LOCAL], &tuned_settings(&t))?;
            let s = score(r[0].0, r[0].1);
            tracing::debug!(?t, position_mm = r[0].0, normal_deg = r[0].1, score = s, "validation candidate");
            candidates.push(ValidationCandidate {
                method: Method::GLOBAL_LOCAL.name().into(),
                settings: t,
                position_error_mm: r[0].0,
                normal_error_deg: r[0].1,
                score: s,
            });
            if s < best_score {
                best_score = s;
                best_value = Some(x);
                best_per_expression = r[0].2.clone();
            }
        }
        *field(&mut current) = best_value;
    }
    // The global [VT02] baseline's own prior, by the same score.
    let mut vt02_best: Option<(f64, f64)> = None;
    for &x in &v.vt02_prior {
        let t = Tuned {
            global_prior: current.global_prior,
            vt02_prior: Some(x),
            ..Default::default()
        };
        let r = run(&[Method::GLOBAL], &tuned_settings(&t))?;
        let sc = score(r[0].0, r[0].1);
        candidates.push(ValidationCandidate {
            method: Method::GLOBAL.name().into(),
            settings: Tuned {
                vt02_prior: Some(x),
                ..Tuned::default()
            },
            position_error_mm: r[0].0,
            normal_error_deg: r[0].1,
            score: sc,
        });
        if vt02_best.is_none_or(|(_, b)| sc < b) {
            vt02_best = Some((x, sc));
        }
    }
    current.vt02_prior = vt02_best.map(|b| b.0);
    let regression_score = candidates
        .iter()
        .find(|c| c.method == Method::LOCAL_REGRESSION.name())
        .map(|c| c.score);
    let method = match regression_score {
        Some(r) if r <= best_score => Method::LOCAL_REGRESSION,
        _ => Method::GLOBAL_LOCAL,
    };
    Ok(ValidationInfo {
        identities: held,
        expressions,
        tuned: current,
        method: method.name().into(),
        candidates,
        global_local_expected_error: best_per_expression
            .iter()
            .map(|(e, x)| (e.clone(), ExpectedError::from_errors(x)))
            .collect(),
        seconds: t0.elapsed().as_secs_f64(),
        vertices: None,
    })
}
