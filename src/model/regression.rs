//! Regional regression of the expression motion on the neutral (the `local-regression`
//! method): the face cut into small regions, each region's motion into every expression
//! predicted by ridge regression on that region's own neutral shape across the training
//! identities; several region layouts with their borders in different places averaged per
//! vertex, so no border shows.
//!
//! Everything is computed in the global model's identity coordinates (the model keeps no copy
//! of the training shapes): training identity `j`'s mean-free neutral is `B_n u_j`, its motion
//! into expression `e` is `D_e u_j` with `B_n = W ×₃ u_exp^n`, `D_e = W ×₃ (u_exp^e − u_exp^n)`
//! (`F × r`, [`crate::model::tucker::Tucker::contract_expression`]), `u_j` row `j` of `U_id`.
//! At full rank (the default truncation) this is exactly the training data. Ridge regression
//! with an unpenalised intercept predicts a weighted sum of the training motions, so a region's
//! prediction is the motion of one coefficient vector:
//!
//! `u_r = ū + Aᵀ (K_r + λ_r I)⁻¹ A B_{n,r}ᵀ (t_r − x̄_r)`, `A = U_id − 1ūᵀ` (`#I × r`),
//! `K_r = A B_{n,r}ᵀ B_{n,r} Aᵀ` (the region's kernel of centred neutrals, `#I × #I`),
//! `λ_r = λ · tr K_r / #I` (λ dimensionless), `t_r` the target's neutral and `x̄_r` the mean
//! training neutral on the region's vertices. The motion at vertex `v` into `e` is
//! `D_e[v] ū(v)`, `ū(v)` the mean of `u_r` over the layouts' regions holding `v`.
//!
//! Region count and λ are chosen by exact leave-one-identity-out: the hat matrix of ridge with
//! an intercept is `H = J/#I + K_r (K_r + λ_r I)⁻¹`, and identity `i` left out is predicted by
//! `Σ_{j≠i} H_ij u_j / (1 − H_ii)` — no refit. The held-out shapes are scored as the whole
//! method is (position and vertex-normal error on the evaluated vertices).
//!
//! Written here rather than taken from a crate: the dual ridge with its closed-form
//! leave-one-out is a few lines of faer; no crate does it in the model's Tucker coordinates.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par, Side};
use rayon::prelude::*;

use crate::mesh::adjacency::{vertex_faces, VertexFaces};
use crate::mesh::normals::{angle_deg, vertex_normals_at};
use crate::mesh::Mesh;
use crate::model::expected::ExpectedError;
use crate::model::global::GlobalModel;
use crate::model::patches::{automatic_labels_from, PatchError};

/// Settings of the regression's selection at training.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RegressionSettings {
    /// Train the regression at all (`false`: models without `local-regression`).
    pub enabled: bool,
    /// Region counts tried (clamped to what the mesh allows: 8 vertices per region at least).
    pub region_candidates: Vec<usize>,
    /// Ridge weights λ tried (dimensionless, relative to the region kernel's mean diagonal).
    pub ridge_candidates: Vec<f64>,
    /// Region layouts averaged per vertex.
    pub layouts: usize,
    /// Expressions scored during the selection (the most moving ones; 0: all).
    pub max_expressions: usize,
    /// Identities scored (spread over the training set; 0: all). Every identity is still used
    /// to predict the others.
    pub max_identities: usize,
    /// Measure every expression's expected error after the selection.
    pub expected: bool,
    /// Above this many mesh vertices, the selection scores evaluated vertices spread so that
    /// their prediction needs about this many (0: always all), so its cost stops growing with
    /// the mesh.
    pub max_vertices: usize,
}

impl Default for RegressionSettings {
    fn default() -> Self {
        RegressionSettings {
            enabled: true,
            region_candidates: vec![25, 50, 100, 200, 400, 800],
            ridge_candidates: vec![0.0003, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0],
            layouts: DEFAULT_LAYOUTS,
            max_expressions: 8,
            max_identities: 24,
            expected: true,
            max_vertices: 12_000,
        }
    }
}

/// Region layouts averaged per vertex by default.
pub const DEFAULT_LAYOUTS: usize = 4;

/// One scored setting.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct RegressionCandidate {
    /// Regions per layout.
    pub regions: usize,
    /// Ridge weight λ; infinite (serialised as `null`) for the copy of the mean motion.
    pub ridge: Option<f64>,
    /// Mean held-out position error (mm) over the scored identities and expressions.
    pub position_error_mm: f64,
    /// Mean held-out normal error (degrees).
    pub normal_error_deg: f64,
    /// `position / position_copy + normal / normal_copy`: the selection's criterion
    /// (dimensionless; 2 for the copy of the mean motion itself).
    pub score: f64,
}

/// What training chose and measured.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct RegressionInfo {
    /// Regions per layout.
    pub regions: usize,
    /// Ridge weight λ (dimensionless).
    pub ridge: f64,
    /// Layouts averaged.
    pub layouts: usize,
    /// Every candidate scored, in the order tried; the first is the copy of the mean motion.
    pub candidates: Vec<RegressionCandidate>,
    /// Per expression: the held-out error of the chosen setting.
    pub expected_error: std::collections::BTreeMap<String, ExpectedError>,
    /// Per expression: the held-out error of copying the mean training motion (`copy-delta`).
    pub copy_expected_error: std::collections::BTreeMap<String, ExpectedError>,
    /// Per training identity left out: the distance of its predicted region coefficients from
    /// the others', as a z-score (RMS over regions of `‖u_r − ū‖ / σ`); the 95th percentile is
    /// the threshold for an extrapolating neutral.
    pub training_z_p95: f64,
    /// Seconds the selection took.
    pub seconds: f64,
}

