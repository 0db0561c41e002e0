//! `gallop bench render`: simulator rendering speed at the camera's resolution.

use gallop_sim::bench::{default_threads, render_speed};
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

/// Runs `gallop bench render`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.frames > 0, "--frames must be at least 1");
    let threads = args.threads.unwrap_or_else(default_threads);
    println!(
        "rendering speed, {threads} thread(s){}; target {TARGET_FPS} frames/s",
        if args.masks { ", with label masks" } else { "" }
    );
    println!(
        "{:<18} {:>9} {:>7} {:>9} {:>9} {:>12} {:>10} {:>7} {:>6}",
        "preset",
        "size",
        "frames",
        "frames/s",
        "ms/frame",
        "cpu ms/frame",
        "static ms",
        "target",
        "result"
    );
    let mut failed = 0;
    for name in &args.presets {
        let scene = Scene::preset(name, 1)?;
        let r = render_speed(&scene, args.frames, args.masks, Some(threads))?;
        let fps = r.frames_per_s();
        let pass = fps >= TARGET_FPS;
        failed += usize::from(!pass);
        println!(
            "{:<18} {:>9} {:>7} {:>9.1} {:>9.1} {:>12} {:>10.0} {:>7.0} {:>6}",
            name,
            format!("{}x{}", r.width, r.height),
            r.frames,
            fps,
            r.ms_per_frame(),
            r.cpu_ms_per_frame()
                .map_or("n/a".into(), |c| format!("{c:.1}")),
            r.static_s * 1e3,
            TARGET_FPS,
            if pass { "PASS" } else { "FAIL" }
        );
    }
    println!(
        "cpu ms/frame / {threads} = the ms/frame an otherwise idle machine would give; the \
         static layers are built once per clip."
    );
    anyhow::ensure!(
        failed == 0,
        "{failed} preset(s) render below {TARGET_FPS} frames/s"
    );
    Ok(())
}
