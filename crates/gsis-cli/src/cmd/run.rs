//! `gsis run DATASET [--out OUT]`: the whole pipeline (docs/dataset.md sections 6 and 7).

use std::path::{Path, PathBuf};

use anyhow::Context;
use gsis::io::dataset::open_dataset_with_rig;
use gsis::io::StagedDir;
use gsis::pipeline::{self, RunOptions, StreamOptions, Summary};

use super::progress::Reporter;

/// Arguments of `gsis run`.
#[derive(clap::Args)]
pub struct Args {
    /// The dataset folder (rig.toml, one folder per camera, optional calibration/).
    dataset: PathBuf,
    /// Output folder (default DATASET/gsis-out). Written under a temporary name and renamed
    /// when whole; an earlier gsis output there (its .gsis-output.json lists everything in
    /// it) is replaced, any folder holding anything else refused, naming it; never the
    /// dataset or a folder above it.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The rig file (default DATASET/rig.toml): one rig shared by the datasets of a site.
    #[arg(long, value_name = "RIG.toml")]
    rig: Option<PathBuf>,
    /// Displacement method: farneback | dic (default: rig.toml [processing], else farneback).
    #[arg(long)]
    flow_method: Option<String>,
    /// Reconstruction: tv | sart | paper | fbp | abel (default: abel for 1-2 cameras, tv otherwise).
    #[arg(long)]
    tomo_method: Option<String>,
    /// Plume mask level as a fraction of each slice's peak |Δρ| (default 0.5).
    #[arg(long)]
    threshold: Option<f64>,
    /// Bin the displacement by this factor before the Poisson solve (default 1).
    #[arg(long)]
    binning: Option<usize>,
    /// Where w_ray is refined at pixel scale: full (every pixel, the default), band (only the
    /// columns the reconstruction reads, plus a margin: faster for a short Z range, less
    /// accurate: up to 2 % on lab-pipe's beam columns), none (the windowed estimate only).
    #[arg(long, value_name = "band|full|none")]
    refine: Option<String>,
    /// Skip the PNG pictures, iso-surface and index.html.
    #[arg(long)]
    no_pictures: bool,
    /// Add 95 % intervals (docs/dataset.md section 8: path length, column density, diameter) and
    /// the `low_confidence` flag, by reconstructing the frame again without each camera in
    /// turn (about 1.4× the frame time; default: rig.toml [processing] `intervals`, else off).
    #[arg(long)]
    intervals: bool,
    /// Run from displacement fields instead of the frame images (DATASET still gives rig.toml,
    /// the references and calibration/). DIR/<camera>/<frame>.<ext>: one field per camera and
    /// frame in the stored images' pixels, .npy float32 (H, W, 2) as `gsis flow --out` writes
    /// it or a PIVlab .mat / OpenPIV or DaVis text file as `gsis import-displacement` reads
    /// it; turned and aligned like the images. Or DIR/<frame>/<camera>/displacement.npy (an
    /// earlier run's OUT): already aligned, used as is. NaN vectors are left out of the
    /// solve. No field corrections and no pixel-scale refinement (they need the images).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["stream", "flow_method", "refine"])]
    displacement: Option<PathBuf>,
    /// Files of the report's plots (diameter and centre along Z, path length over the frames):
    /// svg | png | both (default: rig.toml [processing] `figure_format`, else svg).
    #[arg(long, value_name = "svg|png|both")]
    figure_format: Option<String>,
    /// From the global `-q/--quiet`.
    #[arg(skip)]
    pub quiet: bool,
    /// Streaming mode for sequences: OUT is written in place, each frame's folder appears when
    /// whole, a row per frame is appended to OUT/frames.jsonl as it completes and summary.json
    /// is rewritten after every frame; a stream cut short resumes where it stopped; a frame
    /// that fails is reported and skipped.
    #[arg(long)]
    stream: bool,
    /// With --stream: keep watching DATASET for new frames (as `gsis capture` writes them).
    #[arg(long, requires = "stream")]
    follow: bool,
    /// With --follow: stop after this many seconds without a new frame.
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS")]
    idle_exit_s: f64,
}

impl Args {
    /// The rig file: `--rig`, else DATASET/rig.toml.
    fn rig_path(&self) -> PathBuf {
        self.rig.clone().unwrap_or_else(|| self.dataset.join("rig.toml"))
    }
}

