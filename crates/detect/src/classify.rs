//! Is a traced line a conductor? Its shape and its motion decide.
//!
//! Conductors are near-catenaries strung across the view: traced from any point they go on
//! across most of the frame (or out of it at both ends, when the view is turned), they are one
//! smooth curve (a penalised spline with a few knots follows a galloping loop or two to well
//! under a pixel), they are followed over nearly every column, and they are never steep. A
//! branch ends in the crown, a tower member or an insulator string is short or steep, a
//! follower hopping along a tree crown is not one smooth curve. Motion ([`crate::motion`])
//! then rules out what lines up by chance and what sways on its own.

use crate::motion::{self, Motion, MotionVerdict};
use crate::{DetectConfig, Detection, Label, Traced};
use gallop_imgproc::curve::CurveModel;
use gallop_imgproc::polyline::v_at;
use gallop_imgproc::LumaImage;
use serde::Serialize;

/// The shape rules.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// A conductor spans at least this share of the width...
    pub min_span_frac: f64,
    /// ...or this share when it leaves the frame at both ends.
    pub min_span_frac_edges: f64,
    /// An end this close to the frame's border leaves the frame, px.
    pub edge_margin_px: f64,
    /// RMS residual of the smooth fit, at most, px.
    pub max_fit_rms_px: f64,
    /// Share of the spanned columns where the line was found, at least.
    pub min_coverage: f64,
    /// Mean |dv/du|, at most.
    pub max_mean_slope: f64,
}

impl Default for Shape {
    fn default() -> Self {
        Shape {
            min_span_frac: 0.5,
            min_span_frac_edges: 0.25,
            edge_margin_px: 12.0,
            max_fit_rms_px: 1.5,
            min_coverage: 0.6,
            max_mean_slope: 1.0,
        }
    }
}

/// What was measured of one traced line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Features {
    /// Columns spanned as a share of the width.
    pub span_frac: f64,
    /// Whether both ends are at the frame's border.
    pub leaves_frame: bool,
    /// RMS residual of the smooth fit, px.
    pub fit_rms_px: f64,
    /// Share of the spanned columns where the line was found.
    pub coverage: f64,
    /// Mean |dv/du|.
    pub mean_slope: f64,
    /// Line strength at the seed, in noise standard deviations.
    pub snr: f64,
    /// Darkness (brightness) integrated across the line relative to the background's, px,
    /// median along it.
    pub ink: f64,
    /// How it moves.
    pub motion: Motion,
}

/// Measures a traced line and gives it its label (phase or not a conductor; the ground wire
/// is told among the conductors afterwards), confidence and reason.
pub(crate) fn describe(
    frame0: &LumaImage,
    frames: &[&LumaImage],
    t: &Traced,
    cfg: &DetectConfig,
) -> Detection {
    let (w, h) = (frame0.width() as f64, frame0.height() as f64);
    let line = &t.line;
    let (first, last) = (line[0], line[line.len() - 1]);
    let span = last[0] - first[0];
    let at_edge = |p: [f64; 2]| {
        let m = cfg.shape.edge_margin_px;
        p[0] <= m || p[0] >= w - 1.0 - m || p[1] <= m || p[1] >= h - 1.0 - m
    };
    let mean_slope = line
        .windows(2)
        .map(|s| ((s[1][1] - s[0][1]) / (s[1][0] - s[0][0]).max(1e-9)).abs())
        .sum::<f64>()
        / (line.len() - 1).max(1) as f64;
    let mut f = Features {
        span_frac: span / w,
        leaves_frame: at_edge(first) && at_edge(last),
        fit_rms_px: fit_rms_px(line),
        coverage: line.len() as f64 / (span + 1.0),
        mean_slope,
        snr: t.adsorbed.snr,
        ink: ink(frame0, line, t),
        motion: Motion::default(),
    };
    let s = &cfg.shape;
    let shape_fail = if f.mean_slope > s.max_mean_slope {
        Some(format!("steep (mean |dv/du| {:.2})", f.mean_slope))
    } else if f.span_frac < s.min_span_frac
        && !(f.leaves_frame && f.span_frac >= s.min_span_frac_edges)
    {
        Some(format!(
            "short: spans {:.0} % of the width{}",
            100.0 * f.span_frac,
            if f.leaves_frame {
                ""
            } else {
                " and ends inside the frame"
            }
        ))
    } else if f.fit_rms_px > s.max_fit_rms_px {
        Some(format!(
            "not one smooth curve (fit residual {:.1} px)",
            f.fit_rms_px
        ))
    } else if f.coverage < s.min_coverage {
        Some(format!(
            "broken: found on {:.0} % of its columns",
            100.0 * f.coverage
        ))
    } else if f.ink < MIN_INK {
        Some(format!(
            "blocks no light: its ink is {:.2} (the sky between two lines, lifted by the detrending)",
            f.ink
        ))
    } else {
        None
    };
    if shape_fail.is_none() {
        f.motion = motion::measure(line, &t.looks, frames, &cfg.motion);
    }
    let (label, reason) = match (&shape_fail, f.motion.verdict) {
        (Some(why), _) => (Label::NotConductor, why.clone()),
        (None, MotionVerdict::Incoherent) => (
            Label::NotConductor,
            format!(
                "does not move as one curve (residual {:.1} px over a {:.1} px motion, {:.0} % lost)",
                f.motion.rough_px,
                f.motion.range_px,
                100.0 * f.motion.lost_share
            ),
        ),
        (None, v) => (
            Label::Phase,
            format!(
                "spans {:.0} % of the width, smooth to {:.2} px, {}",
                100.0 * f.span_frac,
                f.fit_rms_px,
                match v {
                    MotionVerdict::Coherent => {
                        format!("moves as one curve ({:.1} px)", f.motion.range_px)
                    }
                    MotionVerdict::Still => "still over the motion frames".to_string(),
                    _ => "motion not looked at".to_string(),
                }
            ),
        ),
    };
    let confidence = confidence(&f, cfg, label);
    let a = &t.adsorbed;
    let centre = t.centre();
    let step = (centre.len() / 200).max(1);
    let mut centreline_px: Vec<[f64; 2]> = centre.iter().step_by(step).copied().collect();
    if centreline_px.last() != centre.last() {
        centreline_px.extend(centre.last());
    }
    Detection {
        name: String::new(),
        label,
        sub_conductors: a.sub_offsets.len().max(1),
        tap_px: a.centre_px,
        centreline_px,
        width_px: a.width_px,
        confidence,
        reason,
        polarity: a.polarity,
        features: f,
        look: t.look,
    }
}

