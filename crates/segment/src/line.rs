//! The weight-free default backend (`--segmenter line`): a thin-conductor tracker.
//!
//! **Init** (frame 0, from the adsorbed tap): the prompt is taken as it is when it lies on a
//! line (it is an adsorbed centre; re-adsorbing could move it to a stronger line nearby), else
//! adsorbed; the conductor's look (width, contrast, noise, and how many columns to average
//! for the line to stand out of the noise) is measured, and the conductor is followed both
//! ways across the image ([`gallop_prompt::trace`], which also comes out of shallow crossings
//! on the right line). A bundle (a 500 kV phase: two or four sub-conductors a few pixels
//! apart) is recognised in the cross-section and tracked as one object centred on the
//! bundle ([`gallop_prompt::bundle`]); a prompt at the bundle's centre, in the sky between
//! the sub-lines, starts on the nearest sub-line ([`gallop_prompt::bundle::bundle_around`]).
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

use crate::memory::{FrameMemory, MemoryBank};
use crate::{PointPrompt, SegmentError, SegmentOutput, Segmenter, SegmenterFactory};
use gallop_capture::{Frame, LumaImage};
use gallop_contour::fit::{Curve, CurveModel};
use gallop_prompt::bundle::{bundle_around, detect_bundle};
use gallop_prompt::ridge::LineMeasure;
use gallop_prompt::ridge::{column_response, robust_spread, Bar, Polarity};
use gallop_prompt::trace::{look_at, look_with_width, Follower, LineLook, TraceConfig};
use gallop_prompt::{adsorb, AdsorbConfig, Adsorbed};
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
}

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
        let bad = |m: String| {
            Err(SegmentError::BadPrompt(format!(
                "line tracker settings: {m}"
            )))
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
    polarity: Polarity,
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
            polarity: Polarity::Dark,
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

    /// The conductor's polarity, as measured at init.
    pub fn polarity(&self) -> Polarity {
        self.polarity
    }

    fn check_frame(&self, frame: &Frame) -> Result<(), SegmentError> {
        let Some((w, h)) = self.size else {
            return Err(SegmentError::NotInitialised);
        };
        if (frame.width(), frame.height()) != (w, h) {
            return Err(SegmentError::FrameSize {
                index: frame.index,
                got_w: frame.width(),
                got_h: frame.height(),
                want_w: w,
                want_h: h,
            });
        }
        Ok(())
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
                return Err(SegmentError::BadPrompt(format!(
                    "conductor {}: prompt {i} is not a finite point ({}, {})",
                    self.object_id, p.u_px, p.v_px
                )));
            }
            if p.u_px < -0.5 || p.v_px < -0.5 || p.u_px > w - 0.5 || p.v_px > h - 0.5 {
                return Err(SegmentError::BadPrompt(format!(
                    "conductor {}: prompt {i} at ({:.1}, {:.1}) is outside the {}x{} frame",
                    self.object_id, p.u_px, p.v_px, w, h
                )));
            }
            if p.positive {
                pos.push([p.u_px, p.v_px]);
            } else {
                neg.push([p.u_px, p.v_px]);
            }
        }
        if pos.is_empty() {
            return Err(SegmentError::BadPrompt(format!(
                "conductor {}: no positive prompt (at least one point on the conductor is needed)",
                self.object_id
            )));
        }
        Ok((pos, neg))
    }

    /// Finds the conductor from point prompts on one frame, without memory.
    fn detect(
        &mut self,
        luma: &LumaImage,
        positives: &[[f64; 2]],
        negatives: &[[f64; 2]],
    ) -> Result<(Found, f64), String> {
        let mut u = Vec::new();
        let mut v = Vec::new();
        let mut contrast = 0.0f32;
        let mut width = 1.0;
        for (k, p) in positives.iter().enumerate() {
            // Start on a line: the prompt itself when it is on one, else its adsorption (for
            // a bundle, on the sub-conductor the adsorption found).
            let follow_from = |a: &Adsorbed, look: &LineLook| {
                Follower {
                    luma,
                    look,
                    exclude: negatives,
                    cfg: &self.cfg.trace,
                }
                .follow_both(a.line_px, a.slope())
            };
            // A trusted prompt must lead somewhere: a short trace means it was not on the
            // line after all (between the sub-conductors of a bundle, say); adsorb it then.
            // A prompt at a bundle's centre (the adsorbed prompt of a 500 kV phase) lies in
            // the sky between its sub-conductors: start on the sub-line nearest to it, with a
            // bar that fits between its neighbours.
            let centred = bundle_around(luma, *p, Polarity::Dark)
                .and_then(|b| {
                    let a = on_point(k, *p, b.line_px, b.slope);
                    let spacing = min_spacing(&b.sub_offsets);
                    look_with_width(
                        luma,
                        a.line_px,
                        a.slope(),
                        a.polarity,
                        (spacing - 2.0).max(1.0),
                        &self.cfg.trace,
                    )
                    .map(|l| (a, l))
                })
                .map(|(a, l)| {
                    let trace = follow_from(&a, &l);
                    (a, l, trace)
                })
                .filter(|(_, _, trace)| trace.len() >= MIN_TRUSTED_TRACE);
            let trusted = centred.or_else(|| {
                on_line(luma, k, *p, &self.cfg.adsorb)
                    .and_then(|a| {
                        look_at(luma, a.line_px, a.slope(), a.polarity, &self.cfg.trace)
                            .map(|l| (a, l))
                    })
                    .map(|(a, l)| {
                        let trace = follow_from(&a, &l);
                        (a, l, trace)
                    })
                    .filter(|(_, _, trace)| trace.len() >= MIN_TRUSTED_TRACE)
            });
            // The trace that decided a trusted prompt is the trace: it is not followed twice.
            let (a, look, trace) = match trusted {
                Some(x) => x,
                None => {
                    let a = adsorb(luma, k, *p, negatives, &self.cfg.adsorb)
                        .map_err(|e| e.to_string())?;
                    let Some(look) =
                        look_at(luma, a.line_px, a.slope(), a.polarity, &self.cfg.trace)
                    else {
                        return Err(format!(
                            "no line contrast at ({:.1}, {:.1})",
                            a.line_px[0], a.line_px[1]
                        ));
                    };
                    let trace = follow_from(&a, &look);
                    (a, look, trace)
                }
            };
            let follow = |look: &LineLook, from: [f64; 2]| {
                Follower {
                    luma,
                    look,
                    exclude: negatives,
                    cfg: &self.cfg.trace,
                }
                .follow_both(from, a.slope())
            };
            let mut pts = trace;
            // The traced line where the trace starts: on a (sub-)conductor by construction.
            let seed_line = pts
                .iter()
                .copied()
                .min_by(|x, y| {
                    (x[0] - a.line_px[0])
                        .abs()
                        .total_cmp(&(y[0] - a.line_px[0]).abs())
                })
                .unwrap_or(a.line_px);
            // The object is the bundle the tap landed on (one sub-conductor of it): the
            // traced line is moved to the bundle's centre, and the sub-lines are remembered
            // relative to it.
            let offsets = detect_bundle(luma, seed_line, a.slope(), look.polarity);
            let mut look = look;
            if offsets.len() > 1 {
                let sub_w = (min_spacing(&offsets) - 2.0).max(1.0);
                if look.width_px > sub_w {
                    // The first look's bar spanned two sub-lines: follow one with a bar that
                    // fits between its neighbours.
                    if let Some(l) = look_with_width(
                        luma,
                        seed_line,
                        a.slope(),
                        a.polarity,
                        sub_w,
                        &self.cfg.trace,
                    ) {
                        look = l;
                        pts = follow(&look, seed_line);
                    }
                }
            }
            let shift = offsets.iter().sum::<f64>() / offsets.len() as f64;
            let growth = if offsets.len() > 1 {
                bundle_growth(luma, &pts, seed_line[0], &offsets, look.polarity)
            } else {
                0.0
            };
            if k == 0 {
                self.polarity = look.polarity;
                self.smooth_k = look.smooth_cols;
                self.sub_offsets = offsets.iter().map(|o| o - shift).collect();
                self.sub_u0 = seed_line[0];
                self.sub_growth_per_px = growth;
                contrast = look.contrast;
                width = look.width_px;
            }
            for p in pts {
                u.push(p[0]);
                v.push(p[1] + shift * sub_scale(seed_line[0], growth, p[0]));
            }
            if offsets.len() > 1 {
                // Further prompts may have landed on other sub-lines; the first one decides.
                break;
            }
        }
        // Merge several traces: order by column.
        let mut idx: Vec<usize> = (0..u.len()).collect();
        idx.sort_by(|&a, &b| u[a].total_cmp(&u[b]));
        let u: Vec<f64> = idx.iter().map(|&i| u[i]).collect();
        let v: Vec<f64> = idx.iter().map(|&i| v[i]).collect();
        if u.len() < 12 {
            return Err(format!(
                "the conductor could be followed over {} columns only",
                u.len()
            ));
        }
        let range = [u[0], u[u.len() - 1].max(u[0] + 1.0)];
        let (curve, inl) = self
            .cfg
            .fit
            .fit_robust(&u, &v, range, 3.0, 0.5, 6)
            .ok_or_else(|| "the followed centres do not fit a smooth curve".to_string())?;
        let mut cols: Vec<(u32, f64)> = Vec::with_capacity(u.len());
        for i in 0..u.len() {
            if inl[i] && cols.last().is_none_or(|c| c.0 != u[i] as u32) {
                cols.push((u[i] as u32, v[i]));
            }
        }
        let n = cols.len();
        let tight = self.sub_offsets_tightest(range[0], range[1]);
        let sub_offsets = self.sub_offsets.clone();
        let (sub_u0, sub_growth) = (self.sub_u0, self.sub_growth_per_px);
        let sub_scale_at = move |u| sub_scale(sub_u0, sub_growth, u);
        let subs = SubRows {
            offsets: &sub_offsets,
            scale: &sub_scale_at,
            width_at: &|_| width,
        };
        let eq = measure_width(
            luma,
            &curve,
            &cols,
            self.polarity,
            width,
            self.cfg.blur_px,
            subs,
            None,
        );
        let mut w = eq.width_px;
        self.width_u0 = eq.u_mid;
        self.width_growth_per_px = eq.growth_per_px;
        // A wide single conductor (close range) is measured again from its edges, column by
        // column: raw IoU on a 4-8 px line is decided by where its edges are painted.
        let mut width_samples = Vec::new();
        self.width_profile = None;
        if self.sub_offsets.len() == 1 && w >= EDGE_MIN_WIDTH_PX {
            let blur = self.cfg.blur_px;
            let table = self
                .half_depth
                .take()
                .filter(|t| t.blur_px == blur)
                .unwrap_or_else(|| HalfDepthTable::new(blur));
            let eq_w = w;
            let edges = measure_width(
                luma,
                &curve,
                &cols,
                self.polarity,
                w,
                blur,
                SubRows {
                    width_at: &|_| eq_w,
                    ..subs
                },
                Some(&table),
            );
            if edges.samples.len() >= MIN_WIDTH_SAMPLES {
                w = edges.width_px;
                self.width_profile = WidthProfile::fit(edges.samples.iter());
                width_samples = edges.samples;
            }
            self.half_depth = Some(table);
        } else {
            self.half_depth = None;
        }
        // The remembered contrast is measured with the response tracking will use, so that
        // the first frame's threshold compares like with like.
        let tracked = tracking_contrast(luma, &curve, &cols, tracking_bar(w, &tight), self);
        Ok((
            Found {
                curve,
                cols,
                contrast: tracked.unwrap_or(contrast),
                expected_cols: n,
                width_samples,
            },
            w,
        ))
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
        let (found, width) = self.detect(luma, &pos, &negatives).map_err(|m| {
            SegmentError::BadPrompt(format!(
                "conductor {} on frame {}: {m}",
                self.object_id, frame.index
            ))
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
            self.cfg.bridge_gap_cols,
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

    /// One frame of tracking from memory.
    fn track_memory(&mut self, frame: &Frame) -> SegmentOutput {
        let (w, h) = (frame.width(), frame.height());
        let luma = frame.luma();
        let Some(range) = self.memory.u_range() else {
            return SegmentOutput::absent(w, h);
        };
        // The search reaches beyond the seen extent, so that a part not seen at init (hidden,
        // or cut at a crossing) is found within a few frames.
        let margin = 96.0;
        let ua = (range[0] - margin).max(0.0) as u32;
        let ub = ((range[1] + margin).min(w as f64 - 1.0)).max(ua as f64) as u32;
        let n_cols = (ub - ua + 1) as usize;
        let lost = self.lost_for > 0;

        // Prediction per column (exact at knots every 8 columns, linear between).
        self.pred.clear();
        self.pred.resize(n_cols, 0.0);
        let knot = 8usize;
        let mut prev: Option<(usize, f64)> = None;
        let mut spread_max: f64 = 0.0;
        let mut i = 0usize;
        loop {
            let u = ua as f64 + i as f64;
            let p = if lost {
                spread_max = spread_max.max(self.memory.spread_at(u));
                self.memory.mean_at(u)
            } else {
                self.memory.predict(u, frame.t_s)
            }
            .unwrap_or(0.0);
            if let Some((i0, p0)) = prev {
                for j in i0..=i {
                    let f = (j - i0) as f64 / (i - i0).max(1) as f64;
                    self.pred[j] = p0 + (p - p0) * f;
                }
            } else {
                self.pred[0] = p;
            }
            prev = Some((i, p));
            if i == n_cols - 1 {
                break;
            }
            i = (i + knot).min(n_cols - 1);
        }
        let r_px = if lost {
            (0.5 * spread_max + self.cfg.search_min_px + 4.0 * self.lost_for as f64)
                .min(self.cfg.search_max_px)
        } else if self.memory.recent().len() < 3 {
            // The motion is not known yet: a galloping conductor can move several pixels per
            // analysed frame, so the first frames after init look wider.
            self.cfg.search_startup_px.min(self.cfg.search_max_px)
        } else {
            (self.cfg.search_min_px + self.cfg.search_gain * self.pred_err_px)
                .min(self.cfg.search_max_px)
        };
        let r = r_px.ceil() as i64;
        let rows = (2 * r + 1) as usize;

        // The band of bar responses, rows relative to each column's rounded prediction.
        let width_mem = self.memory.width_px();
        let bar = tracking_bar(width_mem, &self.sub_offsets_tightest(ua as f64, ub as f64));
        let floor = -self.memory.contrast();
        let widest = self.sub_scale(ua as f64).max(self.sub_scale(ub as f64));
        let o_max = self
            .sub_offsets
            .iter()
            .map(|o| (o.abs() * widest).round() as i64)
            .max()
            .unwrap_or(0);
        let mut subs: Vec<i64> = Vec::with_capacity(self.sub_offsets.len());
        self.band.clear();
        self.band.resize(n_cols * rows, 0.0);
        let mut expected = 0usize;
        let mut valid = vec![false; n_cols];
        let hh = h as i64;
        for (i, ok) in valid.iter_mut().enumerate() {
            let c = self.pred[i].round() as i64;
            // Columns whose prediction is off the image are not expected to hold it.
            if c < -r || c > hh - 1 + r {
                continue;
            }
            *ok = true;
            let u = ua as f64 + i as f64;
            if u >= range[0] && u <= range[1] && c >= 0 && c < hh {
                expected += 1;
            }
            let scale = self.sub_scale(u);
            subs.clear();
            subs.extend(
                self.sub_offsets
                    .iter()
                    .map(|o| ((o * scale).round() as i64).clamp(-o_max, o_max)),
            );
            column_response(
                luma,
                ua + i as u32,
                c - r - o_max,
                c + r + o_max,
                bar,
                self.polarity,
                &mut self.col_scratch,
                &mut self.col_out,
            );
            // Rows off the image read the edge row: they carry no evidence. A snow flake in
            // front of the conductor makes a strongly negative response; clipped, it costs
            // that column its evidence but does not cancel its neighbours' in the smoothing.
            // A bundle's response at a centre row is the weakest of its sub-lines' there:
            // shifted by one sub-line spacing, all but one still match, and a mean would
            // give that wrong position three quarters of the right one's response.
            for d in 0..rows {
                let mut acc = f32::INFINITY;
                for &o in &subs {
                    let j = (d as i64 + o_max + o) as usize;
                    let v = c - r - o_max + j as i64;
                    let x = if v < 0 || v >= hh {
                        0.0
                    } else {
                        self.col_out[j].max(floor)
                    };
                    acc = acc.min(x);
                }
                self.band[i * rows + d] = acc;
            }
        }
        if expected == 0 {
            self.lost_for += 1;
            return SegmentOutput::absent(w, h);
        }

        // Along-curve smoothing: a running mean over 2k+1 columns in band coordinates.
        let k = self.smooth_k as usize;
        self.smooth.clear();
        self.smooth.resize(n_cols * rows, 0.0);
        // Column by column with a running sum per row: contiguous memory.
        let mut acc = vec![0.0f32; rows];
        let mut cnt = 0usize;
        for i in 0..n_cols.min(k + 1) {
            for (a, b) in acc.iter_mut().zip(&self.band[i * rows..(i + 1) * rows]) {
                *a += b;
            }
            cnt += 1;
        }
        for i in 0..n_cols {
            let inv = 1.0 / cnt as f32;
            for (o, a) in self.smooth[i * rows..(i + 1) * rows].iter_mut().zip(&acc) {
                *o = a * inv;
            }
            if i + k + 1 < n_cols {
                let j = i + k + 1;
                for (a, b) in acc.iter_mut().zip(&self.band[j * rows..(j + 1) * rows]) {
                    *a += b;
                }
                cnt += 1;
            }
            if i >= k {
                let j = i - k;
                for (a, b) in acc.iter_mut().zip(&self.band[j * rows..(j + 1) * rows]) {
                    *a -= b;
                }
                cnt -= 1;
            }
        }
        // This frame's noise. The band is narrow, so the conductor fills a good part of it and
        // the spread of the responses themselves would count the conductor as noise. The
        // difference between neighbouring columns cancels the (smooth, nearly horizontal)
        // conductor and leaves sqrt(2) x the noise of one column's response; the running
        // mean divides it by sqrt(2k + 1).
        let mut diffs = Vec::with_capacity(rows * n_cols / 3 + 1);
        for i in (0..n_cols.saturating_sub(1)).step_by(3) {
            if valid[i] && valid[i + 1] {
                for d in 0..rows {
                    diffs.push(self.band[i * rows + d] - self.band[(i + 1) * rows + d]);
                }
            }
        }
        let noise =
            (robust_spread(&diffs) / std::f32::consts::SQRT_2 / ((2 * k + 1) as f32).sqrt())
                .max(1e-5);
        let contrast_mem = self.memory.contrast();
        let thr = (self.cfg.min_rel_contrast * contrast_mem).max(self.cfg.min_snr * noise);

        // Candidates: local maxima above threshold, up to three per column.
        let sigma_p = self
            .cfg
            .prior_sigma_min_px
            .max(2.0 * self.pred_err_px)
            .max(if lost { r_px / 2.0 } else { 0.0 });
        self.cands.clear();
        self.cands.resize(n_cols, [None; 3]);
        let mut best_u = Vec::with_capacity(n_cols);
        let mut best_v = Vec::with_capacity(n_cols);
        for (i, _) in valid.iter().enumerate().filter(|(_, ok)| **ok) {
            let col = &self.smooth[i * rows..(i + 1) * rows];
            let c = self.pred[i].round() as i64;
            let mut found: [Option<Cand>; 3] = [None; 3];
            let mut best: Option<(f32, f64)> = None;
            for d in 1..rows.saturating_sub(1) {
                let m = col[d];
                if m < thr || m < col[d - 1] || m < col[d + 1] {
                    continue;
                }
                let den = col[d - 1] - 2.0 * m + col[d + 1];
                let off = if den < 0.0 {
                    (0.5 * (col[d - 1] - col[d + 1]) / den).clamp(-0.5, 0.5) as f64
                } else {
                    0.0
                };
                let v = (c - r + d as i64) as f64 + off;
                let cand = Cand { v, strength: m };
                // Keep the three strongest.
                let mut slot = None;
                for (s, f) in found.iter().enumerate() {
                    if f.is_none_or(|x| x.strength < m) {
                        slot = Some(s);
                        break;
                    }
                }
                if let Some(s) = slot {
                    for t in (s + 1..3).rev() {
                        found[t] = found[t - 1];
                    }
                    found[s] = Some(cand);
                }
                let dz = (v - self.pred[i]) / sigma_p;
                let score = m * (-0.5 * dz * dz).exp() as f32;
                if best.is_none_or(|b| score > b.0) {
                    best = Some((score, v));
                }
            }
            self.cands[i] = found;
            if let Some((_, v)) = best {
                best_u.push(ua as f64 + i as f64);
                best_v.push(v);
            }
        }
        let need = if lost {
            self.cfg.reacquire_support
        } else {
            self.cfg.min_support
        };
        if (best_u.len() as f64) < need * expected as f64 || best_u.len() < 8 {
            self.lost_for += 1;
            return SegmentOutput::absent(w, h);
        }
        let fit_range = [ua as f64, ub.max(ua + 1) as f64];
        // The robust curve only guides the re-selection: a few hundred columns suffice.
        let thin = (best_u.len() / 400).max(1);
        let tu: Vec<f64> = best_u.iter().step_by(thin).copied().collect();
        // Two guides for the re-selection. The flexible one is a curve through the best
        // candidates. The smooth one is the prediction moved by a low-order displacement:
        // between two analysed frames a conductor's shape changes by low-order modes along
        // the span, while a neighbour that came into the band (a crossing sweeping along the
        // image) is a displacement of tens of pixels over a stretch of columns, which the
        // robust polynomial leaves out but the flexible curve may follow (a detour onto the
        // neighbour, an ID switch). Where the view compresses a loop of a short span into a
        // few columns (rapid deformation), the polynomial cannot follow the conductor
        // itself and holds fewer candidates; the flexible guide is then taken.
        let tv: Vec<f64> = best_v.iter().step_by(thin).copied().collect();
        let Some((curve0, _)) = self.cfg.fit.fit_robust(&tu, &tv, fit_range, 3.0, 0.5, 6) else {
            self.lost_for += 1;
            return SegmentOutput::absent(w, h);
        };
        let td: Vec<f64> = best_u
            .iter()
            .zip(&best_v)
            .step_by(thin)
            .map(|(&u, &v)| v - self.pred[(u as u32 - ua) as usize])
            .collect();
        let disp = GUIDE_DISPLACEMENT
            .fit_robust(&tu, &td, fit_range, 3.0, 0.5, 6)
            .map(|d| d.0);
        // Re-select per column the candidate nearest to a guide.
        let tol = self.cfg.inlier_px.max(0.5 * width_mem);
        let select = |guide: &dyn Fn(usize) -> f64| {
            let mut sel: Vec<(f64, Cand)> = Vec::with_capacity(n_cols);
            for i in 0..n_cols {
                let target = guide(i);
                let mut pick: Option<Cand> = None;
                for c in self.cands[i].iter().flatten() {
                    if (c.v - target).abs() <= tol
                        && pick.is_none_or(|p| (c.v - target).abs() < (p.v - target).abs())
                    {
                        pick = Some(*c);
                    }
                }
                if let Some(c) = pick {
                    sel.push((ua as f64 + i as f64, c));
                }
            }
            sel
        };
        let flexible = |i: usize| curve0.eval(ua as f64 + i as f64);
        let guide = |i: usize| {
            let f = flexible(i);
            let Some(d) = &disp else {
                return f;
            };
            let s = self.pred[i] + d.eval(ua as f64 + i as f64);
            // Where the two part ways and the smooth one is on a line, the flexible one has
            // taken a detour.
            if (f - s).abs() > DETOUR_PX
                && self.cands[i]
                    .iter()
                    .flatten()
                    .any(|c| (c.v - s).abs() <= tol)
            {
                s
            } else {
                f
            }
        };
        let chosen = select(&guide);
        let su: Vec<f64> = chosen.iter().map(|c| c.0).collect();
        let sv: Vec<f64> = chosen.iter().map(|c| c.1.v).collect();
        let mut strengths: Vec<f64> = chosen.iter().map(|c| c.1.strength as f64).collect();
        let support = su.len() as f64 / expected as f64;
        if support < need || su.len() < 8 {
            self.lost_for += 1;
            return SegmentOutput::absent(w, h);
        }
        let ones = vec![1.0; su.len()];
        let Some(curve) = self.cfg.fit.fit(&su, &sv, &ones, fit_range) else {
            self.lost_for += 1;
            return SegmentOutput::absent(w, h);
        };
        let contrast = gallop_contour::fit::median_in_place(&mut strengths) as f32;
        // A re-acquired conductor must look like the remembered one.
        if lost && !(0.4..=2.5).contains(&(contrast / contrast_mem.max(1e-6))) {
            self.lost_for += 1;
            return SegmentOutput::absent(w, h);
        }
        // Prediction error for the next band: median over the supported columns.
        let mut err: Vec<f64> = su
            .iter()
            .zip(&sv)
            .map(|(&u, &v)| (v - self.pred[(u as u32 - ua) as usize]).abs())
            .collect();
        let e = gallop_contour::fit::median_in_place(&mut err);
        self.pred_err_px = if lost {
            e
        } else {
            0.5 * self.pred_err_px + 0.5 * e
        };
        if lost {
            self.reacquisitions += 1;
        }
        self.lost_for = 0;
        let cols: Vec<(u32, f64)> = su.iter().zip(&sv).map(|(&u, &v)| (u as u32, v)).collect();
        let measured = measure_width(
            luma,
            &curve,
            &cols,
            self.polarity,
            width_mem,
            self.cfg.blur_px,
            SubRows {
                offsets: &self.sub_offsets,
                scale: &|u| self.sub_scale(u),
                width_at: &|u| self.width_at(u, width_mem),
            },
            self.half_depth.as_ref(),
        );
        // Too few edge samples (most of the conductor behind snow): this frame adds nothing
        // to the width; the remembered one stands.
        let (width, width_samples) = match &self.half_depth {
            Some(_) if measured.samples.len() < MIN_WIDTH_SAMPLES => (width_mem, Vec::new()),
            _ => (measured.width_px, measured.samples),
        };
        let found = Found {
            curve,
            cols,
            contrast,
            expected_cols: expected,
            width_samples,
        };
        self.remember(frame, &found, width, false);
        if self.half_depth.is_some() {
            if let Some(p) = WidthProfile::fit(self.memory.width_samples()) {
                self.width_profile = Some(p);
            }
        }
        let width_out = self.memory.width_px();
        self.output(frame, &found, width_out, support)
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
                t.polarity,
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
    let m = gallop_contour::fit::median_in_place(&mut vals);
    (m > 0.0).then_some(m as f32)
}

/// A single conductor at least this wide (px, at init) has its width measured from its
/// edges and painted from the width profile ([`WidthProfile`]); thinner lines keep the
/// equivalent width, whose integral is steadier where the edges are blurred into each other.
const EDGE_MIN_WIDTH_PX: f64 = 3.0;

/// Edge width samples taken per frame, at most.
const WIDTH_SAMPLES_PER_FRAME: usize = 64;

/// Most width samples the profile is fitted to (the memory's are thinned evenly).
const MAX_PROFILE_SAMPLES: usize = 256;

/// Fewest edge width samples for a frame's width, or the memory's profile, to count.
const MIN_WIDTH_SAMPLES: usize = 12;

/// The model of the frame-to-frame displacement from the prediction that guides the
/// re-selection of candidates.
const GUIDE_DISPLACEMENT: CurveModel = CurveModel::Polynomial { order: 3 };

/// Where the flexible guide is this far from the smooth one, px, it is a detour.
const DETOUR_PX: f64 = 4.0;

/// Columns a trace from a trusted prompt must reach for the prompt to be kept as it is.
const MIN_TRUSTED_TRACE: usize = 60;

/// The prompt as it is, when it already lies on a line (the pipeline hands over adsorbed
/// centres): its direction and polarity from the strongest line-measure response within a
/// row of it over +-12 columns. Adsorbing an adsorbed centre again could move it to
/// a stronger line nearby, so the full adsorption is only the fallback for a raw tap (and
/// for a prompt the follower then finds no line at).
fn on_line(luma: &LumaImage, tap: usize, p: [f64; 2], cfg: &AdsorbConfig) -> Option<Adsorbed> {
    // Dark only: a bright conductor is rare enough to go through the full adsorption, which
    // looks for dark lines first as the session's adsorption did.
    let m = LineMeasure::compute_for(luma, p, 12, &cfg.measure, &[Polarity::Dark]);
    let (pu, pv) = (p[0].round() as i64, p[1].round() as i64);
    let best = (-12..=12)
        .flat_map(|du| (-1..=1).map(move |dv| (du, dv)))
        .filter_map(|(du, dv)| m.index(pu + du, pv + dv))
        .max_by(|&a, &b| m.snr[0][a].total_cmp(&m.snr[0][b]))?;
    // The prompt is trusted to be on a conductor: a lower bar than for finding one.
    if m.snr[0][best] < 0.6 * cfg.foreground_snr {
        return None;
    }
    let s = m.slope[0][best] as f64;
    let n = (1.0 + s * s).sqrt();
    Some(Adsorbed {
        tap,
        tap_px: p,
        init_px: p,
        centre_px: p,
        line_px: p,
        sub_offsets: vec![0.0],
        tangent: [1.0 / n, s / n],
        polarity: Polarity::Dark,
        width_px: m.width[0][best] as f64,
        // Not measured: the prompt is taken as it is.
        edge_px: 0.0,
        snr: m.snr[0][best] as f64,
        moved_px: 0.0,
    })
}

/// A prompt at `centre` that starts on the line point `line_px` of slope `slope` (dark).
fn on_point(tap: usize, centre: [f64; 2], line_px: [f64; 2], slope: f64) -> Adsorbed {
    let n = (1.0 + slope * slope).sqrt();
    Adsorbed {
        tap,
        tap_px: centre,
        init_px: centre,
        centre_px: centre,
        line_px,
        sub_offsets: vec![0.0],
        tangent: [1.0 / n, slope / n],
        polarity: Polarity::Dark,
        width_px: 1.0,
        // Not measured: the prompt is taken as it is.
        edge_px: 0.0,
        snr: 0.0,
        moved_px: 0.0,
    }
}

/// A bundle's sub-line rows relative to its centre (`[0.0]` for a single conductor) and
/// their relative spread by column.
#[derive(Clone, Copy)]
struct SubRows<'a> {
    offsets: &'a [f64],
    scale: &'a dyn Fn(f64) -> f64,
    /// The conductor's imaged width by column, px.
    width_at: &'a dyn Fn(f64) -> f64,
}

/// Relative spread of a bundle's sub-lines at column `u`, from their spread at `u0` and its
/// growth per column (kept within half to twice).
fn sub_scale(u0: f64, growth_per_px: f64, u: f64) -> f64 {
    (1.0 + growth_per_px * (u - u0)).clamp(0.5, 2.0)
}

/// How the spread of a bundle's sub-lines (`offsets`, measured at column `u0`) grows along
/// the traced line `pts`, per column relative to it: a bundle's imaged spread is inversely
/// proportional to its distance, which changes along the span (a square bundle seen
/// obliquely spans 17.5 px at one side of suqian's frame and 14 at the other, so fixed
/// offsets put the outer sub-lines 2 px off there). The bundle is measured again at points
/// along the trace; the median of the relative growth per column over those that find the
/// same number of sub-lines at least 150 columns away is taken (0 when fewer than three do).
fn bundle_growth(
    luma: &LumaImage,
    pts: &[[f64; 2]],
    u0: f64,
    offsets: &[f64],
    polarity: Polarity,
) -> f64 {
    let spread0 = offsets[offsets.len() - 1] - offsets[0];
    if pts.len() < 40 || spread0 <= 0.0 {
        return 0.0;
    }
    let mut rates = Vec::new();
    for q in 0..=12 {
        let i = (q * (pts.len() - 1)) / 12;
        let p = pts[i];
        if (p[0] - u0).abs() < 150.0 {
            continue;
        }
        let (a, b) = (pts[i.saturating_sub(15)], pts[(i + 15).min(pts.len() - 1)]);
        let slope = (b[1] - a[1]) / (b[0] - a[0]).max(1.0);
        let o = detect_bundle(luma, p, slope, polarity);
        if o.len() == offsets.len() {
            let spread = o[o.len() - 1] - o[0];
            rates.push((spread / spread0 - 1.0) / (p[0] - u0));
        }
    }
    if rates.len() < 3 {
        return 0.0;
    }
    gallop_contour::fit::median_in_place(&mut rates)
}

/// Smallest gap between neighbouring sub-lines (infinite for a single conductor), px.
fn min_spacing(offsets: &[f64]) -> f64 {
    offsets
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min)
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

/// A conductor's width as measured on one frame.
#[derive(Debug, Clone, PartialEq)]
struct WidthMeasure {
    /// Median width, px.
    width_px: f64,
    /// Its relative growth per column ([`width_growth`]; 0 from edges).
    growth_per_px: f64,
    /// Mean column of the sample (where the median holds).
    u_mid: f64,
    /// Per sampled column `[u_px, width_px]`, from edges only.
    samples: Vec<[f64; 2]>,
}

/// The conductor's physical width across its direction, px, median over a sample of the
/// supported columns. Without `edges`: the equivalent width (integrated contrast over peak
/// contrast) of its luma profile along a column, brought to the normal (divided by
/// sqrt(1 + slope^2)) and de-blurred, with its relative growth per column. With `edges`
/// (a single conductor): from the two edges in each column ([`column_edge_width`]), each
/// column's de-blurred width kept as a sample. Returns `prior` (and no growth) when it
/// cannot be measured.
#[allow(clippy::too_many_arguments)]
fn measure_width(
    luma: &LumaImage,
    curve: &Curve,
    cols: &[(u32, f64)],
    polarity: Polarity,
    prior: f64,
    blur_px: f64,
    subs: SubRows,
    edges: Option<&HalfDepthTable>,
) -> WidthMeasure {
    if let Some(table) = edges {
        return measure_edge_widths(luma, curve, cols, polarity, prior, table, subs.width_at);
    }
    let SubRows { offsets, scale, .. } = subs;
    let h = luma.height() as i64;
    // One sub-line of a bundle is measured, with its neighbours kept out of the window
    // (where they are closest together).
    let tightest = match (cols.first(), cols.last()) {
        (Some(a), Some(b)) => scale(a.0 as f64).min(scale(b.0 as f64)),
        _ => 1.0,
    };
    let spacing = min_spacing(offsets) * tightest;
    let cap = if spacing.is_finite() {
        ((spacing / 2.0).floor() as i64).max(3)
    } else {
        18
    };
    let reach = ((prior / 2.0 + 2.5 * blur_px).ceil() as i64 + 3)
        .min(18)
        .min(cap);
    let off = offsets.first().copied().unwrap_or(0.0);
    let sign = polarity.sign();
    let mut eqs = Vec::new();
    let mut us = Vec::new();
    let step = (cols.len() / 64).max(1);
    for &(u, _) in cols.iter().step_by(step) {
        let c = (curve.eval(u as f64) + off * scale(u as f64)).round() as i64;
        if c - reach < 0 || c + reach >= h {
            continue;
        }
        let at = |v: i64| luma.get_pixel(u, v as u32).0[0];
        let bg_a = 0.5 * (at(c - reach) + at(c - reach + 1));
        let bg_b = 0.5 * (at(c + reach) + at(c + reach - 1));
        let (mut sum, mut peak) = (0.0f32, 0.0f32);
        for v in (c - reach + 2)..=(c + reach - 2) {
            let t = (v - (c - reach)) as f32 / (2 * reach) as f32;
            let bg = bg_a + (bg_b - bg_a) * t;
            let x = (sign * (bg - at(v))).max(0.0);
            sum += x;
            peak = peak.max(x);
        }
        if peak > 0.0 {
            let slope = curve.slope(u as f64);
            eqs.push((sum / peak) as f64 / (1.0 + slope * slope).sqrt());
            us.push(u as f64);
        }
    }
    let u_mid = if us.is_empty() {
        0.0
    } else {
        us.iter().sum::<f64>() / us.len() as f64
    };
    let unmeasured = WidthMeasure {
        width_px: prior,
        growth_per_px: 0.0,
        u_mid,
        samples: Vec::new(),
    };
    if eqs.len() < 3 {
        return unmeasured;
    }
    let growth = width_growth(&us, &eqs, blur_px);
    let eq = gallop_contour::fit::median_in_place(&mut eqs);
    if eq.is_finite() {
        WidthMeasure {
            width_px: deblurred_width(eq, blur_px).clamp(0.0, 24.0),
            growth_per_px: growth,
            ..unmeasured
        }
    } else {
        unmeasured
    }
}

/// [`measure_width`] from edges: up to [`WIDTH_SAMPLES_PER_FRAME`] columns evenly spread
/// over the supported ones, each measured across its own expected width (`width_at`, which
/// only places the core and background rows).
fn measure_edge_widths(
    luma: &LumaImage,
    curve: &Curve,
    cols: &[(u32, f64)],
    polarity: Polarity,
    prior: f64,
    table: &HalfDepthTable,
    width_at: &dyn Fn(f64) -> f64,
) -> WidthMeasure {
    let sign = polarity.sign();
    let step = (cols.len() / WIDTH_SAMPLES_PER_FRAME).max(1);
    let mut samples = Vec::with_capacity(cols.len() / step + 1);
    for &(u, _) in cols.iter().step_by(step) {
        let uf = u as f64;
        let n = (1.0 + curve.slope(uf).powi(2)).sqrt();
        // Along a column a line sloped by s is sqrt(1 + s^2) wider, its blur too.
        let half_col = 0.5 * width_at(uf).max(1.0) * n;
        if let Some(hd) =
            column_edge_width(luma, u, curve.eval(uf), half_col, table.blur_px * n, sign)
        {
            let w = table.width(hd / n);
            if w.is_finite() && w > 0.0 {
                samples.push([uf, w]);
            }
        }
    }
    let u_mid = if samples.is_empty() {
        0.0
    } else {
        samples.iter().map(|s| s[0]).sum::<f64>() / samples.len() as f64
    };
    let mut ws: Vec<f64> = samples.iter().map(|s| s[1]).collect();
    let width_px = if ws.len() >= 3 {
        gallop_contour::fit::median_in_place(&mut ws)
    } else {
        prior
    };
    WidthMeasure {
        width_px,
        growth_per_px: 0.0,
        u_mid,
        samples,
    }
}

/// The width of a conductor along the image: a robust low-order polynomial in the column
/// through width samples pooled over the memory (a few hundred to a thousand), held
/// constant beyond the sampled columns. The imaged width is inversely proportional to the
/// distance along the line of sight, which changes along the span; seen obliquely at close
/// range a conductor 5 px wide at one side of the frame is 3.8 px at the other, not on a
/// straight line (and where the camera faces the span's nearest point the width peaks inside
/// the frame), so one width grown linearly misplaces the edges by up to half a pixel. A
/// quadratic follows it to a few hundredths of a pixel. Tukey's biweight leaves out columns
/// whose edges a lattice member or a snow flake moved.
#[derive(Debug, Clone)]
struct WidthProfile {
    curve: Curve,
    u_lo: f64,
    u_hi: f64,
}

impl WidthProfile {
    /// The profile through `samples` (`[u_px, width_px]`); `None` with fewer than
    /// [`MIN_WIDTH_SAMPLES`]. The order falls with the sampled extent (a quadratic over a
    /// short stretch would follow noise): 0 under 150 px, 1 under 400 px, else 2.
    fn fit<'a>(samples: impl Iterator<Item = &'a [f64; 2]>) -> Option<Self> {
        let all: Vec<&[f64; 2]> = samples.collect();
        if all.len() < MIN_WIDTH_SAMPLES {
            return None;
        }
        // A few hundred samples pin a quadratic to a hundredth of a pixel; more only cost
        // time (the fit runs every frame).
        let stride = all.len().div_ceil(MAX_PROFILE_SAMPLES);
        let (u, w): (Vec<f64>, Vec<f64>) = all.iter().step_by(stride).map(|s| (s[0], s[1])).unzip();
        let (u_lo, u_hi) = u
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let extent = u_hi - u_lo;
        let order = if extent < 150.0 {
            0
        } else if extent < 400.0 {
            1
        } else {
            2
        };
        let (curve, _) = CurveModel::Polynomial { order }.fit_robust(
            &u,
            &w,
            [u_lo, u_hi.max(u_lo + 1.0)],
            3.0,
            0.05,
            4,
        )?;
        Some(WidthProfile { curve, u_lo, u_hi })
    }

    /// The width at column `u`, px.
    fn at(&self, u: f64) -> f64 {
        self.curve
            .eval(u.clamp(self.u_lo, self.u_hi))
            .clamp(0.0, 24.0)
    }
}

/// The half-depth widths ([`column_edge_width`], along the normal) of bars 0 to 30 px wide
/// blurred by `blur_px`, every 0.02 px, to turn a measured one into a width by
/// interpolation (each [`half_depth_width`] costs a hundred erf evaluations).
#[derive(Debug, Clone)]
struct HalfDepthTable {
    blur_px: f64,
    /// Half-depth width of a bar `k x STEP` wide.
    half_depth_px: Vec<f64>,
}

impl HalfDepthTable {
    const STEP: f64 = 0.02;

    fn new(blur_px: f64) -> Self {
        let n = (30.0 / Self::STEP) as usize;
        let half_depth_px = (0..=n)
            .map(|k| half_depth_width(k as f64 * Self::STEP, blur_px))
            .collect();
        HalfDepthTable {
            blur_px,
            half_depth_px,
        }
    }

    /// The bar width whose half-depth width is `half_depth_px` (0 below a vanishing bar's).
    fn width(&self, half_depth_px: f64) -> f64 {
        let t = &self.half_depth_px;
        let i = t.partition_point(|&h| h < half_depth_px);
        if i == 0 {
            return 0.0;
        }
        if i >= t.len() {
            // Beyond 30 px the blur no longer matters.
            return half_depth_px;
        }
        let f = (half_depth_px - t[i - 1]) / (t[i] - t[i - 1]).max(1e-12);
        (i as f64 - 1.0 + f) * Self::STEP
    }
}

/// The conductor's width across one column from its two edges, px along the column: each
/// edge is where the luma crosses half-way between the conductor's core (the mean of the
/// rows within `half_px - 2 blur` of the centre `c`, at least the nearest one) and that
/// side's background (the median of four rows just beyond the blurred edge). Unlike the
/// equivalent width (integrated contrast over peak), only the rows at the edges decide: a
/// dark lattice member or a snow flake a few rows off, which the integral would add to the
/// conductor, changes neither crossing. The result is the half-depth width, the blurred
/// profile's counterpart of a full width at half maximum ([`HalfDepthTable::width`]
/// removes the blur). `None` when either side does not cross (the core is no darker than
/// its background, or a flake covers an edge).
fn column_edge_width(
    luma: &LumaImage,
    u: u32,
    c: f64,
    half_px: f64,
    blur_px: f64,
    sign: f32,
) -> Option<f64> {
    let h = luma.height() as i64;
    let at = |v: i64| -> Option<f32> {
        (0..h)
            .contains(&v)
            .then(|| luma.get_pixel(u, v as u32).0[0])
    };
    let out = (half_px + 2.5 * blur_px).ceil() as i64;
    let bg = |dir: i64| -> Option<f32> {
        let c0 = if dir < 0 {
            (c - out as f64).floor() as i64
        } else {
            (c + out as f64).ceil() as i64
        };
        let mut s = Vec::with_capacity(4);
        for k in 0..4 {
            s.push(at(c0 + dir * k)?);
        }
        s.sort_by(f32::total_cmp);
        Some(0.5 * (s[1] + s[2]))
    };
    let (bg_a, bg_b) = (bg(-1)?, bg(1)?);
    let core_r = (half_px - 2.0 * blur_px).max(0.0);
    let (mut sum, mut n) = (0.0f32, 0usize);
    for v in (c - core_r).ceil() as i64..=(c + core_r).floor() as i64 {
        sum += at(v)?;
        n += 1;
    }
    let core = if n > 0 {
        sum / n as f32
    } else {
        // Narrower than the blur: the core value at the centre, between its two rows.
        let v0 = c.floor() as i64;
        let f = (c - v0 as f64) as f32;
        at(v0)? * (1.0 - f) + at(v0 + 1)? * f
    };
    // Walks from the centre row outward to where the luma crosses the level.
    let edge = |dir: i64, bgv: f32| -> Option<f64> {
        if sign * (bgv - core) <= 0.0 {
            return None;
        }
        let level = 0.5 * (bgv + core);
        // Depth below the level: positive inside the conductor.
        let d = |v: i64| at(v).map(|x| sign * (level - x));
        let mut v = c.round() as i64;
        let mut dv = d(v)?;
        if dv <= 0.0 {
            return None;
        }
        for _ in 0..out + 2 {
            let nv = v + dir;
            let dn = d(nv)?;
            if dn <= 0.0 {
                let f = (dv / (dv - dn)) as f64;
                return Some(v as f64 + dir as f64 * f);
            }
            v = nv;
            dv = dn;
        }
        None
    };
    let (ea, eb) = (edge(-1, bg_a)?, edge(1, bg_b)?);
    Some(eb - ea)
}

/// The half-depth width of a bar `w_px` wide blurred by a Gaussian of standard deviation
/// `blur_px`: the distance between the two points where its profile is half as deep as at
/// its centre. The profile of a box of width w is `C/2 [erf((d + w/2) k) - erf((d - w/2) k)]`,
/// k = 1 / (sqrt 2 s); its half-depth points lie at +-w/2 once w is a few s (3 px wide: 3.09
/// px, 4 px: 4.01 with s = 0.75), and at +-1.18 s, the Gaussian's half maximum, as w goes to
/// 0. The point is found by bisection.
fn half_depth_width(w_px: f64, blur_px: f64) -> f64 {
    // At w = 0 the profile vanishes; its shape is the limit of a very thin bar's.
    let w_px = w_px.max(1e-6);
    let k = 1.0 / (std::f64::consts::SQRT_2 * blur_px.max(1e-3));
    let erf = statrs::function::erf::erf;
    let profile = |d: f64| erf((d + 0.5 * w_px) * k) - erf((d - 0.5 * w_px) * k);
    let target = 0.5 * profile(0.0);
    let (mut lo, mut hi) = (0.0, 0.5 * w_px + 6.0 / k);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if profile(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo + hi
}

/// Relative growth per column of the imaged width from per-column equivalent widths `eqs`
/// at columns `us` (in column order): the median de-blurred width of each quarter of the
/// columns, a least-squares line through the four, its slope over its mean. The imaged width
/// is inversely proportional to the distance, which changes along the span: at close range a
/// conductor 6.5 px wide at one side of the frame is 5.3 px at the other, and one width for
/// all columns costs the raw IoU several per cent. 0 when the columns span under 300 px or
/// the width cannot be measured in every quarter.
fn width_growth(us: &[f64], eqs: &[f64], blur_px: f64) -> f64 {
    let n = us.len();
    if n < 16 || us[n - 1] - us[0] < 300.0 {
        return 0.0;
    }
    let mut pts = Vec::with_capacity(4);
    for q in 0..4 {
        let (a, b) = (q * n / 4, (q + 1) * n / 4);
        let mut w: Vec<f64> = eqs[a..b].to_vec();
        let wq = deblurred_width(gallop_contour::fit::median_in_place(&mut w), blur_px);
        if !(wq.is_finite() && wq > 0.0) {
            return 0.0;
        }
        let uq = us[a..b].iter().sum::<f64>() / (b - a) as f64;
        pts.push((uq, wq));
    }
    let mu = pts.iter().map(|p| p.0).sum::<f64>() / 4.0;
    let mw = pts.iter().map(|p| p.1).sum::<f64>() / 4.0;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mu).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mu) * (p.1 - mw)).sum();
    if sxx <= 0.0 || mw <= 0.0 {
        return 0.0;
    }
    sxy / sxx / mw
}

