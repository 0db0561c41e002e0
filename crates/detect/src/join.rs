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
/// first, until no pair fits.
pub(crate) fn join_pieces(traced: &mut Vec<Traced>, width_px: f64) {
    loop {
        let mut best: Option<(usize, usize, f64)> = None;
        for a in 0..traced.len() {
            for b in 0..traced.len() {
                if a == b {
                    continue;
                }
                if let Some(rms) = fits(&traced[a], &traced[b], width_px) {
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
        let a = if b < a { a - 1 } else { a };
        let left = &mut traced[a];
        let end = left.line.last().map_or(f64::NEG_INFINITY, |p| p[0]);
        if right.look != left.look {
            left.looks.push((end, right.look));
        }
        left.line
            .extend(right.line.into_iter().filter(|p| p[0] > end));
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
    // The same sub-line of a bundle, and a like width.
    if (a.centre_shift_px - b.centre_shift_px).abs() > 2.0 {
        return None;
    }
    let (wa, wb) = (a.look.width_px.max(1.0), b.look.width_px.max(1.0));
    if wa.max(wb) > 2.0 * wa.min(wb) {
        return None;
    }
    let pts: Vec<[f64; 2]> = a
        .line
        .iter()
        .copied()
        .chain(b.line.iter().copied().filter(|p| p[0] > a_end))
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
    let near_a = rms(&mut a.line.iter().rev().take(NEAR_GAP_POINTS));
    let near_b = rms(&mut b.line.iter().filter(|p| p[0] > a_end).take(NEAR_GAP_POINTS));
    (all <= MAX_RMS_PX && near_a <= MAX_RMS_PX && near_b <= MAX_RMS_PX).then_some(all)
}
