//! The procedural face generator (in progress).
