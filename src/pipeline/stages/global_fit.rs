//! Stage "global fit": the rig of a registered neutral started — alignment into the model
//! frame and the global fit (Eq. 4–6, [`crate::synth::rig::RigJob::global_fit`]).

use super::{Fitted, Registered};
use crate::pipeline::job::{JobError, JobSettings, Stage};
use crate::synth::rig::RigJob;
use crate::synth::ModelContext;

/// Stage "global fit" of a registered neutral.
pub fn global_fit<'c>(ctx: &'c ModelContext<'_>, registered: Registered, settings: &JobSettings) -> Result<Fitted<'c>, JobError> {
    let Registered { scan, mesh, registration } = registered;
    let rig = RigJob::global_fit(ctx, mesh, &settings.expressions, settings.method, &settings.synth).map_err(|source| JobError::Synth {
        file: scan.path.clone(),
        stage: Stage::GlobalFit,
        source,
    })?;
    Ok(Fitted { scan, rig, registration })
}
