//! Line-integrated density ρ* from the ray displacement by the Poisson equation (3)/(B11) of the
//! paper, in the contract's form `∇ρ* = −c·w_ray`, `∇²ρ* = −c·div w_ray` (docs/dataset.md section 2).
//!
//! The stage integrates the gradient field `g = −c·w_ray` (kg/m² per pixel). The discrete problem
//! is the 5-point Laplacian with the cell flux balance of [`rhs`] (equivalently, least-squares
//! integration of `g`), solved exactly by [`fast`] (DCT/DST, O(N log N)). Masked (invalid)
//! pixels make the operator vary per pixel; that case is solved by conjugate gradients
//! preconditioned by the fast solver ([`masked`]). A geometry factor `c` that varies per pixel
//! (the paper's per-pixel `Z_CM`, `Z_MB`) changes only the data `g`, not the operator, so it
//! takes the fast path ([`line_integral_varying_c`]).
//!
//! Boundary data ([`BoundaryMode`]): the measured flux on all four edges is exact wherever the
//! plume leaves the image; the default ([`BoundaryMode::Auto`]) adds ρ* = 0 on the first and
//! last rows when the measured-flux solution finds them plume-free, which ties down the drift
//! of integrated noise; the paper's choice (ρ* = 0 on the first and last rows, zero flux on the
//! side columns) is kept for comparison.
//!
//! Constant of integration: with Neumann data everywhere ρ* is fixed only up to a constant. It
//! is chosen physically: ρ* = 0 where there is no plume, taken as the median of the first and
//! last [`ZeroLevel::EdgeRows`] rows (the rows farthest from the axis, which runs along u
//! through `v_c`); the median ignores a plume that reaches part of those rows.

pub mod fast;
pub mod masked;
mod pin;
mod resample;
pub mod rhs;

use ndarray::{Array2, Array3, ArrayView2, ArrayView3, Axis};

use crate::geometry::{Camera, Rig};
use crate::physics;
pub use fast::{AxisBc, FastPoisson};
pub use rhs::EdgeData;

crate::error::stage_error!("line-integral (Poisson)");

/// Boundary data of the solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoundaryMode {
    /// [`BoundaryMode::DirichletRowsMeasuredColumns`] where the first and last rows hold no
    /// plume, [`BoundaryMode::MeasuredFlux`] otherwise. The rows are judged on the
    /// measured-flux solution: plume-free when no pixel of the [`ZeroLevel`] rows (two rows
    /// unless set) exceeds [`AUTO_ROW_FRACTION`] of the image's peak |ρ*|. Why: with flux data
    /// alone ρ* is the integral of the displacement's noise, a random walk that drifts over the
    /// image (measured: most of the ρ* error of the simulated scenes, and of the weak jet's in
    /// particular, is at scales of tens to hundreds of pixels); pinning ρ* = 0 on both plume-free
    /// rows ties every column down at its two ends.
    #[default]
    Auto,
    /// Measured flux `∂ρ*/∂n = −c·(w_ray·n)` on all four edges (least-squares integration);
    /// the constant from [`PoissonParams::zero_level`]. Exact for a jet leaving at the side.
    MeasuredFlux,
    /// ρ* = 0 on the first and last rows, measured flux on the first and last columns.
    DirichletRowsMeasuredColumns,
    /// The paper's: ρ* = 0 on the first and last rows, zero flux on the side columns.
    Paper,
}

impl BoundaryMode {
    /// Edge data of (rows, columns) ([`BoundaryMode::Auto`] is resolved before).
    fn edges(self) -> (EdgeData, EdgeData) {
        match self {
            BoundaryMode::MeasuredFlux | BoundaryMode::Auto => {
                (EdgeData::MeasuredFlux, EdgeData::MeasuredFlux)
            }
            BoundaryMode::DirichletRowsMeasuredColumns => (EdgeData::Dirichlet, EdgeData::MeasuredFlux),
            BoundaryMode::Paper => (EdgeData::Dirichlet, EdgeData::ZeroFlux),
        }
    }
}

/// [`BoundaryMode::Auto`] takes the first and last rows as plume-free when no pixel of them
/// exceeds this fraction of the image's peak |ρ*| (measured-flux solution).
pub const AUTO_ROW_FRACTION: f64 = 0.1;

/// Where ρ* is set to zero when the boundary data fix it only up to a constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZeroLevel {
    /// Median of the first and last `n` rows (of the solved, possibly binned, grid) is 0.
    EdgeRows(usize),
    /// Median of all border pixels is 0.
    Border,
    /// The mean over the image is 0 (no physical meaning; for tests).
    Mean,
}

