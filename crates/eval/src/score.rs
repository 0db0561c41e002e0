//! Scores of one run on one clip: fed every analysed frame's [`FrameResult`] beside the truth,
//! then the run's [`Outcome`]; gives per conductor the mask, centreline, identity, tracking
//! and recovery scores and the parameter errors, and per pair the spacing error.

use crate::metrics::{
    centreline_distance_px, score_mask, sorted_by_u, IdentityCounter, JitterAccumulator,
    LabelPixels, RecoveryCounter,
};
use gallop_capture::truth::{FrameTruth, Truth};
use gallop_pipeline::{FrameResult, Outcome};
use gallop_signal::Quantity;
use gallop_signal::{Quality, Status};
use image::GrayImage;
use serde::Serialize;

/// A conductor counts as visible on a frame when its truth mask has at least this many
/// pixels (with masks), or its truth centreline at least two points in the image (without).
pub const MIN_VISIBLE_PX: usize = 3;
/// Columns at which jitter is measured per conductor.
pub const JITTER_COLUMNS: usize = 16;
/// A tracker is "good" again after an occlusion when it is tracked, its centreline is within
/// this mean distance of the truth...
pub const RECOVERED_DISTANCE_PX: f64 = 1.5;
/// ...and its fitted u range covers this share of the truth's in-image u range.
pub const RECOVERED_COVERAGE: f64 = 0.8;

/// A running mean that ignores undefined values.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Mean {
    sum: f64,
    n: usize,
}

impl Mean {
    fn add(&mut self, v: Option<f64>) {
        if let Some(v) = v {
            self.sum += v;
            self.n += 1;
        }
    }

    fn get(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

/// A measured parameter against its truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParamError {
    /// The true value.
    pub truth: f64,
    /// The measured value (`None`: not measurable, see `reason`).
    pub measured: Option<f64>,
    /// Its 95 % interval.
    pub ci95: Option<[f64; 2]>,
    /// `measured - truth`.
    pub error: Option<f64>,
    /// `|error| / truth`.
    pub rel_error: Option<f64>,
    /// Whether the 95 % interval holds the truth.
    pub covered: Option<bool>,
    /// Why it was not measured.
    pub reason: Option<String>,
    /// The run's self-checks on the value (`None` when the run did not measure it).
    pub quality: Option<Status>,
}

impl ParamError {
    /// With the self-checks' status of `value` in `q`, when measured.
    fn checked(self, q: Option<&Quality>, value: &str) -> Self {
        ParamError {
            quality: q.filter(|_| self.measured.is_some()).map(|q| q.of(value)),
            ..self
        }
    }

    fn new<T>(truth: f64, q: Option<&Quantity<T>>, value: impl Fn(&T) -> (f64, [f64; 2])) -> Self {
        match q {
            Some(Quantity::Measured(v)) => {
                let (m, ci) = value(v);
                ParamError {
                    truth,
                    measured: Some(m),
                    ci95: Some(ci),
                    error: Some(m - truth),
                    rel_error: (truth.abs() > 0.0).then(|| (m - truth).abs() / truth.abs()),
                    covered: Some(ci[0] <= truth && truth <= ci[1]),
                    reason: None,
                    quality: None,
                }
            }
            Some(Quantity::NotMeasurable(n)) => Self::missing(truth, n.to_string()),
            None => Self::missing(truth, "the run failed before measuring".into()),
        }
    }

