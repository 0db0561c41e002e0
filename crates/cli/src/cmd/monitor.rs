//! `gallop monitor`: live measurement of a span, a rolling estimate every `--every-s`.

use super::common::JobArgs;
use super::out_dir::{OutDir, Replace, Request};
use super::telemetry_args::TelemetryArgs;
use anyhow::{bail, Context};
use gallop_capture::{Capture, CaptureMeta, Frame, Pixels};
use gallop_monitor::sensors::{FollowedFile, SensorSource, StoredLog, TcpLines, UdpLines};
use gallop_monitor::sources::{CaptureFrames, FfmpegStream, FollowedFolder, Reconnect};
use gallop_monitor::{
    AlarmConfig, AlarmEdge, AlarmEvent, Alarms, DisplacementChunk, Estimate, Feed, LiveSource,
    Monitor, MonitorConfig, MonitorSink, MonitorSummary, Note, Paced, SourceError,
};
use gallop_pipeline::{analysed, FrameResult, Run};
use gallop_report::html::{write_html, Frame0, HtmlInputs};
use gallop_signal::Status;
use gallop_telemetry::{
    Displacement, Estimate as TelemetryEstimate, Payload, State, Status as DeviceStatus, Telemetry,
};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Arguments of `gallop monitor`.
#[derive(Debug, clap::Args, Serialize)]
pub struct Args {
    /// What to watch: a capture folder, `sim:PRESET` (the simulator), an `rtsp://` or
    /// `http://` stream, a V4L2 device (`/dev/video0`) or a video file (the last three need
    /// `--camera` and `--sensors`).
    pub source: String,
    /// Sensor readings: a `sensors.csv` (followed as it grows), `udp://ADDR:PORT` or
    /// `tcp://ADDR:PORT` (lines `t_s,range_m,pitch_deg,yaw_deg`; see the README). Default: the
    /// capture folder's own sensors.csv, or the simulator's log.
    #[arg(long, value_name = "SOURCE")]
    pub sensors: Option<String>,
    /// The camera of a stream, device or video file: a capture.json (e.g. from `gallop
    /// import` of a sample recording) giving the frame rate, the intrinsics and the span
    /// azimuth.
    #[arg(long, value_name = "CAPTURE_JSON")]
    pub camera: Option<PathBuf>,
    /// Source time between estimates, seconds.
    #[arg(long, default_value_t = 2.0)]
    pub every_s: f64,
    /// Source time each estimate covers (the last N seconds).
    #[arg(long, default_value_t = 40.0)]
    pub window_s: f64,
    /// Play a capture folder or a video file at its own frame rate (a live source drops
    /// frames when the monitor falls behind; without it, frames are read as fast as they
    /// decode and none is dropped).
    #[arg(long)]
    pub realtime: bool,
    /// With `--realtime` or `sim:`: play this many times faster than real time.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// `sim:PRESET` as fast as it renders (no pacing, nothing dropped).
    #[arg(long)]
    pub fast: bool,
    /// Follow a capture folder still being written: frames are read as they appear; the
    /// stream ends after `--idle-s` without a new one.
    #[arg(long)]
    pub follow: bool,
    /// With `--follow`, or a stream: how long without a frame before the folder is taken as
    /// finished, or the stream as silent, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub idle_s: f64,
    /// Stop when a stream has given no frame for this long, seconds (default: keep
    /// reconnecting, as an unattended field box should).
    #[arg(long, value_name = "S")]
    pub give_up_s: Option<f64>,
    /// Length of a `sim:` source, seconds of video.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Seed of a `sim:` source.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Raise an alarm when a conductor's frequency lies in this band, `LOW,HIGH` Hz.
    #[arg(long, value_name = "LOW,HIGH", value_delimiter = ',')]
    pub alarm_frequency_hz: Vec<f64>,
    /// Raise an alarm after this many consecutive estimates past its threshold (default 2,
    /// or the site profile's).
    #[arg(long, value_name = "N")]
    pub alarm_raise_after: Option<usize>,
    /// Clear an alarm when its value is this share back inside the threshold... (default
    /// 0.05)
    #[arg(long, value_name = "SHARE")]
    pub alarm_clear_margin: Option<f64>,
    /// ... for this long, seconds (default 30).
    #[arg(long, value_name = "S")]
    pub alarm_clear_hold_s: Option<f64>,
    /// At the end, write the last estimate's report (report.json, displacement.csv, the
    /// plots) into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace an earlier gallop output in --out.
    #[arg(long)]
    pub force: bool,
    /// With --out: do not write report.html.
    #[arg(long)]
    pub no_html: bool,
    /// The taps, names, alarm thresholds and stage settings, as `gallop measure` takes them.
    #[command(flatten)]
    pub job: JobArgs,
    /// Where estimates and alarms are published.
    #[command(flatten)]
    pub telemetry: TelemetryArgs,
}

