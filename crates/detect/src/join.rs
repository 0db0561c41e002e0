//! Pieces of one line traced apart, joined.
//!
//! The follower stops where a line disappears for a while: behind a crown of branches, under
//! a clamp and its dropper, in a squall of flakes, or where a lit wire turns from bright on the
//! sky to dark on it. Every seed column starts its own trace, so the line comes out in pieces,
//! each too short to pass for a conductor. Two pieces are one line when the second begins
//! where the first ends (within a third of the frame) and one smooth curve (a quartic: a sag
//! and a galloping loop or two, rigid enough not to bend from one line onto another across the
//! gap) runs through both to a pixel.

use crate::Traced;
use gallop_imgproc::curve::CurveModel;

/// The gap between two pieces, at most, as a share of the width.
const MAX_GAP_FRAC: f64 = 0.35;

/// Pieces may overlap by this much (the follower overshoots a little where it loses a line).
const MAX_OVERLAP_PX: f64 = 12.0;

/// RMS residual of the joined quartic, at most, over all points and near the gap, px.
const MAX_RMS_PX: f64 = 1.0;

/// Points of each piece next to the gap whose residual is checked on its own.
const NEAR_GAP_POINTS: usize = 40;

/// Joins the pieces of `traced` that are one line (see the module doc), the best-fitting pair
/// first, until no pair fits. Each pair is fitted once: after a join only the pairs of the
/// joined piece are fitted again (a frame full of crowns holds a hundred pieces).
pub(crate) fn join_pieces(traced: &mut Vec<Traced>, width_px: f64) {
    let n = traced.len();
    // fit[a][b]: the fit of piece a with piece b on its right.
    let mut fit: Vec<Vec<Option<f64>>> = (0..n)
        .map(|a| {
            (0..n)
                .map(|b| {
                    (a != b)
                        .then(|| fits(&traced[a], &traced[b], width_px))
                        .flatten()
                })
                .collect()
        })
        .collect();
    loop {
        let mut best: Option<(usize, usize, f64)> = None;
        for (a, row) in fit.iter().enumerate() {
            for (b, f) in row.iter().enumerate() {
                if let Some(rms) = *f {
                    if best.is_none_or(|x| rms < x.2) {
                        best = Some((a, b, rms));
                    }
                }
            }
        }
        let Some((a, b, _)) = best else {
            return;
        };
        let right = traced.remove(b);
        fit.remove(b);
        fit.iter_mut().for_each(|row| {
            row.remove(b);
        });
        let a = if b < a { a - 1 } else { a };
        let left = &mut traced[a];
        let (kept, rest) = trimmed(&left.line, &right.line);
        let end = kept.last().map_or(f64::NEG_INFINITY, |p| p[0]);
        let rest: Vec<[f64; 2]> = rest.iter().copied().filter(|p| p[0] > end).collect();
        left.line.truncate(kept.len());
        if right.look != left.look {
            left.looks.push((end, right.look));
        }
        left.line.extend(rest);
        for k in 0..traced.len() {
            if k != a {
                fit[a][k] = fits(&traced[a], &traced[k], width_px);
                fit[k][a] = fits(&traced[k], &traced[a], width_px);
            }
        }
    }
}

/// Rows of the two pieces' ends, each carried straight to the middle of the gap, differ by
/// at most this, px, plus `MAX_BEND_SHARE` of the gap: a sag and a loop bend a line by
/// less over the gap; a quartic is fitted only to pairs that pass.
const MAX_END_MISS_PX: f64 = 6.0;
const MAX_BEND_SHARE: f64 = 0.15;

/// The slope of a piece's last (or first) few points.
fn end_slope(pts: &[[f64; 2]]) -> f64 {
    match (pts.first(), pts.last()) {
        (Some(p), Some(q)) if q[0] - p[0] >= 1.0 => (q[1] - p[1]) / (q[0] - p[0]),
        _ => 0.0,
    }
}

