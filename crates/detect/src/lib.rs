//! Stage 1, automatic: the conductors found on frame 0 without a tap (issue 16).
//!
//! The paper names manual initialisation as its first limitation and plans a learned detector;
//! no weights are needed for a first one, because conductors are the one kind of structure in
//! these images that is long, thin, smooth and moving as a whole:
//!
//! 1. **seeds** ([`seeds`]): at a few columns across the frame, the detrended bar response
//!    ([`gallop_imgproc::ridge::column_response`], widths 1 to 28 px, averaged along a few
//!    columns) as signal-to-noise; its peaks are candidate line crossings;
//! 2. **adsorb and trace**: each candidate not already on a traced line is moved onto its
//!    line's centre by the operator's own adsorption ([`gallop_prompt::adsorb`]: the tangent,
//!    the width, the polarity, a bundle's centre) and followed across the frame by the
//!    tracker's follower ([`gallop_imgproc::trace::Follower`]);
//! 3. **shape** ([`classify`]): a conductor spans much of the width (or leaves the frame at
//!    both ends), is one smooth low-order curve (a cubic fits it to a pixel) and is not steep;
//!    a branch, a tower member, a dropper or an insulator string fails one of these;
//! 4. **motion** ([`motion`]): along each line, a few columns are followed through the first
//!    analysed frames: a galloping conductor moves as one smooth curve, a tree sways locally
//!    and a tower stays still;
//! 5. **labels and names**: the topmost conductor clearly lighter in ink than the others (a
//!    thinner earth wire) is the ground wire; the rest are phases, named A, B, C top down by
//!    [`gallop_report::report::Naming`] as tapped conductors are.

mod bundle;
pub mod classify;
mod join;
pub mod motion;
pub mod seeds;
mod tap;

use classify::{Features, Shape};
use gallop_imgproc::adsorb::{AdsorbConfig, Adsorbed};
use gallop_imgproc::polyline::{distance_to_polyline, same_line, v_at};
use gallop_imgproc::ridge::Polarity;
use gallop_imgproc::trace::{look_with_width, Follower, LineLook, TraceConfig};
use gallop_imgproc::LumaImage;
use gallop_report::report::Naming;
use rayon::prelude::*;
use serde::Serialize;

/// The default number of analysed frames whose motion is looked at (one second at 25 fps).
pub const DEFAULT_MOTION_FRAMES: usize = 25;

/// What a detected curve is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Label {
    /// One phase: a single conductor or a bundle (measured at its centre).
    Phase,
    /// The earth wire / OPGW above the phases.
    GroundWire,
    /// A line-like structure that is not a conductor (branch, tower member, dropper, far line).
    NotConductor,
}

impl Label {
    /// As written in detect.json.
    pub fn name(self) -> &'static str {
        match self {
            Label::Phase => "phase",
            Label::GroundWire => "ground_wire",
            Label::NotConductor => "not_conductor",
        }
    }
}

/// One curve the detector found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Detection {
    /// `A`, `B`, ... for phases (top down), `G` for the ground wire, `x1`, `x2`, ... for the
    /// structures that are not conductors.
    pub name: String,
    /// What it is.
    pub label: Label,
    /// Sub-conductors of the bundle (1 for a single conductor).
    pub sub_conductors: usize,
    /// Where to tap it: on its line (the bundle's centre), where adsorption snaps back to it.
    pub tap_px: [f64; 2],
    /// The traced centreline `[u, v]` in pixels, ordered by column (every few columns).
    pub centreline_px: Vec<[f64; 2]>,
    /// Full width at half maximum of its cross-section at the tap, px.
    pub width_px: f64,
    /// How sure the label is, 0..1.
    pub confidence: f64,
    /// Why it got its label, in words.
    pub reason: String,
    /// Dark or bright.
    #[serde(skip)]
    pub polarity: Polarity,
    /// The shape and motion measured.
    #[serde(skip)]
    pub features: Features,
    /// How the line looked where it was traced from (for following it through the frames).
    #[serde(skip)]
    pub look: LineLook,
}

