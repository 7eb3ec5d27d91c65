//! Optimal-step non-rigid ICP (Amberg, Romdhani, Vetter 2007): the template (in its own topology)
//! deformed onto the scan by one affine 3 × 4 transform per vertex.
//!
//! Unknowns: `X` (`4#V × 3`), vertex `i`'s transform `X_i` (`4 × 3`), so that its new position is
//! `X_iᵀ v_i` with `v_i = [x̂_i, 1]`, `x̂_i` the rest position in normalised coordinates (centred
//! on the rest shape's centroid, divided by its RMS radius `R`). Energy per stiffness level `α`:
//!
//! `E(X) = α² Σ_{(i,j) ∈ edges} ‖G (X_i − X_j)‖²_F + Σ_i w_i ‖X_iᵀ v_i − u_i‖²
//!        + β² Σ_l ‖X_lᵀ v_l − p_l‖² + ε ‖X − X_prev‖²`
//!
//! with `G = diag(1, 1, 1, γ)`, `u_i` the closest scan point (weight `w_i` 1, or 0 where the
//! correspondence is rejected), `p_l` the landmarks, `ε` a tiny damping that keeps parts without
//! any correspondence well-posed. For fixed correspondences `E` is quadratic: the normal
//! equations `(α² L ⊗ G² + Dᵀ W D + β² D_Lᵀ D_L + ε I) X = Dᵀ W U + β² D_Lᵀ P + ε X_prev`
//! (`L` the graph Laplacian of the template's edges) have one sparsity pattern for the whole
//! run — a full `4 × 4` block per vertex, the diagonal of a `4 × 4` block per edge — so the
//! symbolic Cholesky factorisation is computed once ([`crate::sparse::SpdPattern`]) and every
//! iteration only refactors numerically.
//!
//! Stiffness is given *per unit of resolution*: level `s` uses `α = s / h`, `h` the median
//! template edge length in normalised units, so a schedule means the same at every vertex count.

use std::time::Instant;

use faer::Mat;
use rayon::prelude::*;

use crate::mesh::adjacency::edges;
use crate::mesh::normals::vertex_normals_for;
use crate::mesh::{norm, sub, Mesh};
use crate::register::aggregate::{clusters, Clusters, Graph};
use crate::register::surface::{Correspondences, Rejection, Target};
use crate::sparse::{SparseError, SpdPattern};

/// Settings of the non-rigid ICP (defaults in `docs/method.md`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NicpSettings {
    /// Decreasing stiffness schedule (dimensionless, per unit of resolution).
    pub stiffness: Vec<f64>,
    /// Most iterations (correspondences + solve) per stiffness level.
    pub iterations_per_level: usize,
    /// A level stops early when no vertex moved more than this fraction of `R` (the rest shape's
    /// RMS radius).
    pub tolerance: f64,
    /// Weight of all landmarks together relative to all data vertices at the first level.
    pub landmark_weight: f64,
    /// The landmark weight at level `s` is `landmark_weight · (s / s₀)^landmark_falloff`
    /// (0: constant).
    pub landmark_falloff: f64,
    /// Weight `γ` of the translation part in the stiffness term (normalised units).
    pub gamma: f64,
    /// Correspondence rejection.
    pub rejection: Rejection,
    /// Aggregation passes per stiffness level (parallel to `stiffness`; missing entries 0):
    /// level `s` solves one transform per cluster of the template graph aggregated that many
    /// times ([`crate::register::aggregate`]; 0: per vertex). Coarse-to-fine: the stiff levels,
    /// whose solution is smooth anyway, on a system a fraction of the size.
    #[serde(default)]
    pub coarsening: Vec<usize>,
    /// Factor on `α²` at the coarsened levels: transforms constant per cluster bend only across
    /// cluster borders, which overstates the bending energy of a smooth field by about the
    /// cluster diameter in edges (chosen on one ICT family, `docs/method.md`).
    #[serde(default = "default_coarse_stiffness")]
    pub coarse_stiffness: f64,
    /// Iterations per level where they differ from `iterations_per_level` (parallel to
    /// `stiffness`; missing entries: `iterations_per_level`).
    #[serde(default)]
    pub iterations: Vec<usize>,
}

