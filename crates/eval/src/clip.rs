//! One clip, several runs: the clip's analysed frames are made once (rendered or read) and
//! pushed, in order, into one streaming [`Run`] per variant (method or ablation row), each
//! scored as it goes. Clips run in parallel on the rayon pool; a `Run` never leaves the
//! thread of its clip.

use crate::error::{EvalError, MaskError, TruthError};
use crate::metrics::LabelPixels;
use crate::operator::{taps_from_truth, OperatorTaps, TapError};
use crate::options::EvalOptions;
use crate::prompt::{prompt_accuracy, PromptAccuracy};
use crate::score::{ConductorEval, PairEval, RunScorer};
use crate::source::{ClipSpec, OpenClip};
use gallop_pipeline::{Run, RunConfig};
use gallop_segment::{HoughConfig, HoughFactory, LineConfig, LineFactory, SegmenterFactory};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Makes a segmenter factory for a backend this crate does not know (SAM2 lives in its own
/// crate; the CLI passes it in). Called once per clip, on the clip's thread.
pub type MakeFactory = Arc<dyn Fn() -> Result<Box<dyn SegmenterFactory>, String> + Send + Sync>;

/// A segmentation backend of a variant.
// A few variants exist per evaluation, so the line settings are kept inline for readable
// construction rather than boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Clone)]
pub enum Backend {
    /// The line tracker with these settings.
    Line(LineConfig),
    /// The Canny + Hough baseline.
    Hough(HoughConfig),
    /// Any other backend, by name.
    External {
        /// Its name, as in the tables.
        name: String,
        /// Makes its factory.
        make: MakeFactory,
    },
}

impl std::fmt::Debug for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Backend::Line(c) => write!(f, "Line({c:?})"),
            Backend::Hough(c) => write!(f, "Hough({c:?})"),
            Backend::External { name, .. } => write!(f, "External({name})"),
        }
    }
}

impl Backend {
    fn factory(&self) -> Result<Box<dyn SegmenterFactory>, String> {
        match self {
            Backend::Line(c) => {
                c.validate().map_err(|e| e.to_string())?;
                Ok(Box::new(LineFactory::new(c.clone())))
            }
            Backend::Hough(c) => Ok(Box::new(HoughFactory { config: c.clone() })),
            Backend::External { make, .. } => make(),
        }
    }
}

/// One way of running the pipeline on a clip: a backend, the run's settings (the geometry's
/// laser conductor, planes and span azimuth are filled in per clip) and the tap error.
#[derive(Debug, Clone)]
pub struct Variant {
    /// Row label.
    pub name: String,
    /// The backend.
    pub backend: Backend,
    /// Settings template.
    pub config: RunConfig,
    /// How far the taps miss the conductors.
    pub tap_error: TapError,
}

impl Variant {
    /// Identifies what the variant computes, whatever its label: two variants with equal
    /// keys give equal results, so a clip runs them once.
    pub fn key(&self) -> String {
        format!("{:?}|{:?}|{:?}", self.backend, self.config, self.tap_error)
    }
}

/// What one run on one clip gave.
#[derive(Debug, Clone, Serialize)]
pub struct RunEval {
    /// The variant's key ([`Variant::key`]).
    #[serde(skip)]
    pub key: String,
    /// The variant's label.
    pub variant: String,
    /// The backend's name.
    pub backend: String,
    /// The taps used.
    pub taps: OperatorTaps,
    /// Why the run stopped, when it did (its scores then cover the frames before).
    pub error: Option<String>,
    /// Per tapped conductor.
    pub conductors: Vec<ConductorEval>,
    /// Per adjacent phase pair of the truth whose both conductors were tapped.
    pub pairs: Vec<PairEval>,
    /// The measurement's warnings.
    pub warnings: Vec<String>,
    /// Wall time of the run (tracking, fitting, measuring; not rendering), seconds.
    pub seconds: f64,
}

/// Everything measured on one clip.
#[derive(Debug, Clone, Serialize)]
pub struct ClipEval {
    /// The clip.
    pub clip: ClipSpec,
    /// Its seed (the truth's).
    pub seed: u64,
    /// Video frames in the clip.
    pub video_frames: usize,
    /// Analysed frames.
    pub analysed_frames: usize,
    /// Whether masks were scored.
    pub masks: bool,
    /// Stage 1 on many seeded taps (absent when not asked for).
    pub prompt: Option<PromptAccuracy>,
    /// One per distinct variant.
    pub runs: Vec<RunEval>,
    /// Wall time of the whole clip, seconds.
    pub seconds: f64,
}

impl ClipEval {
    /// The run of a variant, by key.
    pub fn run(&self, key: &str) -> Option<&RunEval> {
        self.runs.iter().find(|r| r.key == key)
    }
}

