//! `gallop bench measure`: `gallop measure`'s own path, end to end, on a simulated capture
//! stored as a field camera would store it: PNG frames, and an H.264 `video.mp4`.
//!
//! Each measurement runs in a child process (`gallop bench measure --child-timing FILE --
//! <gallop measure arguments>`), so its CPU time (ffmpeg's included) and peak RSS are its own.
//! Memory flatness compares the peak RSS of the clip with that of its first half; the overlays'
//! cost compares the run with one that writes none.

use super::super::measure::{measure_to_dir_timed, MeasureTiming};
use super::super::out_dir::Scratch;
use anyhow::{bail, ensure, Context};
use gallop_capture::names;
use gallop_eval::{Operator, Sighting};
use gallop_sim::{write_capture, Scene, Simulation, WriteOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Clip seconds per wall second `gallop measure` must reach.
const TARGET_REALTIME: f64 = 10.0;
/// Share of a run the overlays may cost (their CPU time over the run's).
const OVERLAY_SHARE_MAX: f64 = 0.10;
/// Peak memory may grow by at most this much from the half clip to the whole...
const RSS_GROWTH_ABS_MB: f64 = 8.0;
/// ...or this fraction of the half clip's peak, whichever is larger (allocator noise).
const RSS_GROWTH_REL: f64 = 0.05;

/// Arguments of `gallop bench measure`.
#[derive(clap::Args)]
pub struct Args {
    /// Simulator preset (its phases are tapped as `gallop demo` taps them).
    #[arg(long, default_value = "lianyungang")]
    preset: String,
    /// Scene seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Clip length, seconds (at least 4: its first half is measured too).
    #[arg(long, default_value_t = 12.0)]
    seconds: f64,
    /// H.264 bit rate of video.mp4 (a field camera's 2-8 Mbit/s), as ffmpeg's `-b:v` takes it.
    #[arg(long, default_value = "4M")]
    bitrate: String,
    /// Also measure the PNG clip with the conductors tracked one at a time.
    #[arg(long)]
    compare_serial: bool,
    /// Keep the captures and outputs in this folder (default: a temporary folder).
    #[arg(long, value_name = "DIR")]
    keep: Option<PathBuf>,
    /// Child mode: run the `gallop measure` arguments after `--` and write the timing here.
    #[arg(long, hide = true, value_name = "FILE")]
    child_timing: Option<PathBuf>,
    /// Child mode: track the conductors one at a time.
    #[arg(long, hide = true)]
    child_serial: bool,
    /// Child mode: `gallop measure`'s arguments.
    #[arg(last = true, hide = true)]
    measure_args: Vec<String>,
}

/// `gallop measure`'s arguments, parsed as the command parses them.
#[derive(clap::Parser)]
#[command(name = "gallop measure")]
struct MeasureCli {
    #[command(flatten)]
    args: super::super::measure::Args,
}

/// What a child measurement reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ChildReport {
    timing: MeasureTiming,
    /// gallop's CPU time (all threads), seconds.
    cpu_s: f64,
    /// Its children's (ffmpeg's) CPU time, seconds.
    child_cpu_s: f64,
    /// Peak resident set size, MB.
    peak_rss_mb: f64,
}

/// One measured row.
struct Row {
    label: String,
    clip_s: f64,
    r: ChildReport,
}

