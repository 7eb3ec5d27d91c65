//! Summary statistics of a dataset, as `dataset check` prints them.

use crate::dataset::Dataset;

/// Per expression: mean over identities and vertices of the distance each vertex moves from the
/// identity's neutral (mm). `#E` values (0 for the neutral).
pub fn expression_motion_mm(ds: &Dataset) -> Vec<f64> {
    let nv = ds.n_vertices();
    (0..ds.n_expressions())
        .map(|e| {
            let mut acc = 0.0;
            for i in 0..ds.n_identities() {
                let (s, n) = (ds.shape(i, e), ds.shape(i, ds.neutral));
                for v in 0..nv {
                    acc += dist(s, n, v);
                }
            }
            acc / (nv * ds.n_identities()).max(1) as f64
        })
        .collect()
}

/// Per expression: how much the expression differs between identities once each identity's
/// neutral is removed (mm, over the evaluation vertices) — see
/// [`crate::dataset::procedural::metrics::expression_variation_mm`].
pub use crate::dataset::procedural::metrics::expression_variation_mm as expression_identity_variation_mm;

/// RMS over vertices of how far each identity's neutral is from the mean neutral (mm).
pub fn identity_spread_mm(ds: &Dataset) -> f64 {
    let f = 3 * ds.n_vertices();
    let ni = ds.n_identities();
    let mut mean = vec![0.0f64; f];
    for i in 0..ni {
        for (m, x) in mean.iter_mut().zip(ds.shape(i, ds.neutral)) {
            *m += *x as f64 / ni as f64;
        }
    }
    let mut acc = 0.0;
    for i in 0..ni {
        for (m, x) in mean.iter().zip(ds.shape(i, ds.neutral)) {
            acc += (*x as f64 - m).powi(2);
        }
    }
    (acc / (ds.n_vertices() * ni).max(1) as f64).sqrt()
}

fn dist(a: &[f32], b: &[f32], v: usize) -> f64 {
    (0..3)
        .map(|k| (a[3 * v + k] as f64 - b[3 * v + k] as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}