/// How a monitor is driven besides its arguments: from the command line (it prints each
/// estimate) or from the terminal (`gallop serve`, which shows them).
pub struct Drive<'a> {
    /// Also sees every frame, estimate, alarm, displacement and note.
    pub extra: Option<&'a mut dyn MonitorSink>,
    /// Print nothing per estimate or alarm, and no end summary.
    pub quiet: bool,
    /// Ends the monitor at its next frame when it says so.
    pub stop: &'a dyn Fn() -> bool,
    /// The arguments as parsed (to tell a flag given from a default when a site profile
    /// applies); `None`: this process's own command line.
    pub matches: Option<&'a clap::ArgMatches>,
}

/// Runs `gallop monitor`; returns the exit code.
pub fn run(args: Args) -> anyhow::Result<u8> {
    let (summary, raised) = monitor_with(
        args,
        Drive {
            extra: None,
            quiet: false,
            stop: &crate::cleanup::interrupted,
            matches: None,
        },
    )?;
    Ok(exit_code(&summary, raised))
}

/// The source of `args` opened with its camera settled (calibration and site profile applied).
fn open_settled(
    args: &mut Args,
    matches: Option<&clap::ArgMatches>,
) -> anyhow::Result<(Opened, Option<gallop_capture::site::SiteProfile>)> {
    let profile = super::site::load(args.job.site_profile.as_deref())?;
    if let Some(p) = &profile {
        let own;
        let m = match matches {
            Some(m) => m,
            None => {
                own = super::site::command_line::<Args>("monitor")
                    .context("re-reading the command line for --site-profile")?;
                &own
            }
        };
        super::site::apply_site(&mut args.job, p, m)?;
        apply_site_telemetry(args, p, m);
    }
    let mut opened = open_source(args)?;
    if let Some(path) = &args.job.calibration {
        super::common::apply_calibration(&mut opened.meta, path)?;
    }
    opened.meta.span_azimuth_deg =
        super::site::span_azimuth_deg(opened.meta.span_azimuth_deg, profile.as_ref());
    Ok((opened, profile))
}

/// The source's camera and its next `n` analysed frames (a `sim:` source's or a stored
/// capture's first ones; a live stream's next ones), for choosing taps before monitoring (and
/// for finding the conductors, which needs a second of motion); waits at most `wait` for
/// each.
pub fn first_frames(
    mut args: Args,
    matches: &clap::ArgMatches,
    n: usize,
    wait: Duration,
) -> anyhow::Result<(CaptureMeta, Vec<Frame>)> {
    let (opened, _) = open_settled(&mut args, Some(matches))?;
    let afps = args.job.pipeline.analysis_fps.min(opened.meta.fps);
    let feed = Feed::start((opened.make)(afps), n.max(1));
    let frames = take_frames(&feed, n, wait, &|| false)?;
    Ok((opened.meta, frames))
}

