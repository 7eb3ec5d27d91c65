//! Evaluation against held-out ground truth (paper §7): metrics, the report, plots.

pub mod metrics;
pub mod report;
pub mod run;

pub use report::EvalReport;
pub use run::{evaluate, EvalError};
