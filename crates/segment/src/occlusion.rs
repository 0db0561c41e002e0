//! Occlusion and crossing correction, a stage after any backend (the paper's
//! `if OcclusionDetected(mask_t): HoughCorrection(mask_t, mask_t-1)`, §3.4.3).
//!
//! It sees all conductors' masks of a frame together and keeps, per conductor, a small
//! memory of clean frames (the first as anchor plus the last N, like the trackers): the
//! per-column centre of the mask, its area, its confidence. Per frame it
//!
//! 1. **attributes pixels where conductors cross**: each conductor's mask centres are fitted
//!    with a robust smooth curve (a run swallowed from a neighbour is an outlier to it); a
//!    column run that lies on another conductor's curve and off its own is moved to that
//!    conductor, and a run spanning two separated curves is split between them. For the line
//!    backend this rarely fires (its masks are curves already); for a learned backend that
//!    lumps two conductors together near a crossing it is what keeps IoU and identity;
//! 2. **refuses duplicates**: two tracks that were apart and now lie on the same pixels mean
//!    one tracker jumped to its neighbour (the ID switch of the paper's Table 4); the one that
//!    moved more from its own memory is marked not present for this frame;
//! 3. **detects occlusion** against memory: a gap inside the expected column extent longer
//!    than `gap_cols`, the area below `area_drop` x the remembered median, or the confidence
//!    below `score_drop` x the remembered median;
//! 4. **bridges the occluded span with a curve prior**: the most recent clean frame that saw
//!    those columns gives the shape (sag, perspective), and the displacement from it measured
//!    on the visible columns, fitted by a low-order polynomial (galloping modes are smooth
//!    along the span), carries it across the gap. Without such a frame, the straight line
//!    through the visible ends (what a Hough line gives) is used. The bridge is returned as
//!    centre points for the contour stage ([`Corrected::prior_px`]); the simulator's truth
//!    masks leave hidden pixels out, so by default they are not painted into the mask
//!    (`paint_bridge` paints them, as the paper's corrected masks do).

use crate::SegmentOutput;
use gallop_capture::Frame;
use gallop_imgproc::columns::{MaskColumns, Run};
use gallop_imgproc::curve::{Curve, CurveModel};
use gallop_imgproc::stats::median_in_place;
use std::collections::VecDeque;

/// Settings of the occlusion / crossing stage.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct OcclusionConfig {
    /// Clean frames remembered per conductor besides the anchor.
    pub memory_frames: usize,
    /// A gap of more columns than this inside the expected extent is an occlusion.
    pub gap_cols: u32,
    /// An area below this fraction of the remembered median is an occlusion.
    pub area_drop: f64,
    /// A confidence below this fraction of the remembered median is an occlusion.
    pub score_drop: f32,
    /// Produce the curve prior across occluded spans.
    pub bridge: bool,
    /// Also paint the bridge into the mask.
    pub paint_bridge: bool,
    /// Re-attribute pixels between conductors.
    pub attribution: bool,
    /// Two tracks closer than this (median over shared columns, px) are duplicates.
    pub duplicate_px: f64,
    /// Degree of the displacement polynomial carried across a gap.
    pub displacement_order: usize,
}

impl Default for OcclusionConfig {
    fn default() -> Self {
        OcclusionConfig {
            memory_frames: 6,
            gap_cols: 8,
            area_drop: 0.8,
            score_drop: 0.6,
            bridge: true,
            paint_bridge: false,
            attribution: true,
            duplicate_px: 2.0,
            displacement_order: 3,
        }
    }
}

/// What the stage did to one conductor on one frame.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct OcclusionReport {
    /// Occlusion detected (or the conductor absent).
    pub occluded: bool,
    /// Longest gap inside the expected extent, columns.
    pub longest_gap_cols: u32,
    /// Area over the remembered median (1 with no memory yet).
    pub area_ratio: f64,
    /// Columns bridged by the prior.
    pub bridged_cols: usize,
    /// Pixels moved to this conductor from another.
    pub gained_px: usize,
    /// Pixels moved away to another conductor.
    pub lost_px: usize,
    /// This track was found on top of another and suppressed.
    pub duplicate: bool,
}

