//! The synthesis methods, one file each, behind one trait ([`SynthMethod`]) and one registry
//! ([`REGISTRY`], in report order): the paper's four steps (`global-local`), the regional
//! regression (`local-regression`), its two baselines (`global` [VT02], `transfer` [SP04]), the
//! mean-motion baseline (`copy-delta`) and the ablations of its Fig. 9.
//!
//! A method names what it needs per target (the `ensure_*` helpers of [`TargetContext`]) in
//! [`SynthMethod::prepare_expression`] / [`SynthMethod::prepare_identity`], and computes one
//! expression in [`SynthMethod::start`] (pipeline stage "local expression") and
//! [`SynthMethod::finish`] (stage "local identity"). [`Method`] names a registry entry; the
//! free functions [`synthesize_expression`], [`start_expression`] and [`finish_expression`]
//! dispatch through it.
//!
//! Adding a method: a new file here with a unit type implementing [`SynthMethod`], its
//! `pub mod` line and its line in [`REGISTRY`] (where it sits is its place in reports).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::sync::OnceLock;

use crate::model::expected::ExpectedError;
use crate::model::Model;
use crate::synth::context::{check_finite, ExpressionResult, ModelContext, TargetContext};
use crate::synth::{SynthError, SynthSettings};

pub mod copy_delta;
pub mod global;
pub mod global_local;
pub mod local_regression;
pub mod sparse_expression;
pub mod sparse_identity;
pub mod transfer;

/// Every synthesis method, in report order. A new method is one line here (and its `pub mod`
/// line above).
pub static REGISTRY: &[&dyn SynthMethod] = &[
    &global_local::GlobalLocal,
    &local_regression::LocalRegression,
    &global::Global,
    &transfer::Transfer,
    &copy_delta::CopyDelta,
    &sparse_expression::SparseExpression,
    &sparse_identity::SparseIdentity,
];

/// One synthesis method: what it needs per target and how it computes one expression (model
/// frame, `#V` points in mm throughout).
pub trait SynthMethod: Sync {
    /// The name used on the command line, in job files and in reports (kebab-case, unique in
    /// [`REGISTRY`]).
    fn name(&self) -> &'static str;

    /// One line saying what the method is (the JSON Schema's description of its name).
    fn description(&self) -> &'static str;

    /// Whether `model` can run it (default: every model can).
    fn available(&self, _model: &Model) -> bool {
        true
    }

    /// The held-out error per expression (keyed by expression name) that training measured for
    /// it and stored in `model` (default: none measured).
    fn expected_errors(&self, _model: &Model) -> BTreeMap<String, ExpectedError> {
        BTreeMap::new()
    }

    /// Stage "local expression", per-target part: the `ensure_*` products of `target` it needs
    /// (default: none).
    fn prepare_expression<'c>(
        &self,
        _ctx: &'c ModelContext<'_>,
        _target: &mut TargetContext<'c>,
        _settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        Ok(())
    }

    /// Stage "local identity", per-target part: the `ensure_*` products of `target` it needs
    /// (default: none).
    fn prepare_identity<'c>(&self, _ctx: &'c ModelContext<'_>, _target: &mut TargetContext<'c>) -> Result<(), SynthError> {
        Ok(())
    }

    /// Expression `e` (model index) up to the end of stage "local expression", for a target
    /// prepared by [`Self::prepare_expression`].
    fn start(
        &self,
        ctx: &ModelContext<'_>,
        target: &TargetContext<'_>,
        e: usize,
        settings: &SynthSettings,
    ) -> Result<ExpressionResult, SynthError>;

    /// Stage "local identity" of expression `e` from [`Self::start`]'s `partial`, for a target
    /// also prepared by [`Self::prepare_identity`] (default: `partial` as it is).
    fn finish(
        &self,
        _ctx: &ModelContext<'_>,
        _target: &TargetContext<'_>,
        _e: usize,
        _settings: &SynthSettings,
        partial: ExpressionResult,
    ) -> Result<ExpressionResult, SynthError> {
        Ok(partial)
    }
}

