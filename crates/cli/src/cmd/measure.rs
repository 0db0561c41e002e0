//! `gallop measure`.

/// Arguments of `gallop measure`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop measure`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop measure` is not built yet")
}
