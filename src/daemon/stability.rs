//! Size/mtime stability: a file is ready when its size and modification time have not changed
//! for a given period, so a scan still being written (slowly, or over a network share) is not
//! picked up half-written.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};

use super::root::Seen;

/// Tracks the files of a folder across listings.
#[derive(Debug)]
pub struct Stability {
    period: Duration,
    state: HashMap<PathBuf, (u64, Option<SystemTime>, Instant)>,
}

impl Stability {
    /// A tracker that reports a file once its size and modification time have stayed unchanged
    /// for `period` (the config's `stable_ms`).
    pub fn new(period: Duration) -> Stability {
        Stability {
            period,
            state: HashMap::new(),
        }
    }

    /// Records a listing made at `now`; returns the files unchanged for the period, in the
    /// listing's order. Files no longer listed are forgotten.
    pub fn observe(&mut self, listing: &[Seen], now: Instant) -> Vec<PathBuf> {
        self.state.retain(|p, _| listing.iter().any(|s| &s.path == p));
        let mut ready = Vec::new();
        for s in listing {
            let entry = self.state.entry(s.path.clone()).or_insert((s.bytes, s.modified, now));
            if entry.0 != s.bytes || entry.1 != s.modified {
                *entry = (s.bytes, s.modified, now);
            } else if now.duration_since(entry.2) >= self.period {
                ready.push(s.path.clone());
            }
        }
        ready
    }

    /// When the earliest file still settling becomes ready, if it stays unchanged.
    pub fn next_deadline(&self) -> Option<Instant> {
        self.state.values().map(|&(_, _, since)| since + self.period).min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_growing_file_is_not_ready() {
        let mut st = Stability::new(Duration::from_millis(100));
        let t0 = Instant::now();
        let seen = |bytes| {
            vec![Seen {
                path: PathBuf::from("a.obj"),
                bytes,
                modified: None,
            }]
        };
        assert!(st.observe(&seen(10), t0).is_empty());
        assert!(st.observe(&seen(20), t0 + Duration::from_millis(150)).is_empty(), "grew");
        assert!(st.observe(&seen(20), t0 + Duration::from_millis(200)).is_empty(), "not yet stable");
        assert_eq!(st.observe(&seen(20), t0 + Duration::from_millis(260)), vec![PathBuf::from("a.obj")]);
        assert!(st.observe(&[], t0 + Duration::from_millis(300)).is_empty());
        assert!(
            st.observe(&seen(20), t0 + Duration::from_millis(500)).is_empty(),
            "forgotten, seen anew"
        );
    }
}
