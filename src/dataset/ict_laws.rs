//! The laws by which identity-specific expressions are made from ICT-FaceKit's generic
//! expression deltas ([`crate::dataset::ict`]). Each makes a different family of faces, so
//! settings chosen on one can be reported on the others:
//!
//! * [`IctLaw::Anatomy`] (prefix `ict`): the motion follows the person's anatomy (the local
//!   deformation gradient from the generic neutral), regional expressiveness tied to the
//!   identity's shape coefficients, a normal bulge growing with the motion (see `ict`).
//! * [`IctLaw::Tissue`] (prefix `tis`): soft-tissue thickness read off the face itself (how far
//!   the neutral stands out along the generic normal, smoothed): thick tissue moves more and
//!   bulges, thin tissue wrinkles (a ripple across the motion, 6 mm wavelength).
//! * [`IctLaw::Mechanics`] (prefix `mec`): per-identity jaw and lip mechanics: the jaw
//!   expressions rotate the lower face about the identity's own hinge (from its landmarks), so a
//!   longer jaw travels further; the lips move in proportion to their own thickness and curl
//!   outward with it; and an 8% per-identity, per-expression gain no neutral predicts (style).
//!
//! Units: mm.

use crate::mesh::{cross, dot, norm, sub};

/// Which law makes the identity-specific expressions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IctLaw {
    /// Anatomy-following motion, regional expressiveness, a motion-driven bulge.
    #[default]
    Anatomy,
    /// Tissue thickness from the face's own shape: bulges where thick, wrinkles where thin.
    Tissue,
    /// Identity-specific jaw hinge and lip mechanics, plus unpredictable style.
    Mechanics,
}

impl IctLaw {
    /// Identity name prefix.
    pub fn prefix(self) -> &'static str {
        match self {
            IctLaw::Anatomy => "ict",
            IctLaw::Tissue => "tis",
            IctLaw::Mechanics => "mec",
        }
    }
}

/// What one identity's law needs: generic and identity neutrals (`#V`, mm), the identity's
/// normals, the generic normals, the two-rings, the landmarks (Multi-PIE 68 vertex indices).
pub struct IdentityShape<'a> {
    /// `#V` points of ICT-FaceKit's generic neutral (mm).
    pub generic: &'a [[f64; 3]],
    /// `#V` points of this identity's neutral (mm).
    pub neutral: &'a [[f64; 3]],
    /// `#V` unit vertex normals of this identity's neutral.
    pub normals: &'a [[f64; 3]],
    /// `#V` unit vertex normals of the generic neutral.
    pub generic_normals: &'a [[f64; 3]],
    /// Per vertex, its two-ring neighbours (vertex indices, the vertex itself excluded).
    pub two_rings: &'a [Vec<u32>],
    /// The 68 Multi-PIE landmarks as template vertex indices, in Multi-PIE order.
    pub landmarks: &'a [u32],
}

/// Tissue thickness factor per vertex, in [0.4, 1.6]: `1 + 0.6 tanh(h/3 mm)`, `h` the
/// identity's offset from the generic neutral along the generic normal, averaged over the
/// two-ring.
pub fn tissue_thickness(s: &IdentityShape<'_>) -> Vec<f64> {
    let h: Vec<f64> = (0..s.neutral.len())
        .map(|v| dot(sub(s.neutral[v], s.generic[v]), s.generic_normals[v]))
        .collect();
    (0..h.len())
        .map(|v| {
            let ring = &s.two_rings[v];
            let m = (h[v] + ring.iter().map(|&w| h[w as usize]).sum::<f64>()) / (1 + ring.len()) as f64;
            1.0 + 0.6 * (m / 3.0).tanh()
        })
        .collect()
}

/// The tissue law's shape for one expression: `de` the anatomy-mapped motion per vertex (mm).
pub fn tissue_shape(s: &IdentityShape<'_>, thickness: &[f64], de: &[[f64; 3]]) -> Vec<[f64; 3]> {
    (0..s.neutral.len())
        .map(|v| {
            let d = de[v];
            let tau = thickness[v];
            let m = norm(d);
            let n = s.normals[v];
            // Thick tissue moves more; the bulge grows with the motion and the thickness.
            let moved = 0.75 + 0.25 * tau;
            let bulge = 0.12 * tau * 10.0 * (m * m / 100.0) / (1.0 + m * m / 100.0);
            // Wrinkles across the motion, stronger on thin tissue, saturating with the motion.
            let across = cross(n, d);
            let la = norm(across);
            let ripple = if la > 1e-9 {
                let u = [across[0] / la, across[1] / la, across[2] / la];
                let phase = 2.0 * std::f64::consts::PI * dot(s.neutral[v], u) / 6.0;
                0.35 * (m / (1.0 + m)) / tau * phase.sin()
            } else {
                0.0
            };
            let p = s.neutral[v];
            [
                p[0] + moved * d[0] + (bulge + ripple) * n[0],
                p[1] + moved * d[1] + (bulge + ripple) * n[1],
                p[2] + moved * d[2] + (bulge + ripple) * n[2],
            ]
        })
        .collect()
}

