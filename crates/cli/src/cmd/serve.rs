//! `gallop serve`: the operator's web terminal (the server is `gallop_serve`; this gives it
//! `gallop measure`'s and `gallop import`'s own code as its engine).
//!
//! A run or a tap preview from the terminal becomes the argument vector of `gallop measure`
//! (parsed in-process by the same clap definition, never by a shell), so its defaults, its
//! checks, the site profile's rules and the files it writes are the command's own.

use super::telemetry_args::TelemetryArgs;
use super::{import, measure, monitor, site};
use anyhow::Context;
use clap::{Args as _, FromArgMatches};
use gallop_capture::{CaptureMeta, Frame};
use gallop_monitor::MonitorSink;
use gallop_pipeline::{FrameSink, RunConfig, Taps};
use gallop_report::report::Report;
use gallop_segment::SegmenterFactory;
use gallop_serve::{Job, LiveSettings, LiveSourceInfo, Source, UploadForm};
use std::ffi::OsString;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Arguments of `gallop serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Address to listen on (anything but loopback needs --token).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// The access token every request must carry (12-128 of A-Z a-z 0-9 - _ . ~); the
    /// server prints the URL carrying it, and a QR code of it. Also read from
    /// GALLOP_TOKEN, which keeps it out of the process list.
    #[arg(long, env = "GALLOP_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// The folder of capture folders; uploads are imported into it and runs kept under its
    /// `.gallop-runs/`.
    #[arg(long, default_value = ".")]
    pub data: PathBuf,
    /// The largest upload accepted, MB.
    #[arg(long, default_value_t = 4096)]
    pub max_upload_mb: u64,
    /// TLS certificate (PEM) for https.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// A live source the terminal may monitor, as `gallop monitor` takes it: the box's
    /// camera (`rtsp://...`, `http://...`, `/dev/video0`), or `sim:PRESET` (the simulator in
    /// real time, for training and demonstrations). May be given several times.
    #[arg(long, value_name = "SOURCE")]
    pub live: Vec<String>,
    /// The sensor readings of the camera sources (`gallop monitor --sensors`: a sensors.csv
    /// being written, `udp://ADDR:PORT` or `tcp://ADDR:PORT`).
    #[arg(long, value_name = "SOURCE")]
    pub live_sensors: Option<String>,
    /// The camera's capture.json (`gallop monitor --camera`: frame rate, intrinsics, span
    /// azimuth).
    #[arg(long, value_name = "CAPTURE_JSON")]
    pub live_camera: Option<PathBuf>,
    /// Where live runs publish their estimates and alarms (as `gallop monitor`).
    #[command(flatten)]
    pub telemetry: TelemetryArgs,
}

/// Runs `gallop serve` until it is stopped.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = gallop_serve::Config {
        bind: args.bind,
        token: args.token,
        data: args.data,
        max_upload_bytes: args.max_upload_mb.saturating_mul(1 << 20),
        tls: args.tls_cert.zip(args.tls_key),
    };
    let engine = Engine::new(
        args.live,
        args.live_sensors,
        args.live_camera,
        args.telemetry,
    )?;
    gallop_serve::serve(config, Arc::new(engine))
}

/// `gallop measure`, `gallop monitor` and `gallop import`, for the terminal.
pub struct Engine {
    /// The live sources offered.
    live: Vec<Live>,
    /// Where live runs publish.
    telemetry: TelemetryArgs,
    /// A live run holds the box's telemetry (one MQTT client id, one on-disk queue, one
    /// NDJSON file per device): a second concurrent one is refused rather than interleaved.
    publishing: std::sync::atomic::AtomicBool,
}

/// Releases the telemetry when a live run ends, however it ends.
struct Publishing<'a>(&'a std::sync::atomic::AtomicBool);

impl Drop for Publishing<'_> {
    fn drop(&mut self) {
        self.0.store(false, std::sync::atomic::Ordering::SeqCst);
    }
}

/// A live source: its name in the API and what `gallop monitor` is given.
struct Live {
    name: String,
    kind: &'static str,
    source: String,
    sensors: Option<String>,
    camera: Option<PathBuf>,
}

