//! `gallop bench track`: throughput and memory of stages 2 and 3 on a simulator clip (issue
//! 4's throughput target).
//!
//! [`measure_throughput`] feeds analysed frames, one at a time as a decoder would, to two
//! [`TrackSession`]s started on the same taps: one running the conductors on the rayon pool,
//! one on a single thread. Each frame is timed from the decoded pixels (so the luma
//! conversion counts) to the fitted centrelines. Peak memory is read after a checkpoint
//! frame and at the end: streaming keeps it flat, whatever the clip length.
//!
//! On a machine other processes are using, wall time measures them too; the single-thread
//! session's CPU time gives a rate that contention does not depress (the work is CPU-bound),
//! and it is a lower bound of what the two cores do in parallel. The verdict uses the better
//! of the parallel wall rate and that CPU-time rate, and says which.
//!
//! [`TrackBench`] sets the run up on a preset: the clip is lengthened to hold the timed frames,
//! rendered frame by frame (not timed), and every conductor is tapped once on frame 0 by
//! [`Operator::bench`] (adsorption runs once per session and is not part of the per-frame
//! path). Frames are analysed by the streaming core's rule ([`analysed`]).

use crate::operator::{Operator, Sighting};
use crate::perf::{process_cpu_s, quantile, rss_mb};
use gallop_capture::{Frame, Pixels};
use gallop_pipeline::{analysed, prompts_for, FrameResult, SessionConfig, TrackSession};
use gallop_prompt::{adsorb_all, AdsorbConfig, PromptError};
use gallop_segment::{LineFactory, PointPrompt, SegmentError, SegmenterFactory};
use gallop_sim::{Scene, SimError, Simulation};

/// Analysed frames per second per conductor the whole path must reach.
pub const TARGET_FPS_PER_CONDUCTOR: f64 = 250.0;
/// Peak memory may grow by at most this much between the checkpoint and the end...
pub const RSS_GROWTH_ABS_MB: f64 = 8.0;
/// ...or this fraction of the checkpoint peak, whichever is larger (allocator noise).
pub const RSS_GROWTH_REL: f64 = 0.05;
/// Timed frames after which the peak memory is first read.
pub const CHECKPOINT_FRAMES: usize = 100;

/// Settings of a throughput run.
#[derive(Debug, Clone, PartialEq)]
pub struct ThroughputConfig {
    /// Analysed frames to time.
    pub frames: usize,
    /// Frames before them not timed (the trackers' first frames search wider).
    pub warmup: usize,
    /// After this many timed frames the peak memory is noted, to compare with the end.
    pub checkpoint: usize,
}

/// The clock of one session over the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SessionClock {
    /// Wall time over the timed frames, seconds.
    pub wall_s: f64,
    /// Process CPU time over the timed frames, seconds (`None` where `/proc` is missing).
    pub cpu_s: Option<f64>,
    /// Wall time per frame, ms.
    pub per_frame_ms: Vec<f64>,
    /// Luma conversion, ms in total.
    pub luma_ms: f64,
    /// Trackers, ms in total.
    pub segment_ms: f64,
    /// Occlusion / crossing stage, ms in total.
    pub occlusion_ms: f64,
    /// Contour fits, ms in total.
    pub contour_ms: f64,
}

impl SessionClock {
    /// Analysed frames per second per conductor, by wall time.
    pub fn fps_per_conductor(&self, conductors: usize) -> f64 {
        (self.per_frame_ms.len() * conductors) as f64 / self.wall_s.max(1e-9)
    }

    /// Analysed frames per second per conductor, by CPU time (what one free core does).
    pub fn cpu_fps_per_conductor(&self, conductors: usize) -> Option<f64> {
        self.cpu_s
            .map(|c| (self.per_frame_ms.len() * conductors) as f64 / c.max(1e-9))
    }

    /// The `q`-quantile of the per-frame wall time ([`quantile`]), ms.
    pub fn percentile_ms(&self, q: f64) -> f64 {
        quantile(&self.per_frame_ms, q)
    }