/// Errors of the regression.
#[derive(Debug, thiserror::Error)]
pub enum RegressionError {
    /// An automatic region layout could not be built (e.g. more regions than the template allows).
    #[error("region layout: {0}")]
    Layout(#[from] PatchError),
    /// Fewer than 3 training identities; the value is how many the model has.
    #[error("the regression needs at least 3 training identities, the model has {0}")]
    TooFewIdentities(usize),
    /// The symmetric eigen-decomposition of a region's kernel `K_r` did not converge.
    #[error("the region kernel's eigen-decomposition failed")]
    Eigen,
    /// Region labels do not fit the model (a layout not labelling `#V` vertices, more regions than
    /// vertices) or the selection had nothing to try; the value says which.
    #[error("stored region labels are inconsistent: {0}")]
    Labels(String),
}

/// The training identities in the global model's coordinates.
pub struct Identities {
    /// `#I × r` identity coefficients.
    pub u: Mat<f64>,
    /// `r` mean coefficients.
    pub ubar: Vec<f64>,
    /// `#I × r`, `U − 1ūᵀ`.
    pub a: Mat<f64>,
    /// `F × r`: mean-free neutral basis `B_n`.
    pub bn: Mat<f64>,
    /// `F`: the mean training neutral `x̄` (mm).
    pub xbar: Vec<f64>,
    neutral: usize,
}

impl Identities {
    /// From the global model, `neutral` the index of the neutral expression.
    pub fn new(global: &GlobalModel, neutral: usize) -> Identities {
        let t = &global.tucker;
        let u = t.u_identity.clone();
        let (ni, r) = (u.nrows(), u.ncols());
        let ubar: Vec<f64> = (0..r).map(|c| (0..ni).map(|i| u[(i, c)]).sum::<f64>() / ni.max(1) as f64).collect();
        let a = Mat::from_fn(ni, r, |i, c| u[(i, c)] - ubar[c]);
        let bn = t.contract_expression(&t.expression_row(neutral));
        let mut xbar = global.mean.clone();
        for (c, &w) in ubar.iter().enumerate() {
            for (x, b) in xbar.iter_mut().zip(bn.col_as_slice(c)) {
                *x += w * b;
            }
        }
        Identities {
            u,
            ubar,
            a,
            bn,
            xbar,
            neutral,
        }
    }

    /// Number of training identities.
    pub fn n(&self) -> usize {
        self.u.nrows()
    }

    /// Identity rank `r`.
    pub fn rank(&self) -> usize {
        self.u.ncols()
    }

    /// `D_e` (`F × r`): coefficients → motion from the neutral into expression `e`.
    pub fn motion_basis(&self, global: &GlobalModel, e: usize) -> Mat<f64> {
        let t = &global.tucker;
        let (ue, un) = (t.expression_row(e), t.expression_row(self.neutral));
        let d: Vec<f64> = ue.iter().zip(&un).map(|(a, b)| a - b).collect();
        t.contract_expression(&d)
    }

    /// `D_e` at the feature rows `core` was gathered at (`rows × r`).
    pub fn motion_basis_at(&self, global: &GlobalModel, e: usize, core: &CoreRows) -> Mat<f64> {
        let t = &global.tucker;
        let (ue, un) = (t.expression_row(e), t.expression_row(self.neutral));
        let d: Vec<f64> = ue.iter().zip(&un).map(|(a, b)| a - b).collect();
        let all: Vec<usize> = (0..core.rows).collect();
        crate::model::tucker::contract_expression_rows(&core.core, core.rows, t.rank_identity(), t.rank_expression(), &d, &all)
    }
}

/// The global core at some feature rows, in the core's own layout (`r_id · r_exp` blocks of
/// `rows` values): gathered in one pass, so that every scored expression's motion basis there
/// reads this rather than the whole core (at paper scale 170 MB instead of 1.4 GB, 31 times).
pub struct CoreRows {
    core: Vec<f32>,
    rows: usize,
}

impl CoreRows {
    /// The rows `rows` (feature indices) of `global`'s core.
    pub fn new(global: &GlobalModel, rows: &[usize]) -> CoreRows {
        let t = &global.tucker;
        let f = t.n_features;
        let mut core = Vec::with_capacity(t.core.len() / f.max(1) * rows.len());
        for block in t.core.chunks_exact(f.max(1)) {
            core.extend(rows.iter().map(|&i| block[i]));
        }
        CoreRows { core, rows: rows.len() }
    }
}

/// One region of one layout, ready to predict and to be left out of.
pub struct Region {
    /// Its vertices.
    pub vertices: Vec<u32>,
    /// The kernel's eigen-decomposition `K_r = Q diag(s) Qᵀ` (`#I × #I`, `#I`).
    q: Mat<f64>,
    s: Vec<f64>,
    /// `tr K_r / #I`.
    scale: f64,
}

/// The region systems of a set of layouts (`labels`: per layout, `#V` region labels).
pub struct RegionSystems {
    /// Per layout, `#V` region labels (one region id per template vertex).
    pub labels: Vec<Vec<u32>>,
    /// Per layout, its non-empty regions in label order, each with its kernel factored.
    pub layouts: Vec<Vec<Region>>,
}

impl RegionSystems {
    /// Builds every region's kernel and its eigen-decomposition.
    pub fn new(ids: &Identities, labels: Vec<Vec<u32>>) -> Result<RegionSystems, RegressionError> {
        let nv = ids.bn.nrows() / 3;
        let mut layouts = Vec::with_capacity(labels.len());
        for l in &labels {
            if l.len() != nv {
                return Err(RegressionError::Labels(format!(
                    "a layout labels {} vertices, the model has {nv}",
                    l.len()
                )));
            }
            let n_regions = l.iter().map(|&x| x as usize + 1).max().unwrap_or(0);
            if n_regions > nv {
                return Err(RegressionError::Labels(format!("{n_regions} regions for {nv} vertices")));
            }
            let mut members: Vec<Vec<u32>> = vec![Vec::new(); n_regions];
            for (v, &x) in l.iter().enumerate() {
                members[x as usize].push(v as u32);
            }
            let regions: Vec<Region> = members
                .into_par_iter()
                .filter(|m| !m.is_empty())
                .map(|m| region(ids, m))
                .collect::<Result<_, _>>()?;
            layouts.push(regions);
        }
        Ok(RegionSystems { labels, layouts })
    }