/// What [`detect`] found, in spatial order (conductors top down, then the rest).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Detections {
    /// Every curve found.
    pub conductors: Vec<Detection>,
    /// Image width and height, px.
    #[serde(skip)]
    pub image_size: [u32; 2],
    /// Motion frames looked at.
    #[serde(skip)]
    pub motion_frames: usize,
}

impl Detections {
    /// The phases, in spatial order.
    pub fn phases(&self) -> impl Iterator<Item = &Detection> {
        self.conductors.iter().filter(|d| d.label == Label::Phase)
    }

    /// The detection whose line passes within `radius_px` of `p` (the nearest), if any, among
    /// those `keep` accepts.
    pub fn near(
        &self,
        p: [f64; 2],
        radius_px: f64,
        keep: impl Fn(&Detection) -> bool,
    ) -> Option<usize> {
        self.conductors
            .iter()
            .enumerate()
            .filter(|(_, d)| keep(d))
            .map(|(i, d)| (i, distance_to_polyline(p, &d.centreline_px)))
            .filter(|(_, dist)| *dist <= radius_px)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }
}

/// Settings of the detector.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectConfig {
    /// Columns where seeds are looked for, as shares of the width (the first ones first).
    pub seed_columns: Vec<f64>,
    /// Bar widths of the seed search, px.
    pub seed_widths_px: Vec<f64>,
    /// A seed's bar response, in noise standard deviations, at least.
    pub seed_snr: f32,
    /// Seeds tried per column, strongest first.
    pub max_seeds_per_column: usize,
    /// Shape rules.
    pub shape: Shape,
    /// Motion rules.
    pub motion: motion::MotionConfig,
    /// The ground wire's ink (darkness integrated across it) relative to the lightest phase,
    /// at most.
    pub ground_wire_ink_ratio: f64,
    /// Adsorption of seeds and taps (the operator's).
    pub adsorb: AdsorbConfig,
    /// The line follower (the tracker's).
    pub trace: TraceConfig,
}

impl Default for DetectConfig {
    fn default() -> Self {
        DetectConfig {
            seed_columns: vec![0.5, 0.3, 0.7, 0.15, 0.85],
            seed_widths_px: vec![1.0, 2.0, 3.5, 6.0, 9.0, 14.0, 20.0, 28.0],
            seed_snr: 6.0,
            max_seeds_per_column: 24,
            shape: Shape::default(),
            motion: motion::MotionConfig::default(),
            ground_wire_ink_ratio: 0.82,
            adsorb: AdsorbConfig::default(),
            trace: TraceConfig::default(),
        }
    }
}

/// Why nothing could be detected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectError {
    /// The frame is too small to hold a conductor.
    #[error("frame 0 is {width}x{height} px: too small to find conductors in (at least 64x64)")]
    TooSmall {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// A motion frame's size differs from frame 0's.
    #[error("motion frame {index} is {got:?} px but frame 0 is {want:?} px")]
    MotionSize {
        /// Index among the motion frames (0 = the first after frame 0).
        index: usize,
        /// Its size.
        got: [u32; 2],
        /// Frame 0's size.
        want: [u32; 2],
    },
}

/// A line traced from one adsorbed seed.
#[derive(Debug, Clone)]
pub(crate) struct Traced {
    pub(crate) adsorbed: Adsorbed,
    pub(crate) look: LineLook,
    /// Its look from each column on (one entry from the start; more where pieces of other
    /// looks were joined on).
    pub(crate) looks: Vec<(f64, LineLook)>,
    /// The followed line (for a bundle: the sub-conductor the seed landed on), by column.
    pub(crate) line: Vec<[f64; 2]>,
    /// Row of the bundle centre minus the followed line's row.
    pub(crate) centre_shift_px: f64,
}