    fn missing(truth: f64, reason: String) -> Self {
        ParamError {
            truth,
            measured: None,
            ci95: None,
            error: None,
            rel_error: None,
            covered: None,
            reason: Some(reason),
            quality: None,
        }
    }
}

/// Every score of one conductor in one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConductorEval {
    /// Scene conductor id (truth mask value = id + 1).
    pub conductor: usize,
    /// The scene's label ("A", "B", ...).
    pub label: String,
    /// Tap index in the run.
    pub tap: usize,
    /// Analysed frames.
    pub frames: usize,
    /// Frames on which the conductor is visible in the truth.
    pub visible_frames: usize,
    /// Visible frames on which the run had the conductor (present, with a centreline).
    pub tracked_visible_frames: usize,
    /// Never lost while visible.
    pub track_success: bool,
    /// Video frame ranges `[first, last]` of analysed frames lost while visible.
    pub lost_ranges: Vec<[usize; 2]>,
    /// Mean raw IoU over the frames where the truth or the prediction has pixels.
    pub iou: Option<f64>,
    /// Mean 1-px-tolerant IoU over the same frames.
    pub iou_tolerant: Option<f64>,
    /// Mean raw precision over frames with a predicted mask.
    pub precision: Option<f64>,
    /// Mean tolerant precision over frames with a predicted mask.
    pub precision_tolerant: Option<f64>,
    /// Mean raw recall over frames with truth pixels.
    pub recall: Option<f64>,
    /// Mean tolerant recall over frames with truth pixels.
    pub recall_tolerant: Option<f64>,
    /// Mean over frames of the mean perpendicular truth-to-fit distance, px.
    pub centreline_distance_px: Option<f64>,
    /// Static-edge jitter, px ([`JitterAccumulator`]).
    pub jitter_px: Option<f64>,
    /// The mean signed fitted-minus-truth offset removed before the jitter, px.
    pub bias_px: Option<f64>,
    /// Identity changes ([`IdentityCounter`]).
    pub id_switches: usize,
    /// Identity changes per 500 video frames of clip.
    pub id_switches_per_500: f64,
    /// Analysed frames on which the tracker followed another conductor.
    pub frames_on_other: usize,
    /// Video frame ranges `[first, last]` of analysed frames on another conductor.
    pub other_ranges: Vec<[usize; 2]>,
    /// Per truth occlusion of this conductor, video frames to recover after it ended
    /// (`None`: never).
    pub recovery_frames: Vec<Option<usize>>,
    /// Amplitude against the truth, metres.
    pub amplitude_m: ParamError,
    /// Frequency against the truth, Hz.
    pub frequency_hz: ParamError,
}

/// The spacing of one pair against the truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairEval {
    /// Scene ids of the pair.
    pub conductors: [usize; 2],
    /// Minimum spacing against the truth, metres.
    pub min_spacing_m: ParamError,
}

/// Ranges of frame indices, built one frame at a time.
#[derive(Debug, Clone, Default, PartialEq)]
struct Ranges {
    done: Vec<[usize; 2]>,
    open: Option<[usize; 2]>,
}

impl Ranges {
    fn push(&mut self, index: usize, on: bool) {
        match (on, &mut self.open) {
            (true, Some(r)) => r[1] = index,
            (true, None) => self.open = Some([index, index]),
            (false, open) => {
                if let Some(r) = open.take() {
                    self.done.push(r);
                }
            }
        }
    }

    fn finish(mut self) -> Vec<[usize; 2]> {
        if let Some(r) = self.open.take() {
            self.done.push(r);
        }
        self.done
    }
}

#[derive(Debug, Clone)]
struct ConductorScorer {
    id: usize,
    label: u8,
    frames: usize,
    visible: usize,
    tracked_visible: usize,
    lost: Ranges,
    iou: Mean,
    iou_tol: Mean,
    precision: Mean,
    precision_tol: Mean,
    recall: Mean,
    recall_tol: Mean,
    distance: Mean,
    jitter: Option<JitterAccumulator>,
    identity: IdentityCounter,
    other: Ranges,
    recovery: RecoveryCounter,
}

/// Accumulates the scores of one run on one clip.
#[derive(Debug, Clone)]
pub struct RunScorer {
    conductors: Vec<ConductorScorer>,
    tol_px: u32,
    width: u32,
}

