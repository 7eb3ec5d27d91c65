//! The procedural face generator (placeholder until the generator lands).
use crate::dataset::Dataset;
pub struct SynthConfig { pub identities: usize, pub expressions: usize, pub vertices: usize, pub seed: u64 }
impl Default for SynthConfig { fn default() -> Self { SynthConfig { identities: 40, expressions: 21, vertices: 10000, seed: 1 } } }
#[derive(Debug, thiserror::Error)]
#[error("generator not available")]
pub struct SynthError;
pub fn generate(_cfg: &SynthConfig) -> Result<Dataset, SynthError> { Err(SynthError) }
