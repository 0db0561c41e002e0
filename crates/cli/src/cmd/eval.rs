//! `gallop eval`: tracking and measurement scored against the simulator's truth (issue 4,
//! items 8 and 9). Everything is in `gallop_eval`; this module parses arguments, builds the
//! SAM2 method when a checkpoint is given, and prints.

use anyhow::{bail, Context};
use gallop_eval::{
    evaluate, EvalOptions, EvalProgress, EvalRequest, MakeFactory, ABLATION_PRESETS, CONDITIONS,
    DEFAULT_TAP_MISS_PX, METHOD_PRESETS, PARAM_PRESETS,
};
use gallop_pipeline::{RunConfig, DEFAULT_ANALYSIS_FPS};
use gallop_segment::SegmenterFactory;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::Mutex;

/// Arguments of `gallop eval`.
#[derive(Debug, clap::Args)]
#[command(after_help = after_help())]
pub struct Args {
    /// Simulator capture folders to score (with truth.json, masks/); without any, the
    /// built-in presets are rendered in memory.
    pub captures: Vec<PathBuf>,
    /// The ablation and sensitivity tables (paper Tables 7 and 8) instead of Tables 3 and 4.
    #[arg(long)]
    pub ablation: bool,
    /// Presets to evaluate instead of each table's own list, e.g. `table5-30,crossing`.
    #[arg(long, value_delimiter = ',', value_name = "A,B,...")]
    pub presets: Option<Vec<String>>,
    /// Seeds 1..=K per preset.
    #[arg(long, default_value_t = 1, value_name = "K")]
    pub seeds: u64,
    /// Clip length in video frames (default: each preset's, 500).
    #[arg(long, value_name = "N")]
    pub frames: Option<usize>,
    /// An official SAM2 checkpoint: adds a SAM2 row to Table 3 (slow on a CPU).
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// SAM2 config YAML for `--checkpoint` (default: recognised from the checkpoint).
    #[arg(long, value_name = "FILE")]
    pub sam2_config: Option<PathBuf>,
    /// Write every table and every clip's scores as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Frames per second analysed.
    #[arg(long, default_value_t = DEFAULT_ANALYSIS_FPS)]
    pub analysis_fps: f64,
    /// Monte-Carlo replicates of the 95 % intervals.
    #[arg(long, default_value_t = 200)]
    pub monte_carlo: usize,
    /// Prompt-accuracy taps per conductor per clip (0: skip).
    #[arg(long, default_value_t = 50)]
    pub prompt_taps: usize,
    /// Largest miss of the operator's taps in the main tables, px (uniform, seeded).
    #[arg(long, default_value_t = DEFAULT_TAP_MISS_PX)]
    pub tap_miss_px: f64,
    /// Exit with an error when a target fails.
    #[arg(long)]
    pub strict: bool,
    /// The trust table instead: nominal and misused captures (taps on trees, in reverse
    /// order, two on one conductor; range in mm or cm, pitch in radians, flipped yaw, span
    /// azimuth off, sensors covering 70 %) measured as `gallop measure` does, every value
    /// classed ok-and-right, ok-and-wrong or flagged against the truth.
    #[arg(long)]
    pub trust: bool,
    /// The automatic-detection table instead (issue 16): `gallop detect` on frame 0 and the
    /// first 25 motion frames of every preset (or --presets, --seeds, capture folders),
    /// scored against the true centrelines: phases found and missed, false conductors, labels,
    /// names out of order, time, and the targets.
    #[arg(long, conflicts_with_all = ["ablation", "trust", "checkpoint"])]
    pub detect: bool,
    /// Interval coverage instead (issue 12): only the parameter table, with the default
    /// line backend and no prompt trial, on the parameter presets (or --presets), and per
    /// preset and quantity the share of the 95 % intervals that hold the truth, against
    /// 93-99 % (use --seeds 20 or more).
    #[arg(long, conflicts_with_all = ["ablation", "trust", "detect", "checkpoint"])]
    pub intervals: bool,
}

fn after_help() -> String {
    let list = |v: &[&str]| v.join(", ");
    format!(
        "Default clips (500 frames, seed 1):\n  Table 3: {}\n  Table 4: {}\n  parameters: {}\n  --ablation: {}",
        list(METHOD_PRESETS),
        CONDITIONS
            .iter()
            .map(|(c, p)| format!("{c} = {p}"))
            .collect::<Vec<_>>()
            .join(", "),
        list(PARAM_PRESETS),
        list(ABLATION_PRESETS)
    )
}

