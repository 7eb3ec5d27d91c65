//! Large float arrays that are either owned or borrowed from a memory-mapped model file, so a
//! multi-gigabyte model is shared by every worker without being copied.

use std::ops::Deref;
use std::sync::Arc;

/// A read-only `[f32]`, owned or memory-mapped.
#[derive(Clone)]
pub struct Floats(Repr);

#[derive(Clone)]
enum Repr {
    Owned(Arc<Vec<f32>>),
    Mapped { map: Arc<memmap2::Mmap>, offset: usize, len: usize },
}

impl Floats {
    /// Wraps an owned vector.
    pub fn owned(v: Vec<f32>) -> Floats {
        Floats(Repr::Owned(Arc::new(v)))
    }

    /// `len` floats at byte `offset` of `map`, if aligned and in bounds (little-endian host).
    pub fn mapped(map: Arc<memmap2::Mmap>, offset: usize, len: usize) -> Option<Floats> {
        let end = offset.checked_add(len.checked_mul(4)?)?;
        if end > map.len() || !cfg!(target_endian = "little") {
            return None;
        }
        bytemuck::try_cast_slice::<u8, f32>(&map[offset..end]).ok()?;
        Some(Floats(Repr::Mapped { map, offset, len }))
    }

    /// True when the data lives in a memory map.
    pub fn is_mapped(&self) -> bool {
        matches!(self.0, Repr::Mapped { .. })
    }
}

impl Deref for Floats {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match &self.0 {
            Repr::Owned(v) => v,
            Repr::Mapped { map, offset, len } => bytemuck::cast_slice(&map[*offset..*offset + 4 * *len]),
        }
    }
}

impl std::fmt::Debug for Floats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Floats({} values{})", self.len(), if self.is_mapped() { ", mapped" } else { "" })
    }
}

impl PartialEq for Floats {
    fn eq(&self, other: &Floats) -> bool {
        self[..] == other[..]
    }
}
