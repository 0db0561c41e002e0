//! The weight-free default backend (`--segmenter line`): a thin-conductor tracker.
//!
//! **Init** (frame 0, from the adsorbed tap): the prompt is taken as it is when it lies on a
//! line (it is an adsorbed centre; re-adsorbing could move it to a stronger line nearby), else
//! adsorbed; the conductor's look (width, contrast, noise, and how many columns to average
//! for the line to stand out of the noise) is measured, and the conductor is followed both
//! ways across the image ([`gallop_imgproc::trace`], which also comes out of shallow crossings
//! on the right line). A bundle (a 500 kV phase: two or four sub-conductors a few pixels
//! apart) is recognised in the cross-section and tracked as one object centred on the
//! bundle ([`gallop_imgproc::bundle`]); a prompt at the bundle's centre, in the sky between
//! the sub-lines, starts on the nearest sub-line ([`gallop_imgproc::bundle::bundle_around`]).
//! The sub-lines' spread and the conductor's imaged width are measured along the trace and
//! modelled as growing linearly along the image (both are inversely proportional to the
//! distance, which changes along the span). A robust smooth curve through the followed centres is
//! the first centreline; it is the global anchor of the memory ([`crate::memory`]).
//!
//! **Track** (every analysed frame): the memory predicts the centreline; only a band of
//! +-r rows around the prediction is read (r from the recent prediction error: a few pixels
//! when galloping is smooth, wider after shake or loss), so the cost is O(width x r), not
//! O(frame). In the band, each column's bar response matched to the remembered width (for a
//! bundle: the weakest of its sub-lines', so a position one sub-line off does not match) is
//! averaged along the predicted direction over a few columns (more at night), local maxima
//! above a threshold (a share of the remembered contrast and a multiple of this frame's
//! noise) become candidates, weighted by a Gaussian prior around the prediction (so a
//! crossing conductor in the band loses). A robust smooth curve through the best candidates,
//! a re-selection of the candidate nearest to it in each column, and a final fit give the
//! centreline; where that curve parts from the prediction moved by a smooth (cubic)
//! displacement and the latter lies on a line, the latter guides the re-selection (a
//! neighbour whose crossing sweeps along the image would otherwise pull the curve over).
//! The share of expected columns that hold the conductor is its support.
//!
//! **Presence**: support below `min_support` means the conductor is not visible (occluded,
//! out of view): `present = false`, the memory is not updated, and the search widens around
//! where it has been seen (the memory's mean and spread) until it is found again, with a
//! stricter support, which counts as a re-acquisition.
//!
//! **Mask**: the centreline painted by the simulator's label rule (pixels within max(w/2,
//! 0.5) px of the centreline, w the de-blurred width; each sub-line of a bundle) in the
//! supported columns and across gaps of up to `bridge_gap_cols` (snow flakes), touching only
//! those pixels of the zeroed frame-size mask, and on to the image border where the line
//! leaves the frame just beyond its last supported column. Longer gaps (occluders) are left
//! to the occlusion stage, which bridges the centreline but not the visible mask. A single
//! conductor at least 3 px wide (close range) has its width measured from its two edges in
//! each of up to 64 columns per frame, and painted from a robust quadratic in the column
//! through the samples of every remembered frame (the width profile): at close range the
//! width changes by a quarter across the frame, not linearly, and the raw IoU of a 4-8 px
//! line is decided by where its edges are painted.
//!
//! With `memory: false` the tracker is the single-frame baseline of the paper's Table 3: every
//! frame is handled like frame 0 from the original taps, with nothing carried over.

mod init;
mod paint;
#[cfg(test)]
mod tests;
mod track;
mod width;

use paint::{paint, Bridges};
use width::*;

