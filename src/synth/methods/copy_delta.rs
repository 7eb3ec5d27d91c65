//! `copy-delta`: a baseline added to the paper's: the mean training motion of each expression
//! added to the neutral (no model of this identity): [`crate::synth::context::regional_motion`]
//! with the mean training identity `ū`.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::model::expected::ExpectedError;
use crate::model::Model;
use crate::synth::context::{regional_motion, ExpressionResult, ModelContext, TargetContext};
use crate::synth::methods::SynthMethod;
use crate::synth::{SynthError, SynthSettings};

/// The mean-motion baseline ([`self`]).
pub struct CopyDelta;

impl SynthMethod for CopyDelta {
    fn name(&self) -> &'static str {
        "copy-delta"
    }

    fn description(&self) -> &'static str {
        "The mean training motion of each expression added to the neutral (no model)."
    }

    /// Measured at training next to the regression's (`ModelInfo::regression`).
    fn expected_errors(&self, model: &Model) -> BTreeMap<String, ExpectedError> {
        model
            .info
            .regression
            .as_ref()
            .map(|r| r.copy_expected_error.clone())
            .unwrap_or_default()
    }

    /// The neutral plus the mean training motion into `e` (the neutral: the input itself).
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
        let mut r = ExpressionResult::new(regional_motion(ctx, target, &ctx.identities.motion_basis(&model.global, e), None));
        r.seconds.push(("copy_delta".to_string(), t0.elapsed().as_secs_f64()));
        Ok(r)
    }
}
