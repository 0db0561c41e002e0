//! `gallop bench sam2`: per-frame time and peak memory of the Rust SAM2 predictor (the full
//! sam2.1 tiny architecture at 1024 px with random weights by default, or exactly the
//! config/weights/frames/prompts the Python side ran), the ratio to PyTorch when its timings
//! are given, and memory flatness of the streaming tracker over a long clip.
//!
//! Checks (the command fails when one fails): Rust median per-frame time <= 0.8 x PyTorch's
//! (only with `--python-json`), and over the long clip the tracker's own memory is constant
//! once its windows are full and the process RSS grows by less than 5 % from a quarter of the
//! clip to its end.

use anyhow::Context;
use gallop_sam2::bench::{self, Timing};
use gallop_sam2::candle_core::Tensor;
use gallop_sam2::load::Checkpoint;
use gallop_sam2::predict;
use gallop_sam2::predict::PromptEntry;
use gallop_sam2::{Sam2Base, Sam2Config};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Arguments of `gallop bench sam2`.
#[derive(clap::Args)]
pub struct Args {
    /// Official-format config to time (default: the sam2.1 tiny preset at --image-size).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Weights for --config (default: random weights, --seed).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Normalised frames `.npy` (T x 3 x S x S) to time (default: synthetic frames).
    #[arg(long)]
    frames: Option<PathBuf>,
    /// Prompts for --frames (default: one positive click on frame 0).
    #[arg(long)]
    prompts: Option<PathBuf>,
    /// Input size of the default model.
    #[arg(long, default_value_t = 1024)]
    image_size: usize,
    /// Synthetic frames to time (after the prompted frame and the warm-up).
    #[arg(long, default_value_t = 6)]
    num_frames: usize,
    /// Timed frames dropped as warm-up.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// CPU threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Seed of the random weights.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames of the memory-flatness run (0 = skip).
    #[arg(long, default_value_t = 200)]
    flat_frames: usize,
    /// Input size of the memory-flatness run.
    #[arg(long, default_value_t = 256)]
    flat_size: usize,
    /// PyTorch timings JSON from tools/sam2-reference/bench.py, for the ratio check: its
    /// `per_frame_ms` with the same `--warmup` frames dropped (the same frames as timed here),
    /// else its `per_frame_ms_median`.
    #[arg(long)]
    python_json: Option<PathBuf>,
    /// Write the Rust timings as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn python_cpu_median(path: &Path) -> Option<f64> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    v.get("per_frame_cpu_ms_median")?.as_f64()
}

fn python_median(path: &Path, warmup: usize) -> anyhow::Result<(f64, Option<String>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let torch = v.get("torch").and_then(|t| t.as_str()).map(str::to_string);
    let list: Vec<f64> = v
        .get("per_frame_ms")
        .and_then(|l| l.as_array())
        .map(|a| a.iter().filter_map(|x| x.as_f64()).skip(warmup).collect())
        .unwrap_or_default();
    if list.is_empty() {
        if let Some(m) = v.get("per_frame_ms_median").and_then(|m| m.as_f64()) {
            return Ok((m, torch));
        }
    }
    anyhow::ensure!(
        !list.is_empty(),
        "{}: neither per_frame_ms (more than --warmup {warmup} frames) nor per_frame_ms_median",
        path.display()
    );
    let mut s = list;
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    let m = if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    };
    Ok((m, torch))
}

/// Runs `gallop bench sam2`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    bench::set_threads(threads);
    let dev = gallop_sam2::default_device();
    let mut failed = Vec::new();

    // 1. Per-frame time.
    let (model, frames, prompts, what) = load_clip(&args, &dev)?;
    let s = model.cfg.image_size;
    outln!(
        "SAM2 predictor: {what}, {s}x{s} input, {threads} threads, device {:?}",
        dev
    );
    let timing: Timing = bench::time_clip(&model, &frames, &prompts, args.warmup)?;
    anyhow::ensure!(
        !timing.per_frame_ms.is_empty(),
        "no tracked frame was timed (clip too short for --warmup {})",
        args.warmup
    );
    print_timing(&timing);
    if let Some(p) = &args.python_json {
        failed.extend(compare_python(p, args.warmup, &timing)?);
    }
    if let Some(j) = &args.json {
        write_json(j, s, threads, &timing)?;
    }
    drop(model);
    drop(frames);

    // 2. Memory over a long clip.
    if args.flat_frames > 0 {
        failed.extend(memory_check(&args, &dev)?);
    }
    anyhow::ensure!(
        failed.is_empty(),
        "benchmark checks failed: {}",
        failed.join("; ")
    );
    Ok(())
}

