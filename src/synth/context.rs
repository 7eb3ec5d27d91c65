//! What the synthesis methods share ([`crate::synth::methods`]): the per-model and per-target
//! contexts and the steps several methods use.
//!
//! Work is split by what it depends on: [`ModelContext`] (once per model: overlap samples,
//! sparsity patterns, symbolic factorisations, marker positions in patches), [`TargetContext`]
//! (once per target: alignment, global fit, and the per-target products a method asks for with
//! the idempotent `ensure_*` helpers: local identity bases with their normal matrices, the
//! transfer factorisation, the local-expression solve of the neutral, ...), and the per-expression
//! steps: Eq. 7 ([`TargetContext::coarse`]), the local expression step (Eq. 10, 13–16) and the
//! local identity step (Eq. 11–12, 13–16).

use std::time::Instant;

use rayon::prelude::*;

use crate::mesh::procrustes::{procrustes, Motion, RobustAlignment, Similarity};
use crate::model::global_fit::{fit_identity, pose_expression, GlobalFit};
use crate::model::regression::{Identities, RegionSystems};
use crate::model::Model;
use crate::synth::align::align_to_model;
use crate::synth::guard::FoldGuard;
use crate::synth::local_identity::{local_expression_models, local_expression_motion_models, local_identity_models, LocalIdentity};
use crate::synth::local_solve::{Energy, LayoutCache, LocalSystem, PatchConstraints, PatchModel, SolveSettings};
use crate::synth::methods::Method;
use crate::synth::reconstruct::{blend_patches, Backdrop, GradientBlend};
use crate::synth::transfer::TransferSolver;
use crate::synth::{SynthError, SynthSettings};
use faer::Mat;

/// Which positions the dense sampling of §6.2.1.2 hands the local identity solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DenseConstraints {
    /// The local-expression result itself (the paper's wording).
    Positions,
    /// The target's neutral plus the local-expression model's *motion*
    /// (`t + x^exp_k − x^exp_neutral`), Eq. 7 applied densely.
    Motion,
}

/// How the sparse step uses the local expression models.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExpressionForm {
    /// As in the paper: rest shape `m_i`, basis `P_i[k]`, fitted to the absolute sparse positions.
    Absolute,
    /// Rest shape the target's own neutral patch, basis `P_i[k] − P_i[neutral]` (see
    /// [`local_expression_motion_models`]).
    Motion,
}

/// How the local identity models (Eq. 12) are parametrised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IdentityForm {
    /// As in the paper: rest `m_i` (+ the identity residual), basis column `e` the fitted
    /// identity's shape in expression `e`, `P_i[e] u`.
    Absolute,
    /// Rest the target's own neutral patch, basis column `e` the fitted identity's motion into
    /// `e`, `(P_i[e] − P_i[neutral]) u` (see [`local_identity_models`]).
    Motion,
}

/// Share of the training identities that must fold a triangle in an expression for the fold
/// guard to keep that fold as known (0: any one identity). Measured on the tissue family
/// (`docs/results.md`): 0.1 and 0.25 cut local-regression's introduced folds by 6% and 14% but
/// cost 8% and 21% position error and push the normal error past issue 12's target; 0 stays.
pub const KNOWN_FOLD_SHARE: f64 = 0.0;

/// What the solves need from the model alone.
pub struct ModelContext<'m> {
    /// The model.
    pub model: &'m Model,
    /// Per patch layout: sampled overlaps, block sparsity patterns, symbolic factorisations.
    pub cache: LayoutCache,
    /// Per patch: the markers in it (weight 1) — the sparse samples of Eq. 7 — and, when
    /// `coarse_weight > 0`, every other vertex with that weight.
    pub sparse: Vec<PatchConstraints>,
    /// Per patch: the markers alone (the ablation with sparse identity constraints).
    pub markers_only: Vec<PatchConstraints>,
    /// Per patch: every vertex (dense constraints).
    pub dense: Vec<PatchConstraints>,
    /// The settings of every local solve (Eq. 13–16).
    pub solve: SolveSettings,
    /// The coarse weight the sparse constraints were built with ([`SynthSettings::coarse_weight`]).
    pub coarse_weight: f64,
    /// The factored gradient-domain reconstruction, when `solve.blend_anchor > 0`.
    pub gradient_blend: Option<GradientBlend>,
    /// Triangles and adjacency for the fold guard ([`crate::synth::guard`]).
    pub fold_guard: FoldGuard,
    /// Per model expression, per triangle: whether some training identity folds it
    /// (`ModelInfo::training_folds`); `None` for models without the list (no guard).
    pub known_folds: Option<Vec<Vec<bool>>>,
    /// The training identities in the global model's coordinates (`copy-delta`,
    /// `local-regression`).
    pub identities: Identities,
    /// The regional regression's systems, when the model has it.
    pub regression: Option<RegionSystems>,
}