/// Everything `gsis run` checks before any work: OUT is neither the dataset nor a folder above
/// it, some frame is present in every camera, and the machine has the memory the rig's grid
/// needs (so a refused run leaves nothing behind).
pub fn preflight(ds: &gsis::io::dataset::Dataset, dataset: &Path, out: &Path) -> anyhow::Result<()> {
    gsis::io::owned::refuse_dataset_as_output(out, dataset)?;
    ds.check_frames()?;
    ds.check_memory()?;
    Ok(())
}

/// Runs the pipeline and prints a one-screen report.
pub fn run(a: Args) -> anyhow::Result<()> {
    let reporter = Reporter::new(a.quiet);
    if a.stream {
        return stream(&a, &reporter);
    }
    let summary = execute(&a.dataset, a.out.as_deref(), &a, &reporter)?;
    if !a.quiet {
        print_summary(&summary);
    }
    if super::progress::verbose() {
        // Diagnostics on stderr, as every command's -v: stdout keeps the results alone.
        reporter.info(&format!("options used: {}", serde_json::to_string_pretty(&summary.options)?));
        for (stage, wall) in &summary.timing_s {
            let cpu = summary.cpu_s.get(stage).map_or(String::new(), |c| format!(" ({c:.2} s CPU)"));
            reporter.info(&format!("{stage}: {wall:.2} s{cpu}"));
        }
    }
    Ok(())
}

/// The streaming run: frames processed as they are read (or appear, with --follow).
fn stream(a: &Args, reporter: &Reporter) -> anyhow::Result<()> {
    if a.idle_exit_s.is_nan() || a.idle_exit_s < 0.0 {
        anyhow::bail!("--idle-exit-s: {} must be zero or positive", a.idle_exit_s);
    }
    let ds = open_dataset_with_rig(&a.dataset, &a.rig_path())?;
    let opts = options(&ds, a)?;
    let out = a.out.clone().unwrap_or_else(|| a.dataset.join("gsis-out"));
    gsis::io::owned::refuse_dataset_as_output(&out, &a.dataset)?;
    if !a.follow {
        ds.check_frames()?;
    }
    ds.check_memory()?;
    reporter.info(&format!(
        "gsis run --stream: {} cameras, {} frame(s) present{} -> {}",
        ds.cameras.len(),
        ds.frames.len(),
        if a.follow { ", following new ones" } else { "" },
        out.display()
    ));
    let so = StreamOptions { follow: a.follow, idle_exit_s: a.idle_exit_s, ..Default::default() };
    let report = pipeline::run_stream(&ds, &out, &opts, &so, reporter)?;
    if !a.quiet {
        print_summary(&report.summary);
        println!(
            "{} frame(s) processed ({} resumed, {} failed) in {:.2} s: {:.2} frames/s",
            report.processed,
            report.resumed,
            report.failed.len(),
            report.frames_wall_s,
            report.processed as f64 / report.frames_wall_s.max(1e-9)
        );
    }
    if !report.failed.is_empty() {
        let list: Vec<String> = report.failed.iter().map(|(f, e)| format!("{f}: {e}")).collect();
        anyhow::bail!("{} frame(s) failed:\n  {}", report.failed.len(), list.join("\n  "));
    }
    Ok(())
}

/// rig.toml's `[processing]` with the command line's flags over it.
fn options(ds: &gsis::io::dataset::Dataset, a: &Args) -> anyhow::Result<RunOptions> {
    let mut opts = RunOptions::from_processing(ds.rig.rig.processing.as_ref(), &a.rig_path())?;
    if let Some(m) = &a.flow_method {
        opts.set_flow_method(m).map_err(|e| anyhow::anyhow!("--flow-method: {e}"))?;
    }
    if let Some(m) = &a.tomo_method {
        opts.set_tomo_method(m).map_err(|e| anyhow::anyhow!("--tomo-method: {e}"))?;
    }
    if let Some(t) = a.threshold {
        opts.threshold = t;
    }
    if let Some(r) = &a.refine {
        opts.refine = r.parse().map_err(|e| anyhow::anyhow!("--refine: {e}"))?;
    }
    if let Some(b) = a.binning {
        opts.binning = b;
    }
    if a.no_pictures {
        opts.pictures = false;
    }
    if a.intervals {
        opts.intervals = true;
    }
    if let Some(f) = &a.figure_format {
        opts.figure_format = f.parse().map_err(|e| anyhow::anyhow!("--figure-format: {e}"))?;
    }
    opts.validate().map_err(|(k, why)| anyhow::anyhow!("--{}: {why}", k.replace('_', "-")))?;
    Ok(opts)
}

