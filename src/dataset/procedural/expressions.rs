//! The expression list and the anatomical deformers that pose an identity's face.
//!
//! An expression is a [`Deformer`] built for one identity from that identity's anatomy and its
//! per-expression [`Style`]. It combines:
//!
//! * in-plane skin motion in canonical design space (muscle-like *pulls* anchored at the
//!   identity's landmarks, compression of the lips towards the mouth line, eyelid motion that
//!   closes onto the identity's own lid margins); the bony head under the moved skin is
//!   re-evaluated, so skin slides over the skull and eyeballs;
//! * soft-tissue height changes (cheek bulges, lip thinning, puffing) carried by the skin;
//! * wrinkles driven by the compression of that motion (see [`super::wrinkles`]);
//! * 3-D motion of the lower face: the jaw rotates about the identity's hinge, with a weight
//!   that is 1 on the lower lip and chin, 0 on the upper lip and face, and blends smoothly
//!   around the mouth corners and along the cheeks; the lips can be pushed forward.
//!
//! All in-plane amounts are design millimetres (about mm on the face); heights are mm.

use super::identity::{Face, Style, SIDES};
use super::kernels::*;
use super::layout::*;
use super::wrinkles::{Shape, Wrinkle};

/// Expression names, most important first; `neutral` is first. ARKit blendshape naming with
/// `_L` / `_R` for the subject's left / right.
pub(crate) const EXPRESSIONS: &[&str] = &[
    "neutral",
    "jawOpen",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthPucker",
    "mouthFunnel",
    "browInnerUp",
    "browDown_L",
    "browDown_R",
    "eyeBlink_L",
    "eyeBlink_R",
    "cheekPuff",
    "noseSneer_L",
    "noseSneer_R",
    "mouthFrown_L",
    "mouthFrown_R",
    "mouthStretch_L",
    "mouthStretch_R",
    "jawLeft",
    "jawRight",
    "browOuterUp_L",
    "browOuterUp_R",
    "eyeSquint_L",
    "eyeSquint_R",
    "mouthPress_L",
    "mouthPress_R",
    "mouthUpperUp_L",
    "mouthUpperUp_R",
    "mouthLowerDown_L",
    "mouthLowerDown_R",
    "jawForward",
    "mouthLeft",
    "mouthRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthDimple_L",
    "mouthDimple_R",
    "cheekSquint_L",
    "cheekSquint_R",
    "eyeWide_L",
    "eyeWide_R",
];

/// Which lip a mouth-related operation acts on (weights blend smoothly beyond the corners).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Side {
    Both,
    Upper,
    Lower,
}

/// Muscle-like in-plane pull: displacement `u · amount · K(q)` with an oriented compact kernel.
#[derive(Clone, Copy, Debug)]
struct Pull {
    c: [f64; 2],
    u: [f64; 2],
    amount: f64,
    ra: f64,
    rb: f64,
    rp: f64,
    side: Side,
}

/// Vertical compression of the lips towards the mouth line by factor `k · K(q)`.
#[derive(Clone, Copy, Debug)]
struct ToLine {
    c: [f64; 2],
    rx: f64,
    ry: f64,
    k: f64,
    side: Side,
}

/// Eyelid motion of eye `eye`: the lower lid rises by `raise` (mm at the lid centre, negative
/// lowers it); the upper lid closes the fraction `close` of the remaining opening (1 closes the
/// eye onto the lower lid, negative widens).
#[derive(Clone, Copy, Debug)]
struct Lid {
    eye: usize,
    close: f64,
    raise: f64,
}

/// Soft height change `h · K(q)` (mm).
#[derive(Clone, Copy, Debug)]
struct Bump {
    c: [f64; 2],
    rx: f64,
    ry: f64,
    h: f64,
    side: Side,
}

/// 3-D translation `d · K(q)` (mm), e.g. lips pushed forward.
#[derive(Clone, Copy, Debug)]
struct Push {
    c: [f64; 2],
    rx: f64,
    ry: f64,
    d: [f64; 3],
    side: Side,
}

