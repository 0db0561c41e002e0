//! `gallop measure`: from taps on frame 0 to amplitude, frequency and spacing.

use super::common::{frame_bar, parse_point, PipelineArgs};
use super::out_dir::{OutDir, Replace, Request};
use anyhow::{bail, Context};
use gallop_capture::Capture;
use gallop_pipeline::{measure_capture_timed, FrameSink, RunConfig, RunTiming, Taps};
use gallop_pipeline::{report_of, OverlaySink};
use gallop_report::report::{AlarmThresholds, Report};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `gallop measure`.
#[derive(Debug, clap::Args, Serialize)]
pub struct Args {
    /// The capture folder (capture.json, sensors.csv, frames/ or video.mp4).
    pub capture: PathBuf,
    /// A tap on a conductor on frame 0, `u,v` in pixels; one per conductor, in order.
    // Hyphen values allowed: `--click -5,-5` is a (bad) tap to be refused by stage 1 naming
    // it, not an unknown flag `-5`.
    #[arg(
        long = "click",
        value_name = "U,V",
        value_parser = parse_point,
        required = true,
        allow_hyphen_values = true
    )]
    pub clicks: Vec<[f64; 2]>,
    /// A tap on something that is not a conductor (corrects a wrong pick), `u,v`.
    #[arg(
        long = "negative",
        value_name = "U,V",
        value_parser = parse_point,
        allow_hyphen_values = true
    )]
    pub negatives: Vec<[f64; 2]>,
    /// Where to write report.json, displacement.csv, the plots and overlays.
    #[arg(long, default_value = "gallop-out")]
    pub out: PathBuf,
    /// Replace an earlier gallop output in --out (only a folder gallop wrote, holding its
    /// `.gallop-output` marker and nothing else: any other non-empty folder is refused).
    #[arg(long)]
    pub force: bool,
    /// OpenCV calibration file (YAML/XML with camera_matrix, distortion_coefficients) to use
    /// instead of capture.json's camera.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Write an overlay of every N-th analysed frame (0: none).
    #[arg(long, default_value_t = 5)]
    pub overlay_every: usize,
    /// Alarm when a conductor's amplitude exceeds this, metres.
    #[arg(long)]
    pub alarm_amplitude_m: Option<f64>,
    /// Alarm when a pair's minimum spacing falls below this clearance, metres.
    #[arg(long)]
    pub alarm_spacing_m: Option<f64>,
    /// Stages 1-4.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// Opens a capture, applying an OpenCV calibration file if given.
pub fn open_capture(dir: &Path, calibration: Option<&Path>) -> anyhow::Result<Capture> {
    let mut capture = Capture::open(dir)?;
    if let Some(path) = calibration {
        let cal = gallop_camera::calibration::read_opencv(path)?;
        let mut k = cal.intrinsics;
        let (w, h) = (capture.meta.camera.width, capture.meta.camera.height);
        if cal.has_image_size && (k.width, k.height) != (w, h) {
            bail!(
                "{}: calibrated for {}x{} images but the capture is {w}x{h}",
                path.display(),
                k.width,
                k.height
            );
        }
        k.width = w;
        k.height = h;
        k.validate()
            .with_context(|| format!("{}", path.display()))?;
        capture.meta.camera = k;
    }
    Ok(capture)
}

/// Where a `gallop measure` spent its time, seconds.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct MeasureTiming {
    /// The run: decoding, tracking, sinks, stage 4.
    pub run: RunTiming,
    /// Overlay files written.
    pub overlays: usize,
    /// Encoding and writing them, on the overlay thread (overlaps the run).
    pub overlay_write_s: f64,
    /// Waiting for the overlay thread's last files after the run.
    pub overlay_wait_s: f64,
    /// `report.json`, `displacement.csv` and the plots.
    pub report_s: f64,
    /// The whole command, from opening the capture to the last file.
    pub wall_s: f64,
}

/// Runs a measurement into `--out` (written beside it, renamed into place at the end), with
/// the run settings passed through `tweak` (the benchmark's one-thread row); returns the
/// report and the time each part took.
pub fn measure_to_dir_timed(
    args: &Args,
    tweak: impl FnOnce(&mut RunConfig),
) -> anyhow::Result<(Report, MeasureTiming)> {
    let out = OutDir::create(&Request {
        option: "--out",
        path: &args.out,
        kind: "measure",
        replace: Replace::force(args.force),
        keep_clear_of: vec![("the capture folder", &args.capture)],
    })?;
    let measured = measure_into(args, out.path(), tweak)?;
    out.commit()?;
    Ok(measured)
}

