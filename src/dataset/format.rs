//! `dataset.json` (format `rigsynth.dataset/1`) and the artist patch layout file
//! (`rigsynth.patches/1`). Both are contracts other tools write: fields are only ever added.

use std::collections::BTreeMap;

/// The contents of `DATASET/dataset.json`. Unknown fields are ignored (forward compatible).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DatasetJson {
    /// Must be `"rigsynth.dataset/1"`.
    pub format: String,
    /// "mm" | "cm" | "m" (kept as text so that a wrong value is reported, not a parse error).
    pub units: String,
    /// Which expression is the neutral face.
    pub neutral: String,
    /// Expression names; each has a file `<identity>/<expression>.obj` (or `.ply`).
    pub expressions: Vec<String>,
    /// Identity names; each is a folder.
    pub identities: Vec<String>,
    /// Optional template mesh (topology + UVs), relative to the dataset folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub template: Option<String>,
    /// Optional named template vertices.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmarks: Option<BTreeMap<String, u32>>,
    /// Optional artist patch layout file, relative to the dataset folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patches: Option<String>,
    /// Optional sparse sample (marker) vertices.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub markers: Option<Vec<u32>>,
    /// Optional vertices errors are measured on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_vertices: Option<Vec<u32>>,
}

/// The format tag of patch layout files.
pub const PATCHES_FORMAT: &str = "rigsynth.patches/1";

/// An artist patch layout: one patch id per template vertex (`labels`), ids `0..n` all used.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PatchesJson {
    /// Must be `"rigsynth.patches/1"`.
    pub format: String,
    /// Patch id per template vertex.
    pub labels: Vec<u32>,
    /// Optional patch names, indexed by id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub names: Option<Vec<String>>,
}
