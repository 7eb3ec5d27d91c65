//! Cache names in use by a worker: two scans with the same file stem (`anna.obj`, `anna.ply`)
//! would write the same cache `out/anna`, which one process must not do concurrently
//! ([`crate::cache::write_cache`]). A worker holds the name's lock while it checks and writes
//! the cache; a second scan of that name waits, then finds the cache (skipped when it is the
//! same input, replaced otherwise).

use std::collections::HashSet;
use std::sync::{Condvar, Mutex, PoisonError};

/// The set of cache names being written.
#[derive(Debug, Default)]
pub struct NameLocks {
    held: Mutex<HashSet<String>>,
    freed: Condvar,
}

/// Holds one name until dropped.
#[derive(Debug)]
pub struct NameGuard<'a> {
    locks: &'a NameLocks,
    name: String,
}

impl NameLocks {
    /// An empty set: every name free.
    pub fn new() -> NameLocks {
        NameLocks::default()
    }

    /// Waits until `name` is free and takes it.
    pub fn lock(&self, name: &str) -> NameGuard<'_> {
        let mut held = self.held.lock().unwrap_or_else(PoisonError::into_inner);
        while held.contains(name) {
            held = self.freed.wait(held).unwrap_or_else(PoisonError::into_inner);
        }
        held.insert(name.to_string());
        NameGuard {
            locks: self,
            name: name.to_string(),
        }
    }
}

impl Drop for NameGuard<'_> {
    fn drop(&mut self) {
        self.locks.held.lock().unwrap_or_else(PoisonError::into_inner).remove(&self.name);
        self.locks.freed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn one_holder_per_name() {
        let locks = NameLocks::new();
        let inside = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for _ in 0..50 {
                        let _g = locks.lock("anna");
                        assert_eq!(inside.fetch_add(1, Ordering::SeqCst), 0);
                        let _other = locks.lock("ben");
                        inside.fetch_sub(1, Ordering::SeqCst);
                    }
                });
            }
        });
    }
}