/// Opens the dataset, merges the options and runs into a staged OUT.
pub fn execute(dataset: &Path, out: Option<&Path>, a: &Args, reporter: &Reporter) -> anyhow::Result<Summary> {
    let ds = open_dataset_with_rig(dataset, &a.rig_path())?;
    let opts = options(&ds, a)?;
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| dataset.join("gsis-out"));
    if let Some(dir) = &a.displacement {
        return from_displacement(&ds, dataset, dir, &out, &opts, reporter);
    }
    preflight(&ds, dataset, &out)?;
    let staged = StagedDir::new(&out, true)?;
    reporter.info(&format!(
        "gsis run: {} cameras, {} frame(s) -> {}",
        ds.cameras.len(),
        ds.frames.len(),
        out.display()
    ));
    let summary = pipeline::run(&ds, staged.path(), &opts, reporter)?;
    staged.commit().with_context(|| format!("moving the finished output to {}", out.display()))?;
    Ok(summary)
}

/// `--displacement DIR`: the chain from DIR's fields (pipeline::displacement). OUT may not be
/// DIR or hold it: replacing OUT would remove the fields being read.
fn from_displacement(
    ds: &gsis::io::dataset::Dataset,
    dataset: &Path,
    dir: &Path,
    out: &Path,
    opts: &RunOptions,
    reporter: &Reporter,
) -> anyhow::Result<Summary> {
    gsis::io::owned::refuse_dataset_as_output(out, dataset)?;
    if let (Ok(o), Ok(d)) = (std::fs::canonicalize(out), std::fs::canonicalize(dir)) {
        anyhow::ensure!(
            !d.starts_with(&o),
            "--out {}: holds the --displacement folder {}; choose another --out",
            out.display(),
            dir.display()
        );
    }
    let fields = pipeline::displacement::open_displacement_dir(dir, ds)?;
    ds.check_memory()?;
    let staged = StagedDir::new(out, true)?;
    reporter.info(&format!(
        "gsis run --displacement: {} cameras, {} frame(s) from {} -> {}",
        ds.cameras.len(),
        fields.frames.len(),
        dir.display(),
        out.display()
    ));
    let summary = pipeline::displacement::run_from_displacement(ds, &fields, staged.path(), opts, reporter)?;
    staged.commit().with_context(|| format!("moving the finished output to {}", out.display()))?;
    Ok(summary)
}

fn fmt_opt(x: Option<f64>, digits: usize) -> String {
    x.map(|v| format!("{v:.digits$}")).unwrap_or_else(|| "-".into())
}

/// The figures of each frame in a short table.
pub fn print_summary(s: &Summary) {
    println!(
        "grid: {}×{}×{} voxels of {:.3} mm; flow {}, tomography {}; {:.2} s in total",
        s.grid.n,
        s.grid.n,
        s.grid.nz,
        s.grid.voxel_mm,
        s.methods.get("flow").map(String::as_str).unwrap_or("?"),
        s.methods.get("tomo").map(String::as_str).unwrap_or("?"),
        s.timing_s.get("total").copied().unwrap_or(0.0)
    );
    for f in &s.frames {
        let dia: Vec<f64> = f.slices.iter().map(|x| x.diameter_mm).collect();
        let mean_dia = if dia.is_empty() { None } else { Some(dia.iter().sum::<f64>() / dia.len() as f64) };
        println!(
            "{}: peak Δρ {} kg/m³, peak ρ {} kg/m³, {} plume slices, mean diameter {} mm",
            f.frame,
            fmt_opt(f.peak_delta_density_kg_m3, 4),
            fmt_opt(f.peak_density_kg_m3, 4),
            f.slices.len(),
            fmt_opt(mean_dia, 2)
        );
        for b in &f.beams {
            let ci = |c: Option<[f64; 2]>, p: usize| match c {
                Some([lo, hi]) => format!(" [{lo:.p$}, {hi:.p$}]"),
                None => String::new(),
            };
            let ci_col = match b.column_density_ci95_kg_m2 {
                Some([lo, hi]) => format!(" [{lo:.3e}, {hi:.3e}]"),
                None => String::new(),
            };
            println!(
                "  beam {}: path {:.2}{} mm, column {:.4e}{} kg/m², equivalent path {} mm, {}",
                b.name,
                b.path_length_mm,
                ci(b.path_length_ci95_mm, 2),
                b.column_density_kg_m2,
                ci_col,
                fmt_opt(b.equivalent_path_length_mm, 2),
                if b.flags.is_empty() {
                    if b.valid {
                        "valid".to_string()
                    } else {
                        "not valid".to_string()
                    }
                } else {
                    format!("{} ({})", if b.valid { "valid" } else { "not valid" }, b.flags.join(", "))
                }
            );
        }
    }
}