/// 0..1: how conductor-like the line is (for a conductor), or how far from one (for
/// anything else).
fn confidence(f: &Features, cfg: &DetectConfig, label: Label) -> f64 {
    let s = &cfg.shape;
    let span = (f.span_frac / 0.9)
        .clamp(0.0, 1.0)
        .max(if f.leaves_frame { 0.8 } else { 0.0 });
    let smooth = (1.0 - f.fit_rms_px / (2.0 * s.max_fit_rms_px)).clamp(0.0, 1.0);
    let snr = (f.snr / 12.0).clamp(0.0, 1.0);
    let moving = match f.motion.verdict {
        MotionVerdict::Coherent => 1.0,
        MotionVerdict::Still => 0.6,
        MotionVerdict::NotLooked => 0.7,
        MotionVerdict::Incoherent => 0.1,
    };
    let like = 0.35 * span + 0.25 * smooth + 0.15 * snr + 0.25 * moving;
    let c = if label == Label::NotConductor {
        1.0 - like
    } else {
        like
    };
    (c * 1000.0).round() / 1000.0
}

/// RMS residual of a penalised spline with a few knots (a galloping loop or two) through the
/// traced rows, px; infinite for a trace too short to fit.
fn fit_rms_px(line: &[[f64; 2]]) -> f64 {
    if line.len() < 12 {
        return f64::INFINITY;
    }
    let u: Vec<f64> = line.iter().map(|p| p[0]).collect();
    let v: Vec<f64> = line.iter().map(|p| p[1]).collect();
    let wts = vec![1.0; u.len()];
    let model = CurveModel::Spline {
        intervals: 6,
        smoothing: 1e-3,
    };
    let range = [u[0], u[u.len() - 1]];
    let Some(curve) = model.fit(&u, &v, &wts, range) else {
        return f64::INFINITY;
    };
    let ss: f64 = u
        .iter()
        .zip(&v)
        .map(|(&uu, &vv)| (vv - curve.eval(uu)).powi(2))
        .sum();
    (ss / u.len() as f64).sqrt()
}