impl Default for ZeroLevel {
    fn default() -> Self {
        ZeroLevel::EdgeRows(2)
    }
}

/// Parameters of [`line_integral`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoissonParams {
    /// Boundary data (default: [`BoundaryMode::Auto`]).
    pub boundary: BoundaryMode,
    /// Constant of integration for [`BoundaryMode::MeasuredFlux`] (default: edge rows).
    pub zero_level: ZeroLevel,
    /// Bin the displacement by this factor before the solve (the paper bins by 4); the result
    /// is interpolated back to full resolution bilinearly (binned pixel `i` centred at full
    /// pixel `b·i + (b−1)/2`, clamped beyond the outermost centres; trailing rows and columns
    /// that do not fill a block are dropped before the solve). Default 1.
    pub binning: usize,
    /// Pixels whose displacement is invalid (`false`); non-finite displacements are invalid
    /// too. Default: none.
    pub valid: Option<Array2<bool>>,
    /// Relative residual at which conjugate gradients stop (masked case). Default 1e-10.
    pub tolerance: f64,
    /// Iteration cap of conjugate gradients. Default 500.
    pub max_iterations: usize,
    /// Weight of the smoothness edges that bridge invalid pixels, relative to data edges
    /// (small: an invalid pixel is filled harmonically without pulling its valid neighbours).
    /// Default 0.05.
    pub bridge_weight: f64,
}

impl Default for PoissonParams {
    fn default() -> Self {
        PoissonParams {
            boundary: BoundaryMode::default(),
            zero_level: ZeroLevel::default(),
            binning: 1,
            valid: None,
            tolerance: 1e-10,
            max_iterations: 500,
            bridge_weight: 0.05,
        }
    }
}

/// ρ* in kg/m², `(H, W)`, from the ray displacement `w_ray` `(H, W, 2)` in pixels
/// (`[..,0] = w_u`, `[..,1] = w_v`) and the camera's Poisson constant `c`
/// (`Camera::poisson_c_kg_m2(n0, G)`): integrates `∇ρ* = −c·w_ray`.
pub fn line_integral(w_ray: ArrayView3<f32>, c_kg_m2: f64, params: &PoissonParams) -> Result<Array2<f32>> {
    if !(c_kg_m2.is_finite() && c_kg_m2 > 0.0) {
        return Err(Error::param("c_kg_m2", format!("{c_kg_m2} is not a positive Poisson constant")));
    }
    if params.boundary == BoundaryMode::Auto {
        return auto(params, |p| line_integral(w_ray, c_kg_m2, p));
    }
    let (h, w, k) = w_ray.dim();
    // Fast path: nothing masked, no binning: the divergence straight from w.
    if k == 2 && params.valid.is_none() && params.binning == 1 && h >= 3 && w >= 3 {
        let wr = w_ray.as_standard_layout();
        let flat = wr.as_slice().expect("standard layout");
        if flat.iter().all(|x| x.is_finite()) {
            let (rows, cols) = params.boundary.edges();
            let mut f = rhs::divergence_flat(flat, h, w, -c_kg_m2, rows, cols);
            FastPoisson::new(h, w, axis(rows), axis(cols))?.solve(&mut f)?;
            return Ok(finish(f, rows, cols, params));
        }
    }
    line_integral_varying_c(w_ray, Array2::from_elem((h, w), c_kg_m2).view(), params)
}

/// Fixes the constant where the boundary data leave it free and converts to f32.
fn finish(mut rho: Array2<f64>, rows: EdgeData, cols: EdgeData, params: &PoissonParams) -> Array2<f32> {
    if axis(rows) == AxisBc::Neumann && axis(cols) == AxisBc::Neumann {
        let level = zero_level(&rho, params.zero_level);
        rho.mapv_inplace(|x| x - level);
    }
    rho.mapv(|x| x as f32)
}

/// The Poisson constant `c = pitch·s·n0/(K·G)` of `camera` (kg/m²) with the rig's ambient state,
/// wavelength and plume Gladstone–Dale constant (docs/dataset.md section 2).
pub fn camera_c_kg_m2(rig: &Rig, camera: &Camera) -> f64 {
    let lambda = rig.rig.wavelength_nm;
    let n0 = physics::ambient_refractive_index(&rig.ambient, lambda);
    let g = physics::plume_gladstone_dale(&rig.plume, &rig.ambient, lambda);
    camera.poisson_c_kg_m2(n0, g)
}

