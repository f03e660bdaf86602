//! `gsis tomo` (not built yet).

/// Arguments of `gsis tomo`.
#[derive(clap::Args)]
pub struct Args {}

/// Not built yet: fails with a message saying so.
pub fn run(_a: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gsis tomo` is not implemented yet")
}
