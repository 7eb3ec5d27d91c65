//! Scans to caches without a person at the keyboard: the stages that turn one scan into one
//! cache, one file each ([`stages`]), one job's settings, errors and the stages in a row
//! ([`job`]), the staged worker pipeline joining them with bounded channels ([`runner`]),
//! the expansion of command-line inputs into a sorted, sharded list of scans ([`inputs`]), and
//! the farm batch run over many scans ([`batch`]) with its shard from the scheduler
//! ([`scheduler`]), its per-shard summary ([`shard_summary`]) merged by `batch --collect`
//! ([`batch_report`]), its stop on SIGTERM ([`stop_signal`]) and the clearing of what a killed
//! run left ([`leftovers`]).
//!
//! ```text
//! INPUT... ──inputs::expand──▶ sorted scans ──inputs::shard──▶ this task's scans
//!   ──bounded channel──▶ ingest (skip if cached) → register → global fit → local expression
//!   → local identity → export ──events──▶ outcomes (done / skipped / failed, naming the scan)
//! ```
//!
//! The model is loaded once (memory-mapped) and its [`crate::synth::ModelContext`] built once
//! and shared by every worker.

pub mod batch;
pub mod batch_report;
pub mod inputs;
pub mod job;
pub mod leftovers;
pub mod name_lock;
pub mod options;
pub mod runner;
pub mod scheduler;
pub mod shard_summary;
pub mod stages;
pub mod stop_signal;
