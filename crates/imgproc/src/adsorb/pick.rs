//! The foreground pixel nearest to a tap (P_init) and the structures negative taps remove.

use super::{AdsorbConfig, Excluded};
use crate::ridge::LineMeasure;

/// The chosen foreground pixel: window index and polarity.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pick {
    pub(super) k: usize,
    pub(super) pol: usize,
}

/// Foreground, negative-tap removal, components, length filter, nearest pixel within `radius`.
pub(super) fn pick(
    m: &LineMeasure,
    pol: usize,
    tap: [f64; 2],
    excluded: &[Excluded],
    radius: f64,
    cfg: &AdsorbConfig,
) -> Option<Pick> {
    let (w, h) = (m.size[0] as usize, m.size[1] as usize);
    let n = w * h;
    let mut best: Option<(f64, Pick)> = None;
    {
        let mut fg = vec![false; n];
        for (k, f) in fg.iter_mut().enumerate() {
            *f = m.snr[pol][k] >= cfg.foreground_snr;
        }
        for e in excluded {
            remove_structure(m, pol, &mut fg, e, cfg);
        }
        // 8-connected components (a small window: a plain flood fill is enough).
        let mut label = vec![u32::MAX; n];
        let mut next = 0u32;
        let mut stack = Vec::new();
        for start in 0..n {
            if !fg[start] || label[start] != u32::MAX {
                continue;
            }
            let mut members = Vec::new();
            label[start] = next;
            stack.push(start);
            while let Some(k) = stack.pop() {
                members.push(k);
                let (x, y) = ((k % w) as i64, (k / w) as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (xx, yy) = (x + dx, y + dy);
                        if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                            continue;
                        }
                        let kk = (yy as usize) * w + xx as usize;
                        if fg[kk] && label[kk] == u32::MAX {
                            label[kk] = next;
                            stack.push(kk);
                        }
                    }
                }
            }
            next += 1;
            if principal_extent(m, &members) < cfg.min_length_px {
                continue;
            }
            for &k in &members {
                if !is_ridge(m, pol, k) {
                    continue;
                }
                let p = m.pixel(k);
                let d = (p[0] as f64 - tap[0]).hypot(p[1] as f64 - tap[1]);
                // Ties (equidistant pixels) go to the stronger line.
                let key = d - 1e-3 * m.snr[pol][k] as f64;
                if d <= radius && best.is_none_or(|b| key < b.0) {
                    best = Some((key, Pick { k, pol }));
                }
            }
        }
    }
    best.map(|b| b.1)
}

/// Whether window pixel `k` is on the crest of a line: its (uncapped) strength is not below
/// that of its two neighbours across the line. The foreground band of a line is several
/// pixels wide (the bar widths, the blur); its crest is one pixel, on the centre line, and
/// P_init is taken there so that the cross-section starts on the right line, not between it
/// and a neighbour. Lines run across the image (|slope| <= 1.5), so "across" is the column
/// for |slope| <= 1 and the row beyond.
pub(super) fn is_ridge(m: &LineMeasure, pol: usize, k: usize) -> bool {
    let p = m.pixel(k);
    let s = m.strength[pol][k];
    let (du, dv) = if m.slope[pol][k].abs() <= 1.0 {
        (0, 1)
    } else {
        (1, 0)
    };
    let side = |sign: i64| {
        m.index(p[0] + sign * du, p[1] + sign * dv)
            .map_or(0.0, |j| m.strength[pol][j])
    };
    s >= side(-1) && s >= side(1)
}

/// Length of a component along its principal axis, px.
pub(super) fn principal_extent(m: &LineMeasure, members: &[usize]) -> f64 {
    if members.len() < 2 {
        return members.len() as f64;
    }
    let pts: Vec<[f64; 2]> = members
        .iter()
        .map(|&k| {
            let p = m.pixel(k);
            [p[0] as f64, p[1] as f64]
        })
        .collect();
    let (dir, mean) = pca(&pts, None);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        let s = (p[0] - mean[0]) * dir[0] + (p[1] - mean[1]) * dir[1];
        lo = lo.min(s);
        hi = hi.max(s);
    }
    hi - lo + 1.0
}

/// Principal direction (unit, `du >= 0`) and mean of weighted points.
pub(super) fn pca(pts: &[[f64; 2]], weights: Option<&[f64]>) -> ([f64; 2], [f64; 2]) {
    let mut sw = 0.0;
    let (mut mu, mut mv) = (0.0, 0.0);
    for (i, p) in pts.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        sw += w;
        mu += w * p[0];
        mv += w * p[1];
    }
    if sw <= 0.0 {
        return ([1.0, 0.0], [0.0, 0.0]);
    }
    mu /= sw;
    mv /= sw;
    let (mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0);
    for (i, p) in pts.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        let (a, b) = (p[0] - mu, p[1] - mv);
        suu += w * a * a;
        svv += w * b * b;
        suv += w * a * b;
    }
    let theta = 0.5 * (2.0 * suv).atan2(suu - svv);
    let mut d = [theta.cos(), theta.sin()];
    if d[0] < 0.0 {
        d = [-d[0], -d[1]];
    }
    (d, [mu, mv])
}

/// Removes from `fg` the straight structure through `centre` along unit `tangent` (marked by
/// a negative tap, or set aside as too wide): the foreground pixels within a strip along it
/// whose own direction agrees with it, so a line crossing it (the conductor under a branch)
/// keeps its pixels.
pub(super) fn remove_structure(
    m: &LineMeasure,
    pol: usize,
    fg: &mut [bool],
    e: &Excluded,
    cfg: &AdsorbConfig,
) {
    let (centre, tangent) = (e.centre, e.tangent);
    let nrm = [-tangent[1], tangent[0]];
    let a0 = tangent[1].atan2(tangent[0]);
    let max_angle = cfg.negative_angle_deg.to_radians();
    for (k, f) in fg.iter_mut().enumerate() {
        if !*f {
            continue;
        }
        let p = m.pixel(k);
        let (du, dv) = (p[0] as f64 - centre[0], p[1] as f64 - centre[1]);
        let across = (du * nrm[0] + dv * nrm[1]).abs();
        let mut da = ((m.slope[pol][k] as f64).atan() - a0).abs() % std::f64::consts::PI;
        if da > std::f64::consts::FRAC_PI_2 {
            da = std::f64::consts::PI - da;
        }
        let near = du.hypot(dv) <= 2.0;
        if near || (across <= e.half_width_px && da <= max_angle) {
            *f = false;
        }
    }
}
