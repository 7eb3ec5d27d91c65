//! Evaluation against held-out ground truth (paper §7): metrics, the report, plots.

pub mod metrics;
pub mod plots;
pub mod raw;
pub mod report;
pub mod run;
pub mod validate;

pub use report::EvalReport;
pub use run::{evaluate, evaluate_from, evaluate_keeping, EvalError, KeptShapes, NeutralInput};
