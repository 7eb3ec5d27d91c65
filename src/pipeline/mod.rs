//! Scans to caches without a person at the keyboard: the job that turns one scan into one
//! cache ([`job`]), the expansion of command-line inputs into a sorted, sharded list of scans
//! ([`inputs`]), and the farm batch run over many scans with a bounded worker pool ([`batch`]).
//!
//! ```text
//! INPUT... ──inputs::expand──▶ sorted scans ──inputs::shard──▶ this task's scans
//!   ──bounded channel──▶ N workers: skip if cached (manifest hashes) │ read → synth → write_cache
//!   ──bounded channel──▶ outcomes (done / skipped / failed, naming the scan)
//! ```
//!
//! The model is loaded once (memory-mapped) and its [`crate::synth::ModelContext`] built once
//! and shared by every worker.

pub mod batch;
pub mod inputs;
pub mod job;