    fn add(&mut self, wall_s: f64, cpu_s: Option<f64>, luma_ms: f64, r: &FrameResult) {
        self.cpu_s = match (self.cpu_s, cpu_s) {
            (Some(a), Some(b)) => Some(a + b),
            (None, Some(b)) if self.per_frame_ms.is_empty() => Some(b),
            _ => None,
        };
        self.wall_s += wall_s;
        self.per_frame_ms.push(wall_s * 1e3);
        self.luma_ms += luma_ms;
        self.segment_ms += r.timing.segment_ms;
        self.occlusion_ms += r.timing.occlusion_ms;
        self.contour_ms += r.timing.contour_ms;
    }
}

/// What a throughput run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ThroughputReport {
    /// Conductors tracked.
    pub conductors: usize,
    /// Timed frames.
    pub frames: usize,
    /// Threads of the rayon pool.
    pub threads: usize,
    /// The parallel session.
    pub parallel: SessionClock,
    /// The one-thread session.
    pub serial: SessionClock,
    /// Timed frames on which every conductor had a centreline (parallel session).
    pub frames_all_centrelines: usize,
    /// Peak and current RSS at the checkpoint, MB.
    pub rss_checkpoint_mb: Option<(f64, f64)>,
    /// Peak and current RSS at the end, MB.
    pub rss_end_mb: Option<(f64, f64)>,
}

/// How a run is judged.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The throughput the verdict used, analysed frames/s per conductor.
    pub fps_per_conductor: f64,
    /// Which measurement that was.
    pub basis: &'static str,
    /// Throughput at or above the target.
    pub fps_pass: bool,
    /// Peak memory at the end within the allowed growth over the checkpoint (`None`: not
    /// measurable here).
    pub memory_pass: Option<bool>,
    /// The allowed end peak, MB.
    pub memory_limit_mb: Option<f64>,
}

impl ThroughputReport {
    /// Judges the run against `target_fps` per conductor and a peak-memory growth of at most
    /// `max(growth_abs_mb, growth_rel x checkpoint peak)`.
    pub fn verdict(&self, target_fps: f64, growth_abs_mb: f64, growth_rel: f64) -> Verdict {
        let wall = self.parallel.fps_per_conductor(self.conductors);
        let cpu = self.serial.cpu_fps_per_conductor(self.conductors);
        let (fps, basis) = match cpu {
            Some(c) if c > wall => (c, "one-thread CPU time (the machine was busy)"),
            _ => (wall, "parallel wall time"),
        };
        let (memory_pass, memory_limit_mb) = match (self.rss_checkpoint_mb, self.rss_end_mb) {
            (Some((peak_a, _)), Some((peak_b, _))) => {
                let limit = peak_a + growth_abs_mb.max(growth_rel * peak_a);
                (Some(peak_b <= limit), Some(limit))
            }
            _ => (None, None),
        };
        Verdict {
            fps_per_conductor: fps,
            basis,
            fps_pass: fps >= target_fps,
            memory_pass,
            memory_limit_mb,
        }
    }
}

/// Starts both sessions on `frame0` with `prompts` and times them over the analysed frames
/// `next_frame(1)`, `next_frame(2)`, ... (`None` ends the run early).
pub fn measure_throughput(
    factory: &dyn SegmenterFactory,
    frame0: &Frame,
    prompts: &[Vec<PointPrompt>],
    cfg: &ThroughputConfig,
    mut next_frame: impl FnMut(usize) -> Option<Frame>,
) -> Result<ThroughputReport, SegmentError> {
    let serial_cfg = SessionConfig {
        parallel: false,
        ..SessionConfig::default()
    };
    let (mut par, _) = TrackSession::start(factory, frame0, prompts, SessionConfig::default())?;
    let (mut ser, _) = TrackSession::start(factory, frame0, prompts, serial_cfg)?;
    let mut report = ThroughputReport {
        conductors: prompts.len(),
        frames: 0,
        threads: rayon::current_num_threads(),
        parallel: SessionClock::default(),
        serial: SessionClock::default(),
        frames_all_centrelines: 0,
        rss_checkpoint_mb: None,
        rss_end_mb: None,
    };
    for k in 1..=cfg.warmup + cfg.frames {
        let Some(decoded) = next_frame(k) else {
            break;
        };
        let timed = k > cfg.warmup;
        for (which, session) in [&mut par, &mut ser].into_iter().enumerate() {
            // A fresh frame per session (its luma not yet computed), made before the clock
            // starts: as a decoder hands it over.
            let frame = Frame::new(decoded.index, decoded.t_s, decoded.pixels().clone());
            let cpu0 = process_cpu_s();
            let t0 = std::time::Instant::now();
            let _ = frame.luma();
            let luma_ms = t0.elapsed().as_secs_f64() * 1e3;
            let r = session.step(&frame)?;
            let wall = t0.elapsed().as_secs_f64();
            let cpu = cpu0.zip(process_cpu_s()).map(|(a, b)| b - a);
            if !timed {
                continue;
            }
            if which == 0 {
                report.parallel.add(wall, cpu, luma_ms, &r);
                report.frames += 1;
                if r.conductors.iter().all(|c| c.centreline.is_some()) {
                    report.frames_all_centrelines += 1;
                }
            } else {
                report.serial.add(wall, cpu, luma_ms, &r);
            }
        }
        if timed && k - cfg.warmup == cfg.checkpoint {
            report.rss_checkpoint_mb = rss_mb();
        }
    }
    report.rss_end_mb = rss_mb();
    Ok(report)
}