/// Per identity: the jaw hinge (mm) and the lip-thickness ratio to the generic face.
pub struct Mechanics {
    /// The identity's jaw hinge (mm): between landmarks 0 and 16, 30% of the depth to the chin
    /// behind them.
    pub hinge: [f64; 3],
    /// The same hinge on the generic neutral (mm).
    pub generic_hinge: [f64; 3],
    /// The identity's lip thickness (landmarks 51–62 plus 57–66) over the generic face's
    /// (dimensionless, 1 = generic).
    pub lip_ratio: f64,
    /// Lip region weight per vertex (1 at the lips, falling off over 12 mm).
    pub lip_mask: Vec<f64>,
}

/// The hinge: midway between the contour's top landmarks (0, 16), moved back (−z in ICT's
/// frame) by 30% of the face's depth from there to the chin tip (landmark 8).
fn hinge(points: &[[f64; 3]], lms: &[u32]) -> [f64; 3] {
    let (a, b, chin) = (points[lms[0] as usize], points[lms[16] as usize], points[lms[8] as usize]);
    let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0, (a[2] + b[2]) / 2.0];
    let depth = (chin[2] - mid[2]).abs();
    [mid[0], mid[1], mid[2] - 0.3 * depth]
}

fn lip_thickness(points: &[[f64; 3]], lms: &[u32]) -> f64 {
    norm(sub(points[lms[51] as usize], points[lms[62] as usize])) + norm(sub(points[lms[57] as usize], points[lms[66] as usize]))
}

/// The identity's mechanics.
pub fn mechanics(s: &IdentityShape<'_>) -> Mechanics {
    let lips: Vec<[f64; 3]> = (48..68).map(|k| s.generic[s.landmarks[k] as usize]).collect();
    let lip_mask = s
        .generic
        .iter()
        .map(|p| {
            let d = lips.iter().map(|q| norm(sub(*p, *q))).fold(f64::INFINITY, f64::min);
            (-(d / 12.0).powi(2)).exp()
        })
        .collect();
    let g = lip_thickness(s.generic, s.landmarks).max(1e-6);
    Mechanics {
        hinge: hinge(s.neutral, s.landmarks),
        generic_hinge: hinge(s.generic, s.landmarks),
        lip_ratio: lip_thickness(s.neutral, s.landmarks) / g,
        lip_mask,
    }
}

/// Rotation of `x` about unit `axis` by `angle` (Rodrigues).
fn rotate(x: [f64; 3], axis: [f64; 3], angle: f64) -> [f64; 3] {
    let (c, sn) = (angle.cos(), angle.sin());
    let kx = cross(axis, x);
    let kd = dot(axis, x);
    [0, 1, 2].map(|i| x[i] * c + kx[i] * sn + axis[i] * kd * (1.0 - c))
}

/// The mechanics law's shape for expression `name`: `raw` the generic motion, `de` the
/// anatomy-mapped one (per vertex, mm), `gain` the identity's style gain for it.
pub fn mechanics_shape(s: &IdentityShape<'_>, m: &Mechanics, name: &str, raw: &[[f64; 3]], de: &[[f64; 3]], gain: f64) -> Vec<[f64; 3]> {
    let nv = s.neutral.len();
    let chin = s.landmarks[8] as usize;
    let jaw = name.starts_with("jaw") || name.starts_with("mouthStretch");
    let lip = name.starts_with("mouth");
    let mut out = Vec::with_capacity(nv);
    // The jaw: the generic chin motion read as a rotation about the generic hinge, applied about
    // the identity's own hinge.
    let jaw_rotation = if jaw {
        let arm = sub(s.generic[chin], m.generic_hinge);
        let dc = raw[chin];
        let axis = cross(arm, dc);
        let (la, larm) = (norm(axis), norm(arm));
        (la > 1e-9 && larm > 1e-9).then(|| ([axis[0] / la, axis[1] / la, axis[2] / la], norm(dc) / larm))
    } else {
        None
    };
    let chin_motion = norm(raw[chin]).max(1e-9);
    for v in 0..nv {
        let p = s.neutral[v];
        let mut d = de[v];
        if let Some((axis, angle)) = jaw_rotation {
            let w = (norm(raw[v]) / chin_motion).min(1.0);
            let q = rotate(sub(p, m.hinge), axis, angle);
            let arc = [q[0] + m.hinge[0] - p[0], q[1] + m.hinge[1] - p[1], q[2] + m.hinge[2] - p[2]];
            d = [0, 1, 2].map(|k| (1.0 - w) * d[k] + w * arc[k]);
        }
        if lip {
            let l = m.lip_mask[v];
            let f = 1.0 + l * 0.5 * (2.0 * (m.lip_ratio - 1.0)).tanh();
            let curl = l * 0.3 * (m.lip_ratio - 1.0) * norm(d);
            let n = s.normals[v];
            d = [0, 1, 2].map(|k| f * d[k] + curl * n[k]);
        }
        out.push([p[0] + gain * d[0], p[1] + gain * d[1], p[2] + gain * d[2]]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_keeps_length_and_turns_by_the_angle() {
        let x = [1.0, 0.0, 0.0];
        let y = rotate(x, [0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2);
        assert!((y[0]).abs() < 1e-12 && (y[1] - 1.0).abs() < 1e-12);
        assert_eq!(IctLaw::Tissue.prefix(), "tis");
    }
}
