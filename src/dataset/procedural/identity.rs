//! Random identity parameters and the neutral face surface of an identity.
//!
//! A face is evaluated in three coordinate systems (see [`super::layout`]):
//!
//! 1. *grid* design coordinates of a template vertex (resolution dependent knots aside, fixed);
//! 2. *canonical* coordinates `q`: the grid position after the identity's slit warps, which open
//!    the eye slits into the identity's own lid margins and close the mouth slit onto its own
//!    mouth line. Skin features (nose, lips, lid creases, skin noise) are functions of `q` and
//!    so move with the skin;
//! 3. *identity* coordinates `p = W(q)`: a smooth in-plane warp that moves and scales the eyes,
//!    brows, nose, mouth and chin and changes the vertical proportions. `p` gives the ray
//!    direction of the radial graph.
//!
//! The radius along that ray is `hard(q) + soft(q)`: `hard` is the bony head (an ellipsoid,
//! forehead, brow ridge, orbits, eyeballs, cheekbones, dental arches, chin, under-jaw surface)
//! and is re-evaluated where an expression slides the skin; `soft` is carried along.
//! Finally the identity's global scale is applied around [`ORIGIN`]. Output units: mm.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::kernels::*;
use super::layout::*;
use super::noise;
use super::topology::{Grid, Slit};

/// Sign of `s` on each side: index 0 is the subject's left (`+s`, `+x`), 1 the right.
pub(crate) const SIDES: [f64; 2] = [1.0, -1.0];

/// Vertical fall-off lengths of the slit warps (design mm).
const EYE_LAM_UP: f64 = 18.0;
const EYE_LAM_DOWN: f64 = 12.0;
const EYE_LAM_X: f64 = 8.0;
const MOUTH_LAM_UP: f64 = 16.0;
const MOUTH_LAM_DOWN: f64 = 14.0;
const MOUTH_LAM_X: f64 = 10.0;

/// How one identity performs one expression: amplitude factor, left/right asymmetry, a small
/// rotation of pull directions (radians) and a free secondary parameter (about ±1).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Style {
    pub amp: f64,
    pub asym: f64,
    pub turn: f64,
    pub aux: f64,
}

impl Style {
    /// Amplitude on side `k` (0 = left, 1 = right).
    pub fn side_amp(&self, k: usize) -> f64 {
        self.amp * (1.0 + SIDES[k] * self.asym)
    }
}

/// Identity-specific wrinkle parameters (design mm).
#[derive(Clone, Debug)]
pub(crate) struct WrinkleParams {
    pub forehead_wl: f64,
    pub forehead_depth: f64,
    pub forehead_bend: f64,
    pub forehead_phase: f64,
    pub crow_wl: f64,
    pub crow_depth: f64,
    pub crow_phase: f64,
    pub glabella_wl: f64,
    pub glabella_depth: f64,
    pub bunny_wl: f64,
    pub bunny_depth: f64,
    pub lip_wl: f64,
    pub lip_depth: f64,
    pub seed: u64,
}

/// One local in-plane warp: inside an elliptical region, translate by `shift` and scale by
/// `(sx, sy)` around `c`, blended out smoothly.
#[derive(Clone, Debug)]
struct Warp {
    c: [f64; 2],
    rx: f64,
    ry: f64,
    shift: [f64; 2],
    sx: f64,
    sy: f64,
}

