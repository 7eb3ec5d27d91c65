//! Stage "local expression": sparse samples of the global motion and the local expression
//! models of every expression (Eq. 7, 10, 13–16), or the whole result for the baselines
//! ([`crate::synth::rig::RigJob::local_expression`]).

use super::{Expressed, Fitted};
use crate::pipeline::job::{JobError, JobSettings, Stage};
use crate::synth::ModelContext;

/// Stage "local expression" of a fitted rig.
pub fn local_expression<'c>(ctx: &'c ModelContext<'_>, fitted: Fitted<'c>, settings: &JobSettings) -> Result<Expressed<'c>, JobError> {
    let Fitted {
        scan,
        mut rig,
        registration,
    } = fitted;
    rig.local_expression(ctx, &settings.synth).map_err(|source| JobError::Synth {
        file: scan.path.clone(),
        stage: Stage::LocalExpression,
        source,
    })?;
    Ok(Expressed { scan, rig, registration })
}