use crate::memory::{FrameMemory, MemoryBank};
use crate::{PointPrompt, SegmentError, SegmentOutput, Segmenter, SegmenterFactory};
use gallop_capture::{Frame, LumaImage};
use gallop_imgproc::adsorb::look_of;
use gallop_imgproc::adsorb::{adsorb, AdsorbConfig, Adsorbed};
use gallop_imgproc::bundle::{bar_between, bundle_around, detect_bundle, min_gap, valley_share};
use gallop_imgproc::curve::{Curve, CurveModel};
use gallop_imgproc::ridge::LineMeasure;
use gallop_imgproc::ridge::{column_response, Bar, Polarity};
use gallop_imgproc::trace::{look_with_width, Flip, Followed, Follower, LineLook, TraceConfig};
use image::GrayImage;

/// Settings of the line tracker; [`Default`] gives the tuned defaults (N = 6 as the paper).
#[derive(Debug, Clone, PartialEq)]
pub struct LineConfig {
    /// N: recent frames kept in memory besides the anchor(s) (paper: 6).
    pub memory_frames: usize,
    /// `false`: single-frame mode, no memory at all (the paper's "no memory" row).
    pub memory: bool,
    /// Smallest half height of the search band, px.
    pub search_min_px: f64,
    /// Largest half height of the search band, px.
    pub search_max_px: f64,
    /// Band half height per px of recent prediction error.
    pub search_gain: f64,
    /// Band half height while the memory holds fewer than three frames (motion unknown).
    pub search_startup_px: f64,
    /// Smallest standard deviation of the Gaussian prior around the prediction, px.
    pub prior_sigma_min_px: f64,
    /// Candidates need this share of the remembered contrast...
    pub min_rel_contrast: f32,
    /// ...and this many noise standard deviations.
    pub min_snr: f32,
    /// Share of the expected columns that must hold the conductor for it to be present.
    pub min_support: f64,
    /// The same share needed to re-acquire a lost conductor.
    pub reacquire_support: f64,
    /// Candidates within this distance of the robust curve are re-selected, px (at least
    /// half the width).
    pub inlier_px: f64,
    /// Gaps of at most this many columns are painted into the mask.
    pub bridge_gap_cols: u32,
    /// The centreline model fitted each frame.
    pub fit: CurveModel,
    /// Standard deviation of the optics' blur (PSF and pixel together), px: the measured
    /// profile width is de-blurred by it to get the conductor's width for the mask.
    pub blur_px: f64,
    /// Adsorption settings (init, correction, and every frame in single-frame mode).
    pub adsorb: AdsorbConfig,
    /// Follower settings (init).
    pub trace: TraceConfig,
    /// How far past a gap the init trace of a single conductor looks for its continuation,
    /// of its own polarity or the other, px (see [`FAR_GAP_COLS`]); 0: it does not.
    pub far_gap_cols: usize,
}

/// The polarity a conductor shows along the image: one, or one each side of the column
/// where a partly lit wire turns (see [`Follower::follow_both_flipping`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Polarities {
    left: Polarity,
    right: Polarity,
    /// Columns from here on show `right`, px.
    turn_u_px: f64,
}

impl Polarities {
    /// The same polarity everywhere.
    pub(super) fn one(p: Polarity) -> Polarities {
        Polarities {
            left: p,
            right: p,
            turn_u_px: f64::INFINITY,
        }
    }

    /// `seed`'s polarity up to the turn `flip`, the other beyond it.
    pub(super) fn turning(seed: Polarity, flip: &Flip) -> Polarities {
        let other = flip.look.polarity;
        let (left, right) = if flip.dir > 0 {
            (seed, other)
        } else {
            (other, seed)
        };
        Polarities {
            left,
            right,
            turn_u_px: flip.u_px,
        }
    }

    /// The polarity at column `u_px`.
    pub(super) fn at(&self, u_px: f64) -> Polarity {
        if u_px < self.turn_u_px {
            self.left
        } else {
            self.right
        }
    }
}