impl<'m> ModelContext<'m> {
    /// Precomputes the per-model parts of every solve.
    /// `coarse_weight`: weight of the global model's coarse shape at non-marker vertices in the
    /// sparse step ([`SynthSettings::coarse_weight`]).
    ///
    /// The gradient-domain reconstruction's matrix is factored here; should that fail (it cannot
    /// for `μ > 0`, the matrix is `L + μI`), the position blend is used.
    pub fn new(model: &'m Model, solve: &SolveSettings, coarse_weight: f64) -> ModelContext<'m> {
        let cache = LayoutCache::new(
            &model.layout,
            &model.template.points,
            solve,
            &[model.n_identities(), model.n_expressions()],
        );
        let mut is_marker = vec![false; model.n_vertices()];
        for &m in &model.markers {
            is_marker[m as usize] = true;
        }
        let markers_only: Vec<PatchConstraints> = model
            .layout
            .patches
            .iter()
            .map(|p| {
                PatchConstraints::uniform(
                    p.vertices
                        .iter()
                        .enumerate()
                        .filter(|(_, &v)| is_marker[v as usize])
                        .map(|(a, _)| a as u32)
                        .collect(),
                )
            })
            .collect();
        let sparse = model
            .layout
            .patches
            .iter()
            .map(|p| {
                if coarse_weight > 0.0 {
                    let locals: Vec<u32> = (0..p.vertices.len() as u32).collect();
                    let weights = p
                        .vertices
                        .iter()
                        .map(|&v| if is_marker[v as usize] { 1.0 } else { coarse_weight })
                        .collect();
                    PatchConstraints { locals, weights }
                } else {
                    PatchConstraints::uniform(
                        p.vertices
                            .iter()
                            .enumerate()
                            .filter(|(_, &v)| is_marker[v as usize])
                            .map(|(a, _)| a as u32)
                            .collect(),
                    )
                }
            })
            .collect();
        let dense = model
            .layout
            .patches
            .iter()
            .map(|p| PatchConstraints::uniform((0..p.vertices.len() as u32).collect()))
            .collect();
        let gradient_blend = if solve.blend_anchor > 0.0 {
            GradientBlend::new(&model.layout, &model.template, solve.blend_anchor)
                .map_err(|e| tracing::warn!("gradient-domain reconstruction unavailable ({e}): using the position blend"))
                .ok()
        } else {
            None
        };
        let fold_guard = FoldGuard::new(&model.template);
        let least = (KNOWN_FOLD_SHARE * model.n_identities() as f64).ceil().max(1.0) as u32;
        let known_folds = model.info.training_folds.as_ref().map(|folds| {
            model
                .info
                .expressions
                .iter()
                .map(|name| {
                    let mut known = vec![false; fold_guard.n_triangles()];
                    let counts = model.info.training_fold_counts.as_ref().and_then(|c| c.get(name));
                    for (k, &t) in folds.get(name).into_iter().flatten().enumerate() {
                        let n = counts.and_then(|c| c.get(k)).copied().unwrap_or(u32::MAX);
                        if let Some(flag) = known.get_mut(t as usize) {
                            *flag = n >= least;
                        }
                    }
                    known
                })
                .collect()
        });
        let identities = Identities::new(&model.global, model.info.neutral);
        let regression = if regression_trained(model) {
            RegionSystems::new(&identities, model.regression_labels.clone())
                .map_err(|e| tracing::warn!("the model's regional regression is unusable ({e}): local-regression unavailable"))
                .ok()
        } else {
            None
        };
        ModelContext {
            model,
            cache,
            sparse,
            markers_only,
            dense,
            solve: solve.clone(),
            coarse_weight,
            gradient_blend,
            fold_guard,
            known_folds,
            identities,
            regression,
        }
    }

    /// One mesh from the posed patches (§6.3.4): the gradient-domain reconstruction when
    /// prepared, else the position blend of [WBGB16].
    pub fn reconstruct(&self, posed: &[Vec<[f64; 3]>]) -> Vec<[f64; 3]> {
        self.reconstruct_over(posed, None)
    }

    /// As [`Self::reconstruct`], the patches blended over `backdrop` when given
    /// ([`crate::synth::fade`]).
    pub fn reconstruct_over(&self, posed: &[Vec<[f64; 3]>], backdrop: Option<&Backdrop<'_>>) -> Vec<[f64; 3]> {
        match (&self.gradient_blend, backdrop) {
            (Some(g), _) => g.blend_over(&self.model.layout, posed, backdrop),
            (None, Some(b)) => b.over(&blend_patches(&self.model.layout, posed, self.model.n_vertices())),
            (None, None) => blend_patches(&self.model.layout, posed, self.model.n_vertices()),
        }
    }
}

/// Everything computed once per target.
pub struct TargetContext<'c> {
    /// The input → model-frame similarity (robust, over the rigid vertices).
    pub alignment: RobustAlignment,
    /// The target's neutral in the model frame (`#V` points, mm).
    pub neutral: Vec<[f64; 3]>,
    /// Eq. 4.
    pub fit: GlobalFit,
    /// Eq. 6 for the neutral, `e^{t,n}`.
    pub global_neutral: Vec<[f64; 3]>,
    /// Local identity models (Eq. 11–12), when a method needs them
    /// ([`Self::ensure_local_identity`]).
    pub identity: Option<Vec<LocalIdentity>>,
    /// The dense-constraint identity system ([`Self::ensure_identity_dense`]).
    pub identity_dense: Option<LocalSystem<'c>>,
    /// The marker-constraint identity system (ablation), [`Self::ensure_identity_sparse`].
    identity_sparse: Option<LocalSystem<'c>>,
    /// Local-expression reconstruction of the neutral (for [`DenseConstraints::Motion`]),
    /// [`Self::ensure_expression_neutral`].
    expression_neutral: Option<Vec<[f64; 3]>>,
    /// The deformation-transfer factorisation, [`Self::ensure_transfer`].
    transfer: Option<TransferSolver>,
    /// The `global` baseline's own fit when its prior differs from [`Self::fit`]'s
    /// ([`Self::ensure_vt02_fit`]).
    pub vt02_fit: Option<GlobalFit>,
    /// `local-regression`: per vertex the identity coefficients of its regions' prediction
    /// (`#V × r`; [`Self::ensure_regression`]).
    pub regression: Option<Mat<f64>>,
    /// How far the neutral lies from the training identities by the regression's regions
    /// ([`RegionSystems::z_score`]).
    pub regression_z: Option<f64>,
    /// Seconds spent per preparation stage.
    pub seconds: Vec<(String, f64)>,
}

