//! Pixels: the built-in bitmap font ([`font`]), an RGB image with PNG encoding ([`image`]), a
//! front-view triangle rasterizer ([`triangles`]) and the UV-space rasterizer of per-vertex
//! values ([`uv`]).
//!
//! Shared by the cache (the contact sheet `preview.png`, the UV-space delta maps) and the
//! evaluation's plots, so neither needs a system font or graphics library. Low in the module
//! table: it uses only `mesh` (triangulation).

pub mod font;
pub mod image;
pub mod triangles;
pub mod uv;
