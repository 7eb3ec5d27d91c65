//! Stage "export": the finished rig written as the cache `out/<name>` ([`crate::cache`]) with
//! the input and model hashes, the registration report and the rig's quality in its manifest.

use std::path::Path;

use super::{Registration, Solved};
use crate::cache::{write_cache, CacheOutput, CacheRequest};
use crate::pipeline::job::{JobError, JobSettings};
use crate::register::{similarity_report_from, RegistrationReport};
use crate::synth::rig::Rig;
use crate::synth::ModelContext;

/// Stage "export" of a solved rig into `out`.
pub fn export(ctx: &ModelContext<'_>, solved: &Solved, out: &Path, settings: &JobSettings) -> Result<CacheOutput, JobError> {
    let model = ctx.model;
    let report = registration_report(ctx, solved, settings);
    let request = CacheRequest {
        formats: settings.formats.clone(),
        units: settings.units,
        input_file: Some(solved.scan.path.clone()),
        model_id: Some(model.info.id()),
        model_hash: Some(model.info.content_hash.clone()),
        extra: with_registration(diagnostics(&solved.rig), Some(&report)),
        ..CacheRequest::new(&solved.scan.name)
    };
    write_cache(out, &solved.rig, &request).map_err(|source| JobError::Export {
        file: solved.scan.path.clone(),
        source,
    })
}

/// The registration report of a solved rig: the registration's own, or for a scan already in
/// the template's topology the similarity alignment the global fit computed.
pub fn registration_report(ctx: &ModelContext<'_>, solved: &Solved, settings: &JobSettings) -> RegistrationReport {
    match &solved.registration {
        Registration::Registered(report) => (**report).clone(),
        Registration::SameTopology => {
            let rig = &solved.rig;
            let seconds = rig.seconds.get("align").copied().unwrap_or(0.0);
            similarity_report_from(
                ctx.model,
                &rig.neutral,
                &rig.alignment,
                rig.alignment_rms_mm,
                seconds,
                &super::register::settings(settings.units),
            )
        }
    }
}

/// `diagnostics` with the registration report as its `registration` member (the cache copies it
/// to the manifest's top-level `registration`).
pub fn with_registration(mut diagnostics: serde_json::Value, report: Option<&RegistrationReport>) -> serde_json::Value {
    if let (Some(r), Some(obj)) = (report, diagnostics.as_object_mut()) {
        obj.insert("registration".into(), serde_json::to_value(r).unwrap_or(serde_json::Value::Null));
    }
    diagnostics
}

/// The solver diagnostics and alignment of a rig, as recorded in the cache manifest.
pub fn diagnostics(rig: &Rig) -> serde_json::Value {
    serde_json::json!({
        "alignment": {"scale": rig.alignment.scale, "rotation": rig.alignment.rotation, "translation": rig.alignment.translation, "rms_mm": rig.alignment_rms_mm},
        "global_fit_rms_mm": rig.global_fit_rms_mm,
        "quality": rig.quality,
        "solves": rig.shapes.iter().map(|s| serde_json::json!({
            "expression": s.name,
            "stages": s.solves.iter().map(|(stage, e, it)| serde_json::json!({"stage": stage, "energy": e, "iterations": it})).collect::<Vec<_>>(),
            "fold_guard_triangles": s.fold_guard_triangles,
        })).collect::<Vec<_>>(),
    })
}
