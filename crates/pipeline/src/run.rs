//! One measurement run, fed one frame at a time: the streaming core every command shares.
//!
//! [`Run`] is push-based so a live camera can drive it as well as a capture folder. One frame
//! goes through it like this:
//!
//! 1. [`Run::push`] on the first frame turns the operator's taps into prompts (stage 1,
//!    `gallop_prompt::adsorb_all`) and starts one `Segmenter` per conductor through a
//!    [`TrackSession`]; the frame is each tracker's global anchor;
//! 2. on every frame [`TrackSession::step`] asks each conductor's tracker for a mask (stage 2,
//!    in parallel on the rayon pool: trackers are independent, one memory each, as the paper's
//!    per-conductor SAM2 instances), then the occlusion / crossing stage sees all masks of the
//!    frame together, and each mask is fitted to a centreline (stage 3,
//!    `gallop_contour::fit_columns_with_prior`); a lost conductor has no centreline;
//! 3. [`Run::push`] keeps the frame time and the 200 centreline points per conductor (never
//!    the frame, so memory is flat in clip length) and returns the [`FrameResult`] for sinks;
//! 4. [`Run::finish`] maps the centrelines to metres and measures the galloping parameters
//!    (stage 4, `gallop_signal::measure`, which runs `gallop_geometry`).
//!
//! [`measure_capture`] drives a `Run` from a capture folder and hands every frame's result to
//! the [`FrameSink`]s.

use crate::checks::Checks;
use crate::history::History;
use crate::stabilise::{StabiliseConfig, Stabiliser};
pub use crate::window::Window;
use gallop_capture::{Capture, CaptureError, CaptureMeta, Frame, Sensors};
use gallop_contour::{
    fit_columns_with_prior, Centreline, ContourConfig, ContourFailure, MaskColumns,
};
use gallop_geometry::Stabilisation;
use gallop_prompt::{adsorb_all, AdsorbConfig, Adsorbed, PromptError};
use gallop_report::report::Naming;
use gallop_segment::{
    OcclusionConfig, OcclusionReport, OcclusionStage, PointPrompt, SegmentError, SegmentOutput,
    Segmenter, SegmenterFactory, TrackLog,
};
use gallop_signal::{MeasureConfig, MeasureError, Measurement};
use rayon::prelude::*;
use serde::Serialize;

/// Default analysis rate: the paper analyses 10-15 fps of a 25 fps video (§3.4.3).
pub const DEFAULT_ANALYSIS_FPS: f64 = 12.5;

/// The operator's input on the first frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Taps {
    /// One tap per conductor, in click order, `[u_px, v_px]`.
    pub clicks_px: Vec<[f64; 2]>,
    /// Negative taps: structures that are not conductors (a branch the adsorption picked).
    pub negatives_px: Vec<[f64; 2]>,
}

