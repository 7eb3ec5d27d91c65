//! Local corrections confined to where the face moves (an addition to the paper's §6.3).
//!
//! The local steps re-express every patch in a low-dimensional basis fitted to the dense
//! constraints. A patch that holds a moving part (a lid, the jaw line) and a still part (the
//! brow, the forehead) cannot follow both exactly, so the fit leaves small spurious motions —
//! hundredths of a millimetre, but tilted surface — on skin the expression does not move.
//! Measured on held-out faces: in the half of the vertices that barely move, global-local's
//! normal error was 14× that of the coarse motion `t + e^k − e^n` on the procedural faces and
//! 1.8× on the ICT-based data, while in the moving half it was the best of every method.
//!
//! So the final reconstruction blends the patches over the coarse shape `c`: the patches get
//! the weight `w = smoothstep(‖e^k − e^n‖ / m₀)` of the global model's predicted motion (`m₀`
//! in model mm, [`DEFAULT_MOTION_FADE_MM`]), the coarse shape the rest
//! ([`crate::synth::reconstruct::Backdrop`]). Where the global model predicts no motion the
//! coarse shape is the target's own neutral (exactly so, for a vertex that no training
//! expression moves). The blend is made on edge vectors (the gradient-domain reconstruction),
//! not on positions: blending positions, `∇w (x_local − c)` folded triangles where a large
//! local correction met still skin (an inner eye corner in a blink, 4 flipped triangles over
//! 138 shapes); blending edge vectors it tilts nothing.

/// Default `m₀` (model mm): below about this much predicted motion the local correction fades
/// out. Chosen by held-out error (`docs/results.md`): 0.25–2 mm are within 1% of each other on
/// the procedural and the ICT-based data, 1 mm the best on both.
pub const DEFAULT_MOTION_FADE_MM: f64 = 1.0;

/// The weight of the local result per vertex, `smoothstep(‖global_e − global_n‖ / m0)`:
/// `global_e`, `global_n` the posed global model in the expression and at the neutral (`#V`
/// points each, model mm). `m0 ≤ 0` (or not finite): 1 everywhere (no fade).
pub fn motion_weights(global_e: &[[f64; 3]], global_n: &[[f64; 3]], m0: f64) -> Vec<f64> {
    if !(m0.is_finite() && m0 > 0.0) {
        return vec![1.0; global_e.len()];
    }
    global_e
        .iter()
        .zip(global_n)
        .map(|(k, n)| smoothstep(((k[0] - n[0]).powi(2) + (k[1] - n[1]).powi(2) + (k[2] - n[2]).powi(2)).sqrt() / m0))
        .collect()
}

/// `3s² − 2s³` on `s` clamped to [0, 1].
pub(crate) fn smoothstep(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weight_is_zero_without_motion_one_beyond_m0_and_monotone_between() {
        let n = vec![[0.0; 3]; 3];
        let k = vec![[0.0; 3], [0.0, 0.25, 0.0], [0.0, 0.0, 2.0]];
        let w = motion_weights(&k, &n, 0.5);
        assert_eq!(w[0], 0.0);
        assert!((w[1] - 0.5).abs() < 1e-12, "smoothstep(0.5) = 0.5, got {}", w[1]);
        assert_eq!(w[2], 1.0);
        assert_eq!(motion_weights(&k, &n, 0.0), vec![1.0; 3]);
        let mut last = -1.0;
        for i in 0..=40 {
            let w = motion_weights(&[[i as f64 * 0.025, 0.0, 0.0]], &[[0.0; 3]], 0.5)[0];
            assert!(w >= last && (0.0..=1.0).contains(&w));
            last = w;
        }
        assert_eq!(last, 1.0);
    }
}
