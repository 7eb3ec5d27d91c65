//! The ingest daemon (`rigsynth watch`): scans dropped into a watched root become caches.
//!
//! ```text
//! ROOT/ingest/      scans are dropped here (temporary names *.part, *.tmp, dotfiles ignored)
//! ROOT/processing/  claimed scans, by an atomic link-and-unlink from ingest/
//! ROOT/done/        scans whose cache is complete in out/
//! ROOT/failed/      scans that could not be processed, each with <name>.error.json
//! ROOT/out/         the caches, out/<file stem>/
//! ```
//!
//! A polling loop lists `ingest/`, waits until a file's size and mtime have not changed for the
//! stability period ([`stability`]), claims it ([`root::Root::claim`]) and hands it to a bounded
//! crossbeam channel feeding the workers ([`watch`]); a scan is only claimed when a worker slot
//! is free, so memory stays bounded however many scans arrive. Scans found in `processing/` at
//! start-up (a previous run was killed) are processed again; cache writes are atomic and
//! idempotent (skipped when the cache already records the same input and model hashes), so a
//! scan never ends up with a partial or a second cache.

pub mod config;
pub mod failure;
pub mod fs_events;
pub mod journal;
pub mod model_watch;
pub mod root;
pub mod server;
pub mod sidecar;
pub mod stability;
pub mod status;
pub mod sweep;
pub mod watch;
