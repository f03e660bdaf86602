//! Farnebäck (2003) dense optical flow: polynomial expansion of both images on a Gaussian
//! pyramid, displacement from the change of the linear coefficient `b` (`d = ½A⁻¹(b₁ − b₂)`),
//! averaged over a box or Gaussian window and refined iteratively on warped coefficients.

mod final_smooth;
mod lookup;

use rayon::prelude::*;

use super::filters::{box_half, bspline_prefilter, gaussian_half, resize_bilinear, smooth, Plane};
use super::poly::{Coeffs, PolyBasis};
use crate::flow::{Error, Result};
use final_smooth::final_smoothing;
use lookup::{sample, warp_image};

/// How the flow image's expansion coefficients are looked up at sub-pixel positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Interp {
    /// Bilinear (OpenCV's choice): cheap, biased toward whole-pixel shifts.
    Linear,
    /// Catmull–Rom bicubic: less biased, at ~2× the cost of the update step.
    Cubic,
    /// Cubic B-spline on prefiltered coefficients: the smallest phase error, hence the
    /// smallest sub-pixel bias, at the cost of Catmull–Rom plus one recursive prefilter.
    Spline,
}

/// Parameters of [`farneback`], named and defined as those of OpenCV's
/// `calcOpticalFlowFarneback` so settings carry over; `interp` is ours.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct FarnebackParams {
    /// Scale between pyramid levels, `0 < pyr_scale < 1` (0.5: each level half the previous).
    pub pyr_scale: f64,
    /// Number of levels coarser than the original (0: original only); a level whose smaller
    /// side would fall under 32 px is not built.
    pub levels: usize,
    /// Averaging window, pixels (odd; the Gaussian window has σ = 0.3·(winsize/2)).
    pub winsize: usize,
    /// Refinement iterations on every level.
    pub iterations: usize,
    /// Half-width of the polynomial-expansion neighbourhood, pixels (OpenCV's poly_n).
    pub poly_n: usize,
    /// Standard deviation of the expansion's Gaussian weight, pixels.
    pub poly_sigma: f64,
    /// Gaussian window (OpenCV's `OPTFLOW_FARNEBACK_GAUSSIAN`) instead of a box.
    pub gaussian_window: bool,
    /// Sub-pixel look-up of the flow image's coefficients (or, with `warp`, of its pixels).
    pub interp: Interp,
    /// Ours: every iteration resamples the flow image along the current flow and expands it
    /// afresh, instead of looking up its coefficients at displaced positions. The residual is
    /// then a small translation even where the flow stretches or turns the texture (plumes,
    /// rotations), which removes the bias of the locally-translating model there.
    pub warp: bool,
    /// Ours, with `warp`: σ (pixels) of the smoothing applied to the flow before each
    /// increment, a difference of Gaussians `2·G(σ) − G(σ√2)` that passes linear and quadratic
    /// flows unchanged (no curvature bias on plumes) and stops the increments from piling up
    /// pixel noise; 0 turns it off.
    pub flow_smooth_px: f64,
    /// Ours: a level stops iterating once the root-mean-square change of the flow falls under
    /// this (pixels of that level); `iterations` is then the most it runs. 0: always all.
    pub tolerance_px: f64,
    /// Ours: σ (pixels) of the gated smoothing applied once to the final flow, at half this σ
    /// and then at this σ (0: none). It lowers the random error (sensor noise, texture) where
    /// the field is smooth and leaves it alone where it curves: see `final_gate`.
    pub final_smooth_px: f64,
    /// Ours: order of the final smoothing: 1 a Gaussian `G` (passes linear fields), 2
    /// `1 − (1 − G)² = 2G − G∗G` (passes quadratic fields too: no curvature bias).
    pub final_order: usize,
    /// Ours: a smoothed flow replaces the current one where their locally averaged difference
    /// is under this many robust standard deviations of that difference (fading out to twice
    /// it): there the difference is noise, beyond it is the smoothing's bias. 0: smooth
    /// everywhere (no gate).
    pub final_gate: f64,
    /// Ours: σ (pixels) over which the gate's test averages the difference, so that a smooth
    /// bias stands out of the finer-grained noise.
    pub final_test_px: f64,
    /// Ours: least standard deviation the gate assumes, pixels: on clean pairs, a bias this
    /// small is accepted for the lower random error.
    pub final_floor_px: f64,
    /// Ours: σ (pixels) of a further gated smoothing along one image axis at a time (u, then
    /// v), after the isotropic steps (0: none). A plume's field varies slowly along its axis:
    /// where the isotropic smoothing is refused (the field curves across the plume), the
    /// smoothing along the axis it does not vary on still passes the gate.
    pub final_axis_px: f64,
    /// Ours: σ (pixels) of the local root-mean-square the gate takes of its test statistic
    /// (0: the statistic itself, pointwise), so that a bias crossing zero does not pass.
    pub final_test_rms_px: f64,
}

