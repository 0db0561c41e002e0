//! `gallop bench monitor`: the live monitor over a long simulated stream in accelerated time
//! (frames as fast as the simulator renders them, none dropped): is its memory flat, is each
//! estimate out within the latency budget, and do the estimates drift?

use crate::cmd::monitor::{estimate_line, SimFrames};
use anyhow::bail;
use gallop_eval::perf::{quantile, rss_mb};
use gallop_eval::{Operator, Sighting};
use gallop_geometry::PlaneSpec;
use gallop_monitor::sensors::StoredLog;
use gallop_monitor::{
    AlarmConfig, AlarmEvent, Alarms, Estimate, Feed, Monitor, MonitorConfig, MonitorSink, Note,
};
use gallop_pipeline::{Run, RunConfig};
use gallop_segment::LineFactory;
use gallop_sim::{Scene, Simulation};
use std::time::Instant;

/// Arguments of `gallop bench monitor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Simulator preset (its phases tapped as `gallop demo` taps them).
    #[arg(long, default_value = "lianyungang")]
    pub preset: String,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Length of the simulated stream, minutes of video.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Source time between estimates, seconds.
    #[arg(long, default_value_t = 2.0)]
    pub every_s: f64,
    /// Window of each estimate, seconds.
    #[arg(long, default_value_t = 40.0)]
    pub window_s: f64,
    /// Monte-Carlo replicates per estimate (as `monitor --monte-carlo`).
    #[arg(long, default_value_t = 200)]
    pub monte_carlo: usize,
    /// Largest estimate latency allowed (95th percentile), seconds.
    #[arg(long, default_value_t = 0.5)]
    pub latency_budget_s: f64,
    /// Print every estimate.
    #[arg(long)]
    pub verbose: bool,
}

/// What one estimate looked like.
struct Sample {
    t_s: f64,
    wall_s: f64,
    rss_mb: f64,
    latency_s: f64,
    amplitudes_m: Vec<Option<f64>>,
    frequencies_hz: Vec<Option<f64>>,
}

struct Recorder {
    start: Instant,
    samples: Vec<Sample>,
    verbose: bool,
    notes: Vec<String>,
    alarms: usize,
}

impl MonitorSink for Recorder {
    fn estimate(&mut self, e: &Estimate) {
        if self.verbose {
            outln!("{}", estimate_line(e));
        }
        self.samples.push(Sample {
            t_s: e.window_s[1],
            wall_s: self.start.elapsed().as_secs_f64(),
            rss_mb: rss_mb().map_or(f64::NAN, |r| r.1),
            latency_s: e.latency_s,
            amplitudes_m: e.report.conductors.iter().map(|c| c.amplitude_m).collect(),
            frequencies_hz: e.report.conductors.iter().map(|c| c.frequency_hz).collect(),
        });
    }
    fn alarm(&mut self, _e: &AlarmEvent) {
        self.alarms += 1;
    }
    fn note(&mut self, n: &Note) {
        if let Note::Degraded(why) = n {
            self.notes.push(why.clone());
        }
    }
}

/// Runs `gallop bench monitor`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.minutes.is_finite() && args.minutes > 0.0) {
        bail!("--minutes = {} must be a number > 0", args.minutes);
    }
    let mut scene = Scene::preset(&args.preset, args.seed)?;
    scene.frames = (args.minutes * 60.0 * scene.fps).round() as usize;
    let sim = Simulation::new(&scene)?;
    let op = Operator::demo(6.0).taps(&Sighting::of_simulation(&sim));
    let Some(laser) = op.laser_tap else {
        bail!(
            "preset `{}`: the laser's phase is not visible on frame 0",
            args.preset
        );
    };
    let meta = sim.meta();
    let mut cfg = RunConfig::default();
    cfg.measure.monte_carlo = args.monte_carlo;
    let g = &mut cfg.measure.geometry;
    g.laser_conductor = laser;
    g.span_azimuth_deg = meta.span_azimuth_deg;
    g.planes = if op.plane_offsets_m.is_empty() {
        PlaneSpec::vertical_arrangement(op.taps.clicks_px.len(), laser)
    } else {
        PlaneSpec::from_offsets(&op.plane_offsets_m, laser)
    };
    let afps = cfg.analysis_fps.min(meta.fps);
    outln!(
        "gallop bench monitor: {} (seed {}), {} conductors, {}x{} at {} fps, {:.0} min of video in accelerated time; an estimate every {} s over {} s, {} Monte-Carlo replicates",
        args.preset,
        args.seed,
        op.taps.clicks_px.len(),
        meta.camera.width,
        meta.camera.height,
        meta.fps,
        args.minutes,
        args.every_s,
        args.window_s,
        args.monte_carlo
    );
    let mut sensors = StoredLog::new(sim.sensor_rows(), "the simulator");
    let run = Run::new(
        &meta,
        &gallop_capture::Sensors::default(),
        Box::new(LineFactory::default()),
        op.taps.clone(),
        cfg,
    )?;
    let feed = Feed::start(
        Box::new(SimFrames::new(sim, &args.preset, afps)),
        afps.ceil() as usize,
    );
    let mut rec = Recorder {
        start: Instant::now(),
        samples: Vec::new(),
        verbose: args.verbose,
        notes: Vec::new(),
        alarms: 0,
    };
    let monitor = Monitor {
        config: MonitorConfig {
            every_s: args.every_s,
            window_s: args.window_s,
            ..MonitorConfig::default()
        },
        alarms: Alarms::new(AlarmConfig::default()).map_err(anyhow::Error::msg)?,
        thresholds: Default::default(),
        source_name: format!("sim:{}", args.preset),
        settings: serde_json::Value::Null,
        sink: &mut rec,
    };
    let summary = monitor.run(run, feed, &mut sensors, &crate::cleanup::interrupted)?;
    let wall_s = rec.start.elapsed().as_secs_f64();
    let video_s = args.minutes * 60.0;
    outln!(
        "{} estimates ({} skipped while one was measured), {} analysed frames, {} dropped; {:.0} s of video in {wall_s:.0} s wall ({:.2}x real time)",
        summary.estimates,
        summary.estimates_skipped,
        summary.feed.read,
        summary.feed.dropped,
        video_s,
        video_s / wall_s
    );
    for n in rec.notes.iter().take(3) {
        outln!("note: {n}");
    }
    verdicts(&rec.samples, &args)
}