impl NicpSettings {
    /// Coarsening passes at stiffness level `level` (0 past the end of [`Self::coarsening`]).
    pub fn passes(&self, level: usize) -> usize {
        self.coarsening.get(level).copied().unwrap_or(0)
    }
}

fn default_coarse_stiffness() -> f64 {
    0.125
}

impl Default for NicpSettings {
    fn default() -> Self {
        NicpSettings {
            stiffness: vec![1.0, 0.5, 0.25, 0.12, 0.06, 0.03, 0.015, 0.015],
            iterations_per_level: 2,
            tolerance: 1e-4,
            landmark_weight: 5.0,
            landmark_falloff: 0.0,
            gamma: 1.0,
            rejection: Rejection::default(),
            coarsening: vec![1, 1, 1, 1, 1, 1, 1, 0],
            coarse_stiffness: default_coarse_stiffness(),
            iterations: vec![2, 2, 2, 2, 2, 2, 2, 1],
        }
    }
}

/// What one stiffness level did.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LevelReport {
    /// The level's stiffness `α`, from [`NicpSettings::stiffness`] (dimensionless, per unit of
    /// resolution).
    pub stiffness: f64,
    /// Iterations (correspondences + solve) the level ran, at most
    /// [`NicpSettings::iterations_per_level`].
    pub iterations: usize,
    /// Fraction of template vertices with an accepted correspondence at the last iteration.
    pub valid_fraction: f64,
    /// Mean distance of the accepted correspondences at the last iteration (model mm).
    pub mean_distance_mm: f64,
    /// Rejection threshold at the last iteration (model mm).
    pub threshold_mm: f64,
    /// Numeric Cholesky factorisations (one per level, more when PCG with it does not converge
    /// within 4 iterations).
    pub factorizations: usize,
    /// Preconditioned conjugate-gradient iterations of the level's other solves.
    pub pcg_iterations: usize,
    /// Wall-clock time of the level, seconds.
    pub seconds: f64,
    /// Transforms solved for at this level: template vertices, or clusters of them on a
    /// coarsened level ([`NicpSettings::coarsening`]).
    #[serde(default)]
    pub transforms: usize,
}

/// The result of [`nicp`].
pub struct NicpResult {
    /// `#V` registered points (model frame).
    pub points: Vec<[f64; 3]>,
    /// Correspondences of the final points.
    pub final_correspondences: Correspondences,
    /// One report per stiffness level, in the order of the schedule.
    pub levels: Vec<LevelReport>,
    /// Seconds spent in the sparse factorisations and solves.
    pub solve_seconds: f64,
    /// Seconds spent in closest-point queries.
    pub query_seconds: f64,
}

/// The fixed sparse pattern of the normal equations over one graph of transforms (the template's
/// vertices, or clusters of them) and its symbolic factorisation.
struct System {
    /// Template vertices, clusters of them, and the clusters' weighted graph.
    clusters: Clusters,
    /// Summed weight of each node's edges.
    degree: Vec<f64>,
    /// Lower-triangle entries, parallel to the values: 10 per node (its `4 × 4` block), then 4
    /// per edge (the diagonal of its block).
    entries: Vec<(usize, usize)>,
    pattern: SpdPattern,
}

/// Position of entry `(a, b)`, `b ≤ a < 4`, in a node's 10 block entries.
fn slot(a: usize, b: usize) -> usize {
    a * (a + 1) / 2 + b
}

impl System {
    fn new(clusters: Clusters) -> Result<System, SparseError> {
        let graph = &clusters.graph;
        let n = graph.n;
        let mut degree = vec![0.0; n];
        let mut entries = Vec::with_capacity(10 * n + 4 * graph.edges.len());
        for i in 0..n {
            for a in 0..4 {
                for b in 0..=a {
                    entries.push((4 * i + a, 4 * i + b));
                }
            }
        }
        for (&[i, j], &w) in graph.edges.iter().zip(&graph.weights) {
            let (i, j) = (i as usize, j as usize);
            degree[i] += w;
            degree[j] += w;
            for a in 0..4 {
                entries.push((4 * j.max(i) + a, 4 * j.min(i) + a));
            }
        }
        let pattern = SpdPattern::new(4 * n, &entries)?;
        Ok(System {
            clusters,
            degree,
            entries,
            pattern,
        })
    }