/// Every setting of a run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Frames per second analysed (at most the video's rate).
    pub analysis_fps: f64,
    /// Stage 1.
    pub adsorb: AdsorbConfig,
    /// Stages 2 and 3.
    pub session: SessionConfig,
    /// Stage 4 (geometry and signal).
    pub measure: MeasureConfig,
    /// The operator's names for the conductors, one per tap in click order (`None`: `A`,
    /// `B`, ... in spatial order).
    pub names: Option<Vec<String>>,
    /// The tap the operator marked as the ground (earth) wire, named `G`.
    pub ground_wire: Option<usize>,
    /// Camera-shake removal before stage 4.
    pub stabilise: StabiliseConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            analysis_fps: DEFAULT_ANALYSIS_FPS,
            adsorb: AdsorbConfig::default(),
            session: SessionConfig::default(),
            measure: MeasureConfig::default(),
            names: None,
            ground_wire: None,
            stabilise: StabiliseConfig::default(),
        }
    }
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The capture could not be read.
    #[error(transparent)]
    Capture(#[from] CaptureError),
    /// A tap could not become a prompt.
    #[error(transparent)]
    Prompt(#[from] PromptError),
    /// A segmentation backend failed on a frame.
    #[error("frame {frame}: {cause}")]
    Segment {
        /// Video frame index.
        frame: usize,
        /// What failed.
        cause: SegmentError,
    },
    /// Pixels could not become metres for the whole clip.
    #[error(transparent)]
    Measure(#[from] MeasureError),
    /// A sink failed (writing overlays, scoring, ...).
    #[error("{0}")]
    Sink(String),
    /// No conductor was tapped.
    #[error("no conductor tapped: give at least one --click u,v on frame 0")]
    NoTaps,
    /// The analysis rate is not a positive number.
    #[error("analysis fps = {0} must be a number > 0")]
    AnalysisFps(f64),
    /// The laser conductor names a tap that does not exist.
    #[error("the laser conductor is tap {laser} but only {taps} conductor(s) were tapped")]
    LaserConductor {
        /// The laser conductor's tap index.
        laser: usize,
        /// How many conductors were tapped.
        taps: usize,
    },
    /// A frame came at or before the last one pushed.
    #[error("frame {frame} pushed after frame {after}: frames must come in order")]
    OutOfOrder {
        /// The frame pushed.
        frame: usize,
        /// The last frame pushed before it.
        after: usize,
    },
    /// A contour-stage setting is out of range.
    #[error("invalid contour settings: {0}")]
    ContourSettings(gallop_contour::InvalidSetting),
    /// The run ended before any frame was pushed.
    #[error("the capture has no frames to analyse")]
    NoFrames,
    /// The conductors' names or the ground-wire tap do not fit the taps.
    #[error("{0}")]
    Naming(String),
}

/// Which frames of a video of `fps` are analysed at `analysis_fps`: frame `i` is kept when it
/// is the first frame at or after an analysis tick, so 25 -> 12.5 keeps every second frame
/// and 30 -> 12.5 keeps frames as evenly as the video allows.
pub fn analysed(i: usize, fps: f64, analysis_fps: f64) -> bool {
    if analysis_fps >= fps {
        return true;
    }
    let tick = |k: usize| (k as f64 * analysis_fps / fps + 1e-9).floor() as i64;
    i == 0 || tick(i) != tick(i - 1)
}

/// A sink that sees every analysed frame and its result as they happen.
pub trait FrameSink {
    /// Called once per analysed frame, in order.
    fn frame(&mut self, frame: &Frame, result: &FrameResult) -> Result<(), PipelineError>;
}

/// What a run found, besides the measurement: the prompts and the tracking history.
#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    /// Backend name.
    pub segmenter: &'static str,
    /// The adsorbed taps (P_center and the rest), in click order.
    pub prompts: Vec<Adsorbed>,
    /// Per conductor presence history.
    pub logs: Vec<TrackLog>,
    /// Per conductor: analysed frames that had a usable centreline.
    pub centreline_frames: Vec<usize>,
    /// Analysed frames.
    pub frames: usize,
    /// Video frame index of the first and last analysed frame.
    pub frame_range: [usize; 2],
}

/// The full result of a run.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Galloping parameters (stage 4).
    pub measurement: Measurement,
    /// Prompts and tracking (stages 1-3).
    pub tracking: Tracking,
    /// The conductors' names, in click order.
    pub naming: Naming,
    /// What the stabilisation measured and removed.
    pub stabilisation: Stabilisation,
}

/// Settings of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    /// The occlusion / crossing stage (`None`: skip it, the ablation row).
    pub occlusion: Option<OcclusionConfig>,
    /// The contour stage.
    pub contour: ContourConfig,
    /// Run the conductors' trackers and fits in parallel.
    pub parallel: bool,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            occlusion: Some(OcclusionConfig::default()),
            contour: ContourConfig::default(),
            parallel: true,
        }
    }
}