/// All parameters of one identity. Lengths in design mm unless stated; `_k` are relative.
#[derive(Clone, Debug)]
pub(crate) struct Identity {
    /// Global anisotropic scale of the head (x, y, z) around [`ORIGIN`].
    pub scale: [f64; 3],
    /// Head ellipsoid semi-axes, mm.
    pub ell: [f64; 3],
    pub forehead_k: f64,
    pub lowerface_k: f64,
    pub forehead_bulge: f64,
    pub temple: f64,
    pub lid_up: [f64; 2],
    pub lid_lo: [f64; 2],
    pub tilt: [f64; 2],
    pub socket: f64,
    pub eyeball: f64,
    pub crease_h: f64,
    pub crease_d: f64,
    pub brow_ridge: f64,
    pub brow_arch: f64,
    pub glabella: f64,
    pub nose_tip: f64,
    pub nose_bridge: f64,
    pub nose_hump: f64,
    pub nose_round: f64,
    pub alar: f64,
    pub nose_rot: f64,
    pub mouth_curve: f64,
    pub lip_up: f64,
    pub lip_lo: f64,
    pub lip_proj: f64,
    pub philtrum: f64,
    pub cupid: f64,
    pub zyg: f64,
    /// Cheekbone centre offsets per side.
    pub zyg_pos: [[f64; 2]; 2],
    pub cheek_fat: f64,
    pub buccal: f64,
    pub nasolabial: f64,
    pub chin: f64,
    pub chin_width: f64,
    pub chin_dy: f64,
    pub chin_square: f64,
    /// Under-jaw surface: menton height (mm), lateral curvature, back slope.
    pub menton_y: f64,
    pub jaw_kx: f64,
    pub jaw_kz: f64,
    pub noise_seed: u64,
    pub noise_amp: f64,
    pub wr: WrinkleParams,
    /// Jaw hinge point, mm, output frame (after the global scale).
    pub jaw_pivot: [f64; 3],
    /// Zygomatic anchor of the smile per side (canonical design mm).
    pub zyg_anchor: [[f64; 2]; 2],
    /// Depressor anchor of the frown per side (canonical design mm).
    pub dao_anchor: [[f64; 2]; 2],
    /// One style per expression of the full list.
    pub styles: Vec<Style>,
    warps: Vec<Warp>,
}

/// Truncated standard normal draws from a ChaCha stream (Box–Muller, clamped to ±2.3σ).
struct Draw<'a>(&'a mut ChaCha8Rng);

impl Draw<'_> {
    fn n(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.0.random::<f64>();
        let u2: f64 = self.0.random::<f64>();
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()).clamp(-2.3, 2.3)
    }
}

impl Identity {
    /// The mean identity (every random deviation zero, no skin noise): the template face.
    pub fn mean(n_styles: usize) -> Identity {
        Identity::build(&mut || 0.0, [0, 0, 0, 0], 0.0, n_styles)
    }

    /// A random identity from its own RNG stream.
    pub fn sample(rng: &mut ChaCha8Rng, n_styles: usize) -> Identity {
        let seeds = [rng.random::<u64>(), rng.random::<u64>(), rng.random::<u64>(), rng.random::<u64>()];
        let mut d = Draw(rng);
        Identity::build(&mut || d.n(), seeds, 1.0, n_styles)
    }