impl RunScorer {
    /// A scorer for a run whose taps are on the scene conductors `conductors` (tap order),
    /// matching mask pixels within `tol_px`.
    pub fn new(truth: &Truth, conductors: &[usize], tol_px: u32, width: u32) -> Self {
        let conductors = conductors
            .iter()
            .map(|&id| {
                let ends: Vec<f64> = truth
                    .occlusions
                    .iter()
                    .filter(|o| o.conductor == id)
                    .map(|o| o.end_s)
                    .collect();
                ConductorScorer {
                    id,
                    label: (id + 1).min(255) as u8,
                    frames: 0,
                    visible: 0,
                    tracked_visible: 0,
                    lost: Ranges::default(),
                    iou: Mean::default(),
                    iou_tol: Mean::default(),
                    precision: Mean::default(),
                    precision_tol: Mean::default(),
                    recall: Mean::default(),
                    recall_tol: Mean::default(),
                    distance: Mean::default(),
                    jitter: None,
                    identity: IdentityCounter::new((id + 1).min(255) as u8),
                    other: Ranges::default(),
                    recovery: RecoveryCounter::new(&ends),
                }
            })
            .collect();
        RunScorer {
            conductors,
            tol_px,
            width,
        }
    }

    /// Scores one analysed frame. `labels` / `label_px` are the truth mask and its gathered
    /// pixels (absent for a capture without masks).
    pub fn push(
        &mut self,
        result: &FrameResult,
        truth: &FrameTruth,
        labels: Option<(&GrayImage, &LabelPixels)>,
    ) {
        let index = result.frame_index;
        for (k, s) in self.conductors.iter_mut().enumerate() {
            let Some(cf) = result.conductors.get(k) else {
                continue;
            };
            s.frames += 1;
            let truth_line = truth
                .centrelines
                .get(s.id)
                .map(|c| sorted_by_u(&c.points_px))
                .unwrap_or_default();
            let visible = match labels {
                Some((_, lp)) => lp.count(s.label) >= MIN_VISIBLE_PX,
                None => truth_line.len() >= 2,
            };
            let fitted = cf.centreline.as_ref().filter(|_| cf.output.present);
            let tracked = fitted.is_some();
            if visible {
                s.visible += 1;
                s.tracked_visible += tracked as usize;
            }
            s.lost.push(index, visible && !tracked);
            // Jitter columns: the central 80 % of the first truth line seen, inside the image.
            if s.jitter.is_none() && truth_line.len() >= 2 {
                let u0 = truth_line[0][0].max(0.0);
                let u1 = truth_line[truth_line.len() - 1][0].min(self.width as f64 - 1.0);
                if u1 > u0 {
                    s.jitter = Some(JitterAccumulator::spread(u0, u1, JITTER_COLUMNS));
                }
            }
            let dist = match (fitted, truth_line.len() >= 2) {
                (Some(cl), true) => centreline_distance_px(&cl.points_px, &truth_line),
                _ => None,
            };
            s.distance.add(dist);
            if let Some(j) = &mut s.jitter {
                if truth_line.len() >= 2 {
                    match fitted {
                        Some(cl) => {
                            let f = |u: f64| cl.v_at(u);
                            j.push(Some(&f), &truth_line);
                        }
                        None => j.push(None, &truth_line),
                    }
                }
            }
            let coverage = match (fitted, truth_line.len() >= 2) {
                (Some(cl), true) => {
                    let (t0, t1) = (
                        truth_line[0][0].max(0.0),
                        truth_line[truth_line.len() - 1][0].min(self.width as f64 - 1.0),
                    );
                    let (f0, f1) = (cl.u_range_px[0].max(t0), cl.u_range_px[1].min(t1));
                    if t1 > t0 {
                        ((f1 - f0) / (t1 - t0)).clamp(0.0, 1.0)
                    } else {
                        0.0
                    }
                }
                _ => 0.0,
            };
            let good = tracked
                && dist.is_some_and(|d| d <= RECOVERED_DISTANCE_PX)
                && coverage >= RECOVERED_COVERAGE;
            s.recovery.push(index, result.t_s, good);
            if let Some((labels, lp)) = labels {
                let pred = &cf.output.mask;
                let m = if cf.output.present {
                    score_mask(pred, labels, lp, s.label, self.tol_px)
                } else {
                    // A lost conductor predicts nothing, whatever its mask buffer holds.
                    score_mask(
                        &GrayImage::new(pred.width(), pred.height()),
                        labels,
                        lp,
                        s.label,
                        self.tol_px,
                    )
                };
                s.iou.add(m.iou());
                s.iou_tol.add(m.iou_tolerant());
                s.precision.add(m.precision());
                s.precision_tol.add(m.precision_tolerant());
                s.recall.add(m.recall());
                s.recall_tol.add(m.recall_tolerant());
                let id = m.identity(s.label);
                s.identity.push(id);
                s.other.push(index, id.is_some_and(|i| i != s.label));
            } else {
                // Without masks, identity by the nearest truth centreline.
                let id = fitted.and_then(|cl| {
                    truth
                        .centrelines
                        .iter()
                        .enumerate()
                        .filter_map(|(c, tl)| {
                            let tl = sorted_by_u(&tl.points_px);
                            centreline_distance_px(&cl.points_px, &tl).map(|d| (c, d))
                        })
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .map(|(c, _)| (c + 1).min(255) as u8)
                });
                s.identity.push(id);
                s.other.push(index, id.is_some_and(|i| i != s.label));
            }
        }
    }