impl Traced {
    /// Row of the followed line at column `u`, if the trace covers it (nearest traced column
    /// within 2).
    fn line_v_at(&self, u: f64) -> Option<f64> {
        let i = self.line.partition_point(|p| p[0] < u);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|k| self.line.get(k))
            .filter(|p| (p[0] - u).abs() <= 2.0)
            .min_by(|a, b| (a[0] - u).abs().total_cmp(&(b[0] - u).abs()))
            .map(|p| p[1])
    }

    /// Whether `(u, v)` lies on this line or its bundle.
    fn covers(&self, u: f64, v: f64) -> bool {
        let Some(lv) = self.line_v_at(u) else {
            return false;
        };
        let centre = lv + self.centre_shift_px;
        let subs = &self.adsorbed.sub_offsets;
        let lo = subs.iter().copied().fold(0.0, f64::min);
        let hi = subs.iter().copied().fold(0.0, f64::max);
        let tol = 4.0f64.max(0.75 * self.adsorbed.width_px);
        v >= centre + lo - tol && v <= centre + hi + tol
    }

    /// The bundle centre's rows along the trace.
    pub(crate) fn centre(&self) -> Vec<[f64; 2]> {
        self.line
            .iter()
            .map(|p| [p[0], p[1] + self.centre_shift_px])
            .collect()
    }
}

/// Finds the conductors on `frame0`, with the motion of `motion` (the next analysed frames,
/// in order; may be empty, then motion is not used).
pub fn detect(
    frame0: &LumaImage,
    motion: &[&LumaImage],
    cfg: &DetectConfig,
) -> Result<Detections, DetectError> {
    let (w, h) = frame0.dimensions();
    if w < 64 || h < 64 {
        return Err(DetectError::TooSmall {
            width: w,
            height: h,
        });
    }
    for (index, m) in motion.iter().enumerate() {
        if m.dimensions() != (w, h) {
            let (mw, mh) = m.dimensions();
            return Err(DetectError::MotionSize {
                index,
                got: [mw, mh],
                want: [w, h],
            });
        }
    }
    let mut traced = trace_all(frame0, cfg);
    join::join_pieces(&mut traced, w as f64);
    let mut found: Vec<Detection> = traced
        .iter()
        .map(|t| classify::describe(frame0, motion, t, cfg))
        .collect();
    // The same conductor reached from two seeds that adsorbed to different sub-lines.
    dedupe(&mut found);
    // Each tap is checked by the operator's adsorption, the costliest step: one line each on
    // the rayon pool.
    let taps: Vec<Option<Adsorbed>> = (0..found.len())
        .into_par_iter()
        .map(|i| {
            let others: Vec<&[[f64; 2]]> = (0..found.len())
                .filter(|&j| j != i && found[j].label != Label::NotConductor)
                .map(|j| found[j].centreline_px.as_slice())
                .collect();
            (found[i].label != Label::NotConductor)
                .then(|| tap::place(frame0, &found[i], &others, cfg))
                .flatten()
        })
        .collect();
    for (d, t) in found.iter_mut().zip(taps) {
        if d.label == Label::NotConductor {
            continue;
        }
        let Some(a) = t else {
            // Every tap on it adsorbs onto another line: it is the wide bar's view of two
            // lines side by side, not a line of its own.
            d.label = Label::NotConductor;
            d.reason = "a tap on it snaps onto another line (a wide bar's view of lines beside each other)".into();
            continue;
        };
        {
            // The operator's adsorption at the tap measures the cross-section properly (the
            // seed's width is a matched bar's) and finds the bundle as a tap's would.
            d.tap_px = a.centre_px;
            d.width_px = a.width_px;
            d.sub_conductors = a.sub_offsets.len().max(1);
        }
    }
    bundle::group(&mut found, motion, cfg);
    classify::not_of_this_line(&mut found);
    let mut out = Detections {
        conductors: found,
        image_size: [w, h],
        motion_frames: motion.len(),
    };
    label_and_name(&mut out, cfg);
    Ok(out)
}