/// The model, frames and prompts to time, and what they are (for the heading).
fn load_clip(
    args: &Args,
    dev: &gallop_sam2::candle_core::Device,
) -> anyhow::Result<(Arc<Sam2Base>, Tensor, Vec<PromptEntry>, String)> {
    let dev = dev.clone();
    Ok(match (&args.config, &args.frames) {
        (Some(c), Some(f)) => {
            let cfg = Sam2Config::from_yaml_file(c)?;
            let model = match &args.checkpoint {
                Some(w) => Arc::new(Sam2Base::from_checkpoint(
                    &cfg,
                    &Checkpoint::open(w)?,
                    &dev,
                )?),
                None => bench::random_model(&cfg, args.seed, &dev)?,
            };
            let frames = predict::read_frames(f, cfg.image_size)?;
            let prompts = match &args.prompts {
                Some(p) => predict::read_prompts(p, frames.dim(0)?, cfg.image_size)?,
                None => bench::synthetic_clip(1, cfg.image_size, &dev)?.1,
            };
            (
                model,
                frames,
                prompts,
                format!("{} with {}", c.display(), f.display()),
            )
        }
        (None, None) => {
            let mut cfg = Sam2Config::preset("tiny")?;
            cfg.image_size = args.image_size;
            let model = bench::random_model(&cfg, args.seed, &dev)?;
            let (frames, prompts) =
                bench::synthetic_clip(1 + args.warmup + args.num_frames, args.image_size, &dev)?;
            (
                model,
                frames,
                prompts,
                format!(
                    "sam2.1 tiny architecture, random weights (seed {})",
                    args.seed
                ),
            )
        }
        _ => anyhow::bail!("--config and --frames go together"),
    })
}

/// The per-frame table and, per stage, the median and every timed frame (growth over the
/// frames shows a cost that scales with the filling memory bank).
fn print_timing(timing: &Timing) {
    outln!(
        "{:>8} {:>14} {:>12} {:>18} {:>14} {:>14}",
        "frames",
        "median ms",
        "mean ms",
        "image encoder ms",
        "CPU ms/frame",
        "peak RSS MiB"
    );
    outln!(
        "{:>8} {:>14.1} {:>12.1} {:>18.1} {:>14.0} {:>14}",
        timing.frames,
        timing.median_ms(),
        timing.mean_ms(),
        timing.median_encoder_ms(),
        timing.median_cpu_ms(),
        timing
            .peak_rss_mib
            .map_or("n/a".into(), |m| format!("{m:.0}"))
    );
    let breakdown = timing.stage_breakdown();
    let frame_sum = timing.median_ms();
    out!(
        "\n{:<18} {:>10} {:>7}",
        "stage (wall ms)",
        "median",
        "share"
    );
    for i in 0..timing.frames {
        out!(" {:>9}", format!("#{}", i + 1));
    }
    outln!();
    for (name, vals) in &breakdown {
        let m = bench::median_of(vals);
        out!(
            "{name:<18} {m:>10.1} {:>6.0}%",
            if frame_sum > 0.0 {
                100.0 * m / frame_sum
            } else {
                0.0
            }
        );
        for v in vals {
            out!(" {v:>9.1}");
        }
        outln!();
    }
}

/// Compares with the official predictor's timing file; the failure, if the ratio misses.
fn compare_python(p: &Path, warmup: usize, timing: &Timing) -> anyhow::Result<Option<String>> {
    let (py, torch) = python_median(p, warmup)?;
    let ratio = timing.median_ms() / py;
    let ok = ratio <= 0.8;
    outln!(
        "PyTorch{} median {py:.1} ms/frame; Rust/PyTorch = {ratio:.2} (target <= 0.80): {}",
        torch.map_or(String::new(), |t| format!(" {t}")),
        if ok { "PASS" } else { "FAIL" }
    );
    if let Some(py_cpu) = python_cpu_median(p) {
        outln!(
            "CPU time per frame (all threads): PyTorch {py_cpu:.0} ms, Rust {:.0} ms, ratio {:.2} (informative: less sensitive to other load)",
            timing.median_cpu_ms(),
            timing.median_cpu_ms() / py_cpu
        );
    }
    if !ok {
        return Ok(Some(format!("time ratio {ratio:.2} > 0.80")));
    }
    Ok(None)
}

