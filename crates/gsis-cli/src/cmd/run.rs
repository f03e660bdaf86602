//! `gsis run` (not built yet).

/// Arguments of `gsis run`.
#[derive(clap::Args)]
pub struct Args {}

/// Not built yet: fails with a message saying so.
pub fn run(_a: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gsis run` is not implemented yet")
}