/// A synthesis method: a small copyable handle on a [`REGISTRY`] entry. Compared and hashed by
/// name, ordered in report order; (de)serialized as its name.
#[derive(Clone, Copy)]
pub struct Method(&'static dyn SynthMethod);

impl Method {
    /// `global-local` ([`global_local`]).
    pub const GLOBAL_LOCAL: Method = Method(&global_local::GlobalLocal);
    /// `local-regression` ([`local_regression`]).
    pub const LOCAL_REGRESSION: Method = Method(&local_regression::LocalRegression);
    /// `global` ([`global`]).
    pub const GLOBAL: Method = Method(&global::Global);
    /// `transfer` ([`transfer`]).
    pub const TRANSFER: Method = Method(&transfer::Transfer);
    /// `copy-delta` ([`copy_delta`]).
    pub const COPY_DELTA: Method = Method(&copy_delta::CopyDelta);
    /// `ablation-sparse-expression` ([`sparse_expression`]).
    pub const SPARSE_EXPRESSION: Method = Method(&sparse_expression::SparseExpression);
    /// `ablation-sparse-identity` ([`sparse_identity`]).
    pub const SPARSE_IDENTITY: Method = Method(&sparse_identity::SparseIdentity);

    /// Every method, in report order.
    pub fn all() -> impl Iterator<Item = Method> + Clone {
        REGISTRY.iter().map(|&m| Method(m))
    }

    /// Every method's name, in report order.
    pub fn names() -> &'static [&'static str] {
        static NAMES: OnceLock<Vec<&'static str>> = OnceLock::new();
        NAMES.get_or_init(|| REGISTRY.iter().map(|m| m.name()).collect())
    }

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        self.0.name()
    }

    /// One line saying what the method is.
    pub fn description(self) -> &'static str {
        self.0.description()
    }

    /// The implementation.
    pub fn imp(self) -> &'static dyn SynthMethod {
        self.0
    }

    /// Parses a method name.
    pub fn parse(s: &str) -> Option<Method> {
        Method::all().find(|m| m.name() == s)
    }

    /// Whether `model` can run this method (`local-regression` needs the regression trained).
    pub fn available(self, model: &Model) -> bool {
        self.0.available(model)
    }

    /// The methods `model` can run, in report order.
    pub fn available_for(model: &Model) -> Vec<Method> {
        Method::all().filter(|m| m.available(model)).collect()
    }

    /// The method used when none is asked for: the one training's validation chose
    /// (`ModelInfo::default_method`), else `local-regression` when the model has it, else
    /// `global-local`.
    pub fn default_for(model: &Model) -> Method {
        model
            .info
            .default_method
            .as_deref()
            .and_then(Method::parse)
            .filter(|m| m.available(model))
            .unwrap_or(if Method::LOCAL_REGRESSION.available(model) {
                Method::LOCAL_REGRESSION
            } else {
                Method::GLOBAL_LOCAL
            })
    }

    /// Position in [`REGISTRY`] (report order).
    fn rank(self) -> usize {
        REGISTRY.iter().position(|m| m.name() == self.name()).unwrap_or(usize::MAX)
    }
}

impl PartialEq for Method {
    fn eq(&self, other: &Method) -> bool {
        self.name() == other.name()
    }
}

impl Eq for Method {}

impl std::hash::Hash for Method {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.name().hash(state);
    }
}

impl PartialOrd for Method {
    fn partial_cmp(&self, other: &Method) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Method {
    fn cmp(&self, other: &Method) -> std::cmp::Ordering {
        (self.rank(), self.name()).cmp(&(other.rank(), other.name()))
    }
}

impl std::fmt::Debug for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Method({:?})", self.name())
    }
}

impl serde::Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Method, D::Error> {
        struct Name;
        impl serde::de::Visitor<'_> for Name {
            type Value = Method;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "a synthesis method: one of {}", Method::names().join(", "))
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Method, E> {
                Method::parse(s).ok_or_else(|| E::unknown_variant(s, Method::names()))
            }
        }
        d.deserialize_str(Name)
    }
}