/// The stage's output for one conductor: what the contour stage needs.
#[derive(Debug, Clone)]
pub struct Corrected {
    /// The (corrected) visible mask as column runs.
    pub columns: MaskColumns,
    /// Centre points `[u, v]` across occluded spans (the curve prior), increasing u.
    pub prior_px: Vec<[f64; 2]>,
    /// What was done.
    pub report: OcclusionReport,
}

/// One remembered clean frame of one conductor.
#[derive(Debug, Clone)]
struct Snapshot {
    /// Mask centre per column (NaN where the mask has none).
    centres: Vec<f32>,
    extent: (u32, u32),
    area: usize,
    confidence: f32,
}

#[derive(Debug, Clone, Default)]
struct TrackMemory {
    anchor: Option<Snapshot>,
    recent: VecDeque<Snapshot>,
}

impl TrackMemory {
    fn all(&self) -> impl Iterator<Item = &Snapshot> {
        self.anchor.iter().chain(self.recent.iter())
    }

    fn last(&self) -> Option<&Snapshot> {
        self.recent.back().or(self.anchor.as_ref())
    }
}

/// The occlusion / crossing stage for one set of conductors (in click order).
#[derive(Debug, Clone)]
pub struct OcclusionStage {
    cfg: OcclusionConfig,
    tracks: Vec<TrackMemory>,
}

impl OcclusionStage {
    /// A stage for `n` conductors.
    pub fn new(cfg: OcclusionConfig, n: usize) -> Self {
        OcclusionStage {
            cfg,
            tracks: vec![TrackMemory::default(); n],
        }
    }