/// Seeds at each column, adsorbed and followed, skipping those on lines already traced.
fn trace_all(luma: &LumaImage, cfg: &DetectConfig) -> Vec<Traced> {
    let (w, _) = luma.dimensions();
    let mut traced: Vec<Traced> = Vec::new();
    let columns: Vec<(f64, Vec<seeds::Seed>)> = cfg
        .seed_columns
        .iter()
        .map(|frac| {
            let u = (frac * w as f64).round().clamp(0.0, w as f64 - 1.0);
            (u, seeds::column_seeds(luma, u as u32, cfg))
        })
        .collect();
    // Thin seeds everywhere first: a wide bar also answers beside a pair of thin lines, and
    // its trace would cover (and hide) the thin lines' own seeds.
    let thin = |s: &seeds::Seed| s.width_px <= cfg.adsorb.max_width_px;
    let ordered = [true, false].into_iter().flat_map(|want_thin| {
        columns.iter().flat_map(move |(u, seeds)| {
            seeds
                .iter()
                .filter(move |s| thin(s) == want_thin)
                .map(move |s| (*u, *s))
        })
    });
    for (u, c) in ordered {
        {
            if traced.iter().any(|t| t.covers(u, c.v_px)) {
                continue;
            }
            let Some((slope, look)) = long_enough(luma, u, &c, cfg) else {
                continue;
            };
            let a = seed_line(luma, [u, c.v_px], slope, &look);
            let on_known = |p: [f64; 2]| traced.iter().any(|t| t.covers(p[0], p[1]));
            if on_known(a.centre_px) {
                continue;
            }
            if let Some(t) = follow(luma, a, look, cfg) {
                traced.push(t);
            }
        }
    }
    traced
}

/// Whether the line through a seed can be followed over `PRECHECK_COLS` columns (both ways
/// together) before anything costlier is spent on it: a tree crown holds dozens of seeds,
/// each a branch that ends within a few dozen columns, and adsorbing each (the operator's
/// careful search, tens of milliseconds) would cost seconds. The slope is the one near the
/// seed's along which its line is strongest.
fn long_enough(
    luma: &LumaImage,
    u: f64,
    c: &seeds::Seed,
    cfg: &DetectConfig,
) -> Option<(f64, LineLook)> {
    const PRECHECK_COLS: usize = 100;
    let seed = [u, c.v_px];
    // The seed's own slope and its neighbours (the seed search's steps are 1/12).
    let best = (-2..=2)
        .filter_map(|k| {
            let slope = c.slope + 0.04 * k as f64;
            look_with_width(luma, seed, slope, c.polarity, c.width_px, &cfg.trace)
                .map(|l| (slope, l))
        })
        .max_by(|a, b| a.1.contrast.total_cmp(&b.1.contrast));
    let (slope, look) = best?;
    let f = Follower {
        luma,
        look: &look,
        exclude: &[],
        cfg: &cfg.trace,
    };
    let u0 = u.round() as i64;
    let reach = PRECHECK_COLS as i64;
    let right = f.follow(seed, slope, 1, Some(u0 + reach));
    let mut line = f.follow(seed, slope, -1, Some(u0 - reach));
    line.reverse();
    line.push(seed);
    line.extend(right);
    // A seed where the follower turns within its first columns is on a branch or an edge,
    // or where one crosses the line: the line is seeded again at other columns.
    let line = unbent(line, u);
    let w = luma.width() as usize;
    // Near the frame's side the line cannot go on that way.
    let room = (u0 as usize).min(PRECHECK_COLS) + (w - 1 - u0 as usize).min(PRECHECK_COLS);
    (line.len() > (room * 3 / 5).min(PRECHECK_COLS)).then_some((slope, look))
}

/// The seed as a point on its line, in the form adsorption gives (the operator's careful
/// search costs tens of milliseconds, and hundreds at a failed seed, while the seed is on its
/// line already; the careful search is run once per conductor, at its tap): the line's
/// sub-pixel row along the column, its bundle (the sub-lines beside it and their centre),
/// tangent, width (the matched bar's) and strength.
fn seed_line(luma: &LumaImage, seed: [f64; 2], slope: f64, look: &LineLook) -> Adsorbed {
    let offsets = gallop_imgproc::bundle::detect_bundle(luma, seed, slope, look.polarity);
    let mean = offsets.iter().sum::<f64>() / offsets.len().max(1) as f64;
    let norm = slope.hypot(1.0);
    Adsorbed {
        tap: 0,
        tap_px: seed,
        init_px: seed,
        centre_px: [seed[0], seed[1] + mean],
        line_px: seed,
        sub_offsets: offsets.iter().map(|o| o - mean).collect(),
        tangent: [1.0 / norm, slope / norm],
        polarity: look.polarity,
        width_px: look.width_px,
        edge_px: 1.0,
        snr: (look.contrast / look.noise.max(1e-9)) as f64 / (2 * look.smooth_cols + 1) as f64,
        moved_px: mean.abs(),
    }
}

