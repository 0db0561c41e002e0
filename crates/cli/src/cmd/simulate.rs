//! `gallop simulate`: writes a simulated capture with exact ground truth.

use super::out_dir::{OutDir, Replace, Request};
use anyhow::{bail, Context};
use gallop_sim::{preset_names, write_capture, Scene, Simulation, WriteOptions};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// Arguments of `gallop simulate`.
#[derive(clap::Args)]
#[command(
    after_help = "Every scene parameter can be changed: with --scene FILE.json (a partial \
scene, merged onto the preset) and with --set key=value (dotted names, e.g. \
--set camera.elevation_deg=45 --set conductors.1.sag_m=9 --set weather.snow_flakes=0). \
--print-scene shows the whole scene with every name."
)]
pub struct Args {
    /// Built-in scene to start from (default: the paper's benchmark, one conductor at 30 deg).
    #[arg(long, value_name = "NAME")]
    preset: Option<String>,
    /// Output capture folder (created if missing; written beside it and renamed into place
    /// when complete).
    #[arg(long, value_name = "DIR", required_unless_present_any = ["list_presets", "print_scene"])]
    out: Option<PathBuf>,
    /// Random seed (noise, snow, clutter, shake); the same seed gives the same bytes.
    #[arg(long)]
    seed: Option<u64>,
    /// Number of frames (default 500, 20 s at 25 fps).
    #[arg(long)]
    frames: Option<usize>,
    /// A scene file (JSON, may be partial) merged onto the preset.
    #[arg(long, value_name = "FILE.json")]
    scene: Option<PathBuf>,
    /// Change one parameter, `dotted.key=value` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Replace an earlier gallop folder in --out (only one gallop wrote, holding its
    /// `.gallop-output` marker and nothing else: any other non-empty folder is refused).
    #[arg(long)]
    force: bool,
    /// Do not write the label masks (masks/).
    #[arg(long)]
    no_masks: bool,
    /// Write 8-bit grey frames instead of RGB.
    #[arg(long)]
    grey: bool,
    /// List the presets and exit.
    #[arg(long)]
    list_presets: bool,
    /// Print the resulting scene as JSON (a scene file to edit) and exit.
    #[arg(long)]
    print_scene: bool,
}

/// Runs `gallop simulate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.list_presets {
        for name in preset_names() {
            outln!("{name}");
        }
        return Ok(());
    }
    let scene = Scene::compose(
        args.preset.as_deref(),
        args.scene.as_deref(),
        args.seed,
        args.frames,
        &args.set,
    )?;
    if args.print_scene {
        outln!("{}", serde_json::to_string_pretty(&scene.to_full_value())?);
        return Ok(());
    }
    let Some(out) = args.out else {
        bail!("--out DIR is needed to write a capture");
    };
    let sim = Simulation::new(&scene)?;
    let dir = OutDir::create(&Request {
        option: "--out",
        path: &out,
        kind: "simulate",
        replace: Replace::force(args.force),
        keep_clear_of: Vec::new(),
    })?;
    let opts = WriteOptions {
        // The folder is new and holds only gallop's marker.
        overwrite: true,
        masks: !args.no_masks,
        grey: args.grey,
    };
    let bar = ProgressBar::new(sim.frame_count() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_message(format!("simulating {}", scene.name));
    write_capture(&sim, dir.path(), &opts, &mut |done, _| {
        bar.set_position(done as u64)
    })
    .with_context(|| format!("writing the capture to {}", out.display()))?;
    bar.finish_and_clear();
    dir.commit()?;
    let truth = gallop_capture::truth::Truth::read(&out.join(gallop_capture::names::TRUTH))?;
    outln!(
        "wrote {} frames of `{}` (seed {}) to {}",
        sim.frame_count(),
        scene.name,
        scene.seed,
        out.display()
    );
    for c in &truth.conductors {
        outln!(
            "  conductor {} ({}{}): amplitude {:.3} m at x = {:.1} m, frequency {:.3} Hz",
            c.id,
            c.label,
            if c.ground_wire { ", ground wire" } else { "" },
            c.amplitude_m,
            c.amplitude_station_x_m,
            c.frequency_hz
        );
    }
    for s in &truth.spacings {
        outln!(
            "  spacing {}-{}: minimum {:.3} m at t = {:.2} s, x = {:.1} m",
            s.a,
            s.b,
            s.min_spacing_m,
            s.time_s,
            s.station_x_m
        );
    }
    Ok(())
}