    /// Number of transforms.
    fn n(&self) -> usize {
        self.clusters.graph.n
    }
}

/// The part of [`nicp`] that depends on the template and the settings only, not on the scan:
/// the template's edge graph and, per coarsening the schedule uses, its [`System`] (the
/// pattern and its symbolic factorisation, ~0.1 s at ICT's 11k vertices). Built on its own so
/// that [`crate::register::register`] can build it while the identity-space fit runs (or a
/// caller can keep it for many scans of one model).
pub struct NicpSystems {
    graph: Graph,
    /// Indexed by the number of coarsening passes; `None` for counts the schedule does not use.
    systems: Vec<Option<System>>,
}

impl NicpSystems {
    /// The systems of `template` for the schedule of `settings`, the distinct coarsenings in
    /// parallel.
    pub fn new(template: &Mesh, settings: &NicpSettings) -> Result<NicpSystems, SparseError> {
        let graph = Graph::unit(template.n_vertices(), edges(template));
        let mut used: Vec<usize> = (0..settings.stiffness.len()).map(|level| settings.passes(level)).collect();
        used.sort_unstable();
        used.dedup();
        let built: Vec<(usize, System)> = used
            .par_iter()
            .map(|&passes| System::new(clusters(&graph, passes)).map(|s| (passes, s)))
            .collect::<Result<_, _>>()?;
        let mut systems: Vec<Option<System>> = Vec::new();
        for (passes, system) in built {
            if systems.len() <= passes {
                systems.resize_with(passes + 1, || None);
            }
            systems[passes] = Some(system);
        }
        Ok(NicpSystems { graph, systems })
    }
}

/// Normalised coordinates of the rest shape: centroid and RMS radius.
fn normalisation(rest: &[[f64; 3]]) -> ([f64; 3], f64) {
    let n = rest.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in rest {
        for k in 0..3 {
            c[k] += p[k] / n;
        }
    }
    let r = (rest.iter().map(|p| crate::mesh::dot(sub(*p, c), sub(*p, c))).sum::<f64>() / n).sqrt();
    (c, r.max(f64::MIN_POSITIVE))
}