/// The table over tenths of the run and the pass/fail lines; an error when any fails.
fn verdicts(samples: &[Sample], args: &Args) -> anyhow::Result<()> {
    // Memory is judged once the window is full (before, it grows by design).
    let full: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.t_s >= args.window_s + args.every_s)
        .collect();
    if full.len() < 10 {
        bail!(
            "only {} estimates after the first {} s window filled: run longer (--minutes)",
            full.len(),
            args.window_s
        );
    }
    outln!("| video time (min) | wall (s) | RSS (MB) | latency p50 (s) | latency max (s) | amplitudes (m) |");
    outln!("|---|---|---|---|---|---|");
    let tenth = full.len().div_ceil(10);
    for chunk in full.chunks(tenth) {
        let lat: Vec<f64> = chunk.iter().map(|s| s.latency_s).collect();
        let last = chunk[chunk.len() - 1];
        let amps: Vec<String> = mean_values(chunk, |s| &s.amplitudes_m)
            .iter()
            .map(|a| a.map_or("n/m".into(), |a| format!("{a:.3}")))
            .collect();
        outln!(
            "| {:.1} | {:.0} | {:.1} | {:.3} | {:.3} | {} |",
            last.t_s / 60.0,
            last.wall_s,
            last.rss_mb,
            quantile(&lat, 0.5),
            lat.iter().copied().fold(0.0, f64::max),
            amps.join(", ")
        );
    }
    let mut failed = Vec::new();
    let rss0 = full[0].rss_mb;
    let rss_max = full.iter().map(|s| s.rss_mb).fold(0.0, f64::max);
    let growth = rss_max / rss0 - 1.0;
    verdict(
        &mut failed,
        "RSS flat within 5 % once the window is full",
        growth <= 0.05,
        format!(
            "{rss0:.1} MB -> at most {rss_max:.1} MB ({:+.1} %)",
            growth * 100.0
        ),
    );
    let lat: Vec<f64> = full.iter().map(|s| s.latency_s).collect();
    let p95 = quantile(&lat, 0.95);
    verdict(
        &mut failed,
        &format!("estimate latency p95 <= {} s", args.latency_budget_s),
        p95 <= args.latency_budget_s,
        format!(
            "p95 {p95:.3} s, max {:.3} s",
            lat.iter().copied().fold(0.0, f64::max)
        ),
    );
    let (first, last) = (&full[..tenth], &full[full.len() - tenth..]);
    let drift = |get: fn(&Sample) -> &Vec<Option<f64>>| -> Vec<Option<f64>> {
        mean_values(first, get)
            .iter()
            .zip(mean_values(last, get))
            .map(|(a, b)| Some((b? - (*a)?) / (*a)?))
            .collect()
    };
    let worst = |d: Vec<Option<f64>>| -> Option<f64> {
        d.iter().try_fold(0.0f64, |w, x| x.map(|x| w.max(x.abs())))
    };
    match (
        worst(drift(|s| &s.amplitudes_m)),
        worst(drift(|s| &s.frequencies_hz)),
    ) {
        (Some(a), Some(f)) => verdict(
            &mut failed,
            "no drift: last tenth's mean within 1 % of the first's",
            a <= 0.01 && f <= 0.01,
            format!("amplitude {:.2} %, frequency {:.2} %", a * 100.0, f * 100.0),
        ),
        _ => verdict(
            &mut failed,
            "no drift",
            false,
            "a value was not measured in the first or last tenth".into(),
        ),
    }
    if failed.is_empty() {
        Ok(())
    } else {
        bail!("failed: {}", failed.join("; "))
    }
}

fn verdict(failed: &mut Vec<String>, what: &str, ok: bool, detail: String) {
    outln!("{} {what}: {detail}", if ok { "PASS" } else { "FAIL" });
    if !ok {
        failed.push(what.to_string());
    }
}

/// Each conductor's mean value over `samples` (`None` when any sample lacks it).
fn mean_values(samples: &[&Sample], get: fn(&Sample) -> &Vec<Option<f64>>) -> Vec<Option<f64>> {
    let n = samples.first().map_or(0, |s| get(s).len());
    (0..n)
        .map(|c| {
            let v: Option<Vec<f64>> = samples
                .iter()
                .map(|s| get(s).get(c).copied().flatten())
                .collect();
            v.map(|v| v.iter().sum::<f64>() / v.len() as f64)
        })
        .collect()
}
