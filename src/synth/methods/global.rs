//! `global`: the paper's first baseline, the posed global multilinear model ([VT02]): the
//! global fit of the neutral (Eq. 4, with its own identity prior when validation chose one,
//! `SynthSettings::vt02_prior`) posed into the expression (Eq. 5–6).

use std::time::Instant;

use crate::model::global_fit::pose_expression;
use crate::synth::context::{ExpressionResult, ModelContext, TargetContext};
use crate::synth::methods::SynthMethod;
use crate::synth::{SynthError, SynthSettings};

/// The [VT02] baseline ([`self`]).
pub struct Global;

impl SynthMethod for Global {
    fn name(&self) -> &'static str {
        "global"
    }

    fn description(&self) -> &'static str {
        "The posed global multilinear model ([VT02])."
    }

    /// Its own global fit when its prior differs from the target's.
    fn prepare_expression<'c>(
        &self,
        ctx: &'c ModelContext<'_>,
        target: &mut TargetContext<'c>,
        settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        target.ensure_vt02_fit(ctx, settings)
    }

    /// Eq. 6 for expression `e`.
    fn start(
        &self,
        ctx: &ModelContext<'_>,
        target: &TargetContext<'_>,
        e: usize,
        _settings: &SynthSettings,
    ) -> Result<ExpressionResult, SynthError> {
        let t0 = Instant::now();
        let mut r = ExpressionResult::new(pose_expression(ctx.model, target.vt02_fit.as_ref().unwrap_or(&target.fit), e));
        r.seconds.push(("global_pose".to_string(), t0.elapsed().as_secs_f64()));
        Ok(r)
    }
}
