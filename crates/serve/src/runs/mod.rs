//! Measurements started from the terminal: each runs `gallop measure`'s code (a capture) or
//! `gallop monitor`'s (a live source, [`live`]) on its own thread, and everything it does is
//! shared state that every browser sees the same way.
//!
//! A run's thread publishes events (per-frame overlays, progress, a preview frame now and
//! then, the end) on a broadcast channel that each WebSocket forwards; the run's state (the
//! last overlay, progress, the result) is kept beside it, so a browser that connects late, or
//! a second browser, starts from the same picture as the first.

pub mod live;

use crate::{Engine, Job, LiveSettings, Source};
use gallop_capture::Frame;
use gallop_pipeline::{FrameResult, FrameSink, PipelineError};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::broadcast;

/// Points per conductor in an overlay: enough to draw the centreline at screen resolution,
/// few enough for a 2 Mbit/s link (3 conductors at 12.5 fps is ~15 kB/s).
const OVERLAY_POINTS: usize = 40;
/// How often a preview frame is encoded for the live view, seconds.
const PREVIEW_EVERY_S: f64 = 0.5;
/// The preview frame's width, px (a JPEG of ~30 kB at 640 px).
const PREVIEW_WIDTH_PX: u32 = 640;

/// Where a run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStatus {
    /// Tracking.
    Running,
    /// Finished; the report is written.
    Done,
    /// Stopped with an error (the message says why).
    Failed,
    /// Stopped by the operator.
    Stopped,
}

/// One frame's overlay: each conductor's centreline in image pixels, or none when lost.
#[derive(Debug, Clone, Serialize)]
pub struct Overlay {
    /// Video frame index.
    pub frame: usize,
    /// Frame time, seconds.
    pub t_s: f64,
    /// Per conductor, tap order: present, and the centreline (`None`: no centreline).
    pub conductors: Vec<OverlayLine>,
    /// When the frame's analysis ended, milliseconds since the Unix epoch (the overlay
    /// latency benchmark compares it with the arrival time).
    pub analysed_unix_ms: f64,
}

/// One conductor in an overlay.
#[derive(Debug, Clone, Serialize)]
pub struct OverlayLine {
    /// The tracker says the conductor is in view.
    pub present: bool,
    /// The centreline, `[u_px, v_px]` rounded to 0.1 px, or `None`.
    pub line_px: Option<Vec<[f32; 2]>>,
}

/// What every browser sees of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RunState {
    /// The run's id.
    pub id: String,
    /// The capture measured, or the live source monitored.
    pub capture: String,
    /// A live monitor (`gallop monitor`) rather than a capture's measurement.
    pub live: bool,
    /// A live run's rolling estimates, alarms and notes.
    pub monitor: Option<live::LiveState>,
    /// Where the run is.
    pub status: RunStatus,
    /// Taps, names and settings.
    pub job: Job,
    /// The `gallop measure` command that gives the same report.
    pub command_line: Vec<String>,
    /// Video frames read so far.
    pub frames_read: usize,
    /// Video frames in the capture, when known.
    pub frames_total: Option<usize>,
    /// Frames analysed so far.
    pub analysed: usize,
    /// The last overlay.
    pub overlay: Option<Overlay>,
    /// The preview frame's sequence number (0: none yet); fetch `frame.jpg` when it changes.
    pub preview_seq: usize,
    /// Why the run failed.
    pub error: Option<String>,
    /// Seconds since the run started (until it ended).
    pub elapsed_s: f64,
    /// The report files, once written.
    pub files: Vec<String>,
}

/// A run: its state, its event channel and its stop switch.
pub struct RunHandle {
    state: Mutex<RunState>,
    events: broadcast::Sender<Arc<str>>,
    stop: AtomicBool,
    preview: Mutex<Option<Vec<u8>>>,
    preview_seq: AtomicUsize,
    out: PathBuf,
    started: Instant,
}

/// The report files a run may serve (nothing else in its folder is reachable).
pub const FILES: &[(&str, &str)] = &[
    ("report.json", "application/json"),
    ("report.html", "text/html; charset=utf-8"),
    ("displacement.csv", "text/csv; charset=utf-8"),
    ("amplitude.png", "image/png"),
    ("spectrum.png", "image/png"),
];

impl RunHandle {
    /// A copy of the state.
    pub fn state(&self) -> RunState {
        let mut s = self.lock().clone();
        if s.status == RunStatus::Running {
            s.elapsed_s = self.started.elapsed().as_secs_f64();
        }
        s
    }

