//! Centreline scores: polylines ordered by u, and the mean perpendicular distance of a truth
//! centreline from a fitted one.

/// Linear interpolation of a polyline ordered by u at column `u`; `None` outside its range.
pub fn v_at(line: &[[f64; 2]], u: f64) -> Option<f64> {
    let n = line.len();
    if n < 2 || u < line[0][0] || u > line[n - 1][0] {
        return None;
    }
    let k = line.partition_point(|p| p[0] < u).clamp(1, n - 1);
    let (a, b) = (line[k - 1], line[k]);
    let du = b[0] - a[0];
    Some(if du > 1e-12 {
        a[1] + (u - a[0]) / du * (b[1] - a[1])
    } else {
        0.5 * (a[1] + b[1])
    })
}

/// A polyline sorted by u (truth centrelines are ordered by span station, which is u order
/// unless the camera looks almost along the span).
pub fn sorted_by_u(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut v = points.to_vec();
    v.sort_by(|a, b| a[0].total_cmp(&b[0]));
    v
}

/// Mean perpendicular distance (px) from the truth centreline points to the fitted
/// centreline (ordered by u, linearly interpolated), over the truth points within the fitted
/// u range; `None` when they do not overlap.
///
/// This is the one definition for `gallop eval` and the segment tests and examples, which had
/// two: the evaluation's (the segment of the fitted line around each truth point found by
/// binary search, [`v_at`]) is kept, and the truth points are taken in u order, as the segment
/// crate's copy took them (it sorted them), so the sum runs in the same order for both kinds
/// of callers. The evaluation passes truth already sorted by u ([`sorted_by_u`]), which this
/// leaves as it is; both copies picked the same segment of a fitted line ordered by u.
pub fn centreline_distance_px(fitted: &[[f64; 2]], truth: &[[f64; 2]]) -> Option<f64> {
    if fitted.len() < 2 {
        return None;
    }
    let sorted;
    let truth = if truth.is_sorted_by(|a, b| a[0].total_cmp(&b[0]).is_le()) {
        truth
    } else {
        sorted = sorted_by_u(truth);
        &sorted
    };
    let mut sum = 0.0;
    let mut n = 0usize;
    for p in truth {
        let Some(v) = v_at(fitted, p[0]) else {
            continue;
        };
        let k = fitted
            .partition_point(|q| q[0] < p[0])
            .clamp(1, fitted.len() - 1);
        let (a, b) = (fitted[k - 1], fitted[k]);
        let slope = (b[1] - a[1]) / (b[0] - a[0]).max(1e-12);
        sum += (p[1] - v).abs() / (1.0 + slope * slope).sqrt();
        n += 1;
    }
    (n > 0).then(|| sum / n as f64)
}
