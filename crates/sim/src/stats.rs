//! Summary statistics of a sample.

/// n, mean, standard deviation (population, as numpy's default), median, quartiles, extremes.
/// Quantiles interpolate linearly between order statistics (numpy's default "linear" method).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Summary {
    /// Sample size.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Median.
    pub median: f64,
    /// 25th percentile.
    pub p25: f64,
    /// 75th percentile.
    pub p75: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

impl Summary {
    /// Summarises `values`; all zeros for an empty sample.
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let mean = sorted.iter().sum::<f64>() / n as f64;
        let var = sorted.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        Self {
            n,
            mean,
            std: var.sqrt(),
            median: quantile(&sorted, 0.5),
            p25: quantile(&sorted, 0.25),
            p75: quantile(&sorted, 0.75),
            min: sorted[0],
            max: sorted[n - 1],
        }
    }
}

/// The `q` quantile of sorted, non-empty `sorted`, by linear interpolation.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_numpy_on_a_small_sample() {
        // numpy: mean 3.5, std 1.707825, median 3.5, percentile 25 -> 2.25, 75 -> 4.75
        let s = Summary::of(&[6.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(s.n, 6);
        assert!((s.mean - 3.5).abs() < 1e-12);
        assert!((s.std - 1.707_825_127_659_933).abs() < 1e-12);
        assert!((s.median - 3.5).abs() < 1e-12);
        assert!((s.p25 - 2.25).abs() < 1e-12);
        assert!((s.p75 - 4.75).abs() < 1e-12);
        assert_eq!((s.min, s.max), (1.0, 6.0));
    }

    #[test]
    fn empty_and_single_samples() {
        assert_eq!(Summary::of(&[]).n, 0);
        let s = Summary::of(&[2.0]);
        assert_eq!(
            (s.mean, s.std, s.median, s.p25, s.p75),
            (2.0, 0.0, 2.0, 2.0, 2.0)
        );
    }
}
