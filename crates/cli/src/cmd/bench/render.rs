//! `gallop bench render`.

/// Arguments of `gallop bench render`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop bench render`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop bench render` is not built yet")
}
