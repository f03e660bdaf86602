//! `gsis flow` (not built yet).

/// Arguments of `gsis flow`.
#[derive(clap::Args)]
pub struct Args {}

/// Not built yet: fails with a message saying so.
pub fn run(_a: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gsis flow` is not implemented yet")
}