/// The result of one expression.
#[derive(Clone, Debug)]
pub struct ExpressionResult {
    /// `#V` points in the model frame (mm).
    pub points: Vec<[f64; 3]>,
    /// Per solve stage: name, final energy terms, iterations.
    pub solves: Vec<(String, Energy, usize)>,
    /// Seconds per stage.
    pub seconds: Vec<(String, f64)>,
    /// Triangles the fold guard found folded (summed over its rounds; `crate::synth::guard`).
    pub fold_guard_triangles: usize,
    /// The posed global model in the expression (`#V` points, model frame), kept by
    /// [`crate::synth::methods::start_expression`] for `global-local` so that
    /// [`crate::synth::methods::finish_expression`] need not pose again.
    pub global_pose: Option<Vec<[f64; 3]>>,
}

impl ExpressionResult {
    /// A result of `#V` points (model frame, mm) with no solves, timings, guard or pose yet.
    pub fn new(points: Vec<[f64; 3]>) -> ExpressionResult {
        ExpressionResult {
            points,
            solves: Vec::new(),
            seconds: Vec::new(),
            fold_guard_triangles: 0,
            global_pose: None,
        }
    }
}

impl<'c> TargetContext<'c> {
    /// Aligns, fits and builds the per-target systems the `methods` need: [`Self::fit`], then
    /// [`Self::prepare_expression`] and [`Self::prepare_identity`].
    pub fn new(
        ctx: &'c ModelContext<'_>,
        input: &[[f64; 3]],
        methods: &[Method],
        settings: &SynthSettings,
    ) -> Result<TargetContext<'c>, SynthError> {
        let mut target = TargetContext::fit(ctx, input, settings)?;
        target.prepare_expression(ctx, methods, settings)?;
        target.prepare_identity(ctx, methods)?;
        Ok(target)
    }

    /// Stage "global fit": the alignment into the model frame and Eq. 4–6 for the neutral.
    pub fn fit(ctx: &'c ModelContext<'_>, input: &[[f64; 3]], settings: &SynthSettings) -> Result<TargetContext<'c>, SynthError> {
        let model = ctx.model;
        let mut clock = Instant::now();
        let mut seconds = Vec::new();
        let alignment = align_to_model(model, input)?;
        let neutral: Vec<[f64; 3]> = input.iter().map(|&p| alignment.transform.apply(p)).collect();
        seconds.push(("align".to_string(), clock.elapsed().as_secs_f64()));
        clock = Instant::now();
        let fit = fit_identity(model, &neutral, global_prior(model, settings))?;
        let global_neutral = pose_expression(model, &fit, model.info.neutral);
        seconds.push(("global_fit".to_string(), clock.elapsed().as_secs_f64()));
        Ok(TargetContext {
            alignment,
            neutral,
            fit,
            global_neutral,
            identity: None,
            identity_dense: None,
            identity_sparse: None,
            expression_neutral: None,
            transfer: None,
            regression: None,
            regression_z: None,
            vt02_fit: None,
            seconds,
        })
    }

    /// Stage "local expression", per-target part: what each of `methods` asks for
    /// ([`crate::synth::methods::SynthMethod::prepare_expression`]), each product built once.
    pub fn prepare_expression(
        &mut self,
        ctx: &'c ModelContext<'_>,
        methods: &[Method],
        settings: &SynthSettings,
    ) -> Result<(), SynthError> {
        for m in methods {
            m.imp().prepare_expression(ctx, self, settings)?;
        }
        Ok(())
    }

    /// Stage "local identity", per-target part: what each of `methods` asks for
    /// ([`crate::synth::methods::SynthMethod::prepare_identity`]), each product built once.
    pub fn prepare_identity(&mut self, ctx: &'c ModelContext<'_>, methods: &[Method]) -> Result<(), SynthError> {
        for m in methods {
            m.imp().prepare_identity(ctx, self)?;
        }
        Ok(())
    }

    /// Ensures [`Self::identity`]: the target's local identity models (Eq. 11–12; their neutral
    /// patches are also the rest shapes of the motion-form expression models).
    pub fn ensure_local_identity(&mut self, ctx: &ModelContext<'_>, settings: &SynthSettings) -> Result<(), SynthError> {
        if self.identity.is_some() {
            return Ok(());
        }
        let clock = Instant::now();
        let li = local_identity_models(
            ctx.model,
            &self.neutral,
            settings.identity_prior,
            settings.keep_identity_residual,
            settings.identity_form == IdentityForm::Motion,
        )?;
        self.identity = Some(li);
        self.seconds
            .push(("local_identity_models".to_string(), clock.elapsed().as_secs_f64()));
        Ok(())
    }

    /// Ensures the marker-constraint identity system of the sparse-identity ablation (needs
    /// [`Self::ensure_local_identity`] first); its time counts to "local_identity_models".
    pub fn ensure_identity_sparse(&mut self, ctx: &'c ModelContext<'_>) -> Result<(), SynthError> {
        if self.identity_sparse.is_some() {
            return Ok(());
        }
        let clock = Instant::now();
        self.identity_sparse = Some(self.identity_system(ctx, &ctx.markers_only)?);
        self.seconds
            .push(("local_identity_models".to_string(), clock.elapsed().as_secs_f64()));
        Ok(())
    }

    /// Ensures the local-expression reconstruction of the neutral (`#V` points, model frame;
    /// the motion origin of [`DenseConstraints::Motion`] with [`ExpressionForm::Absolute`]).
    pub fn ensure_expression_neutral(&mut self, ctx: &ModelContext<'_>, settings: &SynthSettings) -> Result<(), SynthError> {
        if self.expression_neutral.is_some() {
            return Ok(());
        }
        let clock = Instant::now();
        let (pts, _) = self.local_expression_step(ctx, ctx.model.info.neutral, &self.global_neutral, settings)?;
        self.expression_neutral = Some(pts);
        self.seconds
            .push(("local_expression_neutral".to_string(), clock.elapsed().as_secs_f64()));
        Ok(())
    }

    /// Ensures [`Self::vt02_fit`]: the `global` baseline's own fit, made only when its prior
    /// ([`SynthSettings::vt02_prior`]) differs from [`Self::fit`]'s.
    pub fn ensure_vt02_fit(&mut self, ctx: &ModelContext<'_>, settings: &SynthSettings) -> Result<(), SynthError> {
        if self.vt02_fit.is_some() {
            return Ok(());
        }
        let used = global_prior(ctx.model, settings);
        if let Some(p) = settings.vt02_prior.filter(|&p| p != used) {
            self.vt02_fit = Some(fit_identity(ctx.model, &self.neutral, p)?);
        }
        Ok(())
    }

    /// Ensures [`Self::regression`] and [`Self::regression_z`]: the regional regression's
    /// per-vertex identity coefficients for this neutral ([`SynthError::NoRegression`] when the
    /// model has none).
    pub fn ensure_regression(&mut self, ctx: &ModelContext<'_>) -> Result<(), SynthError> {
        if self.regression.is_some() {
            return Ok(());
        }
        let clock = Instant::now();
        let model = ctx.model;
        let sys = ctx.regression.as_ref().ok_or(SynthError::NoRegression)?;
        let ridge = model.info.regression.as_ref().map_or(0.1, |r| r.ridge);
        let flat: Vec<f64> = self.neutral.iter().flat_map(|p| p.iter().copied()).collect();
        self.regression = Some(sys.coefficients(&ctx.identities, &flat, ridge));
        self.regression_z = Some(sys.z_score(&ctx.identities, &flat, ridge));
        self.seconds.push(("regression".to_string(), clock.elapsed().as_secs_f64()));
        Ok(())
    }

    /// Ensures the deformation-transfer factorisation from the global model's neutral onto the
    /// target's ([`TransferSolver`]).
    pub fn ensure_transfer(&mut self, ctx: &ModelContext<'_>) -> Result<(), SynthError> {
        if self.transfer.is_some() {
            return Ok(());
        }
        let clock = Instant::now();
        self.transfer = Some(TransferSolver::new(&ctx.model.template, &self.neutral, &self.global_neutral)?);
        self.seconds.push(("transfer_factor".to_string(), clock.elapsed().as_secs_f64()));
        Ok(())
    }

    /// Ensures [`Self::identity_dense`]: the dense-constraint identity system (needs
    /// [`Self::ensure_local_identity`] first; its sparsity pattern and symbolic factorisation
    /// come from the model's [`LayoutCache`]).
    pub fn ensure_identity_dense(&mut self, ctx: &'c ModelContext<'_>) -> Result<(), SynthError> {
        if self.identity_dense.is_some() {
            return Ok(());
        }
        let clock = Instant::now();
        self.identity_dense = Some(self.identity_system(ctx, &ctx.dense)?);
        self.seconds
            .push(("local_identity_system".to_string(), clock.elapsed().as_secs_f64()));
        Ok(())
    }

    /// The local identity models' solve system with `constraints` (per patch), from the
    /// model's [`LayoutCache`]; needs [`Self::ensure_local_identity`] first.
    fn identity_system(&self, ctx: &'c ModelContext<'_>, constraints: &[PatchConstraints]) -> Result<LocalSystem<'c>, SynthError> {
        let li = self.identity.as_ref().ok_or(SynthError::NotPrepared("local identity models"))?;
        let models: Vec<PatchModel> = li.iter().map(|l| l.model.clone()).collect();
        Ok(LocalSystem::new(&ctx.cache, models, constraints.to_vec())?)
    }

    /// The marker-constraint identity system ([`Self::ensure_identity_sparse`]).
    pub fn identity_sparse(&self) -> Result<&LocalSystem<'c>, SynthError> {
        self.identity_sparse
            .as_ref()
            .ok_or(SynthError::NotPrepared("sparse identity system"))
    }

    /// The local-expression reconstruction of the neutral ([`Self::ensure_expression_neutral`]).
    pub fn expression_neutral(&self) -> Result<&[[f64; 3]], SynthError> {
        self.expression_neutral
            .as_deref()
            .ok_or(SynthError::NotPrepared("neutral expression solve"))
    }

    /// The deformation-transfer factorisation ([`Self::ensure_transfer`]).
    pub fn transfer(&self) -> Result<&TransferSolver, SynthError> {
        self.transfer.as_ref().ok_or(SynthError::NotPrepared("transfer"))
    }

    /// Maps model-frame points back into the input's frame and units.
    pub fn to_input_frame(&self, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let inv = self.alignment.transform.inverse();
        points.iter().map(|&p| inv.apply(p)).collect()
    }

    /// Eq. 7 at every vertex: the target plus the global model's motion into expression `e`.
    pub fn coarse(&self, global_e: &[[f64; 3]]) -> Vec<[f64; 3]> {
        self.neutral
            .iter()
            .zip(global_e)
            .zip(&self.global_neutral)
            .map(|((t, k), n)| [t[0] + k[0] - n[0], t[1] + k[1] - n[1], t[2] + k[2] - n[2]])
            .collect()
    }

    /// Steps 2–3: sparse samples of the global motion (Eq. 7) → local expression models (Eq. 10)
    /// → reconstruction, given the posed global model `global_e` in expression `e` (`#V`
    /// points, model frame). Returns the blended `#V` points and the solve's energy and
    /// iterations.
    pub fn local_expression_step(
        &self,
        ctx: &ModelContext<'_>,
        e: usize,
        global_e: &[[f64; 3]],
        settings: &SynthSettings,
    ) -> Result<(Vec<[f64; 3]>, (Energy, usize)), SynthError> {
        let model = ctx.model;
        let coarse = self.coarse(global_e);
        let patches = match (settings.expression_form, &self.identity) {
            (ExpressionForm::Motion, Some(li)) => {
                let rests: Vec<Vec<f64>> = li.iter().map(|l| l.local_neutral.clone()).collect();
                local_expression_motion_models(model, e, &rests)
            }
            (ExpressionForm::Motion, None) => return Err(SynthError::NotPrepared("target neutral patches")),
            (ExpressionForm::Absolute, _) => local_expression_models(model, e),
        };
        let ni = model.n_identities();
        let prior = vec![1.0 / ni as f64; ni];
        let init = initial_motions(model, &patches, &prior, &coarse);
        let system = LocalSystem::new(&ctx.cache, patches, ctx.sparse.clone())?;
        let targets = constraint_targets(model, &ctx.sparse, &coarse);
        let priors = vec![prior; model.layout.n_patches()];
        let sol = system.solve(&targets, &init, &priors, &ctx.solve)?;
        let posed = system.pose_patches(&sol);
        Ok((ctx.reconstruct(&posed), (sol.energy, sol.iterations)))
    }

    /// Step 4: a local identity solve on `system` with constraint positions `source` (`#V`),
    /// prior coefficients one-hot on expression `e`, reconstructed.
    pub fn local_identity_step(
        &self,
        ctx: &ModelContext<'_>,
        system: &LocalSystem<'_>,
        locals: &[PatchConstraints],
        e: usize,
        source: &[[f64; 3]],
    ) -> Result<(Vec<[f64; 3]>, (Energy, usize)), SynthError> {
        let (posed, solve) = self.local_identity_solve(ctx, system, locals, e, source)?;
        Ok((ctx.reconstruct(&posed), solve))
    }

    /// [`Self::local_identity_step`] before the reconstruction: the posed patches (per patch,
    /// parallel to its vertices, mm) and the solve's energy and iterations.
    pub fn local_identity_solve(
        &self,
        ctx: &ModelContext<'_>,
        system: &LocalSystem<'_>,
        locals: &[PatchConstraints],
        e: usize,
        source: &[[f64; 3]],
    ) -> Result<(Vec<Vec<[f64; 3]>>, (Energy, usize)), SynthError> {
        let model = ctx.model;
        let ne = model.n_expressions();
        let mut prior = vec![0.0; ne];
        prior[e] = 1.0;
        let init = initial_motions(model, &system.patches, &prior, source);
        let targets = constraint_targets(model, locals, source);
        let priors = vec![prior; model.layout.n_patches()];
        let sol = system.solve(&targets, &init, &priors, &ctx.solve)?;
        let posed = system.pose_patches(&sol);
        Ok((posed, (sol.energy, sol.iterations)))
    }
}

