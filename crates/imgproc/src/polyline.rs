//! Polylines in the image, `[u, v]` points: the distance of a point from one, the row of one
//! ordered by column, and whether two are the same line. The detector (its taps, its
//! duplicates), the simulated operator and the detection score all measure lines this way.

/// Distance from `p` to a polyline (its segments), px; infinite for an empty one.
pub fn distance_to_polyline(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    match line.len() {
        0 => f64::INFINITY,
        1 => (p[0] - line[0][0]).hypot(p[1] - line[0][1]),
        _ => line
            .windows(2)
            .map(|s| {
                let (a, b) = (s[0], s[1]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let l2 = dx * dx + dy * dy;
                let t = if l2 > 0.0 {
                    (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
            })
            .fold(f64::INFINITY, f64::min),
    }
}

/// Row of polyline `line` (ordered by u) at column `u`, interpolated; `None` outside it.
pub fn v_at(line: &[[f64; 2]], u: f64) -> Option<f64> {
    let i = line.partition_point(|p| p[0] < u);
    if i == 0 {
        return (line.first()?[0] == u).then(|| line[0][1]);
    }
    let (a, b) = (line[i - 1], *line.get(i)?);
    let t = if b[0] > a[0] {
        (u - a[0]) / (b[0] - a[0])
    } else {
        0.0
    };
    Some(a[1] + t * (b[1] - a[1]))
}

/// Whether two polylines (ordered by u) are one line: over their common columns (at least 30
/// of them), the rows differ by at most `tol_px` at four in five columns.
pub fn same_line(a: &[[f64; 2]], b: &[[f64; 2]], tol_px: f64) -> bool {
    let (Some(a0), Some(a1), Some(b0), Some(b1)) = (a.first(), a.last(), b.first(), b.last())
    else {
        return false;
    };
    let (lo, hi) = (a0[0].max(b0[0]), a1[0].min(b1[0]));
    if hi - lo < 30.0 {
        return false;
    }
    let (mut near, mut n) = (0usize, 0usize);
    let mut u = lo;
    while u <= hi {
        if let (Some(va), Some(vb)) = (v_at(a, u), v_at(b, u)) {
            n += 1;
            if (va - vb).abs() <= tol_px {
                near += 1;
            }
        }
        u += 4.0;
    }
    n > 0 && near * 5 >= n * 4
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_segments_and_ends() {
        let line = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        assert!((distance_to_polyline([5.0, 3.0], &line) - 3.0).abs() < 1e-12);
        assert!((distance_to_polyline([13.0, 5.0], &line) - 3.0).abs() < 1e-12);
        assert!((distance_to_polyline([-3.0, -4.0], &line) - 5.0).abs() < 1e-12);
        assert!(distance_to_polyline([0.0, 0.0], &[]).is_infinite());
    }

    #[test]
    fn rows_and_same_line() {
        let a: Vec<[f64; 2]> = (0..100).map(|u| [u as f64, 0.5 * u as f64]).collect();
        assert_eq!(v_at(&a, 10.5), Some(5.25));
        assert_eq!(v_at(&a, 120.0), None);
        let b: Vec<[f64; 2]> = a.iter().map(|p| [p[0], p[1] + 2.0]).collect();
        let c: Vec<[f64; 2]> = a.iter().map(|p| [p[0], p[1] + 9.0]).collect();
        assert!(same_line(&a, &b, 3.0));
        assert!(!same_line(&a, &c, 3.0));
    }
}
