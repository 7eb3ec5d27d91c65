//! Stage "export": the finished rig written as the cache `out/<name>` ([`crate::cache`]) with
//! the input and model hashes, the registration report and the rig's quality in its manifest
//! (each recorded once).

use std::borrow::Cow;
use std::path::Path;

use super::{Registration, Solved};
use crate::cache::arkit::{arkit_rig, NameSet};
use crate::cache::manifest::InputInfo;
use crate::cache::{write_cache, CacheError, CacheOutput, CacheRequest};
use crate::pipeline::job::{JobError, JobSettings};
use crate::register::{similarity_report_from, RegistrationReport};
use crate::synth::rig::Rig;
use crate::synth::ModelContext;

/// Stage "export" of a solved rig into `out`.
pub fn export(ctx: &ModelContext<'_>, solved: &Solved, out: &Path, settings: &JobSettings) -> Result<CacheOutput, JobError> {
    let model = ctx.model;
    let report = registration_report(ctx, solved, settings);
    let scan = &solved.scan;
    let export_err = |source| JobError::Export {
        file: scan.path.clone(),
        source,
    };
    // The rig under the names the job asks for (ARKit: renamed, split halves combined).
    let (rig, names) = match settings.names {
        NameSet::Ict => (Cow::Borrowed(&solved.rig), None),
        NameSet::Arkit => {
            let (rig, notes) = arkit_rig(&solved.rig).map_err(|e| export_err(CacheError::Names(e.to_string())))?;
            for n in &notes {
                tracing::warn!("{}: ARKit names: {n}", scan.path.display());
            }
            (Cow::Owned(rig), Some(serde_json::json!({ "set": "arkit", "notes": notes })))
        }
    };
    let mut extra = manifest_extra(&rig, Some(&report));
    if let (Some(names), Some(o)) = (names, extra.as_object_mut()) {
        o.insert("names".into(), names);
    }
    let file = scan.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let request = CacheRequest {
        formats: settings.formats.clone(),
        units: settings.units,
        // The bytes ingest read, parsed and hashed: not hashed again.
        input: Some(InputInfo {
            file,
            sha256: scan.sha256.clone(),
            bytes: scan.bytes,
        }),
        model_id: Some(model.info.id()),
        model_hash: Some(model.info.content_hash.clone()),
        extra,
        ..CacheRequest::new(&scan.name)
    };
    write_cache(out, &rig, &request).map_err(export_err)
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

/// What the cache cannot know from the rig itself: the registration report and the rig's
/// quality block, recorded once each at the manifest's top level (the cache records the
/// alignment, the global fit's residual and every solve from the rig).
pub fn manifest_extra(rig: &Rig, registration: Option<&RegistrationReport>) -> serde_json::Value {
    let mut extra = serde_json::json!({ "quality": rig.quality });
    if let (Some(r), Some(o)) = (registration, extra.as_object_mut()) {
        o.insert("registration".into(), serde_json::to_value(r).unwrap_or(serde_json::Value::Null));
    }
    extra
}