impl Engine {
    /// The engine of a server offering `live` sources (none: captures only).
    pub fn new(
        live: Vec<String>,
        sensors: Option<String>,
        camera: Option<PathBuf>,
        telemetry: TelemetryArgs,
    ) -> anyhow::Result<Self> {
        let cameras = live.iter().filter(|s| !s.starts_with("sim:")).count();
        let mut out: Vec<Live> = Vec::new();
        for (k, source) in live.into_iter().enumerate() {
            let l = if let Some(preset) = source.strip_prefix("sim:") {
                gallop_sim::Scene::preset(preset, 1).with_context(|| format!("--live {source}"))?;
                Live {
                    name: source.clone(),
                    kind: "simulator",
                    source,
                    sensors: None,
                    camera: None,
                }
            } else {
                if camera.is_none() || sensors.is_none() {
                    anyhow::bail!(
                        "--live {}: a camera source needs --live-camera CAPTURE_JSON and --live-sensors SOURCE (as gallop monitor's --camera and --sensors)",
                        redact(&source)
                    );
                }
                Live {
                    name: if cameras == 1 {
                        "camera".into()
                    } else {
                        format!("camera-{}", k + 1)
                    },
                    kind: "camera",
                    source,
                    sensors: sensors.clone(),
                    camera: camera.clone(),
                }
            };
            if out.iter().any(|o| o.name == l.name) {
                anyhow::bail!("--live {}: given twice", l.name);
            }
            out.push(l);
        }
        Ok(Engine {
            live: out,
            telemetry,
            publishing: std::sync::atomic::AtomicBool::new(false),
        })
    }

    /// The camera of live source `name` and its next `n` analysed frames, opened as
    /// `gallop monitor` would open it for `job`.
    fn live_frames(
        &self,
        name: &str,
        job: &Job,
        n: usize,
    ) -> anyhow::Result<(CaptureMeta, Vec<Frame>)> {
        let l = self.live(name)?;
        // Frames are taken before the operator has tapped, and do not depend on the taps;
        // monitor's parser wants one (a run's job is checked to have them).
        let mut job = job.clone();
        if job.taps.is_empty() {
            job.taps.push([0.0, 0.0]);
        }
        let (args, m) = monitor_args(&monitor_argv(&job, l, &LiveSettings::default(), None))?;
        monitor::first_frames(args, &m, n, SNAPSHOT_WAIT)
    }

    fn live(&self, name: &str) -> anyhow::Result<&Live> {
        self.live
            .iter()
            .find(|l| l.name == name)
            .ok_or_else(|| anyhow::anyhow!("no live source {name:?}"))
    }
}

/// How long a live source may take to give a frame before the terminal says it gave none.
const SNAPSHOT_WAIT: std::time::Duration = std::time::Duration::from_secs(15);

use gallop_serve::redact;

/// `gallop measure`'s arguments for `job` on `capture`, writing into `out`.
fn measure_argv(job: &Job, capture: &Path, out: &Path) -> Vec<OsString> {
    let mut a: Vec<OsString> = vec![capture.into(), "--out".into(), out.into()];
    a.extend(job_argv(job));
    a
}

/// `gallop monitor`'s arguments for `job` on live source `l`, writing into `out` if given.
fn monitor_argv(job: &Job, l: &Live, settings: &LiveSettings, out: Option<&Path>) -> Vec<OsString> {
    let mut a: Vec<OsString> = vec![l.source.clone().into()];
    let mut flag = |name: &str, value: OsString| {
        a.push(format!("--{name}").into());
        a.push(value);
    };
    if let Some(s) = &l.sensors {
        flag("sensors", s.into());
    }
    if let Some(c) = &l.camera {
        flag("camera", c.into());
    }
    if let Some(o) = out {
        flag("out", o.into());
    }
    for (name, v) in [
        ("every-s", settings.every_s),
        ("window-s", settings.window_s),
        ("seconds", settings.seconds),
        ("speed", settings.speed),
    ] {
        if let Some(v) = v {
            flag(name, v.to_string().into());
        }
    }
    a.extend(job_argv(job));
    a
}