/// Jaw motion, weighted by the jaw weight: rotation `angle` (rad, opening) about the x axis
/// through the identity's hinge, yaw `yaw` (rad) about the vertical through `(yaw_x, ·, hinge
/// z)`, then translation `shift` (mm).
#[derive(Clone, Copy, Debug)]
struct Jaw {
    angle: f64,
    yaw: f64,
    yaw_x: f64,
    shift: [f64; 3],
}

/// Everything one identity does for one expression.
#[derive(Clone, Debug, Default)]
pub(crate) struct Deformer {
    pulls: Vec<Pull>,
    lines: Vec<ToLine>,
    lids: Vec<Lid>,
    bumps: Vec<Bump>,
    pushes: Vec<Push>,
    jaw: Option<Jaw>,
    wrinkles: Vec<Wrinkle>,
    /// `[s_min, s_max, t_min, t_max]` of canonical space outside which nothing moves.
    bbox: [f64; 4],
}

/// Which side of the slits a vertex is on: evaluated once at the rest position so that finite
/// differences near a slit do not jump across it.
#[derive(Clone, Copy, Debug)]
struct Ctx {
    su: f64,
    eye_upper: [bool; 2],
}

#[inline]
fn side_w(side: Side, su: f64) -> f64 {
    match side {
        Side::Both => 1.0,
        Side::Upper => su,
        Side::Lower => 1.0 - su,
    }
}

/// Weight of the upper lip at canonical `q`: ≈ 1 on the upper lip and above, ≈ 0 on the lower
/// lip and below, ½ at the mouth corners; continuous everywhere except across the mouth slit.
/// `d` are the transition half-widths at the centre, at the corners and far lateral.
fn upper_weight(f: &Face, q: [f64; 2], d: [f64; 3]) -> f64 {
    let a = q[0].abs();
    let dist = q[1] - f.mouth_mid(q[0]);
    let o = if a < MOUTH_S { (1.0 - (a / MOUTH_S).powi(2)).sqrt() } else { 0.0 };
    let width = lerp(d[0], d[1], smoothstep(a / MOUTH_S)) + (d[2] - d[1]) * smoothstep((a - MOUTH_S) / 40.0);
    if dist >= 0.0 {
        let u0 = 0.5 + 0.5 * o;
        1.0 - (1.0 - u0) * falloff(dist / width)
    } else {
        let l0 = 0.5 - 0.5 * o;
        l0 * falloff(-dist / width)
    }
}

/// Lip side weights used by mouth operations.
const LIP_SIDE: [f64; 3] = [5.0, 8.0, 18.0];
/// Transition widths of the jaw weight.
const JAW_SIDE: [f64; 3] = [8.0, 12.0, 30.0];

/// Weight of the jaw motion at canonical `q`.
pub(crate) fn jaw_weight(f: &Face, q: [f64; 2]) -> f64 {
    let w = 1.0 - upper_weight(f, q, JAW_SIDE);
    // The skin under the chin is held by the neck: the motion fades towards the throat.
    let neck = 0.35 + 0.65 * smoothstep((q[1] - T_MIN - 2.0) / 26.0);
    w * neck
}

/// Vertical fall-off lengths of the lid motions (design mm).
const LID_LAM_UP: f64 = 14.0;
const LID_LAM_DOWN: f64 = 8.0;

impl Deformer {
    /// True when the deformer can move canonical position `q`.
    #[inline]
    pub fn affects(&self, q: [f64; 2]) -> bool {
        q[0] >= self.bbox[0] && q[0] <= self.bbox[1] && q[1] >= self.bbox[2] && q[1] <= self.bbox[3]
    }

    fn needs_side(&self) -> bool {
        self.pulls.iter().any(|p| p.side != Side::Both)
            || self.lines.iter().any(|p| p.side != Side::Both)
            || self.bumps.iter().any(|p| p.side != Side::Both)
            || self.pushes.iter().any(|p| p.side != Side::Both)
    }

    fn ctx(&self, f: &Face, q: [f64; 2]) -> Ctx {
        let su = if self.needs_side() { upper_weight(f, q, LIP_SIDE) } else { 0.5 };
        let mut eye_upper = [false; 2];
        for (k, e) in eye_upper.iter_mut().enumerate() {
            *e = q[1] >= 0.5 * (f.eye_edge(k, true, q[0]) + f.eye_edge(k, false, q[0]));
        }
        Ctx { su, eye_upper }
    }

