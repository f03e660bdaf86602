//! `gsis tomo`: one cross-section from a sinogram of line-integrated density (docs/dataset.md
//! section 7) by any of the library's tomography methods.

use std::path::PathBuf;

use anyhow::Context;
use gsis::tomo::{self, Geometry, Method, Params};

/// Arguments of `gsis tomo`.
#[derive(clap::Args)]
pub struct Args {
    /// float32 `.npy` of shape (cameras, bins): ρ* in kg/m², row k seen from the k-th angle.
    sinogram: PathBuf,
    /// Camera angles θ in degrees as in rig.toml, one per sinogram row, comma-separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true, required = true)]
    angles_deg: Vec<f64>,
    /// Bin spacing S along t, mm (bin j at t = (j − (bins−1)/2)·S).
    #[arg(long)]
    pixel_mm: f64,
    /// Output float32 `.npy` (N, N) of Δρ in kg/m³, index [iy, ix].
    #[arg(long)]
    out: PathBuf,
    /// Diameter D of the reconstruction disc, mm (default bins·S).
    #[arg(long)]
    diameter_mm: Option<f64>,
    /// Voxels per side N (default round(D/S)); the voxel size is D/N.
    #[arg(long)]
    n: Option<usize>,
    /// Method: tv (default), sart, paper, fbp, abel.
    #[arg(long, default_value = "tv", hide_default_value = true)]
    method: String,
    /// Benchmarks: also reconstruct this many more times in-process with the projector set up
    /// once (as for the slices of a volume) and print the median milliseconds per slice.
    #[arg(long)]
    time_repeats: Option<usize>,
}

/// Reads the sinogram, reconstructs, writes the slice.
pub fn run(a: Args) -> anyhow::Result<()> {
    // Everything that can be checked without reading a file is checked first.
    let method: Method = a.method.parse().context("--method")?;
    anyhow::ensure!(a.pixel_mm > 0.0 && a.pixel_mm.is_finite(), "--pixel-mm {} must be positive", a.pixel_mm);
    if let Some(d) = a.diameter_mm {
        anyhow::ensure!(d > 0.0 && d.is_finite(), "--diameter-mm {d} must be positive");
    }
    if let Some(bad) = a.angles_deg.iter().find(|v| !v.is_finite()) {
        anyhow::bail!("--angles-deg: {bad} is not a number of degrees");
    }
    anyhow::ensure!(a.n != Some(0), "--n must be at least 1");
    let sino = gsis::io::npy::read_npy(&a.sinogram)?;
    anyhow::ensure!(
        sino.ndim() == 2,
        "{}: sinogram must be 2-D (cameras, bins), found shape {:?}",
        a.sinogram.display(),
        sino.shape()
    );
    let (rows, bins) = (sino.shape()[0], sino.shape()[1]);
    anyhow::ensure!(
        rows == a.angles_deg.len(),
        "{}: {rows} sinogram rows but --angles-deg gives {} angles",
        a.sinogram.display(),
        a.angles_deg.len()
    );
    anyhow::ensure!(bins >= 2, "{}: {bins} bins per row; at least 2 are needed", a.sinogram.display());
    let d = a.diameter_mm.unwrap_or(bins as f64 * a.pixel_mm);
    let n = a.n.unwrap_or(((d / a.pixel_mm).round() as usize).max(1));
    anyhow::ensure!(n <= 16384, "--n {n} is too large (at most 16384)");
    let geom = Geometry::new(a.angles_deg.clone(), bins, a.pixel_mm, n, d / n as f64, d)?;
    let sino = sino.into_dimensionality::<ndarray::Ix2>().expect("checked 2-D");
    let reporter = super::progress::Reporter::new(super::progress::quiet());
    if super::progress::verbose() {
        reporter.info(&format!(
            "tomo {method}: {rows} angles, {bins} bins of {} mm, {n}×{n} voxels of {:.4} mm, disc {d} mm",
            a.pixel_mm,
            d / n as f64
        ));
    }
    let slice = reporter
        .step(&format!("tomo {method}"), || tomo::reconstruct(sino.view(), &geom, method, &Params::default()))
        .with_context(|| format!("reconstructing {}", a.sinogram.display()))?;
    gsis::io::npy::write_npy(&a.out, &slice)?;
    if let Some(k) = a.time_repeats.filter(|&k| k > 0) {
        let proj = tomo::Projector::new(&geom);
        let params = Params::default();
        tomo::reconstruct_with(&proj, sino.view(), method, &params)?;
        let mut ms: Vec<f64> = (0..k)
            .map(|_| {
                let t0 = std::time::Instant::now();
                tomo::reconstruct_with(&proj, sino.view(), method, &params)
                    .map(|_| t0.elapsed().as_secs_f64() * 1e3)
            })
            .collect::<gsis::tomo::Result<_>>()?;
        ms.sort_by(|a, b| a.total_cmp(b));
        println!("tomo {method}: median {:.3} ms per slice over {k} runs, projector set up once", ms[k / 2]);
    }
    Ok(())
}
