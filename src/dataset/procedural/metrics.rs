//! How much the expressions of a dataset differ between identities, and how much of that
//! difference a linear map from the neutral face can explain.
//!
//! For identity `i` and expression `e`, `δ_{i,e} = shape_{i,e} − shape_{i,neutral}` (mm). All
//! measures are taken over the dataset's `eval_vertices` (all vertices when absent).

use crate::dataset::Dataset;

/// Statistics of one expression over the identities of a dataset (all in mm).
#[derive(Clone, Debug, PartialEq)]
pub struct ExpressionStats {
    /// Expression name.
    pub name: String,
    /// RMS of `|δ_{i,e}|` over vertices and identities: how far the expression moves the face.
    pub motion_rms_mm: f64,
    /// RMS of `|δ_{i,e} − mean_i δ_{i,e}|` over vertices and identities: how differently the
    /// identities perform the expression ([`expression_variation_mm`]).
    pub variation_mm: f64,
    /// The same RMS restricted to the expression's active region: the vertices whose mean
    /// motion `|mean_i δ_{i,e}|` exceeds 1 mm.
    pub active_variation_mm: f64,
    /// Number of vertices in the active region.
    pub active_vertices: usize,
    /// Held-out linear predictability: a ridge regression from the neutral shape to `δ` is fit
    /// on the even-indexed identities and evaluated on the odd ones; this is the RMS residual
    /// there. `NaN` with fewer than 4 identities.
    pub linear_residual_mm: f64,
    /// RMS of the held-out identities' `δ` around the training mean `δ` (what a model that
    /// ignores identity gets wrong); `linear_residual_mm / linear_baseline_mm` near 1 means the
    /// identity-specific part is not linear in the neutral face.
    pub linear_baseline_mm: f64,
}

/// Relative ridge strengths tried by [`expression_stats`].
const RIDGES: [f64; 7] = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0];

fn eval_set(ds: &Dataset) -> Vec<usize> {
    match &ds.eval_vertices {
        Some(v) if !v.is_empty() => v.iter().map(|&v| v as usize).collect(),
        _ => (0..ds.n_vertices()).collect(),
    }
}

/// `δ_{i,e}` over the evaluation vertices, flattened xyz, f64.
fn delta(ds: &Dataset, verts: &[usize], i: usize, e: usize) -> Vec<f64> {
    let s = ds.shape(i, e);
    let n = ds.shape(i, ds.neutral);
    let mut d = Vec::with_capacity(3 * verts.len());
    for &v in verts {
        for k in 0..3 {
            d.push(s[3 * v + k] as f64 - n[3 * v + k] as f64);
        }
    }
    d
}

/// Per expression (tensor order; 0 for neutral): RMS over the evaluation vertices and the
/// identities of `δ_{i,e} − mean_i δ_{i,e}`, in mm — how much an expression differs between
/// identities once each identity's neutral is removed.
pub fn expression_variation_mm(ds: &Dataset) -> Vec<f64> {
    let verts = eval_set(ds);
    let ni = ds.n_identities();
    (0..ds.n_expressions())
        .map(|e| {
            let ds_ = (0..ni).map(|i| delta(ds, &verts, i, e)).collect::<Vec<_>>();
            variation(&ds_, None)
        })
        .collect()
}

/// RMS deviation from the mean over identities; optionally only over vertex mask `mask`.
fn variation(deltas: &[Vec<f64>], mask: Option<&[bool]>) -> f64 {
    let ni = deltas.len();
    if ni == 0 {
        return 0.0;
    }
    let n = deltas[0].len();
    let mut mean = vec![0.0; n];
    for d in deltas {
        for (m, x) in mean.iter_mut().zip(d) {
            *m += x / ni as f64;
        }
    }
    let mut ss = 0.0;
    let mut count = 0usize;
    for v in 0..n / 3 {
        if mask.is_some_and(|m| !m[v]) {
            continue;
        }
        count += 1;
        for d in deltas {
            for k in 0..3 {
                let x = d[3 * v + k] - mean[3 * v + k];
                ss += x * x;
            }
        }
    }
    if count == 0 {
        0.0
    } else {
        (ss / (count * ni) as f64).sqrt()
    }
}