    /// Corrects the backends' outputs of one frame in place (masks and presence) and returns,
    /// per conductor, the column runs and the curve prior for the contour stage.
    pub fn apply(&mut self, frame: &Frame, outputs: &mut [SegmentOutput]) -> Vec<Corrected> {
        let _ = frame;
        if self.tracks.len() < outputs.len() {
            self.tracks.resize(outputs.len(), TrackMemory::default());
        }
        let n = outputs.len();
        let mut cols: Vec<MaskColumns> = outputs
            .iter()
            .map(|o| {
                if o.present {
                    MaskColumns::from_mask(&o.mask)
                } else {
                    MaskColumns::from_pixels(o.mask.width(), o.mask.height(), &[])
                }
            })
            .collect();
        let mut reports = vec![OcclusionReport::default(); n];

        // 1. Pixel attribution between conductors.
        let refs: Vec<Option<Curve>> = (0..n)
            .map(|i| {
                (outputs[i].present)
                    .then(|| reference_curve(&cols[i], self.tracks[i].last()))
                    .flatten()
            })
            .collect();
        if self.cfg.attribution && n > 1 && any_close(&cols, &refs) {
            let changed = attribute(&mut cols, &refs, &mut reports);
            for i in 0..n {
                if changed[i] {
                    outputs[i].mask = cols[i].to_mask();
                }
            }
        }

        // 2. Duplicates.
        let centres: Vec<Vec<f32>> = (0..n)
            .map(|i| column_centres(&cols[i], refs[i].as_ref()))
            .collect();
        for j in 1..n {
            for i in 0..j {
                if !(outputs[i].present && outputs[j].present) {
                    continue;
                }
                let Some(now) = median_distance(&centres[i], &centres[j]) else {
                    continue;
                };
                let before = match (self.tracks[i].last(), self.tracks[j].last()) {
                    (Some(a), Some(b)) => median_distance(&a.centres, &b.centres),
                    _ => None,
                };
                if now < self.cfg.duplicate_px
                    && before.is_some_and(|b| b > 3.0 * self.cfg.duplicate_px)
                {
                    // The one that moved more from its own memory jumped.
                    let moved = |k: usize| {
                        self.tracks[k]
                            .last()
                            .and_then(|s| median_distance(&s.centres, &centres[k]))
                            .unwrap_or(0.0)
                    };
                    let jumper = if moved(i) > moved(j) { i } else { j };
                    outputs[jumper].present = false;
                    outputs[jumper].mask.fill(0);
                    cols[jumper] = MaskColumns::from_pixels(
                        outputs[jumper].mask.width(),
                        outputs[jumper].mask.height(),
                        &[],
                    );
                    reports[jumper].duplicate = true;
                }
            }
        }

        // 3-4. Occlusion detection and bridging.
        let mut result = Vec::with_capacity(n);
        for i in 0..n {
            let mem = &self.tracks[i];
            let mut report = std::mem::take(&mut reports[i]);
            let mut prior_px = Vec::new();
            if !outputs[i].present {
                report.occluded = true;
                report.area_ratio = 0.0;
            } else {
                let c = column_centres(&cols[i], refs[i].as_ref());
                let area = cols[i].area_px();
                let expected = expected_extent(mem, &c);
                let gaps = gaps_in(&c, expected);
                report.longest_gap_cols = gaps.iter().map(|g| g.1 - g.0 + 1).max().unwrap_or(0);
                let med_area =
                    median_in_place(&mut mem.all().map(|s| s.area as f64).collect::<Vec<_>>());
                let med_conf = median_in_place(
                    &mut mem.all().map(|s| s.confidence as f64).collect::<Vec<_>>(),
                ) as f32;
                report.area_ratio = if med_area > 0.0 {
                    area as f64 / med_area
                } else {
                    1.0
                };
                report.occluded = report.longest_gap_cols > self.cfg.gap_cols
                    || (med_area > 0.0 && report.area_ratio < self.cfg.area_drop)
                    || (med_conf > 0.0 && outputs[i].confidence < self.cfg.score_drop * med_conf);
                if report.occluded && self.cfg.bridge {
                    for &(g0, g1) in gaps.iter().filter(|g| g.1 - g.0 + 1 > self.cfg.gap_cols) {
                        prior_px.extend(bridge(mem, &c, g0, g1, self.cfg.displacement_order));
                    }
                    report.bridged_cols = prior_px.len();
                    if self.cfg.paint_bridge && !prior_px.is_empty() {
                        let half = (0.5 * typical_run(&cols[i])).max(0.5);
                        paint_points(&mut outputs[i].mask, &prior_px, half);
                        cols[i] = MaskColumns::from_mask(&outputs[i].mask);
                    }
                }
                // Only clean frames teach the memory what the conductor looks like.
                if !report.occluded {
                    let (lo, hi) = cols[i].u_extent().unwrap_or((0, 0));
                    let snap = Snapshot {
                        centres: c,
                        extent: (lo, hi),
                        area,
                        confidence: outputs[i].confidence,
                    };
                    let mem = &mut self.tracks[i];
                    if mem.anchor.is_none() {
                        mem.anchor = Some(snap);
                    } else {
                        mem.recent.push_back(snap);
                        while mem.recent.len() > self.cfg.memory_frames {
                            mem.recent.pop_front();
                        }
                    }
                }
            }
            result.push(Corrected {
                columns: std::mem::take(&mut cols[i]),
                prior_px,
                report,
            });
        }
        result
    }
}