    /// In-plane skin displacement at canonical `q` (design mm). Eyelid motions are applied
    /// last and close onto where the other motions moved the lid margins.
    fn shift(&self, f: &Face, q: [f64; 2], cx: &Ctx) -> [f64; 2] {
        let mut d = self.shift_no_lids(f, q, cx);
        for l in &self.lids {
            d[1] += lid_shift(f, l, q, cx.eye_upper[l.eye], |p, upper| {
                let c = Ctx {
                    su: cx.su,
                    eye_upper: {
                        let mut e = cx.eye_upper;
                        e[l.eye] = upper;
                        e
                    },
                };
                self.shift_no_lids(f, p, &c)[1]
            });
        }
        d
    }

    fn shift_no_lids(&self, f: &Face, q: [f64; 2], cx: &Ctx) -> [f64; 2] {
        let mut d = [0.0, 0.0];
        for p in &self.pulls {
            let k = oriented(q, p.c, p.u, p.ra, p.rb, p.rp);
            if k > 0.0 {
                let m = p.amount * k * side_w(p.side, cx.su);
                d[0] += m * p.u[0];
                d[1] += m * p.u[1];
            }
        }
        for l in &self.lines {
            let k = ellipse(q, l.c, l.rx, l.ry);
            if k > 0.0 {
                d[1] -= l.k * k * side_w(l.side, cx.su) * (q[1] - f.mouth_mid(q[0]));
            }
        }
        d
    }

    /// Posed position (mm) of a vertex at canonical `q` whose soft height (incl. skin detail)
    /// is `soft`.
    pub fn apply(&self, f: &Face, q: [f64; 2], soft: f64) -> [f64; 3] {
        let cx = self.ctx(f, q);
        let d = self.shift(f, q, &cx);
        let q2 = [q[0] + d[0], q[1] + d[1]];
        let mut r = f.hard(q2) + soft;
        for b in &self.bumps {
            let k = ellipse(q, b.c, b.rx, b.ry);
            if k > 0.0 {
                r += b.h * k * side_w(b.side, cx.su);
            }
        }
        if self.wrinkles.iter().any(|w| {
            let b = w.bbox();
            q[0] >= b[0] && q[0] <= b[1] && q[1] >= b[2] && q[1] <= b[3]
        }) {
            const H: f64 = 0.25;
            let ds0 = self.shift(f, [q[0] + H, q[1]], &cx);
            let ds1 = self.shift(f, [q[0] - H, q[1]], &cx);
            let dt0 = self.shift(f, [q[0], q[1] + H], &cx);
            let dt1 = self.shift(f, [q[0], q[1] - H], &cx);
            let jac = [
                [1.0 + (ds0[0] - ds1[0]) / (2.0 * H), (dt0[0] - dt1[0]) / (2.0 * H)],
                [(ds0[1] - ds1[1]) / (2.0 * H), 1.0 + (dt0[1] - dt1[1]) / (2.0 * H)],
            ];
            for w in &self.wrinkles {
                r += w.height(q, jac);
            }
        }
        let mut p = f.point(q2, r);
        for u in &self.pushes {
            let k = ellipse(q, u.c, u.rx, u.ry);
            if k > 0.0 {
                let m = k * side_w(u.side, cx.su);
                for (pc, dc) in p.iter_mut().zip(u.d) {
                    *pc += m * dc;
                }
            }
        }
        if let Some(j) = &self.jaw {
            let w = jaw_weight(f, q);
            if w > 0.0 {
                let pv = f.id.jaw_pivot;
                let (sa, ca) = (j.angle * w).sin_cos();
                let y = p[1] - pv[1];
                let z = p[2] - pv[2];
                p[1] = pv[1] + y * ca - z * sa;
                p[2] = pv[2] + y * sa + z * ca;
                if j.yaw != 0.0 {
                    let (sy, cy) = (j.yaw * w).sin_cos();
                    let x = p[0] - j.yaw_x;
                    let z = p[2] - pv[2];
                    p[0] = j.yaw_x + x * cy + z * sy;
                    p[2] = pv[2] - x * sy + z * cy;
                }
                for (pc, dc) in p.iter_mut().zip(j.shift) {
                    *pc += w * dc;
                }
            }
        }
        p
    }
}