/// The next `n` (at least 1) frames of `feed`, fewer when it ends; waits at most `wait` for
/// each. Refuses a feed that fails, stays silent or ends before its first frame.
fn take_frames(
    feed: &Feed,
    n: usize,
    wait: Duration,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<Vec<Frame>> {
    let mut frames = Vec::with_capacity(n.max(1));
    let mut t0 = std::time::Instant::now();
    while frames.len() < n.max(1) {
        if stop() {
            bail!("{}: stopped before the first frames came", feed.describe());
        }
        match feed.next(Duration::from_millis(100)) {
            gallop_monitor::Next::Frame(f) => {
                frames.push(*f);
                t0 = std::time::Instant::now();
            }
            gallop_monitor::Next::Idle if t0.elapsed() < wait => {}
            gallop_monitor::Next::Idle => bail!(
                "{}: no frame in {:.0} s (is the camera on and reachable?)",
                feed.describe(),
                wait.as_secs_f64()
            ),
            gallop_monitor::Next::End if !frames.is_empty() => break,
            gallop_monitor::Next::End => bail!("{}: ended before its first frame", feed.describe()),
            gallop_monitor::Next::Failed(e) => bail!("{}: {e}", feed.describe()),
        }
    }
    Ok(frames)
}

/// `--auto`: the conductors detected on the feed's next frame (with the second of motion
/// after it) become the job's taps, as `gallop measure --auto` makes them on frame 0. The
/// frames read go back into the feed, so the run starts on the frame detected on: on a stored
/// capture the taps, and so the estimates, are those of `measure --auto`.
fn auto_taps(
    job: &mut JobArgs,
    profile: Option<&gallop_capture::site::SiteProfile>,
    feed: &Feed,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<()> {
    super::detect::check_motion_frames(job.motion_frames)?;
    let frames = take_frames(feed, job.motion_frames + 1, Duration::from_secs(30), stop)?;
    let t0 = std::time::Instant::now();
    let d = super::detect::detect_frames(&frames)
        .with_context(|| format!("--auto on {}", feed.describe()))?;
    let on = format!(
        "the first frame of {} (t = {:.2} s)",
        feed.describe(),
        frames[0].t_s
    );
    job.clicks = super::detect::auto_clicks(job, &d, &on)?;
    if let Some(p) = profile {
        super::site::check_taps(job, p)?;
    }
    errln!(
        "--auto: monitoring {} conductor(s) at {} detected on {on} with {} motion frame(s) (detection {:.2} s)",
        job.clicks.len(),
        super::detect::taps_text(&job.clicks),
        frames.len() - 1,
        t0.elapsed().as_secs_f64()
    );
    feed.put_back(frames);
    Ok(())
}

/// Runs the monitor of `args` as `drive` says; returns its summary and the alarms raised.
pub fn monitor_with(mut args: Args, drive: Drive) -> anyhow::Result<(MonitorSummary, usize)> {
    let (
        Opened {
            meta,
            make,
            mut sensors,
        },
        profile,
    ) = open_settled(&mut args, drive.matches)?;
    let site_alarms = profile
        .as_ref()
        .map(|p| p.alarms.clone())
        .unwrap_or_default();
    let monitor_cfg = MonitorConfig {
        every_s: args.every_s,
        window_s: args.window_s,
        silent_after_s: args.idle_s.min(30.0),
        ..MonitorConfig::default()
    };
    monitor_cfg.validate().map_err(anyhow::Error::msg)?;
    let alarms = alarms_of(&args, &site_alarms)?;
    let afps = args.job.pipeline.analysis_fps.min(meta.fps);
    // A second of frames: an estimate or a slow frame is absorbed without a drop.
    let depth = afps.ceil() as usize;
    // With --auto the feed is read before the run is set up (the taps come from its first
    // frames); without, a bad tap or setting is refused before the source is opened.
    let (feed, (config, factory, taps)) = if args.job.auto {
        let feed = Feed::start(make(afps), depth);
        auto_taps(&mut args.job, profile.as_ref(), &feed, drive.stop)?;
        let setup = args.job.setup(&meta)?;
        (feed, setup)
    } else {
        let setup = args.job.setup(&meta)?;
        (Feed::start(make(afps), depth), setup)
    };
    let run = Run::new(
        &meta,
        &gallop_capture::Sensors::default(),
        factory,
        taps,
        config,
    )?;
    // Opened before the run: a malformed broker URL or a missing CA is refused at once.
    let telemetry = args.telemetry.open()?;
    let mut sink = PrintSink {
        raised: 0,
        ndjson_on_stdout: args.telemetry.ndjson.as_deref() == Some(Path::new("-")),
        telemetry,
        source: args.source.clone(),
        health_said: Vec::new(),
        quiet: drive.quiet,
        extra: drive.extra,
        first: None,
    };
    errln!(
        "monitoring {} ({}x{} at {} fps, analysed at {afps} fps); sensors from {}; an estimate every {} s over the last {} s",
        feed.describe(),
        meta.camera.width,
        meta.camera.height,
        meta.fps,
        sensors.describe(),
        args.every_s,
        args.window_s
    );
    let thresholds = args.job.thresholds();
    let monitor = Monitor {
        config: monitor_cfg,
        alarms,
        thresholds,
        source_name: args.source.clone(),
        settings: serde_json::to_value(&args)?,
        sink: &mut sink,
    };
    // Made before the run, so a bad --out is refused before hours of monitoring.
    let out = match &args.out {
        Some(path) => Some(OutDir::create(&Request {
            option: "--out",
            path,
            kind: "monitor",
            replace: Replace::force(args.force),
            keep_clear_of: vec![("the source", Path::new(&args.source))],
        })?),
        None => None,
    };
    let summary = monitor.run(run, feed, sensors.as_mut(), drive.stop);
    let closed = sink.close();
    let summary = summary?;
    if !sink.quiet {
        print_end(&summary);
    }
    closed?;
    if let (Some(out), Some(last)) = (out, &summary.last) {
        last.report.write_all(out.path())?;
        if !args.no_html {
            let frame0 = sink.first.as_ref().map(|(rgb, lines)| Frame0 {
                rgb,
                centrelines_px: lines,
            });
            let cam = &meta.camera;
            write_html(
                &out.path().join("report.html"),
                &HtmlInputs {
                    report: &last.report,
                    frame0,
                    // The rangefinder is boresighted: its beam is the optical axis.
                    laser_aim_px: Some([cam.cx, cam.cy]),
                    thresholds: &thresholds,
                },
            )?;
        }
        let path = out.commit()?;
        if !sink.quiet {
            outln!(
                "wrote the last estimate's report ({:.1}-{:.1} s) to {}",
                last.window_s[0],
                last.window_s[1],
                path.join("report.json").display()
            );
        }
    }
    Ok((summary, sink.raised))
}

/// The alarms of `args`, the site profile's settings where the command line gave none.
fn alarms_of(
    args: &Args,
    site_alarms: &gallop_capture::site::AlarmProfile,
) -> anyhow::Result<Alarms> {
    let defaults = AlarmConfig::default();
    Alarms::new(AlarmConfig {
        amplitude_m: args.job.alarm_amplitude_m,
        min_spacing_m: args.job.alarm_spacing_m,
        frequency_band_hz: match args.alarm_frequency_hz.as_slice() {
            [] => site_alarms.frequency_band_hz,
            [lo, hi] => Some([*lo, *hi]),
            _ => bail!("--alarm-frequency-hz takes two numbers, LOW,HIGH"),
        },
        raise_after: args
            .alarm_raise_after
            .or(site_alarms.raise_after)
            .unwrap_or(defaults.raise_after),
        clear_margin: args
            .alarm_clear_margin
            .or(site_alarms.clear_margin)
            .unwrap_or(defaults.clear_margin),
        clear_hold_s: args
            .alarm_clear_hold_s
            .or(site_alarms.clear_hold_s)
            .unwrap_or(defaults.clear_hold_s),
        ..defaults
    })
    .map_err(anyhow::Error::msg)
}

/// 4 when any alarm was raised, else the last estimate's verdict (3 when some value is not
/// ok), 3 with no estimate at all.
fn exit_code(s: &MonitorSummary, raised: usize) -> u8 {
    if raised > 0 {
        return 4;
    }
    match &s.last {
        Some(e) if e.report.status == Status::Ok => 0,
        _ => 3,
    }
}

fn print_end(s: &MonitorSummary) {
    errln!(
        "monitor ended: {} estimate(s) ({} skipped while one was measured), {} alarm event(s); {} analysed frame(s) read, {} dropped, {} reconnect(s)",
        s.estimates,
        s.estimates_skipped,
        s.alarm_events,
        s.feed.read,
        s.feed.dropped,
        s.feed.reconnects
    );
    if s.sensor_lines.refused > 0 || s.sensor_readings_refused > 0 {
        errln!(
            "sensor readings refused: {} line(s){}, {} out of time order",
            s.sensor_lines.refused,
            s.sensor_lines
                .last
                .as_ref()
                .map(|l| format!(" (last: {l})"))
                .unwrap_or_default(),
            s.sensor_readings_refused
        );
    }
}

/// The first analysed frame and its centrelines (pixels, per tap), for report.html.
type FirstFrame = (image::RgbImage, Vec<Option<Vec<[f64; 2]>>>);

/// Prints estimates, alarms and notes as they come, and publishes them.
struct PrintSink<'a> {
    raised: usize,
    /// Print nothing per estimate or alarm (the terminal shows them).
    quiet: bool,
    /// Also sees everything (the terminal).
    extra: Option<&'a mut dyn MonitorSink>,
    /// The first analysed frame and its centrelines, for report.html.
    first: Option<FirstFrame>,
    /// The human lines go to stderr when NDJSON takes stdout.
    ndjson_on_stdout: bool,
    telemetry: Option<Telemetry>,
    source: String,
    /// The last health text said per output (said again only when it changes).
    health_said: Vec<Option<String>>,
}

impl PrintSink<'_> {
    fn say(&self, line: &str) {
        if self.quiet {
            return;
        }
        if self.ndjson_on_stdout {
            errln!("{line}");
        } else {
            outln!("{line}");
        }
    }

    fn publish(&mut self, p: Payload) {
        let Some(t) = self.telemetry.as_mut() else {
            return;
        };
        if let Err(e) = t.publish(p) {
            errln!("warning: telemetry: {e}");
        }
        // A broker that refuses or drops the link is said once per change, and measuring
        // goes on (the queue keeps the messages).
        let health = t.health();
        self.health_said.resize(health.len(), None);
        for (h, said) in health.iter().zip(self.health_said.iter_mut()) {
            if h.last_error != *said {
                if let Some(e) = &h.last_error {
                    let queued = if e.contains("queued") {
                        ""
                    } else {
                        " (messages are queued)"
                    };
                    errln!("warning: telemetry {}: {e}{queued}", h.name);
                }
                *said = h.last_error.clone();
            }
        }
    }

    fn status(&mut self, state: State, conductors: Vec<String>, detail: Option<String>) {
        let source = self.source.clone();
        self.publish(Payload::Status(DeviceStatus {
            state,
            version: env!("CARGO_PKG_VERSION").into(),
            source,
            conductors,
            detail,
            dropped: None,
        }));
    }

    /// Publishes the offline status and flushes what the broker will take in 5 s.
    fn close(&mut self) -> anyhow::Result<()> {
        self.status(State::Offline, Vec::new(), Some("monitor stopped".into()));
        let Some(t) = self.telemetry.take() else {
            return Ok(());
        };
        let report = t.close(Duration::from_secs(5))?;
        if !report.everything_delivered() {
            let why = if report.errors.is_empty() {
                String::new()
            } else {
                format!(" ({})", report.errors.join("; "))
            };
            errln!(
                "warning: telemetry: not everything was delivered before exit; what is queued on disk is sent on the next start{why}"
            );
        }
        Ok(())
    }
}

