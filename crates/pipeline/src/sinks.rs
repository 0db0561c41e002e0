//! Sinks of the streaming core, and the step from a run's outcome to `report.json`.

use crate::run::FrameResult;
use crate::run::{FrameSink, Outcome, PipelineError};
use gallop_capture::Frame;
use gallop_report::overlay::{draw, write_jpeg, OverlayItem, JPEG_QUALITY};
use gallop_report::report::{AlarmThresholds, Report, TrackInfo};
use image::RgbImage;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

/// Overlays waiting for the writing thread (besides the one it is encoding): enough to ride
/// out a slow disk, and at most three frames' copies in memory.
const OVERLAY_QUEUE: usize = 2;

/// Writes overlays (masks tinted, fitted centrelines drawn) of every `every`-th analysed frame
/// as `DIR/NNNNNN.jpg`, named by video frame index.
///
/// Drawing happens on the run's thread (it needs the frame and the masks); the JPEG encoding
/// and the file write happen on a thread of the sink's own, so they overlap the tracking of the
/// next frames. [`OverlaySink::finish`] waits for the last file and reports any write error
/// (an error also surfaces at the next frame).
#[derive(Debug)]
pub struct OverlaySink {
    dir: PathBuf,
    every: usize,
    seen: usize,
    written: Arc<AtomicUsize>,
    writer: Option<Writer>,
    inline_write_s: f64,
}

/// The writing thread and its queue.
#[derive(Debug)]
struct Writer {
    tx: SyncSender<(PathBuf, RgbImage)>,
    thread: JoinHandle<Result<f64, PipelineError>>,
}

/// What an [`OverlaySink`] wrote, once finished.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OverlayStats {
    /// Overlay files written.
    pub written: usize,
    /// Time spent encoding and writing them (on the writing thread), seconds.
    pub write_s: f64,
}

fn sink_error(path: &Path, e: impl std::fmt::Display) -> PipelineError {
    PipelineError::Sink(format!("{}: {e}", path.display()))
}

/// Encodes and writes one overlay, returning the seconds it took.
fn write_overlay(path: &Path, img: &RgbImage) -> Result<f64, PipelineError> {
    let t0 = Instant::now();
    write_jpeg(img, path, JPEG_QUALITY).map_err(|e| PipelineError::Sink(e.to_string()))?;
    Ok(t0.elapsed().as_secs_f64())
}

impl OverlaySink {
    /// Creates `dir` (which may exist) and writes one analysed frame in `every` (at least 1).
    pub fn new(dir: &Path, every: usize) -> Result<Self, PipelineError> {
        std::fs::create_dir_all(dir).map_err(|e| sink_error(dir, e))?;
        let written = Arc::new(AtomicUsize::new(0));
        let (tx, rx) = sync_channel::<(PathBuf, RgbImage)>(OVERLAY_QUEUE);
        let count = Arc::clone(&written);
        let thread = std::thread::Builder::new()
            .name("gallop-overlay".into())
            .spawn(move || {
                let mut write_s = 0.0;
                for (path, img) in rx {
                    write_s += write_overlay(&path, &img)?;
                    count.fetch_add(1, Ordering::Relaxed);
                }
                Ok(write_s)
            })
            .map_err(|e| sink_error(dir, format!("cannot start the overlay writer: {e}")))?;
        Ok(OverlaySink {
            dir: dir.to_path_buf(),
            every: every.max(1),
            seen: 0,
            written,
            writer: Some(Writer { tx, thread }),
            inline_write_s: 0.0,
        })
    }

    /// Overlay files written so far.
    pub fn written(&self) -> usize {
        self.written.load(Ordering::Relaxed)
    }

    /// Waits for the overlays still queued to be written; the first write error, if any.
    /// Frames given after this are written on the caller's thread.
    pub fn finish(&mut self) -> Result<OverlayStats, PipelineError> {
        let mut write_s = self.inline_write_s;
        if let Some(Writer { tx, thread }) = self.writer.take() {
            drop(tx);
            write_s += match thread.join() {
                Ok(r) => r?,
                Err(panic) => std::panic::resume_unwind(panic),
            };
        }
        self.inline_write_s = write_s;
        Ok(OverlayStats {
            written: self.written(),
            write_s,
        })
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
        let path = self.dir.join(format!("{:06}.jpg", frame.index));
        let (path, img) = match &self.writer {
            Some(w) => match w.tx.send((path, img)) {
                Ok(()) => return Ok(()),
                // The writer stopped, at an error: `finish` reports it.
                Err(std::sync::mpsc::SendError(back)) => {
                    self.finish()?;
                    back
                }
            },
            None => (path, img),
        };
        self.inline_write_s += write_overlay(&path, &img)?;
        self.written.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }
}

impl Drop for OverlaySink {
    fn drop(&mut self) {
        // Writes what is queued; an error nobody asked for with `finish` has no one to go to.
        if let Some(Writer { tx, thread }) = self.writer.take() {
            drop(tx);
            let _ = thread.join();
        }
    }
}

/// Keeps the first analysed frame and the centrelines fitted on it: frame 0 of
/// `report.html`, annotated.
#[derive(Debug, Default)]
pub struct FirstFrameSink {
    /// The first frame seen (`None` before one is).
    pub frame: Option<RgbImage>,
    /// Its centrelines, pixels, per conductor in click order (`None` where none was fitted).
    pub centrelines_px: Vec<Option<Vec<[f64; 2]>>>,
}

impl FrameSink for FirstFrameSink {
    fn frame(&mut self, frame: &Frame, result: &FrameResult) -> Result<(), PipelineError> {
        if self.frame.is_none() {
            self.frame = Some(frame.rgb8().into_owned());
            self.centrelines_px = result
                .conductors
                .iter()
                .map(|c| c.centreline.as_ref().map(|cl| cl.points_px.clone()))
                .collect();
        }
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
    let mut report = Report::new(
        &capture.display().to_string(),
        t.segmenter,
        settings,
        outcome.measurement.clone(),
        tracks,
        &outcome.naming,
        thresholds,
    );
    report.stabilisation = Some(outcome.stabilisation.clone());
    report
}
