//! Deterministic smooth value noise for identity-specific skin detail and wrinkle irregularity.
//!
//! Lattice values come from a 64-bit hash of `(seed, ix, iy)`, so the noise is a pure function of
//! the seed and the position: no state, identical on every thread and platform.

/// SplitMix64 finaliser: a good 64-bit mixing function.
#[inline]
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Lattice value in [−1, 1].
#[inline]
fn lattice(seed: u64, ix: i64, iy: i64) -> f64 {
    let h = mix64(seed ^ mix64((ix as u64).wrapping_mul(0x632B_E59B_D9B4_E019) ^ (iy as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7)));
    (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
}

/// Quintic fade `6x⁵ − 15x⁴ + 10x³` (C² interpolation).
#[inline]
fn fade(x: f64) -> f64 {
    x * x * x * (x * (x * 6.0 - 15.0) + 10.0)
}

/// 2-D value noise with unit lattice spacing, values in about [−1, 1], C² smooth.
pub(crate) fn value2(seed: u64, x: f64, y: f64) -> f64 {
    let fx = x.floor();
    let fy = y.floor();
    let (ix, iy) = (fx as i64, fy as i64);
    let (u, v) = (fade(x - fx), fade(y - fy));
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let ab = a + (b - a) * u;
    let cd = c + (d - c) * u;
    ab + (cd - ab) * v
}

/// Sum of octaves `(wavelength, amplitude)` of value noise at design position `q`.
pub(crate) fn octaves(seed: u64, q: [f64; 2], octaves: &[(f64, f64)]) -> f64 {
    let mut h = 0.0;
    for (k, &(wl, amp)) in octaves.iter().enumerate() {
        let s = mix64(seed.wrapping_add(k as u64 * 0x1000_0000_01B3));
        // A per-octave offset avoids lattice alignment between octaves.
        let off = (s >> 40) as f64 / (1u64 << 24) as f64 * 97.0;
        h += amp * value2(s, q[0] / wl + off, q[1] / wl - off);
    }
    h
}