impl Default for FarnebackParams {
    /// Tuned for BOS (sub-pixel to few-pixel displacements of a random-dot background, plume
    /// gradients up to ~0.15 px/px): two coarser levels and three warped iterations suffice for
    /// displacements of a few pixels; the gated final smoothing (quadratic-passing, σ 12 px
    /// isotropic, then σ 48 px along each axis, its test an RMS over 6 px) takes the random
    /// error down where the field is smooth. See `BENCHMARKS.md`, Displacement.
    fn default() -> Self {
        FarnebackParams {
            pyr_scale: 0.5,
            levels: 2,
            winsize: 31,
            iterations: 3,
            poly_n: 7,
            poly_sigma: 1.5,
            gaussian_window: true,
            interp: Interp::Spline,
            warp: true,
            flow_smooth_px: 3.0,
            tolerance_px: 1e-4,
            final_smooth_px: 12.0,
            final_order: 2,
            final_gate: 2.5,
            final_test_px: 6.0,
            final_floor_px: 0.0005,
            final_axis_px: 48.0,
            final_test_rms_px: 6.0,
        }
    }
}

impl FarnebackParams {
    /// OpenCV's commonly quoted setting (0.5, 4, 31, 10, 7, 1.5, Gaussian), with our B-spline look-up.
    pub fn opencv() -> Self {
        FarnebackParams {
            pyr_scale: 0.5,
            levels: 4,
            winsize: 31,
            iterations: 10,
            poly_n: 7,
            poly_sigma: 1.5,
            gaussian_window: true,
            interp: Interp::Spline,
            warp: false,
            flow_smooth_px: 0.0,
            tolerance_px: 1e-4,
            final_smooth_px: 0.0,
            final_order: 2,
            final_gate: 2.5,
            final_test_px: 6.0,
            final_floor_px: 0.0,
            final_axis_px: 0.0,
            final_test_rms_px: 0.0,
        }
    }

    /// Checks every field's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.pyr_scale > 0.0 && self.pyr_scale < 1.0) {
            return Err(Error::param("pyr_scale", format!("{} is not in (0, 1)", self.pyr_scale)));
        }
        if self.winsize < 3 || self.winsize % 2 == 0 {
            return Err(Error::param("winsize", format!("{} is not an odd number ≥ 3", self.winsize)));
        }
        if self.iterations == 0 {
            return Err(Error::param("iterations", "must be at least 1"));
        }
        if self.poly_n == 0 || self.poly_n > 15 {
            return Err(Error::param("poly_n", format!("{} is not in 1..=15", self.poly_n)));
        }
        if !(self.poly_sigma > 0.0 && self.poly_sigma < 10.0) {
            return Err(Error::param("poly_sigma", format!("{} is not in (0, 10) px", self.poly_sigma)));
        }
        if !(self.tolerance_px >= 0.0) {
            return Err(Error::param("tolerance_px", format!("{} is not ≥ 0", self.tolerance_px)));
        }
        if !(self.final_smooth_px >= 0.0 && self.final_smooth_px <= 200.0) {
            return Err(Error::param(
                "final_smooth_px",
                format!("{} is not in [0, 200] px", self.final_smooth_px),
            ));
        }
        if !(1..=2).contains(&self.final_order) {
            return Err(Error::param("final_order", format!("{} is not 1 or 2", self.final_order)));
        }
        for (name, x) in [
            ("final_gate", self.final_gate),
            ("final_test_px", self.final_test_px),
            ("final_floor_px", self.final_floor_px),
            ("final_axis_px", self.final_axis_px),
            ("final_test_rms_px", self.final_test_rms_px),
        ] {
            if !(x >= 0.0 && x.is_finite()) {
                return Err(Error::param(name, format!("{x} is not a finite number ≥ 0")));
            }
        }
        if self.final_gate > 0.0 && self.final_smooth_px > 0.0 && !(self.final_test_px > 0.0) {
            return Err(Error::param("final_test_px", "must be > 0 when the final smoothing is gated"));
        }
        if !(self.flow_smooth_px >= 0.0 && self.flow_smooth_px <= 50.0) {
            return Err(Error::param(
                "flow_smooth_px",
                format!("{} is not in [0, 50] px", self.flow_smooth_px),
            ));
        }
        Ok(())
    }
}