/// How far past a gap the init trace of a single conductor looks for its continuation, px: a
/// clamp or a sleeve on a wire filmed from close up is a few wire diameters thick and
/// hundreds of pixels long (`wide-fittings`' clamp: 115 px on a 9 px wire), a partly lit
/// wire is unseen where it turns from brighter than the sky to darker (`bright-wire`: about
/// 120 px), and the tracker's own search reaches only 96 px beyond what it has seen, so a
/// part of the wire first missed beyond either is never found. Not for a bundle's sub-line:
/// resumed past a gap it may come out on a neighbouring sub-line (`suqian` seed 1's upper
/// phase read 1.626 m for 1.600 with it, 1.616 without).
pub const FAR_GAP_COLS: usize = 320;

impl Default for LineConfig {
    fn default() -> Self {
        LineConfig {
            memory_frames: 6,
            memory: true,
            search_min_px: 6.0,
            search_max_px: 60.0,
            search_gain: 3.0,
            search_startup_px: 24.0,
            prior_sigma_min_px: 2.5,
            min_rel_contrast: 0.3,
            min_snr: 3.5,
            min_support: 0.2,
            reacquire_support: 0.35,
            inlier_px: 1.5,
            bridge_gap_cols: 24,
            fit: CurveModel::Spline {
                intervals: 16,
                smoothing: 1e-3,
            },
            blur_px: 0.75,
            adsorb: AdsorbConfig::default(),
            trace: TraceConfig::default(),
            far_gap_cols: FAR_GAP_COLS,
        }
    }
}

impl LineConfig {
    /// The single-frame, no-memory baseline with otherwise the same settings.
    pub fn single_frame() -> Self {
        LineConfig {
            memory: false,
            memory_frames: 0,
            ..LineConfig::default()
        }
    }

    /// Checks the settings, naming the field at fault.
    pub fn validate(&self) -> Result<(), SegmentError> {
        let bad = |message: String| {
            Err(SegmentError::Settings {
                stage: "line tracker",
                message,
            })
        };
        if self.memory && self.memory_frames == 0 {
            return bad(
                "memory_frames = 0 with memory on (use memory: false for no memory)".into(),
            );
        }
        if !(self.search_min_px > 0.0 && self.search_max_px >= self.search_min_px) {
            return bad(format!(
                "search_min_px = {}, search_max_px = {} (need 0 < min <= max)",
                self.search_min_px, self.search_max_px
            ));
        }
        if !(0.0..=1.0).contains(&self.min_support)
            || !(0.0..=1.0).contains(&self.reacquire_support)
        {
            return bad(format!(
                "min_support = {}, reacquire_support = {} (must be 0..=1)",
                self.min_support, self.reacquire_support
            ));
        }
        Ok(())
    }
}

/// Makes [`LineTracker`]s.
#[derive(Debug, Clone, Default)]
pub struct LineFactory {
    /// Settings given to every tracker.
    pub config: LineConfig,
}

impl LineFactory {
    /// A factory with the given settings.
    pub fn new(config: LineConfig) -> Self {
        LineFactory { config }
    }
}

impl SegmenterFactory for LineFactory {
    fn name(&self) -> &'static str {
        "line"
    }

    fn create(&self, object_id: usize) -> Result<Box<dyn Segmenter>, SegmentError> {
        self.config.validate()?;
        Ok(Box::new(LineTracker::new(self.config.clone(), object_id)))
    }
}

/// Pixel points `[u, v]`.
type Points = Vec<[f64; 2]>;

/// A candidate centre in one column.
#[derive(Debug, Clone, Copy)]
struct Cand {
    v: f64,
    strength: f32,
}

/// What the tracker found on one frame (before deciding presence).
#[derive(Debug, Clone)]
struct Found {
    curve: Curve,
    /// Selected centre per supported column.
    cols: Vec<(u32, f64)>,
    contrast: f32,
    expected_cols: usize,
    /// This frame's width samples (`[u_px, width_px]`; empty when only the median is measured).
    width_samples: Vec<[f64; 2]>,
}

