//! Tomographic reconstruction of one cross-section per Z from few views (Sect. 2.6 of the
//! paper): geometry, projector and algorithm are separate ideas, as in ASTRA and TIGRE.
//!
//! - [`Geometry`]: views, detector and slice grid (docs/dataset.md sections 1–2);
//! - [`Projector`]: the matched pair `A`, `Aᵀ` of that geometry, set up once per volume;
//! - [`sinogram::build`]: sinograms per Z from every camera's aligned ρ*;
//! - [`reconstruct`] / [`reconstruct_batch`]: one slice or a stack by a [`Method`].
//!
//! Units: sinograms hold ρ* in kg/m², `t` is in mm, slices hold Δρ = ρ − ρ0 in kg/m³.

use std::str::FromStr;

use ndarray::{Array2, Array3, ArrayView2, ArrayView3, Axis};
use rayon::prelude::*;

pub mod abel;
mod fast;
use fast::{batch, lanes};
pub mod fbp;
pub mod geometry;
pub mod paper;
mod pdhg;
#[cfg(test)]
use crate::simulate::slice_phantom as phantom;
pub mod projector;
pub mod rays;
pub mod regularised;
pub mod sart;
pub mod sinogram;
pub mod wedge;

pub use abel::{AbelParams, AbelResult};
pub use fbp::{FbpParams, Filter};
pub use geometry::Geometry;
pub use paper::PaperParams;
pub use projector::{Projector, Support};
pub use regularised::{TvParams, TvReport};
pub use sart::{Bounds, Order, SartParams};
pub use wedge::FillMode;

crate::error::stage_error!("tomography");

/// Reconstruction algorithm, chosen by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// `tv` (default): TV with sign and visual-hull constraints, primal–dual solver, on the
    /// sinogram with its missing wedge filled ([`wedge`]).
    #[default]
    Tv,
    /// `sart`: SART with relaxation, view order, bounds and the disc as support.
    Sart,
    /// `paper`: the paper's scheme (180 interpolated angles, one SART sweep, Gaussian filter).
    Paper,
    /// `fbp`: filtered back projection (meant for many views).
    Fbp,
    /// `abel`: axisymmetric inversion for one or two cameras (centre found per slice); the
    /// asymmetry measure comes with [`abel::reconstruct_two_view`].
    Abel,
}

/// Names accepted by [`Method::from_str`].
pub const METHOD_NAMES: &[&str] = &["tv", "sart", "paper", "fbp", "abel"];

impl FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "tv" | "default" => Ok(Method::Tv),
            "sart" => Ok(Method::Sart),
            "paper" => Ok(Method::Paper),
            "fbp" => Ok(Method::Fbp),
            "abel" => Ok(Method::Abel),
            other => Err(Error::param(
                "method",
                format!("unknown tomography method {other:?}; known: {}", METHOD_NAMES.join(", ")),
            )),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Method::Tv => "tv",
            Method::Sart => "sart",
            Method::Paper => "paper",
            Method::Fbp => "fbp",
            Method::Abel => "abel",
        })
    }
}

/// Parameters of every method (each method reads its own part).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Params {
    /// Of [`Method::Tv`].
    pub tv: TvParams,
    /// Of [`Method::Sart`].
    pub sart: SartParams,
    /// Of [`Method::Paper`].
    pub paper: PaperParams,
    /// Of [`Method::Fbp`].
    pub fbp: FbpParams,
    /// Of [`Method::Abel`].
    pub abel: AbelParams,
}

fn check_sino(sino: &ArrayView2<f32>, geom: &Geometry) -> Result<()> {
    if sino.dim() != (geom.views(), geom.bins) {
        return Err(Error::Shape {
            what: "tomo sinogram (views, bins)".into(),
            expected: vec![geom.views(), geom.bins],
            found: sino.shape().to_vec(),
        });
    }
    if let Some(v) = sino.iter().find(|v| !v.is_finite()) {
        return Err(Error::stage("tomo", format!("sinogram holds a non-finite value {v}")));
    }
    Ok(())
}

/// What the data said about filling the missing wedge of a volume ([`TvParams::fill_check_rel`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct FillCheck {
    /// Relative L2 error of the fill's prediction of the held-out views that bound the wedge,
    /// the noise's share taken out, pooled over the slices.
    pub holdout_error_rel: f64,
    /// The share of that error the noise alone explains (before it was taken out).
    pub noise_rel: f64,
    /// Whether the wedge was filled.
    pub filled: bool,
}

