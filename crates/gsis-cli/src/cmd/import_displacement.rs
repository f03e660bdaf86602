//! `gsis import-displacement FILE --shape HxW --out W.npy`: a displacement field of PIVlab,
//! OpenPIV or DaVis resampled onto the image grid in the contract's convention (docs/dataset.md
//! section 2); the axis and sign mapping of each tool is in `gsis::io::interop`.

use std::path::PathBuf;

use gsis::io::interop::{self, ImportOptions};

/// Arguments of `gsis import-displacement`.
#[derive(clap::Args)]
pub struct Args {
    /// The vector file: PIVlab `.mat` (MATLAB levels 5/7 with x, y, u_original, v_original;
    /// 7.3/HDF5 is not read), OpenPIV text (x y u v [flags mask]) or DaVis text export
    /// (x y Vx Vy).
    pub file: PathBuf,
    /// Output float32 `.npy` (H, W, 2): w in pixels, content at q of the first image found at
    /// q + w(q) in the second.
    #[arg(long)]
    pub out: PathBuf,
    /// The image grid, HEIGHTxWIDTH pixels (e.g. 480x640).
    #[arg(long, required_unless_present = "like")]
    pub shape: Option<String>,
    /// Take the image grid from this image (PNG, TIFF, JPEG) instead of --shape.
    #[arg(long, conflicts_with = "shape")]
    pub like: Option<PathBuf>,
    /// The tool that wrote FILE: pivlab, openpiv, davis (default: from the extension and the
    /// first lines).
    #[arg(long)]
    pub source: Option<String>,
    /// Frame of a multi-frame PIVlab file, 0-based.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// The file's y axis: down (image rows), up (from the bottom row, v up), up-grid (v up,
    /// mirrored within the vector grid, as OpenPIV's transform_coordinates). Default: the
    /// source's (pivlab down, openpiv up-grid, davis up).
    #[arg(long)]
    pub y_axis: Option<String>,
    /// Index of the first pixel in the file's positions (default: pivlab 1, others 0).
    #[arg(long)]
    pub index_base: Option<f64>,
    /// Pixels per file unit of position (default 1: positions in pixels).
    #[arg(long, default_value_t = 1.0, hide_default_value = true)]
    pub position_scale: f64,
    /// Pixels per file unit of displacement (default 1: vectors in pixels).
    #[arg(long, default_value_t = 1.0, hide_default_value = true)]
    pub vector_scale: f64,
    /// PIVlab: original (default), filtered or smoothed vectors.
    #[arg(long, default_value = "original", hide_default_value = true)]
    pub pivlab_vectors: String,
    /// Pixels beyond the vector grid: nearest (the edge vector, default) or nan (invalid).
    #[arg(long, default_value = "nearest")]
    pub outside: String,
}

/// Reads, maps, resamples and writes the field.
pub fn run(a: Args) -> anyhow::Result<()> {
    let (h, w) = match (&a.shape, &a.like) {
        (Some(s), _) => {
            let parsed = s
                .split_once(['x', 'X'])
                .and_then(|(h, w)| Some((h.trim().parse().ok()?, w.trim().parse().ok()?)));
            parsed.ok_or_else(|| {
                anyhow::anyhow!("--shape `{s}`: expected HEIGHTxWIDTH in pixels, e.g. 480x640")
            })?
        }
        (None, Some(p)) => gsis::io::image::read_luminance(p)?.dim(),
        (None, None) => anyhow::bail!("give the image grid with --shape HxW or --like IMAGE"),
    };
    let opts = ImportOptions {
        source: a
            .source
            .as_deref()
            .map(str::parse)
            .transpose()
            .map_err(|e| anyhow::anyhow!("--source: {e}"))?,
        frame: a.frame,
        y_axis: a
            .y_axis
            .as_deref()
            .map(str::parse)
            .transpose()
            .map_err(|e| anyhow::anyhow!("--y-axis: {e}"))?,
        index_base: a.index_base,
        position_scale: a.position_scale,
        vector_scale: a.vector_scale,
        pivlab_vectors: a.pivlab_vectors.clone(),
        outside: a.outside.parse().map_err(|e| anyhow::anyhow!("--outside: {e}"))?,
    };
    let reporter = super::progress::Reporter::new(super::progress::quiet());
    let grid = reporter.step("import: reading the vectors", || interop::read_vectors(&a.file, h, &opts))?;
    let field = reporter.step("import: resampling", || interop::resample(&grid, h, w, opts.outside));
    gsis::io::npy::write_npy(&a.out, &field)?;
    reporter.info(&format!(
        "gsis: {} ({:?}): {}×{} vectors, u {:.1}..{:.1} px, v {:.1}..{:.1} px{} -> {}×{} px",
        a.file.display(),
        grid.source,
        grid.u_px.len(),
        grid.v_px.len(),
        grid.u_px[0],
        grid.u_px[grid.u_px.len() - 1],
        grid.v_px[0],
        grid.v_px[grid.v_px.len() - 1],
        if grid.flagged > 0 { format!(", {} flagged invalid", grid.flagged) } else { String::new() },
        h,
        w
    ));
    Ok(())
}
