//! Progress of the library's long steps (reading a dataset, training, evaluating, a batch), for
//! a front end to draw: a step says what it does and how many units it has ([`Task::begin`]),
//! then counts them off ([`Task::advance`]); the front end's [`Observer`] turns that into
//! progress bars with counts and an ETA. Without an observer (the default, and in tests) a
//! task costs an atomic load.
//!
//! Hand-written rather than built on `tracing` spans (tracing-indicatif): the library then
//! depends on no drawing crate, and a step's count is part of its API instead of a span field
//! convention.

use std::sync::OnceLock;

/// What a front end implements to show progress.
pub trait Observer: Send + Sync {
    /// A step began: `what` it does, in `total` units (0: unknown).
    fn begin(&self, what: &str, total: u64) -> Box<dyn Counter>;
}

/// One running step of an [`Observer`]; dropped when the step ends.
pub trait Counter: Send + Sync {
    /// `n` more units are done.
    fn advance(&self, n: u64);
}

static OBSERVER: OnceLock<Box<dyn Observer>> = OnceLock::new();

/// Installs the process's observer; false when one was installed already (it stays).
pub fn set_observer(observer: Box<dyn Observer>) -> bool {
    OBSERVER.set(observer).is_ok()
}

/// A step whose progress is shown while it lives. `Sync`: parallel workers may advance it.
pub struct Task(Option<Box<dyn Counter>>);

impl Task {
    /// Begins a step of `total` units (0: unknown).
    pub fn begin(what: &str, total: usize) -> Task {
        Task(OBSERVER.get().map(|o| o.begin(what, total as u64)))
    }

    /// `n` more units are done.
    pub fn advance(&self, n: usize) {
        if let Some(c) = &self.0 {
            c.advance(n as u64);
        }
    }

    /// One more unit is done.
    pub fn inc(&self) {
        self.advance(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::Arc;

    struct Count(Arc<AtomicU64>);
    impl Counter for Count {
        fn advance(&self, n: u64) {
            self.0.fetch_add(n, Ordering::Relaxed);
        }
    }
    struct Recorder(Arc<AtomicU64>);
    impl Observer for Recorder {
        fn begin(&self, _: &str, _: u64) -> Box<dyn Counter> {
            Box::new(Count(self.0.clone()))
        }
    }

    #[test]
    fn tasks_reach_the_observer_once_installed() {
        let done = Arc::new(AtomicU64::new(0));
        assert!(set_observer(Box::new(Recorder(done.clone()))));
        assert!(!set_observer(Box::new(Recorder(done.clone()))), "the first observer stays");
        let t = Task::begin("counting", 10);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| (0..5).for_each(|_| t.inc()));
            }
        });
        t.advance(3);
        assert_eq!(done.load(Ordering::Relaxed), 23);
    }
}
