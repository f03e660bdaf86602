//! Dense pixel-scale refinement of the ray displacement (docs/dataset.md section 2): the potential
//! `φ = ρ*/c` (px²) with `w_ray = −∇φ` is fitted by Gauss–Newton to the image equation
//! `I_flow(p) = I_ref(p + ∇φ(p))` itself, so that a near-caustic spike of `w_ray` at a sharp
//! edge is resolved at pixel scale instead of being averaged over a texture-weighted window.
//!
//! Each step linearises the warped reference, `I_ref(p + ∇φ + ∇δφ) ≈ J(p) + g(p)·∇δφ(p)` (quintic
//! B-spline reference, `g` its gradient at the warped point), and solves the normal equations
//! `(Dᵀ g gᵀ D + λ L²) δφ = Dᵀ g r − λ L² φ` (D the central-difference gradient, L the 5-point
//! Laplacian, `r = I_flow − J`) by conjugate gradients (f32 vectors) preconditioned by the
//! operator's constant-coefficient part, diagonal in the DCT basis of [`crate::poisson`]. The curl-free parametrisation is the physics
//! (`∇ρ* = −c·w_ray`) and removes the aperture problem of a per-pixel two-component fit.

//!
//! The reference is the same for every frame of a camera: [`RefineReference`] holds its
//! normalisation, its spline coefficients and the planned transforms, prepared once and shared
//! by all frames (and threads).

mod ops;
mod spline;

use std::sync::Mutex;

use ndarray::{Array2, Array3, ArrayView2, ArrayView3};
use rayon::prelude::*;

use super::filters::{gaussian_half, smooth, HalfKernel, Plane};
use crate::flow::{Error, Result};
use crate::poisson::fast::neumann32::NeumannSpectral32;
use crate::poisson::fast::{AxisBc, FastPoisson};
use crate::poisson::rhs::{divergence_flat, EdgeData};
use ops::{dot, dv_rows, grad_at, laplacian, ApplyScratch, Normal};
use spline::Spline;

/// Parameters of [`refine_potential`].
#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Gauss–Newton steps.
    pub steps: usize,
    /// Conjugate-gradient iterations per step (at most).
    pub cg_iterations: usize,
    /// Relative residual at which conjugate gradients stop.
    pub cg_tolerance: f64,
    /// Weight of the curvature prior `Σ(Δφ)²` relative to the mean squared texture gradient
    /// (per component): small, so that a one-pixel spike of `w_ray` survives, yet enough to fix
    /// the checkerboard that central differences do not see.
    pub smoothness: f64,
    /// Scale (px/px) of `|Δφ| = |div w_ray|` above which the prior relaxes (weight of
    /// [`Self::prior`]'s shape, refreshed every step): the prior can then be strong on the
    /// noise of a smooth field yet let a sharp edge's divergence spike through. 0: quadratic.
    pub edge_scale: f64,
    /// Degree of the B-spline that interpolates the reference, 3 or 5: the quintic's smaller
    /// phase error lowers the texture-dependent sub-pixel bias that the fit inherits.
    pub spline_degree: usize,
    /// σ (px) of a Gaussian applied to both images before the fit (0: none): it takes out the
    /// content near the sampling limit that no interpolator reproduces (the source of
    /// pixel-locking bias).
    pub presmooth_px: f64,
    /// Shape of the relaxed curvature prior (see [`PriorShape`]).
    pub prior: PriorShape,
    /// Weight (relative to the mean squared texture gradient) of a robust penalty on `|w_ray|`
    /// itself, `Σ s²·ln(1 + |∇φ|²/s²)` with `s` = [`Self::zero_scale_px`]: outside the plume
    /// `w_ray = 0` exactly and sensor noise is all the fit sees there; the penalty shrinks that
    /// noise (whose integral is most of the ρ* error of a weak plume) and lets a displacement
    /// well above `s` through almost untouched. 0: off.
    pub zero_weight: f64,
    /// Scale (px) of [`Self::zero_weight`]'s penalty: displacements below it are shrunk.
    pub zero_scale_px: f64,
}

/// Shape of the curvature prior's weight `ψ(Δφ)` in the iteratively reweighted fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PriorShape {
    /// Charbonnier, weight `1/√(1 + (Δφ/s)²)`: grows like `|Δφ|` (total variation of
    /// `div w_ray`), which shrinks the divergence spike at a sharp plume edge and so loses a few
    /// per cent of the ρ* step across it.
    Charbonnier,
    /// Cauchy (Lorentzian), weight `1/(1 + (Δφ/s)²)`: grows like `ln|Δφ|`, so a spike far above
    /// `s` is not shrunk and the edge's ρ* step is kept, while where `|Δφ| ≪ s` (the noise of
    /// a smooth field) the weight is near 1, so that noise is damped as by the quadratic prior.
    #[default]
    Cauchy,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams {
            steps: 3,
            cg_iterations: 8,
            cg_tolerance: 1e-3,
            smoothness: 16.0,
            edge_scale: 0.0025,
            spline_degree: 5,
            presmooth_px: 0.0,
            prior: PriorShape::default(),
            zero_weight: 0.0,
            zero_scale_px: 0.005,
        }
    }
}

