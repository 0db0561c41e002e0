//! `gallop sam2`.

/// Arguments of `gallop sam2`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop sam2`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop sam2` is not built yet")
}
