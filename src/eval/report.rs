//! The evaluation report (`eval --report FILE.json`): a contract other tools read, so names are
//! only ever added, never renamed. Schema: `schemas/eval-report.schema.json`.

use std::collections::BTreeMap;

/// Mean errors of one group of shapes.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroupErrors {
    /// Mean over the group's shapes of the per-shape mean vertex distance to the ground truth (mm).
    pub position_error_mm: f64,
    /// Mean over the group's shapes of the per-shape mean vertex-normal angle to the ground truth
    /// (degrees).
    pub normal_error_deg: f64,
}

/// Errors of one method.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MethodReport {
    /// Mean over all evaluated shapes.
    pub position_error_mm: f64,
    /// Mean vertex-normal angle to the ground truth over all evaluated shapes (degrees).
    pub normal_error_deg: f64,
    /// Total over all evaluated shapes.
    pub flipped_triangles: usize,
    /// Means per expression and per identity.
    pub per_expression: BTreeMap<String, GroupErrors>,
    /// Means per evaluated identity, keyed by identity name.
    pub per_identity: BTreeMap<String, GroupErrors>,
    /// Extension: the largest per-shape mean position error (mm).
    #[serde(default)]
    pub worst_position_error_mm: f64,
    /// Extension: number of shapes evaluated.
    #[serde(default)]
    pub shapes: usize,
    /// Extension: of `flipped_triangles`, those also turned more than 90° from the input
    /// neutral's — folds the method introduced, not folds of the ground truth it left out.
    #[serde(default)]
    pub introduced_flips: usize,
}

/// The whole report.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalReport {
    /// Keyed by method name: `global-local`, `global`, `transfer`, `ablation-sparse-expression`,
    /// `ablation-sparse-identity`.
    pub methods: BTreeMap<String, MethodReport>,
    /// The evaluated identities (their neutrals went in), in the order asked for.
    pub identities: Vec<String>,
    /// The evaluated expressions (every dataset expression but the neutral), in dataset order.
    pub expressions: Vec<String>,
    /// The model's id.
    pub model: String,
    /// Seconds per stage, summed over identities.
    pub seconds: BTreeMap<String, f64>,
    /// Extension: warnings (e.g. an evaluated identity that was in training).
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Extension (end-to-end mode, [`crate::eval::raw`]): how the raw scans were registered and
    /// how far the registered neutrals are from the true ones; absent for clean neutrals.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub registration: Option<crate::eval::raw::RegistrationSummary>,
}

/// Accumulates per-shape errors into a [`MethodReport`].
#[derive(Default)]
pub struct Accumulator {
    pos: Vec<(String, String, f64, f64)>,
    flipped: usize,
    introduced: usize,
}

impl Accumulator {
    /// Records the errors `e` of one synthesized shape: `identity` in `expression`.
    pub fn add(&mut self, identity: &str, expression: &str, e: &crate::eval::metrics::ShapeErrors) {
        self.pos.push((
            identity.to_string(),
            expression.to_string(),
            e.position_error_mm,
            e.normal_error_deg,
        ));
        self.flipped += e.flipped_triangles;
        self.introduced += e.introduced_flips;
    }

    /// The report of everything added: overall means, means per expression and per identity,
    /// totals of flipped triangles and the worst shape's position error.
    pub fn finish(&self) -> MethodReport {
        let mean = |it: &mut dyn Iterator<Item = &(String, String, f64, f64)>| {
            let (mut p, mut n, mut c) = (0.0, 0.0, 0usize);
            for x in it {
                p += x.2;
                n += x.3;
                c += 1;
            }
            let c = c.max(1) as f64;
            GroupErrors {
                position_error_mm: p / c,
                normal_error_deg: n / c,
            }
        };
        let all = mean(&mut self.pos.iter());
        let mut per_expression = BTreeMap::new();
        let mut per_identity = BTreeMap::new();
        for (id, ex, _, _) in &self.pos {
            per_expression
                .entry(ex.clone())
                .or_insert_with(|| mean(&mut self.pos.iter().filter(|x| &x.1 == ex)));
            per_identity
                .entry(id.clone())
                .or_insert_with(|| mean(&mut self.pos.iter().filter(|x| &x.0 == id)));
        }
        MethodReport {
            position_error_mm: all.position_error_mm,
            normal_error_deg: all.normal_error_deg,
            flipped_triangles: self.flipped,
            per_expression,
            per_identity,
            worst_position_error_mm: self.pos.iter().map(|x| x.2).fold(0.0, f64::max),
            shapes: self.pos.len(),
            introduced_flips: self.introduced,
        }
    }
}