/// A displacement field as two planes, pixels.
#[derive(Debug, Clone)]
pub struct FlowPlanes {
    /// Along u (columns).
    pub u: Plane,
    /// Along v (rows).
    pub v: Plane,
}

/// The reference side of [`farneback`], the same for every flow image of a camera: the
/// pyramid levels' sizes and the reference's polynomial expansion on each. Prepared once
/// ([`ReferencePyramid::new`]) and reused, it takes the reference's share of the work (one
/// pyramid and one expansion per level) out of every frame.
#[derive(Debug, Clone)]
pub struct ReferencePyramid {
    params: FarnebackParams,
    w: usize,
    h: usize,
    /// Coarsest first: (scale, width, height, expansion of the reference).
    levels: Vec<(f64, usize, usize, Vec<Coeffs>)>,
}

/// Working planes of finished calls, one set (every level) per entry, for the next call of
/// the same sizes: frames reuse them instead of faulting in fresh pages, and memory stays
/// bounded by the number of concurrent calls (cameras run side by side), not of references.
static SCRATCH_POOL: std::sync::Mutex<Vec<Vec<LevelScratch>>> = std::sync::Mutex::new(Vec::new());

/// At most this many sets are kept (the rest are freed).
const POOL_SETS: usize = 4;

/// A set of working planes for levels of sizes `sizes`, from the pool if one fits.
fn take_scratch(sizes: &[(usize, usize)]) -> Vec<LevelScratch> {
    let fits =
        |set: &Vec<LevelScratch>| set.iter().map(|l| (l.warped.w, l.warped.h)).eq(sizes.iter().copied());
    // A poisoned lock only means a panic elsewhere mid-call: the planes are overwritten
    // before use anyway.
    let mut pool = SCRATCH_POOL.lock().unwrap_or_else(|e| e.into_inner());
    match pool.iter().position(fits) {
        Some(i) => pool.swap_remove(i),
        None => {
            drop(pool);
            sizes.iter().map(|&(w, h)| LevelScratch::new(w, h)).collect()
        }
    }
}

/// Returns a set to the pool (or frees it when the pool is full).
fn give_scratch(set: Vec<LevelScratch>) {
    let mut pool = SCRATCH_POOL.lock().unwrap_or_else(|e| e.into_inner());
    if pool.len() < POOL_SETS {
        pool.push(set);
    }
}

/// The working planes of one pyramid level, every one overwritten before it is read.
#[derive(Debug)]
struct LevelScratch {
    /// The flow image's samples or B-spline coefficients (warping).
    coef: Vec<[f32; 1]>,
    /// The flow image's expansion.
    rb: Vec<Coeffs>,
    /// The warped flow image.
    warped: Plane,
    /// The expansion's pass-1 rows.
    hz: Vec<f32>,
    work: Work,
}

