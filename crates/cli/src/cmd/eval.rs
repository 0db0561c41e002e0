//! `gallop eval`: tracking and measurement scored against the simulator's truth (issue 4,
//! items 8 and 9). Everything is in `gallop_eval`; this module parses arguments, builds the
//! SAM2 method when a checkpoint is given, and prints.

use anyhow::{bail, Context};
use gallop_eval::{
    evaluate, EvalOptions, EvalRequest, MakeFactory, ABLATION_PRESETS, CONDITIONS,
    DEFAULT_TAP_MISS_PX, METHOD_PRESETS, PARAM_PRESETS,
};
use gallop_pipeline::{RunConfig, DEFAULT_ANALYSIS_FPS};
use gallop_segment::SegmenterFactory;
use std::path::PathBuf;
use std::sync::Arc;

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

/// Runs `gallop eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.analysis_fps.is_finite() && args.analysis_fps > 0.0) {
        bail!(
            "--analysis-fps = {} must be a number > 0",
            args.analysis_fps
        );
    }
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
        extra_methods: sam2_method(&args)?.into_iter().collect(),
        base,
        tap_miss_px: args.tap_miss_px,
        options: EvalOptions {
            prompt_taps: args.prompt_taps,
            ..EvalOptions::default()
        },
    };
    let started = std::time::Instant::now();
    let report = evaluate(&req, &|done, total, clip, r| match r {
        Ok(c) => eprintln!(
            "[{done}/{total}] {clip}: {} analysed frames, {} run(s), {:.1} s",
            c.analysed_frames,
            c.runs.len(),
            c.seconds
        ),
        Err(e) => eprintln!("[{done}/{total}] {clip}: FAILED: {e}"),
    })?;
    print!("{}", report.to_text());
    println!(
        "\ngallop eval: {} clip(s) in {:.0} s",
        report.clips.len(),
        started.elapsed().as_secs_f64()
    );
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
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
