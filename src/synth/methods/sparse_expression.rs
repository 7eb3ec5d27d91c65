//! `ablation-sparse-expression`: the paper's ablation of Fig. 9 (2): sparse samples of the
//! global model's motion (Eq. 7) → local expression models (Eq. 10, 13–16) only, without the
//! local identity step.

use std::time::Instant;

use crate::model::global_fit::pose_expression;
use crate::synth::context::{ExpressionForm, ExpressionResult, ModelContext, TargetContext};
use crate::synth::methods::SynthMethod;
use crate::synth::{SynthError, SynthSettings};

/// Ablation: the local expression step alone ([`self`]).
pub struct SparseExpression;

impl SynthMethod for SparseExpression {
    fn name(&self) -> &'static str {
        "ablation-sparse-expression"
    }

    fn description(&self) -> &'static str {
        "Ablation (Fig. 9, 2): sparse samples → local expression models only."
    }

    /// In motion form, the target's neutral patches (the local identity models' fit) as the
    /// expression models' rest shapes.
    fn prepare_expression<'c>(
        &self,
        ctx: &'c ModelContext<'_>,
        target: &mut TargetContext<'c>,
        settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        if settings.expression_form == ExpressionForm::Motion {
            target.ensure_local_identity(ctx, settings)?;
        }
        Ok(())
    }

    /// The posed global model, then the local expression step (the neutral too).
    fn start(
        &self,
        ctx: &ModelContext<'_>,
        target: &TargetContext<'_>,
        e: usize,
        settings: &SynthSettings,
    ) -> Result<ExpressionResult, SynthError> {
        let t0 = Instant::now();
        let global_e = pose_expression(ctx.model, &target.fit, e);
        let (points, (en, it)) = target.local_expression_step(ctx, e, &global_e, settings)?;
        let mut r = ExpressionResult::new(points);
        r.solves.push(("local_expression".to_string(), en, it));
        r.seconds.push(("local_expression".to_string(), t0.elapsed().as_secs_f64()));
        Ok(r)
    }
}
