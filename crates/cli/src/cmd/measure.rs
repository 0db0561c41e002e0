//! `gallop measure`: from taps on frame 0 to amplitude, frequency and spacing.

use super::common::{frame_bar, JobArgs};
use super::out_dir::{OutDir, Replace, Request};

use anyhow::Context;
use gallop_capture::{Capture, FrameRange};
use gallop_pipeline::{measure_capture_timed, FrameSink, RunConfig, RunTiming};
use gallop_pipeline::{report_of, FirstFrameSink, OverlaySink};
use gallop_report::html::{write_html, Frame0, HtmlInputs};
use gallop_report::report::Report;
use gallop_signal::{Quality, Status};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `gallop measure`.
#[derive(Debug, clap::Args, Serialize)]
pub struct Args {
    /// The capture folder (capture.json, sensors.csv, frames/ or video.mp4).
    pub capture: PathBuf,
    /// Where to write report.json, report.html, displacement.csv, the plots and overlays.
    #[arg(long, default_value = "gallop-out")]
    pub out: PathBuf,
    /// Replace an earlier gallop output in --out (only a folder gallop wrote, holding its
    /// `.gallop-output` marker and nothing else: any other non-empty folder is refused).
    #[arg(long)]
    pub force: bool,
    /// Do not write report.html (the one-page report: summary, annotated frame 0, charts,
    /// alarms, warnings, settings), written beside report.json by default.
    #[arg(long)]
    pub no_html: bool,
    /// Write an overlay of every N-th analysed frame (0: none).
    #[arg(long, default_value_t = 5)]
    pub overlay_every: usize,
    /// Also write the summary (names, values, intervals, quality, alarms) as JSON to FILE
    /// (`-`: stdout, and the human summary goes to stderr).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// The time range measured.
    #[command(flatten)]
    #[serde(flatten)]
    pub range: RangeArgs,
    /// The taps and how to measure them (shared with `gallop monitor`).
    #[command(flatten)]
    #[serde(flatten)]
    pub job: JobArgs,
}

/// `--from-s A --to-s B`: a time range of the capture.
#[derive(Debug, Clone, Default, clap::Args, Serialize)]
pub struct RangeArgs {
    /// Measure from the first frame at or after this time, seconds from the capture's first
    /// frame (default: its start). That frame is frame 0 of the range: the taps (--click) are
    /// on it; `gallop import ... --frame-at-s A` writes it as frameN.png to tap on.
    #[arg(long, value_name = "A", allow_hyphen_values = true)]
    pub from_s: Option<f64>,
    /// Measure up to (not including) the first frame at or after this time, seconds from the
    /// capture's first frame (default: its end). The sensor readings used are those of the
    /// range.
    #[arg(long, value_name = "B", allow_hyphen_values = true)]
    pub to_s: Option<f64>,
}

impl RangeArgs {
    /// The range asked for, checked; `None` for the whole capture.
    pub fn range(&self) -> anyhow::Result<Option<FrameRange>> {
        if self.from_s.is_none() && self.to_s.is_none() {
            return Ok(None);
        }
        let from_s = self.from_s.unwrap_or(0.0);
        let to_s = self.to_s.unwrap_or(f64::INFINITY);
        FrameRange::new(from_s, to_s)
            .map(Some)
            .map_err(|m| anyhow::anyhow!("--from-s {from_s} --to-s {to_s}: {m}"))
    }
}