/// Follows a seed's line both ways across the frame. A thin line's trace is kept only where
/// it bends nowhere ([`unbent`]): a thin line's follower leaves it for a branch or a twig
/// crossing it; a wide bar (a near conductor) does not fit a twig, and what a wide bar
/// traces in the sky is left whole for the shape rules to judge.
fn follow(luma: &LumaImage, a: Adsorbed, look: LineLook, cfg: &DetectConfig) -> Option<Traced> {
    let f = Follower {
        luma,
        look: &look,
        exclude: &[],
        cfg: &cfg.trace,
    };
    let line = f.follow_both(a.line_px, a.slope());
    let line = if look.width_px <= cfg.adsorb.max_width_px {
        unbent(line, a.line_px[0])
    } else {
        line
    };
    (line.len() >= 2).then(|| Traced {
        centre_shift_px: a.centre_px[1] - a.line_px[1],
        adsorbed: a,
        look,
        looks: vec![(f64::NEG_INFINITY, look)],
        line,
    })
}

/// Half length of the stretches whose slopes are compared for a bend, px.
const BEND_HALF_PX: f64 = 60.0;

/// A change of slope between two adjacent stretches above this is a bend no conductor
/// makes: a catenary and a galloping loop or two change the slope by 0.015 at most over
/// 30 px (`rapid-deformation`'s two-loop mode), while a follower that has left the line for a
/// branch or a cloud's edge turns by tenths.
const MAX_BEND: f64 = 0.15;

/// The part of a followed line around column `seed_u` that bends nowhere (see [`MAX_BEND`]):
/// where the follower left the line, the rest is another structure's, and it would hide the
/// seeds of the line beyond it; those seeds trace the line's other pieces, joined by
/// [`join::join_pieces`].
fn unbent(line: Vec<[f64; 2]>, seed_u: f64) -> Vec<[f64; 2]> {
    let slope = |lo: f64, hi: f64| -> Option<f64> {
        let a = line.partition_point(|p| p[0] < lo);
        let b = line.partition_point(|p| p[0] <= hi);
        let pts = &line[a..b];
        if pts.len() < 10 {
            return None;
        }
        let n = pts.len() as f64;
        let (mu, mv) = pts
            .iter()
            .fold((0.0, 0.0), |(su, sv), p| (su + p[0] / n, sv + p[1] / n));
        let (mut suv, mut suu) = (0.0, 0.0);
        for p in pts {
            suv += (p[0] - mu) * (p[1] - mv);
            suu += (p[0] - mu).powi(2);
        }
        (suu > 0.0).then(|| suv / suu)
    };
    let bent = |u: f64| match (slope(u - BEND_HALF_PX, u), slope(u, u + BEND_HALF_PX)) {
        (Some(l), Some(r)) => (r - l).abs() > MAX_BEND,
        _ => false,
    };
    let (Some(first), Some(last)) = (line.first(), line.last()) else {
        return line;
    };
    let (u0, u1) = (first[0], last[0]);
    // Every 4 columns out from the seed, each way, up to the first bend.
    let step = 4.0;
    let mut lo = u0;
    let mut u = seed_u - step;
    while u > u0 + BEND_HALF_PX {
        if bent(u) {
            lo = u;
            break;
        }
        u -= step;
    }
    let mut hi = u1;
    let mut u = seed_u + step;
    while u < u1 - BEND_HALF_PX {
        if bent(u) {
            hi = u;
            break;
        }
        u += step;
    }
    line.into_iter()
        .filter(|p| p[0] >= lo && p[0] <= hi)
        .collect()
}

