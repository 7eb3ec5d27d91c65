//! Stage "register": the scan as a neutral in the model template's topology. A scan already in
//! that topology keeps its points (its similarity alignment is the global fit's, reported by
//! export); another topology is registered onto the template
//! ([`crate::register::to_template_with`], with the scan's `<scan>.landmarks.json` sidecar
//! when present). The result is checked (vertex count, faces, finite coordinates, no
//! degenerate faces).

use super::{Ingested, Registered, Registration};
use crate::dataset::Units;
use crate::pipeline::job::{JobError, Stage};
use crate::register::{register as register_scan, sidecar_landmarks, RegisterError, RegisterSettings};
use crate::synth::rig::check_neutral;
use crate::synth::ModelContext;

/// The registration settings of a scan in `units`.
pub fn settings(units: Units) -> RegisterSettings {
    RegisterSettings {
        scan_units: units,
        ..Default::default()
    }
}

/// Stage "register" of an ingested scan in `units`.
pub fn register(ctx: &ModelContext<'_>, ingested: Ingested, units: Units) -> Result<Registered, JobError> {
    let Ingested { scan, mesh } = ingested;
    let failed = |source: RegisterError| JobError::Register {
        file: scan.path.clone(),
        source,
    };
    let (mesh, registration) = if mesh.same_topology(&ctx.model.template) {
        (mesh, Registration::SameTopology)
    } else {
        let landmarks = sidecar_landmarks(&scan.path).map_err(|e| failed(e.into()))?;
        let reg = register_scan(ctx.model, &mesh, landmarks.as_ref(), &settings(units)).map_err(failed)?;
        (reg.mesh, Registration::Registered(Box::new(reg.report)))
    };
    check_neutral(ctx.model, &mesh).map_err(|source| JobError::Synth {
        file: scan.path.clone(),
        stage: Stage::Register,
        source,
    })?;
    Ok(Registered { scan, mesh, registration })
}
