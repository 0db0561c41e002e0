//! `gallop eval`.

/// Arguments of `gallop eval`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop eval`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop eval` is not built yet")
}