/// The taps, names and settings of `job` as the flags `gallop measure` and `gallop monitor`
/// share.
fn job_argv(job: &Job) -> Vec<OsString> {
    let mut a: Vec<OsString> = Vec::new();
    let mut flag = |name: &str, value: String| {
        a.push(format!("--{name}").into());
        a.push(value.into());
    };
    for t in &job.taps {
        flag("click", format!("{},{}", t[0], t[1]));
    }
    for t in &job.negatives {
        flag("negative", format!("{},{}", t[0], t[1]));
    }
    if !job.names.is_empty() {
        flag("names", job.names.join(","));
    }
    if let Some(g) = job.ground_wire {
        flag("ground-wire", g.to_string());
    }
    let s = &job.settings;
    let opt = |v: Option<f64>| v.map(|v| v.to_string());
    for (name, value) in [
        ("analysis-fps", opt(s.analysis_fps)),
        ("mapping", s.mapping.clone()),
        ("memory", s.memory.map(|m| m.to_string())),
        ("arrangement", s.arrangement.clone()),
        ("phase-spacing-m", opt(s.phase_spacing_m)),
        ("laser-conductor", s.laser_conductor.map(|l| l.to_string())),
        ("alarm-amplitude-m", opt(s.alarm_amplitude_m)),
        ("alarm-spacing-m", opt(s.alarm_spacing_m)),
        ("calibration", s.calibration.clone()),
        ("site-profile", s.site_profile.clone()),
    ] {
        if let Some(v) = value {
            flag(name, v);
        }
    }
    if !s.plane_offsets_m.is_empty() {
        let v: Vec<String> = s.plane_offsets_m.iter().map(f64::to_string).collect();
        flag("plane-offsets-m", v.join(","));
    }
    a
}

/// Parses `argv` as `gallop monitor` does (the site profile is applied by the monitor, with
/// these matches).
fn monitor_args(argv: &[OsString]) -> anyhow::Result<(monitor::Args, clap::ArgMatches)> {
    let cmd = monitor::Args::augment_args(clap::Command::new("monitor").no_binary_name(true));
    let m = cmd.try_get_matches_from(argv)?;
    let args = monitor::Args::from_arg_matches(&m)?;
    Ok((args, m))
}

/// Parses `argv` as `gallop measure` does, the site profile applied where no flag was given.
fn measure_args(job: &Job, capture: &Path, out: &Path) -> anyhow::Result<measure::Args> {
    let argv = measure_argv(job, capture, out);
    let cmd = measure::Args::augment_args(clap::Command::new("measure").no_binary_name(true));
    let m = cmd.try_get_matches_from(&argv)?;
    let mut args = measure::Args::from_arg_matches(&m)?;
    if let Some(profile) = site::load(args.job.site_profile.as_deref())? {
        site::apply_site(&mut args.job, &profile, &m)?;
    }
    Ok(args)
}

impl gallop_serve::Engine for Engine {
    fn setup(
        &self,
        job: &Job,
        capture: &Path,
        meta: &CaptureMeta,
    ) -> anyhow::Result<(RunConfig, Box<dyn SegmenterFactory>, Taps)> {
        let args = measure_args(job, capture, Path::new("preview"))?;
        args.job.setup(meta)
    }

    fn measure(
        &self,
        job: &Job,
        capture: &Path,
        out: &Path,
        sink: &mut dyn FrameSink,
        progress: &mut dyn FnMut(usize, Option<usize>),
    ) -> anyhow::Result<Report> {
        let args = measure_args(job, capture, out)?;
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let (report, _) =
            measure::measure_into_with(&args, out, |_| {}, Some(sink), Some(progress))?;
        Ok(report)
    }

