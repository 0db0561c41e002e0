//! The monitor's loop: frames from a [`Feed`] and readings from a [`SensorSource`] into one
//! [`Run`]; every `every_s` of source time a rolling estimate over the last `window_s`,
//! measured on a worker thread by the same stage 4 as `gallop measure` while tracking goes
//! on; the alarms; and what is older than the window forgotten, so memory stays flat.

use crate::alarm::{AlarmEvent, Alarms};
use crate::feed::{Feed, FeedStats, Next};
use crate::sensors::{LineErrors, SensorSource};
use gallop_capture::Frame;
use gallop_pipeline::{report_of, FrameResult, Outcome, PipelineError, Run, Window};
use gallop_report::report::{AlarmThresholds, Report};
use std::path::Path;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::time::{Duration, Instant};

/// Settings of the loop.
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorConfig {
    /// Source time between estimates, seconds.
    pub every_s: f64,
    /// Source time each estimate covers, seconds (the last `window_s`).
    pub window_s: f64,
    /// Say the source is silent after this long without a frame, seconds.
    pub silent_after_s: f64,
    /// Decimate the published displacement series to this rate, Hz.
    pub displacement_hz: f64,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        MonitorConfig {
            every_s: 2.0,
            window_s: 40.0,
            silent_after_s: 5.0,
            displacement_hz: 5.0,
        }
    }
}

impl MonitorConfig {
    /// Checks the settings; the error names the option.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("--every-s", self.every_s),
            ("--window-s", self.window_s),
            (
                "the silence before a source counts as lost (s)",
                self.silent_after_s,
            ),
            ("the displacement rate (Hz)", self.displacement_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} must be a number > 0"));
            }
        }
        if self.window_s < self.every_s {
            return Err(format!(
                "--window-s {} is shorter than --every-s {}: each estimate would miss frames",
                self.window_s, self.every_s
            ));
        }
        Ok(())
    }
}

/// One rolling estimate.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// The report over the window (names, values, intervals, quality), as `measure` writes.
    pub report: Report,
    /// Source time of the window's first and last frame, seconds.
    pub window_s: [f64; 2],
    /// Analysed frames in the window.
    pub frames: usize,
    /// Video frame index of the window's last frame.
    pub last_frame: usize,
    /// From the arrival of the window's last frame to the estimate, seconds.
    pub latency_s: f64,
    /// The feed so far.
    pub feed: FeedStats,
}

/// A stretch of a conductor's displacement at its amplitude station, new since the last one.
#[derive(Debug, Clone, PartialEq)]
pub struct DisplacementChunk {
    /// The conductor's name.
    pub conductor: String,
    /// The station, metres from the laser's aim point.
    pub station_x_m: f64,
    /// Time of the first sample, seconds.
    pub t0_s: f64,
    /// Interval between samples, seconds.
    pub dt_s: f64,
    /// Vertical displacement, metres.
    pub d_m: Vec<f64>,
}

/// A change in the monitor's own state, for the operator and the status topic.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// Frames flow and estimates are made.
    Running,
    /// Something is wrong but the monitor goes on (source silent, sensors missing, an
    /// estimate that failed); the text says what.
    Degraded(String),
}

/// What the monitor produces, as it happens.
pub trait MonitorSink {
    /// Each analysed frame with its result (a live view; the first one for report.html).
    fn frame(&mut self, _frame: &Frame, _result: &FrameResult) {}
    /// Each rolling estimate.
    fn estimate(&mut self, e: &Estimate);
    /// Each raised or cleared alarm.
    fn alarm(&mut self, e: &AlarmEvent);
    /// New displacement samples.
    fn displacement(&mut self, _d: &DisplacementChunk) {}
    /// A change of state.
    fn note(&mut self, n: &Note);
}

