//! Stage "local identity": the local identity models and the dense solve of every expression
//! (Eq. 11–12, [`crate::synth::rig::RigJob::local_identity`]), then the finished rig in the
//! scan's frame and units.

use super::{Expressed, Solved};
use crate::pipeline::job::{JobError, JobSettings, Stage};
use crate::synth::ModelContext;

/// Stage "local identity" of a rig after its local expression stage.
pub fn local_identity<'c>(ctx: &'c ModelContext<'_>, expressed: Expressed<'c>, settings: &JobSettings) -> Result<Solved, JobError> {
    let Expressed {
        scan,
        mut rig,
        registration,
    } = expressed;
    rig.local_identity(ctx, &settings.synth).map_err(|source| JobError::Synth {
        file: scan.path.clone(),
        stage: Stage::LocalIdentity,
        source,
    })?;
    Ok(Solved {
        scan,
        rig: rig.finish(),
        registration,
    })
}
