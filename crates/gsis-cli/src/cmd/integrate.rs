//! `gsis integrate W.npy --rig rig.toml --camera NAME --out RHO.npy`: the line-integrated
//! density ρ* of one displacement field (docs/dataset.md section 2), the step between `gsis flow`
//! (or `gsis import-displacement`) and `gsis tomo`.

use std::path::PathBuf;

use anyhow::Context;
use gsis::pipeline::Progress;
use gsis::poisson::{BoundaryMode, PoissonParams};
use ndarray::Ix3;

/// Arguments of `gsis integrate`.
#[derive(clap::Args)]
pub struct Args {
    /// float32 `.npy` (H, W, 2) of the measured w in pixels (`gsis flow --out`,
    /// `gsis import-displacement`); NaN marks invalid vectors, left out of the solve.
    pub displacement: PathBuf,
    /// rig.toml giving the camera's geometry, the ambient state and the plume's
    /// Gladstone–Dale constant.
    #[arg(long)]
    pub rig: PathBuf,
    /// The camera (`name` of a `[[camera]]` of the rig) that saw the field.
    #[arg(long)]
    pub camera: String,
    /// Output float32 `.npy` (H, W): ρ* in kg/m².
    #[arg(long)]
    pub out: PathBuf,
    /// DISPLACEMENT already holds the ray displacement w_ray (`gsis flow --ray-out`), not w.
    #[arg(long)]
    pub ray: bool,
    /// Boundary data: auto (default), measured-flux, dirichlet-rows, paper.
    #[arg(long, default_value = "auto", hide_default_value = true)]
    pub boundary: String,
    /// Bin the displacement by this factor before the Poisson solve (default 1).
    #[arg(long, default_value_t = 1, hide_default_value = true)]
    pub binning: usize,
}

/// Reads the field and the rig, integrates, writes ρ*.
pub fn run(a: Args) -> anyhow::Result<()> {
    let boundary = match a.boundary.as_str() {
        "auto" => BoundaryMode::Auto,
        "measured-flux" => BoundaryMode::MeasuredFlux,
        "dirichlet-rows" => BoundaryMode::DirichletRowsMeasuredColumns,
        "paper" => BoundaryMode::Paper,
        o => anyhow::bail!("--boundary: `{o}` is not one of auto, measured-flux, dirichlet-rows, paper"),
    };
    anyhow::ensure!((1..=16).contains(&a.binning), "--binning {} must be 1..16", a.binning);
    let rig = gsis::io::rig::load_rig(&a.rig)?.rig;
    let camera = rig.camera(&a.camera).cloned().ok_or_else(|| {
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        anyhow::anyhow!(
            "{}: --camera {}: no such camera; the rig has {}",
            a.rig.display(),
            a.camera,
            names.join(", ")
        )
    })?;
    let w = gsis::io::npy::read_npy(&a.displacement)?;
    let w =
        w.into_dimensionality::<Ix3>().ok().filter(|w| w.dim().2 == 2 && w.dim().0 >= 3 && w.dim().1 >= 3);
    let w = w.with_context(|| {
        format!(
            "{}: expected a float32 array of shape (H, W, 2), H and W at least 3",
            a.displacement.display()
        )
    })?;
    let invalid = w.iter().filter(|x| !x.is_finite()).count() / 2;
    anyhow::ensure!(
        invalid * 2 < w.len() / 2,
        "{}: {invalid} of {} vectors are not finite: too few to integrate",
        a.displacement.display(),
        w.len() / 2
    );
    // w_ray(p) = w(p − w_ray(p)) (section 2); invalid vectors stay invalid for the solve.
    let w_ray = if a.ray { w } else { gsis::flow::ray_from_measured(&w) };
    let params = PoissonParams { boundary, binning: a.binning, ..Default::default() };
    let reporter = super::progress::Reporter::new(super::progress::quiet());
    let rho = reporter
        .step("integrate: Poisson solve", || {
            gsis::poisson::line_integral_for_camera(w_ray.view(), &rig, &camera, &params)
        })
        .with_context(|| format!("integrating {}", a.displacement.display()))?;
    gsis::io::npy::write_npy(&a.out, &rho)?;
    if invalid > 0 {
        reporter.warn(&format!(
            "{invalid} invalid vector(s) left out of the solve and filled from their neighbours"
        ));
    }
    Ok(())
}
