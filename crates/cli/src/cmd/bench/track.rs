//! `gallop bench track`: tracking throughput, decoded frame to centreline, and memory flatness
//! (issue 4's throughput target), on a simulator clip.
//!
//! The clip is rendered frame by frame (not timed) and streamed to
//! [`gallop_segment::bench::measure_throughput`]; conductors are tapped once on frame 0 from
//! the truth (adsorption runs once per session and is not part of the per-frame path).

use gallop_capture::{Frame, Pixels};
use gallop_prompt::{adsorb_all, AdsorbConfig};
use gallop_segment::bench::{measure_throughput, ThroughputConfig};
use gallop_segment::{prompts_for, LineFactory};
use gallop_sim::{Scene, Simulation};

/// Analysed frames per second per conductor the whole path must reach.
const TARGET_FPS_PER_CONDUCTOR: f64 = 250.0;
/// Peak memory may grow by at most this much between the checkpoint and the end...
const RSS_GROWTH_ABS_MB: f64 = 8.0;
/// ...or this fraction of the checkpoint peak, whichever is larger (allocator noise).
const RSS_GROWTH_REL: f64 = 0.05;
/// Timed frames after which the peak memory is first read.
const CHECKPOINT_FRAMES: usize = 100;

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
    /// Analysis frame rate (every n-th video frame is analysed).
    #[arg(long, default_value_t = 12.5)]
    analysis_fps: f64,
    /// Frames at the start not timed (the trackers' first frames search wider).
    #[arg(long, default_value_t = 5)]
    warmup: usize,
}

/// Runs `gallop bench track`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.frames > CHECKPOINT_FRAMES,
        "--frames must be more than {CHECKPOINT_FRAMES} (memory is compared after {CHECKPOINT_FRAMES})"
    );
    anyhow::ensure!(
        args.analysis_fps.is_finite() && args.analysis_fps > 0.0,
        "--analysis-fps must be a positive number, got {}",
        args.analysis_fps
    );
    let mut scene = Scene::preset(&args.preset, args.seed)?;
    let step = (scene.fps / args.analysis_fps).round().max(1.0) as usize;
    scene.frames = scene.frames.max((args.frames + args.warmup + 1) * step);
    let sim = Simulation::new(&scene)?;
    let cam = sim.meta().camera;
    let (w, h) = (cam.width as f64, cam.height as f64);

    let mut rgb = Default::default();
    sim.render(0, &mut rgb, None);
    let frame0 = Frame::new(0, 0.0, Pixels::Rgb8(rgb.clone()));
    // A tap on each conductor's truth centreline near the centre column.
    let clicks: Vec<[f64; 2]> = (0..sim.conductor_count())
        .filter_map(|c| {
            sim.true_centreline_px(c, 0)
                .into_iter()
                .filter(|p| p[1] > 20.0 && p[1] < h - 20.0)
                .min_by(|a, b| (a[0] - w / 2.0).abs().total_cmp(&(b[0] - w / 2.0).abs()))
        })
        .collect();
    anyhow::ensure!(
        !clicks.is_empty(),
        "preset {} shows no conductor on frame 0",
        args.preset
    );
    let taps = adsorb_all(frame0.luma(), &clicks, &[], &AdsorbConfig::default())?;
    let prompts: Vec<_> = taps.iter().map(|t| prompts_for(t, &[])).collect();
    let cfg = ThroughputConfig {
        frames: args.frames,
        warmup: args.warmup,
        checkpoint: CHECKPOINT_FRAMES,
    };
    println!(
        "gallop bench track: {} (seed {}), {} conductors, {}x{}, {} analysed frames at {} fps",
        args.preset,
        args.seed,
        prompts.len(),
        cam.width,
        cam.height,
        args.frames,
        args.analysis_fps
    );
    let report = measure_throughput(&LineFactory::default(), &frame0, &prompts, &cfg, |k| {
        let idx = k * step;
        (idx < sim.frame_count()).then(|| {
            sim.render(idx, &mut rgb, None);
            Frame::new(idx, sim.time_s(idx), Pixels::Rgb8(rgb.clone()))
        })
    })?;
    let v = report.verdict(TARGET_FPS_PER_CONDUCTOR, RSS_GROWTH_ABS_MB, RSS_GROWTH_REL);
    let n = report.conductors;
    let (p, s) = (&report.parallel, &report.serial);
    let opt = |x: Option<f64>, prec: usize| x.map_or("n/a".into(), |x| format!("{x:.prec$}"));
    let frames = report.frames.max(1) as f64;
    println!(
        "{:<46} {:>12} {:>12} {:>10} {:>6}",
        "measure",
        format!("{} threads", report.threads),
        "one thread",
        "target",
        "result"
    );
    println!(
        "{:<46} {:>12.0} {:>12.0}",
        "analysed frames/s per conductor, wall time",
        p.fps_per_conductor(n),
        s.fps_per_conductor(n)
    );
    println!(
        "{:<46} {:>12} {:>12}",
        "analysed frames/s per conductor, CPU time",
        opt(p.cpu_fps_per_conductor(n), 0),
        opt(s.cpu_fps_per_conductor(n), 0)
    );
    println!(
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
        println!(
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
        println!("{:<46} {:>12.2} {:>12.2}", name, a / frames, b / frames);
    }
    println!(
        "{:<46} {:>12}",
        "frames with every centreline",
        format!("{}/{}", report.frames_all_centrelines, report.frames)
    );
    println!(
        "{:<46} {:>12}",
        format!("peak RSS after {CHECKPOINT_FRAMES} frames, MB"),
        opt(report.rss_checkpoint_mb.map(|r| r.0), 1)
    );
    println!(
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
    println!(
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
