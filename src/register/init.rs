//! The initial similarity `T` (model frame → scan frame) of a registration.
//!
//! * With landmarks: Procrustes (similarity) of the mean face's landmark vertices onto the
//!   scan's landmark points. The fit's residual (model mm) tells whether the landmarks are
//!   consistent with a face; every landmark's distance to the scan surface whether they are
//!   consistent with the scan.
//! * Without: the principal axes of the scan and of the mean face (area-weighted), every one of
//!   the 24 proper axis permutations/sign choices mapping one frame onto the other, at the scale
//!   given by the scan's units and at the scale of the principal extents; from each, ICP (rigid,
//!   then similarity) of a sample of mean-face vertices onto the scan. The best candidate by
//!   inlier fraction wins. That candidate and the best one with a clearly different rotation
//!   are then refined by the caller's identity-space fit (`refit`), and the confidence is the
//!   inlier fraction of the *fitted* face: a held-out face can lie more than 3 mm from the
//!   mean face over half its area although the alignment is right (measured: ICT held-out
//!   scans at 0.30–0.82 of the mean face, see docs/method.md). The margin is the chosen
//!   refined candidate's fraction minus the other's, when their refined rotations still differ.

use rayon::prelude::*;

use crate::mesh::normals::{polygon_area_vector, vertex_normals_for};
use crate::mesh::procrustes::{procrustes, Motion, Similarity};
use crate::mesh::{norm, sub, Mesh};
use crate::register::surface::{Rejection, Surface, Target};

/// How the initial alignment was found.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InitReport {
    /// "landmarks" or "automatic".
    pub method: String,
    /// Landmarks used (0 for automatic).
    pub landmarks: usize,
    /// RMS of the landmark Procrustes fit (model mm), with landmarks.
    pub landmark_fit_rms_mm: Option<f64>,
    /// The landmark farthest from the scan surface and its distance (model mm).
    pub worst_landmark: Option<(String, f64)>,
    /// Automatic: fraction of the sampled face-region vertices of the identity-space fit from
    /// the chosen candidate within 3 mm of the scan with compatible normals.
    pub confidence: Option<f64>,
    /// Automatic: confidence of the chosen candidate minus that of the best candidate whose
    /// rotation differs by more than 30° (both refined; the confidence itself when both
    /// refinements end in the same orientation).
    pub margin: Option<f64>,
    /// Automatic: the same fraction for the mean face at the chosen candidate, before the
    /// identity-space fit (absent in older reports, whose `confidence` was this).
    #[serde(default)]
    pub mean_face_confidence: Option<f64>,
    /// Automatic: candidates tried.
    pub candidates: usize,
}

