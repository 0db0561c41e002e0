//! `gallop bench`: benchmarks that print a table. Speed is compared as ratios within one run,
//! never asserted in a unit test (the machines are noisy).

mod accuracy;
mod measure;
mod monitor;
mod render;
mod sam2;
mod serve;
mod track;

use clap::Subcommand;

/// Arguments of `gallop bench`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Which,
}

#[derive(Subcommand)]
enum Which {
    /// Rendering speed of the simulator (frames/s at 1280x720).
    Render(render::Args),
    /// Pixels-to-metres accuracy on simulator truth centrelines (the paper's Table 5 and more).
    Accuracy(accuracy::Args),
    /// Tracking throughput: analysed frames per second per conductor, decoded frame to centreline.
    Track(track::Args),
    /// SAM2 predictor speed and memory.
    Sam2(sam2::Args),
    /// `gallop measure` end to end: wall, real-time factor, CPU, RSS and stage times, from PNG
    /// frames and from an H.264 video.mp4.
    Measure(measure::Args),
    /// `gallop monitor` over a long simulated stream in accelerated time: RSS flat, estimate
    /// latency, no drift.
    Monitor(monitor::Args),
    /// `gallop serve` against its targets: a tap's answer, overlay latency, the link it needs.
    Serve(serve::Args),
}

/// Runs `gallop bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.which {
        Which::Render(a) => render::run(a),
        Which::Accuracy(a) => accuracy::run(a),
        Which::Track(a) => track::run(a),
        Which::Sam2(a) => sam2::run(a),
        Which::Measure(a) => measure::run(a),
        Which::Monitor(a) => monitor::run(a),
        Which::Serve(a) => serve::run(a),
    }
}