/// The line tracker for one conductor.
#[derive(Debug, Clone)]
pub struct LineTracker {
    cfg: LineConfig,
    object_id: usize,
    size: Option<(u32, u32)>,
    positives: Vec<[f64; 2]>,
    negatives: Vec<[f64; 2]>,
    polarity: Polarities,
    /// Columns where the init trace resumed past a far gap (a fitting on the wire, or where
    /// a partly lit wire turns and matches the sky): the wire runs through them, and the
    /// mask is painted across them (see [`paint`]).
    far_gaps: Vec<[f64; 2]>,
    /// Columns averaged each side along the predicted curve (from the look at init).
    smooth_k: u32,
    /// Rows of the sub-conductors relative to the tracked centre (`[0]` for a single one).
    sub_offsets: Vec<f64>,
    /// Column where `sub_offsets` were measured, and their relative growth per column: a
    /// bundle's sub-lines spread as the span comes nearer to the camera.
    sub_u0: f64,
    sub_growth_per_px: f64,
    /// Column at which the remembered width holds, and its relative growth per column (the
    /// imaged width, like a bundle's spread, is inversely proportional to the distance).
    width_u0: f64,
    width_growth_per_px: f64,
    /// Set at init for a single conductor at least [`EDGE_MIN_WIDTH_PX`] wide: its width is
    /// measured from its edges, column by column, and painted from the width profile.
    half_depth: Option<HalfDepthTable>,
    /// The width along the image, fitted to the memory's width samples.
    width_profile: Option<WidthProfile>,
    memory: MemoryBank,
    pred_err_px: f64,
    lost_for: usize,
    reacquisitions: usize,
    last_confidence: f32,
    // Scratch buffers reused every frame (no per-frame allocation besides the mask).
    band: Vec<f32>,
    smooth: Vec<f32>,
    pred: Vec<f64>,
    col_scratch: Vec<f32>,
    col_out: Vec<f32>,
    cands: Vec<[Option<Cand>; 3]>,
}

impl LineTracker {
    /// A tracker for object `object_id` (used in messages).
    pub fn new(cfg: LineConfig, object_id: usize) -> Self {
        let n = cfg.memory_frames;
        LineTracker {
            cfg,
            object_id,
            size: None,
            positives: Vec::new(),
            negatives: Vec::new(),
            polarity: Polarities::one(Polarity::Dark),
            far_gaps: Vec::new(),
            smooth_k: 2,
            sub_offsets: vec![0.0],
            sub_u0: 0.0,
            sub_growth_per_px: 0.0,
            width_u0: 0.0,
            width_growth_per_px: 0.0,
            half_depth: None,
            width_profile: None,
            memory: MemoryBank::new(n),
            pred_err_px: 0.0,
            lost_for: 0,
            reacquisitions: 0,
            last_confidence: 0.0,
            band: Vec::new(),
            smooth: Vec::new(),
            pred: Vec::new(),
            col_scratch: Vec::new(),
            col_out: Vec::new(),
            cands: Vec::new(),
        }
    }

    /// The spread of the bundle's sub-lines at column `u` relative to `sub_offsets`.
    fn sub_scale(&self, u: f64) -> f64 {
        sub_scale(self.sub_u0, self.sub_growth_per_px, u)
    }

    /// The imaged width at column `u` relative to the remembered one.
    fn width_scale(&self, u: f64) -> f64 {
        sub_scale(self.width_u0, self.width_growth_per_px, u)
    }

    /// The conductor's width at column `u`, px: from the width profile where there is one,
    /// else `width_px` (the remembered median) grown along the image.
    fn width_at(&self, u: f64, width_px: f64) -> f64 {
        match &self.width_profile {
            Some(p) => p.at(u),
            None => width_px * self.width_scale(u),
        }
    }

    /// The sub-line offsets where they are closest together in `[u_a, u_b]`.
    fn sub_offsets_tightest(&self, u_a: f64, u_b: f64) -> Vec<f64> {
        let s = self.sub_scale(u_a).min(self.sub_scale(u_b));
        self.sub_offsets.iter().map(|o| o * s).collect()
    }

    /// How many times the conductor was found again after being lost.
    pub fn reacquisitions(&self) -> usize {
        self.reacquisitions
    }

    /// Frames since the conductor was last seen (0 while tracked).
    pub fn lost_for(&self) -> usize {
        self.lost_for
    }