/// ρ* (kg/m², `(H, W)`) of one camera and frame: [`line_integral`] with [`camera_c_kg_m2`].
/// Errors name the camera.
pub fn line_integral_for_camera(
    w_ray: ArrayView3<f32>,
    rig: &Rig,
    camera: &Camera,
    params: &PoissonParams,
) -> Result<Array2<f32>> {
    line_integral(w_ray, camera_c_kg_m2(rig, camera), params).map_err(|e| match e {
        Error::Stage { stage, reason } => Error::stage(format!("{stage} ({})", camera.name), reason),
        Error::Param { name, reason } => Error::param(format!("{name} (camera {})", camera.name), reason),
        other => other,
    })
}

/// As [`line_integral`] with a Poisson constant per pixel, `c` `(H, W)` kg/m² (the paper's
/// per-pixel `Z_CM`, `Z_MB`): the gradient `−c·w_ray` is formed pixel by pixel before the
/// divergence, so `div(c·w)` is honoured rather than `c·div w`.
pub fn line_integral_varying_c(
    w_ray: ArrayView3<f32>,
    c_kg_m2: ArrayView2<f64>,
    params: &PoissonParams,
) -> Result<Array2<f32>> {
    if params.boundary == BoundaryMode::Auto {
        return auto(params, |p| line_integral_varying_c(w_ray, c_kg_m2, p));
    }
    let (h, w, k) = w_ray.dim();
    if k != 2 {
        return Err(Error::Shape {
            what: "w_ray".into(),
            expected: vec![h, w, 2],
            found: w_ray.shape().to_vec(),
        });
    }
    if c_kg_m2.dim() != (h, w) {
        return Err(Error::Shape {
            what: "c_kg_m2".into(),
            expected: vec![h, w],
            found: c_kg_m2.shape().to_vec(),
        });
    }
    if let Some(valid) = &params.valid {
        if valid.dim() != (h, w) {
            return Err(Error::Shape {
                what: "valid".into(),
                expected: vec![h, w],
                found: valid.shape().to_vec(),
            });
        }
    }
    let b = params.binning;
    if b == 0 || h / b.max(1) < 3 || w / b.max(1) < 3 {
        return Err(Error::param("binning", format!("factor {b} does not fit a {w}×{h} px field")));
    }
    if !(params.tolerance > 0.0 && params.tolerance < 1.0) {
        return Err(Error::param("tolerance", format!("{} is not in (0, 1)", params.tolerance)));
    }
    if !(params.bridge_weight > 0.0 && params.bridge_weight <= 1.0) {
        return Err(Error::param("bridge_weight", format!("{} is not in (0, 1]", params.bridge_weight)));
    }
    // Gradient g = −c·w per pixel and its validity.
    let mut g = Array3::<f64>::zeros((h, w, 2));
    let mut valid = Array2::from_elem((h, w), true);
    let mut any_invalid = false;
    for v in 0..h {
        for u in 0..w {
            let c = c_kg_m2[[v, u]];
            let (wu, wv) = (w_ray[[v, u, 0]] as f64, w_ray[[v, u, 1]] as f64);
            let ok = wu.is_finite()
                && wv.is_finite()
                && c.is_finite()
                && params.valid.as_ref().is_none_or(|m| m[[v, u]]);
            if ok {
                g[[v, u, 0]] = -c * wu;
                g[[v, u, 1]] = -c * wv;
            } else {
                valid[[v, u]] = false;
                any_invalid = true;
            }
        }
    }
    let (g, valid) = if b > 1 { resample::bin_gradient(&g, &valid, b) } else { (g, valid) };
    let any_invalid = any_invalid && valid.iter().any(|&x| !x);
    let (hb, wb) = valid.dim();
    if !valid.iter().any(|&x| x) {
        return Err(Error::stage("poisson", "no valid displacement pixel"));
    }
    let (rows, cols) = params.boundary.edges();
    let rho = if any_invalid {
        masked::solve_masked(g.view(), &valid, rows, cols, params)?
    } else {
        let mut f = rhs::divergence(g.view(), rows, cols);
        let mut solver = FastPoisson::new(hb, wb, axis(rows), axis(cols))?;
        solver.solve(&mut f)?;
        f
    };
    if b > 1 {
        // The constant is fixed on the solved (binned) grid, then the field is upsampled.
        let rho = finish(rho, rows, cols, params).mapv(f64::from);
        return Ok(resample::upsample(&rho, b, h, w).mapv(|x| x as f32));
    }
    Ok(finish(rho, rows, cols, params))
}