/// What `gallop bench track` runs on.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackBenchConfig {
    /// Simulator preset (all its conductors in view on frame 0 are tracked).
    pub preset: String,
    /// Scene seed.
    pub seed: u64,
    /// Analysed frames to time.
    pub frames: usize,
    /// Analysis frame rate.
    pub analysis_fps: f64,
    /// Frames at the start not timed.
    pub warmup: usize,
}

/// Why the tracking benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum TrackBenchError {
    /// Too few frames to compare memory at the checkpoint and the end.
    #[error("--frames must be more than {CHECKPOINT_FRAMES} (memory is compared after {CHECKPOINT_FRAMES})")]
    TooFewFrames,
    /// An analysis rate that is not a positive number.
    #[error("--analysis-fps must be a positive number, got {0}")]
    BadAnalysisFps(f64),
    /// The scene could not be built.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// No conductor to tap on frame 0.
    #[error("preset {0} shows no conductor on frame 0")]
    NothingInView(String),
    /// A tap could not become a prompt.
    #[error(transparent)]
    Prompt(#[from] PromptError),
    /// A tracker failed.
    #[error(transparent)]
    Segment(#[from] SegmentError),
}

/// The tracking benchmark set up on a preset: the clip, frame 0 and the prompts.
pub struct TrackBench {
    config: TrackBenchConfig,
    sim: Simulation,
    /// Video indices of the analysed frames, in order (frame 0 first).
    analysed: Vec<usize>,
    frame0: Frame,
    prompts: Vec<Vec<PointPrompt>>,
}

impl std::fmt::Debug for TrackBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrackBench")
            .field("config", &self.config)
            .field("conductors", &self.prompts.len())
            .finish()
    }
}

impl TrackBench {
    /// Builds the clip, long enough for the warm-up and timed frames (and one analysed frame
    /// more), renders frame 0 and taps it.
    pub fn prepare(config: &TrackBenchConfig) -> Result<Self, TrackBenchError> {
        if config.frames <= CHECKPOINT_FRAMES {
            return Err(TrackBenchError::TooFewFrames);
        }
        if !(config.analysis_fps.is_finite() && config.analysis_fps > 0.0) {
            return Err(TrackBenchError::BadAnalysisFps(config.analysis_fps));
        }
        let mut scene = Scene::preset(&config.preset, config.seed)?;
        let need = config.frames + config.warmup + 1;
        let (fps, afps) = (scene.fps, config.analysis_fps);
        let mut analysed_frames: Vec<usize> = Vec::with_capacity(need + 1);
        let mut i = 0;
        while analysed_frames.len() <= need {
            if analysed(i, fps, afps) {
                analysed_frames.push(i);
            }
            i += 1;
        }
        // The clip ends at the analysed frame after the last one used.
        scene.frames = scene.frames.max(analysed_frames[need]);
        analysed_frames.retain(|&i| i < scene.frames);
        let sim = Simulation::new(&scene)?;
        let mut rgb = Default::default();
        sim.render(0, &mut rgb, None);
        let frame0 = Frame::new(0, 0.0, Pixels::Rgb8(rgb));
        let op = Operator::bench().taps(&Sighting::of_simulation(&sim));
        if op.taps.clicks_px.is_empty() {
            return Err(TrackBenchError::NothingInView(config.preset.clone()));
        }
        let taps = adsorb_all(
            frame0.luma(),
            &op.taps.clicks_px,
            &[],
            &AdsorbConfig::default(),
        )?;
        let prompts = taps.iter().map(|t| prompts_for(t, &[])).collect();
        Ok(TrackBench {
            config: config.clone(),
            sim,
            analysed: analysed_frames,
            frame0,
            prompts,
        })
    }