impl MonitorSink for PrintSink<'_> {
    fn frame(&mut self, frame: &Frame, result: &FrameResult) {
        if self.first.is_none() {
            let lines = result
                .conductors
                .iter()
                .map(|c| c.centreline.as_ref().map(|cl| cl.points_px.clone()))
                .collect();
            self.first = Some((frame.rgb8().into_owned(), lines));
        }
        if let Some(x) = self.extra.as_mut() {
            x.frame(frame, result);
        }
    }
    fn estimate(&mut self, e: &Estimate) {
        if let Some(x) = self.extra.as_mut() {
            x.estimate(e);
        }
        self.say(&estimate_line(e));
        let window = gallop_telemetry::Window {
            from_s: e.window_s[0],
            to_s: e.window_s[1],
            frames: e.frames,
        };
        self.publish(Payload::Estimate(TelemetryEstimate::from_report(
            &e.report, window,
        )));
    }
    fn alarm(&mut self, e: &AlarmEvent) {
        if let Some(x) = self.extra.as_mut() {
            x.alarm(e);
        }
        if e.event == AlarmEdge::Raised {
            self.raised += 1;
        }
        self.say(&e.message);
        self.publish(Payload::Alarm(e.clone()));
    }
    fn displacement(&mut self, d: &DisplacementChunk) {
        if let Some(x) = self.extra.as_mut() {
            x.displacement(d);
        }
        self.publish(Payload::Displacement(Displacement {
            conductor: d.conductor.clone(),
            station_x_m: d.station_x_m,
            t0_s: d.t0_s,
            dt_s: d.dt_s,
            d_m: d.d_m.clone(),
        }));
    }
    fn note(&mut self, n: &Note) {
        if let Some(x) = self.extra.as_mut() {
            x.note(n);
        }
        match n {
            Note::Running => self.status(State::Online, Vec::new(), None),
            Note::Degraded(why) => {
                if !self.quiet {
                    errln!("warning: {why}");
                }
                self.status(State::Degraded, Vec::new(), Some(why.clone()));
            }
        }
    }
}

