//! Summary statistics of traces. Inputs are in SI units; callers convert to degrees for
//! reports.

/// Arithmetic mean (NaN for an empty slice).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Root-mean-square deviation about a fixed value.
pub fn rmsd_about(x: &[f64], centre: f64) -> f64 {
    (x.iter().map(|v| (v - centre) * (v - centre)).sum::<f64>() / x.len() as f64).sqrt()
}

/// Root-mean-square deviation about the trace's own mean (its standard deviation, 1/n).
pub fn rmsd_about_mean(x: &[f64]) -> f64 {
    rmsd_about(x, mean(x))
}

/// Root-mean-square difference of two equally long traces.
pub fn rms_difference(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    (a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>() / n as f64).sqrt()
}

/// Fraction of samples outside [lo, hi].
pub fn fraction_outside(x: &[f64], lo: f64, hi: f64) -> f64 {
    x.iter().filter(|v| **v < lo || **v > hi).count() as f64 / x.len() as f64
}

/// Fraction of a recorded period of `period_samples` samples spent outside [lo, hi] when only
/// the first `x.len()` were recorded (the run fell): the samples after the fall count as
/// outside, so a run that falls earlier is never "more inside". NaN for an empty period.
pub fn fraction_of_period_outside(x: &[f64], lo: f64, hi: f64, period_samples: usize) -> f64 {
    if period_samples == 0 {
        return f64::NAN;
    }
    let recorded = x.len().min(period_samples);
    let outside = x[..recorded]
        .iter()
        .filter(|v| **v < lo || **v > hi)
        .count();
    (outside + period_samples - recorded) as f64 / period_samples as f64
}

/// Index of the first sample outside [lo, hi].
pub fn first_outside(x: &[f64], lo: f64, hi: f64) -> Option<usize> {
    x.iter().position(|v| *v < lo || *v > hi)
}

/// Largest absolute value (0 for an empty slice).
pub fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// Fraction of samples with |x| at or above `limit` (saturation).
pub fn fraction_at_limit(x: &[f64], limit: f64) -> f64 {
    x.iter().filter(|v| v.abs() >= limit).count() as f64 / x.len() as f64
}

/// Sample standard deviation (n − 1), 0 for fewer than two values.
pub fn sample_sd(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    let m = mean(x);
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
}

/// Index of the item whose `key` is nearest to `want` (0 for an empty slice); the first
/// of equals wins.
pub fn nearest_by<T>(items: &[T], key: impl Fn(&T) -> f64, want: f64) -> usize {
    items
        .iter()
        .enumerate()
        .min_by(|a, b| (key(a.1) - want).abs().total_cmp(&(key(b.1) - want).abs()))
        .map(|(i, _)| i)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_rmsd_is_amplitude_over_root_two() {
        let x: Vec<f64> = (0..10_000)
            .map(|i| 2.0 * (i as f64 * std::f64::consts::TAU / 100.0).sin() + 5.0)
            .collect();
        assert!((rmsd_about_mean(&x) - 2.0 / 2f64.sqrt()).abs() < 1e-9);
        assert!((rmsd_about(&x, 5.0) - 2.0 / 2f64.sqrt()).abs() < 1e-9);
        assert!((fraction_outside(&x, -1e9, 6.0) - 0.333).abs() < 0.01);
    }

    #[test]
    fn fallen_samples_count_as_outside() {
        // 4 of 10 recorded, one of them outside: 1 + 6 fallen = 7 of 10.
        let x = [0.0, 0.5, 2.0, 0.1];
        assert_eq!(fraction_of_period_outside(&x, -1.0, 1.0, 10), 0.7);
        assert_eq!(fraction_of_period_outside(&[], -1.0, 1.0, 10), 1.0);
        assert_eq!(fraction_of_period_outside(&x, -1.0, 1.0, 4), 0.25);
        assert!(fraction_of_period_outside(&x, -1.0, 1.0, 0).is_nan());
    }
}
