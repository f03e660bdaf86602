//! `gsis demo [--out DIR]`: simulates the built-in `lab-pipe` scene (the paper's lab
//! validation, Sect. 3.3.1: a 22 mm pipe of CO₂ seen by six cameras), runs the whole pipeline
//! on it and prints the measured figures against the simulator's truth.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use gsis::io::dataset::open_dataset;
use gsis::pipeline::{self, RunOptions, Summary};
use gsis::simulate::{builtin_scene, simulate_with};

use super::progress::Reporter;
use super::run::preflight;
use super::simulate::{print_report, stage_out, write_dataset};

/// Arguments of `gsis demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder for the demo dataset (default `gsis-demo`); the results go to DIR/gsis-out. An
    /// earlier demo there (its .gsis-output.json lists everything in it) is replaced, any
    /// folder holding anything else refused.
    #[arg(long, default_value = "gsis-demo", hide_default_value = true)]
    out: PathBuf,
    /// Built-in scene to simulate (default lab-pipe; `gsis simulate --help` lists them).
    #[arg(long, default_value = "lab-pipe", hide_default_value = true)]
    scene: String,
    /// From the global `-q/--quiet`.
    #[arg(skip)]
    pub quiet: bool,
}

/// Simulates, runs and compares.
pub fn run(a: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let reporter = Reporter::new(a.quiet);
    // Replace only what an earlier demo (or simulation) wrote, never an unrelated folder: the
    // marker of gsis::io::owned proves it.
    let staged = stage_out(&a.out, true)?;
    let scene = builtin_scene(&a.scene)?;
    reporter.info(&format!("simulating `{}` ...", scene.name));
    let sim = simulate_with(&scene, &reporter)?;
    let dataset = write_dataset(&scene, &sim, staged, &a.out)?;
    if !a.quiet {
        print_report(&scene, &sim, &dataset, t0.elapsed().as_secs_f64());
    }
    let ds = open_dataset(&dataset)?;
    let out = dataset.join("gsis-out");
    preflight(&ds, &dataset, &out)?;
    let staged = gsis::io::StagedDir::new(&out, true)?;
    let opts = RunOptions::from_processing(ds.rig.rig.processing.as_ref(), &dataset.join("rig.toml"))?;
    let summary = pipeline::run(&ds, staged.path(), &opts, &reporter)?;
    staged.commit()?;
    let truth: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dataset.join("truth/truth.json")).context("reading the simulated truth")?,
    )?;
    print_comparison(&summary, &truth, &out);
    Ok(())
}

fn row(name: &str, measured: Option<f64>, truth: Option<f64>) {
    let f = |x: Option<f64>| x.map(|v| format!("{v:>12.5}")).unwrap_or_else(|| format!("{:>12}", "-"));
    let err = match (measured, truth) {
        (Some(m), Some(t)) if t != 0.0 => format!("{:>+9.2} %", 100.0 * (m / t - 1.0)),
        _ => format!("{:>11}", "-"),
    };
    println!("{name:<44}{}{}{err}", f(measured), f(truth));
}

/// The measured-against-true table of the README.
fn print_comparison(s: &Summary, truth: &serde_json::Value, out: &Path) {
    let Some(f) = s.frames.first() else { return };
    println!();
    println!("{:<44}{:>12}{:>12}{:>11}", "quantity", "measured", "true", "error");
    row("peak density (kg/m³)", f.peak_density_kg_m3, truth["peak_density_kg_m3"].as_f64());
    row("peak Δρ (kg/m³)", f.peak_delta_density_kg_m3, truth["peak_delta_density_kg_m3"].as_f64());
    let mean_dia = (!f.slices.is_empty())
        .then(|| f.slices.iter().map(|x| x.diameter_mm).sum::<f64>() / f.slices.len() as f64);
    row("mean plume diameter (mm)", mean_dia, truth["diameter_mm"].as_f64());
    for b in &f.beams {
        let tb = truth["beams"].as_array().and_then(|v| v.iter().find(|t| t["name"] == b.name.as_str()));
        let t = |k: &str| tb.and_then(|t| t[k].as_f64());
        row(&format!("beam {}: path length (mm)", b.name), Some(b.path_length_mm), t("path_length_mm"));
        row(
            &format!("beam {}: column (kg/m²)", b.name),
            Some(b.column_density_kg_m2),
            t("column_density_kg_m2"),
        );
    }
    println!(
        "\n{} s for the pipeline; results in {} (open index.html)",
        s.timing_s.get("total").map(|t| format!("{t:.2}")).unwrap_or_default(),
        out.display()
    );
}