/// A robust smooth curve through the mask's column centres (the run nearest to the last
/// remembered centre where a column has several).
fn reference_curve(cols: &MaskColumns, last: Option<&Snapshot>) -> Option<Curve> {
    let (mut u, mut v) = (Vec::new(), Vec::new());
    for x in 0..cols.width() {
        let runs = cols.column(x);
        let hint = last
            .map(|s| s.centres[x as usize])
            .filter(|c| c.is_finite());
        let pick = match hint {
            Some(h) => runs.iter().min_by(|a, b| {
                (a.mid() - h as f64)
                    .abs()
                    .total_cmp(&(b.mid() - h as f64).abs())
            }),
            None => runs.iter().max_by_key(|r| r.len()),
        };
        if let Some(r) = pick {
            u.push(x as f64);
            v.push(r.mid());
        }
    }
    if u.len() < 8 {
        return None;
    }
    let range = [u[0], u[u.len() - 1].max(u[0] + 1.0)];
    // A few hundred columns describe the reference as well as all of them.
    let thin = (u.len() / 400).max(1);
    let u: Vec<f64> = u.into_iter().step_by(thin).collect();
    let v: Vec<f64> = v.into_iter().step_by(thin).collect();
    CurveModel::Spline {
        intervals: 12,
        smoothing: 1e-2,
    }
    .fit_robust(&u, &v, range, 3.0, 0.75, 6)
    .map(|(c, _)| c)
}

/// Per column, the centre of the run nearest to the reference curve (NaN without a run).
fn column_centres(cols: &MaskColumns, reference: Option<&Curve>) -> Vec<f32> {
    (0..cols.width())
        .map(|u| {
            let runs = cols.column(u);
            let pick = match reference {
                Some(c) => {
                    let t = c.eval(u as f64);
                    runs.iter()
                        .min_by(|a, b| (a.mid() - t).abs().total_cmp(&(b.mid() - t).abs()))
                }
                None => runs.iter().max_by_key(|r| r.len()),
            };
            pick.map_or(f32::NAN, |r| r.mid() as f32)
        })
        .collect()
}

/// Median |a - b| over columns where both have a centre, if they share at least a tenth of
/// the shorter one's columns.
fn median_distance(a: &[f32], b: &[f32]) -> Option<f64> {
    let mut d: Vec<f64> = a
        .iter()
        .zip(b)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (x - y).abs() as f64)
        .collect();
    let na = a.iter().filter(|x| x.is_finite()).count();
    let nb = b.iter().filter(|x| x.is_finite()).count();
    if d.len() < 10 || d.len() * 10 < na.min(nb) {
        return None;
    }
    Some(median_in_place(&mut d))
}

/// Whether some conductor's mask comes within a few pixels of another conductor's reference
/// curve (the only place attribution can change anything; usually nowhere).
fn any_close(cols: &[MaskColumns], refs: &[Option<Curve>]) -> bool {
    const NEAR_PX: f64 = 4.0;
    let width = cols[0].width();
    (0..width).any(|u| {
        let targets: Vec<Option<f64>> = refs
            .iter()
            .map(|r| r.as_ref().map(|c| c.eval(u as f64)))
            .collect();
        cols.iter().enumerate().any(|(i, c)| {
            c.column(u).iter().any(|r| {
                targets.iter().enumerate().any(|(j, t)| {
                    j != i
                        && t.is_some_and(|t| {
                            t >= r.v0 as f64 - NEAR_PX && t <= r.v1 as f64 + NEAR_PX
                        })
                })
            })
        })
    })
}

