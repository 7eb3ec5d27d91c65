//! How good a registration is, and the gates that refuse a bad one.
//!
//! Every length is in model-frame millimetres (the template's scale), so the gates mean the same
//! whatever the scan's units; `RegistrationReport::scan_mm_per_model_mm` converts.

use rayon::prelude::*;

use crate::mesh::adjacency::boundary_vertices;
use crate::mesh::normals::vertex_normals_for;
use crate::mesh::{dot, norm, sub, Mesh};
use crate::register::surface::{PointIndex, Target};

/// Residual statistics of a registration (model mm, fractions in [0, 1]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Quality {
    /// Result → scan: distance of every face-region vertex that has scan surface under it (its
    /// closest scan point is not beyond a border) to that surface: mean and 95th percentile.
    pub result_to_scan_mean_mm: f64,
    /// 95th percentile of the result → scan distances (model mm).
    pub result_to_scan_p95_mm: f64,
    /// Scan → result: distance of every scan vertex whose closest result vertex is a trusted,
    /// interior face vertex, to the result surface: mean and 95th percentile.
    pub scan_to_result_mean_mm: f64,
    /// 95th percentile of the scan → result distances (model mm).
    pub scan_to_result_p95_mm: f64,
    /// Scan vertices counted in the scan → result figures.
    pub scan_vertices_compared: usize,
    /// Landmark error: distance between each landmark and its template vertex on the result.
    pub landmark_mean_mm: Option<f64>,
    /// Largest landmark error (model mm); `None` without landmarks.
    pub landmark_max_mm: Option<f64>,
    /// Fraction of face-region vertices registered to the scan (the rest was filled in).
    pub coverage: f64,
    /// Template vertices filled from the global model.
    pub filled_vertices: usize,
    /// Mean distance between the face region of the result and the global model's identity fit
    /// of it: how far the result is from any face the model knows.
    pub model_residual_mm: f64,
    /// How unusual the identity fitted to the scan is among the training identities (RMS of
    /// its coefficients in units of the training spread; a training identity ≈ 1).
    #[serde(default)]
    pub identity_z: Option<f64>,
}

/// Refusal thresholds (model mm; documented defaults).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QualityThresholds {
    /// Largest accepted [`Quality::result_to_scan_mean_mm`] (model mm; default 1).
    pub max_result_to_scan_mean_mm: f64,
    /// Largest accepted [`Quality::result_to_scan_p95_mm`] (model mm; default 3).
    pub max_result_to_scan_p95_mm: f64,
    /// Largest accepted [`Quality::scan_to_result_mean_mm`] (model mm; default 1).
    pub max_scan_to_result_mean_mm: f64,
    /// Largest accepted [`Quality::scan_to_result_p95_mm`] (model mm; default 3).
    pub max_scan_to_result_p95_mm: f64,
    /// Largest accepted [`Quality::landmark_mean_mm`] (model mm; default 3); not checked
    /// without landmarks.
    pub max_landmark_mean_mm: f64,
    /// Largest accepted [`Quality::landmark_max_mm`] (model mm; default 8); not checked without
    /// landmarks.
    pub max_landmark_max_mm: f64,
    /// Smallest accepted [`Quality::coverage`] (fraction in [0, 1]; default 0.5).
    pub min_coverage: f64,
    /// Largest accepted [`Quality::model_residual_mm`] (model mm; default 4).
    pub max_model_residual_mm: f64,
    /// Largest accepted [`Quality::identity_z`] (training spreads; default 4); not checked
    /// when the identity fit gave none.
    #[serde(default = "default_max_identity_z")]
    pub max_identity_z: f64,
}

fn default_max_identity_z() -> f64 {
    4.0
}

impl Default for QualityThresholds {
    fn default() -> Self {
        QualityThresholds {
            max_result_to_scan_mean_mm: 1.0,
            max_result_to_scan_p95_mm: 3.0,
            max_scan_to_result_mean_mm: 1.0,
            max_scan_to_result_p95_mm: 3.0,
            max_landmark_mean_mm: 3.0,
            max_landmark_max_mm: 8.0,
            min_coverage: 0.5,
            max_model_residual_mm: 4.0,
            max_identity_z: default_max_identity_z(),
        }
    }
}