/// The RMS residual of one quartic through piece `a` and piece `b` on its right, when they
/// are one line.
fn fits(a: &Traced, b: &Traced, width_px: f64) -> Option<f64> {
    let (a_end, b_start) = (a.line.last()?[0], b.line.first()?[0]);
    let gap = b_start - a_end;
    if gap < -MAX_OVERLAP_PX || gap > MAX_GAP_FRAC * width_px {
        return None;
    }
    let (a_line, b_line) = trimmed(&a.line, &b.line);
    let (a_last, b_first) = (a_line.last()?, b_line.first()?);
    let a_end = a_last[0];
    let gap = b_first[0] - a_end;
    let sa = end_slope(&a_line[a_line.len().saturating_sub(NEAR_GAP_POINTS)..]);
    let sb = end_slope(&b_line[..b_line.len().min(NEAR_GAP_POINTS)]);
    let half = 0.5 * gap;
    let miss = (a_last[1] + sa * half) - (b_first[1] - sb * half);
    if miss.abs() > MAX_END_MISS_PX + MAX_BEND_SHARE * gap.abs() {
        return None;
    }
    // The same sub-line of a bundle, and a like width.
    if (a.centre_shift_px - b.centre_shift_px).abs() > 2.0 {
        return None;
    }
    let (wa, wb) = (a.look.width_px.max(1.0), b.look.width_px.max(1.0));
    if wa.max(wb) > 2.0 * wa.min(wb) {
        return None;
    }
    let pts: Vec<[f64; 2]> = a_line
        .iter()
        .copied()
        .chain(b_line.iter().copied().filter(|p| p[0] > a_end))
        .collect();
    if pts.len() < 2 * NEAR_GAP_POINTS {
        return None;
    }
    let u: Vec<f64> = pts.iter().map(|p| p[0]).collect();
    let v: Vec<f64> = pts.iter().map(|p| p[1]).collect();
    let wts = vec![1.0; u.len()];
    let curve = CurveModel::Polynomial { order: 4 }.fit(&u, &v, &wts, [u[0], u[u.len() - 1]])?;
    let res = |p: &[f64; 2]| (p[1] - curve.eval(p[0])).powi(2);
    let rms = |it: &mut dyn Iterator<Item = &[f64; 2]>| {
        let (s, n) = it.fold((0.0, 0usize), |(s, n), p| (s + res(p), n + 1));
        (s / n.max(1) as f64).sqrt()
    };
    let all = rms(&mut pts.iter());
    let near_a = rms(&mut a_line.iter().rev().take(NEAR_GAP_POINTS));
    let near_b = rms(&mut b_line.iter().filter(|p| p[0] > a_end).take(NEAR_GAP_POINTS));
    (all <= MAX_RMS_PX && near_a <= MAX_RMS_PX && near_b <= MAX_RMS_PX).then_some(all)
}

/// Columns at the end of a piece next to a gap where it may have drifted: where the
/// follower loses a line (into a crown, under a clamp) it drifts for some dozens of columns
/// onto what hides it before it gives up.
const DRIFT_PX: f64 = 100.0;

/// The piece's own curve before the end (a quadratic over this many columns before the
/// drift zone) tells where it drifted: its first point off that curve by more than
/// `MAX_RMS_PX`.
const OWN_CURVE_PX: f64 = 200.0;

/// How many of `line`'s points (ordered away from the gap's side: the first ones are the
/// farthest) are on its own curve, up to the end that drifted.
fn undrifted(line: &[[f64; 2]], towards_gap: f64) -> usize {
    let Some(end) = line.last().map(|p| p[0]) else {
        return 0;
    };
    let tail = line
        .iter()
        .position(|p| (end - p[0]) * towards_gap <= DRIFT_PX)
        .unwrap_or(line.len());
    let body: Vec<[f64; 2]> = line[..tail]
        .iter()
        .copied()
        .filter(|p| (end - p[0]) * towards_gap <= DRIFT_PX + OWN_CURVE_PX)
        .collect();
    if body.len() < NEAR_GAP_POINTS {
        return line.len();
    }
    let u: Vec<f64> = body.iter().map(|p| p[0]).collect();
    let v: Vec<f64> = body.iter().map(|p| p[1]).collect();
    let wts = vec![1.0; u.len()];
    let range = [u[0].min(end), u[u.len() - 1].max(end)];
    let Some(curve) = CurveModel::Polynomial { order: 2 }.fit(&u, &v, &wts, range) else {
        return line.len();
    };
    line[tail..]
        .iter()
        .position(|p| (p[1] - curve.eval(p[0])).abs() > MAX_RMS_PX)
        .map_or(line.len(), |k| tail + k)
}

/// Piece `a` and piece `b` on its right, each without the end next to the gap where it
/// drifted off its own curve.
fn trimmed<'a>(a: &'a [[f64; 2]], b: &'a [[f64; 2]]) -> (&'a [[f64; 2]], &'a [[f64; 2]]) {
    let a_keep = undrifted(a, 1.0);
    let rev: Vec<[f64; 2]> = b.iter().rev().copied().collect();
    let b_keep = undrifted(&rev, -1.0);
    (&a[..a_keep], &b[b.len() - b_keep..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_end_that_drifted_off_its_line_is_left_out() {
        // On row 200 to column 420, then drifting down 1 px per 15 columns to 480 (the
        // follower sliding onto a branch before it gives up).
        let a: Vec<[f64; 2]> = (0..=480)
            .map(|u| {
                let u = u as f64;
                [u, 200.0 + ((u - 420.0).max(0.0) / 15.0)]
            })
            .collect();
        let b: Vec<[f64; 2]> = (800..1280).map(|u| [u as f64, 200.0]).collect();
        let (ka, kb) = trimmed(&a, &b);
        let end = ka[ka.len() - 1][0];
        assert!((420.0..=436.0).contains(&end), "kept up to {end}");
        assert_eq!(kb.len(), b.len());
    }
}
