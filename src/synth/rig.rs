//! A whole rig: every requested expression of one neutral, in the input's frame and units.

use std::collections::BTreeMap;
use std::time::Instant;

use rayon::prelude::*;

use crate::mesh::normals::face_normals_for;
use crate::mesh::procrustes::Similarity;
use crate::mesh::Mesh;
use crate::model::Model;
use crate::synth::local_solve::Energy;
use crate::synth::quality::{assess, RigQuality};
use crate::synth::{finish_expression, start_expression, ExpressionResult, Method, ModelContext, TargetContext};
use crate::synth::{SynthError, SynthSettings};

/// One synthesized shape.
#[derive(Clone, Debug)]
pub struct RigShape {
    /// Expression name (the model's).
    pub name: String,
    /// `#V` points in the input's frame and units.
    pub points: Vec<[f64; 3]>,
    /// Solver diagnostics: stage, final energy terms, iterations.
    pub solves: Vec<(String, Energy, usize)>,
    /// Triangles the fold guard found folded and gave to the coarse shape (`synth::guard`).
    pub fold_guard_triangles: usize,
}

/// A synthesized rig.
#[derive(Clone, Debug)]
pub struct Rig {
    /// The synthesis method that made the shapes.
    pub method: Method,
    /// The input neutral (input frame and units).
    pub neutral: Mesh,
    /// One shape per requested expression, in model order.
    pub shapes: Vec<RigShape>,
    /// The input → model-frame similarity.
    pub alignment: Similarity,
    /// RMS residual of the alignment over the rigid vertices (model mm).
    pub alignment_rms_mm: f64,
    /// RMS distance between the neutral and the global model's fit of it (mm).
    pub global_fit_rms_mm: f64,
    /// Seconds per stage (per-expression stages summed over expressions).
    pub seconds: BTreeMap<String, f64>,
    /// The expected error and the extrapolation check ([`crate::synth::quality`]).
    pub quality: RigQuality,
}

/// Checks that `neutral` can be synthesized from with `model`.
pub fn check_neutral(model: &Model, neutral: &Mesh) -> Result<(), SynthError> {
    if neutral.n_vertices() != model.n_vertices() {
        return Err(SynthError::VertexCount {
            got: neutral.n_vertices(),
            want: model.n_vertices(),
        });
    }
    if neutral.face_offsets != model.template.face_offsets || neutral.face_indices != model.template.face_indices {
        return Err(SynthError::Topology);
    }
    if let Some(v) = neutral.points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(SynthError::NonFinite(v));
    }
    let normals = face_normals_for(neutral, &neutral.points);
    let bad: Vec<usize> = normals
        .iter()
        .enumerate()
        .filter(|(_, n)| {
            let sq = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
            sq.is_nan() || sq <= 0.5
        })
        .map(|(f, _)| f)
        .collect();
    if let Some(&first) = bad.first() {
        return Err(SynthError::DegenerateFaces { count: bad.len(), first });
    }
    Ok(())
}

/// Resolves expression names to model indices; when `names` is empty, every expression but the
/// neutral (which is the rig's base mesh, not a blend shape).
pub fn expression_indices(model: &Model, names: &[String]) -> Result<Vec<usize>, SynthError> {
    if names.is_empty() {
        return Ok((0..model.n_expressions()).filter(|&e| e != model.info.neutral).collect());
    }
    let mut out: Vec<usize> = names
        .iter()
        .map(|n| {
            model
                .info
                .expressions
                .iter()
                .position(|e| e == n)
                .ok_or_else(|| SynthError::UnknownExpression {
                    name: n.clone(),
                    known: model.info.expressions.join(", "),
                })
        })
        .collect::<Result<_, _>>()?;
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// `neutral` with the model template's UVs when it has none of its own: its topology is the
/// template's ([`check_neutral`]), so the template's per-corner UVs fit it, and the cache keeps
/// its UVs and UV maps. Warns when neither has UVs.
fn with_template_uvs(model: &Model, mut neutral: Mesh) -> Mesh {
    if neutral.uvs.is_none() {
        match &model.template.uvs {
            Some(uvs) => {
                tracing::info!("the neutral has no UVs: the model template's are used");
                neutral.uvs = Some(uvs.clone());
            }
            None => tracing::warn!("neither the neutral nor the model's template has UVs: the rig has no UVs (no TEXCOORD, no uvmaps.exr)"),
        }
    }
    neutral
}

/// Synthesizes the expressions `expressions` (model indices) of `neutral` with `method`:
/// the stages of [`RigJob`] in a row. Expressions run in parallel; each is computed
/// independently, so results do not depend on the thread count.
pub fn synthesize(
    ctx: &ModelContext<'_>,
    neutral: &Mesh,
    expressions: &[usize],
    method: Method,
    settings: &SynthSettings,
) -> Result<Rig, SynthError> {
    let mut job = RigJob::global_fit(ctx, neutral.clone(), expressions, method, settings)?;
    job.local_expression(ctx, settings)?;
    job.local_identity(ctx, settings)?;
    Ok(job.finish())
}

/// A rig part-way through the synthesis stages of the pipeline (global fit → local
/// expression → local identity), so that each stage can run on its own worker:
/// [`RigJob::global_fit`], [`RigJob::local_expression`], [`RigJob::local_identity`],
/// [`RigJob::finish`].
pub struct RigJob<'c> {
    method: Method,
    neutral: Mesh,
    expressions: Vec<usize>,
    /// The model's expression names, by model index.
    names: Vec<String>,
    target: TargetContext<'c>,
    /// Per expression, the result so far (after the local expression stage).
    results: Vec<ExpressionResult>,
    seconds: BTreeMap<String, f64>,
    quality: RigQuality,
}

