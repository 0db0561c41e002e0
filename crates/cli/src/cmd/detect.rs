//! `gallop detect`: the conductors found on frame 0 without a tap (issue 16). Everything is in
//! `gallop_detect`; this module reads the frames, prints the table and writes `detect.json`
//! and `detect.png`.

use super::common::JobArgs;
use super::out_dir::{OutDir, Replace, Request};
use anyhow::{bail, Context};
use gallop_capture::{Capture, Frame};
use gallop_detect::{DetectConfig, Detections, Label, DEFAULT_MOTION_FRAMES};
use gallop_pipeline::{analysed, DEFAULT_ANALYSIS_FPS};
use gallop_report::overlay;
use gallop_report::plot::PALETTE;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `gallop detect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The capture folder (capture.json, frames/ or video.mp4).
    pub capture: PathBuf,
    /// Analysed frames after frame 0 whose motion is looked at (galloping conductors move as
    /// one curve, trees sway locally, towers stand still).
    #[arg(long, default_value_t = DEFAULT_MOTION_FRAMES, value_name = "N")]
    pub motion_frames: usize,
    /// Frames per second analysed (which frames are the motion frames).
    #[arg(long, default_value_t = DEFAULT_ANALYSIS_FPS)]
    pub analysis_fps: f64,
    /// Where to write detect.json and detect.png.
    #[arg(long, default_value = "gallop-detect")]
    pub out: PathBuf,
    /// Replace an earlier gallop output in --out.
    #[arg(long)]
    pub force: bool,
}

/// What `detect_capture` found and how long it took.
pub struct Detected {
    /// The detections.
    pub detections: Detections,
    /// Frame 0 (for the picture).
    pub frame0: Frame,
    /// Reading the frames, seconds.
    pub decode_s: f64,
    /// The detector itself, seconds.
    pub detect_s: f64,
}

/// Checks `--motion-frames`.
pub fn check_motion_frames(n: usize) -> anyhow::Result<()> {
    if n == 0 {
        bail!(
            "--motion-frames 0: the detector needs at least 1 frame after frame 0 to tell conductors (moving as one curve) from trees and towers; the default is {DEFAULT_MOTION_FRAMES}"
        );
    }
    Ok(())
}

/// Reads frame 0 and the next `motion_frames` analysed frames of `capture` and detects.
pub fn detect_capture(
    capture: &Capture,
    motion_frames: usize,
    analysis_fps: f64,
) -> anyhow::Result<Detected> {
    check_motion_frames(motion_frames)?;
    let t0 = Instant::now();
    let fps = capture.meta.fps;
    let mut frames = capture
        .frames()?
        .keep(move |i| analysed(i, fps, analysis_fps));
    let mut read: Vec<Frame> = Vec::with_capacity(motion_frames + 1);
    for f in frames.by_ref().take(motion_frames + 1) {
        let f = f?;
        f.luma();
        read.push(f);
    }
    if read.is_empty() {
        bail!("{}: the capture has no frames", capture.dir.display());
    }
    let decode_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let detections = detect_frames(&read).with_context(|| format!("{}", capture.dir.display()))?;
    let detect_s = t1.elapsed().as_secs_f64();
    let frame0 = read.swap_remove(0);
    Ok(Detected {
        detections,
        frame0,
        decode_s,
        detect_s,
    })
}

/// The detector on `frames[0]`, with the frames after it as its motion (a capture's first
/// frames, or a live source's next ones).
pub fn detect_frames(frames: &[Frame]) -> anyhow::Result<gallop_detect::Detections> {
    let Some((first, motion)) = frames.split_first() else {
        bail!("no frames to detect on");
    };
    let lumas: Vec<&gallop_capture::LumaImage> = motion.iter().map(|f| f.luma()).collect();
    Ok(gallop_detect::detect(
        first.luma(),
        &lumas,
        &DetectConfig::default(),
    )?)
}

/// detect.json.
#[derive(Serialize)]
struct DetectFile<'a> {
    format: &'static str,
    capture: String,
    image_size_px: [u32; 2],
    motion_frames: usize,
    conductors: &'a [gallop_detect::Detection],
}

/// The table printed, one line per detection.
pub fn table(d: &Detections) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<5} {:<14} {:>4} {:>16} {:>8} {:>6} {:>7}  why",
        "name", "label", "subs", "tap (u, v) px", "width px", "conf", "span %"
    );
    for c in &d.conductors {
        let _ = writeln!(
            s,
            "{:<5} {:<14} {:>4} {:>16} {:>8.1} {:>6.2} {:>7.0}  {}",
            c.name,
            c.label.name(),
            c.sub_conductors,
            format!("({:.1}, {:.1})", c.tap_px[0], c.tap_px[1]),
            c.width_px,
            c.confidence,
            100.0 * c.features.span_frac,
            c.reason
        );
    }
    s
}

/// Writes detect.json and detect.png into `dir`.
pub fn write_files(dir: &Path, capture: &Path, found: &Detected) -> anyhow::Result<()> {
    let d = &found.detections;
    let file = DetectFile {
        format: "gallop-detect/1",
        capture: capture.display().to_string(),
        image_size_px: d.image_size,
        motion_frames: d.motion_frames,
        conductors: &d.conductors,
    };
    let json = dir.join("detect.json");
    std::fs::write(&json, serde_json::to_string_pretty(&file)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    let mut img = found.frame0.rgb8().into_owned();
    let mut phase = 0usize;
    for c in &d.conductors {
        let (color, thick) = match c.label {
            Label::Phase => {
                let (r, g, b) = PALETTE[phase % PALETTE.len()];
                phase += 1;
                ([r, g, b], 3)
            }
            Label::GroundWire => ([255, 255, 255], 3),
            Label::NotConductor => ([128, 128, 128], 1),
        };
        overlay::draw_polyline(&mut img, &c.centreline_px, color, thick);
        if c.label != Label::NotConductor {
            overlay::draw_marker(&mut img, c.tap_px, color, 6);
        }
    }
    let png = dir.join("detect.png");
    img.save(&png)
        .with_context(|| format!("writing {}", png.display()))?;
    Ok(())
}

/// Runs `gallop detect`.
pub fn run(args: Args) -> anyhow::Result<()> {
    check_motion_frames(args.motion_frames)?;
    let capture = Capture::open(&args.capture)?;
    let out = OutDir::create(&Request {
        option: "--out",
        path: &args.out,
        kind: "detect",
        replace: Replace::force(args.force),
        keep_clear_of: vec![("the capture folder", &args.capture)],
    })?;
    let found = detect_capture(&capture, args.motion_frames, args.analysis_fps)?;
    write_files(out.path(), &args.capture, &found)?;
    out.commit()?;
    out!("{}", table(&found.detections));
    let phases = found.detections.phases().count();
    outln!(
        "{phases} phase conductor(s); detection {:.2} s on {} motion frame(s) (reading the frames {:.2} s)",
        found.detect_s,
        found.detections.motion_frames,
        found.decode_s
    );
    outln!("wrote {}", args.out.join("detect.json").display());
    Ok(())
}

/// How near a --click or --reject must be to a detected conductor's line to mean it, px.
pub const SELECT_RADIUS_PX: f64 = 20.0;

/// `--auto`: the job with its taps made from the detections on `capture`'s frame 0: every
/// detected phase top down (less those `--reject` names), then each --click not within
/// [`SELECT_RADIUS_PX`] of one of them. Refuses when nothing is left to measure.
pub fn auto_job(job: &JobArgs, capture: &Capture) -> anyhow::Result<JobArgs> {
    let found = detect_capture(capture, job.motion_frames, job.pipeline.analysis_fps)?;
    let clicks = auto_clicks(
        job,
        &found.detections,
        &format!("frame 0 of {}", capture.dir.display()),
    )?;
    errln!(
        "--auto: measuring {} conductor(s) at {} (detection {:.2} s)",
        clicks.len(),
        taps_text(&clicks),
        found.detect_s
    );
    let mut out = job.clone();
    out.clicks = clicks;
    Ok(out)
}

/// The taps `--auto` makes of detections `d` (found on `on`, said in errors): every detected
/// phase, less those `--reject` removes, plus each `--click` that is not on a detected phase.
pub fn auto_clicks(job: &JobArgs, d: &Detections, on: &str) -> anyhow::Result<Vec<[f64; 2]>> {
    let phases: Vec<usize> = (0..d.conductors.len())
        .filter(|&i| d.conductors[i].label == Label::Phase)
        .collect();
    let is_phase = |c: &gallop_detect::Detection| c.label == Label::Phase;
    let mut keep = vec![true; d.conductors.len()];
    for r in &job.rejects {
        let Some(i) = d.near(*r, SELECT_RADIUS_PX, is_phase) else {
            bail!(
                "--reject {},{}: no detected phase conductor within {SELECT_RADIUS_PX:.0} px (detected: {})",
                r[0],
                r[1],
                listing(d)
            );
        };
        keep[i] = false;
    }
    let mut clicks: Vec<[f64; 2]> = phases
        .iter()
        .filter(|&&i| keep[i])
        .map(|&i| d.conductors[i].tap_px)
        .collect();
    for c in &job.clicks {
        match d.near(*c, SELECT_RADIUS_PX, is_phase) {
            // On a detected conductor: selects it (it is measured already), unless rejected.
            Some(i) if keep[i] => {}
            Some(_) => bail!(
                "--click {},{} is on a detected conductor that --reject removes; give one or the other",
                c[0],
                c[1]
            ),
            None => clicks.push(*c),
        }
    }
    if clicks.is_empty() {
        bail!(
            "--auto: no phase conductor was detected on {on} (and no --click adds one): nothing to measure; tap the conductors with --click U,V, or see `gallop detect` ({})",
            listing(d)
        );
    }
    Ok(clicks)
}

/// Taps as `(u, v), ...` for a log line.
pub fn taps_text(clicks: &[[f64; 2]]) -> String {
    clicks
        .iter()
        .map(|p| format!("({:.0}, {:.0})", p[0], p[1]))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The detections in a few words, for messages.
fn listing(d: &Detections) -> String {
    if d.conductors.is_empty() {
        return "nothing line-like".into();
    }
    let count = |l: Label| d.conductors.iter().filter(|c| c.label == l).count();
    format!(
        "{} phase(s), {} ground wire(s), {} not conductor(s)",
        count(Label::Phase),
        count(Label::GroundWire),
        count(Label::NotConductor)
    )
}
