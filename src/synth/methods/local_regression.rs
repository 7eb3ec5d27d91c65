//! `local-regression`: an addition to the paper, rigsynth's default when the model has it:
//! regional ridge regression of every expression's motion on the neutral's own shape, region by
//! region, several layouts averaged ([`crate::model::regression`]); where the prediction folds a
//! triangle that neither the training data nor the mean motion (`copy-delta`) folds, the mean
//! motion stands in, smoothly ([`crate::synth::guard`]).

use std::collections::BTreeMap;
use std::time::Instant;

use crate::model::expected::ExpectedError;
use crate::model::Model;
use crate::synth::context::{regional_motion, regression_trained, ExpressionResult, ModelContext, TargetContext};
use crate::synth::methods::SynthMethod;
use crate::synth::{SynthError, SynthSettings};

/// The regional regression ([`self`]).
pub struct LocalRegression;

impl SynthMethod for LocalRegression {
    fn name(&self) -> &'static str {
        "local-regression"
    }

    fn description(&self) -> &'static str {
        "Regional ridge regression of every expression's motion on the neutral's own shape, region by region, several layouts averaged."
    }

    /// Only models trained with the regression.
    fn available(&self, model: &Model) -> bool {
        regression_trained(model)
    }

    /// The regression's leave-one-out error (`ModelInfo::regression`).
    fn expected_errors(&self, model: &Model) -> BTreeMap<String, ExpectedError> {
        model.info.regression.as_ref().map(|r| r.expected_error.clone()).unwrap_or_default()
    }

    /// The neutral's per-vertex identity coefficients.
    fn prepare_expression<'c>(
        &self,
        ctx: &'c ModelContext<'_>,
        target: &mut TargetContext<'c>,
        _settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        target.ensure_regression(ctx)
    }

    /// The regressed motion with the fold guard's rounds against the mean motion (the neutral:
    /// the input itself).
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
        let coef = target.regression.as_ref().ok_or(SynthError::NotPrepared("regional regression"))?;
        let d = ctx.identities.motion_basis(&model.global, e);
        let mut points = regional_motion(ctx, target, &d, Some(coef));
        // Where the prediction folds a triangle that neither the training data nor the
        // copy of the mean motion folds, the copy stands in (smoothly).
        let copy = regional_motion(ctx, target, &d, None);
        let rounds = if ctx.known_folds.is_some() { settings.fold_guard_rounds } else { 0 };
        let mut weight = vec![0.0f64; points.len()];
        let regressed = points.clone();
        let mut guarded = 0usize;
        // Tight regions, twice global-local's rounds: the prediction is good right up to
        // the fold. (Without the exemption of the folds training shows, the guard also
        // takes the folds this identity's truth has: fewer introduced folds, but 30% more
        // position error on the tissue family — docs/results.md.)
        for round in 0..2 * rounds {
            let known = ctx.known_folds.as_ref().map_or(&[][..], |k| &k[e][..]);
            let folded = ctx.fold_guard.artifacts(&points, &target.neutral, &copy, known);
            if folded.is_empty() {
                break;
            }
            guarded += folded.len();
            let region = ctx.fold_guard.region(&folded, round / 2, 1 + round / 2);
            for (w, g) in weight.iter_mut().zip(&region) {
                *w = 1.0 - (1.0 - *w) * (1.0 - g);
            }
            points = regressed
                .iter()
                .zip(&copy)
                .zip(&weight)
                .map(|((r, c), &w)| [r[0] + w * (c[0] - r[0]), r[1] + w * (c[1] - r[1]), r[2] + w * (c[2] - r[2])])
                .collect();
        }
        let mut r = ExpressionResult::new(points);
        r.fold_guard_triangles = guarded;
        r.seconds.push(("local_regression".to_string(), t0.elapsed().as_secs_f64()));
        Ok(r)
    }
}