/// One variant's run on the clip being evaluated, scored as it goes.
struct Active {
    key: String,
    name: String,
    backend: String,
    taps: OperatorTaps,
    run: Option<Run>,
    scorer: RunScorer,
    error: Option<String>,
    seconds: f64,
}

impl Active {
    /// Taps the clip for `v` and starts its run (a backend or run that cannot start is kept
    /// with its error, so the clip's other variants still run).
    fn start(clip: &OpenClip, v: &Variant, opts: &EvalOptions) -> Result<Self, EvalError> {
        let size = (clip.meta.camera.width, clip.meta.camera.height);
        let (taps, laser_tap) =
            taps_from_truth(&clip.truth, &clip.scene, size, v.tap_error, clip.truth.seed)?;
        let mut cfg = v.config.clone();
        let g = &mut cfg.measure.geometry;
        g.laser_conductor = laser_tap;
        g.planes = taps.planes.clone();
        g.span_azimuth_deg = clip.meta.span_azimuth_deg;
        // The operator states the line's orbit shape as they state its planes: an interval
        // sized for the default's orbits (axis ratio up to 0.3) on a scene whose orbits are
        // 0.1 would be wide for the wrong reason, as one without the instrument errors was.
        cfg.measure.noise.unobserved_orbit_axis_ratio = clip.scene.gallop.axis_ratio;
        let scorer = RunScorer::new(&clip.truth, &taps.conductors, opts.tol_px, size.0);
        let (run, error, backend) = match v.backend.factory() {
            Ok(f) => {
                let name = f.name().to_string();
                match Run::new(&clip.meta, &clip.sensors, f, taps.taps.clone(), cfg) {
                    Ok(r) => (Some(r), None, name),
                    Err(e) => (None, Some(e.to_string()), name),
                }
            }
            Err(e) => (None, Some(e), format!("{:?}", v.backend)),
        };
        Ok(Active {
            key: v.key(),
            name: v.name.clone(),
            backend,
            taps,
            run,
            scorer,
            error,
            seconds: 0.0,
        })
    }

    /// Pushes one analysed frame into the run (if it still runs) and scores its result.
    fn push(
        &mut self,
        frame: &gallop_capture::Frame,
        truth_frame: &gallop_capture::truth::FrameTruth,
        labels: Option<(&image::GrayImage, &LabelPixels)>,
    ) {
        let Some(run) = &mut self.run else {
            return;
        };
        let t = Instant::now();
        let pushed = run.push(frame);
        self.seconds += t.elapsed().as_secs_f64();
        match pushed {
            Ok(r) => self.scorer.push(&r, truth_frame, labels),
            Err(e) => {
                self.error = Some(e.to_string());
                self.run = None;
            }
        }
    }

    /// Finishes the run (measures) and gives its scores.
    fn finish(self, truth: &gallop_capture::truth::Truth) -> RunEval {
        let mut seconds = self.seconds;
        let (outcome, error) = match self.run {
            Some(run) => {
                let t = Instant::now();
                let o = run.finish();
                seconds += t.elapsed().as_secs_f64();
                match o {
                    Ok(o) => (Some(o), self.error),
                    Err(e) => (None, Some(e.to_string())),
                }
            }
            None => (None, self.error),
        };
        let (conductors, pairs) = self.scorer.finish(truth, outcome.as_ref());
        RunEval {
            key: self.key,
            variant: self.name,
            backend: self.backend,
            taps: self.taps,
            error,
            conductors,
            pairs,
            warnings: outcome.map(|o| o.measurement.warnings).unwrap_or_default(),
            seconds,
        }
    }
}

/// The one analysis rate of a clip's variants.
fn analysis_fps(variants: &[Variant]) -> Result<f64, EvalError> {
    let afps = variants
        .first()
        .map(|v| v.config.analysis_fps)
        .ok_or(EvalError::NoVariant)?;
    if let Some(v) = variants.iter().find(|v| v.config.analysis_fps != afps) {
        return Err(EvalError::MixedAnalysisRates {
            variant: v.name.clone(),
            analysis_fps: v.config.analysis_fps,
            others_fps: afps,
        });
    }
    Ok(afps)
}

/// Runs `variants` (distinct keys) on one clip.
pub fn eval_clip(
    spec: &ClipSpec,
    variants: &[Variant],
    opts: &EvalOptions,
) -> Result<ClipEval, EvalError> {
    eval_clip_observed(spec, variants, opts, &|_| {})
}

