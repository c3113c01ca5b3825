//! Summary statistics of an error series, defined exactly as evo defines them.

use serde::{Deserialize, Serialize};

/// Summary statistics of a series of non-negative errors.
///
/// Definitions match evo (`numpy`): `rmse = sqrt(Σe²/n)`, `std` is the
/// population standard deviation (`ddof = 0`), `median` averages the two middle
/// values for even `n`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Number of values.
    pub count: usize,
    /// Root mean square.
    pub rmse: f64,
    /// Arithmetic mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl ErrorStats {
    /// Statistics of `values`; `None` when empty or when a value is not finite.
    pub fn from_values(values: &[f64]) -> Option<Self> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sse: f64 = values.iter().map(|v| v * v).sum();
        let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let mid = sorted.len() / 2;
        let median = if sorted.len() % 2 == 1 {
            sorted[mid]
        } else {
            0.5 * (sorted[mid - 1] + sorted[mid])
        };
        Some(Self {
            count: values.len(),
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: var.sqrt(),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn stats_of_known_series() {
        let s = ErrorStats::from_values(&[3.0, 1.0, 4.0, 2.0]).unwrap();
        assert_eq!(s.count, 4);
        assert_relative_eq!(s.mean, 2.5);
        assert_relative_eq!(s.median, 2.5);
        assert_relative_eq!(s.rmse, (30.0f64 / 4.0).sqrt());
        assert_relative_eq!(s.std, 1.25f64.sqrt());
        assert_eq!((s.min, s.max), (1.0, 4.0));
        assert_eq!(
            ErrorStats::from_values(&[2.0, 9.0, 1.0]).unwrap().median,
            2.0
        );
        assert!(ErrorStats::from_values(&[]).is_none());
        assert!(ErrorStats::from_values(&[1.0, f64::NAN]).is_none());
    }
}