fn sam2_method(args: &Args) -> anyhow::Result<Option<(String, MakeFactory)>> {
    let Some(ck) = &args.checkpoint else {
        if args.sam2_config.is_some() {
            bail!("--sam2-config goes with --checkpoint");
        }
        return Ok(None);
    };
    let loaded = match &args.sam2_config {
        Some(cfg) => {
            let c = gallop_sam2::Sam2Config::from_yaml_file(cfg)?;
            gallop_sam2::Sam2Factory::from_checkpoint(ck, &c)
        }
        None => gallop_sam2::Sam2Factory::from_official_checkpoint(ck),
    }
    .with_context(|| format!("loading {}", ck.display()))?;
    // One model for every clip; each clip gets its own factory (its own per-frame feature
    // cache, which is keyed by frame index and must not be shared between clips).
    let model = loaded.model().clone();
    let make: MakeFactory = Arc::new(move || {
        Ok(Box::new(gallop_sam2::Sam2Factory::from_model(
            model.clone(),
            Default::default(),
        )) as Box<dyn SegmenterFactory>)
    });
    Ok(Some(("SAM2".into(), make)))
}

/// `gallop eval --trust`: the cases one at a time (each writes a capture of a few hundred MB
/// into a scratch folder that is removed after it).
fn run_trust(args: &Args) -> anyhow::Result<()> {
    use gallop_eval::trust;
    let scratch = tempfile::Builder::new()
        .prefix("gallop-trust-")
        .tempdir()
        .context("cannot create a scratch folder for the trust cases")?;
    let _registered = crate::cleanup::register(scratch.path());
    let cases = trust::default_cases();
    let mut outcomes = Vec::new();
    for (i, case) in cases.iter().enumerate() {
        errln!(
            "[{}/{}] {} ({})",
            i + 1,
            cases.len(),
            case.name,
            case.preset
        );
        let o = trust::run_case(case, scratch.path(), args.seeds.max(1))
            .map_err(|e| anyhow::anyhow!("trust case `{}`: {e}", case.name))?;
        outcomes.push(o);
    }
    out!("{}", trust::to_text(&outcomes));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&outcomes)? + "\n";
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.strict && !trust::passes(&outcomes) {
        bail!("gallop eval --trust: a target failed (see the table)");
    }
    Ok(())
}

/// `gallop eval --detect`: the scenes one after the other (so that one scene's detection time
/// is not another's load), a line on standard error as each is done.
fn run_detect(args: &Args) -> anyhow::Result<()> {
    use gallop_eval::detect::{evaluate_detect, DetectRequest};
    check_analysis_fps(args.analysis_fps)?;
    let req = DetectRequest {
        presets: args.presets.clone(),
        seeds: args.seeds,
        captures: args.captures.clone(),
        analysis_fps: args.analysis_fps,
    };
    check_json_path(args)?;
    let started = std::time::Instant::now();
    let report = evaluate_detect(&req, &|done, total, scene, r| match r {
        Ok(row) => errln!(
            "[{done}/{total}] {scene}: {} of {} phase(s) found, {} false, {:.2} s",
            row.score.found,
            row.score.phases,
            row.score.false_conductors.len(),
            row.detect_s
        ),
        Err(why) => errln!("[{done}/{total}] {scene}: FAILED: {why}"),
    })?;
    out!("{}", report.to_text());
    outln!(
        "\ngallop eval --detect: {} scene(s) in {:.0} s",
        report.rows.len(),
        started.elapsed().as_secs_f64()
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)? + "\n";
        super::out_dir::write_file_atomic("--json", path, text.as_bytes())?;
        outln!("wrote {}", path.display());
    }
    if !report.failed.is_empty() {
        bail!("{} scene(s) could not be evaluated", report.failed.len());
    }
    if args.strict {
        let failed = report.targets.iter().filter(|t| !t.pass).count();
        if failed > 0 {
            bail!("{failed} target check(s) failed (--strict)");
        }
    }
    Ok(())
}

fn check_analysis_fps(fps: f64) -> anyhow::Result<()> {
    if !(fps.is_finite() && fps > 0.0) {
        bail!("--analysis-fps = {fps} must be a number > 0");
    }
    Ok(())
}

/// Checked before minutes of evaluation rather than after.
fn check_json_path(args: &Args) -> anyhow::Result<()> {
    if let Some(path) = &args.json {
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
        if path.is_dir() || parent.is_some_and(|p| !p.is_dir()) {
            bail!(
                "--json {}: {}; give a file in an existing folder",
                path.display(),
                if path.is_dir() {
                    "is a folder"
                } else {
                    "its folder does not exist"
                }
            );
        }
    }
    Ok(())
}