/// Width `w` of a bar whose profile blurred by a Gaussian of standard deviation `blur_px` has
/// equivalent width `eq_px`: for a box of width w convolved with that Gaussian, the integral
/// is w x C and the peak C x erf(w / (2 sqrt(2) s)), so eq = w / erf(w / (2 sqrt(2) s)), which
/// rises from sqrt(2 pi) s at w = 0 towards w. Solved by bisection; an eq below the w = 0
/// value (noise) gives 0.
fn deblurred_width(eq_px: f64, blur_px: f64) -> f64 {
    let s = blur_px.max(1e-3);
    let g = |w: f64| {
        if w < 1e-9 {
            (2.0 * std::f64::consts::PI).sqrt() * s
        } else {
            w / statrs::function::erf::erf(w / (2.0 * std::f64::consts::SQRT_2 * s))
        }
    };
    if eq_px <= g(0.0) {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, eq_px);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if g(mid) < eq_px {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The mask: the pixels whose centre lies within max(width / 2, 0.5) px of the centreline
/// (the simulator's label rule: a line thinner than a pixel still gets a one-pixel trace), in
/// the supported columns and across gaps of at most `bridge` columns. Only those pixels are
/// written. Where the support ends within `bridge` columns of a side of the image, or with
/// the line within its own width (at least 4 px) of the top or bottom border and leaving the
/// image within `4 bridge` columns, the mask goes on along the centreline to the border: a
/// conductor cut by the border has too little of its cross-section and flanks in the frame
/// for the bar response, so the columns before it leaves would otherwise be missed (at close
/// range, a 7 px conductor leaving over the top at a slope of 0.17 is 40 columns of pixels).
fn paint(
    w: u32,
    h: u32,
    curve: &Curve,
    cols: &[(u32, f64)],
    bridge: u32,
    subs: SubRows,
) -> GrayImage {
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
            if u > p + 1 && u - p - 1 <= bridge {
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

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_prompt::synth::{draw_scene, frame_from_luma, Line};

    fn pos(p: [f64; 2]) -> PointPrompt {
        PointPrompt {
            u_px: p[0],
            v_px: p[1],
            positive: true,
        }
    }

    /// Mask IoU with a 1-px tolerance against the band of `line` (half width `half`).
    /// Mask pixels farther than `tol_px` (rows) from every one of `lines`.
    fn pixels_off_lines(mask: &GrayImage, lines: &[Line], tol_px: f64) -> usize {
        mask.enumerate_pixels()
            .filter(|(u, v, p)| {
                p.0[0] > 0
                    && lines
                        .iter()
                        .all(|l| (*v as f64 - l.v_at(*u as f64)).abs() > tol_px)
            })
            .count()
    }

    fn tolerant_hits(mask: &GrayImage, line: &Line) -> (f64, f64) {
        let (mut inside, mut total) = (0usize, 0usize);
        for (u, v, p) in mask.enumerate_pixels() {
            if p.0[0] > 0 {
                total += 1;
                if (v as f64 - line.v_at(u as f64)).abs() <= 0.5 * line.width_px + 1.0 {
                    inside += 1;
                }
            }
        }
        let cols = (0..mask.width())
            .filter(|&u| {
                let c = line.v_at(u as f64).round() as i64;
                (c - 1..=c + 1).any(|v| {
                    v >= 0 && v < mask.height() as i64 && mask.get_pixel(u, v as u32).0[0] > 0
                })
            })
            .count();
        (
            inside as f64 / total.max(1) as f64,
            cols as f64 / mask.width() as f64,
        )
    }

    #[test]
    fn tracks_a_galloping_line_through_frames() {
        let mut tracker = LineTracker::new(LineConfig::default(), 0);
        let line_at = |k: usize| {
            let t = k as f64 / 12.5;
            let mut l = Line::straight(0.02, 100.0, 1.2);
            l.poly[2] = 1e-4;
            l.amp_px = 25.0 * (2.0 * std::f64::consts::PI * 0.5 * t).sin();
            l.wavelength_px = 1280.0;
            l
        };
        for k in 0..20 {
            let l = line_at(k);
            let img = draw_scene(640, 240, &[l], 0.02, 0.7, k as u64);
            let f = frame_from_luma(k * 2, k as f64 / 12.5, &img);
            let out = if k == 0 {
                tracker.init(&f, &[pos([300.0, l.v_at(300.0)])]).unwrap()
            } else {
                tracker.track(&f).unwrap()
            };
            assert!(out.present, "frame {k} lost");
            let (precision, coverage) = tolerant_hits(&out.mask, &l);
            assert!(
                precision > 0.98 && coverage > 0.98,
                "frame {k}: {precision} {coverage}"
            );
        }
        assert_eq!(tracker.reacquisitions(), 0);
    }

    #[test]
    fn reports_loss_and_reacquisition() {
        let mut tracker = LineTracker::new(LineConfig::default(), 0);
        let l = Line::straight(0.0, 80.0, 1.5);
        let present: Vec<bool> = (0..12)
            .map(|k| {
                let lines = if (4..8).contains(&k) { vec![] } else { vec![l] };
                let img = draw_scene(320, 160, &lines, 0.02, 0.7, k as u64);
                let f = frame_from_luma(k, k as f64 / 12.5, &img);
                let out = if k == 0 {
                    tracker.init(&f, &[pos([100.0, 80.0])]).unwrap()
                } else {
                    tracker.track(&f).unwrap()
                };
                assert_eq!(out.present, out.area_px() > 0);
                out.present
            })
            .collect();
        assert_eq!(
            present,
            [true, true, true, true, false, false, false, false, true, true, true, true]
        );
        assert_eq!(tracker.reacquisitions(), 1);
    }

    #[test]
    fn keeps_its_conductor_through_a_crossing() {
        // Two conductors crossing in the middle, one moving up through the other.
        let mut trackers = [
            LineTracker::new(LineConfig::default(), 0),
            LineTracker::new(LineConfig::default(), 1),
        ];
        let lines_at = |k: usize| {
            let a = Line::straight(0.0, 60.0 + 4.0 * k as f64, 1.2);
            let b = Line::straight(0.0, 140.0 - 4.0 * k as f64, 2.0);
            [a, b]
        };
        for k in 0..20 {
            let ls = lines_at(k);
            let img = draw_scene(400, 200, &ls, 0.015, 0.7, k as u64);
            let f = frame_from_luma(k, k as f64 / 12.5, &img);
            for (i, t) in trackers.iter_mut().enumerate() {
                let out = if k == 0 {
                    t.init(&f, &[pos([200.0, ls[i].v_at(200.0)])]).unwrap()
                } else {
                    t.track(&f).unwrap()
                };
                // Near the crossing frame (k = 10) the two coincide; elsewhere each stays on its own.
                if out.present && (k as i64 - 10).abs() > 2 {
                    let (precision, _) = tolerant_hits(&out.mask, &ls[i]);
                    assert!(
                        precision > 0.95,
                        "frame {k}, conductor {i}: precision {precision}"
                    );
                }
            }
        }
    }

    #[test]
    fn single_frame_mode_loses_a_line_that_moves_away_from_the_tap() {
        let mut t = LineTracker::new(LineConfig::single_frame(), 0);
        let mut m = LineTracker::new(LineConfig::default(), 0);
        let mut lost_single = 0;
        for k in 0..12 {
            let l = Line::straight(0.0, 60.0 + 8.0 * k as f64, 1.2);
            let img = draw_scene(300, 200, &[l], 0.015, 0.7, k as u64);
            let f = frame_from_luma(k, k as f64 / 12.5, &img);
            let (a, b) = if k == 0 {
                let p = [pos([150.0, 60.0])];
                (t.init(&f, &p).unwrap(), m.init(&f, &p).unwrap())
            } else {
                (t.track(&f).unwrap(), m.track(&f).unwrap())
            };
            if !a.present {
                lost_single += 1;
            }
            assert!(b.present, "memory tracker lost frame {k}");
        }
        // The line is beyond the 40 px adsorption radius of the tap from frame 6 on.
        assert!(lost_single >= 5, "single-frame lost {lost_single} frames");
    }

    #[test]
    fn a_bundle_is_tracked_as_one_conductor_centred_on_the_bundle() {
        // A four-conductor bundle seen from the side: four thin lines 5 px apart. The tap
        // lands on the outermost; the object is the bundle, centred between them.
        let lines_at = |k: usize| {
            let base = 60.0 + 1.5 * k as f64;
            [0.0, 5.0, 10.0, 15.0].map(|o| Line::straight(0.05, base + o, 0.9))
        };
        let ls = lines_at(0);
        let img = draw_scene(480, 160, &ls, 0.01, 0.7, 1);
        let f0 = frame_from_luma(0, 0.0, &img);
        let mut t = LineTracker::new(LineConfig::default(), 0);
        t.init(&f0, &[pos([240.0, ls[0].v_at(240.0)])]).unwrap();
        assert_eq!(t.sub_offsets.len(), 4, "offsets {:?}", t.sub_offsets);
        for k in 1..8 {
            let ls = lines_at(k);
            let f = frame_from_luma(
                k,
                k as f64 / 12.5,
                &draw_scene(480, 160, &ls, 0.01, 0.7, k as u64),
            );
            let out = t.track(&f).unwrap();
            let m = t.memory().last().unwrap();
            assert!(
                out.present,
                "frame {k}: offsets {:?} width {} contrast {} k {}",
                t.sub_offsets, m.width_px, m.contrast, t.smooth_k
            );
            let centre = |u: f64| ls[0].v_at(u) + 7.5;
            let cl = gallop_contour::fit_centreline(&out.mask, Some(f.luma()), &Default::default())
                .unwrap();
            for p in &cl.points_px {
                assert!((p[1] - centre(p[0])).abs() < 0.5, "frame {k}: {p:?}");
            }
            // Every painted pixel is on one of the sub-lines.
            let (precision, _) = tolerant_hits(&out.mask, &ls[0]);
            let off = pixels_off_lines(&out.mask, &ls, 1.5);
            assert!(
                off == 0 && precision > 0.2,
                "frame {k}: {off} pixels off the sub-lines"
            );
        }
    }

    #[test]
    fn a_prompt_at_a_bundle_centre_starts_on_its_sub_lines() {
        // The adsorbed prompt of a bundle is its centre, in the sky between the sub-lines
        // (here unevenly spaced, as a square bundle seen obliquely), with a steep snow streak
        // close by that a fresh adsorption would take (a 500 kV field clip, suqian).
        let lines_at = |k: usize| {
            let base = 60.0 + 1.5 * k as f64;
            [0.0, 4.9, 11.2, 16.1].map(|o| Line::straight(0.05, base + o, 1.2))
        };
        let centre = |ls: &[Line; 4], u: f64| ls.iter().map(|l| l.v_at(u)).sum::<f64>() / 4.0;
        let ls = lines_at(0);
        let mut streak = Line::straight(-6.0, 0.0, 1.5);
        streak.poly[0] = centre(&ls, 240.0) - 2.5 + 6.0 * 238.5;
        streak.u_range = [237.0, 240.0];
        let img = draw_scene(
            480,
            160,
            &[ls[0], ls[1], ls[2], ls[3], streak],
            0.01,
            0.7,
            4,
        );
        let f0 = frame_from_luma(0, 0.0, &img);
        let mut t = LineTracker::new(LineConfig::default(), 0);
        t.init(&f0, &[pos([240.0, centre(&ls, 240.0)])]).unwrap();
        assert_eq!(t.sub_offsets.len(), 4, "offsets {:?}", t.sub_offsets);
        for k in 1..6 {
            let ls = lines_at(k);
            let f = frame_from_luma(
                k,
                k as f64 / 12.5,
                &draw_scene(480, 160, &ls, 0.01, 0.7, 10 + k as u64),
            );
            let out = t.track(&f).unwrap();
            assert!(out.present, "frame {k} lost");
            // The tracked curve is the bundle's centre...
            let m = t.memory().last().unwrap();
            let worst = (20..460)
                .map(|u| (m.curve.eval(u as f64) - centre(&ls, u as f64)).abs())
                .fold(0.0, f64::max);
            assert!(worst < 0.2, "frame {k}: {worst} px off the bundle centre");
            // ...and so is the mask's centreline (all four sub-lines painted).
            let cl = gallop_contour::fit_centreline(&out.mask, Some(f.luma()), &Default::default())
                .unwrap();
            let mut d: Vec<f64> = cl
                .points_px
                .iter()
                .map(|p| (p[1] - centre(&ls, p[0])).abs())
                .collect();
            let median = gallop_contour::fit::median_in_place(&mut d);
            assert!(median < 0.3, "frame {k}: mask centreline {median} px off");
        }
    }

    #[test]
    fn a_bundle_whose_spread_changes_along_the_image_is_painted_on_its_sub_lines() {
        // A square bundle seen obliquely: its sub-lines spread by a quarter more at one side
        // of the frame than at the other (the span is nearer there).
        let (u0, growth) = (320.0, 0.0004);
        let lines_at = |k: usize| {
            [-8.0, -3.0, 3.0, 8.0].map(|o: f64| {
                let mut l = Line::straight(0.05 + o * growth, 0.0, 1.2);
                l.poly[0] = 80.0 + 1.5 * k as f64 + o * (1.0 - growth * u0);
                l
            })
        };
        let ls = lines_at(0);
        let img = draw_scene(640, 180, &ls, 0.01, 0.7, 21);
        let f0 = frame_from_luma(0, 0.0, &img);
        let mut t = LineTracker::new(LineConfig::default(), 0);
        t.init(&f0, &[pos([u0, ls[0].v_at(u0)])]).unwrap();
        assert_eq!(t.sub_offsets.len(), 4, "offsets {:?}", t.sub_offsets);
        for k in 1..5 {
            let ls = lines_at(k);
            let f = frame_from_luma(
                k,
                k as f64 / 12.5,
                &draw_scene(640, 180, &ls, 0.01, 0.7, 30 + k as u64),
            );
            let out = t.track(&f).unwrap();
            assert!(out.present, "frame {k} lost");
            // Every painted pixel is on a sub-line, at both ends of the frame too.
            let off = pixels_off_lines(&out.mask, &ls, 1.2);
            assert_eq!(off, 0, "frame {k}: growth {}", t.sub_growth_per_px);
        }
    }

    #[test]
    fn widths_are_deblurred() {
        // eq of a box of width w through a blur s, and back.
        for (w, s) in [(0.5, 0.75), (2.0, 0.75), (6.0, 0.75), (3.0, 1.2)] {
            let eq = w / statrs::function::erf::erf(w / (2.0 * std::f64::consts::SQRT_2 * s));
            assert!((deblurred_width(eq, s) - w).abs() < 1e-6, "w {w} s {s}");
        }
        assert_eq!(deblurred_width(1.0, 0.75), 0.0);
        // Measured on a drawn 5 px line (synth blurs by 0.7 px; 4x4 supersampling adds a
        // little): within a quarter pixel.
        let l = Line::straight(0.1, 50.0, 5.0);
        let img = draw_scene(200, 100, &[l], 0.005, 0.7, 3);
        let cols: Vec<(u32, f64)> = (10..190).map(|u| (u, l.v_at(u as f64))).collect();
        let u: Vec<f64> = cols.iter().map(|c| c.0 as f64).collect();
        let v: Vec<f64> = cols.iter().map(|c| c.1).collect();
        let curve = CurveModel::Polynomial { order: 1 }
            .fit(&u, &v, &vec![1.0; u.len()], [10.0, 189.0])
            .unwrap();
        let WidthMeasure {
            width_px: w,
            growth_per_px: growth,
            ..
        } = measure_width(
            &img,
            &curve,
            &cols,
            Polarity::Dark,
            3.0,
            0.75,
            SubRows {
                offsets: &[0.0],
                scale: &|_| 1.0,
                width_at: &|_| 3.0,
            },
            None,
        );
        assert!(
            growth.abs() < 2e-4,
            "a straight line of one width: growth {growth}"
        );
        assert!((w - 5.0).abs() < 0.25, "measured {w}");
    }

    /// A conductor whose width changes along the image (6 px at the left, 4 px at the right,
    /// on a parabola), drawn as 10-column pieces, with bright snow flakes on it and a dark
    /// line (a lattice member) running close beside it over 60 columns; and the truth mask
    /// by the simulator's rule.
    fn tapering_scene(seed: u64) -> (LumaImage, GrayImage) {
        let (w, h) = (640u32, 160u32);
        let width = |u: f64| 4.0 + 2.0 * (1.0 - u / 640.0).powi(2);
        let mut lines: Vec<Line> = (0..64)
            .map(|k| {
                let mut l = Line::straight(0.05, 60.0, width(10.0 * k as f64 + 5.0));
                l.u_range = [10.0 * k as f64 - 0.5, 10.0 * k as f64 + 9.5];
                l
            })
            .collect();
        // A lattice member behind it, crossing steeply at column 320.
        let mut member = Line::straight(3.0, 76.0 - 3.0 * 320.0, 3.0);
        member.u_range = [300.0, 340.0];
        lines.push(member);
        let mut img = draw_scene(w, h, &lines, 0.01, 0.7, seed);
        for k in 0..6 {
            let u = 50.0 + 97.0 * k as f64 + seed as f64;
            gallop_prompt::synth::blob(&mut img, [u, lines[0].v_at(u) + 1.0], 2.5, 0.3);
        }
        let truth = GrayImage::from_fn(w, h, |u, v| {
            let d = (v as f64 - lines[0].v_at(u as f64)).abs() / (1.0f64 + 0.05 * 0.05).sqrt();
            image::Luma([if d <= (0.5 * width(u as f64)).max(0.5) {
                255
            } else {
                0
            }])
        });
        (img, truth)
    }

    fn raw_iou(mask: &GrayImage, truth: &GrayImage) -> f64 {
        let (mut inter, mut union) = (0usize, 0usize);
        for (a, b) in mask.as_raw().iter().zip(truth.as_raw()) {
            inter += usize::from(*a > 0 && *b > 0);
            union += usize::from(*a > 0 || *b > 0);
        }
        inter as f64 / union.max(1) as f64
    }

    #[test]
    fn a_wide_conductor_is_painted_with_its_width_along_the_image() {
        let mut t = LineTracker::new(LineConfig::default(), 0);
        for k in 0..8 {
            let (img, truth) = tapering_scene(k);
            let f = frame_from_luma(k as usize, k as f64 / 12.5, &img);
            let out = if k == 0 {
                t.init(&f, &[pos([320.0, 76.0])]).unwrap()
            } else {
                t.track(&f).unwrap()
            };
            assert!(t.half_depth.is_some(), "measured from its edges");
            let iou = raw_iou(&out.mask, &truth);
            // A 4-6 px line: one width grown linearly, or edges moved by the flakes and the
            // member, cost several per cent; the memory's profile leaves quantisation only.
            assert!(iou > 0.97, "frame {k}: raw IoU {iou}");
            if k >= 2 {
                let p = t.width_profile.as_ref().unwrap();
                for u in [20.0, 320.0, 620.0] {
                    let want = 4.0 + 2.0 * (1.0 - u / 640.0f64).powi(2);
                    assert!(
                        (p.at(u) - want).abs() < 0.12,
                        "frame {k}, u {u}: {}",
                        p.at(u)
                    );
                }
            }
        }
    }

    #[test]
    fn half_depth_widths_are_deblurred() {
        // The blur widens a 3 px bar's half-depth width by a tenth of a pixel, a 4 px one's
        // by a hundredth; the table takes it out.
        assert!((half_depth_width(3.0, 0.75) - 3.09).abs() < 0.01);
        assert!((half_depth_width(4.0, 0.75) - 4.01).abs() < 0.01);
        let t = HalfDepthTable::new(0.75);
        for w in [0.6, 1.5, 3.0, 5.37, 12.0] {
            assert!(
                (t.width(half_depth_width(w, 0.75)) - w).abs() < 0.01,
                "w {w}"
            );
        }
        assert_eq!(t.width(1.0), 0.0, "narrower than the blur itself");
    }

    #[test]
    fn a_conductor_leaving_over_the_top_is_painted_to_the_border() {
        // 6 px wide, rising to the top border at column 200; a second one ends in the frame
        // (at a tower, say) and is not painted beyond its end.
        let rising = Line::straight(-0.2, 40.0, 6.0);
        let mut ending = Line::straight(0.0, 100.0, 6.0);
        ending.u_range = [-1.0, 300.0];
        let mut t = [
            LineTracker::new(LineConfig::default(), 0),
            LineTracker::new(LineConfig::default(), 1),
        ];
        for k in 0..4 {
            let img = draw_scene(400, 140, &[rising, ending], 0.01, 0.7, k);
            let f = frame_from_luma(k as usize, k as f64 / 12.5, &img);
            let outs: Vec<SegmentOutput> = if k == 0 {
                vec![
                    t[0].init(&f, &[pos([60.0, rising.v_at(60.0)])]).unwrap(),
                    t[1].init(&f, &[pos([150.0, 100.0])]).unwrap(),
                ]
            } else {
                t.iter_mut().map(|x| x.track(&f).unwrap()).collect()
            };
            // Where the rising line's band still reaches into the frame (to column 215),
            // its pixels are painted.
            let (mut want, mut got) = (0, 0);
            for u in 170..=215u32 {
                for v in 0..140u32 {
                    let d = (v as f64 - rising.v_at(u as f64)).abs() / (1.04f64).sqrt();
                    if d <= 3.0 {
                        want += 1;
                        got += usize::from(outs[0].mask.get_pixel(u, v).0[0] > 0);
                    }
                }
            }
            let last = t[0].memory().last().unwrap().u_range;
            assert!(
                got as f64 >= 0.9 * want as f64,
                "frame {k}: {got} of {want}, support {last:?}"
            );
            let beyond = (305..400u32)
                .flat_map(|u| (0..140u32).map(move |v| (u, v)))
                .filter(|&(u, v)| outs[1].mask.get_pixel(u, v).0[0] > 0)
                .count();
            assert_eq!(beyond, 0, "frame {k}: painted past the end");
        }
    }

    #[test]
    fn bad_prompts_and_frames_are_clear_errors() {
        let l = Line::straight(0.0, 50.0, 1.0);
        let img = draw_scene(100, 100, &[l], 0.01, 0.7, 1);
        let f = frame_from_luma(0, 0.0, &img);
        let mut t = LineTracker::new(LineConfig::default(), 2);
        assert!(matches!(t.track(&f), Err(SegmentError::NotInitialised)));
        let neg = PointPrompt {
            u_px: 50.0,
            v_px: 50.0,
            positive: false,
        };
        let e = t.init(&f, &[neg]).unwrap_err().to_string();
        assert!(e.contains("no positive prompt"), "{e}");
        let e = t.init(&f, &[pos([150.0, 50.0])]).unwrap_err().to_string();
        assert!(e.contains("outside the 100x100 frame"), "{e}");
        t.init(&f, &[pos([50.0, 50.0])]).unwrap();
        let small = frame_from_luma(1, 0.1, &draw_scene(80, 100, &[l], 0.01, 0.7, 2));
        assert!(matches!(
            t.track(&small),
            Err(SegmentError::FrameSize { .. })
        ));
    }
}
