//! `gallop simulate`.

/// Arguments of `gallop simulate`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop simulate`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop simulate` is not built yet")
}
