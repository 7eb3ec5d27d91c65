//! What a model expects its rigs' errors to be: per expression, the held-out error over the
//! training identities (mean and 95th percentile of the per-identity errors), measured at
//! training by leaving identities out ([`crate::model::regression`], [`crate::eval::validate`]).

/// Held-out error of one expression over the identities scored.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ExpectedError {
    /// Mean over identities of the per-identity mean vertex distance (mm).
    pub position_mean_mm: f64,
    /// 95th percentile over identities of the same (mm).
    pub position_p95_mm: f64,
    /// Mean over identities of the per-identity mean normal angle (degrees).
    pub normal_mean_deg: f64,
    /// 95th percentile over identities of the same (degrees).
    pub normal_p95_deg: f64,
    /// Identities scored.
    pub identities: usize,
}

impl ExpectedError {
    /// From per-identity `(position mm, normal degrees)` errors.
    pub fn from_errors(errors: &[(f64, f64)]) -> ExpectedError {
        let n = errors.len();
        if n == 0 {
            return ExpectedError::default();
        }
        let pos: Vec<f64> = errors.iter().map(|e| e.0).collect();
        let nrm: Vec<f64> = errors.iter().map(|e| e.1).collect();
        ExpectedError {
            position_mean_mm: pos.iter().sum::<f64>() / n as f64,
            position_p95_mm: percentile(&pos, 0.95),
            normal_mean_deg: nrm.iter().sum::<f64>() / n as f64,
            normal_p95_deg: percentile(&nrm, 0.95),
            identities: n,
        }
    }
}

/// The `q` quantile of `x` (linear interpolation between order statistics); 0 for no values.
pub fn percentile(x: &[f64], q: f64) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let mut s = x.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let pos = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    s[lo] + (s[hi] - s[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_between_order_statistics() {
        let x: Vec<f64> = (0..=100).map(|i| i as f64).collect();
        assert!((percentile(&x, 0.95) - 95.0).abs() < 1e-12);
        assert_eq!(percentile(&[3.0], 0.95), 3.0);
        let e = ExpectedError::from_errors(&[(1.0, 2.0), (3.0, 4.0)]);
        assert_eq!(e.position_mean_mm, 2.0);
        assert!((e.position_p95_mm - 2.9).abs() < 1e-12);
        assert_eq!(e.identities, 2);
    }
}
