//! Where to tap a detected conductor: as the simulated operator does, where the other lines
//! are clear of it, and only where adsorption snaps back onto it.

use crate::{DetectConfig, Detection};
use gallop_imgproc::adsorb::Adsorbed;
use gallop_imgproc::polyline::{distance_to_polyline, v_at};
use gallop_imgproc::LumaImage;

/// Search radius of the adsorption that checks a tap, px (at least the line's width and a
/// margin).
const TAP_CHECK_RADIUS_PX: f64 = 20.0;

/// Places tried per line, at most.
const MAX_TRIES: usize = 4;

/// Places where adsorption finds nothing at all, at most, before the line is given up.
const MAX_EMPTY: usize = 2;

/// Shares of the width tried, the middle first.
const COLUMNS: [f64; 7] = [0.5, 0.4, 0.6, 0.3, 0.7, 0.2, 0.8];

/// The tap for `d`: the first column (middle first) where every other line is at least
/// `CLEAR_PX` away and the point is 25 px inside the frame, else the most separated of them;
/// a point whose adsorption lands off the line is passed over; its adsorption (`None` when
/// every candidate's lands off the line and off its bundle).
pub(crate) fn place(
    luma: &LumaImage,
    d: &Detection,
    others: &[&[[f64; 2]]],
    cfg: &DetectConfig,
) -> Option<Adsorbed> {
    const CLEAR_PX: f64 = 45.0;
    let (w, h) = (luma.width() as f64, luma.height() as f64);
    let line = &d.centreline_px;
    let separation = |p: [f64; 2]| {
        others
            .iter()
            .map(|l| distance_to_polyline(p, l))
            .fold(f64::INFINITY, f64::min)
    };
    let inside = |p: [f64; 2]| p[0] > 25.0 && p[0] < w - 25.0 && p[1] > 25.0 && p[1] < h - 25.0;
    let mut cands: Vec<[f64; 2]> = COLUMNS
        .iter()
        .filter_map(|f| Some([(f * w).round(), v_at(line, (f * w).round())?]))
        .filter(|p| inside(*p) && !in_gap(line, p[0]))
        .collect();
    // Clear ones first in the listed order, then the rest most separated first.
    let (mut clear, mut rest): (Vec<_>, Vec<_>) =
        cands.drain(..).partition(|p| separation(*p) >= CLEAR_PX);
    rest.sort_by(|a, b| separation(*b).total_cmp(&separation(*a)));
    clear.extend(rest);
    // The point is on the line already: the check needs the search to reach across the line
    // and the bundle, not the operator's 40 px (a quarter of the pixels to measure). A failed
    // adsorption looks four times as far for a hint of where to tap instead, which costs more
    // than the adsorption itself and says nothing the detector needs.
    let radius_px = TAP_CHECK_RADIUS_PX
        .max(d.width_px + 6.0)
        .min(cfg.adsorb.radius_px);
    let adsorb_cfg = gallop_imgproc::adsorb::AdsorbConfig {
        radius_px,
        hint_radius_px: radius_px,
        ..cfg.adsorb.clone()
    };
    // A line whose first few places all fail is no line a tap holds (each failure costs a
    // careful search).
    // On a bundle, adsorption may see three of its four sub-conductors (one hidden behind a
    // spacer, or too faint) and put the centre a few pixels off: it landed on the bundle
    // all the same when its centre is within half the bundle's extent. Of such landings the
    // one that sees the most sub-conductors is kept.
    let mut on_bundle: Option<Adsorbed> = None;
    let mut empty = 0;
    for p in clear.into_iter().take(MAX_TRIES) {
        let Ok(a) = gallop_prompt::adsorb(luma, 0, p, &[], &adsorb_cfg) else {
            // Nothing line-like within reach of a point on the line: a place hidden by a
            // flake or a branch, or a line that is not there for a tap. A failed search is
            // the costliest (every retry for faint and snowy lines is run: 0.2 s at 720p,
            // where a landing takes 0.04 s), and two say enough.
            empty += 1;
            if empty >= MAX_EMPTY {
                break;
            }
            continue;
        };
        let off = (a.centre_px[0] - p[0]).hypot(a.centre_px[1] - p[1]);
        if off <= LANDED_PX {
            return Some(a);
        }
        let (lo, hi) = a
            .sub_offsets
            .iter()
            .fold((0.0f64, 0.0f64), |(l, h), o| (l.min(*o), h.max(*o)));
        let more = |b: &Adsorbed| a.sub_offsets.len() > b.sub_offsets.len();
        if a.sub_offsets.len() > 1 && off <= 0.5 * (hi - lo) && on_bundle.as_ref().is_none_or(more)
        {
            on_bundle = Some(a);
        }
    }
    on_bundle
}

/// An adsorption whose centre is this close to the tap landed on the tapped line, px.
const LANDED_PX: f64 = 2.0;

/// Whether column `u` falls in a stretch where the line was not seen (bridged by a join: a
/// crown or a flake in front of it), where a tap finds nothing: its neighbouring points are
/// more than three times the line's usual spacing apart.
fn in_gap(line: &[[f64; 2]], u: f64) -> bool {
    if line.len() < 3 {
        return false;
    }
    let mut steps: Vec<f64> = line.windows(2).map(|s| s[1][0] - s[0][0]).collect();
    let i = line.partition_point(|p| p[0] < u);
    if i == 0 || i == line.len() {
        return false;
    }
    let around = line[i][0] - line[i - 1][0];
    let usual = gallop_imgproc::stats::median_in_place(&mut steps);
    around > 3.0 * usual.max(1.0)
}