/// The hold-out test of the wedge fill on a stack `(nz, views, bins)` of sinograms: each view
/// that bounds a filled gap is predicted from the others, slice by slice, and the squared
/// errors pooled; the noise's expected share (each slice's noise deviation from
/// [`regularised::noise_estimate`], on the measured view and on the two blended ones) is taken
/// out before the comparison with [`TvParams::fill_check_rel`].
pub(crate) fn check_fill(sinos: ArrayView3<f32>, geom: &Geometry, p: &TvParams) -> FillCheck {
    let plan = wedge::fill_plan(&geom.angles_deg, p.fill_gap_deg);
    if plan.is_empty() || sinos.len_of(Axis(0)) == 0 {
        return FillCheck { filled: !plan.is_empty(), ..Default::default() };
    }
    let mut tested: Vec<usize> = plan.iter().flat_map(|f| f.1.iter().map(|s| s.0)).collect();
    tested.sort_unstable();
    tested.dedup();
    let per_slice: Vec<(f64, f64, f64)> = sinos
        .outer_iter()
        .into_par_iter()
        .map(|s| {
            let (e2, r2) = wedge::holdout_error(s, &geom.angles_deg, p.fill_gap_deg, p.fill_mode);
            let sigma = regularised::noise_estimate(s);
            // The measured view's noise and that of two blended views (weights summing to 1,
            // at most doubling the variance together with the measured one).
            (e2, r2, 2.0 * (tested.len() * geom.bins) as f64 * sigma * sigma)
        })
        .collect();
    let (e2, r2, n2) = per_slice.iter().fold((0.0, 0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
    if !(r2 > 0.0) {
        return FillCheck { filled: true, ..Default::default() };
    }
    let err = ((e2 - n2).max(0.0) / r2).sqrt();
    FillCheck { holdout_error_rel: err, noise_rel: (n2 / r2).sqrt(), filled: err <= p.fill_check_rel }
}

/// `params` with the wedge fill turned off where `check_fill` finds the data against it
/// (only for [`Method::Tv`] with [`TvParams::fill_check_rel`] > 0 and a fill asked for).
pub(crate) fn params_for(
    sinos: ArrayView3<f32>,
    geom: &Geometry,
    method: Method,
    params: &Params,
) -> (Params, Option<FillCheck>) {
    let tv = &params.tv;
    if method != Method::Tv || !(tv.fill_check_rel > 0.0) || !(tv.fill_gap_deg > 0.0) {
        return (params.clone(), None);
    }
    let check = check_fill(sinos, geom, tv);
    let mut out = params.clone();
    if !check.filled {
        out.tv.fill_gap_deg = 0.0;
    }
    (out, Some(check))
}

/// One slice with a projector set up already; with [`Method::Tv`] the wedge is filled only
/// where `check_fill` on this slice agrees.
pub fn reconstruct_with(
    proj: &Projector,
    sino: ArrayView2<f32>,
    method: Method,
    params: &Params,
) -> Result<Array2<f32>> {
    check_sino(&sino, proj.geometry())?;
    let stack = sino.insert_axis(Axis(0));
    let (params, _) = params_for(stack, proj.geometry(), method, params);
    reconstruct_checked_with(proj, sino, method, &params)
}

/// [`reconstruct_with`] with `params` as they are (no fill check).
fn reconstruct_checked_with(
    proj: &Projector,
    sino: ArrayView2<f32>,
    method: Method,
    params: &Params,
) -> Result<Array2<f32>> {
    match method {
        Method::Tv => match proj.filled_cached(params.tv.fill_gap_deg) {
            // The wedge-filled projector is set up once per projector, not once per slice.
            Some(ext) => tv_slice(proj, ext, sino, &params.tv, None),
            None => {
                let ext = filled_projector(proj.geometry(), &params.tv)?;
                tv_slice(proj, ext.as_ref(), sino, &params.tv, None)
            }
        },
        Method::Sart => sart::sart(proj, sino, &params.sart),
        Method::Paper => paper::paper(sino, proj.geometry(), &params.paper),
        Method::Fbp => Ok(fbp::fbp(proj, sino, &params.fbp)),
        Method::Abel => abel::reconstruct_two_view(sino, proj.geometry(), &params.abel).map(|r| r.slice),
    }
}

/// The projector of the geometry with the missing wedge filled ([`wedge`]), when
/// [`TvParams::fill_gap_deg`] asks for views that are not there.
fn filled_projector(geom: &Geometry, p: &TvParams) -> Result<Option<Projector>> {
    Ok(wedge::fill_geometry(geom, p.fill_gap_deg)?.map(|g| Projector::new(&g)))
}

/// One TV slice, on the wedge-filled sinogram when `ext` is given, from `init` if any.
fn tv_slice(
    proj: &Projector,
    ext: Option<&Projector>,
    sino: ArrayView2<f32>,
    p: &TvParams,
    init: Option<ArrayView2<f32>>,
) -> Result<Array2<f32>> {
    let n = proj.geometry().n;
    let mut out = Array2::zeros((n, n));
    let slice = out.as_slice_mut().expect("own");
    thread_local! {
        // The solver's buffers of this thread, kept from call to call: slices reconstructed
        // one by one then allocate (and fault in) nothing but their result.
        static WORK: std::cell::RefCell<pdhg::Work> = std::cell::RefCell::new(pdhg::Work::default());
    }
    WORK.with(|w| {
        // Taken out for the call (a nested call on this thread would find an empty one).
        let mut work = w.take();
        // The report is not returned: its residual (one more forward projection) is not computed.
        work.skip_residual = true;
        let r = tv_slice_into(proj, ext, sino, p, init, slice, &mut work);
        w.replace(work);
        r
    })?;
    Ok(out)
}

/// [`tv_slice`] into `out` (row-major `n × n`) with reusable buffers.
fn tv_slice_into(
    proj: &Projector,
    ext: Option<&Projector>,
    sino: ArrayView2<f32>,
    p: &TvParams,
    init: Option<ArrayView2<f32>>,
    out: &mut [f32],
    work: &mut pdhg::Work,
) -> Result<TvReport> {
    let g = proj.geometry();
    match ext {
        Some(pe) => {
            let filled = wedge::fill_sinogram_by(sino, &g.angles_deg, p.fill_gap_deg, p.fill_mode);
            regularised::reconstruct_tv_into(pe, filled.view(), p, init, g.views(), out, work)
        }
        None => regularised::reconstruct_tv_into(proj, sino, p, init, g.views(), out, work),
    }
}

/// Δρ (kg/m³, `(n, n)`, index `[iy, ix]`, 0 outside the disc) of one slice from its sinogram
/// of ρ* (kg/m², `(views, bins)`).
pub fn reconstruct(
    sino: ArrayView2<f32>,
    geom: &Geometry,
    method: Method,
    params: &Params,
) -> Result<Array2<f32>> {
    check_sino(&sino, geom)?;
    reconstruct_with(&Projector::new(geom), sino, method, params)
}

/// Number of warm-started runs a TV volume is cut into (each run's first slice is a cold,
/// coarse-to-fine solve; the rest start from their neighbour).
const WARM_RUNS: usize = 8;

/// Every slice of a `(nz, views, bins)` stack, in parallel over runs of slices, with the
/// geometry and projector set up once and the solver's buffers reused within each run;
/// returns `(nz, n, n)`. With [`Method::Tv`] each slice of a run starts from the previous one
/// ([`TvParams::warm_start_batch`]) with the TV weight that one chose.
pub fn reconstruct_batch(
    sinos: ArrayView3<f32>,
    geom: &Geometry,
    method: Method,
    params: &Params,
) -> Result<Array3<f32>> {
    reconstruct_batch_checked(sinos, geom, method, params).map(|r| r.0)
}

/// [`reconstruct_batch`], with the wedge filled only where `check_fill` over the whole stack
/// agrees, and that check's result.
pub(crate) fn reconstruct_batch_checked(
    sinos: ArrayView3<f32>,
    geom: &Geometry,
    method: Method,
    params: &Params,
) -> Result<(Array3<f32>, Option<FillCheck>)> {
    let (v, b) = (sinos.len_of(Axis(1)), sinos.len_of(Axis(2)));
    if (v, b) != (geom.views(), geom.bins) {
        return Err(Error::Shape {
            what: "tomo sinogram stack (nz, views, bins)".into(),
            expected: vec![sinos.len_of(Axis(0)), geom.views(), geom.bins],
            found: sinos.shape().to_vec(),
        });
    }
    let (params, check) = params_for(sinos, geom, method, params);
    Ok((reconstruct_batch_by(sinos, geom, method, &params, true)?, check))
}

/// [`reconstruct_batch`], its warm-started TV runs in lockstep lanes where `in_lanes` (and
/// the projector allows), one slice after another otherwise: the same bits either way.
fn reconstruct_batch_by(
    sinos: ArrayView3<f32>,
    geom: &Geometry,
    method: Method,
    params: &Params,
    in_lanes: bool,
) -> Result<Array3<f32>> {
    let (nz, v, b) = sinos.dim();
    if (v, b) != (geom.views(), geom.bins) {
        return Err(Error::Shape {
            what: "tomo sinogram stack (nz, views, bins)".into(),
            expected: vec![nz, geom.views(), geom.bins],
            found: vec![nz, v, b],
        });
    }
    let proj = Projector::new(geom);
    let ext = if method == Method::Tv { filled_projector(geom, &params.tv)? } else { None };
    let n = geom.n;
    let mut out = Array3::<f32>::zeros((nz, n, n));
    if nz == 0 {
        return Ok(out);
    }
    // Contiguous runs of slices per task: within a run each TV slice starts from the one
    // before (a plume changes little from slice to slice), the first from a coarse solve.
    // The runs are cut by the volume alone, never by the number of threads, so a volume is
    // the same bits on a laptop, in a Slurm task with one CPU and on a 64-core node.
    let warm = method == Method::Tv && params.tv.warm_start_batch;
    let chunk = if warm { nz.div_ceil(WARM_RUNS).max(1) } else { 1 };
    if warm && in_lanes && lanes::available(ext.as_ref().unwrap_or(&proj)) {
        // The runs' warm slices in lockstep, `LANES` runs per task: the same slices, bit for
        // bit, with the projector's set-up of each voxel and view shared by four.
        let mut runs: Vec<batch::Run> =
            out.axis_chunks_iter_mut(Axis(0), chunk).zip(sinos.axis_chunks_iter(Axis(0), chunk)).collect();
        let results: Vec<Result<()>> = runs
            .par_chunks_mut(lanes::LANES)
            .map(|group| batch::tv_runs_in_lanes(&proj, ext.as_ref(), geom, &params.tv, group))
            .collect();
        results.into_iter().collect::<Result<()>>()?;
        return Ok(out);
    }
    let results: Vec<Result<()>> = out
        .axis_chunks_iter_mut(Axis(0), chunk)
        .into_par_iter()
        .zip(sinos.axis_chunks_iter(Axis(0), chunk).into_par_iter())
        .map(|(mut dst, src)| {
            // Buffers of this run of slices, reused by each; a warm-started slice keeps the
            // TV weight its predecessor chose.
            let mut work = pdhg::Work { skip_residual: true, ..pdhg::Work::default() };
            let mut warm_params = params.tv.clone();
            warm_params.lambda_auto = false;
            for iz in 0..src.len_of(Axis(0)) {
                let s = src.index_axis(Axis(0), iz);
                if method != Method::Tv {
                    let x = reconstruct_checked_with(&proj, s, method, params)?;
                    dst.index_axis_mut(Axis(0), iz).assign(&x);
                    continue;
                }
                check_sino(&s, geom)?;
                let (before, mut rest) = dst.view_mut().split_at(Axis(0), iz);
                let mut cur = rest.index_axis_mut(Axis(0), 0);
                let cur = cur.as_slice_mut().expect("slices of a standard-layout stack are contiguous");
                let report = if warm && iz > 0 {
                    let prev = before.index_axis(Axis(0), iz - 1);
                    tv_slice_into(&proj, ext.as_ref(), s, &warm_params, Some(prev), cur, &mut work)?
                } else {
                    tv_slice_into(&proj, ext.as_ref(), s, &params.tv, None, cur, &mut work)?
                };
                if report.lambda_rel > 0.0 {
                    warm_params.lambda_rel = report.lambda_rel;
                }
            }
            Ok(())
        })
        .collect();
    results.into_iter().collect::<Result<()>>()?;
    Ok(out)
}

#[cfg(test)]
mod tests;
#[cfg(test)]
pub(crate) mod tests_nonround;