impl LevelScratch {
    fn new(w: usize, h: usize) -> Self {
        LevelScratch {
            coef: vec![[0.0]; w * h],
            rb: vec![[0.0; 5]; w * h],
            warped: Plane::zeros(w, h),
            hz: Vec::new(),
            work: Work::new(w, h),
        }
    }
}

impl ReferencePyramid {
    /// Builds the levels of the normalised reference `a` for the parameters `p` (checked).
    pub fn new(a: &Plane, p: &FarnebackParams) -> Result<Self> {
        p.validate()?;
        let (w0, h0) = (a.w, a.h);
        // Coarsest level: as OpenCV, stop before a side would fall under 32 px.
        let mut levels = 0;
        let mut scale = 1.0;
        while levels < p.levels {
            scale *= p.pyr_scale;
            if (w0 as f64 * scale) < 32.0 || (h0 as f64 * scale) < 32.0 {
                break;
            }
            levels += 1;
        }
        let basis = PolyBasis::new(p.poly_n, p.poly_sigma);
        let levels = (0..=levels)
            .rev()
            .map(|k| {
                let s = p.pyr_scale.powi(k as i32);
                let (w, h) =
                    (((w0 as f64 * s).round() as usize).max(1), ((h0 as f64 * s).round() as usize).max(1));
                (s, w, h, basis.expand(&level_image(a, s, w, h)))
            })
            .collect();
        Ok(ReferencePyramid { params: p.clone(), w: w0, h: h0, levels })
    }

    /// The parameters the pyramid was built for.
    pub fn params(&self) -> &FarnebackParams {
        &self.params
    }
}

/// Farnebäck flow from `a` to `b` (both normalised, same size): `d(q)` such that the content
/// at `q` of `a` is at `q + d(q)` in `b`, starting from `init` (full-resolution) if given.
pub fn farneback(a: &Plane, b: &Plane, p: &FarnebackParams, init: Option<&FlowPlanes>) -> Result<FlowPlanes> {
    farneback_from(&ReferencePyramid::new(a, p)?, b, init)
}

/// [`farneback`] against a prepared reference (`b` of the reference's size).
pub(crate) fn farneback_from(
    r: &ReferencePyramid,
    b: &Plane,
    init: Option<&FlowPlanes>,
) -> Result<FlowPlanes> {
    let p = &r.params;
    if (b.w, b.h) != (r.w, r.h) {
        return Err(Error::Shape {
            what: "flow image (must match the reference image)".into(),
            expected: vec![r.h, r.w],
            found: vec![b.h, b.w],
        });
    }
    let basis = PolyBasis::new(p.poly_n, p.poly_sigma);
    let window = if p.gaussian_window {
        let m = p.winsize / 2;
        gaussian_half(0.3 * m as f64, m)
    } else {
        box_half(p.winsize / 2)
    };
    let dog = if p.flow_smooth_px > 0.0 {
        let r = (4.5 * p.flow_smooth_px).ceil() as usize;
        let (k1, k2) = (gaussian_half(p.flow_smooth_px, r), gaussian_half(p.flow_smooth_px * 2f64.sqrt(), r));
        k1.iter().zip(&k2).map(|(a, b)| 2.0 * a - b).collect()
    } else {
        vec![1.0]
    };
    let mut flow: Option<FlowPlanes> = None;
    let sizes: Vec<(usize, usize)> = r.levels.iter().map(|&(_, w, h, _)| (w, h)).collect();
    let mut scratch = take_scratch(&sizes);
    for ((s, w, h, ra), sc) in r.levels.iter().zip(scratch.iter_mut()) {
        let (s, w, h) = (*s, *w, *h);
        let lb = level_image(b, s, w, h);
        let LevelScratch { coef: lb_coef, rb, warped, hz, work } = sc;
        // Without warping: the flow image's coefficients, looked up at displaced positions.
        // With warping: the flow image itself, resampled each iteration.
        let warp = p.warp;
        if warp {
            lb_coef.iter_mut().zip(&lb.data).for_each(|(c, &x)| *c = [x]);
            if p.interp == Interp::Spline {
                bspline_prefilter(lb_coef, w, h);
            }
        } else {
            basis.expand_into(&lb, hz, rb);
            if p.interp == Interp::Spline {
                bspline_prefilter(rb, w, h);
            }
        }
        let mut f = match (flow.take(), init) {
            (Some(prev), _) => resize_flow(&prev, w, h),
            (None, Some(i)) => resize_flow(i, w, h),
            (None, None) => FlowPlanes { u: Plane::zeros(w, h), v: Plane::zeros(w, h) },
        };
        for _ in 0..p.iterations {
            if warp {
                warp_image(lb_coef, &f, p.interp, warped);
                basis.expand_into(warped, hz, rb);
            }
            update_matrices(ra, rb, &f, p.poly_n, p.interp, warp, work);
            for c in 0..5 {
                smooth(&work.m[c], &mut work.blurred[c], &window, &window, &mut work.tmp);
            }
            if warp && p.flow_smooth_px > 0.0 {
                smooth_flow(&mut f, &dog, &mut work.tmp, &mut work.scratch);
            }
            let change = solve(&work.blurred, &mut f, warp);
            // Converged: further iterations would not move the flow measurably.
            if change < p.tolerance_px {
                break;
            }
        }
        flow = Some(f);
    }
    give_scratch(scratch);
    let mut f = flow.expect("at least the original level");
    if p.final_smooth_px > 0.0 {
        final_smoothing(&mut f, p);
    }
    Ok(f)
}

