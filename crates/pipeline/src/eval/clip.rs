//! One clip, several runs: the clip's analysed frames are made once (rendered or read) and
//! pushed, in order, into one streaming [`Run`] per variant (method or ablation row), each
//! scored as it goes. Clips run in parallel on the rayon pool; a `Run` never leaves the
//! thread of its clip.

use super::metrics::LabelPixels;
use super::score::{ConductorEval, PairEval, RunScorer};
use super::source::{ClipSpec, OpenClip};
use super::taps::{prompt_accuracy, taps_from_truth, PromptAccuracy, TapError, TruthTaps};
use super::EvalError;
use crate::run::{Run, RunConfig};
use gallop_segment::{HoughConfig, HoughFactory, LineConfig, LineFactory, SegmenterFactory};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Makes a segmenter factory for a backend the pipeline crate does not know (SAM2 lives in
/// its own crate; the CLI passes it in). Called once per clip, on the clip's thread.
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
    pub taps: TruthTaps,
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

/// Settings of the evaluation itself.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalOptions {
    /// Mask matching tolerance, px (1: the tolerant IoU).
    pub tol_px: u32,
    /// Prompt-accuracy taps per conductor (0: skip the trial).
    pub prompt_taps: usize,
    /// Largest prompt-accuracy miss, px.
    pub prompt_max_miss_px: f64,
    /// A P_center this close to the truth is a hit, px.
    pub prompt_within_px: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            tol_px: 1,
            prompt_taps: 50,
            prompt_max_miss_px: 20.0,
            prompt_within_px: 5.0,
        }
    }
}

struct Active {
    key: String,
    name: String,
    backend: String,
    taps: TruthTaps,
    run: Option<Run>,
    scorer: RunScorer,
    error: Option<String>,
    seconds: f64,
}

/// Runs `variants` (distinct keys) on one clip.
pub fn eval_clip(
    spec: &ClipSpec,
    variants: &[Variant],
    opts: &EvalOptions,
) -> Result<ClipEval, EvalError> {
    let t0 = Instant::now();
    let clip = OpenClip::open(spec)?;
    let afps = variants
        .first()
        .map(|v| v.config.analysis_fps)
        .ok_or_else(|| EvalError::Invalid("no variant to run".into()))?;
    if let Some(v) = variants.iter().find(|v| v.config.analysis_fps != afps) {
        return Err(EvalError::Invalid(format!(
            "variant `{}` analyses at {} fps, the others at {afps}: one clip is read at one rate",
            v.name, v.config.analysis_fps
        )));
    }
    let size = (clip.meta.camera.width, clip.meta.camera.height);
    let seed = clip.truth.seed;
    let mut active: Vec<Active> = Vec::with_capacity(variants.len());
    for v in variants {
        let taps = taps_from_truth(&clip.truth, &clip.scene, size, v.tap_error, seed)?;
        let mut cfg = v.config.clone();
        let g = &mut cfg.measure.geometry;
        g.laser_conductor = taps.laser_tap;
        g.planes = taps.planes.clone();
        g.span_azimuth_deg = clip.meta.span_azimuth_deg;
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
        active.push(Active {
            key: v.key(),
            name: v.name.clone(),
            backend,
            taps,
            run,
            scorer,
            error,
            seconds: 0.0,
        });
    }
    let mut prompt = None;
    let mut analysed = 0usize;
    for item in clip.frames(afps)? {
        let (frame, labels) = item?;
        let truth_frame = clip
            .truth
            .frames
            .get(frame.index)
            .ok_or_else(|| EvalError::Invalid(format!("truth has no frame {}", frame.index)))?;
        if let Some(l) = &labels {
            if l.dimensions() != (frame.width(), frame.height()) {
                return Err(EvalError::Invalid(format!(
                    "frame {}: label mask {}x{} but frame {}x{}",
                    frame.index,
                    l.width(),
                    l.height(),
                    frame.width(),
                    frame.height()
                )));
            }
        }
        if analysed == 0 && opts.prompt_taps > 0 {
            let conductors = &active[0].taps.conductors;
            prompt = Some(prompt_accuracy(
                frame.luma(),
                &clip.truth,
                conductors,
                &variants[0].config.adsorb,
                opts,
                seed,
            )?);
        }
        analysed += 1;
        let lp = labels.as_ref().map(LabelPixels::new);
        let pair = labels.as_ref().zip(lp.as_ref());
        for a in &mut active {
            let Some(run) = &mut a.run else {
                continue;
            };
            let t = Instant::now();
            let pushed = run.push(&frame);
            a.seconds += t.elapsed().as_secs_f64();
            match pushed {
                Ok(r) => a.scorer.push(&r, truth_frame, pair),
                Err(e) => {
                    a.error = Some(e.to_string());
                    a.run = None;
                }
            }
        }
    }
    let runs = active
        .into_iter()
        .map(|a| {
            let mut seconds = a.seconds;
            let (outcome, error) = match a.run {
                Some(run) => {
                    let t = Instant::now();
                    let o = run.finish();
                    seconds += t.elapsed().as_secs_f64();
                    match o {
                        Ok(o) => (Some(o), a.error),
                        Err(e) => (None, Some(e.to_string())),
                    }
                }
                None => (None, a.error),
            };
            let (conductors, pairs) = a.scorer.finish(&clip.truth, outcome.as_ref());
            RunEval {
                key: a.key,
                variant: a.name,
                backend: a.backend,
                taps: a.taps,
                error,
                conductors,
                pairs,
                warnings: outcome.map(|o| o.measurement.warnings).unwrap_or_default(),
                seconds,
            }
        })
        .collect();
    Ok(ClipEval {
        clip: spec.clone(),
        seed,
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

/// Hears about each finished clip: (`done`, `total`, the clip, its result or error).
pub type Progress<'a> = dyn Fn(usize, usize, &ClipSpec, &Result<ClipEval, EvalError>) + Sync + 'a;

/// Runs every job, clips in parallel, telling `progress` as each clip finishes.
pub fn eval_jobs(
    jobs: &[ClipJob],
    opts: &EvalOptions,
    progress: &Progress<'_>,
) -> Vec<Result<ClipEval, EvalError>> {
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    jobs.par_iter()
        .map(|job| {
            let mut seen = std::collections::HashSet::new();
            let variants: Vec<Variant> = job
                .variants
                .iter()
                .filter(|v| seen.insert(v.key()))
                .cloned()
                .collect();
            let r = eval_clip(&job.clip, &variants, opts);
            let n = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            progress(n, total, &job.clip, &r);
            r
        })
        .collect()
}
