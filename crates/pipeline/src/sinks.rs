//! Sinks of the streaming core, and the step from a run's outcome to `report.json`.

use crate::run::FrameResult;
use crate::run::{FrameSink, Outcome, PipelineError};
use gallop_capture::Frame;
use gallop_report::overlay::{draw, OverlayItem};
use gallop_report::report::{AlarmThresholds, Report, TrackInfo};
use std::path::{Path, PathBuf};

/// Writes overlays (masks tinted, fitted centrelines drawn) of every `every`-th analysed frame
/// as `DIR/NNNNNN.png`, named by video frame index.
#[derive(Debug)]
pub struct OverlaySink {
    dir: PathBuf,
    every: usize,
    seen: usize,
    written: usize,
}

impl OverlaySink {
    /// Creates `dir` (which may exist) and writes one analysed frame in `every` (at least 1).
    pub fn new(dir: &Path, every: usize) -> Result<Self, PipelineError> {
        std::fs::create_dir_all(dir)
            .map_err(|e| PipelineError::Sink(format!("{}: {e}", dir.display())))?;
        Ok(OverlaySink {
            dir: dir.to_path_buf(),
            every: every.max(1),
            seen: 0,
            written: 0,
        })
    }

    /// Overlay images written so far.
    pub fn written(&self) -> usize {
        self.written
    }
}

impl FrameSink for OverlaySink {
    fn frame(&mut self, frame: &Frame, result: &FrameResult) -> Result<(), PipelineError> {
        let k = self.seen;
        self.seen += 1;
        if !k.is_multiple_of(self.every) {
            return Ok(());
        }
        let items: Vec<OverlayItem> = result
            .conductors
            .iter()
            .enumerate()
            .map(|(i, c)| OverlayItem {
                conductor: i,
                mask: c.output.present.then_some(&c.output.mask),
                centreline_px: c.centreline.as_ref().map(|cl| cl.points_px.as_slice()),
                lost: !c.output.present,
            })
            .collect();
        let img = draw(&frame.rgb8(), &items);
        let path = self.dir.join(format!("{:06}.png", frame.index));
        img.save(&path)
            .map_err(|e| PipelineError::Sink(format!("{}: {e}", path.display())))?;
        self.written += 1;
        Ok(())
    }
}

/// The report of a run: headline figures, tracking per conductor, alarms, and the full
/// measurement.
pub fn report_of(
    outcome: &Outcome,
    capture: &Path,
    settings: serde_json::Value,
    thresholds: &AlarmThresholds,
) -> Report {
    let t = &outcome.tracking;
    let tracks = t
        .prompts
        .iter()
        .zip(&t.logs)
        .zip(&t.centreline_frames)
        .map(|((p, log), &cl)| TrackInfo {
            click_px: p.tap_px,
            prompt_px: p.centre_px,
            frames: log.frames(),
            tracked: log.tracked(),
            lost: log.lost(),
            lost_frames: log
                .lost_ranges()
                .into_iter()
                .map(|r| [r.start, r.end])
                .collect(),
            reacquisitions: log.reacquisitions(),
            centreline_frames: cl,
        })
        .collect();
    Report::new(
        &capture.display().to_string(),
        t.segmenter,
        settings,
        outcome.measurement.clone(),
        tracks,
        thresholds,
    )
}
