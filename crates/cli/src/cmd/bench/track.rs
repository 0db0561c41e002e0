//! `gallop bench track`.

/// Arguments of `gallop bench track`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop bench track`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop bench track` is not built yet")
}