/// The profile's telemetry names where the command line gave none.
fn apply_site_telemetry(
    args: &mut Args,
    p: &gallop_capture::site::SiteProfile,
    m: &clap::ArgMatches,
) {
    let given = |id: &str| m.value_source(id) == Some(clap::parser::ValueSource::CommandLine);
    if let (false, Some(site)) = (given("site"), &p.site) {
        args.telemetry.site = site.clone();
    }
    if let (false, Some(device)) = (given("device"), &p.device) {
        args.telemetry.device = device.clone();
    }
}

/// One line per estimate: the window, each conductor's values, the closest pair, the feed.
pub fn estimate_line(e: &Estimate) -> String {
    let r = &e.report;
    let mut parts = vec![format!("[{:7.1}-{:7.1} s]", e.window_s[0], e.window_s[1])];
    let mark = |s: Status| match s {
        Status::Ok => "",
        Status::Suspect => "?",
        Status::NotMeasurable => "",
    };
    for c in &r.conductors {
        let a = c.amplitude_m.map_or("n/m".into(), |a| format!("{a:.3}"));
        let f = c.frequency_hz.map_or("n/m".into(), |f| format!("{f:.3}"));
        parts.push(format!(
            "{} {a}{} m {f}{} Hz",
            c.name,
            mark(c.quality.of("amplitude_m")),
            mark(c.quality.of("frequency_hz"))
        ));
    }
    if let Some(m) = &r.min_spacing {
        parts.push(format!(
            "{}-{} {:.3} m",
            m.conductors[0], m.conductors[1], m.min_spacing_m
        ));
    }
    parts.push(format!(
        "{} ({} frames, {} dropped, latency {:.2} s)",
        r.status, e.frames, e.feed.dropped, e.latency_s
    ));
    parts.join(" | ")
}

