//! `gallop bench accuracy`.

/// Arguments of `gallop bench accuracy`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop bench accuracy`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop bench accuracy` is not built yet")
}