    /// Events from now on (overlays, progress, previews, the end), as JSON text.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<str>> {
        self.events.subscribe()
    }

    /// Asks the run to stop at its next frame.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// The latest preview frame as JPEG.
    pub fn preview(&self) -> Option<Vec<u8>> {
        self.preview.lock().ok()?.clone()
    }

    /// A report file of the run, if it is one of [`FILES`] and has been written.
    pub fn file(&self, name: &str) -> Option<(PathBuf, &'static str)> {
        let (_, mime) = FILES.iter().find(|(n, _)| *n == name)?;
        let p = self.out.join(name);
        p.is_file().then_some((p, *mime))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, RunState> {
        // A panic elsewhere cannot leave the state half-written: every update is one
        // assignment, so a poisoned lock's data is still whole.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn publish(&self, event: &impl Serialize) {
        if let Ok(text) = serde_json::to_string(event) {
            // No receiver is fine: nobody is watching.
            let _ = self.events.send(text.into());
        }
    }

    fn publish_state(&self) {
        self.publish(&Event::State(Box::new(self.state())));
    }
}

/// What the WebSocket carries.
#[derive(Debug, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// The whole state (on connecting, and when the status changes).
    State(Box<RunState>),
    /// One analysed frame's overlay.
    Overlay(Overlay),
    /// A new preview frame is ready at `frame.jpg`.
    Preview {
        /// Its sequence number.
        seq: usize,
        /// Its video frame index.
        frame: usize,
    },
    /// A live run's rolling estimate.
    Estimate(Box<live::EstimateEvent>),
    /// A live run's alarm raised or cleared.
    Alarm(gallop_telemetry::AlarmEvent),
    /// New displacement samples of a live run, at a conductor's amplitude station.
    Displacement(live::DisplacementEvent),
    /// A live run's health changed: `None` when all is well, else what is wrong.
    Note {
        /// What is wrong (source silent, sensors missing, an estimate that failed).
        degraded: Option<String>,
    },
    /// Frames read.
    Progress {
        /// Video frames read.
        frames_read: usize,
        /// Video frames in the capture, when known.
        frames_total: Option<usize>,
    },
}

/// Every run started since the server started, by id.
pub struct Runs {
    dir: PathBuf,
    runs: Mutex<BTreeMap<String, Arc<RunHandle>>>,
    next: AtomicUsize,
}

impl Runs {
    /// The runs, writing into `dir`.
    pub fn new(dir: PathBuf) -> Self {
        Runs {
            dir,
            runs: Mutex::new(BTreeMap::new()),
            next: AtomicUsize::new(1),
        }
    }

    /// A run by id.
    pub fn get(&self, id: &str) -> Option<Arc<RunHandle>> {
        self.runs.lock().ok()?.get(id).cloned()
    }

    /// Every run's state, oldest first.
    pub fn list(&self) -> Vec<RunState> {
        let runs: Vec<Arc<RunHandle>> = match self.runs.lock() {
            Ok(r) => r.values().cloned().collect(),
            Err(_) => Vec::new(),
        };
        runs.iter().map(|r| r.state()).collect()
    }

    /// The running live run on source `name`, if any.
    pub fn live_run_on(&self, name: &str) -> Option<String> {
        self.list()
            .into_iter()
            .find(|r| r.live && r.capture == name && r.status == RunStatus::Running)
            .map(|r| r.id)
    }

    /// Starts measuring `job` on `capture_dir` (named `capture`) on a thread of its own.
    pub fn start(
        &self,
        engine: Arc<dyn Engine>,
        capture: &str,
        capture_dir: &Path,
        job: Job,
    ) -> anyhow::Result<Arc<RunHandle>> {
        let line = engine.command_line(&job, &Source::Capture(capture_dir));
        let handle = self.register(capture, line, job, None);
        let h = handle.clone();
        let capture_dir = capture_dir.to_path_buf();
        let name = h.lock().id.clone();
        std::thread::Builder::new()
            .name(name)
            .spawn(move || run_thread(&h, engine.as_ref(), &capture_dir))?;
        Ok(handle)
    }

    /// Starts monitoring `job` on the live source `name` on a thread of its own.
    pub fn start_live(
        &self,
        engine: Arc<dyn Engine>,
        name: &str,
        settings: LiveSettings,
        job: Job,
    ) -> anyhow::Result<Arc<RunHandle>> {
        // One monitor per source: a camera's stream (and its sensor port) is opened once.
        if let Some(id) = self.live_run_on(name) {
            anyhow::bail!("{name} is being monitored by run {id}: stop it first");
        }
        let line = engine.command_line(
            &job,
            &Source::Live {
                name,
                settings: &settings,
            },
        );
        let handle = self.register(name, line, job, Some(settings));
        let h = handle.clone();
        let source = name.to_string();
        let id = h.lock().id.clone();
        std::thread::Builder::new()
            .name(id)
            .spawn(move || live::run_thread(&h, engine.as_ref(), &source))?;
        Ok(handle)
    }

