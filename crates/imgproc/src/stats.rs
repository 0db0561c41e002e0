//! Robust statistics: the median and MAD-based spreads that every stage uses to stay unmoved
//! by outliers (snow flakes on a profile, a mask burr in a fit, a bad frame in a series).

/// 1.4826 x the median absolute deviation from the median: the standard deviation of Gaussian
/// data, unmoved by up to half the samples being outliers. Zero for fewer than two samples.
pub fn robust_sigma(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    let mut s: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if s.len() < 2 {
        return 0.0;
    }
    let med = median_in_place(&mut s);
    for v in s.iter_mut() {
        *v = (*v - med).abs();
    }
    1.4826 * median_in_place(&mut s)
}

/// Median of a slice (reorders it). NaN-free input expected; 0 for an empty slice.
pub fn median_in_place(x: &mut [f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let n = x.len();
    let mid = n / 2;
    x.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let hi = x[mid];
    if n % 2 == 1 {
        hi
    } else {
        let lo = x[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

/// 1.4826 x MAD of a sample (the Gaussian sigma of its bulk).
pub fn robust_spread(x: &[f32]) -> f32 {
    if x.len() < 2 {
        return 0.0;
    }
    let mut s: Vec<f32> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if s.len() < 2 {
        return 0.0;
    }
    let mid = s.len() / 2;
    s.select_nth_unstable_by(mid, f32::total_cmp);
    let med = s[mid];
    for v in s.iter_mut() {
        *v = (*v - med).abs();
    }
    s.select_nth_unstable_by(mid, f32::total_cmp);
    1.4826 * s[mid]
}

/// The upper median of a slice (the element at `len / 2` in sorted order, no averaging of
/// the two middle ones: cheaper, and what the thin-line profiles use); reorders it. `None` for
/// an empty slice.
pub fn upper_median(x: &mut [f64]) -> Option<f64> {
    let mid = x.len() / 2;
    (!x.is_empty()).then(|| *x.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// [`upper_median`] of `f32` samples.
pub fn upper_median_f32(x: &mut [f32]) -> Option<f32> {
    let mid = x.len() / 2;
    (!x.is_empty()).then(|| *x.select_nth_unstable_by(mid, f32::total_cmp).1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robust_sigma_of_gaussianish_data() {
        let x: Vec<f64> = (0..1001).map(|i| (i as f64 - 500.0) / 500.0).collect();
        // Uniform on [-1, 1]: MAD = 0.5, so 1.4826 x 0.5.
        assert!((robust_sigma(&x) - 0.7413).abs() < 0.01);
        let mut y = vec![3.0, 1.0, 2.0, 4.0];
        assert_eq!(median_in_place(&mut y), 2.5);
    }
}