/// Runs `gallop bench measure`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(out) = &args.child_timing {
        return child(out, args.child_serial, &args.measure_args);
    }
    ensure!(
        // The first half is measured too, and a measurement needs 16 analysed frames: at
        // the default 12.5 fps that is 1.3 s, so a half of 2 s.
        args.seconds.is_finite() && args.seconds >= 4.0,
        "--seconds must be at least 4 (the bench also measures the clip's first half, which needs 16 analysed frames), got {}",
        args.seconds
    );
    // As before, a re-run with --keep replaces its own earlier folder (and now only that).
    let mut scratch = Scratch::new(
        args.keep.as_deref(),
        "--keep",
        "bench measure --keep",
        "gallop-bench-measure-",
    )?;
    let work = scratch.path().to_path_buf();
    let mut scene = Scene::preset(&args.preset, args.seed)?;
    scene.frames = (args.seconds * scene.fps).round() as usize;
    let sim = Simulation::new(&scene)?;
    // Tapped as `gallop demo` taps: 6 px below each phase at 40 % of the width.
    let op = Operator::demo(6.0).taps(&Sighting::of_simulation(&sim));
    let (Some(laser_tap), true) = (op.laser_tap, op.untapped.is_empty()) else {
        bail!(
            "preset `{}`: a phase is not visible on frame 0",
            args.preset
        );
    };
    let cam = sim.meta().camera;
    let (n, half) = (sim.frame_count(), sim.frame_count() / 2);
    let clip_s = n as f64 / scene.fps;
    outln!(
        "gallop bench measure: {} (seed {}), {} conductors, {}x{}, {clip_s:.1} s at {} fps ({n} frames)",
        args.preset,
        args.seed,
        op.taps.clicks_px.len(),
        cam.width,
        cam.height,
        scene.fps
    );
    let t = Instant::now();
    let png = work.join("png");
    let opts = WriteOptions {
        overwrite: true,
        masks: false,
        grey: false,
    };
    write_capture(&sim, &png, &opts, &mut |_, _| {})?;
    let png_half = work.join("png-half");
    half_capture(&png, &png_half, half)?;
    let (video, video_half) = (work.join("video"), work.join("video-half"));
    encode_video(&png, &video, scene.fps, n, &args.bitrate)?;
    encode_video(&png, &video_half, scene.fps, half, &args.bitrate)?;
    outln!(
        "captures written in {:.1} s (not timed): PNG frames, and video.mp4 as H.264 yuv420p at {}",
        t.elapsed().as_secs_f64(),
        args.bitrate
    );

    let mut measure_args: Vec<String> = Vec::new();
    for c in &op.taps.clicks_px {
        measure_args.extend(["--click".into(), format!("{},{}", c[0], c[1])]);
    }
    measure_args.extend(["--laser-conductor".into(), laser_tap.to_string()]);
    if !op.plane_offsets_m.is_empty() {
        let o: Vec<String> = op.plane_offsets_m.iter().map(|v| v.to_string()).collect();
        measure_args.push(format!("--plane-offsets-m={}", o.join(",")));
    }
    let run = |label: &str, cap: &Path, clip_s: f64, extra: &[&str], serial: bool| {
        let out = work.join(format!("out-{}", label.replace([' ', ','], "-")));
        let r = spawn_child(cap, &out, &measure_args, extra, serial)?;
        anyhow::Ok(Row {
            label: label.to_string(),
            clip_s,
            r,
        })
    };
    let half_s = half as f64 / scene.fps;
    let mut rows = Vec::new();
    for (name, dir, dir_half) in [("PNG", &png, &png_half), ("video", &video, &video_half)] {
        rows.push(run(name, dir, clip_s, &[], false)?);
        rows.push(run(
            &format!("{name}, no overlays"),
            dir,
            clip_s,
            &["--overlay-every", "0"],
            false,
        )?);
        rows.push(run(
            &format!("{name}, first half"),
            dir_half,
            half_s,
            &[],
            false,
        )?);
    }
    if args.compare_serial {
        rows.push(run("PNG, one thread", &png, clip_s, &[], true)?);
    }
    if args.keep.is_some() {
        // Kept even when a target is missed below: that is when it is looked at.
        outln!(
            "captures and outputs kept in {}",
            scratch.commit()?.display()
        );
    }
    print_table(&rows);
    let pass = print_verdicts(&rows);
    outln!(
        "wall = the measure command from opening the capture to its last file (process start \
         excluded); CPU = gallop's threads plus ffmpeg's; decode runs on its own thread and \
         overlaps tracking (wait = the part tracking waited for); overlays are drawn on the run's \
         thread (sinks) and encoded on their own (ovl write). The machine is shared: wall time \
         is what it gave this run, 'free' = the factor if both cores were free (clip x 2 / CPU)."
    );
    ensure!(pass, "gallop bench measure: target missed (see the table)");
    Ok(())
}