/// One conductor on one frame.
#[derive(Debug, Clone)]
pub struct ConductorFrame {
    /// The backend's output after the occlusion / crossing stage (visible mask, presence).
    pub output: SegmentOutput,
    /// What the occlusion stage found and did.
    pub occlusion: OcclusionReport,
    /// The fitted centreline, when the conductor is present and its mask usable.
    pub centreline: Option<Centreline>,
    /// Why there is no centreline although the conductor is present.
    pub contour_failure: Option<ContourFailure>,
}

/// All conductors on one frame.
#[derive(Debug, Clone)]
pub struct FrameResult {
    /// Video frame index.
    pub frame_index: usize,
    /// Frame time, seconds.
    pub t_s: f64,
    /// Per conductor, in click order.
    pub conductors: Vec<ConductorFrame>,
    /// Wall time of each stage on this frame.
    pub timing: StageTiming,
}

/// Wall time spent per stage on one frame, milliseconds (the luma plane is computed by the
/// first stage that reads it, usually the segmenter).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTiming {
    /// The trackers (all conductors).
    pub segment_ms: f64,
    /// The occlusion / crossing stage.
    pub occlusion_ms: f64,
    /// The contour fits (all conductors).
    pub contour_ms: f64,
    /// Measuring the camera shake on the background.
    pub stabilise_ms: f64,
}

/// Trackers, occlusion stage and contour settings for the conductors of one capture.
pub struct TrackSession {
    trackers: Vec<Box<dyn Segmenter>>,
    stage: Option<OcclusionStage>,
    logs: Vec<TrackLog>,
    cfg: SessionConfig,
}

impl std::fmt::Debug for TrackSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrackSession")
            .field("conductors", &self.trackers.len())
            .field("cfg", &self.cfg)
            .finish()
    }
}

/// The prompts for one conductor from its adsorbed tap and the session's negative taps.
pub fn prompts_for(tap: &Adsorbed, negatives: &[[f64; 2]]) -> Vec<PointPrompt> {
    let mut p = vec![PointPrompt {
        u_px: tap.centre_px[0],
        v_px: tap.centre_px[1],
        positive: true,
    }];
    p.extend(negatives.iter().map(|n| PointPrompt {
        u_px: n[0],
        v_px: n[1],
        positive: false,
    }));
    p
}

impl TrackSession {
    /// Creates one tracker per conductor with `factory`, initialises each on `frame` with its
    /// prompts, and returns the session with frame 0's result.
    pub fn start(
        factory: &dyn SegmenterFactory,
        frame: &Frame,
        prompts: &[Vec<PointPrompt>],
        cfg: SessionConfig,
    ) -> Result<(Self, FrameResult), SegmentError> {
        cfg.contour.validate().map_err(|m| SegmentError::Settings {
            stage: "contour",
            message: m.to_string(),
        })?;
        let mut trackers = Vec::with_capacity(prompts.len());
        for i in 0..prompts.len() {
            trackers.push(factory.create(i)?);
        }
        let stage = cfg
            .occlusion
            .clone()
            .map(|c| OcclusionStage::new(c, prompts.len()));
        let mut s = TrackSession {
            trackers,
            stage,
            logs: vec![TrackLog::new(); prompts.len()],
            cfg,
        };
        let t0 = std::time::Instant::now();
        let outputs = s.run(|t, i| t.init(frame, &prompts[i]))?;
        let r = s.finish(frame, outputs, t0);
        Ok((s, r))
    }

    /// Tracks every conductor on the next analysed frame.
    pub fn step(&mut self, frame: &Frame) -> Result<FrameResult, SegmentError> {
        let t0 = std::time::Instant::now();
        let outputs = self.run(|t, _| t.track(frame))?;
        Ok(self.finish(frame, outputs, t0))
    }