    fn build(z: &mut dyn FnMut() -> f64, seeds: [u64; 4], skin: f64, n_styles: usize) -> Identity {
        let size = z();
        let scale = [
            1.0 + 0.035 * size + 0.025 * z(),
            1.0 + 0.035 * size + 0.025 * z(),
            1.0 + 0.03 * size + 0.035 * z(),
        ];
        let ell = [75.0 * (1.0 + 0.025 * z()), 135.0 * (1.0 + 0.02 * z()), 92.0 * (1.0 + 0.025 * z())];
        let forehead_k = 0.07 * z();
        let lowerface_k = 0.06 * z();
        let forehead_bulge = 9.0 + 2.0 * z();
        let temple = (5.0 + 1.5 * z()).max(1.0);
        // Eyes.
        let (eye_dx, eye_dxa) = (1.5 * z(), 0.3 * z());
        let (eye_dy, eye_dya) = (1.2 * z(), 0.3 * z());
        let eye_scale = 1.0 + 0.06 * z();
        let (lid_up, lid_upa) = (6.0 + 0.9 * z(), 0.15 * z());
        let (lid_lo, lid_loa) = (3.8 + 0.5 * z(), 0.1 * z());
        let tilt = 1.0 + 1.2 * z();
        let socket = 13.0 + 1.8 * z();
        let eyeball = 8.0 + 0.8 * z();
        let crease_h = 6.0 + 1.0 * z();
        let crease_d = (0.6 + 0.25 * z()).max(0.1);
        // Brows.
        let (brow_dy, brow_dya) = (1.8 * z(), 0.4 * z());
        let brow_ridge = (4.0 + 1.1 * z()).max(0.8);
        let brow_arch = 2.0 + 1.2 * z();
        let glabella = (2.0 + 0.8 * z()).max(0.2);
        // Nose.
        let nose_len = 1.0 + 0.07 * z();
        let nose_width = 1.0 + 0.09 * z();
        let nose_tip = 21.0 + 3.0 * z();
        let nose_bridge = (2.5 + 1.0 * z()).max(0.3);
        let nose_hump = 0.6 + 1.0 * z();
        let nose_round = 1.0 + 0.12 * z();
        let alar = 1.0 + 0.15 * z();
        let nose_rot = 1.8 * z();
        // Mouth.
        let mouth_width = 1.0 + 0.07 * z();
        let mouth_dy = 1.8 * z();
        let mouth_curve = 1.2 * z();
        let lip_up = (4.5 + 1.1 * z()).max(1.5);
        let lip_lo = (5.0 + 1.2 * z()).max(1.5);
        let lip_proj = 1.5 * z();
        let philtrum = (0.8 + 0.3 * z()).max(0.1);
        let cupid = (1.0 + 0.4 * z()).max(0.1);
        // Cheeks.
        let zyg = (5.0 + 1.7 * z()).max(1.0);
        let (zs, zt) = (2.5 * z(), 2.5 * z());
        let (zsa, zta) = (0.6 * z(), 0.6 * z());
        let zyg_pos = [[zs + zsa, zt + zta], [zs - zsa, zt - zta]];
        let cheek_fat = (3.0 + 1.0 * z()).max(0.3);
        let buccal = (3.5 + 1.5 * z()).max(0.5);
        let nasolabial = (1.0 + 0.5 * z()).max(0.1);
        // Chin and jaw.
        let chin = (8.0 + 2.2 * z()).max(3.0);
        let chin_width = 1.0 + 0.1 * z();
        let chin_dy = 1.8 * z();
        let chin_square = (1.5 + 1.0 * z()).max(0.0);
        let jaw_width = 1.0 + 0.1 * z();
        let menton_y = -122.0 - 75.0 * lowerface_k + 2.0 * z();
        let jaw_kx = 0.0145 / (jaw_width * jaw_width);
        let jaw_kz = 0.30 + 0.06 * z();
        // Skin.
        let noise_amp = skin * (1.0 + 0.25 * z()).max(0.3);
        let wr = WrinkleParams {
            forehead_wl: 10.0 * (1.0 + 1.2 * forehead_k) + 1.0 * z(),
            forehead_depth: (0.9 + 0.35 * z()).max(0.2),
            forehead_bend: 0.0025 * z(),
            forehead_phase: std::f64::consts::PI * (1.0 + 0.43 * z()),
            crow_wl: 4.2 + 0.7 * z(),
            crow_depth: (0.55 + 0.2 * z()).max(0.1),
            crow_phase: std::f64::consts::PI * (1.0 + 0.43 * z()),
            glabella_wl: 4.0 + 0.6 * z(),
            glabella_depth: (0.7 + 0.3 * z()).max(0.1),
            bunny_wl: 3.5 + 0.6 * z(),
            bunny_depth: (0.5 + 0.2 * z()).max(0.1),
            lip_wl: 2.6 + 0.4 * z(),
            lip_depth: (0.3 + 0.12 * z()).max(0.05),
            seed: seeds[1],
        };
        // Expression anatomy: the hinge follows the face's size, plus an individual offset.
        let pivot = [
            0.0,
            -22.0 + 2.5 * z() - 20.0 * lowerface_k,
            -80.0 + 2.0 * z() - 0.5 * (ell[2] - 92.0),
        ];
        let jaw_pivot = [
            ORIGIN[0] + scale[0] * (pivot[0] - ORIGIN[0]),
            ORIGIN[1] + scale[1] * (pivot[1] - ORIGIN[1]),
            ORIGIN[2] + scale[2] * (pivot[2] - ORIGIN[2]),
        ];
        let (as_, at_) = (1.5 * z(), 1.5 * z());
        let zyg_anchor = [
            [75.0 + zyg_pos[0][0] + as_, 6.0 + zyg_pos[0][1] + at_],
            [75.0 + zyg_pos[1][0] + as_, 6.0 + zyg_pos[1][1] + at_],
        ];
        let (ds_, dt_) = (3.0 * z(), 3.0 * z());
        let dao_anchor = [[44.0 + ds_, -78.0 + dt_], [44.0 + ds_, -78.0 + dt_]];
        let styles = (0..n_styles)
            .map(|_| Style {
                amp: (1.0 + 0.12 * z()).clamp(0.7, 1.3),
                asym: 0.08 * z(),
                turn: 0.1 * z(),
                aux: 0.5 * z(),
            })
            .collect();

        let mut warps = Vec::new();
        for (k, &sg) in SIDES.iter().enumerate() {
            warps.push(Warp {
                c: [sg * EYE_CENTRE[0], EYE_CENTRE[1]],
                rx: 24.0,
                ry: 21.0,
                shift: [sg * (eye_dx + sg * eye_dxa), eye_dy + sg * eye_dya],
                sx: eye_scale,
                sy: eye_scale,
            });
            warps.push(Warp {
                c: [sg * 34.0, 48.0],
                rx: 30.0,
                ry: 14.0,
                shift: [0.0, brow_dy + sg * brow_dya],
                sx: 1.0,
                sy: 1.0,
            });
            let _ = k;
        }
        warps.push(Warp {
            c: [0.0, 8.0],
            rx: 24.0,
            ry: 38.0,
            shift: [0.0, 0.0],
            sx: nose_width,
            sy: nose_len,
        });
        warps.push(Warp {
            c: [0.0, MOUTH_ROW],
            rx: 44.0,
            ry: 22.0,
            shift: [0.0, mouth_dy],
            sx: mouth_width,
            sy: 1.0,
        });
        warps.push(Warp {
            c: [0.0, CHIN_T],
            rx: 34.0,
            ry: 22.0,
            shift: [0.0, chin_dy * 0.5],
            sx: chin_width,
            sy: 1.0,
        });

        Identity {
            scale,
            ell,
            forehead_k,
            lowerface_k,
            forehead_bulge,
            temple,
            lid_up: [lid_up + lid_upa, lid_up - lid_upa],
            lid_lo: [lid_lo + lid_loa, lid_lo - lid_loa],
            tilt: [tilt, tilt],
            socket,
            eyeball,
            crease_h,
            crease_d,
            brow_ridge,
            brow_arch,
            glabella,
            nose_tip,
            nose_bridge,
            nose_hump,
            nose_round,
            alar,
            nose_rot,
            mouth_curve,
            lip_up,
            lip_lo,
            lip_proj,
            philtrum,
            cupid,
            zyg,
            zyg_pos,
            cheek_fat,
            buccal,
            nasolabial,
            chin,
            chin_width,
            chin_dy,
            chin_square,
            menton_y,
            jaw_kx,
            jaw_kz,
            noise_seed: seeds[0],
            noise_amp,
            wr,
            jaw_pivot,
            zyg_anchor,
            dao_anchor,
            styles,
            warps,
        }
    }
}