    fn register(
        &self,
        source: &str,
        command_line: Vec<String>,
        job: Job,
        live: Option<LiveSettings>,
    ) -> Arc<RunHandle> {
        let n = self.next.fetch_add(1, Ordering::Relaxed);
        let stamp = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let id = format!("run-{stamp}-{n}");
        let out = self.dir.join(&id);
        let (events, _) = broadcast::channel(256);
        let handle = Arc::new(RunHandle {
            state: Mutex::new(RunState {
                id: id.clone(),
                capture: source.to_string(),
                live: live.is_some(),
                monitor: live.map(live::LiveState::new),
                status: RunStatus::Running,
                command_line,
                job,
                frames_read: 0,
                frames_total: None,
                analysed: 0,
                overlay: None,
                preview_seq: 0,
                error: None,
                elapsed_s: 0.0,
                files: Vec::new(),
            }),
            events,
            stop: AtomicBool::new(false),
            preview: Mutex::new(None),
            preview_seq: AtomicUsize::new(0),
            out,
            started: Instant::now(),
        });
        if let Ok(mut r) = self.runs.lock() {
            r.insert(id, handle.clone());
        }
        handle
    }
}

fn run_thread(h: &RunHandle, engine: &dyn Engine, capture_dir: &Path) {
    let job = h.lock().job.clone();
    let mut sink = LiveSink {
        h,
        last_preview: None,
    };
    let mut progress = |read: usize, total: Option<usize>| {
        {
            let mut s = h.lock();
            s.frames_read = read;
            s.frames_total = total;
        }
        h.publish(&Event::Progress {
            frames_read: read,
            frames_total: total,
        });
    };
    let result =
        catch_panic(|| engine.measure(&job, capture_dir, &h.out, &mut sink, &mut progress));
    h.finish(result.map(|_| ()));
}

/// Runs `f`; a panic in it becomes an error, so the run ends as failed with the reason
/// instead of leaving every browser watching a run that never ends.
fn catch_panic<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let what = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        Err(anyhow::anyhow!(
            "internal error in the run ({what}); please report it"
        ))
    })
}

impl RunHandle {
    /// Ends the run: done with its files, stopped by the operator, or failed with the reason.
    fn finish(&self, result: anyhow::Result<()>) {
        {
            let mut s = self.lock();
            s.elapsed_s = self.started.elapsed().as_secs_f64();
            match result {
                Ok(()) => {
                    s.status = RunStatus::Done;
                    s.files = FILES
                        .iter()
                        .filter(|(n, _)| self.out.join(n).is_file())
                        .map(|(n, _)| n.to_string())
                        .collect();
                }
                Err(e) if self.stop.load(Ordering::Relaxed) => {
                    s.status = RunStatus::Stopped;
                    s.error = Some(format!("{e:#}"));
                }
                Err(e) => {
                    s.status = RunStatus::Failed;
                    s.error = Some(format!("{e:#}"));
                }
            }
        }
        self.publish_state();
    }

    /// Whether the operator asked the run to stop.
    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Publishes a frame's overlay, and a preview frame every [`PREVIEW_EVERY_S`] of video
    /// (`last_preview` is the time of the last one).
    fn show_frame(&self, frame: &Frame, result: &FrameResult, last_preview: &mut Option<f64>) {
        let overlay = overlay_of(result);
        {
            let mut s = self.lock();
            s.analysed += 1;
            if s.live {
                s.frames_read = frame.index + 1;
            }
            s.overlay = Some(overlay.clone());
        }
        self.publish(&Event::Overlay(overlay));
        let due = last_preview.is_none_or(|t| frame.t_s - t >= PREVIEW_EVERY_S);
        if due {
            *last_preview = Some(frame.t_s);
            if let Some(jpeg) = crate::api::captures::jpeg_of(frame, Some(PREVIEW_WIDTH_PX), 70) {
                if let Ok(mut p) = self.preview.lock() {
                    *p = Some(jpeg);
                }
                let seq = self.preview_seq.fetch_add(1, Ordering::Relaxed) + 1;
                self.lock().preview_seq = seq;
                self.publish(&Event::Preview {
                    seq,
                    frame: frame.index,
                });
            }
        }
    }
}

/// The frame sink of a terminal run: overlays and preview frames out, the stop switch in.
struct LiveSink<'a> {
    h: &'a RunHandle,
    last_preview: Option<f64>,
}

impl FrameSink for LiveSink<'_> {
    fn frame(&mut self, frame: &Frame, result: &FrameResult) -> Result<(), PipelineError> {
        if self.h.stopping() {
            return Err(PipelineError::Sink(format!(
                "stopped by the operator at frame {}",
                frame.index
            )));
        }
        self.h.show_frame(frame, result, &mut self.last_preview);
        Ok(())
    }
}

