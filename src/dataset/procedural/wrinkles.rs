//! Expression wrinkles: families of furrows whose depth follows the local compression of the
//! skin, with identity-specific spacing, depth, curvature and irregularity.
//!
//! A wrinkle field is a periodic furrow profile over a line coordinate (parallel lines, or lines
//! radiating from a centre for crow's feet), masked to a region and multiplied by a saturating
//! function of the compression of the expression's in-plane skin motion along the direction
//! across the furrows (`1 − |J n|`, from the Jacobian `J` of the motion). Where the skin does
//! not compress there are no wrinkles, whatever the expression.

use super::kernels::{plateau, smoothstep, unit2};
use super::noise;

/// Geometry of a family of furrows (design mm).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Shape {
    /// Parallel furrows across the unit direction `n` (compression along `n` makes them), bent
    /// by `bend · (across)²`.
    Lines { n: [f64; 2], bend: f64 },
    /// Furrows radiating from `centre` (crow's feet); compression is circumferential. `rho` is
    /// the radius at which the spacing equals the wavelength.
    Radial { centre: [f64; 2], rho: f64 },
}

/// One wrinkle field.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Wrinkle {
    pub shape: Shape,
    /// Region centre and radii (the mask has a flat top).
    pub c: [f64; 2],
    pub rx: f64,
    pub ry: f64,
    /// Furrow spacing and depth (design mm / mm).
    pub wl: f64,
    pub depth: f64,
    pub phase: f64,
    /// How strongly compression deepens the furrows.
    pub gain: f64,
    pub seed: u64,
}

impl Wrinkle {
    /// `[s_min, s_max, t_min, t_max]` of the region.
    pub fn bbox(&self) -> [f64; 4] {
        [self.c[0] - self.rx, self.c[0] + self.rx, self.c[1] - self.ry, self.c[1] + self.ry]
    }

    /// Height change (mm, along the ray) at canonical `q`, where the in-plane motion has the
    /// Jacobian `jac` (`jac[r][c] = ∂q'_r / ∂q_c`).
    pub fn height(&self, q: [f64; 2], jac: [[f64; 2]; 2]) -> f64 {
        let mut mask = plateau(q, self.c, self.rx, self.ry, 0.4);
        if mask <= 0.0 {
            return 0.0;
        }
        let (x, n, along) = match self.shape {
            Shape::Lines { n, bend } => {
                let across = -q[0] * n[1] + q[1] * n[0];
                (q[0] * n[0] + q[1] * n[1] + bend * across * across, n, across)
            }
            Shape::Radial { centre, rho } => {
                let v = [q[0] - centre[0], q[1] - centre[1]];
                let r = (v[0] * v[0] + v[1] * v[1]).sqrt();
                mask *= smoothstep((r - 3.0) / 5.0);
                if mask <= 0.0 {
                    return 0.0;
                }
                let ang = v[1].atan2(v[0].abs());
                (rho * ang, unit2([-v[1], v[0]]), r)
            }
        };
        let jn = [jac[0][0] * n[0] + jac[0][1] * n[1], jac[1][0] * n[0] + jac[1][1] * n[1]];
        let stretch = (jn[0] * jn[0] + jn[1] * jn[1]).sqrt();
        let comp = (1.0 - stretch).max(0.0);
        if comp <= 0.0 {
            return 0.0;
        }
        let sat = 1.0 - (-self.gain * comp / 0.08).exp();
        let x = x + 0.22 * self.wl * noise::value2(self.seed, along / 12.0, 0.5);
        let c = 0.5 * (1.0 + (std::f64::consts::TAU * x / self.wl + self.phase).cos());
        let furrow = c * c * c - 0.3125;
        -self.depth * sat * mask * furrow
    }
}