/// Scratch planes of one level: the five matrix fields before and after the window.
#[derive(Debug)]
struct Work {
    m: Vec<Plane>,
    blurred: Vec<Plane>,
    tmp: Plane,
    scratch: Plane,
}

impl Work {
    fn new(w: usize, h: usize) -> Self {
        Work {
            m: (0..5).map(|_| Plane::zeros(w, h)).collect(),
            blurred: (0..5).map(|_| Plane::zeros(w, h)).collect(),
            tmp: Plane::zeros(w, h),
            scratch: Plane::zeros(w, h),
        }
    }
}

/// The image of pyramid level at scale `s`: anti-alias smoothing (σ = (1/s − 1)/2 as OpenCV),
/// then bilinear resampling to `w × h`.
fn level_image(img: &Plane, s: f64, w: usize, h: usize) -> Plane {
    if w == img.w && h == img.h {
        return img.clone();
    }
    let sigma = (1.0 / s - 1.0) * 0.5;
    let k = gaussian_half(sigma, (3.0 * sigma).ceil() as usize);
    let (mut out, mut tmp) = (Plane::zeros(img.w, img.h), Plane::zeros(img.w, img.h));
    smooth(img, &mut out, &k, &k, &mut tmp);
    resize_bilinear(&out, w, h)
}

/// Carries a flow to another grid size, scaling its vectors by the size ratio per axis.
pub(crate) fn resize_flow(f: &FlowPlanes, w: usize, h: usize) -> FlowPlanes {
    let (su, sv) = (w as f32 / f.u.w as f32, h as f32 / f.u.h as f32);
    let mut u = resize_bilinear(&f.u, w, h);
    let mut v = resize_bilinear(&f.v, w, h);
    u.data.iter_mut().for_each(|x| *x *= su);
    v.data.iter_mut().for_each(|x| *x *= sv);
    FlowPlanes { u, v }
}

/// The per-pixel normal equations `AᵀA d = AᵀΔb` of Farnebäck's eq. (with A and b averaged
/// between the two expansions), weighted down near the border where the expansion sees
/// replicated pixels, and zero where the displaced position leaves the image.
fn update_matrices(
    ra: &[Coeffs],
    rb: &[Coeffs],
    f: &FlowPlanes,
    n: usize,
    interp: Interp,
    warped: bool,
    work: &mut Work,
) {
    let w = f.u.w;
    let [m0, m1, m2, m3, m4] = &mut work.m[..] else { unreachable!() };
    m0.data
        .par_chunks_mut(w)
        .zip(m1.data.par_chunks_mut(w))
        .zip(m2.data.par_chunks_mut(w))
        .zip(m3.data.par_chunks_mut(w))
        .zip(m4.data.par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, ((((o0, o1), o2), o3), o4))| {
            let rows = Rows { ra, rb, f, n, interp, warped };
            update_row(&rows, v, [o0, o1, o2, o3, o4]);
        });
}

