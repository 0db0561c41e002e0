//! `gallop demo`.

/// Arguments of `gallop demo`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `gallop demo`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gallop demo` is not built yet")
}