impl RefineParams {
    /// Checks every field's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.spline_degree != 3 && self.spline_degree != 5 {
            return Err(Error::param("spline_degree", format!("{} is not 3 or 5", self.spline_degree)));
        }
        if !(self.cg_tolerance > 0.0 && self.cg_tolerance < 1.0) {
            return Err(Error::param("cg_tolerance", format!("{} is not in (0, 1)", self.cg_tolerance)));
        }
        if !(self.smoothness.is_finite() && self.smoothness > 0.0) {
            return Err(Error::param("smoothness", format!("{} is not positive", self.smoothness)));
        }
        if !(self.edge_scale.is_finite() && self.edge_scale >= 0.0) {
            return Err(Error::param("edge_scale", format!("{} is not ≥ 0", self.edge_scale)));
        }
        if !(self.presmooth_px.is_finite() && self.presmooth_px >= 0.0) {
            return Err(Error::param("presmooth_px", format!("{} is not ≥ 0", self.presmooth_px)));
        }
        if !(self.zero_weight.is_finite() && self.zero_weight >= 0.0) {
            return Err(Error::param("zero_weight", format!("{} is not ≥ 0", self.zero_weight)));
        }
        if !(self.zero_scale_px.is_finite() && self.zero_scale_px > 0.0) {
            return Err(Error::param("zero_scale_px", format!("{} is not positive", self.zero_scale_px)));
        }
        Ok(())
    }
}

/// Per-call buffers (one set per concurrent call, kept for the next frame).
struct Workspace {
    /// The exact solver (initial potential).
    poisson: FastPoisson,
    /// The f32 transforms of the preconditioner.
    spectral: NeumannSpectral32,
    /// f64 scratch of the prior's gradient `L W L φ`.
    lap: Vec<f64>,
    lap2: Vec<f64>,
    /// Texture tensor `(g_u², g_u g_v, g_v²)` per pixel at the warped points (three planes).
    gg: Vec<f32>,
    /// Prior weight per pixel.
    weight: Vec<f32>,
    /// Spectral preconditioner, layout `(W, H)`.
    symbol: Vec<f32>,
    apply: ApplyScratch,
    /// Right-hand side, CG iterate, residual, preconditioned residual, direction, `A q`.
    b: Vec<f32>,
    x: Vec<f32>,
    r: Vec<f32>,
    z: Vec<f32>,
    q: Vec<f32>,
    aq: Vec<f32>,
}

impl Workspace {
    fn new(h: usize, w: usize) -> Result<Self> {
        let n = h * w;
        let z = || vec![0.0f32; n];
        Ok(Workspace {
            poisson: FastPoisson::new(h, w, AxisBc::Neumann, AxisBc::Neumann)?,
            spectral: NeumannSpectral32::new(h, w)?,
            lap: vec![0.0; n],
            lap2: vec![0.0; n],
            gg: vec![0.0; 3 * n],
            weight: vec![0.0; n],
            symbol: z(),
            apply: ApplyScratch::new(w, h),
            b: z(),
            x: z(),
            r: z(),
            z: z(),
            q: z(),
            aq: z(),
        })
    }
}

/// The reference image of one camera prepared for [`RefineReference::refine_ray`]: its
/// normalisation (zero mean, unit variance; the flow image gets the same offset and scale, so
/// a contrast change is not read as a displacement), optional presmoothing, B-spline
/// coefficients and planned transforms. Build it once per camera and reuse it for every
/// frame; it is `Sync`, concurrent calls get their own scratch.
pub struct RefineReference {
    params: RefineParams,
    w: usize,
    h: usize,
    mean: f32,
    inv_sd: f32,
    kernel: Option<HalfKernel>,
    spline: Spline,
    pool: Mutex<Vec<Workspace>>,
}

// Shared by the cameras' threads: the pipeline keeps one per camera in its set-up.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<RefineReference>()
};

impl RefineReference {
    /// Prepares `reference` `(H, W)` (at least 16×16, finite, not flat) with `params`.
    pub fn new(reference: ArrayView2<f32>, params: &RefineParams) -> Result<Self> {
        let (h, w) = reference.dim();
        super::check_reference_size(h, w)?;
        let (mean, sd) = super::image_stats(reference, "reference image")?;
        let (m, inv) = (mean as f32, (1.0 / sd) as f32);
        Self::from_plane(super::normalised(reference, m, inv), m, inv, params)
    }

