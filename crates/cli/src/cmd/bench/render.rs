//! `gallop bench render`: simulator rendering speed at the camera's resolution.

use gallop_eval::perf::{default_threads, render_speed};
use gallop_sim::Scene;

/// The frame rate the renderer must reach (the video's own rate, so simulating is never the
/// bottleneck of an evaluation).
const TARGET_FPS: f64 = 25.0;

/// Arguments of `gallop bench render`.
#[derive(clap::Args)]
pub struct Args {
    /// Presets to time, comma-separated (default: the field sites and the heavy hard cases).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "huaian,lianyungang,suqian,snow-heavy,night,occlusion-30,tripod-shake,close-range-snow"
    )]
    presets: Vec<String>,
    /// Frames to render per preset (spread over the clip).
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Also render the label masks.
    #[arg(long)]
    masks: bool,
    /// Rendering threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

/// Below this share of the cores the machine counts as busy, and the verdict uses CPU time.
const BUSY_UTILISATION: f64 = 0.8;

/// Runs `gallop bench render`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.frames > 0, "--frames must be at least 1");
    let threads = args.threads.unwrap_or_else(default_threads);
    outln!(
        "rendering speed, {threads} thread(s){}; target {TARGET_FPS} frames/s",
        if args.masks { ", with label masks" } else { "" }
    );
    outln!(
        "{:<18} {:>9} {:>6} {:>9} {:>9} {:>8} {:>6} {:>9} {:>7} {:>7} {:>6}",
        "preset",
        "size",
        "frames",
        "frames/s",
        "ms/frame",
        "cpu ms",
        "cores",
        "idle f/s",
        "static",
        "target",
        "result"
    );
    let mut failed = 0;
    let mut busy = false;
    for name in &args.presets {
        let scene = Scene::preset(name, 1)?;
        let r = render_speed(&scene, args.frames, args.masks, Some(threads))?;
        let fps = r.frames_per_s();
        let util = r.utilisation(threads);
        let idle = r.idle_frames_per_s(threads);
        // On a machine other processes are using, wall time measures them, not the renderer:
        // judge by CPU time then (and say so below).
        let contended = util.is_some_and(|u| u < BUSY_UTILISATION);
        busy |= contended;
        let judged = if contended { idle.unwrap_or(fps) } else { fps };
        let pass = judged >= TARGET_FPS;
        failed += usize::from(!pass);
        let opt =
            |v: Option<f64>, prec: usize| v.map_or("n/a".to_string(), |x| format!("{x:.prec$}"));
        outln!(
            "{:<18} {:>9} {:>6} {:>9.1} {:>9.1} {:>8} {:>6} {:>9} {:>6.0}ms {:>7.0} {:>5}{}",
            name,
            format!("{}x{}", r.width, r.height),
            r.frames,
            fps,
            r.ms_per_frame(),
            opt(r.cpu_ms_per_frame(), 1),
            opt(util.map(|u| u * threads as f64), 2),
            opt(idle, 1),
            r.static_s * 1e3,
            TARGET_FPS,
            if pass { "PASS" } else { "FAIL" },
            if contended { "*" } else { "" }
        );
    }
    outln!(
        "cpu ms = CPU time per frame over all threads; cores = cores the renderer got; idle f/s = \
         frames/s with {threads} free cores (frames x threads / CPU time); static = per-clip \
         layers, built once."
    );
    if busy {
        outln!(
            "* the machine was busy (renderer got < {:.0} % of {threads} cores): judged by idle f/s.",
            BUSY_UTILISATION * 100.0
        );
    }
    anyhow::ensure!(
        failed == 0,
        "{failed} preset(s) render below {TARGET_FPS} frames/s"
    );
    Ok(())
}
