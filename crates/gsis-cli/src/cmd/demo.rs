//! `gsis demo [--out DIR]`: for now simulates the built-in `lab-pipe` scene (the paper's lab
//! validation, Sect. 3.3.1) and reports what it made; the full pipeline joins it later.

use std::path::PathBuf;
use std::time::Instant;

use gsis::simulate::{builtin_scene, simulate};

use super::simulate::{print_report, stage_out, write_dataset};

/// Arguments of `gsis demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Where to write the demo dataset (default `gsis-demo`); a previous demo there is replaced.
    #[arg(long, default_value = "gsis-demo")]
    out: PathBuf,
}

/// Simulates `lab-pipe` into `--out` and prints the dataset and its expected figures.
pub fn run(a: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    // Replace only what an earlier demo (or simulation) wrote, never an unrelated folder.
    let previous = a.out.join("truth").join("truth.json").is_file();
    let staged = stage_out(&a.out, previous)?;
    let scene = builtin_scene("lab-pipe")?;
    let sim = simulate(&scene)?;
    let out = write_dataset(&scene, &sim, staged, &a.out)?;
    print_report(&scene, &sim, &out, t0.elapsed().as_secs_f64());
    println!(
        "next: `gsis run {}` reconstructs it; compare its summary.json with {}/truth/truth.json",
        out.display(),
        out.display()
    );
    Ok(())
}
