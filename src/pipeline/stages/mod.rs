//! The stages of one scan → one cache, one file each, every stage taking the previous stage's
//! typed output and returning its own:
//!
//! ```text
//! scan ─ingest─▶ Ingested ─register─▶ Registered ─global_fit─▶ Fitted
//!      ─local_expression─▶ Expressed ─local_identity─▶ Solved ─export─▶ CacheOutput
//! ```
//!
//! The staged worker pipeline ([`crate::pipeline::runner`]) runs each on its own workers and
//! only moves these values through channels; [`crate::pipeline::job::run_job`] is the same
//! stages in a row. Each value carries the [`ScanInfo`] of its scan (path, cache name and the
//! SHA-256 of the bytes that were read: the scan is read and hashed once, by ingest).

pub mod export;
pub mod global_fit;
pub mod ingest;
pub mod local_expression;
pub mod local_identity;
pub mod register;

use std::path::PathBuf;

use crate::mesh::Mesh;
use crate::register::RegistrationReport;
use crate::synth::rig::{Rig, RigJob};

pub use crate::pipeline::runner::{run_pipeline, JobInput, Outcome, PipelineEvent, PipelineSettings, StageCounts, StageLoad};

/// Which scan a value belongs to.
#[derive(Clone, Debug)]
pub struct ScanInfo {
    /// The scan file.
    pub path: PathBuf,
    /// Its cache name ([`crate::pipeline::job::cache_name`]).
    pub name: String,
    /// SHA-256 of the bytes read (lowercase hex).
    pub sha256: String,
    /// Size of the scan file in bytes.
    pub bytes: u64,
}

/// Output of [`ingest`]: the scan read (once) and hashed (from the same bytes).
#[derive(Clone, Debug)]
pub struct Ingested {
    /// The scan.
    pub scan: ScanInfo,
    /// The mesh as read, in the scan's topology and units.
    pub mesh: Mesh,
}

/// How a scan reached the template's topology.
#[derive(Clone, Debug)]
pub enum Registration {
    /// The scan already is in the template's topology: its similarity alignment is the one the
    /// global fit computes (reported by [`export`] from the rig, not computed twice).
    SameTopology,
    /// The scan was registered onto the template ([`crate::register::to_template_with`]).
    Registered(Box<RegistrationReport>),
}

/// Output of [`register`]: the neutral in the template's topology (scan units).
#[derive(Clone, Debug)]
pub struct Registered {
    /// The scan.
    pub scan: ScanInfo,
    /// The neutral, `#V` template vertices, in the scan's frame and units.
    pub mesh: Mesh,
    /// How it got there.
    pub registration: Registration,
}

/// Output of [`global_fit`]: the rig after alignment and the global fit (Eq. 4–6).
pub struct Fitted<'c> {
    /// The scan.
    pub scan: ScanInfo,
    /// The rig so far.
    pub rig: RigJob<'c>,
    /// How the neutral reached the template's topology.
    pub registration: Registration,
}

/// Output of [`local_expression`]: the rig after the local expression stage (Eq. 7, 10,
/// 13–16; the whole result for the baselines).
pub struct Expressed<'c> {
    /// The scan.
    pub scan: ScanInfo,
    /// The rig so far.
    pub rig: RigJob<'c>,
    /// How the neutral reached the template's topology.
    pub registration: Registration,
}

/// Output of [`local_identity`]: the finished rig (Eq. 11–12), in the scan's frame and units.
pub struct Solved {
    /// The scan.
    pub scan: ScanInfo,
    /// Every shape of the rig.
    pub rig: Rig,
    /// How the neutral reached the template's topology.
    pub registration: Registration,
}

pub use export::export;
pub use global_fit::global_fit;
pub use ingest::ingest;
pub use local_expression::local_expression;
pub use local_identity::local_identity;
pub use register::register;