/// A source opened: its camera, its frames (made at the analysis rate) and its sensors.
struct Opened {
    meta: CaptureMeta,
    make: Box<dyn FnOnce(f64) -> Box<dyn LiveSource>>,
    sensors: Box<dyn SensorSource>,
}

fn open_source(args: &Args) -> anyhow::Result<Opened> {
    let speed = args.speed;
    if let Some(preset) = args.source.strip_prefix("sim:") {
        return open_sim(args, preset);
    }
    let dir = Path::new(&args.source);
    if dir.join(gallop_capture::names::META).is_file() {
        let capture = Capture::open(dir)?;
        let meta = capture.meta.clone();
        let sensors: Box<dyn SensorSource> = match &args.sensors {
            Some(s) => sensor_source(s)?,
            None if args.follow => Box::new(FollowedFile::new(dir.join("sensors.csv"), None)),
            None => Box::new(StoredLog::of(
                &capture.sensors,
                &format!("{}/sensors.csv", dir.display()),
            )),
        };
        let (follow, realtime, idle) = (args.follow, args.realtime, args.idle_s);
        let fps = meta.fps;
        let make: Box<dyn FnOnce(f64) -> Box<dyn LiveSource>> = Box::new(move |afps| {
            if follow {
                return Box::new(FollowedFolder::new(
                    &capture.dir,
                    fps,
                    afps,
                    Duration::from_secs_f64(idle),
                ));
            }
            match CaptureFrames::open(&capture, afps) {
                Ok(f) if realtime => Box::new(Paced::new(f, speed)),
                Ok(f) => Box::new(f),
                Err(e) => Box::new(Failed(Some(e))),
            }
        });
        return Ok(Opened {
            meta,
            make,
            sensors,
        });
    }
    let Some(camera) = &args.camera else {
        bail!(
            "{}: not a capture folder (no capture.json); a stream, device or video file needs --camera CAPTURE_JSON (the frame rate and intrinsics, e.g. from `gallop import` of a sample recording)",
            args.source
        );
    };
    let meta = CaptureMeta::read(camera)?;
    let Some(s) = &args.sensors else {
        bail!(
            "{} needs --sensors (a sensors.csv being written, udp://ADDR:PORT or tcp://ADDR:PORT)",
            args.source
        );
    };
    let sensors = sensor_source(s)?;
    let url = args.source.clone();
    let is_file = Path::new(&url).is_file();
    let live = !is_file || args.realtime;
    let size = [meta.camera.width, meta.camera.height];
    let fps = meta.fps;
    let give_up_after_s = args.give_up_s;
    let make: Box<dyn FnOnce(f64) -> Box<dyn LiveSource>> = Box::new(move |afps| {
        let reconnect = Reconnect {
            enabled: !is_file,
            give_up_after_s,
            ..Reconnect::default()
        };
        let stream = FfmpegStream::new(&url, size, fps, afps, reconnect, live && !is_file);
        if is_file && live {
            Box::new(Paced::new(stream, speed))
        } else {
            Box::new(stream)
        }
    });
    Ok(Opened {
        meta,
        make,
        sensors,
    })
}

