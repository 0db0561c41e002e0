//! `gallop serve`: the operator's web terminal (the server is `gallop_serve`; this gives it
//! `gallop measure`'s and `gallop import`'s own code as its engine).
//!
//! A run or a tap preview from the terminal becomes the argument vector of `gallop measure`
//! (parsed in-process by the same clap definition, never by a shell), so its defaults, its
//! checks, the site profile's rules and the files it writes are the command's own.

use super::{import, measure, site};
use anyhow::Context;
use clap::{Args as _, FromArgMatches};
use gallop_capture::CaptureMeta;
use gallop_pipeline::{FrameSink, RunConfig, Taps};
use gallop_report::report::Report;
use gallop_segment::SegmenterFactory;
use gallop_serve::{Job, UploadForm};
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
    gallop_serve::serve(config, Arc::new(Engine))
}

/// `gallop measure` and `gallop import`, for the terminal.
pub struct Engine;

/// `gallop measure`'s arguments for `job` on `capture`, writing into `out`.
fn measure_argv(job: &Job, capture: &Path, out: &Path) -> Vec<OsString> {
    let mut a: Vec<OsString> = vec![capture.into(), "--out".into(), out.into()];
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

    fn command_line(&self, job: &Job, capture: &Path) -> Vec<String> {
        let mut v = vec!["gallop".to_string(), "measure".to_string()];
        v.extend(
            measure_argv(job, capture, Path::new("OUT"))
                .into_iter()
                .map(|a| a.to_string_lossy().into_owned()),
        );
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_serve::Engine as _;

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
        let line = Engine.command_line(&job, Path::new("cap"));
        assert_eq!(&line[..4], &["gallop", "measure", "cap", "--out"]);
        assert!(line.windows(2).any(|w| w == ["--names", "L1,L 2"]));
    }
}