    /// From an already normalised plane and the normalisation to apply to flow images.
    fn from_plane(plane: Plane, mean: f32, inv_sd: f32, params: &RefineParams) -> Result<Self> {
        params.validate()?;
        let (w, h) = (plane.w, plane.h);
        let kernel = (params.presmooth_px > 0.0)
            .then(|| gaussian_half(params.presmooth_px, (3.0 * params.presmooth_px).ceil() as usize));
        let plane = blur(plane, kernel.as_deref());
        let spline = Spline::new(&plane.data, w, h, params.spline_degree);
        let pool = Mutex::new(vec![Workspace::new(h, w)?]);
        Ok(RefineReference { params: params.clone(), w, h, mean, inv_sd, kernel, spline, pool })
    }

    /// `(height, width)` of the reference.
    pub fn shape(&self) -> (usize, usize) {
        (self.h, self.w)
    }

    /// The parameters it was prepared with.
    pub fn params(&self) -> &RefineParams {
        &self.params
    }

    /// `w_ray` `(H, W, 2)` refined on `I_flow(p) = I_ref(p − w_ray(p))` from the first estimate
    /// `w_ray_init` `(H, W, 2)` (e.g. [`super::ray_from_measured`] of a windowed flow). The
    /// result is curl-free (`w_ray = −∇φ`, central differences). Errors: sizes that differ
    /// from the reference (`Shape`), a flat or non-finite flow image (`Param`).
    pub fn refine_ray(&self, flow: ArrayView2<f32>, w_ray_init: ArrayView3<f32>) -> Result<Array3<f32>> {
        let (h, w) = (self.h, self.w);
        if flow.dim() != (h, w) {
            return Err(super::flow_shape_error(&[h, w], flow.shape()));
        }
        self.check_init(w_ray_init)?;
        super::image_stats(flow, "flow image")?;
        self.refine_checked(&super::normalised(flow, self.mean, self.inv_sd), w_ray_init, None, None)
    }

    /// [`Self::refine_ray`] of a frame whose camera moved: the reference is sampled at
    /// `p + o(p) − w_ray(p)` with the affine offset `o(p) = (o[0] + o[1]·u + o[2]·v,
    /// o[3] + o[4]·u + o[5]·v)` (pixels of this reference's grid), the motion-free position of
    /// the frame's pixel `p` minus `p` (see [`crate::field::motion`]). The reference is then
    /// read at the positions its own quintic spline interpolates well and the frame is never
    /// resampled; the result is the plume's `w_ray` on the frame's grid.
    pub(crate) fn refine_ray_offset(
        &self,
        flow: ArrayView2<f32>,
        w_ray_init: ArrayView3<f32>,
        offset: [f64; 6],
    ) -> Result<Array3<f32>> {
        let (h, w) = (self.h, self.w);
        if flow.dim() != (h, w) {
            return Err(super::flow_shape_error(&[h, w], flow.shape()));
        }
        self.check_init(w_ray_init)?;
        super::image_stats(flow, "flow image")?;
        self.refine_checked(&super::normalised(flow, self.mean, self.inv_sd), w_ray_init, Some(offset), None)
    }

    /// [`Self::refine_ray`] (or, with `offset`, [`Self::refine_ray_offset`]) where only the
    /// pixels of `valid` (`(H, W)`, `true`: usable) carry data: the image equation is dropped
    /// on the others (an occluder, a saturated patch), where `φ` follows the prior alone, as
    /// the masked Poisson solve fills such pixels harmonically.
    pub(crate) fn refine_ray_masked(
        &self,
        flow: ArrayView2<f32>,
        w_ray_init: ArrayView3<f32>,
        offset: Option<[f64; 6]>,
        valid: &Array2<bool>,
    ) -> Result<Array3<f32>> {
        let (h, w) = (self.h, self.w);
        if flow.dim() != (h, w) {
            return Err(super::flow_shape_error(&[h, w], flow.shape()));
        }
        if valid.dim() != (h, w) {
            return Err(super::flow_shape_error(&[h, w], valid.shape()));
        }
        self.check_init(w_ray_init)?;
        super::image_stats(flow, "flow image")?;
        let mask: Vec<bool> = valid.iter().copied().collect();
        self.refine_checked(&super::normalised(flow, self.mean, self.inv_sd), w_ray_init, offset, Some(&mask))
    }

