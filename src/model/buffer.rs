//! Large float arrays that are either owned or borrowed from the model file's bytes held in
//! memory ([`ModelBytes`]), so a multi-gigabyte model is shared by every worker without being
//! copied per array.
//!
//! The file is read into memory rather than memory-mapped: a mapped file that is overwritten
//! or truncated underneath (a new model copied over the old one) kills the process with
//! SIGBUS, and a model whose bytes can change after loading cannot be verified by its hash.

use std::ops::Deref;
use std::sync::Arc;

/// A model file's bytes, read once, held as 4-byte words (so `f32` arrays, whose offsets in
/// the file are multiples of 4, are viewed in place without a per-access cast check), never
/// changed afterwards.
pub struct ModelBytes {
    words: Vec<u32>,
    len: usize,
}

impl ModelBytes {
    /// Reads exactly `len` bytes from `r`; refused when `r` holds more (it is being rewritten).
    pub fn read_from(mut r: impl std::io::Read, len: usize) -> std::io::Result<ModelBytes> {
        let mut words = vec![0u32; len.div_ceil(4)];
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
        let mut words = vec![0u32; bytes.len().div_ceil(4)];
        bytemuck::cast_slice_mut::<u32, u8>(&mut words[..])[..bytes.len()].copy_from_slice(bytes);
        ModelBytes { words, len: bytes.len() }
    }
}

impl Deref for ModelBytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &bytemuck::cast_slice::<u32, u8>(&self.words)[..self.len]
    }
}

/// A read-only `[f32]`, owned or shared from the model's bytes.
#[derive(Clone)]
pub struct Floats(Repr);

#[derive(Clone)]
enum Repr {
    Owned(Arc<Vec<f32>>),
    /// `len` floats from word `start` of the file's bytes.
    Shared {
        bytes: Arc<ModelBytes>,
        start: usize,
        len: usize,
    },
}

impl Floats {
    /// Wraps an owned vector.
    pub fn owned(v: Vec<f32>) -> Floats {
        Floats(Repr::Owned(Arc::new(v)))
    }

    /// `len` floats at byte `offset` of `bytes`, if 4-byte aligned and in bounds (little-endian
    /// host).
    pub fn shared(bytes: Arc<ModelBytes>, offset: usize, len: usize) -> Option<Floats> {
        let end = offset.checked_add(len.checked_mul(4)?)?;
        if end > bytes.len() || !offset.is_multiple_of(4) || !cfg!(target_endian = "little") {
            return None;
        }
        Some(Floats(Repr::Shared {
            bytes,
            start: offset / 4,
            len,
        }))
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
            Repr::Shared { bytes, start, len } => bytemuck::cast_slice(&bytes.words[*start..*start + *len]),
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
