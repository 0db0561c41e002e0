//! The mask of a tracked conductor, painted along its curve with its width.

use super::*;

/// The mask: the pixels whose centre lies within max(width / 2, 0.5) px of the centreline
/// (the simulator's label rule: a line thinner than a pixel still gets a one-pixel trace), in
/// the supported columns and across gaps of at most `bridge` columns. Only those pixels are
/// written, and across the far gaps the init trace resumed past (`bridges.across`) when the
/// support reaches both ends of one. Where the support ends within `bridge` columns of a side of the image, or with
/// the line within its own width (at least 4 px) of the top or bottom border and leaving the
/// image within `4 bridge` columns, the mask goes on along the centreline to the border: a
/// conductor cut by the border has too little of its cross-section and flanks in the frame
/// for the bar response, so the columns before it leaves would otherwise be missed (at close
/// range, a 7 px conductor leaving over the top at a slope of 0.17 is 40 columns of pixels).
pub(super) fn paint(
    w: u32,
    h: u32,
    curve: &Curve,
    cols: &[(u32, f64)],
    bridges: Bridges,
    subs: SubRows,
) -> GrayImage {
    let bridge = bridges.gap_cols;
    let SubRows {
        offsets,
        scale,
        width_at,
    } = subs;
    let mut mask = GrayImage::new(w, h);
    let buf: &mut [u8] = &mut mask;
    // The rows of each (sub-)line in column `u` (unclipped) for a centreline through `centre`
    // there with slope `s`.
    let rows_at = |u: u32, centre: f64, s: f64, out: &mut Vec<(i64, i64)>| {
        out.clear();
        let half_perp = (0.5 * width_at(u as f64)).max(0.5);
        let half = half_perp * (1.0 + s * s).sqrt();
        let k = scale(u as f64);
        for &o in offsets {
            let c = centre + o * k;
            out.push(((c - half).ceil() as i64, (c + half).floor() as i64));
        }
    };
    let rows = |u: u32, out: &mut Vec<(i64, i64)>| {
        rows_at(u, curve.eval(u as f64), curve.slope(u as f64), out)
    };
    let mut scratch = Vec::with_capacity(offsets.len());
    let mut draw_rows = |u: u32, scratch: &[(i64, i64)]| {
        for &(lo, hi) in scratch {
            for v in lo.max(0)..=hi.min(h as i64 - 1) {
                buf[(v as usize) * w as usize + u as usize] = 255;
            }
        }
    };
    let mut prev: Option<u32> = None;
    for &(u, _) in cols {
        if let Some(p) = prev {
            if u > p + 1 && (u - p - 1 <= bridge || bridges.spans(p, u)) {
                for g in p + 1..u {
                    rows(g, &mut scratch);
                    draw_rows(g, &scratch);
                }
            }
        }
        rows(u, &mut scratch);
        draw_rows(u, &scratch);
        prev = Some(u);
    }
    let (Some(first), Some(last)) = (cols.first(), cols.last()) else {
        return mask;
    };
    let mut probe = Vec::with_capacity(offsets.len());
    let hh = h as i64;
    for (end, dir) in [(first.0 as i64, -1i64), (last.0 as i64, 1)] {
        rows(end as u32, &mut probe);
        let near = (width_at(end as f64).ceil() as i64).max(4);
        let by_border = probe
            .iter()
            .any(|&(lo, hi)| lo <= near || hi >= hh - 1 - near);
        // Beyond the end the line goes on straight, through two points 16 and 48 columns
        // inside it: the last centres are pulled towards the border (the rows beyond it read
        // as the edge row), and the curve's end tangent with them.
        let (lo_u, hi_u) = (first.0 as i64, last.0 as i64);
        let ua = (end - dir * 16).clamp(lo_u, hi_u);
        let ub = (end - dir * 48).clamp(lo_u, hi_u);
        let tail = |u: i64| -> (f64, f64) {
            if (ua - ub).abs() < 16 {
                return (curve.eval(u as f64), curve.slope(u as f64));
            }
            let (ca, cb) = (curve.eval(ua as f64), curve.eval(ub as f64));
            let s = (ca - cb) / (ua - ub) as f64;
            (ca + s * (u - ua) as f64, s)
        };
        // Columns from the end to where the line has left the image, if it does so soon.
        let mut reach = None;
        for k in 1..=4 * bridge as i64 {
            let u = end + dir * k;
            if u < 0 || u >= w as i64 {
                reach = (k <= bridge as i64 || by_border).then_some(k - 1);
                break;
            }
            if !by_border {
                continue;
            }
            let (c, s) = tail(u);
            rows_at(u as u32, c, s, &mut probe);
            if probe.iter().all(|&(lo, hi)| hi < 0 || lo > hh - 1) {
                reach = Some(k - 1);
                break;
            }
        }
        for k in 1..=reach.unwrap_or(0) {
            let u = end + dir * k;
            if by_border {
                let (c, s) = tail(u);
                rows_at(u as u32, c, s, &mut scratch);
                draw_rows(u as u32, &scratch);
            } else {
                rows(u as u32, &mut scratch);
                draw_rows(u as u32, &scratch);
            }
        }
    }
    mask
}

/// Which gaps between supported columns the mask is painted across.
#[derive(Clone, Copy)]
pub(super) struct Bridges<'a> {
    /// Any gap of at most this many columns (a snow flake).
    pub(super) gap_cols: u32,
    /// Gaps within these column ranges, each widened by `gap_cols` or half its length,
    /// whichever is more (a fitting on the wire, a lit wire's turn: the line beside them is
    /// fainter than elsewhere, and on later frames the support stops short of where the
    /// init trace did; `bright-wire`'s turn, traced at init over u 723-801, is supported
    /// from u = 833 on frame 20).
    pub(super) across: &'a [[f64; 2]],
}

impl Bridges<'_> {
    /// Whether the gap between supported columns `a` and `b` lies within a far gap.
    fn spans(&self, a: u32, b: u32) -> bool {
        self.across.iter().any(|g| {
            let slack = (self.gap_cols as f64).max(0.5 * (g[1] - g[0]));
            a as f64 >= g[0] - slack && b as f64 <= g[1] + slack
        })
    }
}
