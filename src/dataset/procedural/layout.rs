//! The canonical design frame of the generic face.
//!
//! The face is a radial graph around a centre `O` inside the head: a surface point is
//! `O + r(θ, φ) · ω(θ, φ)` with `ω = (cos φ sin θ, sin φ, cos φ cos θ)` (x right, y up, z towards
//! the viewer, mm). *Design coordinates* `q = (s, t) = R0 · (θ, φ)` are these angles scaled by
//! `R0 = 90 mm`, so one design millimetre is roughly one millimetre on the front of the face.
//! Every anatomical position below is in design millimetres of the generic (mean) face; an
//! identity moves and scales them with its own in-plane warp.
//!
//! Left (`_L`) is the subject's left, i.e. `+x` / `+s`.

/// Radius that turns angles into design millimetres.
pub(crate) const R0: f64 = 90.0;
/// Centre of the radial parameterisation, mm, in the output frame (origin between the eyes at
/// the corneal plane).
pub(crate) const ORIGIN: [f64; 3] = [0.0, -30.0, -80.0];

/// Half width of the parameter domain (θ = ±95.5°, just in front of the ears).
pub(crate) const S_MAX: f64 = 150.0;
/// Bottom of the domain (under the chin, at the throat).
pub(crate) const T_MIN: f64 = -108.0;
/// Top of the domain (top of the forehead).
pub(crate) const T_MAX: f64 = 96.0;

/// Inner eye corner (left eye; the right one is mirrored).
pub(crate) const EYE_IN: [f64; 2] = [19.8, 33.0];
/// Outer eye corner (left eye), before the identity's canthal tilt.
pub(crate) const EYE_OUT: [f64; 2] = [53.5, 33.6];
/// Design height of the grid row the eye openings are cut into.
pub(crate) const EYE_ROW: f64 = 33.3;
/// Centre of the eye (eyeball, socket).
pub(crate) const EYE_CENTRE: [f64; 2] = [36.5, 32.0];

/// Mouth corner distance from the midline.
pub(crate) const MOUTH_S: f64 = 26.5;
/// Mouth line (stomion) height at the midline; the grid row of the mouth slit.
pub(crate) const MOUTH_ROW: f64 = -37.5;
/// How much lower (in design coordinates) the corners sit than the midline stomion.
pub(crate) const MOUTH_CORNER_DROP: f64 = 3.4;
/// Gap between the closed lips at rest (design mm): the lips are separate surfaces.
pub(crate) const LIP_GAP: f64 = 0.3;
/// Gap between the eyelids at the eye corners and when the lids are closed (design mm).
pub(crate) const LID_CORNER_GAP: f64 = 0.7;
/// Residual gap between closed eyelids (design mm).
pub(crate) const LID_CLOSED_GAP: f64 = 0.3;

/// Nasion (root of the nose).
pub(crate) const NASION_T: f64 = 36.0;
/// Nose tip height (before the identity's tip rotation).
pub(crate) const NOSE_TIP_T: f64 = -8.0;
/// Subnasale height.
pub(crate) const SUBNASALE_T: f64 = -20.0;
/// Ala (nostril wing) centre, left.
pub(crate) const ALA: [f64; 2] = [12.5, -15.0];

/// Inner and outer brow points, left.
pub(crate) const BROW_IN: [f64; 2] = [15.0, 46.0];
pub(crate) const BROW_OUT: [f64; 2] = [55.0, 48.0];
/// Cheekbone (malar eminence) centre, left.
pub(crate) const CHEEKBONE: [f64; 2] = [52.0, 14.0];
/// Chin (pogonion) and menton heights.
pub(crate) const CHIN_T: f64 = -63.0;
pub(crate) const MENTON_T: f64 = -82.0;
/// Jaw angle (gonion), left.
pub(crate) const GONION: [f64; 2] = [112.0, -68.0];
/// Forehead centre.
pub(crate) const FOREHEAD: [f64; 2] = [0.0, 66.0];

/// Unit direction for design coordinates (identity space) `p`.
#[inline]
pub(crate) fn direction(p: [f64; 2]) -> [f64; 3] {
    let (st, ct) = (p[0] / R0).sin_cos();
    let (sp, cp) = (p[1] / R0).sin_cos();
    [cp * st, sp, cp * ct]
}