/// [`BoundaryMode::Auto`]: the measured-flux solution, re-solved with ρ* = 0 on the first and
/// last rows when those rows of it are plume-free.
fn auto(
    params: &PoissonParams,
    solve: impl Fn(&PoissonParams) -> Result<Array2<f32>>,
) -> Result<Array2<f32>> {
    let p = PoissonParams { boundary: BoundaryMode::MeasuredFlux, ..params.clone() };
    let rho = solve(&p)?;
    let (h, _) = rho.dim();
    let n = match params.zero_level {
        ZeroLevel::EdgeRows(n) => n,
        ZeroLevel::Border | ZeroLevel::Mean => 2,
    }
    .clamp(1, h / 2);
    let peak = rho.iter().fold(0.0f32, |m, x| m.max(x.abs())) as f64;
    let rows = rho.slice(ndarray::s![..n, ..]).into_iter().chain(rho.slice(ndarray::s![h - n.., ..]));
    let edge = rows.fold(0.0f32, |m, x| m.max(x.abs())) as f64;
    if !(peak > 0.0) || edge > AUTO_ROW_FRACTION * peak {
        return Ok(rho);
    }
    // ρ* = 0 on the rows by the harmonic correction (the Dirichlet-rows solve's result, without
    // a second solve, for every path of `solve`: masked, binned, per-pixel c); a plume-free
    // side column is pinned too (a jet leaves through the other one), keeping ρ* = 0 on the
    // rows and the other column's measured flux.
    let mut rho = rho;
    pin::pin_rows(&mut rho);
    let w = rho.dim().1;
    let free: Vec<bool> = [0, w - 1]
        .iter()
        .map(|&c| rho.column(c).iter().fold(0.0f32, |m, x| m.max(x.abs())) as f64 <= AUTO_ROW_FRACTION * peak)
        .collect();
    // With both columns free each pin disturbs the other column by its far-side remainder
    // (≤ 1/cosh(μ₁W), a few per cent): a few alternations settle it.
    let passes = if free[0] && free[1] { 4 } else { 1 };
    for _ in 0..passes {
        for (left, &f) in [true, false].iter().zip(&free) {
            if f {
                pin::pin_column(&mut rho, *left);
            }
        }
    }
    Ok(rho)
}

/// Boundary condition of the operator for an edge-data kind.
pub(crate) fn axis(e: EdgeData) -> AxisBc {
    match e {
        EdgeData::Dirichlet => AxisBc::Dirichlet,
        EdgeData::MeasuredFlux | EdgeData::ZeroFlux => AxisBc::Neumann,
    }
}

/// The level that [`ZeroLevel`] declares to be ρ* = 0.
fn zero_level(rho: &Array2<f64>, level: ZeroLevel) -> f64 {
    let (h, w) = rho.dim();
    let mut samples: Vec<f64> = match level {
        ZeroLevel::Mean => return rho.mean().unwrap_or(0.0),
        ZeroLevel::EdgeRows(n) => {
            let n = n.clamp(1, h / 2);
            let mut s = Vec::with_capacity(2 * n * w);
            for v in (0..n).chain(h - n..h) {
                s.extend(rho.index_axis(Axis(0), v).iter().copied());
            }
            s
        }
        ZeroLevel::Border => {
            let mut s: Vec<f64> = rho.row(0).iter().chain(rho.row(h - 1).iter()).copied().collect();
            for v in 1..h - 1 {
                s.push(rho[[v, 0]]);
                s.push(rho[[v, w - 1]]);
            }
            s
        }
    };
    median(&mut samples)
}

fn median(x: &mut [f64]) -> f64 {
    let n = x.len();
    x.sort_unstable_by(|a, b| a.total_cmp(b));
    if n % 2 == 1 {
        x[n / 2]
    } else {
        0.5 * (x[n / 2 - 1] + x[n / 2])
    }
}

/// Peak-normalised RMS difference `rms(a − b)/max|b|` (the measure of the point 3).
pub fn peak_normalised_rms(a: ArrayView2<f32>, b: ArrayView2<f32>) -> f64 {
    let peak = b.iter().fold(0.0f64, |m, &x| m.max((x as f64).abs()));
    let n = a.len().max(1) as f64;
    let ss: f64 = a.iter().zip(b.iter()).map(|(&x, &y)| (x as f64 - y as f64).powi(2)).sum();
    (ss / n).sqrt() / peak
}
