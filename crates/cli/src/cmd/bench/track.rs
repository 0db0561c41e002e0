//! `gallop bench track`: tracking throughput, decoded frame to centreline, and memory flatness
//! (issue 4's throughput target), on a simulator clip. The bench is
//! [`gallop_eval::throughput`]; this module parses arguments and prints its table.

use gallop_eval::throughput::{
    TrackBench, TrackBenchConfig, CHECKPOINT_FRAMES, RSS_GROWTH_ABS_MB, RSS_GROWTH_REL,
    TARGET_FPS_PER_CONDUCTOR,
};

/// Arguments of `gallop bench track`.
#[derive(clap::Args)]
pub struct Args {
    /// Simulator preset (all its conductors in view on frame 0 are tracked).
    #[arg(long, default_value = "lianyungang")]
    preset: String,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Analysed frames to time (the clip is lengthened to hold them).
    #[arg(long, default_value_t = 500)]
    frames: usize,
    /// Analysis frame rate (video frames are picked as `gallop measure` picks them).
    #[arg(long, default_value_t = 12.5)]
    analysis_fps: f64,
    /// Frames at the start not timed (the trackers' first frames search wider).
    #[arg(long, default_value_t = 5)]
    warmup: usize,
}

/// Runs `gallop bench track`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bench = TrackBench::prepare(&TrackBenchConfig {
        preset: args.preset.clone(),
        seed: args.seed,
        frames: args.frames,
        analysis_fps: args.analysis_fps,
        warmup: args.warmup,
    })?;
    let (width, height) = bench.image_size();
    outln!(
        "gallop bench track: {} (seed {}), {} conductors, {}x{}, {} analysed frames at {} fps",
        args.preset,
        args.seed,
        bench.conductors(),
        width,
        height,
        args.frames,
        args.analysis_fps
    );
    let report = bench.run()?;
    let v = report.verdict(TARGET_FPS_PER_CONDUCTOR, RSS_GROWTH_ABS_MB, RSS_GROWTH_REL);
    let n = report.conductors;
    let (p, s) = (&report.parallel, &report.serial);
    let opt = |x: Option<f64>, prec: usize| x.map_or("n/a".into(), |x| format!("{x:.prec$}"));
    let frames = report.frames.max(1) as f64;
    outln!(
        "{:<46} {:>12} {:>12} {:>10} {:>6}",
        "measure",
        format!("{} threads", report.threads),
        "one thread",
        "target",
        "result"
    );
    outln!(
        "{:<46} {:>12.0} {:>12.0}",
        "analysed frames/s per conductor, wall time",
        p.fps_per_conductor(n),
        s.fps_per_conductor(n)
    );
    outln!(
        "{:<46} {:>12} {:>12}",
        "analysed frames/s per conductor, CPU time",
        opt(p.cpu_fps_per_conductor(n), 0),
        opt(s.cpu_fps_per_conductor(n), 0)
    );
    outln!(
        "{:<46} {:>12.0} {:>12} {:>10} {:>6}",
        "throughput judged",
        v.fps_per_conductor,
        "",
        format!(">= {TARGET_FPS_PER_CONDUCTOR:.0}"),
        if v.fps_pass { "PASS" } else { "FAIL" }
    );
    for (name, q) in [
        ("ms per frame (all conductors), median", 0.5),
        ("ms per frame (all conductors), 95th pct", 0.95),
    ] {
        outln!(
            "{:<46} {:>12.2} {:>12.2}",
            name,
            p.percentile_ms(q),
            s.percentile_ms(q)
        );
    }
    for (name, a, b) in [
        ("  luma plane, ms per frame", p.luma_ms, s.luma_ms),
        (
            "  segment (line tracker), ms per frame",
            p.segment_ms,
            s.segment_ms,
        ),
        (
            "  occlusion / crossing, ms per frame",
            p.occlusion_ms,
            s.occlusion_ms,
        ),
        ("  contour fits, ms per frame", p.contour_ms, s.contour_ms),
    ] {
        outln!("{:<46} {:>12.2} {:>12.2}", name, a / frames, b / frames);
    }
    outln!(
        "{:<46} {:>12}",
        "frames with every centreline",
        format!("{}/{}", report.frames_all_centrelines, report.frames)
    );
    outln!(
        "{:<46} {:>12}",
        format!("peak RSS after {CHECKPOINT_FRAMES} frames, MB"),
        opt(report.rss_checkpoint_mb.map(|r| r.0), 1)
    );
    outln!(
        "{:<46} {:>12} {:>12} {:>10} {:>6}",
        format!("peak RSS after {} frames, MB", report.frames),
        opt(report.rss_end_mb.map(|r| r.0), 1),
        "",
        v.memory_limit_mb
            .map_or("n/a".into(), |l| format!("<= {l:.0}")),
        match v.memory_pass {
            Some(true) => "PASS",
            Some(false) => "FAIL",
            None => "n/a",
        }
    );
    outln!(
        "judged by {}. Wall time runs from the decoded frame (luma conversion included) to the \
         centrelines; the one-thread session runs the same stages without the rayon pool. Both \
         sessions and the renderer share the process, so RSS covers all three.",
        v.basis
    );
    anyhow::ensure!(
        v.fps_pass && v.memory_pass != Some(false),
        "gallop bench track: target missed (see the table)"
    );
    Ok(())
}