/// Why no initial alignment could be found.
#[derive(Debug, thiserror::Error)]
pub enum InitError {
    /// The similarity fit of the mean face's landmark vertices onto the scan's landmarks leaves
    /// too large an RMS ([`InitSettings::max_landmark_fit_mm`]) or one landmark too far off
    /// ([`InitSettings::max_landmark_outlier_mm`]).
    #[error("the landmarks do not fit a face: their best similarity fit leaves {rms_mm:.1} mm RMS (at most {max_mm} mm), worst {worst} at {worst_mm:.1} mm (at most {max_one_mm} mm) — are some swapped or misnamed?")]
    LandmarkFit {
        /// RMS residual of the fit (model mm).
        rms_mm: f64,
        /// The RMS limit, [`InitSettings::max_landmark_fit_mm`] (model mm).
        max_mm: f64,
        /// Name of the landmark with the largest residual.
        worst: String,
        /// Its residual (model mm).
        worst_mm: f64,
        /// The per-landmark limit, [`InitSettings::max_landmark_outlier_mm`] (model mm).
        max_one_mm: f64,
    },
    /// A landmark lies farther from the scan surface than
    /// [`InitSettings::max_landmark_surface_mm`].
    #[error("landmark {name} is {distance_mm:.1} mm from the scan surface (at most {max_mm} mm): the landmarks contradict the surface")]
    OffSurface {
        /// Name of the landmark farthest from the surface.
        name: String,
        /// Its distance to the scan surface (model mm).
        distance_mm: f64,
        /// The limit, [`InitSettings::max_landmark_surface_mm`] (model mm).
        max_mm: f64,
    },
    /// The landmark similarity fit itself failed (too few or degenerate landmarks).
    #[error("cannot align the landmarks: {0}")]
    Procrustes(#[from] crate::mesh::procrustes::ProcrustesError),
    /// Without landmarks, the best candidate orientation's confidence or its margin over a clearly
    /// different orientation is below [`InitSettings::min_auto_confidence`] /
    /// [`InitSettings::min_auto_margin`] (both 0 when no candidate could be evaluated).
    #[error("the automatic alignment is not confident: {confidence:.2} of the face lands on the scan (at least {min_confidence} needed), margin to the next orientation {margin:.2} (at least {min_margin}) — give landmarks (<scan>.landmarks.json)")]
    LowConfidence {
        /// Inlier fraction of the best candidate's fitted face, in [0, 1] (see
        /// [`InitReport::confidence`]).
        confidence: f64,
        /// Its confidence minus that of the best candidate rotated by more than 30°.
        margin: f64,
        /// The limit, [`InitSettings::min_auto_confidence`].
        min_confidence: f64,
        /// The limit, [`InitSettings::min_auto_margin`].
        min_margin: f64,
    },
}

/// Limits of the initialisation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InitSettings {
    /// Largest RMS of the landmark similarity fit (model mm).
    pub max_landmark_fit_mm: f64,
    /// Largest residual of one landmark in that fit (model mm).
    pub max_landmark_outlier_mm: f64,
    /// Largest distance of a landmark from the scan surface (model mm).
    pub max_landmark_surface_mm: f64,
    /// Smallest confidence of the automatic initialisation.
    pub min_auto_confidence: f64,
    /// Smallest margin of the automatic initialisation.
    pub min_auto_margin: f64,
    /// Mean-face vertices sampled for the automatic ICP.
    pub auto_samples: usize,
    /// ICP iterations per candidate (half rigid, half similarity).
    pub auto_iterations: usize,
}

impl Default for InitSettings {
    fn default() -> Self {
        InitSettings {
            max_landmark_fit_mm: 12.0,
            max_landmark_outlier_mm: 25.0,
            max_landmark_surface_mm: 5.0,
            min_auto_confidence: 0.85,
            min_auto_margin: 0.05,
            auto_samples: 1500,
            auto_iterations: 24,
        }
    }
}

/// The similarity of the landmark fit: mean-face points `face[v]` → scan points `p`.
/// `landmarks`: `(name, template vertex, scan-frame point)`.
///
/// Residuals are in model mm: scan distances divided by the fitted scale — but by no less than
/// half the scale the scan's units imply (`mm_per_unit`), so landmarks that fit no face (and make
/// the fitted similarity shrink) are reported in sensible millimetres.
pub fn from_landmarks(
    face: &[[f64; 3]],
    landmarks: &[(String, u32, [f64; 3])],
    surface: &Surface,
    mm_per_unit: f64,
    s: &InitSettings,
) -> Result<(Similarity, InitReport), InitError> {
    let src: Vec<[f64; 3]> = landmarks.iter().map(|(_, v, _)| face[*v as usize]).collect();
    let dst: Vec<[f64; 3]> = landmarks.iter().map(|(_, _, p)| *p).collect();
    let t = procrustes(&src, &dst, None, Motion::Similarity)?;
    let per_model_mm = t.scale.max(0.5 / mm_per_unit.max(f64::MIN_POSITIVE));
    let res: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(a, b)| norm(sub(t.apply(*a), *b)) / per_model_mm)
        .collect();
    let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len().max(1) as f64).sqrt();
    let (wi, wr) = res
        .iter()
        .enumerate()
        .fold((0, 0.0), |acc, (i, &r)| if r > acc.1 { (i, r) } else { acc });
    if rms > s.max_landmark_fit_mm || wr > s.max_landmark_outlier_mm {
        return Err(InitError::LandmarkFit {
            rms_mm: rms,
            max_mm: s.max_landmark_fit_mm,
            worst: landmarks[wi].0.clone(),
            worst_mm: wr,
            max_one_mm: s.max_landmark_outlier_mm,
        });
    }
    let mut worst = (String::new(), 0.0);
    for (name, _, p) in landmarks {
        let d = surface.closest(*p).distance / per_model_mm;
        if d > worst.1 {
            worst = (name.clone(), d);
        }
    }
    if worst.1 > s.max_landmark_surface_mm {
        return Err(InitError::OffSurface {
            name: worst.0,
            distance_mm: worst.1,
            max_mm: s.max_landmark_surface_mm,
        });
    }
    let report = InitReport {
        method: "landmarks".into(),
        landmarks: landmarks.len(),
        landmark_fit_rms_mm: Some(rms),
        worst_landmark: Some(worst),
        confidence: None,
        margin: None,
        mean_face_confidence: None,
        candidates: 1,
    };
    Ok((t, report))
}

