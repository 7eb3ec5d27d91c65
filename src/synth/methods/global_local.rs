//! `global-local`: the paper's method (§6): the global fit (Eq. 4–6) → sparse samples of its
//! motion (Eq. 7) → local expression models (Eq. 10, 13–16) → dense samples → local identity
//! models (Eq. 11–12, 13–16), reconstructed over the coarse shape where the global model
//! predicts no motion ([`crate::synth::fade`]) and around folds the training data does not show
//! ([`crate::synth::guard`]).

use std::collections::BTreeMap;
use std::time::Instant;

use crate::model::expected::ExpectedError;
use crate::model::global_fit::pose_expression;
use crate::model::Model;
use crate::synth::context::{DenseConstraints, ExpressionForm, ExpressionResult, ModelContext, TargetContext};
use crate::synth::fade::motion_weights;
use crate::synth::methods::SynthMethod;
use crate::synth::reconstruct::Backdrop;
use crate::synth::{SynthError, SynthSettings};

/// The paper's method ([`self`]).
pub struct GlobalLocal;

impl SynthMethod for GlobalLocal {
    fn name(&self) -> &'static str {
        "global-local"
    }

    fn description(&self) -> &'static str {
        "The paper's method: global fit → sparse samples → local expression models → dense samples → local identity models."
    }

    /// Training's held-out validation of `global-local` (`ModelInfo::validation`).
    fn expected_errors(&self, model: &Model) -> BTreeMap<String, ExpectedError> {
        model
            .info
            .validation
            .as_ref()
            .map(|v| v.global_local_expected_error.clone())
            .unwrap_or_default()
    }

    /// The local identity models (in motion form their neutral patches are also the expression
    /// models' rest shapes) and, for motion-form dense constraints over absolute-form
    /// expression models, the neutral's own expression solve.
    fn prepare_expression<'c>(
        &self,
        ctx: &'c ModelContext<'_>,
        target: &mut TargetContext<'c>,
        settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        target.ensure_local_identity(ctx, settings)?;
        if settings.dense_constraints == DenseConstraints::Motion && settings.expression_form != ExpressionForm::Motion {
            target.ensure_expression_neutral(ctx, settings)?;
        }
        Ok(())
    }

    /// The dense-constraint identity system.
    fn prepare_identity<'c>(&self, ctx: &'c ModelContext<'_>, target: &mut TargetContext<'c>) -> Result<(), SynthError> {
        target.ensure_identity_dense(ctx)
    }

    /// Steps 1–3: the posed global model (kept for [`Self::finish`]) and the local expression
    /// step; the neutral is the input itself (the identity models reproduce it exactly).
    fn start(
        &self,
        ctx: &ModelContext<'_>,
        target: &TargetContext<'_>,
        e: usize,
        settings: &SynthSettings,
    ) -> Result<ExpressionResult, SynthError> {
        let model = ctx.model;
        if e == model.info.neutral {
            return Ok(ExpressionResult::new(target.neutral.clone()));
        }
        let t0 = Instant::now();
        let global_e = pose_expression(model, &target.fit, e);
        let (points, (en, it)) = target.local_expression_step(ctx, e, &global_e, settings)?;
        let mut r = ExpressionResult::new(points);
        r.global_pose = Some(global_e);
        r.solves.push(("local_expression".to_string(), en, it));
        r.seconds.push(("local_expression".to_string(), t0.elapsed().as_secs_f64()));
        Ok(r)
    }

    /// Step 4: dense samples of the local expression result → the local identity solve,
    /// reconstructed over the coarse shape (motion fade), with the fold guard's rounds.
    fn finish(
        &self,
        ctx: &ModelContext<'_>,
        target: &TargetContext<'_>,
        e: usize,
        settings: &SynthSettings,
        partial: ExpressionResult,
    ) -> Result<ExpressionResult, SynthError> {
        let model = ctx.model;
        if e == model.info.neutral {
            return Ok(partial);
        }
        let ExpressionResult {
            points: expr,
            mut solves,
            mut seconds,
            global_pose,
            ..
        } = partial;
        let t1 = Instant::now();
        let dense: Vec<[f64; 3]> = match settings.dense_constraints {
            DenseConstraints::Positions => expr,
            // In motion form the sparse result already is the target plus a motion.
            DenseConstraints::Motion if settings.expression_form == ExpressionForm::Motion => expr,
            DenseConstraints::Motion => {
                let n = target.expression_neutral()?;
                target
                    .neutral
                    .iter()
                    .zip(&expr)
                    .zip(n)
                    .map(|((t, k), n)| [t[0] + k[0] - n[0], t[1] + k[1] - n[1], t[2] + k[2] - n[2]])
                    .collect()
            }
        };
        let system = target
            .identity_dense
            .as_ref()
            .ok_or(SynthError::NotPrepared("dense identity system"))?;
        let (posed, (en, it)) = target.local_identity_solve(ctx, system, &ctx.dense, e, &dense)?;
        // Reconstructed over the coarse shape: the local correction fades out where the global
        // model predicts no motion (`fade`), and gives way where it folds a triangle that neither
        // the training data nor the coarse shape folds (`guard`).
        let global_e = global_pose.unwrap_or_else(|| pose_expression(model, &target.fit, e));
        let coarse = target.coarse(&global_e);
        let mut weights = motion_weights(&global_e, &target.global_neutral, settings.motion_fade_mm);
        let mut points = ctx.reconstruct_over(
            &posed,
            Some(&Backdrop {
                points: &coarse,
                patch_weight: &weights,
            }),
        );
        let mut guarded = 0usize;
        let rounds = if ctx.known_folds.is_some() { settings.fold_guard_rounds } else { 0 };
        for round in 0..rounds {
            let known = ctx.known_folds.as_ref().map_or(&[][..], |k| &k[e][..]);
            let folded = ctx.fold_guard.artifacts(&points, &target.neutral, &coarse, known);
            if folded.is_empty() {
                break;
            }
            guarded += folded.len();
            let region = ctx.fold_guard.region(&folded, 1 + 2 * round, 2 + round);
            for (w, g) in weights.iter_mut().zip(&region) {
                *w *= 1.0 - g;
            }
            points = ctx.reconstruct_over(
                &posed,
                Some(&Backdrop {
                    points: &coarse,
                    patch_weight: &weights,
                }),
            );
        }
        if guarded > 0 {
            tracing::debug!(expression = %model.info.expressions[e], triangles = guarded, "fold guard: the coarse shape stands in around folded triangles");
        }
        solves.push(("local_identity".to_string(), en, it));
        seconds.push(("local_identity".to_string(), t1.elapsed().as_secs_f64()));
        Ok(ExpressionResult {
            points,
            solves,
            seconds,
            fold_guard_triangles: guarded,
            global_pose: None,
        })
    }
}
