//! `gsis demo` (not built yet).

/// Arguments of `gsis demo`.
#[derive(clap::Args)]
pub struct Args {}

/// Not built yet: fails with a message saying so.
pub fn run(_a: Args) -> anyhow::Result<()> {
    anyhow::bail!("`gsis demo` is not implemented yet")
}