    /// Conductors tapped.
    pub fn conductors(&self) -> usize {
        self.prompts.len()
    }

    /// Image width and height, px.
    pub fn image_size(&self) -> (u32, u32) {
        let k = self.sim.intrinsics();
        (k.width, k.height)
    }

    /// Times the line tracker over the clip's analysed frames.
    pub fn run(&self) -> Result<ThroughputReport, TrackBenchError> {
        let cfg = ThroughputConfig {
            frames: self.config.frames,
            warmup: self.config.warmup,
            checkpoint: CHECKPOINT_FRAMES,
        };
        let mut rgb = Default::default();
        let sim = &self.sim;
        let report = measure_throughput(
            &LineFactory::default(),
            &self.frame0,
            &self.prompts,
            &cfg,
            |k| {
                self.analysed.get(k).map(|&idx| {
                    sim.render(idx, &mut rgb, None);
                    Frame::new(idx, sim.stamp_s(idx), Pixels::Rgb8(rgb.clone()))
                })
            },
        )?;
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_imgproc::synth::{draw_scene, frame_from_luma, Line};
    use gallop_pipeline::prompts_for;
    use gallop_prompt::{adsorb_all, AdsorbConfig};
    use gallop_segment::LineFactory;

    #[test]
    fn at_the_default_rates_the_benches_analyse_what_their_old_step_did() {
        // The benches picked every round(fps / analysis_fps)-th frame; they now pick as
        // `gallop measure` does. At 25 -> 12.5 fps both are every second frame, so their
        // figures stay; at 30 fps the rule keeps 12.5 frames a second, not 15.
        let picked = |fps: f64, afps: f64| -> Vec<usize> {
            (0..60).filter(|&i| analysed(i, fps, afps)).collect()
        };
        assert_eq!(picked(25.0, 12.5), (0..60).step_by(2).collect::<Vec<_>>());
        assert_eq!(picked(30.0, 12.5).len(), 25);
    }

    #[test]
    fn a_short_run_reports_every_stage_and_judges() {
        let line = Line::straight(0.02, 60.0, 1.5);
        let f0 = frame_from_luma(0, 0.0, &draw_scene(320, 120, &[line], 0.01, 0.7, 0));
        let taps = adsorb_all(f0.luma(), &[[160.0, 64.0]], &[], &AdsorbConfig::default()).unwrap();
        let prompts: Vec<_> = taps.iter().map(|t| prompts_for(t, &[])).collect();
        let cfg = ThroughputConfig {
            frames: 6,
            warmup: 1,
            checkpoint: 3,
        };
        let r = measure_throughput(&LineFactory::default(), &f0, &prompts, &cfg, |k| {
            (k < 100).then(|| {
                frame_from_luma(
                    2 * k,
                    k as f64 / 12.5,
                    &draw_scene(320, 120, &[line], 0.01, 0.7, k as u64),
                )
            })
        })
        .unwrap();
        assert_eq!((r.frames, r.conductors), (6, 1));
        assert_eq!(r.frames_all_centrelines, 6);
        assert_eq!(r.parallel.per_frame_ms.len(), 6);
        assert_eq!(r.serial.per_frame_ms.len(), 6);
        assert!(r.parallel.wall_s > 0.0 && r.parallel.segment_ms > 0.0);
        // A target nobody reaches fails, zero passes: the verdict follows the numbers.
        assert!(!r.verdict(1e12, 8.0, 0.05).fps_pass);
        assert!(r.verdict(0.0, 8.0, 0.05).fps_pass);
        if r.rss_end_mb.is_some() {
            assert!(r.verdict(0.0, 1e6, 0.0).memory_pass.unwrap());
        }
    }
}