/// The first `frames` frames of a PNG capture, hard-linked (or copied) into `dir`.
fn half_capture(src: &Path, dir: &Path, frames: usize) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir.join(names::FRAMES))?;
    for f in [names::META, names::SENSORS] {
        std::fs::copy(src.join(f), dir.join(f)).with_context(|| format!("copying {f}"))?;
    }
    for i in 0..frames {
        let (a, b) = (
            gallop_capture::frames::frame_path(src, i),
            gallop_capture::frames::frame_path(dir, i),
        );
        if std::fs::hard_link(&a, &b).is_err() {
            std::fs::copy(&a, &b).with_context(|| format!("copying {}", a.display()))?;
        }
    }
    Ok(())
}

/// Encodes the first `frames` PNG frames of `src` as `dir/video.mp4`, as a field camera
/// would: H.264, yuv420p, at `bitrate` (lossy).
fn encode_video(
    src: &Path,
    dir: &Path,
    fps: f64,
    frames: usize,
    bitrate: &str,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    for f in [names::META, names::SENSORS] {
        std::fs::copy(src.join(f), dir.join(f)).with_context(|| format!("copying {f}"))?;
    }
    let status = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-nostdin",
            "-y",
            "-framerate",
            &fps.to_string(),
            "-i",
        ])
        .arg(src.join(names::FRAMES).join("%06d.png"))
        .args([
            "-frames:v",
            &frames.to_string(),
            "-c:v",
            "libx264",
            "-preset",
            "veryfast",
        ])
        .args(["-b:v", bitrate, "-pix_fmt", "yuv420p"])
        .arg(dir.join(names::VIDEO))
        .status()
        .context("cannot run ffmpeg to encode video.mp4 (install ffmpeg)")?;
    ensure!(
        status.success(),
        "ffmpeg could not encode video.mp4 ({status})"
    );
    Ok(())
}

/// Measures `capture` in a child process and reads its report.
fn spawn_child(
    capture: &Path,
    out: &Path,
    measure_args: &[String],
    extra: &[&str],
    serial: bool,
) -> anyhow::Result<ChildReport> {
    let timing = out.with_extension("json");
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.args(["bench", "measure", "--child-timing"])
        .arg(&timing);
    if serial {
        cmd.arg("--child-serial");
    }
    cmd.arg("--").arg(capture).args(measure_args).args(extra);
    cmd.arg("--out").arg(out).arg("--force");
    let o = cmd
        .output()
        .context("cannot run gallop for a child measurement")?;
    ensure!(
        o.status.success(),
        "the measurement of {} failed:\n{}",
        capture.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(&timing)
        .with_context(|| format!("reading {}", timing.display()))?;
    Ok(serde_json::from_str(&text)?)
}

/// Child mode: one `gallop measure`, then its timing and resources into `out`.
fn child(out: &Path, serial: bool, measure_args: &[String]) -> anyhow::Result<()> {
    use clap::Parser;
    let cli = MeasureCli::try_parse_from(
        std::iter::once("gallop measure".to_string()).chain(measure_args.iter().cloned()),
    )?;
    let (_, timing) = measure_to_dir_timed(&cli.args, |c| {
        if serial {
            c.session.parallel = false;
        }
    })?;
    let (cpu_s, child_cpu_s) = cpu_times_s().context("reading /proc/self/stat")?;
    let report = ChildReport {
        timing,
        cpu_s,
        child_cpu_s,
        peak_rss_mb: gallop_eval::perf::rss_mb().map_or(f64::NAN, |r| r.0),
    };
    std::fs::write(out, serde_json::to_string(&report)?)?;
    Ok(())
}

/// This process's CPU time and that of its waited-for children (user + system), seconds.
fn cpu_times_s() -> Option<(f64, f64)> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name: utime, stime, cutime, cstime are 12-15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<f64> = rest
        .split_whitespace()
        .skip(11)
        .take(4)
        .map(|v| v.parse().ok())
        .collect::<Option<_>>()?;
    // /proc reports in USER_HZ, which is 100 on every Linux ABI.
    (f.len() == 4).then(|| ((f[0] + f[1]) / 100.0, (f[2] + f[3]) / 100.0))
}