/// [`eval_clip`], telling `progress` when the clip starts and after each analysed frame
/// (a 500-frame clip takes tens of seconds: the caller shows it moving).
pub fn eval_clip_observed(
    spec: &ClipSpec,
    variants: &[Variant],
    opts: &EvalOptions,
    progress: &Progress<'_>,
) -> Result<ClipEval, EvalError> {
    let t0 = Instant::now();
    let clip = OpenClip::open(spec)?;
    let afps = analysis_fps(variants)?;
    let fps = clip.meta.fps;
    let frames = (0..clip.truth.frame_count)
        .filter(|&i| gallop_pipeline::analysed(i, fps, afps.min(fps)))
        .count();
    progress(EvalProgress::Started { clip: spec, frames });
    let mut active = variants
        .iter()
        .map(|v| Active::start(&clip, v, opts))
        .collect::<Result<Vec<_>, _>>()?;
    let mut prompt = None;
    let mut analysed = 0usize;
    for item in clip.frames(afps)? {
        let (frame, labels) = item?;
        let truth_frame = clip
            .truth
            .frames
            .get(frame.index)
            .ok_or(TruthError::NoFrame { index: frame.index })?;
        if let Some(l) = &labels {
            if l.dimensions() != (frame.width(), frame.height()) {
                return Err(MaskError::FrameSize {
                    index: frame.index,
                    mask_px: l.dimensions(),
                    frame_px: (frame.width(), frame.height()),
                }
                .into());
            }
        }
        if analysed == 0 && opts.prompt_taps > 0 {
            prompt = Some(prompt_accuracy(
                frame.luma(),
                &clip.truth,
                &active[0].taps.conductors,
                &variants[0].config.adsorb,
                opts,
                clip.truth.seed,
            )?);
        }
        analysed += 1;
        let lp = labels.as_ref().map(LabelPixels::new);
        let pair = labels.as_ref().zip(lp.as_ref());
        for a in &mut active {
            a.push(&frame, truth_frame, pair);
        }
        progress(EvalProgress::Frame {
            clip: spec,
            done: analysed,
            frames,
        });
    }
    // The frame timing is the clip's, not a run's: every run's report says it, as `measure`'s.
    let timing = clip.timing_warning();
    let runs = active
        .into_iter()
        .map(|a| {
            let mut r = a.finish(&clip.truth);
            r.warnings.extend(timing.clone());
            r
        })
        .collect();
    Ok(ClipEval {
        clip: spec.clone(),
        seed: clip.truth.seed,
        video_frames: clip.truth.frame_count,
        analysed_frames: analysed,
        masks: clip.has_masks(),
        prompt,
        runs,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// One clip and the variants to run on it.
#[derive(Debug, Clone)]
pub struct ClipJob {
    /// The clip.
    pub clip: ClipSpec,
    /// Its variants (deduplicated by key before running).
    pub variants: Vec<Variant>,
}

/// What an evaluation tells its caller as it goes.
#[derive(Debug)]
pub enum EvalProgress<'a> {
    /// Before any clip: how many clips the evaluation runs.
    Planned {
        /// Clips in the evaluation.
        clips: usize,
    },
    /// A clip is open and starts.
    Started {
        /// The clip.
        clip: &'a ClipSpec,
        /// The frames it will analyse.
        frames: usize,
    },
    /// A clip analysed one more frame, in all its runs.
    Frame {
        /// The clip.
        clip: &'a ClipSpec,
        /// Frames analysed so far.
        done: usize,
        /// The frames it will analyse.
        frames: usize,
    },
    /// A clip finished (or failed).
    Finished {
        /// Clips finished so far, this one included.
        done: usize,
        /// Clips in the evaluation.
        total: usize,
        /// The clip.
        clip: &'a ClipSpec,
        /// Its scores, or why it could not be evaluated.
        result: &'a Result<ClipEval, EvalError>,
    },
}

/// Hears about each clip's start, frames and end; called from the clips' threads.
pub type Progress<'a> = dyn Fn(EvalProgress<'_>) + Sync + 'a;

/// Runs every job, clips in parallel, telling `progress` as each clip goes.
pub fn eval_jobs(
    jobs: &[ClipJob],
    opts: &EvalOptions,
    progress: &Progress<'_>,
) -> Vec<Result<ClipEval, EvalError>> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    progress(EvalProgress::Planned { clips: total });
    jobs.par_iter()
        .map(|job| {
            let mut seen = std::collections::HashSet::new();
            let variants: Vec<Variant> = job
                .variants
                .iter()
                .filter(|v| seen.insert(v.key()))
                .cloned()
                .collect();
            let r = eval_clip_observed(&job.clip, &variants, opts, progress);
            let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            progress(EvalProgress::Finished {
                done: n,
                total,
                clip: &job.clip,
                result: &r,
            });
            r
        })
        .collect()
}