impl schemars::JsonSchema for Method {
    fn schema_name() -> Cow<'static, str> {
        "Method".into()
    }

    fn schema_id() -> Cow<'static, str> {
        concat!(module_path!(), "::Method").into()
    }

    /// One string constant per registry entry, with its description.
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        let one_of: Vec<serde_json::Value> = Method::all()
            .map(|m| serde_json::json!({"const": m.name(), "description": m.description(), "type": "string"}))
            .collect();
        schemars::json_schema!({"description": "A synthesis method.", "oneOf": one_of})
    }
}

/// Synthesizes expression `e` with `method` for a prepared target (model frame):
/// [`start_expression`] then [`finish_expression`].
pub fn synthesize_expression(
    ctx: &ModelContext<'_>,
    target: &TargetContext<'_>,
    e: usize,
    method: Method,
    settings: &SynthSettings,
) -> Result<ExpressionResult, SynthError> {
    let partial = start_expression(ctx, target, e, method, settings)?;
    finish_expression(ctx, target, e, method, settings, partial)
}

/// Expression `e` up to the end of the pipeline stage "local expression"
/// ([`SynthMethod::start`]): the whole result for every method but `global-local`, whose result
/// then still needs the local identity step ([`finish_expression`]).
pub fn start_expression(
    ctx: &ModelContext<'_>,
    target: &TargetContext<'_>,
    e: usize,
    method: Method,
    settings: &SynthSettings,
) -> Result<ExpressionResult, SynthError> {
    let r = method.imp().start(ctx, target, e, settings)?;
    check_finite(ctx.model, e, r)
}

/// The pipeline stage "local identity" of expression `e` ([`SynthMethod::finish`]: Eq. 11–12
/// and the dense solve for `global-local`); `partial` (from [`start_expression`]) passes through
/// for the other methods.
pub fn finish_expression(
    ctx: &ModelContext<'_>,
    target: &TargetContext<'_>,
    e: usize,
    method: Method,
    settings: &SynthSettings,
    partial: ExpressionResult,
) -> Result<ExpressionResult, SynthError> {
    let r = method.imp().finish(ctx, target, e, settings, partial)?;
    check_finite(ctx.model, e, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_registry_has_unique_names_in_report_order_and_the_constants_name_its_entries() {
        // The constants in report order (other methods may sit between them).
        let constants = [
            (Method::GLOBAL_LOCAL, "global-local"),
            (Method::LOCAL_REGRESSION, "local-regression"),
            (Method::GLOBAL, "global"),
            (Method::TRANSFER, "transfer"),
            (Method::COPY_DELTA, "copy-delta"),
            (Method::SPARSE_EXPRESSION, "ablation-sparse-expression"),
            (Method::SPARSE_IDENTITY, "ablation-sparse-identity"),
        ];
        for (m, name) in constants {
            assert_eq!(m.name(), name);
            assert_eq!(Method::parse(name), Some(m));
            assert!(m.rank() < REGISTRY.len(), "{name} is not in the registry");
        }
        assert!(constants.windows(2).all(|w| w[0].0 < w[1].0), "report order");
        let all: Vec<Method> = Method::all().collect();
        let mut sorted = all.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted, all, "Ord is the registry's order and names are unique");
        assert_eq!(Method::names().len(), REGISTRY.len());
        for m in &all {
            assert!(!m.description().is_empty() && !m.description().contains('\n'), "{m:?}");
        }
        assert_eq!(Method::parse("magic"), None);
    }

    #[test]
    fn methods_serialize_as_their_names_and_unknown_names_list_the_known_ones() {
        for m in Method::all() {
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("{:?}", m.name()));
            assert_eq!(serde_json::from_str::<Method>(&json).unwrap(), m);
        }
        let err = serde_json::from_str::<Method>("\"magic\"").unwrap_err().to_string();
        assert!(err.contains("magic") && Method::names().iter().all(|n| err.contains(n)), "{err}");
        let schema = serde_json::to_value(schemars::schema_for!(Method)).unwrap();
        let consts: Vec<&str> = schema["oneOf"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v["const"].as_str().unwrap())
            .collect();
        assert_eq!(consts, Method::names());
    }
}