    /// The per-vertex coefficients of the prediction for a target neutral (`F` values, model
    /// frame, mm) at ridge `ridge`: `#V × r`, row `v` the mean over layouts of `u_r`.
    pub fn coefficients(&self, ids: &Identities, neutral: &[f64], ridge: f64) -> Mat<f64> {
        let r = ids.rank();
        let nv = neutral.len() / 3;
        let per_layout: Vec<Vec<Vec<f64>>> = self
            .layouts
            .iter()
            .map(|regions| regions.par_iter().map(|reg| predict_region(ids, reg, neutral, ridge)).collect())
            .collect();
        let mut out = Mat::<f64>::zeros(nv, r);
        for (k, layout) in self.layouts.iter().enumerate() {
            for (reg, u) in layout.iter().zip(&per_layout[k]) {
                for &v in &reg.vertices {
                    for c in 0..r {
                        out[(v as usize, c)] += u[c];
                    }
                }
            }
        }
        let inv = 1.0 / self.layouts.len().max(1) as f64;
        for v in 0..nv {
            for c in 0..r {
                out[(v, c)] *= inv;
            }
        }
        out
    }

    /// How far a neutral (`F` values, model frame) lies from the training identities: the RMS
    /// over every region of every layout of the region's z ([`region_z2`]), about 1 for the
    /// training identities themselves.
    pub fn z_score(&self, ids: &Identities, neutral: &[f64], ridge: f64) -> f64 {
        let mut acc = 0.0;
        let mut n = 0usize;
        for layout in &self.layouts {
            for reg in layout {
                acc += region_z2(ids, reg, neutral, ridge);
                n += 1;
            }
        }
        (acc / n.max(1) as f64).sqrt()
    }