/// Deforms `rest` (`#V` points in the topology of `template`, model frame) onto `target`,
/// pulled by `landmarks` (`(template vertex, model-frame point)`). `exclude`: `#V` flags of
/// template vertices that never get a data term (or empty). `prepared`: the template's systems
/// for these `settings` ([`NicpSystems::new`]).
///
/// A coarsened level ([`NicpSettings::coarsening`]) minimises the same energy over transforms
/// that are constant on each cluster (`X = P Y`, `P` the cluster membership): the data term of
/// every template vertex lands in its cluster's block, the stiffness acts on the template edges
/// between clusters (the Galerkin system `PᵀAP`). When the level is finer than the previous
/// one, the vertices start from their cluster's transform.
pub fn nicp(
    template: &Mesh,
    rest: &[[f64; 3]],
    target: &Target<'_>,
    landmarks: &[(u32, [f64; 3])],
    exclude: &[bool],
    settings: &NicpSettings,
    prepared: &NicpSystems,
) -> Result<NicpResult, SparseError> {
    let n = template.n_vertices();
    let graph = &prepared.graph;
    let (c, r) = normalisation(rest);
    let v: Vec<[f64; 4]> = rest
        .iter()
        .map(|p| [(p[0] - c[0]) / r, (p[1] - c[1]) / r, (p[2] - c[2]) / r, 1.0])
        .collect();
    let mut lengths: Vec<f64> = graph
        .edges
        .iter()
        .map(|&[i, j]| norm(sub(rest[i as usize], rest[j as usize])) / r)
        .collect();
    let h = if lengths.is_empty() {
        1.0
    } else {
        let mid = lengths.len() / 2;
        lengths.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1.max(1e-9)
    };
    let g2 = [1.0, 1.0, 1.0, settings.gamma * settings.gamma];
    let eps = 1e-6;
    // The transforms of every template vertex (`4#V × 3`), identity to start with.
    let mut x_vertices = Mat::<f64>::zeros(4 * n, 3);
    for i in 0..n {
        for k in 0..3 {
            x_vertices[(4 * i + k, k)] = 1.0;
        }
    }
    // Per template vertex, the transform of its node in `system` (`x`: `4 n_nodes × 3`).
    let spread = |system: &System, x: &Mat<f64>| -> Mat<f64> {
        Mat::<f64>::from_fn(4 * n, 3, |row, k| x[(4 * system.clusters.of[row / 4] as usize + row % 4, k)])
    };
    let apply = |x: &Mat<f64>| -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let mut q = [0.0; 3];
                for (k, qk) in q.iter_mut().enumerate() {
                    *qk = (0..4).map(|a| v[i][a] * x[(4 * i + a, k)]).sum::<f64>() * r + c[k];
                }
                q
            })
            .collect()
    };
    let lm_norm: Vec<(usize, [f64; 3])> = landmarks
        .iter()
        .filter(|(l, _)| (*l as usize) < n)
        .map(|&(l, p)| (l as usize, [(p[0] - c[0]) / r, (p[1] - c[1]) / r, (p[2] - c[2]) / r]))
        .collect();
    let s0 = settings.stiffness.first().copied().unwrap_or(1.0).max(1e-12);
    let mut levels = Vec::new();
    let (mut solve_s, mut query_s) = (0.0, 0.0);
    let mut points = rest.to_vec();
    let mut previous_passes: Option<usize> = None;
    for (level, &s) in settings.stiffness.iter().enumerate() {
        let t_level = Instant::now();
        let passes = settings.passes(level);
        // Every coarsening of the schedule has its system ([`NicpSystems::new`]).
        let Some(Some(system)) = prepared.systems.get(passes) else {
            return Err(SparseError::Pattern(format!("no system prepared for {passes} coarsening passes")));
        };
        let nodes = system.n();
        // The level's unknowns: each node's transform, the mean of its vertices' transforms
        // (theirs exactly when they share one, as after a coarser level or on the template).
        let mut x = Mat::<f64>::zeros(4 * nodes, 3);
        for i in 0..n {
            let node = system.clusters.of[i] as usize;
            for a in 0..4 {
                for k in 0..3 {
                    x[(4 * node + a, k)] += x_vertices[(4 * i + a, k)] / system.clusters.members[node];
                }
            }
        }
        if previous_passes.is_some_and(|p| p != passes) {
            points = apply(&spread(system, &x));
        }
        previous_passes = Some(passes);
        // Accept farther correspondences at the stiff levels, the rule's own at the soft ones.
        let rule = Rejection {
            min_distance_mm: settings.rejection.min_distance_mm.max(4.0 * 0.5f64.powi(level as i32)),
            ..settings.rejection
        };
        let alpha2 = (s / h).powi(2) * if passes > 0 { settings.coarse_stiffness } else { 1.0 };
        let beta2 = if lm_norm.is_empty() {
            0.0
        } else {
            settings.landmark_weight * n as f64 / lm_norm.len() as f64 * (s / s0).powf(settings.landmark_falloff)
        };
        let mut report = LevelReport {
            stiffness: s,
            iterations: 0,
            valid_fraction: 0.0,
            mean_distance_mm: 0.0,
            threshold_mm: 0.0,
            factorizations: 0,
            pcg_iterations: 0,
            seconds: 0.0,
            transforms: nodes,
        };
        let mut values = vec![0.0; system.entries.len()];
        // One numeric factorisation per level; later iterations of the level, whose accepted
        // correspondences differ a little, are solved by PCG preconditioned with it.
        let mut level_factor: Option<(crate::sparse::SpdFactor, Vec<bool>)> = None;
        let iterations = settings.iterations.get(level).copied().unwrap_or(settings.iterations_per_level);
        for _ in 0..iterations.max(1) {
            let mut weights = vec![false; n];
            let tq = Instant::now();
            let normals = vertex_normals_for(template, &points);
            let corr = target.correspond(&points, &normals, &rule);
            query_s += tq.elapsed().as_secs_f64();
            report.valid_fraction = corr.valid_fraction();
            report.mean_distance_mm = corr.mean_valid_distance();
            report.threshold_mm = corr.threshold;
            let ts = Instant::now();
            // Assemble the values (same order as the pattern entries) and the right-hand side:
            // stiffness and damping per node, the data term of each vertex in its node's block.
            values.fill(0.0);
            let mut rhs = Mat::<f64>::zeros(4 * nodes, 3);
            for node in 0..nodes {
                let damping = eps * system.clusters.members[node];
                for a in 0..4 {
                    values[10 * node + slot(a, a)] = alpha2 * system.degree[node] * g2[a] + damping;
                    for k in 0..3 {
                        rhs[(4 * node + a, k)] = damping * x[(4 * node + a, k)];
                    }
                }
            }
            for i in 0..n {
                weights[i] = corr.valid[i] && !exclude.get(i).copied().unwrap_or(false);
                if !weights[i] {
                    continue;
                }
                let node = system.clusters.of[i] as usize;
                let vi = v[i];
                for a in 0..4 {
                    for b in 0..=a {
                        values[10 * node + slot(a, b)] += vi[a] * vi[b];
                    }
                }
                let u = corr.hits[i].point;
                let un = [(u[0] - c[0]) / r, (u[1] - c[1]) / r, (u[2] - c[2]) / r];
                for a in 0..4 {
                    for k in 0..3 {
                        rhs[(4 * node + a, k)] += vi[a] * un[k];
                    }
                }
            }
            let mut o = 10 * nodes;
            for &w in &system.clusters.graph.weights {
                for g in g2 {
                    values[o] = -alpha2 * w * g;
                    o += 1;
                }
            }
            // Landmarks add to their node's diagonal block.
            for &(l, p) in &lm_norm {
                let node = system.clusters.of[l] as usize;
                let vl = v[l];
                for a in 0..4 {
                    for b in 0..=a {
                        values[10 * node + slot(a, b)] += beta2 * vl[a] * vl[b];
                    }
                    for k in 0..3 {
                        rhs[(4 * node + a, k)] += beta2 * vl[a] * p[k];
                    }
                }
            }
            // PCG while it is cheaper than a factorisation (measured: a PCG iteration costs about
            // a sixth of a factorisation and solve); otherwise factor afresh and keep that factor
            // for the level.
            let mut solved = false;
            if let Some((f, w)) = &level_factor {
                if *w == weights {
                    f.solve_in_place(&mut rhs);
                    solved = true;
                } else {
                    let mut xs = x.clone();
                    let (it, converged) = crate::sparse::pcg(&system.entries, &values, &rhs, f, &mut xs, 4);
                    report.pcg_iterations += it;
                    if converged {
                        rhs = xs;
                        solved = true;
                    }
                }
            }
            if !solved {
                let f = system.pattern.factor(&values)?;
                f.solve_in_place(&mut rhs);
                report.factorizations += 1;
                level_factor = Some((f, weights));
            }
            solve_s += ts.elapsed().as_secs_f64();
            if !(0..4 * nodes).all(|i| (0..3).all(|k| rhs[(i, k)].is_finite())) {
                return Err(SparseError::NotPositiveDefinite);
            }
            x = rhs;
            x_vertices = spread(system, &x);
            let new_points = apply(&x_vertices);
            let moved = new_points.iter().zip(&points).map(|(a, b)| norm(sub(*a, *b))).fold(0.0, f64::max);
            points = new_points;
            report.iterations += 1;
            if moved < settings.tolerance * r {
                break;
            }
        }
        report.seconds = t_level.elapsed().as_secs_f64();
        levels.push(report);
    }
    let tq = Instant::now();
    let normals = vertex_normals_for(template, &points);
    let final_correspondences = target.correspond(&points, &normals, &settings.rejection);
    query_s += tq.elapsed().as_secs_f64();
    Ok(NicpResult {
        points,
        final_correspondences,
        levels,
        solve_seconds: solve_s,
        query_seconds: query_s,
    })
}