/// Area-weighted centroid and principal axes (columns of a proper rotation, by decreasing
/// extent) and the extents² (variances) of a polygon mesh with points `points`.
fn principal_frame(mesh: &Mesh, points: &[[f64; 3]]) -> ([f64; 3], [[f64; 3]; 3], [f64; 3]) {
    let mut w_sum = 0.0;
    let mut c = [0.0; 3];
    let mut samples = Vec::with_capacity(mesh.n_faces());
    for f in mesh.faces() {
        let a = norm(polygon_area_vector(points, f)) * 0.5;
        let mut m = [0.0; 3];
        for &v in f {
            for k in 0..3 {
                m[k] += points[v as usize][k] / f.len() as f64;
            }
        }
        samples.push((a, m));
        w_sum += a;
        for k in 0..3 {
            c[k] += a * m[k];
        }
    }
    let w_sum = w_sum.max(f64::MIN_POSITIVE);
    for ck in &mut c {
        *ck /= w_sum;
    }
    let mut cov = faer::Mat::<f64>::zeros(3, 3);
    for (a, m) in &samples {
        for i in 0..3 {
            for j in 0..3 {
                cov[(i, j)] += a * (m[i] - c[i]) * (m[j] - c[j]) / w_sum;
            }
        }
    }
    let mut axes = [[0.0; 3]; 3];
    let mut var = [0.0; 3];
    if let Ok(evd) = cov.self_adjoint_eigen(faer::Side::Lower) {
        let u = evd.U();
        let s = evd.S().column_vector();
        for col in 0..3 {
            let src = 2 - col; // descending
            var[col] = s[src].max(0.0);
            for row in 0..3 {
                axes[row][col] = u[(row, src)];
            }
        }
    } else {
        axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    if det(&axes) < 0.0 {
        for row in &mut axes {
            row[2] = -row[2];
        }
    }
    (c, axes, var)
}

fn det(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The 24 proper signed permutation matrices.
fn proper_signed_permutations() -> Vec<[[f64; 3]; 3]> {
    let perms = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
    let mut out = Vec::new();
    for p in perms {
        for signs in 0..8 {
            let mut m = [[0.0; 3]; 3];
            for (r, &col) in p.iter().enumerate() {
                m[r][col] = if signs >> r & 1 == 1 { -1.0 } else { 1.0 };
            }
            if det(&m) > 0.0 {
                out.push(m);
            }
        }
    }
    out
}

struct Candidate {
    t: Similarity,
    score: f64,
}

/// Automatic initialisation (no landmarks). `face`: the mean face in the template topology
/// (model frame, mm); `region`: the template vertices to match (the face region; empty: all);
/// `mm_per_unit`: millimetres per scan unit (the scan's declared units); `refit`: the
/// identity-space fit from a candidate `t` (its placement in the model frame and the fitted
/// `#V` points placed by it, and whatever else the caller keeps of it: returned for the
/// chosen candidate), which the confidence is measured on.
pub fn automatic<F: Send>(
    template: &Mesh,
    face: &[[f64; 3]],
    region: &[u32],
    scan: &Mesh,
    surface: &Surface,
    mm_per_unit: f64,
    s: &InitSettings,
    refit: &(dyn Fn(&Similarity) -> (Similarity, Vec<[f64; 3]>, F) + Sync),
) -> Result<(Similarity, InitReport, F), InitError> {
    let (cf, af, vf) = principal_frame(template, face);
    let (cs, as_, vs) = principal_frame(scan, &scan.points);
    let normals = vertex_normals_for(template, face);
    // A sample of the mean face's face-region vertices with a defined normal (the border band —
    // neck, sides, top of the head — is large, smooth and varies most between heads).
    let region: Vec<usize> = if region.is_empty() {
        (0..face.len()).collect()
    } else {
        region.iter().map(|&v| v as usize).filter(|&v| v < face.len()).collect()
    };
    let stride = (region.len() / s.auto_samples.max(1)).max(1);
    let sample: Vec<usize> = region.iter().copied().step_by(stride).filter(|&v| normals[v] != [0.0; 3]).collect();
    let src: Vec<[f64; 3]> = sample.iter().map(|&v| face[v]).collect();
    let src_n: Vec<[f64; 3]> = sample.iter().map(|&v| normals[v]).collect();
    let unit_scale = 1.0 / mm_per_unit.max(f64::MIN_POSITIVE);
    let extent_scale = ((vs[0] + vs[1] + vs[2]) / (vf[0] + vf[1] + vf[2]).max(f64::MIN_POSITIVE)).sqrt();
    let mut scales = vec![unit_scale];
    if extent_scale.is_finite() && extent_scale > 0.0 && (extent_scale / unit_scale).ln().abs() > 0.2f64.ln_1p() {
        scales.push(extent_scale);
    }
    let mut starts = Vec::new();
    for &scale in &scales {
        for p in proper_signed_permutations() {
            // R = A_s · P · A_fᵀ maps the face's axes onto (permuted, signed) scan axes.
            let mut r = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    r[i][j] = (0..3).map(|k| (0..3).map(|l| as_[i][k] * p[k][l] * af[j][l]).sum::<f64>()).sum();
                }
            }
            let mut t = Similarity {
                scale,
                rotation: r,
                translation: [0.0; 3],
            };
            let rc = t.apply(cf);
            t.translation = [cs[0] - rc[0], cs[1] - rc[1], cs[2] - rc[2]];
            starts.push(t);
        }
    }
    let candidates: Vec<Candidate> = starts
        .par_iter()
        .map(|t| icp(&src, &src_n, surface, *t, s.auto_iterations))
        .collect();
    let best_i = (0..candidates.len())
        .max_by(|&a, &b| candidates[a].score.total_cmp(&candidates[b].score))
        .unwrap_or(0);
    let Some(best) = candidates.get(best_i) else {
        return Err(InitError::LowConfidence {
            confidence: 0.0,
            margin: 0.0,
            min_confidence: s.min_auto_confidence,
            min_margin: s.min_auto_margin,
        });
    };
    let second = candidates
        .iter()
        .filter(|c| c.t.inverse().compose(&best.t).rotation_angle() > 30f64.to_radians())
        .max_by(|a, b| a.score.total_cmp(&b.score));
    // Both refined by the identity-space fit and scored as fitted faces.
    let refined = |c: &Candidate| -> (Candidate, F) {
        let (placement, fitted, kept) = refit(&c.t);
        let normals = vertex_normals_for(template, &fitted);
        let pts: Vec<[f64; 3]> = sample.iter().map(|&v| fitted.get(v).copied().unwrap_or([f64::NAN; 3])).collect();
        let nrm: Vec<[f64; 3]> = sample.iter().map(|&v| normals.get(v).copied().unwrap_or([0.0; 3])).collect();
        let refined = Candidate {
            score: inlier_fraction(surface, &c.t, &pts, &nrm),
            t: c.t.compose(&placement),
        };
        (refined, kept)
    };
    let (rb, rs) = rayon::join(|| refined(best), || second.map(refined));
    let ((chosen, kept), start, other) = match (rs, second) {
        (Some(r2), Some(c2)) if r2.0.score > rb.0.score => (r2, c2, Some(rb.0)),
        (r2, _) => (rb, best, r2.map(|r| r.0)),
    };
    // Refinements that ended in the same orientation are one answer, not two.
    let competitor = other
        .filter(|o| o.t.inverse().compose(&chosen.t).rotation_angle() > 30f64.to_radians())
        .map_or(0.0, |o| o.score);
    let margin = chosen.score - competitor;
    if chosen.score < s.min_auto_confidence || margin < s.min_auto_margin {
        return Err(InitError::LowConfidence {
            confidence: chosen.score,
            margin,
            min_confidence: s.min_auto_confidence,
            min_margin: s.min_auto_margin,
        });
    }
    let report = InitReport {
        method: "automatic".into(),
        landmarks: 0,
        landmark_fit_rms_mm: None,
        worst_landmark: None,
        confidence: Some(chosen.score),
        margin: Some(margin),
        mean_face_confidence: Some(start.score),
        candidates: candidates.len(),
    };
    Ok((start.t, report, kept))
}