/// Per patch, the positions of `source` (`#V` points) at the patch's constrained local vertices.
fn constraint_targets(model: &Model, constraints: &[PatchConstraints], source: &[[f64; 3]]) -> Vec<Vec<[f64; 3]>> {
    model
        .layout
        .patches
        .iter()
        .zip(constraints)
        .map(|(p, c)| c.locals.iter().map(|&a| source[p.vertices[a as usize] as usize]).collect())
        .collect()
}

/// Per patch, the rigid motion taking the prior shape `mean + basis · prior` onto `guide`
/// (`#V` points) over the whole patch.
fn initial_motions(model: &Model, patches: &[PatchModel], prior: &[f64], guide: &[[f64; 3]]) -> Vec<Similarity> {
    patches
        .par_iter()
        .zip(&model.layout.patches)
        .map(|(pm, patch)| {
            let src = pm.shape(prior);
            let dst: Vec<[f64; 3]> = patch.vertices.iter().map(|&v| guide[v as usize]).collect();
            procrustes(&src, &dst, None, Motion::Rigid).unwrap_or_default()
        })
        .collect()
}

/// The target's neutral plus the motion (`d`, `F × r`, [`Identities::motion_basis`] of the
/// expression) of per-vertex identity coefficients: `coef`
/// (`#V × r`, the regional regression) or, for `None`, the mean training identity (the mean
/// training motion, `copy-delta`). `#V` points, model frame.
pub fn regional_motion(ctx: &ModelContext<'_>, target: &TargetContext<'_>, d: &Mat<f64>, coef: Option<&Mat<f64>>) -> Vec<[f64; 3]> {
    let ids = &ctx.identities;
    let r = ids.rank();
    target
        .neutral
        .par_iter()
        .enumerate()
        .map(|(v, t)| {
            let mut p = *t;
            for (a, pa) in p.iter_mut().enumerate() {
                let f = 3 * v + a;
                *pa += match coef {
                    Some(c) => (0..r).map(|k| d[(f, k)] * c[(v, k)]).sum::<f64>(),
                    None => (0..r).map(|k| d[(f, k)] * ids.ubar[k]).sum::<f64>(),
                };
            }
            p
        })
        .collect()
}

/// `r`, or [`SynthError::NotFinite`] naming expression `e` when a point is NaN or infinite.
pub(in crate::synth) fn check_finite(model: &Model, e: usize, r: ExpressionResult) -> Result<ExpressionResult, SynthError> {
    if r.points.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(SynthError::NotFinite {
            expression: model.info.expressions[e].clone(),
        });
    }
    Ok(r)
}

/// Whether `model` has the regional regression trained (`local-regression`'s requirement).
pub fn regression_trained(model: &Model) -> bool {
    !model.regression_labels.is_empty() && model.info.regression.is_some()
}

/// The identity prior of the global fit (Eq. 4): the settings', else the model's own, else
/// [`crate::model::global_fit::DEFAULT_GLOBAL_PRIOR`].
fn global_prior(model: &Model, settings: &SynthSettings) -> f64 {
    settings
        .global_prior
        .or(model.info.global_prior)
        .unwrap_or(crate::model::global_fit::DEFAULT_GLOBAL_PRIOR)
}