    /// The scores, with the parameter errors from the run's outcome (`None` when the run
    /// failed before measuring).
    pub fn finish(
        self,
        truth: &Truth,
        outcome: Option<&Outcome>,
    ) -> (Vec<ConductorEval>, Vec<PairEval>) {
        let per_500 = 500.0 / truth.frame_count.max(1) as f64;
        let m = outcome.map(|o| &o.measurement);
        let taps: Vec<usize> = self.conductors.iter().map(|c| c.id).collect();
        let conductors = self
            .conductors
            .into_iter()
            .enumerate()
            .map(|(k, s)| {
                let t = &truth.conductors[s.id];
                let res = m.and_then(|m| m.conductors.get(k));
                ConductorEval {
                    conductor: s.id,
                    label: t.label.clone(),
                    tap: k,
                    frames: s.frames,
                    visible_frames: s.visible,
                    tracked_visible_frames: s.tracked_visible,
                    track_success: s.visible > 0 && s.tracked_visible == s.visible,
                    lost_ranges: s.lost.finish(),
                    iou: s.iou.get(),
                    iou_tolerant: s.iou_tol.get(),
                    precision: s.precision.get(),
                    precision_tolerant: s.precision_tol.get(),
                    recall: s.recall.get(),
                    recall_tolerant: s.recall_tol.get(),
                    centreline_distance_px: s.distance.get(),
                    jitter_px: s.jitter.as_ref().and_then(|j| j.jitter_px()),
                    bias_px: s.jitter.as_ref().and_then(|j| j.bias_px()),
                    id_switches: s.identity.switches(),
                    id_switches_per_500: s.identity.switches() as f64 * per_500,
                    frames_on_other: s.identity.frames_on_other(),
                    other_ranges: s.other.finish(),
                    recovery_frames: s.recovery.recoveries(),
                    amplitude_m: ParamError::new(t.amplitude_m, res.map(|r| &r.amplitude), |a| {
                        (a.amplitude_m, a.ci95_m)
                    })
                    .checked(res.map(|r| &r.quality), "amplitude_m"),
                    frequency_hz: ParamError::new(t.frequency_hz, res.map(|r| &r.frequency), |f| {
                        (f.frequency_hz, f.ci95_hz)
                    })
                    .checked(res.map(|r| &r.quality), "frequency_hz"),
                }
            })
            .collect();
        let pairs = truth
            .spacings
            .iter()
            .filter_map(|sp| {
                let (ka, kb) = (
                    taps.iter().position(|&c| c == sp.a)?,
                    taps.iter().position(|&c| c == sp.b)?,
                );
                let pair = m.and_then(|m| {
                    m.pairs
                        .iter()
                        .find(|p| (p.a, p.b) == (ka, kb) || (p.a, p.b) == (kb, ka))
                });
                let q = pair.map(|p| &p.spacing);
                let err = match (m, q) {
                    (Some(_), None) => ParamError::missing(
                        sp.min_spacing_m,
                        format!("the run did not measure taps {ka} and {kb} as a pair"),
                    ),
                    _ => ParamError::new(sp.min_spacing_m, q, |s| (s.min_spacing_m, s.ci95_m))
                        .checked(pair.map(|p| &p.quality), "min_spacing_m"),
                };
                Some(PairEval {
                    conductors: [sp.a, sp.b],
                    min_spacing_m: err,
                })
            })
            .collect();
        (conductors, pairs)
    }
}