    /// Corrects conductor `i` on `frame` with new prompts (all other conductors are tracked as
    /// usual on that frame).
    pub fn correct(
        &mut self,
        i: usize,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<FrameResult, SegmentError> {
        let t0 = std::time::Instant::now();
        let outputs = self.run(|t, k| {
            if k == i {
                t.correct(frame, prompts)
            } else {
                t.track(frame)
            }
        })?;
        Ok(self.finish(frame, outputs, t0))
    }

    /// Each conductor's presence history.
    pub fn logs(&self) -> &[TrackLog] {
        &self.logs
    }

    /// Number of conductors.
    pub fn len(&self) -> usize {
        self.trackers.len()
    }

    /// Whether the session tracks no conductor.
    pub fn is_empty(&self) -> bool {
        self.trackers.is_empty()
    }

    fn run(
        &mut self,
        f: impl Fn(&mut Box<dyn Segmenter>, usize) -> Result<SegmentOutput, SegmentError> + Sync,
    ) -> Result<Vec<SegmentOutput>, SegmentError> {
        if self.cfg.parallel {
            self.trackers
                .par_iter_mut()
                .enumerate()
                .map(|(i, t)| f(t, i))
                .collect()
        } else {
            self.trackers
                .iter_mut()
                .enumerate()
                .map(|(i, t)| f(t, i))
                .collect()
        }
    }

    fn finish(
        &mut self,
        frame: &Frame,
        mut outputs: Vec<SegmentOutput>,
        t0: std::time::Instant,
    ) -> FrameResult {
        let t1 = std::time::Instant::now();
        let corrected = match &mut self.stage {
            Some(stage) => stage.apply(frame, &mut outputs),
            None => outputs
                .iter()
                .map(|o| gallop_segment::Corrected {
                    columns: MaskColumns::from_mask(&o.mask),
                    prior_px: Vec::new(),
                    report: OcclusionReport::default(),
                })
                .collect(),
        };
        let t2 = std::time::Instant::now();
        let luma = frame.luma();
        let contour = &self.cfg.contour;
        let fit_one = |(o, c): (SegmentOutput, gallop_segment::Corrected)| {
            let (centreline, contour_failure) = if o.present {
                match fit_columns_with_prior(c.columns, &c.prior_px, Some(luma), contour) {
                    Ok(cl) => (Some(cl), None),
                    Err(e) => (None, Some(e)),
                }
            } else {
                (None, None)
            };
            ConductorFrame {
                output: o,
                occlusion: c.report,
                centreline,
                contour_failure,
            }
        };
        let pairs: Vec<_> = outputs.into_iter().zip(corrected).collect();
        let conductors: Vec<ConductorFrame> = if self.cfg.parallel {
            pairs.into_par_iter().map(fit_one).collect()
        } else {
            pairs.into_iter().map(fit_one).collect()
        };
        for (log, c) in self.logs.iter_mut().zip(&conductors) {
            log.push(frame.index, c.output.present);
        }
        let t3 = std::time::Instant::now();
        let ms = |a: std::time::Instant, b: std::time::Instant| (b - a).as_secs_f64() * 1e3;
        FrameResult {
            frame_index: frame.index,
            t_s: frame.t_s,
            conductors,
            timing: StageTiming {
                segment_ms: ms(t0, t1),
                occlusion_ms: ms(t1, t2),
                contour_ms: ms(t2, t3),
                stabilise_ms: 0.0,
            },
        }
    }
}

/// A measurement in progress.
pub struct Run {
    meta: CaptureMeta,
    sensors: Sensors,
    factory: Box<dyn SegmenterFactory>,
    taps: Taps,
    config: RunConfig,
    session: Option<TrackSession>,
    prompts: Vec<Adsorbed>,
    history: History,
    first_last: [usize; 2],
    checks: Checks,
    stabiliser: Stabiliser,
}

impl std::fmt::Debug for Run {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Run")
            .field("segmenter", &self.factory.name())
            .field("frames", &self.history.len())
            .finish()
    }
}

