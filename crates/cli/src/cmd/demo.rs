//! `gallop demo`: simulate a built-in scene into a capture folder, tap its conductors as an
//! operator would, measure through the same path as `gallop measure`, and print the result
//! beside the simulator's truth.

use super::common::PipelineArgs;
use super::measure::{measure_into, print_summary};
use super::out_dir::{OutDir, Replace, Request, Scratch};
use anyhow::bail;
use gallop_capture::truth::Truth;
use gallop_eval::{Operator, Sighting};
use gallop_report::report::Report;
use gallop_sim::{write_capture, Scene, Simulation, WriteOptions};
use std::path::PathBuf;

/// Arguments of `gallop demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The built-in scene (see `gallop simulate --help` for the list).
    #[arg(long, default_value = "lianyungang")]
    pub preset: String,
    /// Random seed of the scene.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Frames to simulate (the paper's clips are 500 frames, 20 s at 25 fps).
    #[arg(long, default_value_t = 500)]
    pub frames: usize,
    /// Where to write the measurement (report.json, plots, overlays); an earlier demo's
    /// output there is replaced, any other non-empty folder refused.
    #[arg(long, default_value = "gallop-demo")]
    pub out: PathBuf,
    /// Keep the simulated capture in this folder (default: a temporary folder, removed after);
    /// a capture an earlier demo kept there is replaced, any other non-empty folder refused.
    #[arg(long, value_name = "DIR")]
    pub keep_capture: Option<PathBuf>,
    /// How far from the conductor the simulated operator taps, px.
    #[arg(long, default_value_t = 6.0)]
    pub tap_offset_px: f64,
    /// Segmenter, mapping and analysis options (the taps, laser conductor and phase planes
    /// come from the scene).
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// Runs `gallop demo`; returns the exit code (see [`super::verdict::EXIT_CODES`]).
pub fn run(args: Args) -> anyhow::Result<u8> {
    let scene = Scene::compose(
        Some(&args.preset),
        None,
        Some(args.seed),
        Some(args.frames),
        &[],
    )?;
    let sim = Simulation::new(&scene)?;
    let op = Operator::demo(args.tap_offset_px).taps(&Sighting::of_simulation(&sim));
    // Every phase must be tapped, the laser conductor among them.
    let (Some(laser_tap), true) = (op.laser_tap, op.untapped.is_empty()) else {
        bail!(
            "preset `{}`: the laser conductor is not a phase visible on frame 0",
            args.preset
        );
    };
    // The output folder first: a refusal comes before the simulation, not after it.
    let out = OutDir::create(&Request {
        option: "--out",
        path: &args.out,
        kind: "demo",
        // Re-running the demo replaces its own earlier output, and nothing else.
        replace: Replace::SameKind,
        keep_clear_of: args
            .keep_capture
            .iter()
            .map(|k| ("the --keep-capture folder", k.as_path()))
            .collect(),
    })?;
    // A temporary capture is removed on SIGINT/SIGTERM too (it is 180 MB at 500 frames).
    let mut capture = Scratch::new(
        args.keep_capture.as_deref(),
        "--keep-capture",
        "demo --keep-capture",
        "gallop-demo-",
    )?;
    let capture_dir = capture.path().to_path_buf();
    outln!(
        "simulating `{}` (seed {}, {} frames) into {}",
        args.preset,
        args.seed,
        sim.frame_count(),
        args.keep_capture.as_ref().unwrap_or(&capture_dir).display()
    );
    let bar = super::common::frame_bar(Some(sim.frame_count()), "simulate");
    write_capture(
        &sim,
        &capture_dir,
        &WriteOptions {
            // The folder is new (and holds only the marker when kept).
            overwrite: true,
            ..WriteOptions::default()
        },
        &mut |done, _| bar.set_position(done as u64),
    )?;
    bar.finish_and_clear();
    let capture_dir = capture.commit()?;
    let truth = Truth::read(&capture_dir.join(gallop_capture::names::TRUTH))?;
    let clicks: Vec<String> = op
        .taps
        .clicks_px
        .iter()
        .map(|c| format!("--click {:.0},{:.0}", c[0], c[1]))
        .collect();
    outln!(
        "tapping {} conductor(s) on frame 0: {} (laser on tap {})",
        op.taps.clicks_px.len(),
        clicks.join(" "),
        laser_tap
    );
    let mut pipeline = args.pipeline.clone();
    pipeline.laser_conductor = laser_tap;
    pipeline.plane_offsets_m = op.plane_offsets_m.clone();
    let margs = super::measure::Args {
        capture: capture_dir.clone(),
        out: args.out.clone(),
        force: false,
        no_html: false,
        overlay_every: 5,
        json: None,
        range: Default::default(),
        job: super::common::JobArgs {
            clicks: op.taps.clicks_px.clone(),
            auto: false,
            rejects: Vec::new(),
            motion_frames: gallop_detect::DEFAULT_MOTION_FRAMES,
            negatives: Vec::new(),
            calibration: None,
            alarm_amplitude_m: None,
            alarm_spacing_m: None,
            names: Vec::new(),
            ground_wire: None,
            site_profile: None,
            pipeline,
        },
    };
    let (report, _) = measure_into(&margs, out.path(), |_| {})?;
    out.commit()?;
    print_summary(&report);
    outln!();
    print_comparison(&report, &truth, &op.conductors);
    outln!("\nreport, plots and overlays in {}", args.out.display());
    Ok(super::verdict::exit_code(&report))
}

