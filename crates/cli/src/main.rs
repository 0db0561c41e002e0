//! `gallop`: the command line. It only parses arguments and wires the crates together.

use clap::{Parser, Subcommand};

/// Measures the galloping of overhead power lines from video.
#[derive(Parser)]
#[command(name = "gallop", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {}
}