/// Moves runs to the conductor whose reference curve they lie on; splits runs spanning two.
/// Returns which conductors' masks changed.
fn attribute(
    cols: &mut [MaskColumns],
    refs: &[Option<Curve>],
    reports: &mut [OcclusionReport],
) -> Vec<bool> {
    let n = cols.len();
    let mut changed = vec![false; n];
    let width = cols[0].width();
    let height = cols[0].height();
    // Typical half widths, for "on a curve".
    let half: Vec<f64> = cols
        .iter()
        .map(|c| (0.5 * typical_run(c)).max(1.0))
        .collect();
    let mut new_px: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n];
    for u in 0..width {
        let targets: Vec<Option<f64>> = refs
            .iter()
            .map(|r| r.as_ref().map(|c| c.eval(u as f64)))
            .collect();
        for i in 0..n {
            for r in cols[i].column(u) {
                let Some(ti) = targets[i] else {
                    push_run(&mut new_px[i], u, *r);
                    continue;
                };
                // Split a run that covers two separated curves (i's and some j's).
                let mut owner_rows: Vec<(u32, usize)> = Vec::new();
                for v in r.v0..=r.v1 {
                    let vf = v as f64;
                    let di = (vf - ti).abs();
                    let mut owner = i;
                    let mut best = di;
                    for (j, tj) in targets.iter().enumerate() {
                        if j == i {
                            continue;
                        }
                        if let Some(tj) = tj {
                            let dj = (vf - tj).abs();
                            // Only pixels clearly on j's curve and clearly off i's move.
                            if dj + 1.0 < best && dj <= half[j] + 1.0 && di > half[i] + 1.0 {
                                owner = j;
                                best = dj;
                            }
                        }
                    }
                    owner_rows.push((v, owner));
                }
                for (v, owner) in owner_rows {
                    if owner == i {
                        new_px[i].push((u, v));
                    } else {
                        new_px[owner].push((u, v));
                        reports[i].lost_px += 1;
                        reports[owner].gained_px += 1;
                        changed[i] = true;
                        changed[owner] = true;
                    }
                }
            }
        }
    }
    for i in 0..n {
        if changed[i] {
            let px = &mut new_px[i];
            px.sort_by_key(|&(u, v)| (v, u));
            px.dedup();
            cols[i] = MaskColumns::from_pixels(width, height, px);
        }
    }
    changed
}

fn push_run(px: &mut Vec<(u32, u32)>, u: u32, r: Run) {
    for v in r.v0..=r.v1 {
        px.push((u, v));
    }
}

/// Median run length of a mask.
fn typical_run(cols: &MaskColumns) -> f64 {
    let mut l: Vec<f64> = (0..cols.width())
        .flat_map(|u| cols.column(u).iter().map(|r| r.len() as f64))
        .collect();
    median_in_place(&mut l)
}

/// The columns the conductor is expected on: the union of the anchor's and the last clean
/// frame's extents, or this frame's own extent with no memory.
fn expected_extent(mem: &TrackMemory, c: &[f32]) -> (u32, u32) {
    let own = {
        let first = c.iter().position(|x| x.is_finite()).unwrap_or(0) as u32;
        let last = c.iter().rposition(|x| x.is_finite()).unwrap_or(0) as u32;
        (first, last)
    };
    let mut e: Option<(u32, u32)> = None;
    for s in mem.anchor.iter().chain(mem.recent.back()) {
        e = Some(match e {
            None => s.extent,
            Some((a, b)) => (a.min(s.extent.0), b.max(s.extent.1)),
        });
    }
    e.unwrap_or(own)
}

/// Runs of columns without a centre inside `extent`, as inclusive (first, last).
fn gaps_in(c: &[f32], extent: (u32, u32)) -> Vec<(u32, u32)> {
    let mut gaps = Vec::new();
    let mut start: Option<u32> = None;
    for u in extent.0..=extent.1.min(c.len() as u32 - 1) {
        if c[u as usize].is_finite() {
            if let Some(s) = start.take() {
                gaps.push((s, u - 1));
            }
        } else if start.is_none() {
            start = Some(u);
        }
    }
    if let Some(s) = start {
        gaps.push((s, extent.1.min(c.len() as u32 - 1)));
    }
    gaps
}