impl Run {
    /// Prepares a run; nothing is tracked until the first frame is pushed.
    pub fn new(
        meta: &CaptureMeta,
        sensors: &Sensors,
        factory: Box<dyn SegmenterFactory>,
        taps: Taps,
        config: RunConfig,
    ) -> Result<Self, PipelineError> {
        if taps.clicks_px.is_empty() {
            return Err(PipelineError::NoTaps);
        }
        if !(config.analysis_fps.is_finite() && config.analysis_fps > 0.0) {
            return Err(PipelineError::AnalysisFps(config.analysis_fps));
        }
        let n = taps.clicks_px.len();
        if config.measure.geometry.laser_conductor >= n {
            return Err(PipelineError::LaserConductor {
                laser: config.measure.geometry.laser_conductor,
                taps: n,
            });
        }
        config
            .session
            .contour
            .validate()
            .map_err(PipelineError::ContourSettings)?;
        let click_order: Vec<usize> = (0..n).collect();
        Naming::assign(&click_order, config.names.as_deref(), config.ground_wire)
            .map_err(PipelineError::Naming)?;
        Ok(Run {
            meta: meta.clone(),
            sensors: sensors.clone(),
            factory,
            taps,
            session: None,
            prompts: Vec::new(),
            history: History::new(n),
            first_last: [0, 0],
            checks: Checks::default(),
            stabiliser: Stabiliser::new(config.stabilise.clone()),
            config,
        })
    }

    /// The frame rate frames are analysed at.
    pub fn analysis_fps(&self) -> f64 {
        self.config.analysis_fps.min(self.meta.fps)
    }

    /// The prompts made from the taps (empty before the first frame).
    pub fn prompts(&self) -> &[Adsorbed] {
        &self.prompts
    }

    /// Tracks one analysed frame; the first one starts the trackers from the taps.
    pub fn push(&mut self, frame: &Frame) -> Result<FrameResult, PipelineError> {
        let seg = |cause| PipelineError::Segment {
            frame: frame.index,
            cause,
        };
        let margin = self.stabilise_margin_px();
        let mut result = match &mut self.session {
            None => {
                self.prompts = adsorb_all(
                    frame.luma(),
                    &self.taps.clicks_px,
                    &self.taps.negatives_px,
                    &self.config.adsorb,
                )?;
                let prompts: Vec<Vec<PointPrompt>> = self
                    .prompts
                    .iter()
                    .map(|p| prompts_for(p, &self.taps.negatives_px))
                    .collect();
                let (session, r) = TrackSession::start(
                    self.factory.as_ref(),
                    frame,
                    &prompts,
                    self.config.session.clone(),
                )
                .map_err(seg)?;
                self.session = Some(session);
                self.first_last = [frame.index, frame.index];
                let t = std::time::Instant::now();
                self.stabiliser
                    .start(frame, &self.meta.camera, &lines_of(&r), margin);
                (r, t.elapsed())
            }
            Some(session) => {
                if frame.index <= self.first_last[1] {
                    return Err(PipelineError::OutOfOrder {
                        frame: frame.index,
                        after: self.first_last[1],
                    });
                }
                self.first_last[1] = frame.index;
                // The shake is measured beside the trackers, on another core: it masks the
                // conductors where they were on the previous frame, widened by how far they
                // moved since the frame before.
                let (lines, moved_px) = recent_lines(&self.history.centrelines);
                let stabiliser = &mut self.stabiliser;
                let (r, took) = rayon::join(
                    || session.step(frame),
                    || {
                        let t = std::time::Instant::now();
                        stabiliser.track(frame, &lines, margin + moved_px);
                        t.elapsed()
                    },
                );
                (r.map_err(seg)?, took)
            }
        };
        result.0.timing.stabilise_ms = result.1.as_secs_f64() * 1e3;
        let result = result.0;
        let h = &mut self.history;
        h.times_s.push(frame.t_s);
        h.indices.push(frame.index);
        self.checks.frame(frame, &self.prompts, &result);
        for (c, cf) in result.conductors.iter().enumerate() {
            h.present[c].push(cf.output.present);
            h.centrelines[c].push(cf.centreline.as_ref().map(|cl| cl.points_px.clone()));
        }
        Ok(result)
    }