/// Two detections whose centrelines run within a few pixels of each other over most of their
/// common columns are one: the better (conductor first, then the longer) is kept.
fn dedupe(found: &mut Vec<Detection>) {
    let mut keep = vec![true; found.len()];
    for j in 0..found.len() {
        for i in 0..j {
            if !keep[i] || !keep[j] {
                continue;
            }
            let (a, b) = (&found[i], &found[j]);
            let tol = 3.0f64.max(0.5 * a.width_px.max(b.width_px));
            if !same_line(&a.centreline_px, &b.centreline_px, tol) {
                continue;
            }
            let rank = |d: &Detection| {
                (
                    d.label != Label::NotConductor,
                    d.features.span_frac > 0.0,
                    (d.features.span_frac * 1000.0) as i64,
                )
            };
            if rank(b) > rank(a) {
                keep[i] = false;
            } else {
                keep[j] = false;
            }
        }
    }
    let mut k = 0;
    found.retain(|_| {
        k += 1;
        keep[k - 1]
    });
}

/// Each line's row at one reference column: the middle of the columns all lines share (or of
/// all their columns when they share none); a line not reaching it takes its nearest end's
/// row. The rule `gallop_signal`'s spatial order applies to tracked centrelines, so that the
/// names given here are those a measurement of the same taps gives.
pub fn reference_rows_px(lines: &[&[[f64; 2]]]) -> Vec<f64> {
    let ends: Vec<[f64; 2]> = lines
        .iter()
        .filter_map(|l| Some([l.first()?[0], l.last()?[0]]))
        .collect();
    let lo = ends.iter().map(|e| e[0]).fold(f64::NEG_INFINITY, f64::max);
    let hi = ends.iter().map(|e| e[1]).fold(f64::INFINITY, f64::min);
    let u_ref = if lo <= hi {
        0.5 * (lo + hi)
    } else {
        let a = ends.iter().map(|e| e[0]).fold(f64::INFINITY, f64::min);
        let b = ends.iter().map(|e| e[1]).fold(f64::NEG_INFINITY, f64::max);
        0.5 * (a + b)
    };
    lines
        .iter()
        .map(|l| match (l.first(), l.last()) {
            (Some(f), _) if u_ref <= f[0] => f[1],
            (_, Some(e)) if u_ref >= e[0] => e[1],
            _ => v_at(l, u_ref).unwrap_or(f64::NAN),
        })
        .collect()
}

/// Orders the detections (conductors top down, then the rest by row), marks the ground wire
/// and names everything.
fn label_and_name(out: &mut Detections, cfg: &DetectConfig) {
    let found = &mut out.conductors;
    let lines: Vec<&[[f64; 2]]> = found.iter().map(|d| d.centreline_px.as_slice()).collect();
    let rows = reference_rows_px(&lines);
    let mut idx: Vec<usize> = (0..found.len()).collect();
    idx.sort_by(|&a, &b| {
        let ca = found[a].label == Label::NotConductor;
        let cb = found[b].label == Label::NotConductor;
        ca.cmp(&cb).then(rows[a].total_cmp(&rows[b]))
    });
    let mut sorted: Vec<Detection> = idx.iter().map(|&i| found[i].clone()).collect();
    let conductors = sorted
        .iter()
        .filter(|d| d.label != Label::NotConductor)
        .count();
    // The topmost conductor is the earth wire when it is clearly lighter than every phase
    // below it (a thinner wire: its ink, darkness integrated across it, scales with its
    // diameter). Two conductors alone are not enough to tell a thinner wire from a farther one.
    if conductors >= 3 {
        let top_ink = sorted[0].features.ink;
        let lightest_below = sorted[1..conductors]
            .iter()
            .map(|d| d.features.ink)
            .fold(f64::INFINITY, f64::min);
        if top_ink < cfg.ground_wire_ink_ratio * lightest_below {
            sorted[0].label = Label::GroundWire;
            sorted[0].reason = format!(
                "topmost conductor, its ink {:.2} is {:.0} % of the lightest phase's: a thinner earth wire",
                top_ink,
                100.0 * top_ink / lightest_below
            );
        }
    }
    let ground = (sorted.first().map(|d| d.label) == Some(Label::GroundWire)).then_some(0);
    let order: Vec<usize> = (0..conductors).collect();
    if let Ok(naming) = Naming::assign(&order, None, ground) {
        for (d, name) in sorted.iter_mut().zip(naming.names) {
            d.name = name;
        }
    }
    for (k, d) in sorted[conductors..].iter_mut().enumerate() {
        d.name = format!("x{}", k + 1);
    }
    *found = sorted;
}

#[cfg(test)]
mod tests;