    fn import(&self, form: &UploadForm, upload_dir: &Path, out: &Path) -> anyhow::Result<()> {
        let file = |name: &str| upload_dir.join(name);
        let mut a: Vec<OsString> = vec!["--video".into(), file("video").into()];
        let mut flag = |name: &str, value: OsString| {
            a.push(format!("--{name}").into());
            a.push(value);
        };
        flag("out", out.into());
        if form.has_sensors {
            flag("sensors", file("sensors").into());
        }
        if form.has_calibration {
            flag("calibration", file("calibration").into());
        }
        if form.has_site_profile {
            flag("site-profile", file("site_profile").into());
        }
        if let Some(c) = &form.columns {
            flag("columns", c.into());
        }
        for (name, v) in [
            ("sensor-offset-s", form.sensor_offset_s),
            ("range-m", form.range_m),
            ("pitch-deg", form.pitch_deg),
            ("yaw-deg", form.yaw_deg),
            ("focal-mm", form.focal_mm),
            ("pixel-um", form.pixel_um),
        ] {
            if let Some(v) = v {
                flag(name, v.to_string().into());
            }
        }
        let cmd = import::Args::augment_args(clap::Command::new("import").no_binary_name(true));
        let m = cmd.try_get_matches_from(&a)?;
        let args = import::Args::from_arg_matches(&m)?;
        import::import_to_dir(&args)?;
        Ok(())
    }

    fn detect(&self, capture: &Path) -> anyhow::Result<serde_json::Value> {
        let capture = gallop_capture::Capture::open(capture)?;
        let found = super::detect::detect_capture(
            &capture,
            gallop_detect::DEFAULT_MOTION_FRAMES,
            gallop_pipeline::DEFAULT_ANALYSIS_FPS,
        )?;
        Ok(serde_json::to_value(&found.detections.conductors)?)
    }

    fn live_sources(&self) -> Vec<LiveSourceInfo> {
        self.live
            .iter()
            .map(|l| LiveSourceInfo {
                name: l.name.clone(),
                kind: l.kind.into(),
                label: match l.kind {
                    "simulator" => format!("simulator, preset {}", &l.source[4..]),
                    _ => format!("camera {}", redact(&l.source)),
                },
            })
            .collect()
    }

    fn live_snapshot(&self, name: &str, job: &Job) -> anyhow::Result<(CaptureMeta, Frame)> {
        let (meta, mut frames) = self.live_frames(name, job, 1)?;
        Ok((meta, frames.swap_remove(0)))
    }

    fn live_detect(
        &self,
        name: &str,
        job: &Job,
    ) -> anyhow::Result<(CaptureMeta, Frame, serde_json::Value)> {
        // The first frame and a second of motion after it, as `gallop detect` reads a capture.
        let n = 1 + gallop_detect::DEFAULT_MOTION_FRAMES;
        let (meta, mut frames) = self.live_frames(name, job, n)?;
        let found =
            super::detect::detect_frames(&frames).with_context(|| format!("live source {name}"))?;
        let value = serde_json::to_value(&found.conductors)?;
        Ok((meta, frames.swap_remove(0), value))
    }

    fn monitor(
        &self,
        job: &Job,
        name: &str,
        settings: &LiveSettings,
        out: &Path,
        sink: &mut dyn MonitorSink,
        stop: &dyn Fn() -> bool,
    ) -> anyhow::Result<Option<Report>> {
        let l = self.live(name)?;
        let (mut args, m) = monitor_args(&monitor_argv(job, l, settings, Some(out)))?;
        let _held = if self.telemetry.mqtt.is_some() || self.telemetry.ndjson.is_some() {
            if self
                .publishing
                .swap(true, std::sync::atomic::Ordering::SeqCst)
            {
                anyhow::bail!(
                    "another live run is publishing this box's telemetry (one MQTT client and queue per device): stop it first"
                );
            }
            Some(Publishing(&self.publishing))
        } else {
            None
        };
        args.telemetry = self.telemetry.clone();
        let drive = monitor::Drive {
            extra: Some(sink),
            quiet: true,
            stop,
            matches: Some(&m),
        };
        let (summary, _) = monitor::monitor_with(args, drive)?;
        Ok(summary.last.map(|e| e.report))
    }