fn sensor_source(s: &str) -> anyhow::Result<Box<dyn SensorSource>> {
    let start_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .ok()
        .map(|d| d.as_secs_f64());
    Ok(if let Some(addr) = s.strip_prefix("udp://") {
        Box::new(UdpLines::bind(addr, start_unix_s).map_err(anyhow::Error::msg)?)
    } else if let Some(addr) = s.strip_prefix("tcp://") {
        Box::new(TcpLines::bind(addr, start_unix_s).map_err(anyhow::Error::msg)?)
    } else if s.contains("://") {
        bail!("--sensors {s}: give a file, udp://ADDR:PORT or tcp://ADDR:PORT");
    } else {
        Box::new(FollowedFile::new(PathBuf::from(s), start_unix_s))
    })
}

/// A source that could not be opened: its one item is the error.
struct Failed(Option<SourceError>);

impl LiveSource for Failed {
    fn describe(&self) -> String {
        "a source that failed to open".into()
    }
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        self.0.take().map(Err)
    }
    fn is_live(&self) -> bool {
        false
    }
}

/// The simulator rendering a preset, frame by frame (as fast as it renders; [`Paced`] plays
/// it in real time).
pub struct SimFrames {
    sim: gallop_sim::Simulation,
    preset: String,
    next: usize,
    analysis_fps: f64,
}

impl SimFrames {
    /// The analysed frames of `sim` (made from `preset`) at `analysis_fps`.
    pub fn new(sim: gallop_sim::Simulation, preset: &str, analysis_fps: f64) -> Self {
        SimFrames {
            sim,
            preset: preset.to_string(),
            next: 0,
            analysis_fps,
        }
    }
}

impl LiveSource for SimFrames {
    fn describe(&self) -> String {
        format!("sim:{}", self.preset)
    }
    fn next_frame(&mut self) -> Option<Result<Frame, SourceError>> {
        let fps = self.sim.scene().fps;
        while self.next < self.sim.frame_count() && !analysed(self.next, fps, self.analysis_fps) {
            self.next += 1;
        }
        let i = self.next;
        if i >= self.sim.frame_count() {
            return None;
        }
        self.next += 1;
        let mut rgb = image::RgbImage::new(0, 0);
        self.sim.render(i, &mut rgb, None);
        Some(Ok(Frame::new(i, self.sim.stamp_s(i), Pixels::Rgb8(rgb))))
    }
    fn is_live(&self) -> bool {
        false
    }
}

fn open_sim(args: &Args, preset: &str) -> anyhow::Result<Opened> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds = {} must be a number > 0", args.seconds);
    }
    let mut scene = gallop_sim::Scene::preset(preset, args.seed)
        .with_context(|| format!("source sim:{preset}"))?;
    scene.frames = (args.seconds * scene.fps).round().max(1.0) as usize;
    let sim = gallop_sim::Simulation::new(&scene)?;
    let meta = sim.meta();
    let sensors = match &args.sensors {
        Some(s) => sensor_source(s)?,
        None => Box::new(StoredLog::new(sim.sensor_rows(), &format!("sim:{preset}"))),
    };
    let (fast, speed, preset) = (args.fast, args.speed, preset.to_string());
    let make: Box<dyn FnOnce(f64) -> Box<dyn LiveSource>> = Box::new(move |afps| {
        let frames = SimFrames::new(sim, &preset, afps);
        if fast {
            Box::new(frames)
        } else {
            Box::new(Paced::new(frames, speed))
        }
    });
    Ok(Opened {
        meta,
        make,
        sensors,
    })
}
