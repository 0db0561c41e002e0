//! Stages 2 and 3 for a set of conductors, one frame at a time: the backend's trackers, the
//! occlusion / crossing stage, and the contour fit, with each conductor's track log.
//!
//! This is the per-frame path from a decoded frame to centrelines that `gallop measure`,
//! `gallop eval` and `gallop bench track` share:
//!
//! ```text
//! TrackSession::start(factory, frame0, prompts per conductor, config)   // init on frame 0
//! for frame in frames { let r = session.step(&frame)?; ... r.conductors[i].centreline ... }
//! session.logs()                                                       // tracked / lost / re-acquired
//! ```
//!
//! Trackers are independent (one memory each, as the paper's per-conductor SAM2 instances), so
//! with `parallel` they run on the rayon pool, as do the contour fits.

use crate::occlusion::{OcclusionConfig, OcclusionReport, OcclusionStage};
use crate::{PointPrompt, SegmentError, SegmentOutput, Segmenter, SegmenterFactory, TrackLog};
use gallop_capture::Frame;
use gallop_contour::{fit_columns_with_prior, Centreline, ContourConfig, ContourFailure};
use gallop_prompt::Adsorbed;
use rayon::prelude::*;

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
        cfg.contour
            .validate()
            .map_err(|m| SegmentError::BadPrompt(format!("contour settings: {m}")))?;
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
                .map(|o| crate::occlusion::Corrected {
                    columns: gallop_contour::columns::MaskColumns::from_mask(&o.mask),
                    prior_px: Vec::new(),
                    report: OcclusionReport::default(),
                })
                .collect(),
        };
        let t2 = std::time::Instant::now();
        let luma = frame.luma();
        let contour = &self.cfg.contour;
        let fit_one = |(o, c): (SegmentOutput, crate::occlusion::Corrected)| {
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
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LineFactory;
    use gallop_prompt::synth::{draw_scene, frame_from_luma, Line};
    use gallop_prompt::{adsorb_all, AdsorbConfig};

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