    fn command_line(&self, job: &Job, source: &Source) -> Vec<String> {
        let (cmd, argv) = match source {
            Source::Capture(capture) => ("measure", measure_argv(job, capture, Path::new("OUT"))),
            Source::Live { name, settings } => match self.live(name) {
                Ok(l) => (
                    "monitor",
                    monitor_argv(job, l, settings, Some(Path::new("OUT"))),
                ),
                Err(_) => ("monitor", Vec::new()),
            },
        };
        let mut v = vec!["gallop".to_string(), cmd.to_string()];
        v.extend(argv.into_iter().map(|a| redact(&a.to_string_lossy())));
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_serve::Engine as _;

    /// `gallop serve`'s telemetry defaults (nothing published).
    fn no_telemetry() -> TelemetryArgs {
        let cmd = Args::augment_args(clap::Command::new("serve").no_binary_name(true));
        let m = cmd.try_get_matches_from(Vec::<String>::new()).unwrap();
        Args::from_arg_matches(&m).unwrap().telemetry
    }

    #[test]
    fn a_live_job_becomes_monitors_own_arguments_and_hides_credentials() {
        let live = vec![
            "sim:lianyungang".to_string(),
            "rtsp://op:secret@10.0.0.9/s1".to_string(),
        ];
        let cam = PathBuf::from("cam.json");
        let engine = Engine::new(
            live,
            Some("udp://0.0.0.0:9000".into()),
            Some(cam),
            no_telemetry(),
        )
        .unwrap();
        let names: Vec<String> = engine.live_sources().into_iter().map(|s| s.name).collect();
        assert_eq!(names, ["sim:lianyungang", "camera"]);
        assert!(engine
            .live_sources()
            .iter()
            .all(|s| !s.label.contains("secret")));
        let job = Job {
            taps: vec![[514.0, 82.0]],
            ..Job::default()
        };
        let settings = LiveSettings {
            every_s: Some(1.0),
            window_s: Some(8.0),
            ..LiveSettings::default()
        };
        let l = engine.live("camera").unwrap();
        let (args, _) =
            monitor_args(&monitor_argv(&job, l, &settings, Some(Path::new("o")))).unwrap();
        assert_eq!(args.source, "rtsp://op:secret@10.0.0.9/s1");
        assert_eq!(args.sensors.as_deref(), Some("udp://0.0.0.0:9000"));
        assert_eq!((args.every_s, args.window_s), (1.0, 8.0));
        assert_eq!(args.job.clicks, vec![[514.0, 82.0]]);
        let line = engine.command_line(
            &job,
            &Source::Live {
                name: "camera",
                settings: &settings,
            },
        );
        assert_eq!(&line[..3], &["gallop", "monitor", "rtsp://***@10.0.0.9/s1"]);
        assert!(!line.join(" ").contains("secret"));
        // A camera needs its sensors and intrinsics; a preset must exist.
        let e = Engine::new(vec!["rtsp://h/s".into()], None, None, no_telemetry())
            .err()
            .unwrap();
        assert!(e.to_string().contains("--live-camera"), "{e}");
        assert!(Engine::new(vec!["sim:nope".into()], None, None, no_telemetry()).is_err());
    }

    #[test]
    fn a_job_becomes_measures_own_arguments() {
        let mut job = Job {
            taps: vec![[514.0, 82.0], [513.5, 356.0]],
            names: vec!["L1".into(), "L 2".into()],
            ..Job::default()
        };
        job.settings.laser_conductor = Some(1);
        job.settings.plane_offsets_m = vec![-1.5, 0.0];
        let args = measure_args(&job, Path::new("cap"), Path::new("o")).unwrap();
        assert_eq!(args.job.clicks, vec![[514.0, 82.0], [513.5, 356.0]]);
        assert_eq!(args.job.names, vec!["L1".to_string(), "L 2".to_string()]);
        assert_eq!(args.job.pipeline.laser_conductor, 1);
        assert_eq!(args.job.pipeline.plane_offsets_m, vec![-1.5, 0.0]);
        // Everything else is measure's own default.
        assert_eq!(args.job.pipeline.memory, 6);
        assert_eq!(args.overlay_every, 5);
        let engine = Engine::new(Vec::new(), None, None, no_telemetry()).unwrap();
        let line = engine.command_line(&job, &Source::Capture(Path::new("cap")));
        assert_eq!(&line[..4], &["gallop", "measure", "cap", "--out"]);
        assert!(line.windows(2).any(|w| w == ["--names", "L1,L 2"]));
    }
}