/// The measured figures beside the truth.
fn print_comparison(report: &Report, truth: &Truth, ids: &[usize]) {
    let cell = |v: Option<f64>, d: usize| v.map_or("n/m".to_string(), |v| format!("{v:.d$}"));
    let inside = |v: f64, ci: Option<[f64; 2]>| match ci {
        Some([lo, hi]) if lo <= v && v <= hi => "yes",
        Some(_) => "no",
        None => "-",
    };
    outln!("| quantity | measured | 95 % interval | truth | error | truth in interval |");
    outln!("|---|---|---|---|---|---|");
    for c in &report.conductors {
        let Some(&id) = ids.get(c.tap) else { continue };
        let t = &truth.conductors[id];
        let ci = |v: Option<[f64; 2]>, d: usize| {
            v.map_or("-".into(), |[a, b]| format!("{a:.d$} .. {b:.d$}"))
        };
        let err =
            |m: Option<f64>, t: f64, d: usize| m.map_or("-".into(), |m| format!("{:+.d$}", m - t));
        outln!(
            "| amplitude {} (m) | {} | {} | {:.3} | {} | {} |",
            t.label,
            cell(c.amplitude_m, 3),
            ci(c.amplitude_ci95_m, 3),
            t.amplitude_m,
            err(c.amplitude_m, t.amplitude_m, 3),
            inside(t.amplitude_m, c.amplitude_ci95_m)
        );
        outln!(
            "| frequency {} (Hz) | {} | {} | {:.5} | {} | {} |",
            t.label,
            cell(c.frequency_hz, 5),
            ci(c.frequency_ci95_hz, 5),
            t.frequency_hz,
            err(c.frequency_hz, t.frequency_hz, 5),
            inside(t.frequency_hz, c.frequency_ci95_hz)
        );
    }
    for p in &report.pairs {
        let (Some(&a), Some(&b)) = (ids.get(p.taps[0]), ids.get(p.taps[1])) else {
            continue;
        };
        let Some(s) = truth.spacing(a, b) else {
            continue;
        };
        let la = &truth.conductors[a].label;
        let lb = &truth.conductors[b].label;
        outln!(
            "| min spacing {la}-{lb} (m) | {} | {} | {:.3} | {} | {} |",
            cell(p.min_spacing_m, 3),
            p.min_spacing_ci95_m
                .map_or("-".into(), |[x, y]| format!("{x:.3} .. {y:.3}")),
            s.min_spacing_m,
            p.min_spacing_m
                .map_or("-".into(), |m| format!("{:+.3}", m - s.min_spacing_m)),
            inside(s.min_spacing_m, p.min_spacing_ci95_m)
        );
    }
}
