//! A whole dataset through the pipeline: the independent lab-pipe example of the repository
//! (six cameras, a 22 mm CO₂ pipe outflow), read, processed frame by frame (displacement →
//! alignment → line integral → sinograms → tomography → volume → plume figures) and written to a
//! fresh folder, its figures then set against the truth that came with the dataset.
//!
//! `cargo run --release --example dataset_through_pipeline [DATASET]`; the outputs go to a new
//! folder under the system's temporary directory, removed at the end.

use std::path::PathBuf;

use gsis::io::dataset::open_dataset;
use gsis::pipeline::{run, RunOptions, Silent};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dataset = std::env::args_os()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent"));
    let ds = open_dataset(&dataset)?;
    let out = std::env::temp_dir().join(format!("gsis-example-{}", std::process::id()));
    let opts = RunOptions { pictures: false, ..RunOptions::default() };
    let summary = run(&ds, &out, &opts, &Silent);
    let figures = summary.map(|s| s.frames);
    // The folder is this example's own: remove it whether the run succeeded or not.
    let _ = std::fs::remove_dir_all(&out);
    let frames = figures?;

    let truth: serde_json::Value = serde_json::from_slice(&std::fs::read(dataset.join("truth/truth.json"))?)?;
    let true_diameter = truth["diameter_mm"].as_f64().ok_or("truth.json: diameter_mm")?;
    let true_beam = &truth["beams"][0];
    let mut worst: f64 = 0.0;
    for f in &frames {
        let d = f.slices.iter().map(|s| s.diameter_mm).sum::<f64>() / f.slices.len().max(1) as f64;
        println!(
            "{}: {} plume slices, mean diameter {d:.2} mm (true {true_diameter:.2})",
            f.frame,
            f.slices.len()
        );
        worst = worst.max((d / true_diameter - 1.0).abs());
        for b in &f.beams {
            let (path, column) =
                (true_beam["path_length_mm"].as_f64(), true_beam["column_density_kg_m2"].as_f64());
            let (Some(path), Some(column)) = (path, column) else { continue };
            println!(
                "  beam {}: path {:.2} mm (true {path:.2}), column {:.5} kg/m² (true {column:.5})",
                b.name, b.path_length_mm, b.column_density_kg_m2
            );
            worst = worst
                .max((b.path_length_mm / path - 1.0).abs())
                .max((b.column_density_kg_m2 / column - 1.0).abs());
        }
    }
    if frames.is_empty() || worst > 0.02 {
        return Err(format!("the figures are {:.1} % from the truth (more than 2 %)", 100.0 * worst).into());
    }
    Ok(())
}
