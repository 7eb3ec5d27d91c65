//! `transfer`: the paper's second baseline, deformation transfer ([SP04],
//! [`crate::synth::transfer`]) of the global model's motion from its fit of the neutral onto the
//! neutral itself, anchored at the coarse shape (Eq. 7).

use std::time::Instant;

use crate::model::global_fit::pose_expression;
use crate::synth::context::{ExpressionResult, ModelContext, TargetContext};
use crate::synth::methods::SynthMethod;
use crate::synth::{SynthError, SynthSettings};

/// The [SP04] baseline ([`self`]).
pub struct Transfer;

impl SynthMethod for Transfer {
    fn name(&self) -> &'static str {
        "transfer"
    }

    fn description(&self) -> &'static str {
        "Deformation transfer of the global model's motion onto the neutral ([SP04])."
    }

    /// The transfer factorisation.
    fn prepare_expression<'c>(
        &self,
        ctx: &'c ModelContext<'_>,
        target: &mut TargetContext<'c>,
        _settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        target.ensure_transfer(ctx)
    }

    /// The posed global model's deformation transferred onto the neutral.
    fn start(
        &self,
        ctx: &ModelContext<'_>,
        target: &TargetContext<'_>,
        e: usize,
        _settings: &SynthSettings,
    ) -> Result<ExpressionResult, SynthError> {
        let t0 = Instant::now();
        let global_e = pose_expression(ctx.model, &target.fit, e);
        let anchor = target.coarse(&global_e);
        let solver = target.transfer()?;
        let mut r = ExpressionResult::new(solver.transfer(&global_e, &anchor));
        r.seconds.push(("transfer".to_string(), t0.elapsed().as_secs_f64()));
        Ok(r)
    }
}
