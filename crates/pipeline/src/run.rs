//! One measurement run, fed one frame at a time.
//!
//! [`Run`] is the streaming core every command shares. It is push-based so a live camera can
//! drive it as well as a capture folder: [`Run::push`] takes each analysed frame (the first one
//! turns the taps into prompts and starts one tracker per conductor), and [`Run::finish`]
//! turns the centrelines kept so far into metres and galloping parameters. Only centrelines
//! are kept (200 points per conductor per frame), never frames, so memory is flat in clip
//! length. [`measure_capture`] drives a `Run` from a capture folder and hands every frame's
//! result to the [`FrameSink`]s.

use crate::session::{prompts_for, FrameResult, SessionConfig, TrackSession};
use gallop_capture::{Capture, CaptureError, CaptureMeta, Frame, Sensors};
use gallop_prompt::{adsorb_all, AdsorbConfig, Adsorbed, PromptError};
use gallop_segment::{PointPrompt, SegmentError, SegmenterFactory, TrackLog};
use gallop_signal::{MeasureConfig, MeasureError, Measurement};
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
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            analysis_fps: DEFAULT_ANALYSIS_FPS,
            adsorb: AdsorbConfig::default(),
            session: SessionConfig::default(),
            measure: MeasureConfig::default(),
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
    /// The settings or the input cannot work together.
    #[error("{0}")]
    Invalid(String),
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
    times_s: Vec<f64>,
    centrelines: Vec<Vec<Option<Vec<[f64; 2]>>>>,
    first_last: [usize; 2],
}

impl std::fmt::Debug for Run {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Run")
            .field("segmenter", &self.factory.name())
            .field("frames", &self.times_s.len())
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
            return Err(PipelineError::Invalid(
                "no conductor tapped: give at least one --click u,v on frame 0".into(),
            ));
        }
        if !(config.analysis_fps.is_finite() && config.analysis_fps > 0.0) {
            return Err(PipelineError::Invalid(format!(
                "analysis fps = {} must be a number > 0",
                config.analysis_fps
            )));
        }
        let n = taps.clicks_px.len();
        if config.measure.geometry.laser_conductor >= n {
            return Err(PipelineError::Invalid(format!(
                "the laser conductor is tap {} but only {n} conductor(s) were tapped",
                config.measure.geometry.laser_conductor
            )));
        }
        Ok(Run {
            meta: meta.clone(),
            sensors: sensors.clone(),
            factory,
            taps,
            config,
            session: None,
            prompts: Vec::new(),
            times_s: Vec::new(),
            centrelines: vec![Vec::new(); n],
            first_last: [0, 0],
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
        let result = match &mut self.session {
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
                r
            }
            Some(session) => {
                if frame.index <= self.first_last[1] {
                    return Err(PipelineError::Invalid(format!(
                        "frame {} pushed after frame {}: frames must come in order",
                        frame.index, self.first_last[1]
                    )));
                }
                self.first_last[1] = frame.index;
                session.step(frame).map_err(seg)?
            }
        };
        self.times_s.push(frame.t_s);
        for (c, cf) in result.conductors.iter().enumerate() {
            self.centrelines[c].push(cf.centreline.as_ref().map(|cl| cl.points_px.clone()));
        }
        Ok(result)
    }

    /// Maps the centrelines to metres and measures the galloping parameters.
    pub fn finish(self) -> Result<Outcome, PipelineError> {
        let Some(session) = &self.session else {
            return Err(PipelineError::Invalid(
                "the capture has no frames to analyse".into(),
            ));
        };
        let input = gallop_geometry::ClipInput {
            frame_times_s: &self.times_s,
            centrelines: &self.centrelines,
            intrinsics: &self.meta.camera,
            sensors: &self.sensors,
        };
        let measurement = gallop_signal::measure(&input, &self.config.measure)?;
        let tracking = Tracking {
            segmenter: self.factory.name(),
            prompts: self.prompts.clone(),
            logs: session.logs().to_vec(),
            centreline_frames: self
                .centrelines
                .iter()
                .map(|c| c.iter().filter(|x| x.is_some()).count())
                .collect(),
            frames: self.times_s.len(),
            frame_range: self.first_last,
        };
        Ok(Outcome {
            measurement,
            tracking,
        })
    }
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
    }
    timing.decode_s = frames.decode_s();
    drop(frames);
    let t = std::time::Instant::now();
    let outcome = run.finish()?;
    let end = std::time::Instant::now();
    timing.measure_s = secs(t, end);
    timing.wall_s = secs(start, end);
    Ok((outcome, timing))
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
