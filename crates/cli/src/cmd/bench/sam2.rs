//! `gallop bench sam2`.

/// Arguments of `gallop bench sam2`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop bench sam2`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop bench sam2` is not built yet")
}