    /// How far across a conductor's line the stabilisation keeps off: half the widest
    /// conductor (a bundle's full width) and a margin for the reduced image's pixels.
    fn stabilise_margin_px(&self) -> f64 {
        let widest = self.prompts.iter().map(|p| p.width_px).fold(0.0, f64::max);
        widest / 2.0 + self.config.stabilise.margin_px
    }

    /// Maps the centrelines to metres and measures the galloping parameters over every frame
    /// pushed (and not forgotten).
    pub fn finish(self) -> Result<Outcome, PipelineError> {
        self.estimate(None)
    }

    /// Measures the frames of the last `window_s` seconds (all held frames with `None`),
    /// without ending the run: a live run's rolling estimate. It is the same stage 4 as
    /// [`Run::finish`]; over every frame it gives exactly what `finish` gives. The tracking
    /// self-checks (on a line) judge the window too; whether the tap is conductor-like is
    /// judged on the first frame.
    pub fn estimate(&self, window_s: Option<f64>) -> Result<Outcome, PipelineError> {
        self.window(window_s)?.measure()
    }

    /// A copy of what stage 4 needs of the last `window_s` seconds (all held frames with
    /// `None`), to be measured ([`Window::measure`]) on another thread while tracking goes on.
    pub fn window(&self, window_s: Option<f64>) -> Result<Window, PipelineError> {
        let Some(session) = &self.session else {
            return Err(PipelineError::NoFrames);
        };
        let h = &self.history;
        let k = match (window_s, h.times_s.last()) {
            (Some(w), Some(&last)) => h.first_at(last - w),
            _ => 0,
        };
        let tracking = Tracking {
            segmenter: self.factory.name(),
            prompts: self.prompts.clone(),
            logs: if k == 0 && h.forgotten == 0 {
                session.logs().to_vec()
            } else {
                h.logs_from(k)
            },
            centreline_frames: h.centreline_frames_from(k),
            frames: h.len() - k,
            frame_range: [h.indices[k], self.first_last[1]],
        };
        Ok(Window {
            camera: self.meta.camera,
            sensors: self.sensors.clone(),
            measure: self.config.measure.clone(),
            names: self.config.names.clone(),
            ground_wire: self.config.ground_wire,
            times_s: h.times_s[k..].to_vec(),
            centrelines: h.lines_from(k),
            shake: self.stabiliser.record_from(k),
            checks: self.checks.window(k),
            tracking,
        })
    }

    /// Forgets the frames older than `keep_s` seconds before the last one pushed (a live
    /// run keeps its longest window; memory stays flat); returns how many went.
    pub fn forget_older_than(&mut self, keep_s: f64) -> usize {
        let Some(&last) = self.history.times_s.last() else {
            return 0;
        };
        let k = self.history.first_at(last - keep_s);
        self.stabiliser.forget(k);
        self.checks.forget(k);
        if let Some(&t0) = self.history.times_s.get(k) {
            self.sensors.forget_before(t0);
        }
        self.history.forget(k)
    }

    /// Sensor readings that arrived while the run goes on (a live gimbal and laser); returns
    /// how many were refused for coming at or before a track's last reading.
    pub fn push_sensors(&mut self, rows: &[gallop_capture::SensorRow]) -> usize {
        self.sensors.append(rows)
    }

    /// The sensor log held (what the next estimate maps with).
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }

    /// Analysed frames held for stage 4.
    pub fn frames_held(&self) -> usize {
        self.history.len()
    }

    /// Time of the last frame pushed, seconds.
    pub fn last_time_s(&self) -> Option<f64> {
        self.history.times_s.last().copied()
    }
}

/// Each conductor's latest centreline and the most any of them moved between its last two,
/// pixels (capped: a conductor that jumped was re-acquired, not moving that fast).
fn recent_lines(centrelines: &[Vec<Option<Vec<[f64; 2]>>>]) -> (Vec<&[[f64; 2]]>, f64) {
    let mut moved = 0.0f64;
    let mut lines = Vec::new();
    for c in centrelines {
        let Some(Some(last)) = c.last() else { continue };
        lines.push(last.as_slice());
        if let Some(Some(prev)) = c.len().checked_sub(2).map(|k| &c[k]) {
            for (a, b) in last.iter().zip(prev) {
                moved = moved.max((a[1] - b[1]).abs());
            }
        }
    }
    (lines, moved.min(40.0))
}

