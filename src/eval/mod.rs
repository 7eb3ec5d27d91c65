//! Evaluation against held-out ground truth (paper §7): metrics, the report, plots.

pub mod metrics;
pub mod plots;
pub mod report;
pub mod run;
pub mod validate;

pub use report::EvalReport;
pub use run::{evaluate, evaluate_keeping, EvalError, KeptShapes};
