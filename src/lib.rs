//! rigsynth: identity-specific facial expression rigs from one neutral face scan.
//!
//! The library implements Wang, Bradley, Zafeiriou, Beeler: *Facial Expression Synthesis using a
//! Global-Local Multilinear Framework*. The binary (`src/main.rs`) is glue over these modules;
//! `docs/architecture.md` shows how they fit together and `docs/method.md` maps each equation of the
//! paper to the function implementing it.

#![deny(missing_docs)]

pub mod atomic;
pub mod cache;
pub mod confine;
pub mod daemon;
pub mod dataset;
pub mod eval;
pub mod mesh;
pub mod model;
pub mod parsers;
pub mod pipeline;
pub mod progress;
pub mod raster;
pub mod register;
pub mod review;
pub mod sidecar;
pub mod sparse;
pub mod synth;
pub mod take;