/// Grid rows and corner columns of one slit, in grid design coordinates.
#[derive(Clone, Copy, Debug)]
struct SlitFrame {
    t_bot: f64,
    t_top: f64,
    s_lo: f64,
    s_hi: f64,
    row: usize,
}

impl SlitFrame {
    fn new(grid: &Grid, sl: &Slit) -> SlitFrame {
        SlitFrame {
            t_bot: grid.t[sl.row],
            t_top: grid.t[sl.row + 1],
            s_lo: grid.s[sl.i0],
            s_hi: grid.s[sl.i1],
            row: sl.row,
        }
    }
    /// Distance of `s` outside the slit's column range (0 inside).
    fn outside(&self, s: f64) -> f64 {
        (self.s_lo - s).max(s - self.s_hi).max(0.0)
    }
}

/// An identity on a grid: evaluates canonical coordinates, the neutral surface and the pieces
/// the expressions need.
pub(crate) struct Face<'a> {
    pub id: &'a Identity,
    pub grid: &'a Grid,
    eyes: [SlitFrame; 2],
    mouth: SlitFrame,
}

impl<'a> Face<'a> {
    pub fn new(id: &'a Identity, grid: &'a Grid) -> Face<'a> {
        Face {
            id,
            grid,
            eyes: [SlitFrame::new(grid, &grid.eyes[0]), SlitFrame::new(grid, &grid.eyes[1])],
            mouth: SlitFrame::new(grid, &grid.mouth),
        }
    }

    // ----- lid margins and mouth line (canonical) -----

    /// Inner and outer corner `(a, t)` of eye `k`, with `a = σ s` the distance from the midline.
    pub fn canthi(&self, k: usize) -> ([f64; 2], [f64; 2]) {
        (EYE_IN, [EYE_OUT[0], EYE_OUT[1] + self.id.tilt[k]])
    }

    /// Position along eye `k` in [0, 1] (inner corner 0, outer 1) of design `s` (clamped).
    pub fn eye_xi(&self, k: usize, s: f64) -> f64 {
        let (i, o) = self.canthi(k);
        ((SIDES[k] * s - i[0]) / (o[0] - i[0])).clamp(0.0, 1.0)
    }

    fn eye_chord(&self, k: usize, xi: f64) -> f64 {
        let (i, o) = self.canthi(k);
        lerp(i[1], o[1], xi)
    }

    /// Upper lid margin of eye `k` at design `s` (inside the eye's extent).
    pub fn lid_upper(&self, k: usize, s: f64) -> f64 {
        let xi = self.eye_xi(k, s);
        self.eye_chord(k, xi) + 0.5 * LID_CORNER_GAP + self.id.lid_up[k] * (std::f64::consts::PI * xi.powf(0.85)).sin().max(0.0).powf(0.9)
    }

    /// Lower lid margin of eye `k` at design `s`.
    pub fn lid_lower(&self, k: usize, s: f64) -> f64 {
        let xi = self.eye_xi(k, s);
        self.eye_chord(k, xi) - 0.5 * LID_CORNER_GAP - self.id.lid_lo[k] * (std::f64::consts::PI * xi.powf(1.2)).sin().max(0.0)
    }

    /// Mouth line (where the lips meet) at design `s`, clamped to the mouth's extent.
    pub fn mouth_line(&self, s: f64) -> f64 {
        let x = (s / MOUTH_S).clamp(-1.0, 1.0);
        MOUTH_ROW - (MOUTH_CORNER_DROP + self.id.mouth_curve) * x * x
    }

    fn eye_target(&self, k: usize, upper: bool, s: f64) -> f64 {
        let f = &self.eyes[k];
        let sc = s.clamp(f.s_lo, f.s_hi);
        if upper {
            self.lid_upper(k, sc)
        } else {
            self.lid_lower(k, sc)
        }
    }

    fn mouth_target(&self, upper: bool, s: f64) -> f64 {
        let f = &self.mouth;
        let sc = s.clamp(f.s_lo, f.s_hi);
        self.mouth_line(sc) + if upper { 0.5 * LIP_GAP } else { -0.5 * LIP_GAP }
    }

    /// Canonical `t` of the node row just above (`upper`) or below eye slit `k` at design `s`.
    pub fn eye_edge(&self, k: usize, upper: bool, s: f64) -> f64 {
        let f = &self.eyes[k];
        let fx = falloff(f.outside(s) / EYE_LAM_X);
        if upper {
            f.t_top + (self.eye_target(k, true, s) - f.t_top) * fx
        } else {
            f.t_bot + (self.eye_target(k, false, s) - f.t_bot) * fx
        }
    }

    /// Canonical `t` of the node row just above (`upper`) or below the mouth slit at `s`.
    pub fn mouth_edge(&self, upper: bool, s: f64) -> f64 {
        let f = &self.mouth;
        let fx = falloff(f.outside(s) / MOUTH_LAM_X);
        if upper {
            f.t_top + (self.mouth_target(true, s) - f.t_top) * fx
        } else {
            f.t_bot + (self.mouth_target(false, s) - f.t_bot) * fx
        }
    }

    /// Middle of the mouth slit at `s` (the mouth line inside the mouth, continued outside).
    pub fn mouth_mid(&self, s: f64) -> f64 {
        0.5 * (self.mouth_edge(true, s) + self.mouth_edge(false, s))
    }

    /// Mouth corner `k` in canonical coordinates.
    pub fn mouth_corner(&self, k: usize) -> [f64; 2] {
        [SIDES[k] * MOUTH_S, self.mouth_line(MOUTH_S)]
    }

    // ----- coordinates -----

    /// Canonical coordinates of vertex `v`: its grid position with the slit warps applied.
    pub fn canonical(&self, v: usize) -> [f64; 2] {
        let [s, t] = self.grid.design(v);
        let j = self.grid.nodes[v].1 as usize;
        let mut dt = 0.0;
        for k in 0..2 {
            let f = &self.eyes[k];
            let fx = falloff(f.outside(s) / EYE_LAM_X);
            if fx > 0.0 {
                dt += if j > f.row {
                    (self.eye_target(k, true, s) - f.t_top) * fx * falloff((t - f.t_top) / EYE_LAM_UP)
                } else {
                    (self.eye_target(k, false, s) - f.t_bot) * fx * falloff((f.t_bot - t) / EYE_LAM_DOWN)
                };
            }
        }
        let f = &self.mouth;
        let fx = falloff(f.outside(s) / MOUTH_LAM_X);
        if fx > 0.0 {
            dt += if j > f.row {
                (self.mouth_target(true, s) - f.t_top) * fx * falloff((t - f.t_top) / MOUTH_LAM_UP)
            } else {
                (self.mouth_target(false, s) - f.t_bot) * fx * falloff((f.t_bot - t) / MOUTH_LAM_DOWN)
            };
        }
        [s, t + dt]
    }

    /// Identity design coordinates `p = W(q)`.
    pub fn warp(&self, q: [f64; 2]) -> [f64; 2] {
        let mut p = q;
        for w in &self.id.warps {
            let wt = plateau(q, w.c, w.rx, w.ry, 0.35);
            if wt > 0.0 {
                p[0] += wt * (w.shift[0] + (w.sx - 1.0) * (q[0] - w.c[0]));
                p[1] += wt * (w.shift[1] + (w.sy - 1.0) * (q[1] - w.c[1]));
            }
        }
        let ramp = |x: f64| 0.5 * (x + (x * x + 36.0).sqrt());
        p[1] += self.id.forehead_k * ramp(p[1] - 46.0) - self.id.lowerface_k * ramp(-20.0 - p[1]);
        p
    }

    /// Radius of the under-jaw surface along `w` (∞ when the ray misses it).
    fn r_under(&self, w: [f64; 3]) -> f64 {
        // y = menton_y + kz (z − z_m) + kx x², with the ray P = O + r w.
        let id = self.id;
        let zm = -8.0;
        let a = id.jaw_kx * w[0] * w[0];
        let b = id.jaw_kz * w[2] - w[1];
        let c = id.menton_y + id.jaw_kz * (ORIGIN[2] - zm) - ORIGIN[1];
        // a r² + b r + c = 0 with c < 0: the positive root, in the stable form.
        let disc = b * b - 4.0 * a * c;
        let den = b + disc.max(0.0).sqrt();
        if c < 0.0 && den > 1e-9 {
            -2.0 * c / den
        } else {
            f64::INFINITY
        }
    }

    /// Bony head radius (mm) at canonical `q` along the identity's ray for `q`.
    pub fn hard(&self, q: [f64; 2]) -> f64 {
        let id = self.id;
        let w = direction(self.warp(q));
        let r_ell = 1.0 / ((w[0] / id.ell[0]).powi(2) + (w[1] / id.ell[1]).powi(2) + (w[2] / id.ell[2]).powi(2)).sqrt();
        let (s, t) = (q[0], q[1]);
        let a = s.abs();
        let k = if s >= 0.0 { 0 } else { 1 };
        let qa = [a, t];
        let mut h = 0.0;
        // Forehead, frontal eminences, temples.
        h += id.forehead_bulge * ellipse(q, [0.0, 70.0], 80.0, 48.0);
        h += 1.5 * ellipse(qa, [26.0, 72.0], 20.0, 18.0);
        h -= id.temple * ellipse(qa, [102.0, 58.0], 40.0, 32.0);
        // Brow ridge and glabella.
        let xb = ((a - 32.0) / 26.0).clamp(-1.0, 1.0);
        let tb = BROW_IN[1] - 1.5 + id.brow_arch * (1.0 - xb * xb);
        h += id.brow_ridge * gauss((t - tb) / 7.0) * smoothstep((a - 2.0) / 10.0) * falloff((a - 50.0) / 18.0);
        h += id.glabella * ellipse(q, [0.0, 42.5], 16.0, 9.0);
        h -= 1.5 * ellipse(q, [0.0, NASION_T], 9.0, 5.0);
        // Orbit and eyeball.
        h -= id.socket * ellipse(qa, EYE_CENTRE, 25.0, 20.0);
        let dx = (a - EYE_CENTRE[0]) / 14.5;
        let dy = (t - EYE_CENTRE[1]) / 12.5;
        let r2 = dx * dx + dy * dy;
        if r2 < 1.0 {
            h += id.eyeball * (1.0 - r2) * (1.0 - r2);
        }
        // Cheekbone and zygomatic arch.
        let cb = [CHEEKBONE[0] + id.zyg_pos[k][0], CHEEKBONE[1] + id.zyg_pos[k][1]];
        h += id.zyg * ellipse(qa, cb, 24.0, 16.0);
        h += 2.0 * ellipse(qa, [96.0, 22.0], 34.0, 11.0);
        // Dental arches and chin.
        h += (4.0 + id.lip_proj) * ellipse(q, [0.0, -30.0], 40.0, 26.0);
        h += 3.5 * ellipse(q, [0.0, -50.0], 36.0, 18.0);
        h += 3.0 * ellipse(qa, [42.0, -66.0], 26.0, 16.0);
        h += id.chin * ellipse(q, [0.0, CHIN_T + id.chin_dy], 27.0 * id.chin_width, 15.0);
        h += id.chin_square * ellipse(qa, [11.0 * id.chin_width, -67.0], 9.0, 10.0);
        smin(r_ell + h, self.r_under(w), 9.0)
    }

    /// Soft-tissue height (mm, along the ray) at canonical `q`: nose, lips, folds, lids, fat.
    pub fn soft(&self, q: [f64; 2]) -> f64 {
        let id = self.id;
        let (s, t) = (q[0], q[1]);
        let a = s.abs();
        let k = if s >= 0.0 { 0 } else { 1 };
        let qa = [a, t];
        let mut h = self.nose(q);

        // Lips: vermilion bulges on either side of the mouth line, fading out at the corners.
        if a < MOUTH_S * 1.02 && (t - MOUTH_ROW).abs() < 20.0 {
            let m = self.mouth_line(s);
            let d = t - m;
            let x = a / (MOUTH_S * 1.02);
            let lat = (1.0 - x * x).max(0.0).powf(0.7);
            // Both lips reach the same depth where they meet, so the closed mouth is sealed.
            let (eu, el) = (id.lip_up * gauss(3.6 / 4.0), id.lip_lo * gauss(1.0));
            let edge = 0.5 * (eu + el);
            if d >= 0.0 {
                h += lat * (id.lip_up * gauss((d - 3.6) / 4.0) + (edge - eu) * gauss(d / 1.8));
                // Vermilion border (white roll) with the Cupid's bow.
                let bow = id.cupid * (gauss((a - 4.5) / 2.5) - 0.6 * gauss(a / 1.8));
                let border = 7.0 + bow - 2.0 * x * x;
                h += 0.5 * lat * gauss((d - border) / 1.3);
            } else {
                h += lat * (id.lip_lo * gauss((-d - 5.0) / 5.0) + (edge - el) * gauss(d / 1.8));
            }
        }
        // Upper lip skin: slight convexity and the philtrum.
        let tm0 = self.mouth_line(0.0);
        h += 0.8 * ellipse(q, [0.0, tm0 + 9.0], 22.0, 8.0);
        if t > tm0 + 4.0 && t < SUBNASALE_T {
            let win = smoothstep((t - tm0 - 4.0) / 3.0) * falloff((t - SUBNASALE_T + 3.0) / 3.0);
            h += id.philtrum * win * (gauss((a - 4.5) / 1.6) - 0.6 * gauss(a / 2.2));
        }
        // Mouth corners (commissures) and the labiomental fold.
        h -= 1.2 * ellipse(qa, [MOUTH_S + 1.0, self.mouth_line(MOUTH_S) - 0.5], 4.5, 3.5);
        h -= 2.0 * gauss((t - (tm0 - 13.5)) / 3.5) * ellipse(q, [0.0, tm0 - 13.5], 18.0, 30.0);
        // Nasolabial fold: a groove from beside the ala to beside the mouth corner.
        {
            let p0 = [19.0, -16.0];
            let p1 = [34.0, -47.0];
            let u = unit2([p1[0] - p0[0], p1[1] - p0[1]]);
            let len = ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2)).sqrt();
            let along = (a - p0[0]) * u[0] + (t - p0[1]) * u[1];
            let across = -(a - p0[0]) * u[1] + (t - p0[1]) * u[0];
            let win = smoothstep(along / 6.0 + 0.5) * falloff((along - len) / 10.0 + 0.2);
            h -= id.nasolabial * win * gauss(across / 2.6);
            // Cheek fullness lateral to the fold.
            h += 0.6 * id.nasolabial * win * gauss((across - 5.0) / 4.0);
        }
        // Cheek fat pads and hollows.
        h += id.cheek_fat * ellipse(qa, [37.0, 2.0], 25.0, 19.0);
        h -= id.buccal * ellipse(qa, [72.0, -22.0], 28.0, 22.0);
        // Tear trough below the eye.
        h -= 1.2 * ellipse(qa, [30.0, 20.0], 12.0, 4.5);
        // Brow fat pad.
        h += 1.5 * ellipse(qa, [34.0, 45.5], 22.0, 5.5);
        // Eyelids: upper lid crease and lower lid (pretarsal) roll.
        let (ci, co) = self.canthi(k);
        if a > ci[0] - 6.0 && a < co[0] + 8.0 && (t - EYE_ROW).abs() < 20.0 {
            let xi = (a - ci[0]) / (co[0] - ci[0]);
            let win = smoothstep((xi + 0.15) / 0.3) * falloff((xi - 0.85) / 0.35);
            let up = self.lid_upper(k, s);
            let lo = self.lid_lower(k, s);
            let chord = 0.5 * (up + lo);
            if t >= chord {
                let tc = up + id.crease_h * (0.35 + 0.65 * (std::f64::consts::PI * xi.clamp(0.0, 1.0)).sin());
                h -= id.crease_d * win * gauss((t - tc) / 1.4);
                // Lid margin thickness.
                h += 0.6 * win * gauss((t - up) / 1.5);
            } else {
                h += 0.7 * win * gauss((t - (lo - 2.2)) / 1.5);
            }
        }
        h
    }

    /// The nose (soft tissue): dorsum ridge, rounded tip, columella, alae, nostrils.
    fn nose(&self, q: [f64; 2]) -> f64 {
        let id = self.id;
        let (s, t) = (q[0], q[1]);
        let a = s.abs();
        if a > 28.0 || !(SUBNASALE_T - 8.0..=NASION_T + 12.0).contains(&t) {
            return 0.0;
        }
        let tn = NASION_T;
        let tt = NOSE_TIP_T + id.nose_rot;
        let ts = SUBNASALE_T;
        let hn = id.nose_bridge;
        let hd = id.nose_tip - 3.0;
        let hh = if t >= tn {
            hn * falloff((t - tn) / 9.0)
        } else if t >= tt {
            let x = (tn - t) / (tn - tt);
            hn + (hd - hn) * x.powf(1.1) + id.nose_hump * (std::f64::consts::PI * x.powf(0.8)).sin().powi(2)
        } else if t >= ts {
            let y = (tt - t) / (tt - ts);
            hd * (1.0 - y * y) * (1.0 + 0.8 * y * y)
        } else {
            0.0
        };
        let w = piecewise(
            &[
                (ts - 4.0, 8.0),
                (ts, 9.5),
                (tt - 3.0, 12.0 * id.nose_round),
                (tt + 4.0, 12.0 * id.nose_round),
                (10.0, 12.5),
                (25.0, 12.0),
                (tn, 11.0),
                (tn + 9.0, 12.0),
            ],
            t,
        );
        // Cross-section: a tent with a rounded ridge, blending smoothly into the cheeks.
        let x = a / w;
        let mut h = if x < 1.0 {
            const R: f64 = 0.6;
            let tent = 1.0 - ((x * x + R * R).sqrt() - R) / ((1.0 + R * R).sqrt() - R);
            hh * tent.max(0.0).powf(1.3)
        } else {
            0.0
        };
        // Tip lobule (slightly bifid domes).
        h += 2.5 * ellipse(q, [0.0, tt + 0.5], 8.5 * id.nose_round, 6.5 * id.nose_round);
        h += 0.6 * ellipse([a, t], [3.0, tt + 0.5], 3.5, 3.5);
        // Alae, with the alar groove above and lateral to them.
        let al = [ALA[0], ALA[1]];
        let dx = (a - al[0]) / (7.5 * id.alar);
        let dy = (t - al[1]) / 5.2;
        let rr = (dx * dx + dy * dy).sqrt();
        h += 4.0 * id.alar * bump(rr * rr);
        h -= 0.9 * gauss((rr - 1.0) / 0.22) * smoothstep((a - al[0] + 2.0) / 5.0) * smoothstep((t - al[1] + 3.0) / 4.0);
        // Nostrils on the underside.
        h -= 2.5 * ellipse([a, t], [5.0, -17.5], 4.0, 2.5);
        h
    }

    /// Identity skin detail (mm) at canonical `q`: a few octaves of smooth value noise.
    pub fn skin(&self, q: [f64; 2]) -> f64 {
        if self.id.noise_amp == 0.0 {
            return 0.0;
        }
        self.id.noise_amp * noise::octaves(self.id.noise_seed, q, &[(22.0, 0.30), (9.0, 0.14), (3.5, 0.06)])
    }

    /// Output point (mm) for canonical position `q` (where the skin is) and ray radius `r`.
    pub fn point(&self, q: [f64; 2], r: f64) -> [f64; 3] {
        let w = direction(self.warp(q));
        let sc = &self.id.scale;
        [
            ORIGIN[0] + sc[0] * r * w[0],
            ORIGIN[1] + sc[1] * r * w[1],
            ORIGIN[2] + sc[2] * r * w[2],
        ]
    }
}
