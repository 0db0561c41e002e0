//! `gallop`: the command line. It only parses arguments and wires the crates together; every
//! subcommand lives in its own module under `cmd/`.

// First: its macros (`outln!`, `errln!`) are used by the modules below.
#[macro_use]
mod out;
mod cleanup;
mod cmd;
mod malloc;

use clap::{Parser, Subcommand};

/// Measures the galloping of overhead power lines from video.
#[derive(Parser)]
#[command(name = "gallop", version, about, long_about = None, after_help = cmd::verdict::EXIT_CODES)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write a simulated capture with exact ground truth.
    Simulate(cmd::simulate::Args),
    /// Measure amplitude, frequency and spacing from a capture, starting from taps on frame 0.
    #[command(after_help = cmd::verdict::EXIT_CODES)]
    Measure(cmd::measure::Args),
    /// Find the conductors on frame 0 by themselves: phases, ground wire, and what is not a
    /// conductor (prints a table, writes detect.json and detect.png).
    Detect(cmd::detect::Args),
    /// Measure live: a stream, a camera, a capture folder or the simulator, a rolling estimate
    /// every few seconds, alarms.
    #[command(after_help = cmd::verdict::EXIT_CODES)]
    Monitor(Box<cmd::monitor::Args>),
    /// Turn a recording (any video the ffmpeg tool reads) and its sensor log into a capture.
    Import(cmd::import::Args),
    /// Score tracking and measurement against simulator truth.
    Eval(cmd::eval::Args),
    /// Simulate a built-in scene, tap its conductors, measure, and compare with the truth.
    #[command(after_help = cmd::verdict::EXIT_CODES)]
    Demo(cmd::demo::Args),
    /// Benchmarks that print tables (speed, accuracy).
    Bench(cmd::bench::Args),
    /// SAM2 tools (reference runs for parity checks).
    Sam2(cmd::sam2::Args),
    /// The operator's web terminal for the field tablet: choose a capture or upload a
    /// recording, tap the conductors, watch the tracking and the results.
    Serve(cmd::serve::Args),
}

fn main() -> std::process::ExitCode {
    malloc::keep_freed_memory_mapped();
    let cli = Cli::parse();
    if let Err(e) = cleanup::install() {
        errln!("warning: cannot handle SIGINT/SIGTERM ({e}); an interrupted run may leave its temporary folder");
    }
    let result = match cli.command {
        Command::Simulate(a) => cmd::simulate::run(a).map(|()| 0),
        Command::Measure(a) => cmd::measure::run(a),
        Command::Detect(a) => cmd::detect::run(a).map(|()| 0),
        Command::Monitor(a) => cmd::monitor::run(*a),
        Command::Import(a) => cmd::import::run(a).map(|()| 0),
        Command::Eval(a) => cmd::eval::run(a).map(|()| 0),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Bench(a) => cmd::bench::run(a).map(|()| 0),
        Command::Sam2(a) => cmd::sam2::run(a).map(|()| 0),
        Command::Serve(a) => cmd::serve::run(a).map(|()| 0),
    };
    cleanup::wait_if_interrupted();
    let result = result.and_then(|code| {
        out::check_stdout()
            .map(|()| code)
            .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))
    });
    match result {
        Ok(code) => std::process::ExitCode::from(code),
        Err(e) => {
            errln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