    /// [`Self::z_score`] of every training identity's own neutral `x̄ + B_n a_i` (`#I`
    /// values), in closed form: that neutral's projection in a region is column `i` of
    /// `K_r = Q diag(s) Qᵀ`, so `q_mᵀ k = s_m q_{im}` — no pass over the vertices.
    pub fn training_z_scores(&self, ids: &Identities, ridge: f64) -> Vec<f64> {
        let n = ids.n();
        let mut acc = vec![0.0f64; n];
        let mut count = 0usize;
        let mut w = vec![0.0f64; n];
        for reg in self.layouts.iter().flatten() {
            count += 1;
            let lambda = ridge * reg.scale;
            let mut typical = 0.0;
            for (m, wm) in w.iter_mut().enumerate() {
                let d = reg.s[m] + lambda;
                *wm = reg.s[m] * reg.s[m] / (d * d);
                typical += *wm / n as f64;
            }
            if typical <= 0.0 {
                continue;
            }
            for (i, a) in acc.iter_mut().enumerate() {
                let t: f64 = w.iter().enumerate().map(|(m, wm)| wm * reg.q[(i, m)] * reg.q[(i, m)]).sum();
                *a += t / typical;
            }
        }
        acc.iter().map(|a| (a / count.max(1) as f64).sqrt()).collect()
    }
}

fn region(ids: &Identities, vertices: Vec<u32>) -> Result<Region, RegressionError> {
    let r = ids.rank();
    let rows = 3 * vertices.len();
    let mut b = Mat::<f64>::zeros(rows, r);
    for c in 0..r {
        let (from, to) = (ids.bn.col_as_slice(c), b.col_as_slice_mut(c));
        for (t, &v) in to.chunks_exact_mut(3).zip(&vertices) {
            t.copy_from_slice(&from[3 * v as usize..3 * v as usize + 3]);
        }
    }
    // P = B Aᵀ (3m × #I); K = Pᵀ P.
    let mut p = Mat::<f64>::zeros(rows, ids.n());
    matmul(p.as_mut(), Accum::Replace, b.as_ref(), ids.a.transpose(), 1.0, Par::Seq);
    let mut k = Mat::<f64>::zeros(ids.n(), ids.n());
    matmul(k.as_mut(), Accum::Replace, p.transpose(), p.as_ref(), 1.0, Par::Seq);
    let evd = k.self_adjoint_eigen(Side::Lower).map_err(|_| RegressionError::Eigen)?;
    let s: Vec<f64> = evd.S().column_vector().iter().map(|x| x.max(0.0)).collect();
    let q = evd.U().to_owned();
    let scale = (s.iter().sum::<f64>() / ids.n() as f64).max(f64::MIN_POSITIVE);
    Ok(Region { vertices, q, s, scale })
}

/// `k = A B_{n,r}ᵀ (t_r − x̄_r)` (`#I`).
fn region_projection(ids: &Identities, reg: &Region, neutral: &[f64]) -> Vec<f64> {
    let r = ids.rank();
    let mut b = vec![0.0; r];
    for &v in &reg.vertices {
        for a in 0..3 {
            let f = 3 * v as usize + a;
            let d = neutral[f] - ids.xbar[f];
            for (c, bc) in b.iter_mut().enumerate() {
                *bc += ids.bn[(f, c)] * d;
            }
        }
    }
    (0..ids.n()).map(|i| (0..r).map(|c| ids.a[(i, c)] * b[c]).sum()).collect()
}

/// `u_r` for one region.
fn predict_region(ids: &Identities, reg: &Region, neutral: &[f64], ridge: f64) -> Vec<f64> {
    let k = region_projection(ids, reg, neutral);
    let lambda = ridge * reg.scale;
    let n = ids.n();
    // α = Q diag(1/(s+λ)) Qᵀ k.
    let mut proj = vec![0.0; n];
    for m in 0..n {
        let qk: f64 = (0..n).map(|i| reg.q[(i, m)] * k[i]).sum();
        proj[m] = qk / (reg.s[m] + lambda);
    }
    let alpha: Vec<f64> = (0..n).map(|i| (0..n).map(|m| reg.q[(i, m)] * proj[m]).sum()).collect();
    let mut u = ids.ubar.clone();
    for (i, &al) in alpha.iter().enumerate() {
        for (c, uc) in u.iter_mut().enumerate() {
            *uc += ids.a[(i, c)] * al;
        }
    }
    u
}

/// Squared z of a neutral in one region: the ridge-whitened norm of its kernel projection,
/// `Σ_m (q_mᵀ k)² / (s_m + λ)²  · s̄`, normalised so that a training identity scores about 1
/// (a training identity's projection is `K e_i`, whose whitened norm averages
/// `Σ_m s_m² / (s_m+λ)² · q_{im}²`).
fn region_z2(ids: &Identities, reg: &Region, neutral: &[f64], ridge: f64) -> f64 {
    let k = region_projection(ids, reg, neutral);
    let lambda = ridge * reg.scale;
    let n = ids.n();
    let mut t = 0.0;
    let mut typical = 0.0;
    for m in 0..n {
        let qk: f64 = (0..n).map(|i| reg.q[(i, m)] * k[i]).sum();
        let d = reg.s[m] + lambda;
        t += qk * qk / (d * d);
        typical += reg.s[m] * reg.s[m] / (d * d) / n as f64;
    }
    if typical <= 0.0 {
        return 0.0;
    }
    t / typical
}

/// Exact leave-one-out coefficients of one region: `#I × r`, row `i` the offset
/// `u_{−i,r} − u_i` of identity `i`'s prediction from the others. `ridge = None`: the copy of
/// the mean motion (`λ → ∞`).
fn loo_offsets(ids: &Identities, reg: &Region, ridge: Option<f64>) -> Vec<f64> {
    let n = ids.n();
    let r = ids.rank();
    let inv_n = 1.0 / n as f64;
    // H = J/N + Q diag(s/(s+λ)) Qᵀ.
    let mut h = Mat::<f64>::from_fn(n, n, |_, _| inv_n);
    if let Some(ridge) = ridge {
        let lambda = ridge * reg.scale;
        let mut qs = reg.q.clone();
        for m in 0..n {
            let f = reg.s[m] / (reg.s[m] + lambda);
            for i in 0..n {
                qs[(i, m)] *= f;
            }
        }
        matmul(h.as_mut(), Accum::Add, qs.as_ref(), reg.q.transpose(), 1.0, Par::Seq);
    }
    let mut w = Mat::<f64>::zeros(n, n);
    for i in 0..n {
        let d = (1.0 - h[(i, i)]).max(1e-9);
        for j in 0..n {
            if j != i {
                w[(i, j)] = h[(i, j)] / d;
            }
        }
    }
    let mut out = Mat::<f64>::zeros(n, r);
    matmul(out.as_mut(), Accum::Replace, w.as_ref(), ids.u.as_ref(), 1.0, Par::Seq);
    (0..n)
        .flat_map(|i| (0..r).map(move |c| (i, c)))
        .map(|(i, c)| out[(i, c)] - ids.u[(i, c)])
        .collect()
}

/// One scored expression: its motion basis row-major and the scored identities' true shapes.
struct ScoredExpression {
    /// `D_e` at the sample's needed vertices, row-major: row `3k + a` is coordinate `a` of
    /// needed vertex `k`.
    d: Vec<f64>,
    /// Per scored identity: its true shape (`#V` points, mm, set at the needed vertices only)
    /// and its vertex normals at the sample's vertices.
    truth: Vec<(Vec<[f64; 3]>, Vec<[f64; 3]>)>,
}

/// The evaluated vertices the selection scores (evenly strided over them when there are more
/// than asked for: the cost of scoring a candidate then stops growing with the mesh), with
/// what their normals need.
pub struct Sample {
    /// Scored vertices.
    vertices: Vec<u32>,
    /// Vertices whose prediction the scored positions and normals need (sorted).
    needed: Vec<u32>,
    /// Incident faces of every vertex.
    faces: VertexFaces,
}

impl Sample {
    /// Evaluated vertices whose scoring needs the prediction at no more than `max` vertices
    /// (themselves and their faces' corners): all of them when the mesh has at most `max`
    /// vertices (or `max` is 0), else evenly spread over `eval_vertices`.
    pub fn new(mesh: &Mesh, eval_vertices: &[u32], max: usize) -> Sample {
        let faces = vertex_faces(mesh);
        let nv = mesh.n_vertices();
        let needed_by = |vertices: &[u32]| -> Vec<u32> {
            let mut flag = vec![false; nv];
            for &v in vertices {
                flag[v as usize] = true;
                for &f in faces.faces(v as usize) {
                    for &c in mesh.face(f as usize) {
                        flag[c as usize] = true;
                    }
                }
            }
            (0..nv as u32).filter(|&v| flag[v as usize]).collect()
        };
        let mut vertices = eval_vertices.to_vec();
        let mut needed = needed_by(&vertices);
        if max > 0 && nv > max {
            // A vertex and its one-ring: about 7 vertices per scored one on a regular mesh.
            let mut target = (max / 7).max(1);
            for _ in 0..4 {
                vertices = spread(eval_vertices.len(), target).into_iter().map(|k| eval_vertices[k]).collect();
                needed = needed_by(&vertices);
                if needed.len() <= max || target == 1 {
                    break;
                }
                target = (target as f64 * max as f64 / needed.len() as f64).floor().max(1.0) as usize;
            }
        }
        Sample { vertices, needed, faces }
    }
    /// The feature rows (`3v + a`) of the vertices the scoring needs, in order.
    pub fn feature_rows(&self) -> Vec<usize> {
        self.needed.iter().flat_map(|&v| (0..3).map(move |a| 3 * v as usize + a)).collect()
    }
    /// Number of scored vertices.
    pub fn len(&self) -> usize {
        self.vertices.len()
    }
    /// Whether no vertex is scored.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }
}

/// Everything the scoring of held-out shapes needs: the scored expressions and identities
/// with their true shapes, computed once.
pub struct Scorer<'a> {
    ids: &'a Identities,
    template: &'a Mesh,
    /// Vertices the errors are averaged over.
    sample: &'a Sample,
    /// Identities scored (training indices).
    identities: Vec<usize>,
    expressions: Vec<ScoredExpression>,
}

