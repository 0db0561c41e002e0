//! `gallop bench accuracy`: pixels-to-metres accuracy, the paper's Table 5 and more. The
//! bench is [`gallop_eval::accuracy`] (rows, seeds, statistics, targets); this module parses
//! arguments, runs it on the worker threads asked for, prints its tables and draws the
//! amplitude error against elevation as a PNG (the paper's Figure 6).

use anyhow::{bail, Context, Result};
use gallop_eval::accuracy::{self, Row, RowStats, Settings};
use gallop_report::plot::{Chart, Series, PALETTE};
use std::path::PathBuf;

/// Arguments of `gallop bench accuracy`.
#[derive(clap::Args)]
pub struct Args {
    /// Seeds per row (the paper's Table 5 is one run; 20 give a mean and a coverage).
    #[arg(long, default_value_t = 20)]
    seeds: u64,
    /// Frames per clip at the scene's 25 fps.
    #[arg(long, default_value_t = 500)]
    frames: usize,
    /// Analysis frame rate (frames are subsampled to it, as `gallop measure` does).
    #[arg(long, default_value_t = 12.5)]
    analysis_fps: f64,
    /// Gaussian noise added to the truth centrelines' v coordinate, pixels.
    #[arg(long, default_value_t = 0.3)]
    pixel_noise: f64,
    /// Monte-Carlo replicates for the span-plane intervals.
    #[arg(long, default_value_t = 100)]
    replicates: usize,
    /// Only rows whose name contains this text.
    #[arg(long)]
    rows: Option<String>,
    /// Where to draw the error-against-elevation chart.
    #[arg(long, default_value = "bench-accuracy.png")]
    png: PathBuf,
    /// Also write the per-row statistics as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

/// Runs `gallop bench accuracy`.
pub fn run(args: Args) -> Result<()> {
    if args.seeds == 0
        || args.frames < 50
        || args.analysis_fps.is_nan()
        || args.analysis_fps <= 0.0
        || args.pixel_noise < 0.0
    {
        bail!("need --seeds >= 1, --frames >= 50, --analysis-fps > 0 and --pixel-noise >= 0");
    }
    let selected: Vec<Row> = accuracy::rows()
        .into_iter()
        .filter(|r| {
            args.rows
                .as_ref()
                .is_none_or(|f| r.name.contains(f.as_str()))
        })
        .collect();
    if selected.is_empty() {
        bail!(
            "--rows {:?} matches no row; rows: {}",
            args.rows,
            accuracy::rows()
                .iter()
                .map(|r| r.name)
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    errln!(
        "gallop bench accuracy: {} rows x {} seeds, {} frames at 25 fps analysed at {} fps, {} px noise, {} replicates, {threads} threads",
        selected.len(),
        args.seeds,
        args.frames,
        args.analysis_fps,
        args.pixel_noise,
        args.replicates
    );
    let settings = Settings {
        seeds: args.seeds,
        frames: args.frames,
        analysis_fps: args.analysis_fps,
        pixel_noise: args.pixel_noise,
        replicates: args.replicates,
    };
    let start = std::time::Instant::now();
    let stats = accuracy::run(&settings, &selected, threads, &|d, total| {
        if d.is_multiple_of(10) || d == total {
            errln!("  {d}/{total} runs, {:.0} s", start.elapsed().as_secs_f64());
        }
    })?;
    out!(
        "{}",
        accuracy::tables_text(&settings, &selected, &stats, start.elapsed().as_secs_f64())
    );
    draw(&args, &stats)?;
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&stats)?;
        super::super::out_dir::write_file_atomic("--json", path, (text + "\n").as_bytes())?;
        outln!("per-row statistics: {}", path.display());
    }
    Ok(())
}

/// The amplitude error against elevation, as a PNG (the paper's Figure 6).
fn draw(args: &Args, stats: &[RowStats]) -> Result<()> {
    let elev: Vec<&RowStats> = stats
        .iter()
        .filter(|s| s.row.starts_with("elevation"))
        .collect();
    if elev.is_empty() {
        return Ok(());
    }
    let mut chart = Chart::new(
        "Galloping amplitude error vs camera elevation (true 2.0 m)",
        "camera elevation (deg)",
        "mean |amplitude error| (m)",
    );
    for (i, name) in [
        "pixel (no perspective correction)",
        "ipm-elt (paper's method)",
        "span-plane (exact geometry)",
    ]
    .iter()
    .enumerate()
    {
        chart.series.push(Series {
            name: (*name).into(),
            points: elev
                .iter()
                .map(|s| (s.elevation_deg, s.amplitude[i].mean_abs()))
                .collect(),
            color: PALETTE[i],
            // ipm-elt as points: where it agrees with span-plane its line would hide under it.
            markers: i == 1,
        });
    }
    for (i, (name, f)) in [
        (
            "paper: without IPM",
            (|s: &RowStats| s.paper_without_ipm_m) as fn(&RowStats) -> Option<f64>,
        ),
        ("paper: IPM + ELT", |s: &RowStats| s.paper_ipm_elt_m),
    ]
    .into_iter()
    .enumerate()
    {
        chart.series.push(Series {
            name: name.into(),
            points: elev
                .iter()
                .filter_map(|s| f(s).map(|v| (s.elevation_deg, v)))
                .collect(),
            color: PALETTE[3 + i],
            markers: true,
        });
    }
    chart.x_range = Some((10.0, 65.0));
    chart
        .write_png(&args.png)
        .with_context(|| format!("drawing {}", args.png.display()))?;
    outln!("chart: {}", args.png.display());
    Ok(())
}