/// Fraction of the points `pts` (model frame, normals `nrm`), placed by `t`, within 3 mm
/// (model) of the scan with normals within 60°.
fn inlier_fraction(surface: &Surface, t: &Similarity, pts: &[[f64; 3]], nrm: &[[f64; 3]]) -> f64 {
    let rule = Rejection {
        max_distance_mm: 3.0,
        min_distance_mm: 3.0,
        median_factor: 1e9,
        max_normal_angle_deg: 60.0,
    };
    Target::new(surface, *t).correspond(pts, nrm, &rule).valid_fraction()
}

/// ICP of the sample `src` (normals `src_n`) onto the scan from `t`: first half rigid, second
/// half similarity; score = fraction of the sample within 3 mm (model) with normals within 60°.
fn icp(src: &[[f64; 3]], src_n: &[[f64; 3]], surface: &Surface, mut t: Similarity, iterations: usize) -> Candidate {
    let rule = Rejection {
        max_distance_mm: 30.0,
        min_distance_mm: 2.0,
        median_factor: 2.5,
        max_normal_angle_deg: 60.0,
    };
    for it in 0..iterations {
        let target = Target::new(surface, t);
        let c = target.correspond(src, src_n, &rule);
        let w: Vec<f64> = c.valid.iter().map(|&v| if v { 1.0 } else { 0.0 }).collect();
        // Model-frame targets → scan frame for the update of t (model → scan).
        let dst: Vec<[f64; 3]> = c.hits.iter().map(|h| t.apply(h.point)).collect();
        let motion = if it < iterations / 2 { Motion::Rigid } else { Motion::Similarity };
        let fitted = match motion {
            Motion::Rigid => {
                // Keep the scale: fit the rotation and translation to the unscaled source.
                let scaled: Vec<[f64; 3]> = src.iter().map(|p| [p[0] * t.scale, p[1] * t.scale, p[2] * t.scale]).collect();
                procrustes(&scaled, &dst, Some(&w), Motion::Rigid).map(|r| Similarity { scale: t.scale, ..r })
            }
            Motion::Similarity => procrustes(src, &dst, Some(&w), Motion::Similarity),
        };
        match fitted {
            Ok(nt) if nt.scale.is_finite() && nt.scale > 0.0 => t = nt,
            _ => break,
        }
    }
    Candidate {
        score: inlier_fraction(surface, &t, src, src_n),
        t,
    }
}