/// Centre points across the gap `g0..=g1`: the shape of the latest clean frame that saw the
/// gap, moved by the displacement measured on the visible columns; or the straight line
/// through the visible ends.
fn bridge(mem: &TrackMemory, c: &[f32], g0: u32, g1: u32, order: usize) -> Vec<[f64; 2]> {
    let span = (g1 - g0 + 1) as usize;
    let covers = |s: &Snapshot| {
        (g0..=g1)
            .filter(|&u| s.centres[u as usize].is_finite())
            .count()
            * 5
            >= span * 4
    };
    let reference = mem
        .recent
        .iter()
        .rev()
        .chain(mem.anchor.iter())
        .find(|s| covers(s));
    if let Some(s) = reference {
        let (mut u, mut d) = (Vec::new(), Vec::new());
        for (x, (&now, &then)) in c.iter().zip(&s.centres).enumerate() {
            if now.is_finite() && then.is_finite() {
                u.push(x as f64);
                d.push((now - then) as f64);
            }
        }
        if u.len() >= order + 4 {
            let range = [u[0], u[u.len() - 1].max(u[0] + 1.0)];
            let model = CurveModel::Polynomial { order };
            if let Some((fit, _)) = model.fit_robust(&u, &d, range, 3.0, 0.5, 4) {
                return (g0..=g1)
                    .filter(|&x| s.centres[x as usize].is_finite())
                    .map(|x| [x as f64, s.centres[x as usize] as f64 + fit.eval(x as f64)])
                    .collect();
            }
        }
    }
    // Straight line through up to 20 visible centres on each side.
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for x in (0..g0 as usize)
        .rev()
        .filter(|&x| c[x].is_finite())
        .take(20)
    {
        pts.push([x as f64, c[x] as f64]);
    }
    for x in (g1 as usize + 1..c.len())
        .filter(|&x| c[x].is_finite())
        .take(20)
    {
        pts.push([x as f64, c[x] as f64]);
    }
    if pts.len() < 4 {
        return Vec::new();
    }
    let u: Vec<f64> = pts.iter().map(|p| p[0]).collect();
    let v: Vec<f64> = pts.iter().map(|p| p[1]).collect();
    let lo = u.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = u.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let line_model = CurveModel::Polynomial { order: 1 };
    match line_model.fit(&u, &v, &vec![1.0; u.len()], [lo, hi.max(lo + 1.0)]) {
        Some(line) => (g0..=g1).map(|x| [x as f64, line.eval(x as f64)]).collect(),
        None => Vec::new(),
    }
}

