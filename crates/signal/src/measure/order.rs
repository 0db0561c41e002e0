//! Which conductor is where: the spatial order that names and pairs follow, whatever order the
//! operator tapped them in.

use gallop_geometry::ClipInput;

/// Planes closer than this are one plane (stacked phases), metres: design drawings give
/// offsets to a few centimetres, and side-by-side phases are metres apart.
const SAME_PLANE_M: f64 = 0.5;

/// The conductors in spatial order: nearest plane first (side-by-side phases), and within one
/// plane top down (stacked phases). `plane_offset_m[c]` is conductor `c`'s plane offset from
/// the laser conductor's (+ = farther); without a metric scale every offset is 0 and the
/// order is top down in the image.
pub(super) fn spatial_order(input: &ClipInput, plane_offset_m: &[f64]) -> Vec<usize> {
    let rows = reference_rows_px(input);
    let mut order: Vec<usize> = (0..plane_offset_m.len()).collect();
    order.sort_by(|&a, &b| {
        let (oa, ob) = (plane_offset_m[a], plane_offset_m[b]);
        if (oa - ob).abs() > SAME_PLANE_M {
            return oa.total_cmp(&ob);
        }
        // Image rows grow downwards: the higher conductor has the smaller row. A conductor
        // never seen sorts last, then click order keeps the sort stable.
        match (rows[a], rows[b]) {
            (Some(ra), Some(rb)) => ra.total_cmp(&rb),
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => std::cmp::Ordering::Equal,
        }
    });
    order
}

/// Every pair once, in spatial order: the physically adjacent pairs first (`true`), then the
/// others (`false`) so that the minimum over all pairs is measured too (galloping phases can
/// swing past their neighbour towards the next one).
pub(super) fn pairs_in_order(order: &[usize]) -> Vec<([usize; 2], bool)> {
    let mut pairs: Vec<([usize; 2], bool)> =
        order.windows(2).map(|w| ([w[0], w[1]], true)).collect();
    for gap in 2..order.len() {
        for i in 0..order.len() - gap {
            pairs.push(([order[i], order[i + gap]], false));
        }
    }
    pairs
}

/// Whether `pair` joins neighbours in `order`.
pub(super) fn adjacent(order: &[usize], [a, b]: [usize; 2]) -> bool {
    let pos = |c| order.iter().position(|&x| x == c);
    matches!((pos(a), pos(b)), (Some(i), Some(j)) if i.abs_diff(j) == 1)
}

/// Each conductor's image row at one reference column on its first centreline: the middle of
/// the columns all first centrelines share (or of all their columns when they share none). A
/// conductor whose centreline does not reach that column takes its nearest end's row.
fn reference_rows_px(input: &ClipInput) -> Vec<Option<f64>> {
    let first: Vec<Option<&[[f64; 2]]>> = input
        .centrelines
        .iter()
        .map(|frames| frames.iter().flatten().next().map(|v| v.as_slice()))
        .collect();
    let spans: Vec<[f64; 2]> = first
        .iter()
        .flatten()
        .filter_map(|pts| {
            let lo = pts.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
            (lo <= hi).then_some([lo, hi])
        })
        .collect();
    if spans.is_empty() {
        return vec![None; first.len()];
    }
    let lo = spans.iter().map(|s| s[0]).fold(f64::NEG_INFINITY, f64::max);
    let hi = spans.iter().map(|s| s[1]).fold(f64::INFINITY, f64::min);
    let u_ref = if lo <= hi {
        0.5 * (lo + hi)
    } else {
        let lo = spans.iter().map(|s| s[0]).fold(f64::INFINITY, f64::min);
        let hi = spans.iter().map(|s| s[1]).fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    };
    first
        .iter()
        .map(|pts| pts.and_then(|pts| row_at(pts, u_ref)))
        .collect()
}

/// The row of a polyline at column `u`: interpolated between the two points around it, or
/// the nearest point's row outside its columns.
fn row_at(pts: &[[f64; 2]], u: f64) -> Option<f64> {
    let nearest = pts
        .iter()
        .min_by(|a, b| (a[0] - u).abs().total_cmp(&(b[0] - u).abs()))?;
    let around = pts.windows(2).find(|w| {
        let (a, b) = (w[0][0], w[1][0]);
        a.min(b) <= u && u <= a.max(b) && a != b
    });
    Some(match around {
        Some(w) => {
            let t = (u - w[0][0]) / (w[1][0] - w[0][0]);
            w[0][1] + t * (w[1][1] - w[0][1])
        }
        None => nearest[1],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_camera::Intrinsics;
    use gallop_capture::Sensors;

    fn line(v: f64, u0: f64, u1: f64) -> Vec<Option<Vec<[f64; 2]>>> {
        let pts = (0..=10)
            .map(|k| {
                let u = u0 + (u1 - u0) * k as f64 / 10.0;
                [u, v + 0.001 * (u - 640.0).powi(2) / 10.0]
            })
            .collect();
        vec![None, Some(pts)]
    }

    fn order_of(lines: Vec<Vec<Option<Vec<[f64; 2]>>>>, offsets: &[f64]) -> Vec<usize> {
        let k = Intrinsics::from_sensor(1280, 720, 12.0, 5.86e-3, Default::default());
        let sensors = Sensors::default();
        let input = ClipInput {
            frame_times_s: &[0.0, 0.1],
            centrelines: &lines,
            intrinsics: &k,
            sensors: &sensors,
        };
        spatial_order(&input, offsets)
    }

    #[test]
    fn stacked_phases_go_top_down_whatever_the_click_order() {
        // Tapped middle, top, bottom (the lianyungang case).
        let lines = vec![
            line(350.0, 0.0, 1280.0),
            line(76.0, 0.0, 1280.0),
            line(500.0, 0.0, 900.0),
        ];
        assert_eq!(order_of(lines, &[0.0, 0.0, 0.0]), vec![1, 0, 2]);
    }

    #[test]
    fn side_by_side_phases_go_nearest_first_then_top_down() {
        let lines = vec![
            line(300.0, 0.0, 1280.0),
            line(100.0, 0.0, 1280.0),
            line(200.0, 0.0, 1280.0),
        ];
        assert_eq!(order_of(lines.clone(), &[10.0, 0.0, -10.0]), vec![2, 1, 0]);
        // Two in one plane (within 0.5 m), one nearer.
        assert_eq!(order_of(lines, &[0.2, 0.0, -10.0]), vec![2, 1, 0]);
    }

    #[test]
    fn a_conductor_never_seen_sorts_last() {
        let lines = vec![
            vec![None, None],
            line(300.0, 0.0, 1280.0),
            line(100.0, 0.0, 600.0),
        ];
        assert_eq!(order_of(lines, &[0.0; 3]), vec![2, 1, 0]);
    }

    #[test]
    fn pairs_list_neighbours_first_then_the_rest() {
        let p = pairs_in_order(&[1, 0, 2]);
        assert_eq!(p, vec![([1, 0], true), ([0, 2], true), ([1, 2], false)]);
        assert!(adjacent(&[1, 0, 2], [2, 0]));
        assert!(!adjacent(&[1, 0, 2], [1, 2]));
        assert_eq!(pairs_in_order(&[0]), vec![]);
    }
}