/// Vertical lid displacement at `q` for one [`Lid`] operation; `other(p, upper)` is the
/// vertical displacement the other motions give the point `p` on the given side of the slit.
fn lid_shift(f: &Face, l: &Lid, q: [f64; 2], upper: bool, other: impl Fn([f64; 2], bool) -> f64) -> f64 {
    let k = l.eye;
    let sg = SIDES[k];
    let a = sg * q[0];
    let (ci, co) = f.canthi(k);
    let out = (ci[0] - a).max(a - co[0]).max(0.0);
    let c = falloff(out / 6.0);
    if c <= 0.0 {
        return 0.0;
    }
    let top = f.eye_edge(k, true, q[0]);
    let bot = f.eye_edge(k, false, q[0]);
    // The opening left after the other motions (e.g. a brow pull reaching the upper lid).
    let moved = other([q[0], top], true) - other([q[0], bot], false);
    let gap = (top - bot + moved - LID_CLOSED_GAP).max(0.0);
    let xi = f.eye_xi(k, q[0]);
    let prof = (std::f64::consts::PI * xi).sin();
    let dl = (l.raise * prof * c).min(0.8 * gap);
    if upper {
        let du = -l.close * (gap - dl.max(0.0)) * c;
        du * falloff((q[1] - top).max(0.0) / LID_LAM_UP)
    } else {
        dl * falloff((bot - q[1]).max(0.0) / LID_LAM_DOWN)
    }
}

/// Builder used by the expression definitions.
struct B<'f, 'a> {
    f: &'f Face<'a>,
    d: Deformer,
}

impl B<'_, '_> {
    #[allow(clippy::too_many_arguments)]
    fn pull(&mut self, c: [f64; 2], dir: [f64; 2], amount: f64, ra: f64, rb: f64, rp: f64, side: Side) {
        self.d.pulls.push(Pull {
            c,
            u: unit2(dir),
            amount,
            ra,
            rb,
            rp,
            side,
        });
    }
    fn line(&mut self, c: [f64; 2], rx: f64, ry: f64, k: f64, side: Side) {
        self.d.lines.push(ToLine {
            c,
            rx,
            ry,
            k: k.clamp(0.0, 0.6),
            side,
        });
    }
    fn lid(&mut self, eye: usize, close: f64, raise: f64) {
        self.d.lids.push(Lid {
            eye,
            close: close.min(1.0),
            raise,
        });
    }
    fn bump(&mut self, c: [f64; 2], rx: f64, ry: f64, h: f64, side: Side) {
        self.d.bumps.push(Bump { c, rx, ry, h, side });
    }
    fn push3(&mut self, c: [f64; 2], rx: f64, ry: f64, d: [f64; 3], side: Side) {
        self.d.pushes.push(Push { c, rx, ry, d, side });
    }
    fn jaw(&mut self, angle: f64, yaw: f64, yaw_x: f64, shift: [f64; 3]) {
        self.d.jaw = Some(Jaw { angle, yaw, yaw_x, shift });
    }

    fn wrinkle(&mut self, shape: Shape, c: [f64; 2], rx: f64, ry: f64, wl: f64, depth: f64, phase: f64, gain: f64) {
        let seed = self.f.id.wr.seed ^ (self.d.wrinkles.len() as u64).wrapping_mul(0x9E37_79B9);
        self.d.wrinkles.push(Wrinkle {
            shape,
            c,
            rx,
            ry,
            wl,
            depth,
            phase,
            gain,
            seed,
        });
    }

    /// Horizontal forehead lines over `[s − rx, s + rx]`.
    fn forehead_lines(&mut self, s: f64, rx: f64, gain: f64) {
        let w = self.f.id.wr.clone();
        self.wrinkle(
            Shape::Lines {
                n: [0.0, 1.0],
                bend: w.forehead_bend,
            },
            [s, 70.0],
            rx,
            24.0,
            w.forehead_wl,
            w.forehead_depth,
            w.forehead_phase,
            gain,
        );
    }