impl QualityThresholds {
    /// Human-readable list of the gates `q` fails (empty: accepted).
    pub fn failures(&self, q: &Quality) -> Vec<String> {
        let mut f = Vec::new();
        let mut over = |what: &str, v: f64, max: f64| {
            // NaN (nothing to measure) fails too.
            if v.is_nan() || v > max {
                f.push(format!("{what} {v:.3} mm > {max} mm"));
            }
        };
        over(
            "mean result→scan distance",
            q.result_to_scan_mean_mm,
            self.max_result_to_scan_mean_mm,
        );
        over(
            "95th-percentile result→scan distance",
            q.result_to_scan_p95_mm,
            self.max_result_to_scan_p95_mm,
        );
        over(
            "mean scan→result distance",
            q.scan_to_result_mean_mm,
            self.max_scan_to_result_mean_mm,
        );
        over(
            "95th-percentile scan→result distance",
            q.scan_to_result_p95_mm,
            self.max_scan_to_result_p95_mm,
        );
        if let Some(l) = q.landmark_mean_mm {
            over("mean landmark error", l, self.max_landmark_mean_mm);
        }
        if let Some(l) = q.landmark_max_mm {
            over("largest landmark error", l, self.max_landmark_max_mm);
        }
        over(
            "distance to the model's identity space",
            q.model_residual_mm,
            self.max_model_residual_mm,
        );
        if let Some(z) = q.identity_z {
            if z.is_nan() || z > self.max_identity_z {
                f.push(format!(
                    "identity {z:.2} training spreads from the mean identity > {}",
                    self.max_identity_z
                ));
            }
        }
        if q.coverage.is_nan() || q.coverage < self.min_coverage {
            f.push(format!("coverage {:.3} of the face < {}", q.coverage, self.min_coverage));
        }
        f
    }
}

/// Mean and 95th percentile (NaN for an empty list).
pub fn mean_p95(values: &mut [f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let k = ((values.len() as f64 * 0.95).ceil() as usize).clamp(1, values.len()) - 1;
    let p95 = *values.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1;
    (mean, p95)
}

/// Everything [`measure`] needs.
pub struct Measure<'a> {
    /// The model template (`#V` vertices): the faces of the result and its borders.
    pub template: &'a Mesh,
    /// `#V` final points (model frame).
    pub result: &'a [[f64; 3]],
    /// `#V` trusted flags (registered to the scan, not filled).
    pub trusted: &'a [bool],
    /// Face-region vertices.
    pub face: &'a [u32],
    /// `#V` identity fit of the result (model frame).
    pub model_fit: &'a [[f64; 3]],
    /// `(template vertex, model-frame point)`.
    pub landmarks: &'a [(u32, [f64; 3])],
    /// The scan surface with the final model → scan similarity (closest points in the model frame).
    pub target: &'a Target<'a>,
    /// [`crate::register::identity::IdentitySpace::plausibility`] of the scan's identity fit.
    pub identity_z: Option<f64>,
}

/// Measures the registration.
pub fn measure(m: &Measure<'_>) -> Quality {
    let face_pts: Vec<[f64; 3]> = m.face.iter().map(|&v| m.result[v as usize]).collect();
    let hits: Vec<_> = face_pts.par_iter().map(|&q| m.target.closest(q)).collect();
    let mut r2s: Vec<f64> = hits.iter().filter(|h| !h.border).map(|h| h.distance).collect();
    let (r2s_mean, r2s_p95) = mean_p95(&mut r2s);
    // Scan → result over the scan vertices that face trusted interior result vertices.
    let normals = vertex_normals_for(m.template, m.result);
    let mut eligible = vec![false; m.result.len()];
    for &v in m.face {
        eligible[v as usize] = m.trusted[v as usize];
    }
    for v in boundary_vertices(m.template) {
        eligible[v as usize] = false;
    }
    let to_model = m.target.to_scan.inverse();
    let mut s2r: Vec<f64> = match PointIndex::new(m.result) {
        Some(index) => m
            .target
            .surface
            .points
            .par_iter()
            .zip(&m.target.surface.border)
            .filter(|(_, &b)| !b)
            .filter_map(|(p, _)| {
                let q = to_model.apply(*p);
                let (v, d) = index.nearest(q);
                if !eligible[v] {
                    return None;
                }
                let n = normals[v];
                Some(if n == [0.0; 3] { d } else { dot(sub(q, m.result[v]), n).abs() })
            })
            .collect(),
        None => Vec::new(),
    };
    let compared = s2r.len();
    let (s2r_mean, s2r_p95) = mean_p95(&mut s2r);
    let (landmark_mean_mm, landmark_max_mm) = if m.landmarks.is_empty() {
        (None, None)
    } else {
        let d: Vec<f64> = m.landmarks.iter().map(|(v, p)| norm(sub(m.result[*v as usize], *p))).collect();
        (
            Some(d.iter().sum::<f64>() / d.len() as f64),
            Some(d.iter().cloned().fold(0.0, f64::max)),
        )
    };
    let trusted_face = m.face.iter().filter(|&&v| m.trusted[v as usize]).count();
    let model_residual_mm = m
        .face
        .iter()
        .map(|&v| norm(sub(m.result[v as usize], m.model_fit[v as usize])))
        .sum::<f64>()
        / m.face.len().max(1) as f64;
    Quality {
        result_to_scan_mean_mm: r2s_mean,
        result_to_scan_p95_mm: r2s_p95,
        scan_to_result_mean_mm: s2r_mean,
        scan_to_result_p95_mm: s2r_p95,
        scan_vertices_compared: compared,
        landmark_mean_mm,
        landmark_max_mm,
        coverage: trusted_face as f64 / m.face.len().max(1) as f64,
        filled_vertices: m.trusted.iter().filter(|&&t| !t).count(),
        model_residual_mm,
        identity_z: m.identity_z,
    }
}