impl<'a> Scorer<'a> {
    /// Prepares the scoring of `expressions` × `identities` (model / training indices).
    pub fn new(
        global: &GlobalModel,
        ids: &'a Identities,
        template: &'a Mesh,
        sample: &'a Sample,
        core: &CoreRows,
        expressions: &[usize],
        identities: Vec<usize>,
    ) -> Scorer<'a> {
        let nv = template.n_vertices();
        let r = ids.rank();
        // Only the features of the vertices the scoring reads.
        let rows = sample.feature_rows();
        let mut bn = Mat::<f64>::zeros(rows.len(), r);
        for c in 0..r {
            let (from, to) = (ids.bn.col_as_slice(c), bn.col_as_slice_mut(c));
            for (t, &f) in to.iter_mut().zip(&rows) {
                *t = from[f];
            }
        }
        let expressions = expressions
            .iter()
            .map(|&e| {
                let dm = ids.motion_basis_at(global, e, core);
                let d: Vec<f64> = (0..dm.nrows())
                    .flat_map(|f| (0..r).map(move |c| (f, c)))
                    .map(|(f, c)| dm[(f, c)])
                    .collect();
                // `W ×₃ u_exp^e = D_e + B_n` (linear in `u_exp`): no second contraction.
                let b = &dm + &bn;
                let truth = identities
                    .par_iter()
                    .map(|&i| {
                        let mut pts = vec![[0.0f64; 3]; nv];
                        for (k, &v) in sample.needed.iter().enumerate() {
                            for a in 0..3 {
                                let row = 3 * k + a;
                                pts[v as usize][a] = global.mean[rows[row]] + (0..r).map(|c| ids.u[(i, c)] * b[(row, c)]).sum::<f64>();
                            }
                        }
                        let n = vertex_normals_at(template, &sample.faces, &pts, &sample.vertices);
                        (pts, n)
                    })
                    .collect();
                ScoredExpression { d, truth }
            })
            .collect();
        Scorer {
            ids,
            template,
            sample,
            identities,
            expressions,
        }
    }

    /// Per scored expression (one row each, empty when no identity is scored), per scored
    /// identity: the `(position mm, normal degrees)` error of
    /// the held-out prediction whose per-region offsets are `offsets` (per layout, per region,
    /// `#I × r` row-major, [`loo_offsets`]) on `systems`.
    pub fn errors(&self, systems: &RegionSystems, offsets: &[Vec<Vec<f64>>]) -> Vec<Vec<(f64, f64)>> {
        let nv = self.template.n_vertices();
        let r = self.ids.rank();
        // Per layout: vertex → region index.
        let vertex_region: Vec<Vec<u32>> = systems
            .layouts
            .iter()
            .map(|regions| {
                let mut map = vec![0u32; nv];
                for (k, reg) in regions.iter().enumerate() {
                    for &v in &reg.vertices {
                        map[v as usize] = k as u32;
                    }
                }
                map
            })
            .collect();
        let inv_layouts = 1.0 / systems.layouts.len().max(1) as f64;
        // Per scored identity (in parallel): its offset at every needed vertex, the sum over the
        // layouts, once; then each expression's prediction from it.
        let per_identity: Vec<Vec<(f64, f64)>> = (0..self.identities.len())
            .into_par_iter()
            .map(|s| {
                let i = self.identities[s];
                let mut du = vec![0.0f64; self.sample.needed.len() * r];
                for (k_needed, &v) in self.sample.needed.iter().enumerate() {
                    let d = &mut du[k_needed * r..(k_needed + 1) * r];
                    for (k, map) in vertex_region.iter().enumerate() {
                        let o = &offsets[k][map[v as usize] as usize][i * r..(i + 1) * r];
                        for (x, y) in d.iter_mut().zip(o) {
                            *x += y;
                        }
                    }
                }
                self.expressions
                    .iter()
                    .map(|ex| {
                        let (truth, truth_normals) = &ex.truth[s];
                        let mut pred = truth.clone();
                        for (k_needed, &v) in self.sample.needed.iter().enumerate() {
                            let d = &du[k_needed * r..(k_needed + 1) * r];
                            for a in 0..3 {
                                let row = &ex.d[(3 * k_needed + a) * r..(3 * k_needed + a + 1) * r];
                                let err: f64 = row.iter().zip(d).map(|(p, q)| p * q).sum();
                                pred[v as usize][a] += err * inv_layouts;
                            }
                        }
                        shape_error_with(self.template, self.sample, &pred, truth, truth_normals)
                    })
                    .collect()
            })
            .collect();
        // Per expression, per identity.
        (0..self.expressions.len())
            .map(|x| per_identity.iter().map(|errs| errs[x]).collect())
            .collect()
    }
}

