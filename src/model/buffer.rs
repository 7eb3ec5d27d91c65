//! Large float arrays that are either owned or borrowed from the model file's bytes held in
//! memory ([`ModelBytes`]), so a multi-gigabyte model is shared by every worker without being
//! copied per array.
//!
//! The file is read into memory rather than memory-mapped: a mapped file that is overwritten
//! or truncated underneath (a new model copied over the old one) kills the process with
//! SIGBUS, and a model whose bytes can change after loading cannot be verified by its hash.

use std::ops::Deref;
use std::sync::Arc;

/// A model file's bytes, read once, 8-byte aligned (so `f32` and `f64` arrays can be viewed in
/// place), never changed afterwards.
pub struct ModelBytes {
    words: Vec<u64>,
    len: usize,
}

impl ModelBytes {
    /// Reads exactly `len` bytes from `r`; refused when `r` holds more (it is being rewritten).
    pub fn read_from(mut r: impl std::io::Read, len: usize) -> std::io::Result<ModelBytes> {
        let mut words = vec![0u64; len.div_ceil(8)];
        let buf: &mut [u8] = bytemuck::cast_slice_mut(&mut words[..]);
        r.read_exact(&mut buf[..len])?;
        // Longer than when it was measured: it is being rewritten.
        let mut probe = [0u8; 1];
        if r.read(&mut probe)? != 0 {
            return Err(std::io::Error::other("the file grew while it was read (being rewritten?)"));
        }
        Ok(ModelBytes { words, len })
    }

    /// A copy of `bytes`.
    pub fn from_slice(bytes: &[u8]) -> ModelBytes {
        let mut words = vec![0u64; bytes.len().div_ceil(8)];
        bytemuck::cast_slice_mut::<u64, u8>(&mut words[..])[..bytes.len()].copy_from_slice(bytes);
        ModelBytes { words, len: bytes.len() }
    }
}

impl Deref for ModelBytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &bytemuck::cast_slice::<u64, u8>(&self.words)[..self.len]
    }
}

/// A read-only `[f32]`, owned or shared from the model's bytes.
#[derive(Clone)]
pub struct Floats(Repr);

#[derive(Clone)]
enum Repr {
    Owned(Arc<Vec<f32>>),
    Shared { bytes: Arc<ModelBytes>, offset: usize, len: usize },
}

impl Floats {
    /// Wraps an owned vector.
    pub fn owned(v: Vec<f32>) -> Floats {
        Floats(Repr::Owned(Arc::new(v)))
    }

    /// `len` floats at byte `offset` of `bytes`, if aligned and in bounds (little-endian host).
    pub fn shared(bytes: Arc<ModelBytes>, offset: usize, len: usize) -> Option<Floats> {
        let end = offset.checked_add(len.checked_mul(4)?)?;
        if end > bytes.len() || !cfg!(target_endian = "little") {
            return None;
        }
        bytemuck::try_cast_slice::<u8, f32>(&bytes[offset..end]).ok()?;
        Some(Floats(Repr::Shared { bytes, offset, len }))
    }

    /// True when the data is used in place from the model file's bytes (not copied).
    pub fn is_shared(&self) -> bool {
        matches!(self.0, Repr::Shared { .. })
    }
}

impl Deref for Floats {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match &self.0 {
            Repr::Owned(v) => v,
            Repr::Shared { bytes, offset, len } => bytemuck::cast_slice(&bytes[*offset..*offset + 4 * *len]),
        }
    }
}

impl std::fmt::Debug for Floats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Floats({} values{})", self.len(), if self.is_shared() { ", shared" } else { "" })
    }
}

impl PartialEq for Floats {
    fn eq(&self, other: &Floats) -> bool {
        self[..] == other[..]
    }
}