    /// [`Self::refine_ray`] of a flow image that [`super::Reference::displacement_and_plane`]
    /// has already checked and normalised: it must have been normalised as this reference
    /// normalises (the same reference image, whole), else a `Param` error.
    pub(crate) fn refine_ray_normalised(
        &self,
        flow: &super::NormalisedFlow,
        w_ray_init: ArrayView3<f32>,
    ) -> Result<Array3<f32>> {
        let (h, w) = (self.h, self.w);
        let plane = &flow.plane;
        if (plane.h, plane.w) != (h, w) {
            return Err(super::flow_shape_error(&[h, w], &[plane.h, plane.w]));
        }
        if flow.mean.to_bits() != self.mean.to_bits() || flow.inv_sd.to_bits() != self.inv_sd.to_bits() {
            return Err(Error::param(
                "flow image",
                "was normalised for another reference than the refinement's",
            ));
        }
        self.check_init(w_ray_init)?;
        self.refine_checked(plane, w_ray_init, None, None)
    }

    /// `w_ray_init` must be `(H, W, 2)` of the reference.
    fn check_init(&self, w_ray_init: ArrayView3<f32>) -> Result<()> {
        if w_ray_init.dim() != (self.h, self.w, 2) {
            return Err(Error::Shape {
                what: "initial w_ray".into(),
                expected: vec![self.h, self.w, 2],
                found: w_ray_init.shape().to_vec(),
            });
        }
        Ok(())
    }

    /// The refinement of a checked, normalised flow plane from a checked first estimate.
    fn refine_checked(
        &self,
        plane: &Plane,
        w_ray_init: ArrayView3<f32>,
        offset: Option<[f64; 6]>,
        mask: Option<&[bool]>,
    ) -> Result<Array3<f32>> {
        let mut ws = self.workspace()?;
        let phi = initial_potential(w_ray_init, &mut ws.poisson)?;
        let phi = self.refine_in(plane, phi, &mut ws, offset.as_ref(), mask);
        self.pool.lock().map(|mut p| p.push(ws)).ok();
        Ok(ray_from_potential(&phi?))
    }

    fn workspace(&self) -> Result<Workspace> {
        let taken = self.pool.lock().ok().and_then(|mut p| p.pop());
        match taken {
            Some(ws) => Ok(ws),
            None => Workspace::new(self.h, self.w),
        }
    }

    /// Gauss–Newton on the potential from `phi` for the normalised flow plane.
    fn refine_in(
        &self,
        flow: &Plane,
        phi: Array2<f64>,
        ws: &mut Workspace,
        offset: Option<&[f64; 6]>,
        mask: Option<&[bool]>,
    ) -> Result<Array2<f64>> {
        let blurred;
        let flow = match self.kernel.as_deref() {
            Some(k) => {
                blurred = blur(flow.clone(), Some(k));
                &blurred
            }
            None => flow,
        };
        let mut phi = phi;
        match self.spline.degree() {
            5 => gauss_newton::<6>(&self.spline, flow, &mut phi, &self.params, ws, offset, mask),
            _ => gauss_newton::<4>(&self.spline, flow, &mut phi, &self.params, ws, offset, mask),
        }
        let mean = phi.mean().unwrap_or(0.0);
        phi.mapv_inplace(|x| x - mean);
        Ok(phi)
    }
}

/// The plane smoothed by the half kernel `k` (unchanged without one).
fn blur(x: Plane, k: Option<&[f32]>) -> Plane {
    let Some(k) = k else { return x };
    let (mut out, mut tmp) = (Plane::zeros(x.w, x.h), Plane::zeros(x.w, x.h));
    smooth(&x, &mut out, k, k, &mut tmp);
    out
}

/// The potential `φ` (px², `∇φ = −w_ray`) of a first estimate: the least-squares integration
/// of [`crate::poisson`] with measured flux on every edge (zero mean); non-finite estimates
/// go through the masked solver.
fn initial_potential(w_ray: ArrayView3<f32>, poisson: &mut FastPoisson) -> Result<Array2<f64>> {
    let (h, w, _) = w_ray.dim();
    let wr = w_ray.as_standard_layout();
    let flat = wr.as_slice().expect("standard layout");
    if flat.iter().all(|x| x.is_finite()) {
        let mut f = divergence_flat(flat, h, w, -1.0, EdgeData::MeasuredFlux, EdgeData::MeasuredFlux);
        poisson.solve(&mut f)?;
        return Ok(f);
    }
    Ok(crate::poisson::line_integral(w_ray, 1.0, &Default::default())?.mapv(f64::from))
}