/// How a monitor ended.
#[derive(Debug, Clone, Default)]
pub struct MonitorSummary {
    /// Estimates made.
    pub estimates: usize,
    /// Estimates not made because the one before was still being measured.
    pub estimates_skipped: usize,
    /// Alarm events.
    pub alarm_events: usize,
    /// The feed.
    pub feed: FeedStats,
    /// Sensor readings refused (out of order), and lines refused by the parser.
    pub sensor_readings_refused: usize,
    /// The sensor source's line errors.
    pub sensor_lines: LineErrors,
    /// The last estimate.
    pub last: Option<Estimate>,
}

/// An estimate in flight on the worker.
struct Job {
    /// Taken by the worker (measured in place, not copied).
    window: Option<Window>,
    span_s: [f64; 2],
    last_frame: usize,
    arrived: Instant,
    feed: FeedStats,
}

type Done = (Result<Outcome, PipelineError>, Job);

/// The rolling estimates' worker: one at a time, so a slow stage 4 skips an estimate rather
/// than queueing them.
struct Worker {
    tx: Option<Sender<Job>>,
    rx: Receiver<Done>,
    busy: bool,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Worker {
    fn start() -> Self {
        let (tx, jobs) = channel::<Job>();
        let (done, rx) = channel::<Done>();
        let thread = std::thread::spawn(move || {
            for mut job in jobs {
                let Some(w) = job.window.take() else { continue };
                if done.send((w.measure(), job)).is_err() {
                    break;
                }
            }
        });
        Worker {
            tx: Some(tx),
            rx,
            busy: false,
            thread: Some(thread),
        }
    }

    fn submit(&mut self, job: Job) {
        if let Some(tx) = &self.tx {
            self.busy = tx.send(job).is_ok();
        }
    }

    fn poll(&mut self, wait: Option<Duration>) -> Option<Done> {
        let r = match wait {
            Some(w) => self.rx.recv_timeout(w).ok(),
            None => self.rx.try_recv().ok(),
        };
        if r.is_some() {
            self.busy = false;
        }
        r
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Everything the loop needs besides the run.
pub struct Monitor<'a> {
    /// The loop's settings.
    pub config: MonitorConfig,
    /// The alarms.
    pub alarms: Alarms,
    /// The report's alarm thresholds (as `measure` checks them).
    pub thresholds: AlarmThresholds,
    /// What the report names as its capture.
    pub source_name: String,
    /// The run's settings, as the report records them.
    pub settings: serde_json::Value,
    /// Where the estimates, alarms and notes go.
    pub sink: &'a mut dyn MonitorSink,
}

/// Loop state between frames.
struct State {
    next_due_s: Option<f64>,
    last_frame: Option<(usize, f64, Instant)>,
    last_frame_at: Instant,
    silent: bool,
    published_to_s: Vec<(String, f64)>,
    degraded: Option<String>,
}

impl Monitor<'_> {
    /// Runs until the source ends (or fails, or `stop` says so); returns what happened.
    pub fn run(
        mut self,
        mut run: Run,
        feed: Feed,
        sensors: &mut dyn SensorSource,
        stop: &dyn Fn() -> bool,
    ) -> Result<MonitorSummary, PipelineError> {
        self.config.validate().map_err(PipelineError::Sink)?;
        let mut worker = Worker::start();
        let mut summary = MonitorSummary::default();
        let mut st = State {
            next_due_s: None,
            last_frame: None,
            last_frame_at: Instant::now(),
            silent: false,
            published_to_s: Vec::new(),
            degraded: None,
        };
        self.sink.note(&Note::Running);
        loop {
            if stop() {
                break;
            }
            let now_s = st.last_frame.map_or(0.0, |f| f.1);
            summary.sensor_readings_refused += run.push_sensors(&sensors.poll(now_s));
            if let Some(done) = worker.poll(None) {
                self.publish(done, &run, &mut st, &mut summary);
            }
            match feed.next(Duration::from_millis(100)) {
                Next::Frame(frame) => {
                    let arrived = Instant::now();
                    st.last_frame_at = arrived;
                    if st.silent {
                        st.silent = false;
                        self.sink.note(&Note::Running);
                    }
                    let result = run.push(&frame)?;
                    self.sink.frame(&frame, &result);
                    st.last_frame = Some((frame.index, frame.t_s, arrived));
                    let due = *st.next_due_s.get_or_insert(frame.t_s + self.config.every_s);
                    if frame.t_s + 1e-9 >= due {
                        // After a gap in the stream the cadence restarts from this frame.
                        let next = due + self.config.every_s;
                        st.next_due_s = Some(if next > frame.t_s {
                            next
                        } else {
                            frame.t_s + self.config.every_s
                        });
                        if worker.busy {
                            summary.estimates_skipped += 1;
                        } else {
                            self.submit(&mut worker, &mut run, &feed, &st, sensors);
                        }
                    }
                }
                Next::Idle => {
                    let quiet = st.last_frame_at.elapsed().as_secs_f64();
                    if !st.silent && quiet >= self.config.silent_after_s {
                        st.silent = true;
                        self.sink.note(&Note::Degraded(format!(
                            "no frames from {} for {quiet:.0} s (reconnecting)",
                            feed.describe()
                        )));
                    }
                }
                Next::End => break,
                Next::Failed(e) => {
                    self.sink.note(&Note::Degraded(e.to_string()));
                    break;
                }
            }
        }
        // The stream ended: wait for the estimate in flight, then one over the last window,
        // so a stored capture's last estimate covers its last frame.
        if worker.busy {
            if let Some(done) = worker.poll(Some(Duration::from_secs(600))) {
                self.publish(done, &run, &mut st, &mut summary);
            }
        }
        let covered = summary.last.as_ref().map(|e| e.last_frame);
        if st.last_frame.is_some_and(|f| Some(f.0) != covered) {
            let now_s = st.last_frame.map_or(0.0, |f| f.1);
            summary.sensor_readings_refused += run.push_sensors(&sensors.poll(now_s));
            self.submit(&mut worker, &mut run, &feed, &st, sensors);
            if let Some(done) = worker.poll(Some(Duration::from_secs(600))) {
                self.publish(done, &run, &mut st, &mut summary);
            }
        }
        summary.feed = feed.stats();
        summary.sensor_lines = sensors.errors();
        Ok(summary)
    }

    fn submit(
        &mut self,
        worker: &mut Worker,
        run: &mut Run,
        feed: &Feed,
        st: &State,
        sensors: &dyn SensorSource,
    ) {
        let Some((last_frame, t_s, arrived)) = st.last_frame else {
            return;
        };
        if !run.sensors().complete() {
            self.sink.note(&Note::Degraded(format!(
                "waiting for sensor readings from {} (the laser range and the gimbal's pitch and yaw are all needed)",
                sensors.describe()
            )));
            return;
        }
        match run.window(Some(self.config.window_s)) {
            Ok(window) => {
                let span_s = window.span_s().unwrap_or([t_s, t_s]);
                worker.submit(Job {
                    window: Some(window),
                    span_s,
                    last_frame,
                    arrived,
                    feed: feed.stats(),
                });
            }
            Err(e) => self.sink.note(&Note::Degraded(e.to_string())),
        }
        // Keep one estimate's slack beyond the window: memory stays flat.
        run.forget_older_than(self.config.window_s + self.config.every_s);
    }

    fn publish(&mut self, done: Done, run: &Run, st: &mut State, summary: &mut MonitorSummary) {
        let (outcome, job) = done;
        let mut outcome = match outcome {
            Ok(o) => o,
            Err(e) => {
                let why = format!(
                    "no estimate for {:.1}-{:.1} s: {e}",
                    job.span_s[0], job.span_s[1]
                );
                if st.degraded.as_deref() != Some(why.as_str()) {
                    self.sink.note(&Note::Degraded(why.clone()));
                    st.degraded = Some(why);
                }
                return;
            }
        };
        if st.degraded.take().is_some() {
            self.sink.note(&Note::Running);
        }
        flag_dropped(&mut outcome, job.span_s, run.analysis_fps());
        let report = report_of(
            &outcome,
            Path::new(&self.source_name),
            self.settings.clone(),
            &self.thresholds,
        );
        let estimate = Estimate {
            frames: outcome.tracking.frames,
            window_s: job.span_s,
            last_frame: job.last_frame,
            latency_s: job.arrived.elapsed().as_secs_f64(),
            feed: job.feed,
            report,
        };
        self.sink.estimate(&estimate);
        for d in displacement_chunks(
            &estimate.report,
            &mut st.published_to_s,
            self.config.displacement_hz,
        ) {
            self.sink.displacement(&d);
        }
        let silence_s = sensor_silence_s(run, job.span_s[1]);
        let readings = self.alarms.readings(&estimate.report, silence_s);
        for e in self
            .alarms
            .update(&readings, job.span_s[1], Some(job.last_frame))
        {
            summary.alarm_events += 1;
            self.sink.alarm(&e);
        }
        summary.estimates += 1;
        summary.last = Some(estimate);
    }
}

/// Share of a window's analysed frames that must be there for its amplitudes and spacings to
/// stand: a monitor that fell behind its source dropped the rest, and a crest or the closest
/// approach may be among them (the estimate reads low; its interval does not know).
const MIN_HELD_FRACTION: f64 = 0.9;

/// Marks the metric values of a window that lost too many frames suspect, saying how many.
fn flag_dropped(outcome: &mut gallop_pipeline::Outcome, span_s: [f64; 2], analysis_fps: f64) {
    let expected = ((span_s[1] - span_s[0]) * analysis_fps).round() as usize + 1;
    let held = outcome.tracking.frames.min(expected);
    if (held as f64) >= MIN_HELD_FRACTION * expected as f64 {
        return;
    }
    outcome.measurement.flag_metric(
        "frames_dropped",
        &format!(
            "{} of the {expected} analysed frames of {:.1}-{:.1} s are missing: the monitor fell behind its source and dropped them, and a crest or the closest approach may be among them",
            expected - held,
            span_s[0],
            span_s[1]
        ),
    );
}

/// How long the quietest sensor has been silent at `t_s`, seconds.
fn sensor_silence_s(run: &Run, t_s: f64) -> f64 {
    run.sensors()
        .last_reading_s()
        .iter()
        .map(|t| t.map_or(f64::INFINITY, |t| (t_s - t).max(0.0)))
        .fold(0.0, f64::max)
}

/// Each conductor's displacement samples after what was published, decimated to about
/// `rate_hz`.
fn displacement_chunks(
    r: &Report,
    published_to_s: &mut Vec<(String, f64)>,
    rate_hz: f64,
) -> Vec<DisplacementChunk> {
    let mut out = Vec::new();
    for c in &r.conductors {
        let Some(d) = r
            .details
            .conductors
            .get(c.tap)
            .and_then(|k| k.displacement.as_ref())
        else {
            continue;
        };
        if d.t_s.len() < 2 {
            continue;
        }
        let dt = d.t_s[1] - d.t_s[0];
        let step = ((1.0 / rate_hz) / dt).round().max(1.0) as usize;
        let after = published_to_s
            .iter()
            .find(|(n, _)| *n == c.name)
            .map_or(f64::NEG_INFINITY, |p| p.1);
        let picked: Vec<(f64, f64)> = d
            .t_s
            .iter()
            .zip(&d.displacement_m)
            .step_by(step)
            .filter(|(t, _)| **t > after + 1e-9)
            .map(|(t, v)| (*t, *v))
            .collect();
        let Some(&(t0, _)) = picked.first() else {
            continue;
        };
        let last = picked.last().map_or(t0, |p| p.0);
        match published_to_s.iter_mut().find(|(n, _)| *n == c.name) {
            Some(p) => p.1 = last,
            None => published_to_s.push((c.name.clone(), last)),
        }
        out.push(DisplacementChunk {
            conductor: c.name.clone(),
            station_x_m: d.station_x_m,
            t0_s: t0,
            dt_s: dt * step as f64,
            d_m: picked.iter().map(|p| p.1).collect(),
        });
    }
    out
}