/// Darkness (brightness for a bright line) integrated across the followed line (its whole
/// bundle) at 40 places along it (each the mean profile of 7 columns along the line: at
/// night one column's profile is mostly noise), as a share of the background's brightness (of the room above it),
/// median: it scales with the wire's diameter, whatever the blur and the sky.
fn ink(luma: &LumaImage, line: &[[f64; 2]], t: &Traced) -> f64 {
    const PLACES: usize = 40;
    const HALF_COLS: i64 = 3;
    let sign = t.look.polarity.sign() as f64;
    let half = (t.adsorbed.width_px.max(t.look.width_px) + 2.0).ceil() as i64;
    let reach = half + 3;
    // Across the whole bundle: the followed sub-line alone holds one, two or three of a
    // bundle's sub-conductors in its window depending on which it is, and two bundles of
    // one line would differ in ink by a factor of several.
    let subs = &t.adsorbed.sub_offsets;
    let lo = subs.iter().copied().fold(0.0, f64::min) + t.centre_shift_px;
    let hi = subs.iter().copied().fold(0.0, f64::max) + t.centre_shift_px;
    let (top, bottom) = (lo.round() as i64 - reach, hi.round() as i64 + reach);
    let (w, h) = (luma.width() as i64, luma.height() as i64);
    let mut vals: Vec<f64> = Vec::new();
    let mut profile = vec![0.0f64; (bottom - top + 1) as usize];
    for k in 0..PLACES {
        let p = line[((k as f64 + 0.5) / PLACES as f64 * line.len() as f64) as usize];
        profile.iter_mut().for_each(|x| *x = 0.0);
        let mut n = 0.0;
        for du in -HALF_COLS..=HALF_COLS {
            let u = p[0].round() as i64 + du;
            let Some(v) = v_at(line, u as f64) else {
                continue;
            };
            let c = v.round() as i64;
            if u < 0 || u >= w || c + top < 0 || c + bottom >= h {
                continue;
            }
            for (i, x) in profile.iter_mut().enumerate() {
                *x += luma.get_pixel(u as u32, (c + top + i as i64) as u32)[0] as f64;
            }
            n += 1.0;
        }
        if n == 0.0 {
            continue;
        }
        profile.iter_mut().for_each(|x| *x /= n);
        let last = profile.len() - 1;
        let mut bg: Vec<f64> = (0..3)
            .flat_map(|d| [profile[d], profile[last - d]])
            .collect();
        let bg = gallop_imgproc::stats::median_in_place(&mut bg);
        // Relative to what the wire hides (the sky's brightness behind a dark wire, the room
        // left above it for a bright one): a wire's share of the light it blocks scales with
        // its diameter whatever the sky's brightness, which changes from the zenith down.
        let room = if sign > 0.0 { bg } else { 1.0 - bg }.max(0.03);
        let across: f64 = profile[3..=last - 3].iter().map(|x| sign * (bg - x)).sum();
        vals.push(across / room);
    }
    if vals.is_empty() {
        return 0.0;
    }
    gallop_imgproc::stats::median_in_place(&mut vals)
}

/// A conductor's ink (see [`ink`]: its apparent diameter times its contrast) is this at least,
/// px: the faintest phase in the simulator's haze and snow has 0.23, while the sky between two
/// dark lines (which the detrended bar response sees as a bright line) has none.
const MIN_INK: f64 = 0.1;

/// A galloping line moves, this much at least, px, for the stillness rule to apply.
const GALLOPING_PX: f64 = 10.0;

/// A line still to within this share of the galloping phases' median motion (and under 3 px)
/// is not one of them.
const STILL_SHARE: f64 = 0.1;

/// A line with less ink than this share of the phases' median is not one of them: the
/// phases of one line have one diameter and lie within a factor of two in distance (a near and
/// a far phase of a horizontal arrangement seen from close by: 0.58 in `wide-telephoto`), the
/// earth wire is a little thinner (0.7 in `huaian`), a line a few hundred metres behind is a
/// fraction of a pixel.
const FAR_INK_SHARE: f64 = 0.35;

/// Labels `NotConductor` the phases that are not of the line being measured: those standing
/// still while the others gallop (the phases of one span gallop together, the earth wire too
/// if less: a still line among them is another line behind, sheltered, or a building's wire),
/// and those much fainter than the others (a line far behind).
pub(crate) fn not_of_this_line(found: &mut [Detection]) {
    let phase = |d: &&Detection| d.label == Label::Phase;
    // The median, not the heaviest: a false phase in a tree crown can carry a lot of ink.
    let mut inks: Vec<f64> = found.iter().filter(phase).map(|d| d.features.ink).collect();
    let typical = if inks.is_empty() {
        0.0
    } else {
        gallop_imgproc::stats::median_in_place(&mut inks)
    };
    let mut moving: Vec<f64> = found
        .iter()
        .filter(phase)
        .filter(|d| d.features.motion.verdict == MotionVerdict::Coherent)
        .map(|d| d.features.motion.range_px)
        .filter(|r| *r >= GALLOPING_PX)
        .collect();
    let median = if moving.is_empty() {
        None
    } else {
        Some(gallop_imgproc::stats::median_in_place(&mut moving))
    };
    for d in found.iter_mut().filter(|d| d.label == Label::Phase) {
        let r = d.features.motion.range_px;
        let ink = d.features.ink;
        if ink < FAR_INK_SHARE * typical {
            d.label = Label::NotConductor;
            d.reason = format!(
                "faint: its ink {ink:.2} is {:.0} % of the phases' median (a line far behind)",
                100.0 * ink / typical
            );
        } else if let Some(m) = median.filter(|m| {
            d.features.motion.verdict != MotionVerdict::NotLooked && r < (STILL_SHARE * m).min(3.0)
        }) {
            d.label = Label::NotConductor;
            d.reason = format!(
                "still ({r:.1} px) while the line's conductors gallop ({m:.0} px): a line behind, not part of this one"
            );
        }
    }
}