fn print_table(rows: &[Row]) {
    outln!(
        "{:<22} {:>6} {:>6} {:>5} {:>6} {:>5} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}",
        "source", "wall s", "x real", "free", "CPU s", "RSS", "decode", "wait", "track",
        "contr", "stab", "stage4", "sinks", "ovl wr", "report", "frames"
    );
    for row in rows {
        let (r, t) = (&row.r, &row.r.timing);
        let cpu = r.cpu_s + r.child_cpu_s;
        outln!(
            "{:<22} {:>6.2} {:>6.1} {:>5.1} {:>6.2} {:>5.0} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6}",
            row.label,
            t.wall_s,
            row.clip_s / t.wall_s,
            row.clip_s * 2.0 / cpu,
            cpu,
            r.peak_rss_mb,
            t.run.decode_s,
            t.run.decode_wait_s,
            t.run.track_s - t.run.contour_s,
            t.run.contour_s,
            t.run.stabilise_s,
            t.run.measure_s,
            t.run.sinks_s + t.overlay_wait_s,
            t.overlay_write_s,
            t.report_s,
            t.run.frames
        );
    }
    outln!(
        "(seconds; RSS = peak MB; track = Run::push less the contour fits: prompts, trackers, \
         occlusion; contr = contour fits; stab = measuring camera shake, beside the trackers on \
         the pool; stage4 = pixels to metres and the parameters)"
    );
}

/// Prints the targets per source; whether all passed.
fn print_verdicts(rows: &[Row]) -> bool {
    let find = |l: &str| rows.iter().find(|r| r.label == l);
    let verdict = |ok: bool| if ok { "PASS" } else { "FAIL" };
    let mut pass = true;
    outln!(
        "{:<46} {:>10} {:>10} {:>6}",
        "target",
        "measured",
        "limit",
        "result"
    );
    for name in ["PNG", "video"] {
        let (Some(full), Some(bare), Some(half)) = (
            find(name),
            find(&format!("{name}, no overlays")),
            find(&format!("{name}, first half")),
        ) else {
            continue;
        };
        let factor = full.clip_s / full.r.timing.wall_s;
        let cpu = |r: &Row| r.r.cpu_s + r.r.child_cpu_s;
        let share = (cpu(full) - cpu(bare)) / cpu(full);
        let wall_share = (full.r.timing.wall_s - bare.r.timing.wall_s) / full.r.timing.wall_s;
        let (h, f) = (half.r.peak_rss_mb, full.r.peak_rss_mb);
        let limit = h + RSS_GROWTH_ABS_MB.max(RSS_GROWTH_REL * h);
        let checks = [
            (
                format!("{name}: real-time factor (clip s / wall s)"),
                format!("{factor:.1}"),
                format!(">= {TARGET_REALTIME:.0}"),
                factor >= TARGET_REALTIME,
            ),
            (
                format!("{name}: overlays' share of the CPU time"),
                format!("{:.1} %", 100.0 * share),
                format!("< {:.0} %", 100.0 * OVERLAY_SHARE_MAX),
                share < OVERLAY_SHARE_MAX,
            ),
            (
                format!(
                    "{name}: peak RSS, {:.0} s clip vs first half, MB",
                    full.clip_s
                ),
                format!("{f:.0} / {h:.0}"),
                format!("<= {limit:.0}"),
                f <= limit,
            ),
        ];
        for (what, got, lim, ok) in checks {
            outln!("{what:<46} {got:>10} {lim:>10} {:>6}", verdict(ok));
            pass &= ok;
        }
        outln!(
            "{:<46} {:>10}",
            format!("{name}: overlays' share of the wall time"),
            format!("{:.1} %", 100.0 * wall_share)
        );
    }
    pass
}