/// The Gauss–Newton steps in place on `phi` with `N` spline taps per axis.
fn gauss_newton<const N: usize>(
    spline: &Spline,
    flow: &Plane,
    phi: &mut Array2<f64>,
    p: &RefineParams,
    ws: &mut Workspace,
    offset: Option<&[f64; 6]>,
    mask: Option<&[bool]>,
) {
    let (h, w) = (flow.h, flow.w);
    let n = h * w;
    let phi = phi.as_slice_mut().expect("standard layout");
    for _ in 0..p.steps {
        // Residual and texture gradient at the warped points: `Dᵀ(g r)` goes into b, through
        // the scratch the operator uses for `G D x`.
        let fl = &flow.data;
        let phi_ro: &[f64] = phi;
        let (g00, rest) = ws.gg.split_at_mut(n);
        let (g01, g11) = rest.split_at_mut(n);
        let (gsum_u, gsum_v) = g00
            .par_chunks_mut(w)
            .zip(g01.par_chunks_mut(w))
            .zip(g11.par_chunks_mut(w))
            .zip(ws.apply.au.par_chunks_mut(w).zip(ws.apply.av.par_chunks_mut(w)))
            .enumerate()
            .with_min_len(8)
            .map(|(v, (((g00, g01), g11), (ru, rv)))| {
                let mask = mask.map(|m| &m[v * w..(v + 1) * w]);
                let row =
                    SampleRow { spline, phi: phi_ro, w, h, v, flow: &fl[v * w..(v + 1) * w], offset, mask };
                sample_row::<N>(&row, [g00, g01, g11], ru, rv)
            })
            .reduce(|| (0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
        let (mut sig_u, mut sig_v) = (gsum_u / n as f64, gsum_v / n as f64);
        let sigma2 = 0.5 * (sig_u + sig_v);
        let lambda = p.smoothness * sigma2;
        if p.zero_weight > 0.0 {
            // The |w_ray| penalty enters like an isotropic texture tensor μ·c(p): reweighted
            // from the current ∇φ, its gradient −μ c ∇φ joins the data's g·r.
            let mu = p.zero_weight * sigma2;
            let c_mean =
                zero_penalty(phi, &mut ws.gg, &mut ws.apply.au, &mut ws.apply.av, w, h, mu, p.zero_scale_px);
            sig_u += mu * c_mean;
            sig_v += mu * c_mean;
        }
        ops::grad_t(&ws.apply.au, &ws.apply.av, &mut ws.b, w, h);
        // Prior weight from Δφ, and the prior's gradient λ L W L φ.
        let lap = &mut ws.lap;
        laplacian(phi, lap, w, h);
        let shape = (p.edge_scale > 0.0).then_some(p.prior);
        prior_weights(lap, &mut ws.weight, p.edge_scale, shape);
        // Summed in order on one thread (a fixed order: the same bits whatever the thread count).
        let wsum: f64 = ws.weight.iter().map(|&c| c as f64).sum();
        laplacian(&ws.lap, &mut ws.lap2, w, h);
        for (b, &l) in ws.b.iter_mut().zip(&ws.lap2) {
            *b -= (lambda * l) as f32;
        }
        let b_norm = dot(&ws.b, &ws.b).sqrt();
        if b_norm == 0.0 {
            break;
        }
        let w_mean = wsum / n as f64;
        build_symbol(&mut ws.symbol, ws.spectral.eigenvalues(), sig_u, sig_v, lambda * w_mean);
        conjugate_gradients(w, h, lambda, ws, b_norm, p);
        phi.iter_mut().zip(&ws.x).for_each(|(a, &d)| *a += d as f64);
    }
}

/// The prior weight `ψ(Δφ)` per pixel into `weight` (f32) from the Laplacian `lap`, which
/// becomes `W L φ` (times the f32 weight); `shape` None: quadratic (weight 1). Parallel and in
/// AVX2 lanes where the CPU has them (per pixel the same arithmetic: the same bits).
fn prior_weights(lap: &mut [f64], weight: &mut [f32], es: f64, shape: Option<PriorShape>) {
    #[inline(always)]
    fn body(lap: &mut [f64], weight: &mut [f32], es: f64, shape: Option<PriorShape>) {
        let weight = &mut weight[..lap.len()];
        match shape {
            None => weight.fill(1.0),
            Some(PriorShape::Cauchy) => {
                for (wt, l) in weight.iter_mut().zip(lap.iter_mut()) {
                    let c = 1.0 / (1.0 + (*l / es).powi(2));
                    *wt = c as f32;
                    *l *= c as f32 as f64;
                }
            }
            Some(PriorShape::Charbonnier) => {
                for (wt, l) in weight.iter_mut().zip(lap.iter_mut()) {
                    let c = 1.0 / (1.0 + (*l / es).powi(2)).sqrt();
                    *wt = c as f32;
                    *l *= c as f32 as f64;
                }
            }
        }
    }
    crate::simd::avx2_fn!(fn lanes(lap: &mut [f64], weight: &mut [f32], es: f64, shape: Option<PriorShape>) => body);
    lap.par_chunks_mut(4096)
        .zip(weight.par_chunks_mut(4096))
        .for_each(|(lap, weight)| lanes(lap, weight, es, shape));
}

/// Adds the reweighted `|w_ray|` penalty `μ·c(p)·|∇φ + ∇δφ|²`, `c = 1/(1 + |∇φ|²/s²)`, to the
/// texture tensor planes `gg` (diagonal) and its gradient `−μ c ∇φ` to `(au, av)`; returns
/// the mean of `c`.
#[allow(clippy::too_many_arguments)]
fn zero_penalty(
    phi: &[f64],
    gg: &mut [f32],
    au: &mut [f32],
    av: &mut [f32],
    w: usize,
    h: usize,
    mu: f64,
    s: f64,
) -> f64 {
    let n = w * h;
    let (g00, rest) = gg.split_at_mut(n);
    let g11 = &mut rest[n..];
    let inv_s2 = 1.0 / (s * s);
    let sum: f64 = g00
        .par_chunks_mut(w)
        .zip(g11.par_chunks_mut(w))
        .zip(au.par_chunks_mut(w).zip(av.par_chunks_mut(w)))
        .enumerate()
        .with_min_len(8)
        .map(|(v, ((g00, g11), (au, av)))| {
            let mut acc = 0.0f64;
            for u in 0..w {
                let (du, dv) = grad_at(phi, w, h, v, u);
                let c = 1.0 / (1.0 + (du * du + dv * dv) * inv_s2);
                let m = mu * c;
                g00[u] += m as f32;
                g11[u] += m as f32;
                au[u] -= (m * du) as f32;
                av[u] -= (m * dv) as f32;
                acc += c;
            }
            acc
        })
        .sum();
    sum / n as f64
}

/// One row of the sampling pass: the reference at the warped points of row `v`.
struct SampleRow<'a> {
    spline: &'a Spline,
    phi: &'a [f64],
    w: usize,
    h: usize,
    v: usize,
    flow: &'a [f32],
    /// The affine sampling offset of [`RefineReference::refine_ray_offset`].
    offset: Option<&'a [f64; 6]>,
    /// Pixels that carry data (`true`), [`RefineReference::refine_ray_masked`]; `None`: all.
    mask: Option<&'a [bool]>,
}

/// Residual times texture gradient (`ru`, `rv`) and texture tensor (`gg`) along one row;
/// returns the sums of `g_u²` and `g_v²`. Runs with FMA where [`crate::simd::avx2_fma`] allows
/// it: the look-up's fused multiply-adds move each sample by up to a relative `1e-4` from the
/// portable copy, and a whole run by up to [`crate::simd::REFINE_FMA_REL`] of each output's
/// largest magnitude (the only place where the copies' bits differ).
fn sample_row<const N: usize>(
    row: &SampleRow,
    gg: [&mut [f32]; 3],
    ru: &mut [f32],
    rv: &mut [f32],
) -> (f64, f64) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn wide<const N: usize>(
            row: &SampleRow,
            gg: [&mut [f32]; 3],
            ru: &mut [f32],
            rv: &mut [f32],
        ) -> (f64, f64) {
            sample_row_body::<N, true>(row, gg, ru, rv)
        }
        if crate::simd::avx2_fma() {
            // SAFETY: the CPU was just checked to have AVX2 and FMA.
            return unsafe { wide::<N>(row, gg, ru, rv) };
        }
    }
    sample_row_body::<N, false>(row, gg, ru, rv)
}