/// Opens a capture, applying an OpenCV calibration file if given.
pub fn open_capture(dir: &Path, calibration: Option<&Path>) -> anyhow::Result<Capture> {
    let mut capture = Capture::open(dir)?;
    if let Some(path) = calibration {
        super::common::apply_calibration(&mut capture.meta, path)?;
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
    /// Rendering and writing `report.html` (0 with `--no-html`).
    #[serde(default)]
    pub html_s: f64,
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
    measure_into_with(args, dir, tweak, None, None)
}

/// [`measure_into`] with one more frame sink (the web terminal's live view) and the progress
/// reported to `progress` instead of a progress bar.
pub fn measure_into_with(
    args: &Args,
    dir: &Path,
    tweak: impl FnOnce(&mut RunConfig),
    extra: Option<&mut dyn FrameSink>,
    mut progress: Option<&mut dyn FnMut(usize, Option<usize>)>,
) -> anyhow::Result<(Report, MeasureTiming)> {
    let start = Instant::now();
    let mut capture = open_capture(&args.capture, args.job.calibration.as_deref())?;
    if let Some(range) = args.range.range()? {
        capture = capture.range(range).context("--from-s/--to-s")?;
    }
    let profile = super::site::load(args.job.site_profile.as_deref())?;
    capture.meta.span_azimuth_deg =
        super::site::span_azimuth_deg(capture.meta.span_azimuth_deg, profile.as_ref());
    let job = if args.job.auto {
        let job = super::detect::auto_job(&args.job, &capture)?;
        if let Some(p) = &profile {
            super::site::check_taps(&job, p)?;
        }
        job
    } else {
        args.job.clone()
    };
    let (mut config, factory, taps) = job.setup(&capture.meta)?;
    tweak(&mut config);
    let mut overlay = if args.overlay_every > 0 {
        Some(OverlaySink::new(&dir.join("overlay"), args.overlay_every)?)
    } else {
        None
    };
    let mut first = FirstFrameSink::default();
    let mut sinks: Vec<&mut dyn FrameSink> = Vec::new();
    if let Some(o) = overlay.as_mut() {
        sinks.push(o);
    }
    if let Some(e) = extra {
        sinks.push(e);
    }
    if !args.no_html {
        sinks.push(&mut first);
    }
    let bar = frame_bar(None, "measure");
    if progress.is_some() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let outcome =
        measure_capture_timed(&capture, factory, taps, config, &mut sinks, &mut |i, n| {
            if let Some(p) = progress.as_mut() {
                p(i, n);
            }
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
    let thresholds = args.job.thresholds();
    let settings = serde_json::to_value(args)?;
    let report = report_of(&outcome, &args.capture, settings, &thresholds);
    let t = Instant::now();
    report.write_all(dir)?;
    timing.report_s = t.elapsed().as_secs_f64();
    if !args.no_html {
        let t = Instant::now();
        let frame0 = first.frame.as_ref().map(|rgb| Frame0 {
            rgb,
            centrelines_px: &first.centrelines_px,
        });
        let cam = &capture.meta.camera;
        write_html(
            &dir.join("report.html"),
            &HtmlInputs {
                report: &report,
                frame0,
                // The rangefinder is boresighted: its beam is the optical axis.
                laser_aim_px: Some([cam.cx, cam.cy]),
                thresholds: &thresholds,
            },
        )?;
        timing.html_s = t.elapsed().as_secs_f64();
    }
    timing.wall_s = start.elapsed().as_secs_f64();
    Ok((report, timing))
}

/// Writes the headline figures of a report: one line per conductor (name, status, where its
/// tap snapped, values), then each pair, the minimum over all pairs, alarms and warnings.
fn write_summary(out: &mut String, r: &Report) {
    use std::fmt::Write;
    let opt = |v: Option<f64>, unit: &str, digits: usize| match v {
        Some(v) => format!("{v:.digits$} {unit}"),
        None => "not measurable".into(),
    };
    let ci = |v: Option<[f64; 2]>, digits: usize| match v {
        Some([a, b]) => format!(" [95 %: {a:.digits$}, {b:.digits$}]"),
        None => String::new(),
    };
    let mark = |q: &Quality, value: &str| match q.of(value) {
        Status::Suspect => " (SUSPECT)",
        _ => "",
    };
    let _ = writeln!(
        out,
        "segmenter {}, mapping {}, {} conductor(s); overall {}",
        r.segmenter,
        r.mapping,
        r.conductors.len(),
        r.status
    );
    for c in &r.conductors {
        let q = &c.quality;
        let _ = writeln!(
            out,
            "{}{}: {}, tap {} snapped to ({:.1}, {:.1}); amplitude {}{}{}, frequency {}{}{}, tracked {}/{} frames",
            c.name,
            if c.ground_wire { " (ground wire)" } else { "" },
            q.status,
            c.tap,
            c.track.prompt_px[0],
            c.track.prompt_px[1],
            opt(c.amplitude_m, "m", 3),
            ci(c.amplitude_ci95_m, 3),
            mark(q, "amplitude_m"),
            opt(c.frequency_hz, "Hz", 5),
            ci(c.frequency_ci95_hz, 5),
            mark(q, "frequency_hz"),
            c.track.tracked,
            c.track.frames
        );
        write_reasons(out, q);
    }
    for p in &r.pairs {
        let _ = writeln!(
            out,
            "pair {}-{}{}: {}, minimum spacing {}{}{}{}",
            p.conductors[0],
            p.conductors[1],
            if p.adjacent { "" } else { " (not adjacent)" },
            p.quality.status,
            opt(p.min_spacing_m, "m", 3),
            ci(p.min_spacing_ci95_m, 3),
            mark(&p.quality, "min_spacing_m"),
            p.min_spacing_time_s
                .map(|t| format!(" at t = {t:.2} s"))
                .unwrap_or_default()
        );
        write_reasons(out, &p.quality);
    }
    if let (Some(m), true) = (&r.min_spacing, r.pairs.len() > 1) {
        let _ = writeln!(
            out,
            "minimum spacing over all pairs: {}-{} {:.3} m [95 %: {:.3}, {:.3}] at t = {:.2} s ({})",
            m.conductors[0],
            m.conductors[1],
            m.min_spacing_m,
            m.min_spacing_ci95_m[0],
            m.min_spacing_ci95_m[1],
            m.time_s,
            m.status
        );
    }
    for a in &r.alarms {
        let _ = writeln!(out, "ALARM: {}", a.message);
    }
    // Only an applied stabilisation gets its own line: without a background its message is
    // already a warning.
    if let Some(s) = r
        .stabilisation
        .as_ref()
        .filter(|s| s.status == gallop_geometry::StabilisationStatus::Applied)
    {
        let _ = writeln!(out, "stabilisation: {}", s.message);
    }
    for w in &r.warnings {
        let _ = writeln!(out, "warning: {w}");
    }
}

/// Prints the headline figures of a report (see [`summary_text`]).
pub fn print_summary(r: &Report) {
    out!("{}", summary_text(r));
}

/// The headline figures of a report, as printed.
pub fn summary_text(r: &Report) -> String {
    let mut out = String::new();
    write_summary(&mut out, r);
    out
}

/// The reasons behind a quality, one line each (a cause shared by several values once).
fn write_reasons(out: &mut String, q: &Quality) {
    use std::fmt::Write;
    for (values, f) in q.grouped_reasons() {
        let _ = writeln!(
            out,
            "  {} {} ({}): {}",
            values.join(", "),
            f.status.name().replace('_', " "),
            f.code,
            f.message
        );
    }
}

/// Runs `gallop measure`; returns the exit code (see [`super::verdict::EXIT_CODES`]).
pub fn run(mut args: Args) -> anyhow::Result<u8> {
    super::site::apply_from_command_line::<Args>("measure", &mut args.job)?;
    let (report, _) = measure_to_dir_timed(&args, |_| {})?;
    finish(&report, args.json.as_deref(), &args.out)
}

/// Prints the summary (to stderr when `--json -` takes stdout), writes `--json` and gives the
/// exit code.
pub fn finish(report: &Report, json: Option<&Path>, out: &Path) -> anyhow::Result<u8> {
    if json == Some(Path::new("-")) {
        err!("{}", summary_text(report));
    } else {
        out!("{}", summary_text(report));
        outln!("wrote {}", out.join("report.json").display());
    }
    if let Some(path) = json {
        super::verdict::write_json(report, path)?;
    }
    Ok(super::verdict::exit_code(report))
}