/// Mean vertex distance (mm) and mean vertex-normal angle (degrees) over the sample's
/// vertices, the truth's vertex normals there given.
fn shape_error_with(mesh: &Mesh, sample: &Sample, pred: &[[f64; 3]], truth: &[[f64; 3]], truth_normals: &[[f64; 3]]) -> (f64, f64) {
    let n = sample.vertices.len().max(1) as f64;
    let np = vertex_normals_at(mesh, &sample.faces, pred, &sample.vertices);
    let mut pos = 0.0;
    let mut nrm = 0.0;
    for ((&v, &pn), &tn) in sample.vertices.iter().zip(&np).zip(truth_normals) {
        let v = v as usize;
        pos += ((pred[v][0] - truth[v][0]).powi(2) + (pred[v][1] - truth[v][1]).powi(2) + (pred[v][2] - truth[v][2]).powi(2)).sqrt();
        nrm += angle_deg(pn, tn);
    }
    (pos / n, nrm / n)
}

/// The region labels of `layouts` layouts of `count` regions (`#V` each): layout 0 seeded at
/// the most moving vertex, the others at vertices spread over the mesh.
pub fn region_labels(mesh: &Mesh, motion: &[f64], count: usize, layouts: usize) -> Result<Vec<Vec<u32>>, RegressionError> {
    let nv = mesh.n_vertices();
    (0..layouts.max(1))
        .into_par_iter()
        .map(|k| {
            let start = if k == 0 { None } else { Some((k * 2_654_435_761usize) % nv.max(1)) };
            automatic_labels_from(mesh, motion, count, start).map_err(RegressionError::from)
        })
        .collect()
}

/// The largest region count the mesh allows.
pub fn max_regions(nv: usize) -> usize {
    (nv / 8).max(1)
}

