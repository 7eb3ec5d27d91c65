//! `ablation-sparse-identity`: the paper's ablation of Fig. 9 (3): sparse samples of the global
//! model's motion (Eq. 7), at the markers only, → local identity models (Eq. 11–12, 13–16),
//! without the local expression step.

use std::time::Instant;

use crate::model::global_fit::pose_expression;
use crate::synth::context::{ExpressionResult, ModelContext, TargetContext};
use crate::synth::methods::SynthMethod;
use crate::synth::{SynthError, SynthSettings};

/// Ablation: the local identity step on the markers ([`self`]).
pub struct SparseIdentity;

impl SynthMethod for SparseIdentity {
    fn name(&self) -> &'static str {
        "ablation-sparse-identity"
    }

    fn description(&self) -> &'static str {
        "Ablation (Fig. 9, 3): sparse samples → local identity models."
    }

    /// The local identity models and their marker-constraint system.
    fn prepare_expression<'c>(
        &self,
        ctx: &'c ModelContext<'_>,
        target: &mut TargetContext<'c>,
        settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        target.ensure_local_identity(ctx, settings)?;
        target.ensure_identity_sparse(ctx)
    }

    /// The local identity step on the coarse shape's positions at the markers; the neutral is
    /// the input itself (the identity models reproduce it exactly).
    fn start(
        &self,
        ctx: &ModelContext<'_>,
        target: &TargetContext<'_>,
        e: usize,
        _settings: &SynthSettings,
    ) -> Result<ExpressionResult, SynthError> {
        let model = ctx.model;
        if e == model.info.neutral {
            return Ok(ExpressionResult::new(target.neutral.clone()));
        }
        let t0 = Instant::now();
        let coarse = target.coarse(&pose_expression(model, &target.fit, e));
        let system = target.identity_sparse()?;
        let (points, (en, it)) = target.local_identity_step(ctx, system, &ctx.markers_only, e, &coarse)?;
        let mut r = ExpressionResult::new(points);
        r.solves.push(("local_identity".to_string(), en, it));
        r.seconds.push(("local_identity".to_string(), t0.elapsed().as_secs_f64()));
        Ok(r)
    }
}
