//! How good a rig is expected to be: the model's held-out error per expression for the method
//! used (measured at training), and how far this neutral lies from the training identities —
//! a warning when it is outside what the model has seen, where those figures do not hold.
//!
//! Two distances, each a z-score whose training identities score about 1:
//! * global: the global fit's identity coefficients `u` against the training rows of
//!   `U_id`, `sqrt(mean_c ((u_c − ū_c)/σ_c)²)`;
//! * regional: the regional regression's regions ([`crate::model::regression::RegionSystems::z_score`]).
//!
//! A neutral is extrapolating when either exceeds [`EXTRAPOLATION_FACTOR`] times the 95th
//! percentile of the training identities' own scores.

use std::collections::BTreeMap;

use crate::model::expected::{percentile, ExpectedError};
use crate::model::Model;
use crate::synth::{Method, ModelContext, TargetContext};

/// How many times the training identities' 95th-percentile distance a neutral may lie.
pub const EXTRAPOLATION_FACTOR: f64 = 1.5;

/// The quality block of a rig (manifest `quality`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct RigQuality {
    /// The method the rig was made with.
    pub method: String,
    /// The method training's validation chose as the default (`None`: not validated).
    pub validated_method: Option<String>,
    /// Per expression of the rig: the held-out error measured at training for this method
    /// (absent for methods training does not measure).
    pub expected_error: BTreeMap<String, ExpectedError>,
    /// Global identity distance of this neutral (z, ~1 for training identities).
    pub identity_z: f64,
    /// The training identities' 95th percentile of the same.
    pub identity_z_p95: f64,
    /// Regional distance (when the model has the regression).
    pub regional_z: Option<f64>,
    /// The training identities' 95th percentile of the same.
    pub regional_z_p95: Option<f64>,
    /// Set when the neutral is outside what the model has seen.
    pub warning: Option<String>,
}

/// The expected error per expression of `method` as stored in `model`
/// ([`crate::synth::methods::SynthMethod::expected_errors`]).
pub fn expected_errors(model: &Model, method: Method) -> BTreeMap<String, ExpectedError> {
    method.imp().expected_errors(model)
}

/// Global z of identity coefficients `u` (`r` values) against the model's training rows, and
/// the training rows' own 95th percentile.
fn global_z(model: &Model, u: &[f64]) -> (f64, f64) {
    let uid = &model.global.tucker.u_identity;
    let (n, r) = (uid.nrows(), uid.ncols());
    let mean: Vec<f64> = (0..r).map(|c| (0..n).map(|i| uid[(i, c)]).sum::<f64>() / n.max(1) as f64).collect();
    let sd: Vec<f64> = (0..r)
        .map(|c| {
            ((0..n).map(|i| (uid[(i, c)] - mean[c]).powi(2)).sum::<f64>() / n.max(1) as f64)
                .sqrt()
                .max(1e-12)
        })
        .collect();
    let z = |row: &dyn Fn(usize) -> f64| ((0..r).map(|c| ((row(c) - mean[c]) / sd[c]).powi(2)).sum::<f64>() / r.max(1) as f64).sqrt();
    let training: Vec<f64> = (0..n).map(|i| z(&|c| uid[(i, c)])).collect();
    (z(&|c| u.get(c).copied().unwrap_or(0.0)), percentile(&training, 0.95))
}

/// The quality of a rig made with `method` for the prepared target.
pub fn assess(ctx: &ModelContext<'_>, target: &TargetContext<'_>, method: Method, expressions: &[usize]) -> RigQuality {
    let model = ctx.model;
    let all = expected_errors(model, method);
    let expected_error = expressions
        .iter()
        .filter_map(|&e| all.get(&model.info.expressions[e]).map(|x| (model.info.expressions[e].clone(), *x)))
        .collect();
    let (identity_z, identity_z_p95) = global_z(model, &target.fit.u_identity);
    let regional_z = target.regression_z.or_else(|| {
        let sys = ctx.regression.as_ref()?;
        let ridge = model.info.regression.as_ref()?.ridge;
        let flat: Vec<f64> = target.neutral.iter().flat_map(|p| p.iter().copied()).collect();
        Some(sys.z_score(&ctx.identities, &flat, ridge))
    });
    let regional_z_p95 = model.info.regression.as_ref().map(|r| r.training_z_p95);
    let mut reasons = Vec::new();
    if identity_z > EXTRAPOLATION_FACTOR * identity_z_p95 {
        reasons.push(format!("its global identity distance {identity_z:.2} exceeds {EXTRAPOLATION_FACTOR} × the training identities' 95th percentile {identity_z_p95:.2}"));
    }
    if let (Some(z), Some(p)) = (regional_z, regional_z_p95) {
        if z > EXTRAPOLATION_FACTOR * p {
            reasons.push(format!(
                "its regional distance {z:.2} exceeds {EXTRAPOLATION_FACTOR} × the training identities' 95th percentile {p:.2}"
            ));
        }
    }
    let warning = (!reasons.is_empty()).then(|| {
        format!(
            "this neutral lies outside the faces the model was trained on ({}): the expected errors do not hold for it",
            reasons.join("; ")
        )
    });
    RigQuality {
        method: method.name().into(),
        validated_method: model.info.validation.as_ref().map(|v| v.method.clone()),
        expected_error,
        identity_z,
        identity_z_p95,
        regional_z,
        regional_z_p95,
        warning,
    }
}