    /// Crow's feet at the outer corner of eye `k`.
    fn crows_feet(&mut self, k: usize, gain: f64) {
        let w = self.f.id.wr.clone();
        let sg = SIDES[k];
        let (_, co) = self.f.canthi(k);
        let centre = [sg * (co[0] + 1.0), co[1]];
        self.wrinkle(
            Shape::Radial { centre, rho: 12.0 },
            [sg * (co[0] + 11.0), co[1] - 1.0],
            12.0,
            15.0,
            w.crow_wl,
            w.crow_depth,
            w.crow_phase,
            gain,
        );
    }

    fn finish(mut self) -> Deformer {
        let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        let mut add = |r: [f64; 4]| {
            b[0] = b[0].min(r[0]);
            b[1] = b[1].max(r[1]);
            b[2] = b[2].min(r[2]);
            b[3] = b[3].max(r[3]);
        };
        let d = &self.d;
        for p in &d.pulls {
            let r = p.ra.max(p.rb).max(p.rp);
            add([p.c[0] - r, p.c[0] + r, p.c[1] - r, p.c[1] + r]);
        }
        for l in &d.lines {
            add([l.c[0] - l.rx, l.c[0] + l.rx, l.c[1] - l.ry, l.c[1] + l.ry]);
        }
        for l in &d.bumps {
            add([l.c[0] - l.rx, l.c[0] + l.rx, l.c[1] - l.ry, l.c[1] + l.ry]);
        }
        for l in &d.pushes {
            add([l.c[0] - l.rx, l.c[0] + l.rx, l.c[1] - l.ry, l.c[1] + l.ry]);
        }
        for l in &d.lids {
            let sg = SIDES[l.eye];
            let (s0, s1) = (sg * (EYE_IN[0] - 7.0), sg * (EYE_OUT[0] + 7.0));
            add([s0.min(s1), s0.max(s1), EYE_ROW - 12.0 - LID_LAM_DOWN, EYE_ROW + 12.0 + LID_LAM_UP]);
        }
        for w in &d.wrinkles {
            add(w.bbox());
        }
        if d.jaw.is_some() {
            add([-S_MAX - 1.0, S_MAX + 1.0, T_MIN - 1.0, MOUTH_ROW + JAW_SIDE[2] + 2.0]);
        }
        self.d.bbox = b;
        self.d
    }
}

