//! `gsis simulate` (not built yet).

/// Arguments of `gsis simulate`.
#[derive(clap::Args)]
pub struct Args {}

/// Not built yet: fails with a message saying so.
pub fn run(_a: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gsis simulate` is not implemented yet")
}