/// The frame's centrelines, for keeping the stabilisation off the conductors.
fn lines_of(r: &FrameResult) -> Vec<&[[f64; 2]]> {
    r.conductors
        .iter()
        .filter_map(|c| c.centreline.as_ref().map(|cl| cl.points_px.as_slice()))
        .collect()
}

/// Runs a whole capture folder through a [`Run`], giving every analysed frame to `sinks` and
/// reporting progress as `(frames read, frames expected if known)`.
pub fn measure_capture(
    capture: &Capture,
    factory: Box<dyn SegmenterFactory>,
    taps: Taps,
    config: RunConfig,
    sinks: &mut [&mut dyn FrameSink],
    progress: &mut dyn FnMut(usize, Option<usize>),
) -> Result<Outcome, PipelineError> {
    measure_capture_timed(capture, factory, taps, config, sinks, progress).map(|(o, _)| o)
}

/// Frames decoded ahead of the one being tracked. Two keep the tracker fed through an uneven
/// decode (a large PNG, an ffmpeg hiccup) while holding at most four frames in memory (two
/// queued, one decoding, one tracked).
const PREFETCH_FRAMES: usize = 2;

/// Where a run of [`measure_capture_timed`] spent its time, seconds (wall time of each stage;
/// the decoder runs on its own thread, so its time overlaps the others).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct RunTiming {
    /// Analysed frames.
    pub frames: usize,
    /// The whole run, from opening the capture to the measurement.
    pub wall_s: f64,
    /// The decoding thread: reading and decoding frames (skipped video frames included) and
    /// their luma planes.
    pub decode_s: f64,
    /// How long tracking waited for the decoder (the part of `decode_s` not hidden).
    pub decode_wait_s: f64,
    /// [`Run::push`]: the prompts on frame 0, the trackers, the occlusion stage and the contour
    /// fits.
    pub track_s: f64,
    /// Of `track_s`: the trackers (all conductors).
    pub segment_s: f64,
    /// Of `track_s`: the occlusion / crossing stage.
    pub occlusion_s: f64,
    /// Of `track_s`: the contour fits (all conductors).
    pub contour_s: f64,
    /// Of `track_s`: measuring the camera shake on the background.
    #[serde(default)]
    pub stabilise_s: f64,
    /// The frame sinks (overlays, ...), on the run's thread.
    pub sinks_s: f64,
    /// [`Run::finish`]: pixels to metres and the galloping parameters (stage 4).
    pub measure_s: f64,
}