/// The selection at training: returns the chosen labels and what was measured.
/// `motion`: `#V` per-vertex expression motion (mm); `eval_vertices` as the model's.
pub fn choose(
    global: &GlobalModel,
    template: &Mesh,
    motion: &[f64],
    eval_vertices: &[u32],
    expressions: &[String],
    neutral: usize,
    settings: &RegressionSettings,
) -> Result<(Vec<Vec<u32>>, RegressionInfo), RegressionError> {
    let t0 = std::time::Instant::now();
    let ids = Identities::new(global, neutral);
    let ni = ids.n();
    if ni < 3 {
        return Err(RegressionError::TooFewIdentities(ni));
    }
    let ne = expressions.len();
    // Scored expressions: the most moving ones.
    let g = mean_identity_core(global, &ids.ubar);
    let mut by_motion: Vec<(usize, f64)> = (0..ne)
        .filter(|&e| e != neutral)
        .map(|e| {
            let t = &global.tucker;
            let d: Vec<f64> = t
                .expression_row(e)
                .iter()
                .zip(&t.expression_row(neutral))
                .map(|(a, b)| a - b)
                .collect();
            (e, mean_motion_energy(&g, t.rank_expression(), &d))
        })
        .collect();
    by_motion.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut scored: Vec<usize> = by_motion.iter().map(|x| x.0).collect();
    if settings.max_expressions > 0 {
        scored.truncate(settings.max_expressions);
    }
    scored.sort_unstable();
    let identities = spread(ni, settings.max_identities);
    let all_expressions: Vec<usize> = (0..ne).filter(|&e| e != neutral).collect();

    let nv = template.n_vertices();
    let mut counts: Vec<usize> = settings.region_candidates.iter().map(|&c| c.clamp(1, max_regions(nv))).collect();
    counts.sort_unstable();
    counts.dedup();
    let mut ridges = settings.ridge_candidates.clone();
    ridges.retain(|r| r.is_finite() && *r > 0.0);
    ridges.sort_by(|a, b| a.total_cmp(b));
    ridges.dedup();
    if counts.is_empty() || ridges.is_empty() {
        return Err(RegressionError::Labels("no region count or ridge weight to try".into()));
    }

    // One setting given and nothing to measure (chosen elsewhere, e.g. on a simplified copy of
    // the training set): fit it, score nothing.
    if counts.len() == 1 && ridges.len() == 1 && !settings.expected {
        let (count, ridge) = (counts[0], ridges[0]);
        let chosen = RegionSystems::new(&ids, region_labels(template, motion, count, settings.layouts)?)?;
        let info = RegressionInfo {
            regions: count,
            ridge,
            layouts: chosen.labels.len(),
            candidates: Vec::new(),
            expected_error: Default::default(),
            copy_expected_error: Default::default(),
            training_z_p95: training_z_p95(&ids, &chosen, ridge),
            seconds: t0.elapsed().as_secs_f64(),
        };
        return Ok((chosen.labels, info));
    }
    let sample = Sample::new(template, eval_vertices, settings.max_vertices);
    tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "regression: ranked expressions");
    let core = CoreRows::new(global, &sample.feature_rows());
    let scorer = Scorer::new(global, &ids, template, &sample, &core, &scored, identities.clone());
    tracing::debug!(
        seconds = t0.elapsed().as_secs_f64(),
        scored = sample.len(),
        "regression: scorer ready"
    );
    let mut systems: std::collections::BTreeMap<usize, RegionSystems> = std::collections::BTreeMap::new();
    let system_for = |count: usize, systems: &mut std::collections::BTreeMap<usize, RegionSystems>| -> Result<(), RegressionError> {
        if let std::collections::btree_map::Entry::Vacant(slot) = systems.entry(count) {
            let t1 = std::time::Instant::now();
            let labels = region_labels(template, motion, count, settings.layouts)?;
            let t2 = std::time::Instant::now();
            slot.insert(RegionSystems::new(&ids, labels)?);
            tracing::debug!(
                count,
                labels_s = (t2 - t1).as_secs_f64(),
                systems_s = t2.elapsed().as_secs_f64(),
                "regression: region systems"
            );
        }
        Ok(())
    };
    let mean_of = |errs: &[Vec<(f64, f64)>]| -> (f64, f64) {
        let n = errs.iter().map(|x| x.len()).sum::<usize>().max(1) as f64;
        (
            errs.iter().flatten().map(|x| x.0).sum::<f64>() / n,
            errs.iter().flatten().map(|x| x.1).sum::<f64>() / n,
        )
    };
    let offsets_for = |sys: &RegionSystems, ridge: Option<f64>| -> Vec<Vec<Vec<f64>>> {
        sys.layouts
            .iter()
            .map(|regions| regions.par_iter().map(|reg| loo_offsets(&ids, reg, ridge)).collect())
            .collect()
    };

    // The copy of the mean motion: the reference of the score.
    let start = counts[counts.len() / 2];
    system_for(start, &mut systems)?;
    tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "regression: first region systems");
    let copy_errors = scorer.errors(&systems[&start], &offsets_for(&systems[&start], None));
    let (cp, cn) = mean_of(&copy_errors);
    let (cp, cn) = (cp.max(1e-12), cn.max(1e-12));
    let mut candidates = vec![RegressionCandidate {
        regions: 0,
        ridge: None,
        position_error_mm: cp,
        normal_error_deg: cn,
        score: 2.0,
    }];
    let evaluate = |count: usize,
                    ridge: f64,
                    systems: &std::collections::BTreeMap<usize, RegionSystems>,
                    candidates: &mut Vec<RegressionCandidate>|
     -> f64 {
        if let Some(c) = candidates.iter().find(|c| c.regions == count && c.ridge == Some(ridge)) {
            return c.score;
        }
        let errs = scorer.errors(&systems[&count], &offsets_for(&systems[&count], Some(ridge)));
        let (p, n) = mean_of(&errs);
        let score = p / cp + n / cn;
        tracing::debug!(
            regions = count,
            ridge,
            position_mm = p,
            normal_deg = n,
            score,
            "regression candidate"
        );
        candidates.push(RegressionCandidate {
            regions: count,
            ridge: Some(ridge),
            position_error_mm: p,
            normal_error_deg: n,
            score,
        });
        score
    };
    // Coordinate search: ridge at the middle count, then the count at that ridge, then the
    // ridge again at the chosen count.
    let mut best = (start, ridges[ridges.len() / 2], f64::INFINITY);
    for round in 0..3 {
        if round % 2 == 0 {
            for &r in &ridges {
                let s = evaluate(best.0, r, &systems, &mut candidates);
                if s < best.2 {
                    best = (best.0, r, s);
                }
            }
        } else {
            for &c in &counts {
                system_for(c, &mut systems)?;
                let s = evaluate(c, best.1, &systems, &mut candidates);
                if s < best.2 {
                    best = (c, best.1, s);
                }
            }
        }
    }
    let (count, ridge, _) = best;
    // The expected error of every expression, for the chosen setting and for the copy.
    drop(scorer);
    tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "regression: candidates scored");
    let chosen = systems
        .remove(&count)
        .ok_or_else(|| RegressionError::Labels("chosen layout vanished".into()))?;
    // One expression at a time (the true shapes of every identity in every expression would
    // not fit beside a large model).
    let chosen_offsets = offsets_for(&chosen, Some(ridge));
    let copy_offsets = offsets_for(&chosen, None);
    let mut full = Vec::with_capacity(all_expressions.len());
    let mut full_copy = Vec::with_capacity(all_expressions.len());
    for &e in all_expressions.iter().filter(|_| settings.expected) {
        let one = Scorer::new(global, &ids, template, &sample, &core, &[e], identities.clone());
        full.extend(one.errors(&chosen, &chosen_offsets));
        full_copy.extend(one.errors(&chosen, &copy_offsets));
    }
    let per_expression = |errs: &[Vec<(f64, f64)>]| -> std::collections::BTreeMap<String, ExpectedError> {
        all_expressions
            .iter()
            .filter(|_| settings.expected)
            .zip(errs)
            .map(|(&e, x)| (expressions[e].clone(), ExpectedError::from_errors(x)))
            .collect()
    };
    tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "regression: expected errors");
    let training_z_p95 = training_z_p95(&ids, &chosen, ridge);
    tracing::debug!(seconds = t0.elapsed().as_secs_f64(), "regression: training z-scores");
    let info = RegressionInfo {
        regions: count,
        ridge,
        layouts: chosen.labels.len(),
        candidates,
        expected_error: per_expression(&full),
        copy_expected_error: per_expression(&full_copy),
        training_z_p95,
        seconds: t0.elapsed().as_secs_f64(),
    };
    Ok((chosen.labels, info))
}