/// Runs `gallop eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.trust {
        return run_trust(&args);
    }
    if args.detect {
        return run_detect(&args);
    }
    check_analysis_fps(args.analysis_fps)?;
    if args.monte_carlo < 20 {
        bail!("--monte-carlo = {} must be at least 20", args.monte_carlo);
    }
    let mut base = RunConfig {
        analysis_fps: args.analysis_fps,
        ..RunConfig::default()
    };
    base.measure.monte_carlo = args.monte_carlo;
    let req = EvalRequest {
        presets: args.presets.clone(),
        seeds: args.seeds,
        frames: args.frames,
        captures: args.captures.clone(),
        ablation: args.ablation,
        intervals: args.intervals,
        extra_methods: sam2_method(&args)?.into_iter().collect(),
        base,
        tap_miss_px: args.tap_miss_px,
        options: EvalOptions {
            prompt_taps: if args.intervals { 0 } else { args.prompt_taps },
            ..EvalOptions::default()
        },
    };
    check_json_path(&args)?;
    let started = std::time::Instant::now();
    let view = ProgressView::new();
    let report = evaluate(&req, &|p| view.show(p))?;
    view.finish();
    out!("{}", report.to_text());
    outln!(
        "\ngallop eval: {} clip(s) in {:.0} s",
        report.clips.len(),
        started.elapsed().as_secs_f64()
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        super::out_dir::write_file_atomic("--json", path, text.as_bytes())?;
        outln!("wrote {}", path.display());
    }
    if !report.failed_clips.is_empty() {
        bail!(
            "{} clip(s) could not be evaluated",
            report.failed_clips.len()
        );
    }
    if args.strict {
        let failed = report.targets.iter().filter(|t| !t.pass).count();
        if failed > 0 {
            bail!("{failed} target check(s) failed (--strict)");
        }
    }
    Ok(())
}

/// `gallop eval`'s progress on standard error: on a terminal a bar per clip in flight and one
/// for the clips done; elsewhere (a log file, CI) plain lines: each clip's start, its quarters
/// and its end.
struct ProgressView {
    /// The bars, on a terminal.
    bars: Option<Bars>,
    /// Per clip in flight (plain lines): the last quarter reported.
    quarters: Mutex<HashMap<String, usize>>,
}

struct Bars {
    multi: MultiProgress,
    clips: ProgressBar,
    running: Mutex<HashMap<String, ProgressBar>>,
}

impl ProgressView {
    fn new() -> Self {
        let bars = std::io::stderr().is_terminal().then(|| {
            let multi = MultiProgress::new();
            let clips = multi.add(ProgressBar::new(0));
            clips.set_style(
                ProgressStyle::with_template("eval [{bar:40}] {pos}/{len} clips, {elapsed}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> "),
            );
            Bars {
                multi,
                clips,
                running: Mutex::new(HashMap::new()),
            }
        });
        ProgressView {
            bars,
            quarters: Mutex::new(HashMap::new()),
        }
    }

    fn show(&self, p: EvalProgress<'_>) {
        match p {
            EvalProgress::Planned { clips } => {
                if let Some(b) = &self.bars {
                    b.clips.set_length(clips as u64);
                }
            }
            EvalProgress::Started { clip, frames } => self.started(&clip.to_string(), frames),
            EvalProgress::Frame { clip, done, frames } => {
                self.frame(&clip.to_string(), done, frames)
            }
            EvalProgress::Finished {
                done,
                total,
                clip,
                result,
            } => {
                let line = match result {
                    Ok(c) => format!(
                        "[{done}/{total}] {clip}: {} analysed frames, {} run(s), {:.1} s",
                        c.analysed_frames,
                        c.runs.len(),
                        c.seconds
                    ),
                    Err(e) => format!("[{done}/{total}] {clip}: FAILED: {e}"),
                };
                self.finished(&clip.to_string(), done, total, &line);
            }
        }
    }

    fn started(&self, clip: &str, frames: usize) {
        match &self.bars {
            Some(b) => {
                let bar = b
                    .multi
                    .insert_before(&b.clips, ProgressBar::new(frames as u64));
                bar.set_style(
                    ProgressStyle::with_template(&format!(
                        "{clip:<28} [{{bar:30}}] {{pos}}/{{len}} frames, eta {{eta}}"
                    ))
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> "),
                );
                lock(&b.running).insert(clip.to_string(), bar);
            }
            None => {
                errln!("{clip}: started, {frames} frames to analyse");
                lock(&self.quarters).insert(clip.to_string(), 0);
            }
        }
    }

    fn frame(&self, clip: &str, done: usize, frames: usize) {
        match &self.bars {
            Some(b) => {
                if let Some(bar) = lock(&b.running).get(clip) {
                    bar.set_position(done as u64);
                }
            }
            None => {
                let quarter = (4 * done).checked_div(frames).unwrap_or(0);
                let mut q = lock(&self.quarters);
                let last = q.entry(clip.to_string()).or_insert(0);
                if (1..4).contains(&quarter) && quarter > *last {
                    *last = quarter;
                    errln!("{clip}: {done}/{frames} frames");
                }
            }
        }
    }

    fn finished(&self, clip: &str, done: usize, total: usize, line: &str) {
        match &self.bars {
            Some(b) => {
                if let Some(bar) = lock(&b.running).remove(clip) {
                    bar.finish_and_clear();
                    b.multi.remove(&bar);
                }
                b.clips.set_length(total as u64);
                b.clips.set_position(done as u64);
                // Printed above the bars; on a terminal a failed write has nowhere to go.
                let _ = b.multi.println(line);
            }
            None => {
                lock(&self.quarters).remove(clip);
                errln!("{line}");
            }
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bars {
            b.clips.finish_and_clear();
            let _ = b.multi.clear();
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panicking clip thread leaves the map usable.
    m.lock().unwrap_or_else(|p| p.into_inner())
}
