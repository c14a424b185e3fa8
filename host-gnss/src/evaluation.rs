//! Error statistics of the paper: 50th and 95th percentiles and their mean, the score.

/// The `p`-th percentile (0..=100) of `values`, linearly interpolated between order
/// statistics (NumPy's default); `None` for no values.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let rank = (p.clamp(0.0, 100.0) / 100.0) * (v.len() - 1) as f64;
    let lo = rank.floor() as usize;
    let hi = rank.ceil() as usize;
    let (a, b) = (v[lo], v[hi.min(v.len() - 1)]);
    Some(a + (b - a) * (rank - lo as f64))
}

/// p50, p95 and score = mean(p50, p95) of a set of errors (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Number of errors.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// (p50 + p95) / 2.
    pub score: f64,
}

/// The statistics of `errors`; `None` when there are none.
pub fn error_stats(errors: &[f64]) -> Option<ErrorStats> {
    let p50 = percentile(errors, 50.0)?;
    let p95 = percentile(errors, 95.0)?;
    Some(ErrorStats { count: errors.len(), p50, p95, score: (p50 + p95) / 2.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_like_numpy() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        // numpy.percentile(range(1, 11), [50, 95]) = [5.5, 9.55]
        assert_eq!(percentile(&v, 50.0), Some(5.5));
        assert!((percentile(&v, 95.0).unwrap() - 9.55).abs() < 1e-12);
        assert_eq!(percentile(&[3.0], 95.0), Some(3.0));
        assert_eq!(percentile(&[], 50.0), None);
        let s = error_stats(&[4.0, 1.0, 2.0, 3.0]).unwrap();
        assert_eq!((s.count, s.p50), (4, 2.5));
        assert!((s.score - (2.5 + 3.85) / 2.0).abs() < 1e-12);
    }
}