/// [`measure_capture`], with frames decoded ahead on their own thread, also returning where
/// the time went.
pub fn measure_capture_timed(
    capture: &Capture,
    factory: Box<dyn SegmenterFactory>,
    taps: Taps,
    config: RunConfig,
    sinks: &mut [&mut dyn FrameSink],
    progress: &mut dyn FnMut(usize, Option<usize>),
) -> Result<(Outcome, RunTiming), PipelineError> {
    let start = std::time::Instant::now();
    let secs = |a: std::time::Instant, b: std::time::Instant| (b - a).as_secs_f64();
    let mut run = Run::new(&capture.meta, &capture.sensors, factory, taps, config)?;
    let (fps, afps) = (capture.meta.fps, run.analysis_fps());
    let source = capture.frames()?;
    let timing_notes = source.timing_notes();
    let total = source.len_hint();
    let mut frames = source
        .keep(move |i| analysed(i, fps, afps))
        .prefetch(PREFETCH_FRAMES);
    let mut timing = RunTiming::default();
    loop {
        let t0 = std::time::Instant::now();
        let Some(frame) = frames.next() else { break };
        let frame = frame?;
        let t1 = std::time::Instant::now();
        let result = run.push(&frame)?;
        let t2 = std::time::Instant::now();
        for sink in sinks.iter_mut() {
            sink.frame(&frame, &result)?;
        }
        let t3 = std::time::Instant::now();
        progress(frame.index + 1, total);
        timing.frames += 1;
        timing.decode_wait_s += secs(t0, t1);
        timing.track_s += secs(t1, t2);
        timing.sinks_s += secs(t2, t3);
        timing.segment_s += result.timing.segment_ms * 1e-3;
        timing.occlusion_s += result.timing.occlusion_ms * 1e-3;
        timing.contour_s += result.timing.contour_ms * 1e-3;
        timing.stabilise_s += result.timing.stabilise_ms * 1e-3;
    }
    timing.decode_s = frames.decode_s();
    drop(frames);
    let t = std::time::Instant::now();
    let mut outcome = run.finish()?;
    // Dropped, duplicated or irregular frames: the report says how the frames were timed.
    outcome.measurement.warnings.extend(timing_notes.warning());
    let end = std::time::Instant::now();
    timing.measure_s = secs(t, end);
    timing.wall_s = secs(start, end);
    Ok((outcome, timing))
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_imgproc::synth::{draw_scene, frame_from_luma, Line};
    use gallop_segment::LineFactory;

    #[test]
    fn analysis_rate_decimates_evenly() {
        let kept: Vec<usize> = (0..10).filter(|&i| analysed(i, 25.0, 12.5)).collect();
        assert_eq!(kept, vec![0, 2, 4, 6, 8]);
        let kept: Vec<usize> = (0..30).filter(|&i| analysed(i, 30.0, 12.5)).collect();
        assert_eq!(kept.len(), 13);
        assert!((0..10).all(|i| analysed(i, 25.0, 30.0)));
        let n = (0..500).filter(|&i| analysed(i, 25.0, 10.0)).count();
        assert_eq!(n, 200);
    }

    #[test]
    fn three_conductors_from_taps_to_centrelines() {
        let lines_at = |k: usize| {
            let t = k as f64 / 12.5;
            [60.0, 140.0, 220.0].map(|v0| {
                let mut l = Line::straight(0.03, v0, 1.2);
                l.poly[2] = 5e-5;
                l.amp_px = 8.0 * (2.0 * std::f64::consts::PI * 0.4 * t + v0 / 100.0).sin();
                l.wavelength_px = 1200.0;
                l
            })
        };
        let l0 = lines_at(0);
        let img = draw_scene(600, 300, &l0, 0.02, 0.7, 0);
        let f0 = frame_from_luma(0, 0.0, &img);
        let clicks: Vec<[f64; 2]> = l0.iter().map(|l| [300.0, l.v_at(300.0) + 9.0]).collect();
        let taps = adsorb_all(f0.luma(), &clicks, &[], &AdsorbConfig::default()).unwrap();
        let prompts: Vec<Vec<PointPrompt>> = taps.iter().map(|t| prompts_for(t, &[])).collect();
        let (mut s, r0) = TrackSession::start(
            &LineFactory::default(),
            &f0,
            &prompts,
            SessionConfig::default(),
        )
        .unwrap();
        assert_eq!(r0.conductors.len(), 3);
        for k in 1..12 {
            let ls = lines_at(k);
            let f = frame_from_luma(
                2 * k,
                k as f64 / 12.5,
                &draw_scene(600, 300, &ls, 0.02, 0.7, k as u64),
            );
            let r = s.step(&f).unwrap();
            for (c, l) in r.conductors.iter().zip(&ls) {
                let cl = c.centreline.as_ref().expect("a centreline on every frame");
                assert_eq!(cl.points_px.len(), 200);
                let worst = cl
                    .points_px
                    .iter()
                    .map(|p| (p[1] - l.v_at(p[0])).abs())
                    .fold(0.0, f64::max);
                assert!(worst < 0.3, "frame {k}: centreline off by {worst} px");
            }
        }
        assert!(s.logs().iter().all(|l| l.continuous() && l.tracked() == 12));
    }
}