/// Runs a measurement and writes its files into `dir` (the temporary folder of `--out`;
/// `args.out` is what the report's settings name).
pub fn measure_into(
    args: &Args,
    dir: &Path,
    tweak: impl FnOnce(&mut RunConfig),
) -> anyhow::Result<(Report, MeasureTiming)> {
    let start = Instant::now();
    for (name, v) in [
        ("--alarm-amplitude-m", args.alarm_amplitude_m),
        ("--alarm-spacing-m", args.alarm_spacing_m),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                bail!("{name} = {v} must be a number > 0");
            }
        }
    }
    let capture = open_capture(&args.capture, args.calibration.as_deref())?;
    let mut config = args
        .pipeline
        .run_config(args.clicks.len(), capture.meta.span_azimuth_deg)?;
    tweak(&mut config);
    let factory = args.pipeline.factory()?;
    let taps = Taps {
        clicks_px: args.clicks.clone(),
        negatives_px: args.negatives.clone(),
    };
    let mut overlay = if args.overlay_every > 0 {
        Some(OverlaySink::new(&dir.join("overlay"), args.overlay_every)?)
    } else {
        None
    };
    let mut sinks: Vec<&mut dyn FrameSink> = Vec::new();
    if let Some(o) = overlay.as_mut() {
        sinks.push(o);
    }
    let bar = frame_bar(None, "measure");
    let outcome =
        measure_capture_timed(&capture, factory, taps, config, &mut sinks, &mut |i, n| {
            if let Some(n) = n {
                bar.set_length(n as u64);
            }
            bar.set_position(i as u64);
        });
    bar.finish_and_clear();
    let (outcome, run) = outcome?;
    let mut timing = MeasureTiming {
        run,
        ..MeasureTiming::default()
    };
    if let Some(o) = overlay.as_mut() {
        let t = Instant::now();
        let stats = o.finish()?;
        timing.overlay_wait_s = t.elapsed().as_secs_f64();
        timing.overlays = stats.written;
        timing.overlay_write_s = stats.write_s;
    }
    let thresholds = AlarmThresholds {
        amplitude_m: args.alarm_amplitude_m,
        min_spacing_m: args.alarm_spacing_m,
    };
    let settings = serde_json::to_value(args)?;
    let report = report_of(&outcome, &args.capture, settings, &thresholds);
    let t = Instant::now();
    report.write_all(dir)?;
    timing.report_s = t.elapsed().as_secs_f64();
    timing.wall_s = start.elapsed().as_secs_f64();
    Ok((report, timing))
}

/// Prints the headline figures of a report.
pub fn print_summary(r: &Report) {
    let opt = |v: Option<f64>, unit: &str, digits: usize| match v {
        Some(v) => format!("{v:.digits$} {unit}"),
        None => "not measurable".into(),
    };
    let ci = |v: Option<[f64; 2]>, digits: usize| match v {
        Some([a, b]) => format!(" [95 %: {a:.digits$}, {b:.digits$}]"),
        None => String::new(),
    };
    outln!(
        "segmenter {}, mapping {}, {} conductor(s)",
        r.segmenter,
        r.mapping,
        r.conductors.len()
    );
    for c in &r.conductors {
        outln!(
            "conductor {}: amplitude {}{}, frequency {}{}, tracked {}/{} frames",
            c.conductor,
            opt(c.amplitude_m, "m", 3),
            ci(c.amplitude_ci95_m, 3),
            opt(c.frequency_hz, "Hz", 4),
            ci(c.frequency_ci95_hz, 4),
            c.track.tracked,
            c.track.frames
        );
        for m in &c.not_measurable {
            outln!("  {} not measurable ({}): {}", m.quantity, m.code, m.reason);
        }
    }
    for p in &r.pairs {
        outln!(
            "pair {}-{}: minimum spacing {}{}{}",
            p.conductors[0],
            p.conductors[1],
            opt(p.min_spacing_m, "m", 3),
            ci(p.min_spacing_ci95_m, 3),
            p.min_spacing_time_s
                .map(|t| format!(" at t = {t:.2} s"))
                .unwrap_or_default()
        );
        for m in &p.not_measurable {
            outln!("  {} not measurable ({}): {}", m.quantity, m.code, m.reason);
        }
    }
    for a in &r.alarms {
        outln!("ALARM: {}", a.message);
    }
    for w in &r.warnings {
        outln!("warning: {w}");
    }
}

/// Runs `gallop measure`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (report, _) = measure_to_dir_timed(&args, |_| {})?;
    print_summary(&report);
    outln!("wrote {}", args.out.join("report.json").display());
    Ok(())
}
