//! USD in OpenUSD's binary crate format, written by rigsynth itself: the compressions
//! ([`compression`]), the crate file writer ([`crate_writer`]) and the rig's UsdSkel stage as
//! crate specs ([`skel_stage`]). The `usdc` and `usdz` cache formats
//! ([`crate::cache::formats::usdc`], [`crate::cache::formats::usdz`]) are built on these.

pub mod compression;
pub mod crate_writer;
pub mod skel_stage;