/// Decimates each centreline to [`OVERLAY_POINTS`] points (the first and last kept).
pub fn overlay_of(result: &FrameResult) -> Overlay {
    let conductors = result
        .conductors
        .iter()
        .map(|c| OverlayLine {
            present: c.output.present,
            line_px: c.centreline.as_ref().map(|cl| decimate(&cl.points_px)),
        })
        .collect();
    let analysed_unix_ms = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1e3)
        .unwrap_or(0.0);
    Overlay {
        frame: result.frame_index,
        t_s: result.t_s,
        conductors,
        analysed_unix_ms,
    }
}

/// Every k-th point, the last one always kept, rounded to 0.1 px.
pub fn decimate(points: &[[f64; 2]]) -> Vec<[f32; 2]> {
    let round = |p: &[f64; 2]| {
        [
            (p[0] * 10.0).round() as f32 / 10.0,
            (p[1] * 10.0).round() as f32 / 10.0,
        ]
    };
    if points.len() <= OVERLAY_POINTS {
        return points.iter().map(round).collect();
    }
    let step = (points.len() - 1) as f64 / (OVERLAY_POINTS - 1) as f64;
    (0..OVERLAY_POINTS)
        .map(|k| round(&points[((k as f64 * step).round() as usize).min(points.len() - 1)]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Job, UploadForm};
    use gallop_capture::CaptureMeta;
    use gallop_pipeline::{RunConfig, Taps};

    /// An engine whose measurement panics.
    struct Panicky;
    impl Engine for Panicky {
        fn setup(
            &self,
            _: &Job,
            _: &Path,
            _: &CaptureMeta,
        ) -> anyhow::Result<(RunConfig, Box<dyn gallop_segment::SegmenterFactory>, Taps)> {
            anyhow::bail!("not used")
        }
        fn measure(
            &self,
            _: &Job,
            _: &Path,
            _: &Path,
            _: &mut dyn FrameSink,
            _: &mut dyn FnMut(usize, Option<usize>),
        ) -> anyhow::Result<gallop_report::report::Report> {
            panic!("a bug")
        }
        fn import(&self, _: &UploadForm, _: &Path, _: &Path) -> anyhow::Result<()> {
            anyhow::bail!("not used")
        }
        fn detect(&self, _: &Path) -> anyhow::Result<serde_json::Value> {
            anyhow::bail!("not used")
        }
        fn live_sources(&self) -> Vec<crate::LiveSourceInfo> {
            Vec::new()
        }
        fn live_snapshot(&self, _: &str, _: &Job) -> anyhow::Result<(CaptureMeta, Frame)> {
            anyhow::bail!("not used")
        }
        fn live_detect(
            &self,
            _: &str,
            _: &Job,
        ) -> anyhow::Result<(CaptureMeta, Frame, serde_json::Value)> {
            anyhow::bail!("not used")
        }
        fn monitor(
            &self,
            _: &Job,
            _: &str,
            _: &LiveSettings,
            _: &Path,
            _: &mut dyn gallop_monitor::MonitorSink,
            _: &dyn Fn() -> bool,
        ) -> anyhow::Result<Option<gallop_report::report::Report>> {
            panic!("a live bug")
        }
        fn command_line(&self, _: &Job, _: &Source) -> Vec<String> {
            vec!["gallop".into(), "measure".into()]
        }
    }

    #[test]
    fn a_run_that_panics_ends_failed_and_says_so() {
        let tmp = tempfile::tempdir().unwrap();
        let runs = Runs::new(tmp.path().to_path_buf());
        let job = Job {
            taps: vec![[1.0, 2.0]],
            ..Job::default()
        };
        let h = runs
            .start(Arc::new(Panicky), "cap", tmp.path(), job)
            .unwrap();
        let t0 = Instant::now();
        while h.state().status == RunStatus::Running {
            assert!(t0.elapsed().as_secs() < 20, "the run never ended");
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let s = h.state();
        assert_eq!(s.status, RunStatus::Failed);
        assert!(s
            .error
            .unwrap()
            .contains("internal error in the run (a bug)"));
        assert_eq!(runs.list().len(), 1);
        assert!(h.file("report.json").is_none());
        assert!(h.file("../etc/passwd").is_none());
    }

    #[test]
    fn decimation_keeps_both_ends() {
        let pts: Vec<[f64; 2]> = (0..200)
            .map(|i| [i as f64, 0.5 * i as f64 + 0.04])
            .collect();
        let d = super::decimate(&pts);
        assert_eq!(d.len(), super::OVERLAY_POINTS);
        assert_eq!(d[0], [0.0, 0.0]);
        assert_eq!(d[d.len() - 1], [199.0, 99.5]);
    }
}