/// Full per-expression statistics (see [`ExpressionStats`]). The ridge regularisation of the
/// linear predictor is chosen per expression by leave-one-out on the training identities from
/// `{0.01, 0.03, 0.1, 0.3, 1, 3, 10}` × the mean eigenvalue of their neutral Gram matrix.
pub fn expression_stats(ds: &Dataset) -> Vec<ExpressionStats> {
    let verts = eval_set(ds);
    let ni = ds.n_identities();
    let nv = verts.len();
    // Held-out linear map from the neutral shape (dual / kernel form of ridge regression).
    let train: Vec<usize> = (0..ni).step_by(2).collect();
    let test: Vec<usize> = (1..ni).step_by(2).collect();
    let predictor = (ni >= 4).then(|| {
        let neutral = |i: usize| delta_from_zero(ds, &verts, i);
        let xs: Vec<Vec<f64>> = train.iter().map(|&i| neutral(i)).collect();
        let xt: Vec<Vec<f64>> = test.iter().map(|&i| neutral(i)).collect();
        let dim = xs[0].len();
        let mut mean = vec![0.0; dim];
        for x in &xs {
            for (m, v) in mean.iter_mut().zip(x) {
                *m += v / xs.len() as f64;
            }
        }
        let centre = |x: &Vec<f64>| x.iter().zip(&mean).map(|(a, b)| a - b).collect::<Vec<f64>>();
        let xs: Vec<Vec<f64>> = xs.iter().map(centre).collect();
        let xt: Vec<Vec<f64>> = xt.iter().map(centre).collect();
        let dotv = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let nt = xs.len();
        let mut g = vec![0.0; nt * nt];
        for a in 0..nt {
            for b in 0..=a {
                let v = dotv(&xs[a], &xs[b]);
                g[a * nt + b] = v;
                g[b * nt + a] = v;
            }
        }
        let tr: f64 = (0..nt).map(|a| g[a * nt + a]).sum::<f64>() / nt as f64;
        let kt: Vec<Vec<f64>> = xt.iter().map(|x| xs.iter().map(|s| dotv(x, s)).collect()).collect();
        RIDGES
            .iter()
            .map(|&rel| {
                let mut gl = g.clone();
                for a in 0..nt {
                    gl[a * nt + a] += rel * tr;
                }
                let l = cholesky(&gl, nt);
                // Hat matrix on the training set, H = G (G + λI)⁻¹, for leave-one-out.
                let mut hat = vec![0.0; nt * nt];
                for a in 0..nt {
                    let row = chol_solve(&l, nt, &g[a * nt..(a + 1) * nt]);
                    hat[a * nt..(a + 1) * nt].copy_from_slice(&row);
                }
                // M = K (G + λI)⁻¹, rows per test identity.
                let m: Vec<Vec<f64>> = kt.iter().map(|k| chol_solve(&l, nt, k)).collect();
                (hat, m)
            })
            .collect::<Vec<(Vec<f64>, Vec<Vec<f64>>)>>()
    });

    (0..ds.n_expressions())
        .map(|e| {
            let deltas: Vec<Vec<f64>> = (0..ni).map(|i| delta(ds, &verts, i, e)).collect();
            let mut mean = vec![0.0; 3 * nv];
            for d in &deltas {
                for (m, x) in mean.iter_mut().zip(d) {
                    *m += x / ni as f64;
                }
            }
            let mut motion = 0.0;
            for d in &deltas {
                motion += d.iter().map(|x| x * x).sum::<f64>();
            }
            let motion_rms_mm = (motion / (nv * ni).max(1) as f64).sqrt();
            let mask: Vec<bool> = (0..nv)
                .map(|v| (mean[3 * v].powi(2) + mean[3 * v + 1].powi(2) + mean[3 * v + 2].powi(2)).sqrt() > 1.0)
                .collect();
            let (linear_residual_mm, linear_baseline_mm) = match &predictor {
                Some(fits) => {
                    let nt = train.len();
                    let mut dmean = vec![0.0; 3 * nv];
                    for &i in &train {
                        for (a, x) in dmean.iter_mut().zip(&deltas[i]) {
                            *a += x / nt as f64;
                        }
                    }
                    // Pick the ridge with the smallest leave-one-out error on the training set
                    // (closed form for linear smoothers: e_i = (y_i − ŷ_i) / (1 − H_ii)).
                    let mut best = (f64::INFINITY, 0usize);
                    for (r, (hat, _)) in fits.iter().enumerate() {
                        let mut ss = 0.0;
                        for a in 0..nt {
                            let h = hat[a * nt + a];
                            for c in 0..3 * nv {
                                let mut pred = dmean[c];
                                for (b, &j) in train.iter().enumerate() {
                                    pred += hat[a * nt + b] * (deltas[j][c] - dmean[c]);
                                }
                                let e = (deltas[train[a]][c] - pred) / (1.0 - h).max(1e-6);
                                ss += e * e;
                            }
                        }
                        if ss < best.0 {
                            best = (ss, r);
                        }
                    }
                    let m = &fits[best.1].1;
                    let (mut ss_res, mut ss_base) = (0.0, 0.0);
                    for (row, &i) in m.iter().zip(&test) {
                        for c in 0..3 * nv {
                            let mut pred = dmean[c];
                            for (w, &j) in row.iter().zip(&train) {
                                pred += w * (deltas[j][c] - dmean[c]);
                            }
                            ss_res += (deltas[i][c] - pred).powi(2);
                            ss_base += (deltas[i][c] - dmean[c]).powi(2);
                        }
                    }
                    let n = (test.len() * nv) as f64;
                    ((ss_res / n).sqrt(), (ss_base / n).sqrt())
                }
                None => (f64::NAN, f64::NAN),
            };
            ExpressionStats {
                name: ds.expressions[e].clone(),
                motion_rms_mm,
                variation_mm: variation(&deltas, None),
                active_variation_mm: variation(&deltas, Some(&mask)),
                active_vertices: mask.iter().filter(|&&b| b).count(),
                linear_residual_mm,
                linear_baseline_mm,
            }
        })
        .collect()
}

/// Neutral shape of identity `i` over the evaluation vertices, flattened xyz.
fn delta_from_zero(ds: &Dataset, verts: &[usize], i: usize) -> Vec<f64> {
    let n = ds.shape(i, ds.neutral);
    verts.iter().flat_map(|&v| (0..3).map(move |k| n[3 * v + k] as f64)).collect()
}

/// Lower-triangular Cholesky factor of the symmetric positive-definite `n × n` matrix `a`.
fn cholesky(a: &[f64], n: usize) -> Vec<f64> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = if i == j { s.max(1e-300).sqrt() } else { s / l[j * n + j] };
        }
    }
    l
}

/// Solves `(L Lᵀ) x = b`.
fn chol_solve(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut y = b.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    y
}
