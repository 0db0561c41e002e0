//! Sub-conductors of a wide bundle seen as lines of their own.
//!
//! Close up (a telephoto, a short range) the sub-conductors of a bundle are tens of pixels
//! apart, farther than the bundle search across a line reaches, and each is traced and passes
//! as a conductor. They are told from phases by what a bundle is: lines of one width, parallel
//! to each other (their distance varies by a pixel or two across the view) and moving as one
//! rigid body (spacer dampers hold them), while phases gallop with phase lags and amplitudes
//! of their own. Each group keeps the line nearest its middle as the phase (where the
//! operator's tap and adsorption land on the bundle) and the others are labelled sub-lines.

use crate::motion::relative_motion_px;
use crate::{reference_rows_px, DetectConfig, Detection, Label};
use gallop_imgproc::polyline::v_at;
use gallop_imgproc::LumaImage;

/// Sub-conductors are at most this many line widths apart: a 0.45 m bundle spacing over a
/// 0.02-0.03 m wire, with room for perspective. Phases are 3 m and more apart.
const MAX_SPACING_WIDTHS: f64 = 30.0;

/// The distance between two sub-lines varies across the view by at most this, px, or this
/// share of it (perspective: one end of the bundle is nearer than the other)...
const MAX_SPACING_SPREAD_PX: f64 = 2.0;
const MAX_SPACING_SPREAD_SHARE: f64 = 0.15;

/// Two sub-lines' displacements differ by at most this RMS, px...
const MAX_RELATIVE_RMS_PX: f64 = 1.0;

/// ...while the lines moved at least this much (a still pair cannot be told from two phases).
const MIN_RANGE_PX: f64 = 4.0;

/// Groups the phases of `found` that are one bundle (see the module doc), labelling all but
/// the middle line of each group `NotConductor`.
pub(crate) fn group(found: &mut [Detection], frames: &[&LumaImage], cfg: &DetectConfig) {
    let phases: Vec<usize> = (0..found.len())
        .filter(|&i| found[i].label == Label::Phase)
        .collect();
    // Union-find over the phases.
    let mut root: Vec<usize> = (0..found.len()).collect();
    fn find(root: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while root[r] != r {
            r = root[r];
        }
        root[i] = r;
        r
    }
    for (k, &i) in phases.iter().enumerate() {
        for &j in &phases[k + 1..] {
            if one_bundle(&found[i], &found[j], frames, cfg) {
                let (a, b) = (find(&mut root, i), find(&mut root, j));
                root[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for &i in &phases {
        let r = find(&mut root, i);
        match groups.iter_mut().find(|g| find(&mut root, g[0]) == r) {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    for g in groups.into_iter().filter(|g| g.len() > 1) {
        // Rows at one column they share (the naming rule's), not at their taps.
        let lines: Vec<&[[f64; 2]]> = g
            .iter()
            .map(|&i| found[i].centreline_px.as_slice())
            .collect();
        let rows = reference_rows_px(&lines);
        let mean = rows.iter().sum::<f64>() / rows.len() as f64;
        let keep = g[(0..g.len())
            .min_by(|&a, &b| (rows[a] - mean).abs().total_cmp(&(rows[b] - mean).abs()))
            .unwrap_or(0)];
        let lines = g.len();
        for &i in &g {
            if i == keep {
                let d = &mut found[i];
                d.sub_conductors = d.sub_conductors.max(lines);
                d.reason = format!(
                    "{}; the middle of {lines} parallel lines moving as one (a bundle)",
                    d.reason
                );
            } else {
                let at = found[keep].tap_px;
                let d = &mut found[i];
                d.label = Label::NotConductor;
                d.reason = format!(
                    "a sub-conductor of the bundle tapped at ({:.0}, {:.0}): parallel to it and moving with it",
                    at[0], at[1]
                );
            }
        }
    }
}

/// Whether two phase detections are sub-lines of one bundle.
fn one_bundle(a: &Detection, b: &Detection, frames: &[&LumaImage], cfg: &DetectConfig) -> bool {
    if a.polarity != b.polarity {
        return false;
    }
    let (wa, wb) = (a.width_px.max(1.0), b.width_px.max(1.0));
    if wa.max(wb) > 1.6 * wa.min(wb) {
        return false;
    }
    let (la, lb) = (&a.centreline_px, &b.centreline_px);
    let (Some(a0), Some(a1), Some(b0), Some(b1)) = (la.first(), la.last(), lb.first(), lb.last())
    else {
        return false;
    };
    let (lo, hi) = (a0[0].max(b0[0]), a1[0].min(b1[0]));
    if hi - lo < 0.5 * (a1[0] - a0[0]).min(b1[0] - b0[0]) {
        return false;
    }
    let gaps: Vec<f64> = (0..=20)
        .filter_map(|k| {
            let u = lo + (hi - lo) * k as f64 / 20.0;
            Some(v_at(lb, u)? - v_at(la, u)?)
        })
        .collect();
    if gaps.len() < 10 {
        return false;
    }
    let (min, max) = gaps
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), g| {
            (l.min(*g), h.max(*g))
        });
    let spacing = gaps.iter().map(|g| g.abs()).sum::<f64>() / gaps.len() as f64;
    let spread = MAX_SPACING_SPREAD_PX.max(MAX_SPACING_SPREAD_SHARE * spacing);
    if max - min > spread || spacing > MAX_SPACING_WIDTHS * wa.max(wb) {
        return false;
    }
    let r = relative_motion_px((la, &a.look), (lb, &b.look), frames, &cfg.motion);
    match r {
        Some((rms, range)) => rms <= MAX_RELATIVE_RMS_PX && range >= MIN_RANGE_PX,
        None => false,
    }
}