#[inline(always)]
fn sample_row_body<const N: usize, const FMA: bool>(
    row: &SampleRow,
    gg: [&mut [f32]; 3],
    ru: &mut [f32],
    rv: &mut [f32],
) -> (f64, f64) {
    let (w, h, v) = (row.w, row.h, row.v);
    let [g00, g01, g11] = gg;
    let (mut su, mut sv) = (0.0f64, 0.0f64);
    // ∂φ/∂v along the row as [`grad_at`] takes it.
    let (up, cur, down, fv) = dv_rows(row.phi, w, h, v);
    // One loop, not a closure per pixel: a closure would not inherit the caller's AVX2/FMA.
    for u in 0..w {
        let du = if u == 0 {
            cur[1] - cur[0]
        } else if u == w - 1 {
            cur[w - 1] - cur[w - 2]
        } else {
            0.5 * (cur[u + 1] - cur[u - 1])
        };
        let dv = fv * (down[u] - up[u]);
        let (mut x, mut y) = (u as f64 + du, v as f64 + dv);
        if let Some(o) = row.offset {
            let (uf, vf) = (u as f64, v as f64);
            x += o[0] + o[1] * uf + o[2] * vf;
            y += o[3] + o[4] * uf + o[5] * vf;
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: FMA is set only by the caller that checked AVX2 and FMA.
        let (j, gu, gv) = if FMA {
            unsafe { row.spline.sample_avx::<N>(x, y) }
        } else {
            row.spline.sample_lanes::<N, false>(x, y)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let (j, gu, gv) = row.spline.sample_lanes::<N, false>(x, y);
        if row.mask.is_some_and(|m| !m[u]) {
            ru[u] = 0.0;
            rv[u] = 0.0;
            g00[u] = 0.0;
            g01[u] = 0.0;
            g11[u] = 0.0;
            continue;
        }
        let r = row.flow[u] - j;
        ru[u] = gu * r;
        rv[u] = gv * r;
        g00[u] = gu * gu;
        g01[u] = gu * gv;
        g11[u] = gv * gv;
        su += (gu * gu) as f64;
        sv += (gv * gv) as f64;
    }
    (su, sv)
}

/// The spectral preconditioner: the inverse of the operator with the texture tensor and the
/// prior weight replaced by their means, `σ_u²·sin²θ_u + σ_v²·sin²θ_v + λ w̄ (e_u + e_v)²`,
/// diagonal in the DCT basis (`e = −4 sin²(θ/2)` the Laplacian's eigenvalue, `sin²θ = −e(1 + e/4)`
/// that of the central difference's `DᵀD`). It needs about a third fewer iterations than the
/// plain `−L⁻¹/σ²` for the same residual (the biharmonic prior dominates the high frequencies,
/// which `L⁻¹` under-weights) at the same cost.
fn build_symbol(symbol: &mut [f32], (eu, ev): (&[f64], &[f64]), sig_u: f64, sig_v: f64, lw: f64) {
    let h = ev.len();
    symbol
        .par_chunks_mut(h)
        .enumerate()
        .for_each(|(ku, line)| symbol_line(line, ku, eu[ku], ev, [sig_u, sig_v, lw]));
}

crate::simd::dispatch!(
    /// Line `ku` of [`build_symbol`] (`e_u` its eigenvalue; `s`: σ_u², σ_v², λw̄), in the CPU's
    /// widest lanes (the same arithmetic: the same bits).
    fn symbol_line(line: &mut [f32], ku: usize, e_u: f64, ev: &[f64], s: [f64; 3]) {
        let [sig_u, sig_v, lw] = s;
        let s_u = -e_u * (1.0 + 0.25 * e_u);
        for (kv, (o, &e_v)) in line.iter_mut().zip(ev).enumerate() {
            let s_v = -e_v * (1.0 + 0.25 * e_v);
            let d = sig_u * s_u + sig_v * s_v + lw * (e_u + e_v).powi(2);
            *o = if ku == 0 && kv == 0 || d <= 0.0 { 0.0 } else { (1.0 / d) as f32 };
        }
    }
);

/// Preconditioned conjugate gradients on `A x = b` from `x = 0` (all in `ws`).
fn conjugate_gradients(w: usize, h: usize, lambda: f64, ws: &mut Workspace, b_norm: f64, p: &RefineParams) {
    let Workspace { spectral, gg, weight, symbol, apply, b, x, r, z, q, aq, .. } = ws;
    let op = Normal { w, h, gg, weight, lambda };
    x.fill(0.0);
    r.copy_from_slice(b);
    let mut rz = spectral.apply_symbol_dot(r, z, symbol);
    q.copy_from_slice(z);
    let stop = p.cg_tolerance * b_norm;
    for it in 0..p.cg_iterations {
        let qaq = op.apply(q, aq, apply);
        if !(qaq > 0.0) {
            break;
        }
        let alpha = (rz / qaq) as f32;
        let rr = ops::cg_update(x, r, q, aq, alpha);
        // After the last update x is final: the next direction (a preconditioner application,
        // an eighth of the solve) would go unused.
        if rr.sqrt() < stop || it + 1 == p.cg_iterations {
            break;
        }
        let rz_new = spectral.apply_symbol_dot(r, z, symbol);
        let beta = (rz_new / rz) as f32;
        rz = rz_new;
        ops::cg_direction(q, z, beta);
    }
}

/// Refines the potential `phi` (px², `w_ray = −∇φ`) so that `flow(p) = reference(p + ∇φ(p))`;
/// both planes normalised alike (as [`super::displacement`] prepares them). Returns the refined
/// potential (zero mean). For many frames against one reference, prepare a
/// [`RefineReference`] once instead.
pub fn refine_potential(
    reference: &Plane,
    flow: &Plane,
    phi: Array2<f64>,
    p: &RefineParams,
) -> Result<Array2<f64>> {
    if flow.w != reference.w || flow.h != reference.h || phi.dim() != (reference.h, reference.w) {
        return Err(Error::Shape {
            what: "flow plane and potential (must match the reference)".into(),
            expected: vec![reference.h, reference.w],
            found: vec![flow.h, flow.w],
        });
    }
    if reference.w < 4 || reference.h < 4 {
        return Err(Error::param("reference plane", "under 4×4 pixels"));
    }
    let r = RefineReference::from_plane(reference.clone(), 0.0, 1.0, p)?;
    let mut ws = r.workspace()?;
    r.refine_in(flow, phi, &mut ws, None, None)
}

/// `w_ray = −∇φ` as the `(H, W, 2)` f32 array of the contract.
pub(crate) fn ray_from_potential(phi: &Array2<f64>) -> Array3<f32> {
    let (h, w) = phi.dim();
    let phi = phi.as_standard_layout();
    let x = phi.as_slice().expect("standard layout");
    let mut out = Array3::<f32>::zeros((h, w, 2));
    out.as_slice_mut().expect("fresh array").par_chunks_mut(2 * w).enumerate().for_each(|(v, row)| {
        for u in 0..w {
            let (du, dv) = grad_at(x, w, h, v, u);
            row[2 * u] = -du as f32;
            row[2 * u + 1] = -dv as f32;
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::cases::{render_pair, Field};
    use crate::simulate::background::DotPattern;

    /// The flow image checked and normalised by the windowed estimate's reference gives the
    /// bits of [`RefineReference::refine_ray`] on the raw image; one normalised for another
    /// reference is refused.
    #[test]
    fn normalised_flow_is_taken_over() {
        let p =
            render_pair(Field::Translation { du_px: 0.3, dv_px: -0.2 }, 64, 48, &DotPattern::default(), 3);
        let init = Array3::<f32>::zeros((48, 64, 2));
        let params = RefineParams { steps: 1, ..Default::default() };
        let prepared = RefineReference::new(p.reference.view(), &params).unwrap();
        let windowed = crate::flow::Reference::new(p.reference.view(), &Default::default()).unwrap();
        let (_, plane) = windowed.displacement_and_plane(p.flow.view()).unwrap();
        let a = prepared.refine_ray_normalised(&plane, init.view()).unwrap();
        let b = prepared.refine_ray(p.flow.view(), init.view()).unwrap();
        assert!(a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
        let other = crate::flow::Reference::new(p.flow.view(), &Default::default()).unwrap();
        let (_, foreign) = other.displacement_and_plane(p.flow.view()).unwrap();
        assert!(prepared.refine_ray_normalised(&foreign, init.view()).is_err());
    }

    /// From no prior estimate at all, a sub-pixel translation (w_ray = w) is found to a few
    /// thousandths of a pixel: the fit follows the image equation, not its initial value.
    #[test]
    fn translation_is_recovered_from_zero() {
        let (du, dv) = (0.4f32, -0.25f32);
        let p = render_pair(
            Field::Translation { du_px: du as f64, dv_px: dv as f64 },
            96,
            80,
            &DotPattern::default(),
            5,
        );
        let init = Array3::<f32>::zeros((80, 96, 2));
        assert!(RefineReference::new(
            p.reference.view(),
            &RefineParams { spline_degree: 4, ..Default::default() }
        )
        .is_err());
        let prepared =
            RefineReference::new(p.reference.view(), &RefineParams { steps: 4, ..Default::default() })
                .unwrap();
        assert!(prepared.refine_ray(p.flow.slice(ndarray::s![..79, ..]), init.view()).is_err());
        assert!(prepared.refine_ray(p.flow.view(), init.slice(ndarray::s![.., ..95, ..])).is_err());
        let params = RefineParams { steps: 4, ..Default::default() };
        let w = crate::flow::refine_ray(p.reference.view(), p.flow.view(), init.view(), &params).unwrap();
        let (mut su, mut sv, mut n) = (0.0f64, 0.0f64, 0.0f64);
        for v in 8..72 {
            for u in 8..88 {
                su += w[[v, u, 0]] as f64;
                sv += w[[v, u, 1]] as f64;
                n += 1.0;
            }
        }
        let (mu, mv) = (su / n, sv / n);
        assert!((mu - du as f64).abs() < 5e-3 && (mv - dv as f64).abs() < 5e-3, "mean w_ray ({mu}, {mv})");
        // The prepared reference gives the one-shot result, on a second call too (reused scratch).
        for _ in 0..2 {
            let again = prepared.refine_ray(p.flow.view(), init.view()).unwrap();
            let diff = again.iter().zip(w.iter()).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(diff < 1e-4, "prepared vs one-shot: {diff} px");
        }
    }
}
