//! Datasets of faces in one topology: the `rigsynth.dataset/1` format (see `docs/formats.md`),
//! loading with validation, writing, and the procedural face generator in [`procedural`].
//!
//! In memory every coordinate is in millimetres, whatever the units on disk.

pub mod decimate;
pub mod format;
pub mod ict;
pub mod ict_laws;
pub mod load;
pub mod procedural;
pub mod stats;
pub mod write;

pub use load::{check_dataset, load_dataset, DatasetError, Problem};
pub use write::{write_dataset, WriteError};

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::mesh::Mesh;

/// The format tag of `dataset.json`.
pub const DATASET_FORMAT: &str = "rigsynth.dataset/1";

/// Length units a dataset or scan may be written in. Inside rigsynth everything is mm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Millimetres (`"mm"`; 1 mm per unit), rigsynth's internal unit.
    Mm,
    /// Centimetres (`"cm"`; 10 mm per unit).
    Cm,
    /// Metres (`"m"`; 1000 mm per unit).
    M,
}

impl Units {
    /// Millimetres per unit.
    pub fn to_mm(self) -> f64 {
        match self {
            Units::Mm => 1.0,
            Units::Cm => 10.0,
            Units::M => 1000.0,
        }
    }
    /// Parses "mm", "cm" or "m".
    pub fn parse(s: &str) -> Option<Units> {
        match s {
            "mm" => Some(Units::Mm),
            "cm" => Some(Units::Cm),
            "m" => Some(Units::M),
            _ => None,
        }
    }
    /// The name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Units::Mm => "mm",
            Units::Cm => "cm",
            Units::M => "m",
        }
    }
}

/// A complete data tensor: `#identities × #expressions` meshes sharing the template's topology.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Folder the dataset was read from, if any.
    pub root: Option<PathBuf>,
    /// Units of the files on disk (the data here is already in mm).
    pub units: Units,
    /// Topology, UVs and (generic) neutral points in mm.
    pub template: Mesh,
    /// Identity names, in tensor order.
    pub identities: Vec<String>,
    /// Expression names, in tensor order.
    pub expressions: Vec<String>,
    /// Index of the neutral expression in `expressions`.
    pub neutral: usize,
    /// All shapes, flat: shape of identity `i`, expression `e` is
    /// `shapes[(i * #E + e) * 3 * #V ..][.. 3 * #V]`, xyz interleaved, mm, f32.
    pub shapes: Vec<f32>,
    /// Named template vertices (e.g. `noseTip`).
    pub landmarks: BTreeMap<String, u32>,
    /// Optional artist patch layout: one patch id per template vertex.
    pub patches: Option<Vec<u32>>,
    /// Optional sparse sample (marker) vertices.
    pub markers: Option<Vec<u32>>,
    /// Optional vertices errors are measured on.
    pub eval_vertices: Option<Vec<u32>>,
}

impl Dataset {
    /// Number of template vertices `#V`.
    pub fn n_vertices(&self) -> usize {
        self.template.n_vertices()
    }
    /// Number of identities.
    pub fn n_identities(&self) -> usize {
        self.identities.len()
    }
    /// Number of expressions (neutral included).
    pub fn n_expressions(&self) -> usize {
        self.expressions.len()
    }
    /// Shape of identity `i` in expression `e`: `3 · #V` floats, xyz interleaved, mm.
    pub fn shape(&self, i: usize, e: usize) -> &[f32] {
        let n = 3 * self.n_vertices();
        let o = (i * self.n_expressions() + e) * n;
        &self.shapes[o..o + n]
    }
    /// Mutable shape of identity `i` in expression `e`.
    pub fn shape_mut(&mut self, i: usize, e: usize) -> &mut [f32] {
        let n = 3 * self.n_vertices();
        let o = (i * self.n_expressions() + e) * n;
        &mut self.shapes[o..o + n]
    }
    /// Shape of identity `i`, expression `e` as `#V` points in f64 mm.
    pub fn shape_points(&self, i: usize, e: usize) -> Vec<[f64; 3]> {
        self.shape(i, e)
            .chunks_exact(3)
            .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
            .collect()
    }

    /// Every field but the (large) shape array, which is left empty.
    pub fn clone_without_shapes(&self) -> Dataset {
        Dataset {
            root: self.root.clone(),
            units: self.units,
            template: self.template.clone(),
            identities: self.identities.clone(),
            expressions: self.expressions.clone(),
            neutral: self.neutral,
            shapes: Vec::new(),
            landmarks: self.landmarks.clone(),
            patches: self.patches.clone(),
            markers: self.markers.clone(),
            eval_vertices: self.eval_vertices.clone(),
        }
    }
}