    /// The memory bank (anchor and recent frames).
    pub fn memory(&self) -> &MemoryBank {
        &self.memory
    }

    /// The conductor's polarity at column `u_px`, as measured at init.
    pub fn polarity_at(&self, u_px: f64) -> Polarity {
        self.polarity.at(u_px)
    }

    fn check_frame(&self, frame: &Frame) -> Result<(), SegmentError> {
        crate::check_frame_size(self.size, frame)
    }

    fn split_prompts(
        &self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<(Points, Points), SegmentError> {
        let (w, h) = (frame.width() as f64, frame.height() as f64);
        let mut pos = Vec::new();
        let mut neg = Vec::new();
        for (i, p) in prompts.iter().enumerate() {
            if !(p.u_px.is_finite() && p.v_px.is_finite()) {
                return Err(SegmentError::PromptNotFinite {
                    conductor: Some(self.object_id),
                    prompt: i,
                    u_px: p.u_px,
                    v_px: p.v_px,
                });
            }
            if p.u_px < -0.5 || p.v_px < -0.5 || p.u_px > w - 0.5 || p.v_px > h - 0.5 {
                return Err(SegmentError::PromptOutside {
                    conductor: Some(self.object_id),
                    prompt: i,
                    u_px: p.u_px,
                    v_px: p.v_px,
                    width: frame.width(),
                    height: frame.height(),
                });
            }
            if p.positive {
                pos.push([p.u_px, p.v_px]);
            } else {
                neg.push([p.u_px, p.v_px]);
            }
        }
        if pos.is_empty() {
            return Err(SegmentError::NoPositivePrompt {
                conductor: Some(self.object_id),
            });
        }
        Ok((pos, neg))
    }
    fn remember(&mut self, frame: &Frame, found: &Found, width_px: f64, anchor: bool) {
        let first = found.cols.first().map_or(0.0, |c| c.0 as f64);
        let last = found.cols.last().map_or(0.0, |c| c.0 as f64);
        let m = FrameMemory {
            frame_index: frame.index,
            t_s: frame.t_s,
            curve: found.curve.clone(),
            u_range: [first, last],
            width_px,
            width_samples: found.width_samples.clone(),
            contrast: found.contrast,
            support: found.cols.len() as f64 / found.expected_cols.max(1) as f64,
        };
        if anchor {
            self.memory.add_anchor(m);
        } else {
            self.memory.push(m);
        }
    }

    fn start(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
        correction: bool,
    ) -> Result<SegmentOutput, SegmentError> {
        self.cfg.validate()?;
        if !correction {
            self.size = Some((frame.width(), frame.height()));
        }
        let (pos, neg) = self.split_prompts(frame, prompts)?;
        let luma = frame.luma();
        let mut negatives = if correction {
            self.negatives.clone()
        } else {
            Vec::new()
        };
        negatives.extend(neg);
        let (found, width) =
            self.detect(luma, &pos, &negatives)
                .map_err(|reason| SegmentError::NotFound {
                    conductor: self.object_id,
                    frame: frame.index,
                    reason,
                })?;
        self.positives = pos;
        self.negatives = negatives;
        if !correction {
            self.memory.clear();
        }
        self.remember(frame, &found, width, true);
        self.lost_for = 0;
        self.pred_err_px = 0.0;
        Ok(self.output(frame, &found, width, 1.0))
    }

    fn output(
        &mut self,
        frame: &Frame,
        found: &Found,
        width_px: f64,
        support: f64,
    ) -> SegmentOutput {
        let mask = paint(
            frame.width(),
            frame.height(),
            &found.curve,
            &found.cols,
            Bridges {
                gap_cols: self.cfg.bridge_gap_cols,
                across: &self.far_gaps,
            },
            SubRows {
                offsets: &self.sub_offsets,
                scale: &|u| self.sub_scale(u),
                width_at: &|u| self.width_at(u, width_px),
            },
        );
        let resid = rms_residual(&found.curve, &found.cols);
        let confidence = (support.clamp(0.0, 1.0) / (1.0 + resid)) as f32;
        self.last_confidence = confidence;
        SegmentOutput {
            mask,
            confidence,
            present: true,
        }
    }

    /// One frame of the single-frame baseline: detection from the original taps.
    fn track_single(&mut self, frame: &Frame) -> SegmentOutput {
        let luma = frame.luma();
        let pos = self.positives.clone();
        let neg = self.negatives.clone();
        match self.detect(luma, &pos, &neg) {
            Ok((found, width)) => {
                let s = found.cols.len() as f64 / frame.width() as f64;
                self.output(frame, &found, width, s.min(1.0))
            }
            Err(_) => SegmentOutput::absent(frame.width(), frame.height()),
        }
    }
}

impl Segmenter for LineTracker {
    fn name(&self) -> &'static str {
        "line"
    }