/// `‖D_e ū‖²`: how much the mean training identity moves into expression `e` (mm²), from
/// `g = W ×₂ ū` ([`mean_identity_core`]) and `d = u_exp^e − u_exp^n`.
fn mean_motion_energy(g: &[f64], r_exp: usize, d: &[f64]) -> f64 {
    let f = g.len() / r_exp.max(1);
    (0..f).map(|i| (0..r_exp).map(|b| d[b] * g[b * f + i]).sum::<f64>().powi(2)).sum()
}

/// `W ×₂ ū` (`r_exp` blocks of `F`): the mean training identity in every expression basis
/// direction, one pass over the core.
fn mean_identity_core(global: &GlobalModel, ubar: &[f64]) -> Vec<f64> {
    let t = &global.tucker;
    let (f, r_id, r_exp) = (t.n_features, t.rank_identity(), t.rank_expression());
    let core: &[f32] = &t.core;
    (0..r_exp)
        .into_par_iter()
        .flat_map_iter(|b| {
            let mut col = vec![0.0f64; f];
            for (a, &w) in ubar.iter().enumerate().take(r_id) {
                for (o, x) in col.iter_mut().zip(&core[a * f * r_exp + b * f..a * f * r_exp + (b + 1) * f]) {
                    *o += w * *x as f64;
                }
            }
            col
        })
        .collect()
}

/// The 95th percentile of the training identities' own z-scores (each left out of its own
/// prediction is not available in closed form for the norm; the in-sample score is the
/// reference).
fn training_z_p95(ids: &Identities, chosen: &RegionSystems, ridge: f64) -> f64 {
    let mut zs = chosen.training_z_scores(ids, ridge);
    zs.sort_by(|a, b| a.total_cmp(b));
    crate::model::expected::percentile(&zs, 0.95)
}

/// `max` indices spread evenly over `0..n` (all when `max` is 0 or at least `n`).
pub fn spread(n: usize, max: usize) -> Vec<usize> {
    if max == 0 || max >= n {
        return (0..n).collect();
    }
    let mut v: Vec<usize> = (0..max).map(|k| (k * n + n / 2) / max).map(|x| x.min(n - 1)).collect();
    v.dedup();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_even_and_in_range() {
        assert_eq!(spread(10, 0), (0..10).collect::<Vec<_>>());
        let s = spread(48, 24);
        assert_eq!(s.len(), 24);
        assert!(s.windows(2).all(|w| w[1] == w[0] + 2));
    }
}