/// What one row of [`update_matrices`] reads.
struct Rows<'a> {
    ra: &'a [Coeffs],
    rb: &'a [Coeffs],
    f: &'a FlowPlanes,
    n: usize,
    interp: Interp,
    warped: bool,
}

crate::simd::dispatch!(
    /// Row `v` of the normal-equation fields.
    fn update_row(rows: &Rows, v: usize, out: [&mut [f32]; 5]) {
        let Rows { ra, rb, f, n, interp, warped } = *rows;
        let [o0, o1, o2, o3, o4] = out;
        let (w, h) = (f.u.w, f.u.h);
        let inv_ramp = 1.0 / (n + 1) as f32;
        let (wm, hm) = ((w - 1) as f32, (h - 1) as f32);
        // Weight falling linearly to zero over the last n + 1 pixels, where the expansion sees
        // replicated pixels; zero outside the image (branch-free so the loop vectorises).
        let edge = |x: f32, last: f32| ((x.min(last - x) + 1.0) * inv_ramp).clamp(0.0, 1.0);
        let ey = edge(v as f32, hm);
        let row = v * w..(v + 1) * w;
        let (fu, fv, r1s) = (&f.u.data[row.clone()], &f.v.data[row.clone()], &ra[row.clone()]);
        let r2s = if warped { &rb[row] } else { &rb[..0] };
        let (o0, o1, o2, o3, o4) = (&mut o0[..w], &mut o1[..w], &mut o2[..w], &mut o3[..w], &mut o4[..w]);
        let (fu, fv, r1s) = (&fu[..w], &fv[..w], &r1s[..w]);
        if warped {
            // The warped flow image already holds its content from x + d at x: no look-up, and
            // the systems hold the residual motion only (added to the flow after the window, so
            // the window does not re-smooth the flow already found).
            for u in 0..w {
                let (x, y) = (u as f32 + fu[u], v as f32 + fv[u]);
                let inside = x >= 0.0 && y >= 0.0 && x <= wm && y <= hm;
                let wt = ey.min(edge(u as f32, wm)).min(edge(x, wm)).min(edge(y, hm));
                let wt = if inside { wt } else { 0.0 };
                let (r1, r2) = (&r1s[u], &r2s[u]);
                let a11 = 0.5 * wt * (r1[2] + r2[2]);
                let a22 = 0.5 * wt * (r1[3] + r2[3]);
                let a12 = 0.5 * wt * (r1[4] + r2[4]);
                let db1 = 0.5 * wt * (r1[0] - r2[0]);
                let db2 = 0.5 * wt * (r1[1] - r2[1]);
                o0[u] = a11 * a11 + a12 * a12;
                o1[u] = a12 * (a11 + a22);
                o2[u] = a22 * a22 + a12 * a12;
                o3[u] = a11 * db1 + a12 * db2;
                o4[u] = a12 * db1 + a22 * db2;
            }
            return;
        }
        for u in 0..w {
            let (du, dv) = (fu[u], fv[u]);
            let (x, y) = (u as f32 + du, v as f32 + dv);
            let inside = x >= 0.0 && y >= 0.0 && x <= wm && y <= hm;
            let wt = ey.min(edge(u as f32, wm)).min(edge(x, wm)).min(edge(y, hm));
            if !inside || wt <= 0.0 {
                (o0[u], o1[u], o2[u], o3[u], o4[u]) = (0.0, 0.0, 0.0, 0.0, 0.0);
                continue;
            }
            let r1 = &r1s[u];
            let r2 = sample(rb, w, h, x, y, interp);
            let a11 = 0.5 * (r1[2] + r2[2]);
            let a22 = 0.5 * (r1[3] + r2[3]);
            let a12 = 0.5 * (r1[4] + r2[4]);
            let db1 = 0.5 * (r1[0] - r2[0]) + a11 * du + a12 * dv;
            let db2 = 0.5 * (r1[1] - r2[1]) + a12 * du + a22 * dv;
            let (a11, a12, a22, db1, db2) = (wt * a11, wt * a12, wt * a22, wt * db1, wt * db2);
            o0[u] = a11 * a11 + a12 * a12;
            o1[u] = a12 * (a11 + a22);
            o2[u] = a22 * a22 + a12 * a12;
            o3[u] = a11 * db1 + a12 * db2;
            o4[u] = a12 * db1 + a22 * db2;
        }
    }
);