fn paint_points(mask: &mut image::GrayImage, pts: &[[f64; 2]], half: f64) {
    let h = mask.height() as i64;
    for p in pts {
        let lo = (p[1] - half).ceil().max(0.0) as i64;
        let hi = ((p[1] + half).floor() as i64).min(h - 1);
        for v in lo..=hi {
            mask.put_pixel(p[0] as u32, v as u32, image::Luma([255]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_imgproc::synth::{draw_scene, frame_from_luma};
    use image::GrayImage;

    fn band_mask(
        w: u32,
        h: u32,
        f: impl Fn(f64) -> f64,
        half: f64,
        skip: std::ops::Range<u32>,
    ) -> GrayImage {
        let mut m = GrayImage::new(w, h);
        for u in (0..w).filter(|u| !skip.contains(u)) {
            let c = f(u as f64);
            for v in 0..h {
                if (v as f64 - c).abs() <= half {
                    m.put_pixel(u, v, image::Luma([255]));
                }
            }
        }
        m
    }

    fn out(mask: GrayImage) -> SegmentOutput {
        SegmentOutput {
            mask,
            confidence: 0.9,
            present: true,
        }
    }

    #[test]
    fn bridges_an_occlusion_with_the_remembered_shape() {
        let frame = frame_from_luma(0, 0.0, &draw_scene(8, 8, &[], 0.0, 0.5, 0));
        let mut stage = OcclusionStage::new(OcclusionConfig::default(), 1);
        // A sagging, galloping conductor: shape s(u) plus a smooth displacement per frame.
        let shape = |u: f64| 100.0 + 60.0 * (u / 640.0) * (1.0 - u / 640.0) * 4.0;
        let disp = |u: f64, k: usize| {
            10.0 * (k as f64 * 0.3).sin() * (std::f64::consts::PI * u / 640.0).sin()
        };
        for k in 0..10 {
            let f = |u: f64| shape(u) + disp(u, k);
            let skip = if k >= 6 { 200..392 } else { 0..0 }; // 30 % hidden from frame 6
            let mut outs = [out(band_mask(640, 240, f, 1.0, skip))];
            let area = outs[0].area_px();
            let c = stage.apply(&frame, &mut outs);
            assert!(outs[0].present);
            if k >= 6 {
                assert!(c[0].report.occluded, "frame {k}");
                assert_eq!(c[0].report.bridged_cols, 192);
                let worst = c[0]
                    .prior_px
                    .iter()
                    .map(|p| (p[1] - f(p[0])).abs())
                    .fold(0.0, f64::max);
                assert!(worst < 1.0, "frame {k}: bridge off by {worst} px");
                // The visible mask is left as it is.
                assert_eq!(outs[0].area_px(), area);
            } else {
                assert!(!c[0].report.occluded, "frame {k}");
                assert!(c[0].prior_px.is_empty());
            }
        }
    }

    #[test]
    fn moves_swallowed_pixels_to_their_conductor() {
        let frame = frame_from_luma(0, 0.0, &draw_scene(8, 8, &[], 0.0, 0.5, 0));
        let mut stage = OcclusionStage::new(OcclusionConfig::default(), 2);
        let fa = |u: f64| 60.0 + 0.2 * u;
        let fb = |u: f64| 140.0 - 0.2 * u;
        // Conductor A's mask also holds B's pixels over columns 150..250 (a backend that
        // lumped the two together near their crossing at u = 200).
        let mut a = band_mask(400, 200, fa, 1.0, 0..0);
        let b_full = band_mask(400, 200, fb, 1.0, 0..0);
        for u in 150..250 {
            for v in 0..200 {
                if b_full.get_pixel(u, v).0[0] > 0 {
                    a.put_pixel(u, v, image::Luma([255]));
                }
            }
        }
        let b = band_mask(400, 200, fb, 1.0, 150..250); // B's own mask misses them
        let mut outs = [out(a), out(b)];
        let c = stage.apply(&frame, &mut outs);
        let off_a = outs[0]
            .mask
            .enumerate_pixels()
            .filter(|(u, v, p)| p.0[0] > 0 && (*v as f64 - fa(*u as f64)).abs() > 3.0)
            .count();
        assert_eq!(off_a, 0, "A keeps none of B's pixels");
        assert!(
            c[1].report.gained_px > 150 && c[0].report.lost_px == c[1].report.gained_px,
            "{:?}",
            c[1].report
        );
        let b_cover = (150..250u32)
            .filter(|&u| outs[1].mask.get_pixel(u, fb(u as f64).round() as u32).0[0] > 0)
            .count();
        // Except right at the crossing, where both curves own the pixels.
        assert!(b_cover >= 90, "B got its columns back: {b_cover}");
    }

    #[test]
    fn a_jump_onto_the_neighbour_is_refused() {
        let frame = frame_from_luma(0, 0.0, &draw_scene(8, 8, &[], 0.0, 0.5, 0));
        let mut stage = OcclusionStage::new(OcclusionConfig::default(), 2);
        let fa = |u: f64| 60.0 + 0.0 * u;
        let fb = |_u: f64| 120.0;
        for k in 0..5 {
            let a = band_mask(300, 200, fa, 1.0, 0..0);
            // On frame 4 tracker B jumps onto A.
            let b = if k == 4 {
                band_mask(300, 200, fa, 1.0, 0..0)
            } else {
                band_mask(300, 200, fb, 1.0, 0..0)
            };
            let mut outs = [out(a), out(b)];
            let c = stage.apply(&frame, &mut outs);
            assert_eq!(outs[1].present, k < 4, "frame {k}");
            assert_eq!(c[1].report.duplicate, k == 4);
            assert!(outs[0].present);
        }
    }
}