    fn init(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<SegmentOutput, SegmentError> {
        self.reacquisitions = 0;
        self.start(frame, prompts, false)
    }

    fn correct(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<SegmentOutput, SegmentError> {
        self.check_frame(frame)?;
        self.start(frame, prompts, true)
    }

    fn track(&mut self, frame: &Frame) -> Result<SegmentOutput, SegmentError> {
        self.check_frame(frame)?;
        Ok(if self.cfg.memory {
            self.track_memory(frame)
        } else {
            self.track_single(frame)
        })
    }
}

/// The bar tracking uses: matched to the conductor's width, and for a bundle with flanks
/// that fit between its sub-lines (else each sub-line's neighbours darken its flanks and the
/// weakest sub-line, which decides the bundle's response, would hardly respond).
fn tracking_bar(width_px: f64, offsets: &[f64]) -> Bar {
    let bar = Bar::for_width(width_px.max(1.0));
    let spacing = offsets
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min);
    if !spacing.is_finite() {
        return bar;
    }
    let room = ((spacing - 1.0) / 2.0).floor() as i64 - bar.half_inner as i64 - bar.gap as i64;
    Bar {
        side: room.clamp(1, bar.side as i64) as u32,
        ..bar
    }
}

/// Median over the traced columns of the conductor's response (the weakest sub-line's for a
/// bundle) at the traced rows, with `bar`.
fn tracking_contrast(
    luma: &LumaImage,
    curve: &Curve,
    cols: &[(u32, f64)],
    bar: Bar,
    t: &LineTracker,
) -> Option<f32> {
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mut vals = Vec::new();
    let step = (cols.len() / 200).max(1);
    for &(u, _) in cols.iter().step_by(step) {
        let c = curve.eval(u as f64);
        let mut weakest = f32::INFINITY;
        let scale = t.sub_scale(u as f64);
        for &o in &t.sub_offsets {
            let row = (c + o * scale).round() as i64;
            column_response(
                luma,
                u,
                row - 1,
                row + 1,
                bar,
                t.polarity.at(u as f64),
                &mut scratch,
                &mut out,
            );
            weakest = weakest.min(out.iter().copied().fold(f32::NEG_INFINITY, f32::max));
        }
        if weakest.is_finite() {
            vals.push(weakest as f64);
        }
    }
    if vals.len() < 5 {
        return None;
    }
    let m = gallop_imgproc::stats::median_in_place(&mut vals);
    (m > 0.0).then_some(m as f32)
}

/// Relative spread of a bundle's sub-lines at column `u`, from their spread at `u0` and its
/// growth per column (kept within half to twice).
fn sub_scale(u0: f64, growth_per_px: f64, u: f64) -> f64 {
    (1.0 + growth_per_px * (u - u0)).clamp(0.5, 2.0)
}

/// RMS distance of the selected centres from the curve, px.
fn rms_residual(curve: &Curve, cols: &[(u32, f64)]) -> f64 {
    if cols.is_empty() {
        return 0.0;
    }
    let ss: f64 = cols
        .iter()
        .map(|&(u, v)| (v - curve.eval(u as f64)).powi(2))
        .sum();
    (ss / cols.len() as f64).sqrt()
}
