//! Stage "ingest": name the cache, read the scan once (a regular file of bounded size), hash
//! those bytes, skip the scan when its cache already holds this input and model, else parse
//! the mesh from the same bytes (no second read: what is hashed is what is synthesized).

use std::path::Path;
use std::time::Duration;

use sha2::{Digest, Sha256};

use super::{Ingested, ScanInfo};
use crate::mesh::io::parse_mesh;
use crate::mesh::MeshError;
use crate::pipeline::job::{cached, check_cache_owner, JobError};
use crate::synth::ModelContext;

/// What ingest found.
pub enum Ingest {
    /// `out/<name>` already holds the cache of these bytes and this model.
    Cached,
    /// The scan, read and hashed.
    Read(Ingested),
}

/// How ingest treats an existing cache.
#[derive(Clone, Copy, Debug)]
pub struct IngestRules {
    /// Skip the scan when `out/<name>` records its SHA-256 and the model's hash (batch, daemon);
    /// `synth` always writes.
    pub skip_cached: bool,
    /// Refuse a scan of another file name whose stem names an existing cache
    /// ([`check_cache_owner`]).
    pub one_scan_per_cache: bool,
}

/// Stage "ingest" of `scan` (cache name `name`, output folder `out`): [`read_scan`], the
/// cache check, [`parse_scan`].
pub fn ingest(ctx: &ModelContext<'_>, scan: &Path, name: &str, out: &Path, rules: IngestRules) -> Result<Ingest, JobError> {
    if rules.one_scan_per_cache {
        check_cache_owner(out, name, scan)?;
    }
    let (info, data) = read_scan(scan, name)?;
    if rules.skip_cached && cached(out, name, &info.sha256, &ctx.model.info.content_hash) {
        return Ok(Ingest::Cached);
    }
    parse_scan(info, &data).map(Ingest::Read)
}

/// Reads the scan file (a regular file of at most [`crate::confine::MAX_MESH_BYTES`], opened
/// without blocking) and hashes its bytes: the scan's [`ScanInfo`] and its content.
pub fn read_scan(scan: &Path, name: &str) -> Result<(ScanInfo, Vec<u8>), JobError> {
    let read = |source| JobError::Read {
        file: scan.to_path_buf(),
        source: MeshError::Io {
            file: scan.to_path_buf(),
            source,
        },
    };
    let data = crate::confine::read_regular(scan, crate::confine::MAX_MESH_BYTES).map_err(read)?;
    let sha256 = hex::encode(Sha256::digest(&data));
    Ok((
        ScanInfo {
            path: scan.to_path_buf(),
            name: name.to_string(),
            sha256,
            bytes: data.len() as u64,
        },
        data,
    ))
}

/// The mesh of a scan read by [`read_scan`], parsed from those bytes.
pub fn parse_scan(scan: ScanInfo, data: &[u8]) -> Result<Ingested, JobError> {
    let mesh = parse_mesh(data, &scan.path).map_err(|source| JobError::Read {
        file: scan.path.clone(),
        source,
    })?;
    Ok(Ingested { scan, mesh })
}

/// [`ingest`], tried again after a transient failure ([`JobError::is_transient`]: the file
/// vanished, a network share hiccupped) up to `retries` more times, waiting `delay`, then
/// twice as long each time; `on_retry(attempt, error)` is told of each retry (attempts count
/// from 2).
pub fn ingest_with_retries(
    ctx: &ModelContext<'_>,
    scan: &Path,
    name: &str,
    out: &Path,
    rules: IngestRules,
    retries: u32,
    delay: Duration,
    mut on_retry: impl FnMut(u32, &JobError),
) -> Result<Ingest, JobError> {
    let mut attempt = 1;
    loop {
        match ingest(ctx, scan, name, out, rules) {
            Err(e) if e.is_transient() && attempt <= retries => {
                attempt += 1;
                on_retry(attempt, &e);
                std::thread::sleep(delay * 2u32.saturating_pow(attempt - 2));
            }
            other => return other,
        }
    }
}