/// Smooths both flow components with the half kernel `k`, through the scratch planes.
fn smooth_flow(f: &mut FlowPlanes, k: &[f32], tmp: &mut Plane, scratch: &mut Plane) {
    for pl in [&mut f.u, &mut f.v] {
        std::mem::swap(pl, scratch);
        smooth(scratch, pl, k, k, tmp);
    }
}

crate::simd::dispatch!(
    /// One row of [`solve`]: the flow updated in place, the squared changes into the scratch
    /// `d2`; returns their sum (in pixel order). In the CPU's widest lanes (the same bits).
    fn solve_row(
        m: [&[f32]; 5],
        fu: &mut [f32],
        fv: &mut [f32],
        d2: &mut [f32],
        lambda: f32,
        increment: bool,
    ) -> f32 {
        let w = fu.len();
        let [m0, m1, m2, m3, m4] = m;
        let (m0, m1, m2, m3, m4) = (&m0[..w], &m1[..w], &m2[..w], &m3[..w], &m4[..w]);
        let (fv, d2) = (&mut fv[..w], &mut d2[..w]);
        // Per pixel first (a loop that vectorises), then the squared changes summed in
        // pixel order (one order in every copy: the same sum).
        for u in 0..w {
            let (g11, g12, g22) = (m0[u] + lambda, m1[u], m2[u] + lambda);
            let inv = 1.0 / (g11 * g22 - g12 * g12);
            let (nu, nv) = if increment {
                let (h1, h2) = (m3[u], m4[u]);
                (fu[u] + (g22 * h1 - g12 * h2) * inv, fv[u] + (g11 * h2 - g12 * h1) * inv)
            } else {
                let (h1, h2) = (m3[u] + lambda * fu[u], m4[u] + lambda * fv[u]);
                ((g22 * h1 - g12 * h2) * inv, (g11 * h2 - g12 * h1) * inv)
            };
            d2[u] = (nu - fu[u]).powi(2) + (nv - fv[u]).powi(2);
            (fu[u], fv[u]) = (nu, nv);
        }
        let mut sq = 0.0f32;
        for &x in d2.iter() {
            sq += x;
        }
        sq
    }
);

/// Solves the window-averaged 2×2 systems, regularised toward the current flow so that
/// textureless windows keep it instead of jumping to zero; `increment`: the systems hold the
/// residual motion, added to the flow.
/// Returns the root-mean-square change of the flow, pixels.
fn solve(m: &[Plane], f: &mut FlowPlanes, increment: bool) -> f64 {
    let w = f.u.w;
    // λ relative to the image's typical structure tensor: scale-free.
    let mean_tr: f64 = m[0].data.par_iter().zip(&m[2].data).map(|(&a, &b)| (a + b) as f64).sum::<f64>()
        / m[0].data.len() as f64;
    let lambda = (1e-4 * mean_tr).max(1e-30) as f32;
    let sq: f64 =
        f.u.data
            .par_chunks_mut(w)
            .zip(f.v.data.par_chunks_mut(w))
            .enumerate()
            .map_init(
                || vec![0.0f32; w],
                |d2, (v, (fu, fv))| {
                    let row = v * w..(v + 1) * w;
                    let rows = [0, 1, 2, 3, 4].map(|c| &m[c].data[row.clone()]);
                    solve_row(rows, fu, fv, &mut d2[..], lambda, increment) as f64
                },
            )
            .sum();
    (sq / f.u.data.len() as f64).sqrt()
}