/// The timing as JSON (what bench.py reads back).
fn write_json(j: &Path, s: usize, threads: usize, timing: &Timing) -> anyhow::Result<()> {
    let breakdown = timing.stage_breakdown();
    let v = serde_json::json!({
        "image_size": s,
        "frames": timing.frames,
        "threads": threads,
        "per_frame_ms": timing.per_frame_ms,
        "per_frame_ms_median": timing.median_ms(),
        "per_frame_ms_mean": timing.mean_ms(),
        "encoder_ms_median": timing.median_encoder_ms(),
        "per_frame_cpu_ms": timing.cpu_ms,
        "per_frame_cpu_ms_median": timing.median_cpu_ms(),
        "peak_rss_mib": timing.peak_rss_mib,
        "stages_ms": breakdown
            .iter()
            .map(|(n, v)| (n.to_string(), serde_json::json!(v)))
            .collect::<serde_json::Map<_, _>>(),
    });
    std::fs::write(j, serde_json::to_string_pretty(&v)?)
        .with_context(|| format!("writing {}", j.display()))?;
    Ok(())
}

/// Tracker memory and RSS over a long clip; the failure, if memory is not flat.
fn memory_check(
    args: &Args,
    dev: &gallop_sam2::candle_core::Device,
) -> anyhow::Result<Option<String>> {
    let mut cfg = Sam2Config::preset("tiny")?;
    cfg.image_size = args.flat_size;
    let model = bench::random_model(&cfg, args.seed, dev)?;
    let every = (args.flat_frames / 10).max(1);
    let samples = bench::memory_over_clip(&model, args.flat_frames, every)?;
    outln!(
        "\nMemory over {} frames (tiny architecture, {}x{} input, one object):",
        args.flat_frames,
        args.flat_size,
        args.flat_size
    );
    outln!("{:>8} {:>14} {:>12}", "frame", "tracker KiB", "RSS MiB");
    for smp in &samples {
        outln!(
            "{:>8} {:>14.1} {:>12}",
            smp.frame,
            smp.tracker_bytes as f64 / 1024.0,
            smp.rss_mib.map_or("n/a".into(), |m| format!("{m:.1}"))
        );
    }
    // Windows are full after max_obj_ptrs_in_encoder frames.
    let full = model.cfg.max_obj_ptrs_in_encoder;
    let steady: Vec<_> = samples.iter().filter(|x| x.frame > full).collect();
    let tracker_flat = steady
        .windows(2)
        .all(|w| w[0].tracker_bytes == w[1].tracker_bytes);
    let quarter = samples.iter().find(|x| x.frame >= args.flat_frames / 4);
    let rss_growth = match (
        quarter.and_then(|q| q.rss_mib),
        samples.last().and_then(|l| l.rss_mib),
    ) {
        (Some(a), Some(b)) => Some((b - a) / a),
        _ => None,
    };
    let rss_ok = rss_growth.is_none_or(|g| g < 0.05);
    outln!(
        "tracker memory constant after frame {full}: {}; RSS growth from frame {} to the end: {}: {}",
        if tracker_flat { "yes" } else { "NO" },
        quarter.map_or(0, |q| q.frame),
        rss_growth.map_or("n/a".into(), |g| format!("{:+.1} %", 100.0 * g)),
        if tracker_flat && rss_ok { "PASS" } else { "FAIL" }
    );
    Ok((!(tracker_flat && rss_ok)).then(|| "memory is not flat over the clip".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn json_file(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!(
            "gallop-bench-sam2-{}-{name}.json",
            std::process::id()
        ));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn python_median_drops_the_same_warmup_frames() {
        // Frame 1 (the smallest memory bank) is dropped as in the Rust timing.
        let p = json_file(
            "list",
            r#"{"per_frame_ms": [1.0, 2.0, 3.0, 10.0], "per_frame_ms_median": 2.5, "torch": "2.15"}"#,
        );
        let (m, torch) = python_median(&p, 1).unwrap();
        assert_eq!(m, 3.0);
        assert_eq!(torch.as_deref(), Some("2.15"));
        assert_eq!(python_median(&p, 0).unwrap().0, 2.5);
        // Only a median: taken as it is.
        let q = json_file("median", r#"{"per_frame_ms_median": 7.0}"#);
        assert_eq!(python_median(&q, 1).unwrap().0, 7.0);
        // Nothing usable: an error naming the file.
        let r = json_file("none", r#"{"per_frame_ms": [4.0]}"#);
        let e = python_median(&r, 1).unwrap_err().to_string();
        assert!(e.contains("none.json"), "{e}");
        for f in [p, q, r] {
            let _ = std::fs::remove_file(f);
        }
    }
}