impl<'c> RigJob<'c> {
    /// Checks `neutral` (template topology), aligns it and fits the global model (Eq. 4–6).
    pub fn global_fit(
        ctx: &'c ModelContext<'_>,
        neutral: Mesh,
        expressions: &[usize],
        method: Method,
        settings: &SynthSettings,
    ) -> Result<RigJob<'c>, SynthError> {
        check_neutral(ctx.model, &neutral)?;
        let neutral = with_template_uvs(ctx.model, neutral);
        let t0 = Instant::now();
        let target = TargetContext::fit(ctx, &neutral.points, settings)?;
        let quality = assess(ctx, &target, method, expressions);
        if let Some(w) = &quality.warning {
            tracing::warn!("{w}");
        }
        let mut seconds = BTreeMap::new();
        seconds.insert("total".to_string(), t0.elapsed().as_secs_f64());
        Ok(RigJob {
            method,
            neutral,
            expressions: expressions.to_vec(),
            names: ctx.model.info.expressions.clone(),
            target,
            results: Vec::new(),
            seconds,
            quality,
        })
    }

    /// The sparse samples and local expression models of every expression (Eq. 7, 10, 13–16),
    /// or the whole result for the baselines.
    pub fn local_expression(&mut self, ctx: &'c ModelContext<'_>, settings: &SynthSettings) -> Result<(), SynthError> {
        let t0 = Instant::now();
        self.target.prepare_expression(ctx, &[self.method], settings)?;
        let target = &self.target;
        let method = self.method;
        self.results = self
            .expressions
            .par_iter()
            .map(|&e| start_expression(ctx, target, e, method, settings))
            .collect::<Result<_, _>>()?;
        *self.seconds.entry("total".to_string()).or_default() += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// The local identity models and the dense solve of every expression (Eq. 11–12).
    pub fn local_identity(&mut self, ctx: &'c ModelContext<'_>, settings: &SynthSettings) -> Result<(), SynthError> {
        let t0 = Instant::now();
        if self.results.len() != self.expressions.len() {
            return Err(SynthError::NotPrepared("local expression stage"));
        }
        self.target.prepare_identity(ctx, &[self.method])?;
        let target = &self.target;
        let method = self.method;
        let partial = std::mem::take(&mut self.results);
        self.results = self
            .expressions
            .par_iter()
            .zip(partial)
            .map(|(&e, p)| finish_expression(ctx, target, e, method, settings, p))
            .collect::<Result<_, _>>()?;
        *self.seconds.entry("total".to_string()).or_default() += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// The finished rig, every shape back in the input's frame and units.
    pub fn finish(self) -> Rig {
        let RigJob {
            method,
            neutral,
            expressions,
            names,
            target,
            results,
            mut seconds,
            quality,
        } = self;
        for (stage, s) in &target.seconds {
            *seconds.entry(stage.clone()).or_default() += s;
        }
        let shapes = expressions
            .iter()
            .zip(results)
            .map(|(&e, r)| {
                for (stage, s) in &r.seconds {
                    *seconds.entry(stage.clone()).or_default() += s;
                }
                RigShape {
                    name: names[e].clone(),
                    points: target.to_input_frame(&r.points),
                    solves: r.solves,
                    fold_guard_triangles: r.fold_guard_triangles,
                }
            })
            .collect();
        let rigid: Vec<f64> = target
            .alignment
            .residuals
            .iter()
            .zip(&target.alignment.weights)
            .filter(|(_, &w)| w > 0.0)
            .map(|(r, _)| r * r)
            .collect();
        Rig {
            method,
            neutral,
            shapes,
            alignment: target.alignment.transform,
            alignment_rms_mm: (rigid.iter().sum::<f64>() / rigid.len().max(1) as f64).sqrt(),
            global_fit_rms_mm: target.fit.rms_residual_mm,
            seconds,
            quality,
        }
    }
}