/// The deformer of expression `name` for the identity of `f`, in its style `st`.
pub(crate) fn build(name: &str, f: &Face, st: &Style) -> Deformer {
    let mut b = B { f, d: Deformer::default() };
    let a = st.amp;
    let m0 = f.mouth_line(0.0);
    let side_of = |n: &str| if n.ends_with("_R") || n.ends_with("Right") { 1 } else { 0 };
    let k = side_of(name);
    let sg = SIDES[k];
    let corner = f.mouth_corner(k);
    match name {
        "neutral" => {}
        "jawOpen" => {
            // Longer lower faces open further; the style varies it a little more.
            let angle = 0.21 * (1.0 + 0.7 * (a - 1.0)) * (1.0 + 1.6 * f.id.lowerface_k);
            b.jaw(angle, 0.0, 0.0, [0.0, -1.5 * a, 1.0 + 1.0 * st.aux]);
            for kk in 0..2 {
                let c = f.mouth_corner(kk);
                b.pull(c, [-SIDES[kk], -0.4], 2.5 * st.side_amp(kk), 16.0, 24.0, 16.0, Side::Both);
                b.bump([SIDES[kk] * 48.0, -40.0], 22.0, 20.0, -1.2 * a, Side::Both);
            }
            b.bump([0.0, m0 - 4.0], 24.0, 7.0, -0.8 * a, Side::Lower);
        }
        "mouthSmile_L" | "mouthSmile_R" => {
            let anchor = [sg * f.id.zyg_anchor[k][0], f.id.zyg_anchor[k][1]];
            let dir = rot2(unit2([anchor[0] - corner[0], anchor[1] - corner[1]]), st.turn);
            // Longer zygomatic muscles (anchor further from the corner) pull further.
            let reach = ((anchor[0] - corner[0]).powi(2) + (anchor[1] - corner[1]).powi(2)).sqrt();
            let amt = 0.17 * reach * a;
            b.pull(
                [corner[0] + 2.0 * dir[0], corner[1] + 2.0 * dir[1]],
                dir,
                amt,
                38.0,
                30.0,
                20.0,
                Side::Both,
            );
            b.pull([sg * 13.0, m0 + 4.0], [sg * 0.4, 1.0], 2.0 * a, 12.0, 14.0, 12.0, Side::Upper);
            // Cheek bulges where the pull compresses it; the nasolabial fold deepens.
            let apple = [corner[0] + 22.0 * dir[0], corner[1] + 22.0 * dir[1]];
            b.bump(
                apple,
                18.0,
                15.0,
                (4.0 + 0.5 * f.id.cheek_fat) * a * (1.0 + 0.2 * st.aux),
                Side::Both,
            );
            b.bump([sg * 35.0, -34.0], 4.5, 13.0, -0.8 * a, Side::Both);
            b.lid(k, 0.05 * a, 1.0 * a);
            b.crows_feet(k, 0.35 * a);
            // A little sympathetic motion on the other side.
            let oc = f.mouth_corner(1 - k);
            b.pull(oc, [-sg * 0.2, 1.0], 1.0 * a, 18.0, 18.0, 14.0, Side::Both);
        }
        "mouthPucker" => {
            for kk in 0..2 {
                let c = f.mouth_corner(kk);
                b.pull(c, [-SIDES[kk], 0.08], 7.5 * st.side_amp(kk), 14.0, 24.0, 15.0, Side::Both);
            }
            b.push3([0.0, m0], 30.0, 22.0, [0.0, -1.0, 7.5 * a], Side::Both);
            b.bump([0.0, m0], 22.0, 10.0, 1.5 * a, Side::Both);
            b.pull([0.0, -52.0], [0.0, 1.0], 1.5 * a, 14.0, 14.0, 16.0, Side::Both);
            let w = f.id.wr.clone();
            b.wrinkle(
                Shape::Lines { n: [1.0, 0.0], bend: 0.0 },
                [0.0, m0],
                20.0,
                12.0,
                w.lip_wl,
                w.lip_depth,
                0.0,
                1.0,
            );
        }
        "mouthFunnel" => {
            for kk in 0..2 {
                let c = f.mouth_corner(kk);
                b.pull(c, [-SIDES[kk], 0.0], 5.5 * st.side_amp(kk), 14.0, 24.0, 15.0, Side::Both);
            }
            b.push3([0.0, m0], 30.0, 22.0, [0.0, -0.5, 6.5 * a], Side::Both);
            b.pull([0.0, m0 + 1.0], [0.0, 1.0], 3.0 * a, 12.0, 8.0, 20.0, Side::Upper);
            b.pull([0.0, m0 - 1.0], [0.0, -1.0], 4.0 * a, 14.0, 8.0, 20.0, Side::Lower);
            b.bump([0.0, m0], 20.0, 6.0, 1.0 * a, Side::Both);
            b.jaw(0.04 * a, 0.0, 0.0, [0.0, 0.0, 0.0]);
        }
        "browInnerUp" => {
            let a = a * (1.0 + 1.5 * f.id.forehead_k);
            let st = &Style { amp: a, ..*st };
            for kk in 0..2 {
                b.pull(
                    [SIDES[kk] * 16.0, 47.0],
                    [SIDES[kk] * 0.05, 1.0],
                    7.0 * st.side_amp(kk),
                    34.0,
                    14.0,
                    18.0,
                    Side::Both,
                );
            }
            b.pull([0.0, 50.0], [0.0, 1.0], 4.0 * a, 30.0, 12.0, 16.0, Side::Both);
            b.forehead_lines(0.0, 40.0, 1.0 * (1.0 + 0.3 * st.aux));
        }
        "browDown_L" | "browDown_R" => {
            b.pull([sg * 30.0, 46.0], [-sg * 0.5, -1.0], 5.0 * a, 14.0, 30.0, 22.0, Side::Both);
            b.bump([sg * 14.0, 43.0], 10.0, 7.0, 1.2 * a, Side::Both);
            b.lid(k, 0.12 * a, 0.0);
            let w = f.id.wr.clone();
            b.wrinkle(
                Shape::Lines { n: [1.0, 0.0], bend: 0.0 },
                [sg * 6.0, 41.0],
                8.0,
                10.0,
                w.glabella_wl,
                w.glabella_depth,
                0.0,
                1.0,
            );
            b.wrinkle(
                Shape::Lines { n: [0.0, 1.0], bend: 0.0 },
                [0.0, 34.0],
                10.0,
                6.0,
                4.0,
                0.5 * w.glabella_depth,
                0.5,
                1.0,
            );
        }
        "eyeBlink_L" | "eyeBlink_R" => {
            b.lid(k, 1.0, 1.2 * a);
            b.pull([sg * 36.0, 46.0], [0.0, -1.0], 1.0 * a, 14.0, 16.0, 18.0, Side::Both);
            b.crows_feet(k, 0.15);
        }
        "cheekPuff" => {
            for kk in 0..2 {
                b.bump([SIDES[kk] * 46.0, -36.0], 28.0, 26.0, 7.0 * st.side_amp(kk), Side::Both);
                b.pull(f.mouth_corner(kk), [-SIDES[kk], 0.0], 2.0 * a, 12.0, 18.0, 12.0, Side::Both);
            }
            b.push3([0.0, m0], 22.0, 14.0, [0.0, 0.0, 2.0 * a], Side::Both);
        }
        "noseSneer_L" | "noseSneer_R" => {
            b.pull(
                [sg * 15.0, -12.0],
                rot2([sg * 0.2, 1.0], st.turn),
                5.5 * a,
                26.0,
                16.0,
                13.0,
                Side::Both,
            );
            b.pull([sg * 10.0, m0 + 5.0], [0.0, 1.0], 1.5 * a, 12.0, 10.0, 12.0, Side::Upper);
            b.pull([sg * 14.0, 45.0], [0.0, -1.0], 1.5 * a, 12.0, 14.0, 14.0, Side::Both);
            b.bump([sg * 22.0, -18.0], 8.0, 8.0, 1.0 * a, Side::Both);
            let w = f.id.wr.clone();
            b.wrinkle(
                Shape::Lines {
                    n: unit2([sg * 0.45, 1.0]),
                    bend: 0.0,
                },
                [sg * 10.0, 6.0],
                9.0,
                12.0,
                w.bunny_wl,
                w.bunny_depth,
                0.3,
                1.0,
            );
        }
        "mouthFrown_L" | "mouthFrown_R" => {
            let anchor = [sg * f.id.dao_anchor[k][0], f.id.dao_anchor[k][1]];
            let dir = rot2(unit2([anchor[0] - corner[0], anchor[1] - corner[1]]), st.turn);
            b.pull(corner, dir, 6.5 * a, 20.0, 26.0, 16.0, Side::Both);
            b.bump([corner[0] + sg * 3.0, corner[1] - 8.0], 8.0, 7.0, 1.2 * a, Side::Both);
            b.pull([sg * 8.0, m0 - 6.0], [0.0, -1.0], 1.0 * a, 10.0, 10.0, 10.0, Side::Lower);
        }
        "mouthStretch_L" | "mouthStretch_R" => {
            b.pull(corner, rot2([sg * 1.0, -0.33], st.turn), 7.5 * a, 18.0, 30.0, 18.0, Side::Both);
            b.pull([sg * 12.0, m0 - 3.0], [sg * 0.3, -1.0], 2.5 * a, 14.0, 10.0, 14.0, Side::Lower);
            b.bump([sg * 14.0, m0], 14.0, 8.0, -0.8 * a, Side::Both);
        }
        "jawLeft" | "jawRight" => {
            b.jaw(0.02 * a, sg * 0.03 * a, -sg * 45.0, [sg * 7.0 * a, 0.0, 0.0]);
        }
        "browOuterUp_L" | "browOuterUp_R" => {
            let a = a * (1.0 + 1.5 * f.id.forehead_k);
            b.pull([sg * 48.0, 48.0], [sg * 0.08, 1.0], 6.5 * a, 32.0, 14.0, 20.0, Side::Both);
            b.forehead_lines(sg * 45.0, 28.0, 0.8);
        }
        "eyeSquint_L" | "eyeSquint_R" => {
            b.lid(k, 0.18 * a, 2.6 * a);
            b.pull([sg * 42.0, 16.0], [-sg * 0.25, 1.0], 3.0 * a, 12.0, 22.0, 18.0, Side::Both);
            b.bump([sg * 40.0, 14.0], 14.0, 10.0, 1.5 * a, Side::Both);
            b.pull([sg * 62.0, 32.0], [-sg, 0.2], 2.5 * a, 10.0, 18.0, 14.0, Side::Both);
            b.crows_feet(k, 1.0);
        }
        "mouthPress_L" | "mouthPress_R" => {
            b.line([sg * 12.0, m0], 20.0, 12.0, 0.35 * a, Side::Both);
            b.bump([sg * 12.0, m0], 16.0, 9.0, -1.5 * a, Side::Both);
            b.pull([sg * 6.0, -54.0], [0.0, 1.0], 1.5 * a, 14.0, 14.0, 14.0, Side::Both);
        }
        "mouthUpperUp_L" | "mouthUpperUp_R" => {
            b.pull([sg * 11.0, m0 + 3.0], [sg * 0.1, 1.0], 4.5 * a, 10.0, 14.0, 13.0, Side::Upper);
            b.bump([sg * 20.0, -22.0], 9.0, 8.0, 1.5 * a, Side::Both);
            b.pull([sg * 15.0, -14.0], [0.0, 1.0], 1.5 * a, 12.0, 12.0, 12.0, Side::Both);
        }
        "mouthLowerDown_L" | "mouthLowerDown_R" => {
            b.pull([sg * 11.0, m0 - 3.0], [sg * 0.1, -1.0], 4.5 * a, 14.0, 10.0, 13.0, Side::Lower);
            b.bump([sg * 12.0, m0 - 5.0], 10.0, 6.0, -0.5 * a, Side::Lower);
        }
        "jawForward" => {
            // Protrusion needs the incisors to clear: the jaw also opens a little.
            b.jaw(0.06 * a, 0.0, 0.0, [0.0, -0.5 * a, 5.0 * a]);
        }
        "mouthLeft" | "mouthRight" => {
            b.pull([0.0, m0 - 1.0], [sg, 0.05], 7.0 * a, 26.0, 38.0, 20.0, Side::Both);
        }
        "mouthRollLower" => {
            b.line([0.0, m0], 24.0, 12.0, 0.35 * a, Side::Lower);
            b.bump([0.0, m0 - 4.0], 22.0, 7.0, -2.5 * a, Side::Lower);
        }
        "mouthRollUpper" => {
            b.line([0.0, m0], 24.0, 12.0, 0.35 * a, Side::Upper);
            b.bump([0.0, m0 + 3.0], 22.0, 6.0, -2.0 * a, Side::Upper);
        }
        "mouthShrugLower" => {
            b.pull([0.0, -50.0], [0.0, 1.0], 3.0 * a, 16.0, 16.0, 22.0, Side::Both);
            b.bump([0.0, -60.0], 16.0, 10.0, 1.5 * a, Side::Both);
            b.push3([0.0, m0 - 4.0], 20.0, 8.0, [0.0, 0.0, 1.5 * a], Side::Lower);
        }
        "mouthShrugUpper" => {
            b.pull([0.0, m0 + 4.0], [0.0, 1.0], 2.0 * a, 12.0, 10.0, 20.0, Side::Upper);
            b.push3([0.0, m0 + 3.0], 20.0, 8.0, [0.0, 0.0, 1.5 * a], Side::Upper);
        }
        "mouthDimple_L" | "mouthDimple_R" => {
            b.pull(corner, [sg, 0.15], 3.5 * a, 14.0, 20.0, 14.0, Side::Both);
            b.bump([corner[0] + sg * 7.0, corner[1]], 5.0, 6.0, -1.8 * a, Side::Both);
        }
        "cheekSquint_L" | "cheekSquint_R" => {
            b.pull([sg * 45.0, 10.0], [0.0, 1.0], 3.0 * a, 14.0, 24.0, 20.0, Side::Both);
            b.bump([sg * 45.0, 10.0], 16.0, 12.0, 2.0 * a, Side::Both);
            b.lid(k, 0.0, 1.3 * a);
            b.crows_feet(k, 0.5);
        }
        "eyeWide_L" | "eyeWide_R" => {
            b.lid(k, -0.25 * a, -0.6 * a);
            b.pull([sg * 36.0, 47.0], [0.0, 1.0], 2.5 * a, 20.0, 12.0, 20.0, Side::Both);
        }
        _ => {}
    }
    b.finish()
}
