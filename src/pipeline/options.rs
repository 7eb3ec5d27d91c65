//! Per-job options: what a scan's rig should contain (method, expression subset, cache formats,
//! units). They come, most specific last, from the defaults, the daemon's config file, the
//! command line, an ingest folder's own settings, and the scan's `<scan>.job.json` sidecar
//! ([`crate::daemon::sidecar`]); [`JobOptions::overlay`] combines two layers.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::job::JobSettings;
use crate::cache::arkit::NameSet;
use crate::cache::CacheFormat;
use crate::dataset::Units;
use crate::model::Model;
use crate::synth::rig::expression_indices;
use crate::synth::{Method, SynthSettings};

/// Options of a job; `None` leaves the layer below in charge.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JobOptions {
    /// Synthesis method: `global-local` (default), `global`, `transfer`, or an ablation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<Method>,
    /// Only these expressions (model names); empty or absent: every expression but the neutral.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expressions: Option<Vec<String>>,
    /// Cache formats: `glb`, `gltf`, `usda`, `exr`, `obj`, `preview` (default glb, usda, exr,
    /// preview; the manifest is always written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub formats: Option<Vec<String>>,
    /// Units of the scan's coordinates: `mm` (default), `cm` or `m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<Units>,
    /// Shape names in the cache: `ict` (default: the model's, `eyeBlink_L`) or `arkit` (Apple
    /// ARKit's 52, `eyeBlinkLeft`, ICT's split `browInnerUp`/`cheekPuff` halves combined; see
    /// docs/cache-formats.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<NameSet>,
}

/// Why options are unusable (naming where they came from).
#[derive(Debug, thiserror::Error)]
pub enum OptionsError {
    /// A cache format is unknown, an expression is not in the model, or the method is not
    /// available with the model.
    #[error("{source_of}: {what}")]
    Invalid {
        /// Where the options came from: a `<scan>.job.json` sidecar, an ingest folder of the
        /// daemon's config, or `the command line`.
        source_of: PathBuf,
        /// What is wrong.
        what: String,
    },
}

impl JobOptions {
    /// `self` with every option `over` sets replaced by `over`'s.
    pub fn overlay(&self, over: &JobOptions) -> JobOptions {
        JobOptions {
            method: over.method.or(self.method),
            expressions: over.expressions.clone().or_else(|| self.expressions.clone()),
            formats: over.formats.clone().or_else(|| self.formats.clone()),
            units: over.units.or(self.units),
            names: over.names.or(self.names),
        }
    }

    /// The formats, checked; the default set when absent.
    pub fn format_set(&self, source_of: &Path) -> Result<BTreeSet<CacheFormat>, OptionsError> {
        match &self.formats {
            None => Ok(CacheFormat::default_set()),
            Some(list) => CacheFormat::parse_list(&list.join(",")).map_err(|e| OptionsError::Invalid {
                source_of: source_of.to_path_buf(),
                what: e.to_string(),
            }),
        }
    }

    /// Checks what can be checked without a model (formats).
    pub fn validate(&self, source_of: &Path) -> Result<(), OptionsError> {
        self.format_set(source_of).map(|_| ())
    }

    /// The job settings for `model`; `source_of` names the file (or flag) the options came from
    /// in errors.
    pub fn settings(&self, model: &Model, synth: &SynthSettings, source_of: &Path) -> Result<JobSettings, OptionsError> {
        let invalid = |what: String| OptionsError::Invalid {
            source_of: source_of.to_path_buf(),
            what,
        };
        let names = self.expressions.clone().unwrap_or_default();
        Ok(JobSettings {
            expressions: expression_indices(model, &names).map_err(|e| invalid(e.to_string()))?,
            method: match self.method {
                Some(m) if !m.available(model) => {
                    return Err(invalid(format!(
                        "method {} is not available with this model (it has no regional regression; retrain it)",
                        m.name()
                    )))
                }
                Some(m) => m,
                None => Method::default_for(model),
            },
            synth: synth.clone(),
            formats: self.format_set(source_of)?,
            units: self.units.unwrap_or(Units::Mm),
            names: self.names.unwrap_or_default(),
        })
    }
}
