//! Small smooth functions shared by the generator: smooth steps, compactly supported bumps and a
//! smooth minimum. Distances are in design millimetres (see [`super::layout`]).

/// `3x² − 2x³` on [0, 1], clamped outside.
#[inline]
pub(crate) fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Smooth decay from 1 at `x ≤ 0` to 0 at `x ≥ 1` (`1 − smoothstep`); slope at most 1.5.
#[inline]
pub(crate) fn falloff(x: f64) -> f64 {
    1.0 - smoothstep(x)
}

/// Compact C² bump of a squared normalised radius: `(1 − ρ²)³` for `ρ² < 1`, else 0.
#[inline]
pub(crate) fn bump(r2: f64) -> f64 {
    if r2 >= 1.0 {
        0.0
    } else {
        let a = 1.0 - r2;
        a * a * a
    }
}

/// Axis-aligned elliptical bump centred at `c` with radii `rx`, `ry` (peak 1).
#[inline]
pub(crate) fn ellipse(q: [f64; 2], c: [f64; 2], rx: f64, ry: f64) -> f64 {
    let dx = (q[0] - c[0]) / rx;
    let dy = (q[1] - c[1]) / ry;
    bump(dx * dx + dy * dy)
}

/// Elliptical bump with a flat top: 1 inside `inner` (fraction of the radii), smooth decay to 0
/// at the ellipse. Used as a blending weight for local warps.
#[inline]
pub(crate) fn plateau(q: [f64; 2], c: [f64; 2], rx: f64, ry: f64, inner: f64) -> f64 {
    let dx = (q[0] - c[0]) / rx;
    let dy = (q[1] - c[1]) / ry;
    let r = (dx * dx + dy * dy).sqrt();
    falloff((r - inner) / (1.0 - inner))
}

/// Oriented elliptical bump: along the unit direction `u` its radius is `r_ahead` on the side `u`
/// points to and `r_behind` on the other; across `u` it is `r_perp` (C¹ at the seam).
#[inline]
pub(crate) fn oriented(q: [f64; 2], c: [f64; 2], u: [f64; 2], r_ahead: f64, r_behind: f64, r_perp: f64) -> f64 {
    let dx = q[0] - c[0];
    let dy = q[1] - c[1];
    let along = dx * u[0] + dy * u[1];
    let across = -dx * u[1] + dy * u[0];
    let a = along / if along >= 0.0 { r_ahead } else { r_behind };
    let b = across / r_perp;
    bump(a * a + b * b)
}

/// `exp(−x²)`.
#[inline]
pub(crate) fn gauss(x: f64) -> f64 {
    (-x * x).exp()
}

/// Smooth minimum of `a` and `b` with blend width `k` (exact minimum far from `a = b`).
#[inline]
pub(crate) fn smin(a: f64, b: f64, k: f64) -> f64 {
    if !b.is_finite() {
        return a;
    }
    0.5 * (a + b - ((a - b) * (a - b) + k * k).sqrt())
}

/// Linear interpolation.
#[inline]
pub(crate) fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Normalised 2-vector (returns `[1, 0]` for a zero vector).
#[inline]
pub(crate) fn unit2(v: [f64; 2]) -> [f64; 2] {
    let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n]
    } else {
        [1.0, 0.0]
    }
}

/// `v` rotated counter-clockwise by `a` radians.
#[inline]
pub(crate) fn rot2(v: [f64; 2], a: f64) -> [f64; 2] {
    let (s, c) = a.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// Piecewise-linear interpolation through knots `(x_k, y_k)` (x strictly increasing), clamped.
pub(crate) fn piecewise(knots: &[(f64, f64)], x: f64) -> f64 {
    if x <= knots[0].0 {
        return knots[0].1;
    }
    for w in knots.windows(2) {
        let (x0, y0) = w[0];
        let (x1, y1) = w[1];
        if x <= x1 {
            return lerp(y0, y1, (x - x0) / (x1 - x0));
        }
    }
    knots[knots.len() - 1].1
}
