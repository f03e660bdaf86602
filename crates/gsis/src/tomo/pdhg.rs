//! The diagonally preconditioned primal–dual iterations of Chambolle and Pock (2011, α = 1)
//! for `min ½‖W^½(A x − b)‖² + λ·TV(x)` subject to `x ≥ 0` on a support, the coarse-to-fine
//! start, and the discrepancy rule (Morozov) that sets λ from the sinogram's noise.

use ndarray::ArrayView2;

use super::geometry::Geometry;
use super::projector::{Projector, Support};
use super::regularised::{visual_hull, TvParams};
use crate::tomo::Result;

/// Buffers of the solver, reused from slice to slice of a batch (one per worker), so that no
/// slice allocates its working arrays.
#[derive(Debug, Default)]
pub(crate) struct Work {
    pub(super) xbar: Vec<f32>,
    pub(super) y: Vec<f32>,
    pub(super) zx: Vec<f32>,
    pub(super) zy: Vec<f32>,
    pub(super) ax: Vec<f32>,
    pub(super) aty: Vec<f32>,
    pub(super) tau: Vec<f32>,
    pub(super) sigma_y: Vec<f32>,
    pub(super) ones: Vec<f32>,
    /// A row of zeros (the dual field above the TV region's first row).
    pub(super) zeros: Vec<f32>,
    pub(super) scratch: Vec<f64>,
    /// The data of the finest level (kg/m³·mm, plume positive) and its slice.
    pub(crate) b: Vec<f32>,
    pub(crate) x: Vec<f32>,
    /// The union of the lanes' supports ([`super::lanes`]).
    pub(super) union: Vec<bool>,
    /// Leave [`super::regularised::TvReport::residual_rel`] at 0 (a batch does not report it).
    pub(crate) skip_residual: bool,
}

/// `v` resized to `len` and set to `value` everywhere, keeping its allocation.
fn reset(v: &mut Vec<f32>, len: usize, value: f32) {
    v.clear();
    v.resize(len, value);
}

/// Weights of the objective: TV weight λ (kg/m³·mm) and each view's data weight.
#[derive(Clone, Copy)]
pub(crate) struct Weights<'a> {
    pub(crate) lambda: f32,
    pub(crate) view_w: &'a [f32],
}

/// Morozov's discrepancy principle for λ: the data residual over the measured views should
/// equal the noise, `‖A x − b‖² = τ²·m·σ²` (m measured bins). Where the solver fits the data
/// more closely than the noise allows, λ grows; where it fits worse, λ falls, never below the
/// prior weight that exact data need (a few views leave a null space that TV must fill).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Discrepancy {
    /// Noise deviation of one bin of the finest level, kg/m³·mm.
    pub(crate) sigma: f64,
    /// τ of the rule.
    pub(crate) tau: f64,
    /// Views that are measured (the first ones); the others are filled in.
    pub(crate) measured_views: usize,
    /// Bounds of λ, kg/m³·mm.
    pub(crate) lambda_min: f32,
    pub(crate) lambda_max: f32,
}

/// Solves on the grid of half the resolution (and recursively below it with
/// [`TvParams::pyramid`]): returns the coarse slice, its geometry and the λ it ended with.
pub(crate) fn coarse_solve(
    proj: &Projector,
    b: ArrayView2<f32>,
    threshold: f64,
    p: &TvParams,
    w: Weights,
    disc: Option<Discrepancy>,
    work: &mut Work,
) -> Result<(Vec<f32>, Geometry, f32)> {
    let g = proj.geometry();
    let pc = proj.coarse().ok_or_else(|| crate::tomo::Error::param("n", "grid too small to halve"))?;
    let gc = pc.geometry();
    let (nc, bc) = (gc.n, gc.bins);
    // Coarse bins average the fine ones with a triangle of ±Δt (weights ¼, ½, ¼): their noise
    // variance is (1/16 + 1/4 + 1/16) = 0.375 of the fine bins'.
    let disc = disc.map(|d| Discrepancy { sigma: d.sigma * 0.375f64.sqrt(), ..d });
    let mut bcoarse = vec![0.0f32; g.views() * bc];
    let sample = |k: usize, t: f64| -> f64 {
        let f = t / g.pixel_mm + (g.bins as f64 - 1.0) / 2.0;
        if f < 0.0 || f > (g.bins - 1) as f64 {
            return 0.0;
        }
        let i = (f as usize).min(g.bins - 2);
        let a = f - i as f64;
        (1.0 - a) * b[[k, i]] as f64 + a * b[[k, i + 1]] as f64
    };
    for k in 0..g.views() {
        for j in 0..bc {
            let t = gc.bin_t_mm(j);
            let dt = g.pixel_mm;
            bcoarse[k * bc + j] =
                (0.25 * sample(k, t - dt) + 0.5 * sample(k, t) + 0.25 * sample(k, t + dt)) as f32;
        }
    }
    let bview = ArrayView2::from_shape((g.views(), bc), &bcoarse).expect("shape");
    let support = visual_hull(pc, bview, threshold, p.hull_margin_px);
    let mut x = vec![0.0f32; nc * nc];
    let mut lambda = w.lambda;
    if !support.is_empty() {
        if p.pyramid && nc / 2 >= 64 && bc >= 64 {
            // A further level below: its result starts this one, with the λ it found.
            let (xcc, gcc, l) = coarse_solve(pc, bview, threshold, p, w, disc, work)?;
            upsample_into(&xcc, &gcc, gc, &support, &mut x);
            lambda = l;
            let w = Weights { lambda, ..w };
            (_, lambda) = pdhg(pc, &support, &bcoarse, &mut x, p.fine_iterations, p, w, disc, work);
        } else {
            (_, lambda) = pdhg(pc, &support, &bcoarse, &mut x, p.coarse_iterations, p, w, disc, work);
        }
    }
    Ok((x, gc.clone(), lambda))
}

/// Bilinear interpolation of the coarse slice onto the fine support.
pub(crate) fn upsample_into(xc: &[f32], gc: &Geometry, g: &Geometry, support: &Support, x: &mut [f32]) {
    let (n, nc) = (g.n, gc.n);
    let half = (nc as f64 - 1.0) / 2.0;
    let at = |iy: usize, ix: usize| xc[iy * nc + ix] as f64;
    support.for_each(|q| {
        let fx = (g.coord_mm(q % n) / gc.voxel_mm + half).clamp(0.0, (nc - 1) as f64);
        let fy = (g.coord_mm(q / n) / gc.voxel_mm + half).clamp(0.0, (nc - 1) as f64);
        let (ix, iy) = ((fx as usize).min(nc - 2), (fy as usize).min(nc - 2));
        let (a, c) = (fx - ix as f64, fy - iy as f64);
        let v = (1.0 - c) * ((1.0 - a) * at(iy, ix) + a * at(iy, ix + 1))
            + c * ((1.0 - a) * at(iy + 1, ix) + a * at(iy + 1, ix + 1));
        x[q] = v as f32;
    });
}

/// The preconditioned primal–dual iterations on `support`, from `x` (updated in place):
/// `b` is the data in kg/m³·mm with the plume positive. With `disc`, λ follows the
/// discrepancy rule as the iterations go. Returns the iterations run and the final λ.
#[allow(clippy::too_many_arguments)]
pub(crate) fn pdhg(
    proj: &Projector,
    support: &Support,
    b: &[f32],
    x: &mut [f32],
    iterations: usize,
    p: &TvParams,
    w: Weights,
    disc: Option<Discrepancy>,
    work: &mut Work,
) -> (usize, f32) {
    let Weights { mut lambda, view_w } = w;
    let g = proj.geometry();
    let (n, bins) = (g.n, g.bins);
    let m = g.views() * bins;
    let Work { xbar, y, zx, zy, ax, aty, tau, sigma_y, ones, zeros, scratch, .. } = work;
    scratch.resize(proj.scratch_len().max(scratch.len()), 0.0);
    // Diagonal preconditioners (Pock & Chambolle 2011, α = 1): row and column sums of |K|;
    // the columns of A are the projector's, the rows depend on the support.
    reset(ones, n * n, 1.0);
    reset(sigma_y, m, 0.0);
    proj.forward(ones, support, sigma_y, scratch);
    let col = proj.column_sums();
    reset(tau, n * n, 0.0);
    let gamma = p.tv_scale as f32;
    sigma_y.iter_mut().for_each(|r| *r = if *r > 1e-6 { 1.0 / *r } else { 0.0 });
    support.for_each(|q| tau[q] = 1.0 / (col[q] + 4.0 * gamma));
    let sigma_z = 1.0 / (2.0 * gamma);
    let mut bound = lambda / gamma;
    // TV region: the support's bounding box grown by two voxels.
    let Some((r0, r1, c0, c1)) = support.bounds_grown(2) else {
        return (0, lambda);
    };
    let measured_views = disc.map_or(0, |d| d.measured_views);
    let target_r2 = disc.map_or(0.0, |d| (d.tau * d.sigma).powi(2) * (measured_views * bins) as f64);

    xbar.clear();
    xbar.extend_from_slice(x);
    reset(y, m, 0.0);
    reset(zx, n * n, 0.0);
    reset(zy, n * n, 0.0);
    reset(ax, m, 0.0);
    reset(aty, n * n, 0.0);
    reset(zeros, n, 0.0);
    let mut it = 0;
    while it < iterations {
        it += 1;
        proj.forward(xbar, support, ax, scratch);
        // ‖A x̄ − b‖ over the measured views, only where the discrepancy rule reads it.
        let adapt = disc.is_some() && it > 4 && it % 2 == 0;
        let mut r2 = 0.0f64;
        for (k, &w) in view_w.iter().enumerate() {
            let rows = k * bins..(k + 1) * bins;
            let (yk, sk) = (&mut y[rows.clone()], &sigma_y[rows.clone()]);
            let (axk, bk) = (&ax[rows.clone()], &b[rows]);
            if adapt && k < measured_views {
                r2 += axk.iter().zip(bk).map(|(&a, &v)| ((a - v) as f64).powi(2)).sum::<f64>();
            }
            if w > 0.0 {
                for (((yj, &sj), &aj), &bj) in yk.iter_mut().zip(sk).zip(axk).zip(bk) {
                    *yj = (*yj + sj * (aj - bj)) / (1.0 + sj / w);
                }
            } else {
                yk.fill(0.0);
            }
        }
        if let Some(d) = disc {
            // ‖A x̄ − b‖ of this iterate against the noise, every other iteration once the
            // first have settled: λ moves by at most 25 % at a time.
            if adapt && r2 > 0.0 {
                let f = (target_r2 / r2).sqrt().clamp(0.8, 1.25) as f32;
                lambda = (lambda * f).clamp(d.lambda_min, d.lambda_max);
                bound = lambda / gamma;
            }
        }
        // Dual TV step over the region; the gradient is 0 across its last column and row,
        // so z stays 0 there (and outside the region, where it is never written).
        let sg = sigma_z * gamma;
        let shrink = |zxq: &mut f32, zyq: &mut f32, gx: f32, gy: f32| {
            let ux = *zxq + sg * gx;
            let uy = *zyq + sg * gy;
            let norm = (ux * ux + uy * uy).sqrt();
            let s = if norm > bound { bound / norm } else { 1.0 };
            *zxq = ux * s;
            *zyq = uy * s;
        };
        for iy in r0..r1 {
            let row = iy * n;
            let xr = &xbar[row + c0..row + c1];
            let (zxr, zyr) = (&mut zx[row + c0..row + c1], &mut zy[row + c0..row + c1]);
            if iy + 1 < r1 {
                let xd = &xbar[row + n + c0..row + n + c1];
                for j in 0..c1 - c0 - 1 {
                    shrink(&mut zxr[j], &mut zyr[j], xr[j + 1] - xr[j], xd[j] - xr[j]);
                }
                let j = c1 - c0 - 1;
                shrink(&mut zxr[j], &mut zyr[j], 0.0, xd[j] - xr[j]);
            } else {
                for j in 0..c1 - c0 - 1 {
                    shrink(&mut zxr[j], &mut zyr[j], xr[j + 1] - xr[j], 0.0);
                }
                let j = c1 - c0 - 1;
                shrink(&mut zxr[j], &mut zyr[j], 0.0, 0.0);
            }
        }
        proj.adjoint(y, support, aty, scratch);
        // Primal step on the support, with ∇ᵀz = −div z (z is 0 on and beyond the region's
        // last column and row and outside it, so no boundary cases but the grid's own edge).
        let check = it % 10 == 0;
        let (mut change, mut norm) = (0.0f64, 0.0f64);
        for &(iy, a, bb) in support.runs() {
            let (iy, a, bb) = (iy as usize, a as usize, bb as usize);
            let row = iy * n;
            let zup: &[f32] = if iy > r0 { &zy[row - n..row] } else { zeros };
            let (zxr, zyr) = (&zx[row..row + n], &zy[row..row + n]);
            let (xr, xbr) = (&mut x[row..row + n], &mut xbar[row..row + n]);
            let (tr, ar) = (&tau[row..row + n], &aty[row..row + n]);
            let step = |ix: usize, div: f32, xr: &mut [f32], xbr: &mut [f32]| {
                let old = xr[ix];
                let new = (old - tr[ix] * (ar[ix] - gamma * div)).max(0.0);
                xr[ix] = new;
                xbr[ix] = 2.0 * new - old;
                (old, new)
            };
            let mut start = a;
            if a == 0 {
                // The grid's first column: no left neighbour.
                let (old, new) = step(0, zxr[0] + zyr[0] - zup[0], xr, xbr);
                if check {
                    change += ((new - old) as f64).powi(2);
                    norm += (new as f64).powi(2);
                }
                start = 1;
            }
            if check {
                for ix in start..bb {
                    let (old, new) = step(ix, zxr[ix] - zxr[ix - 1] + zyr[ix] - zup[ix], xr, xbr);
                    change += ((new - old) as f64).powi(2);
                    norm += (new as f64).powi(2);
                }
            } else {
                for ix in start..bb {
                    step(ix, zxr[ix] - zxr[ix - 1] + zyr[ix] - zup[ix], xr, xbr);
                }
            }
        }
        if check && norm > 0.0 && (change / norm).sqrt() < p.tolerance {
            break;
        }
    }
    (it, lambda)
}

/// `‖A x − b‖/‖b‖` over all views, with the buffers of `work`.
pub(crate) fn residual_rel(
    proj: &Projector,
    support: &Support,
    x: &[f32],
    b: &[f32],
    work: &mut Work,
) -> f64 {
    let m = b.len();
    reset(&mut work.ax, m, 0.0);
    work.scratch.resize(proj.scratch_len().max(work.scratch.len()), 0.0);
    proj.forward(x, support, &mut work.ax, &mut work.scratch);
    let (mut rr, mut bb) = (0.0f64, 0.0f64);
    for (&a, &v) in work.ax.iter().zip(b) {
        rr += ((a - v) as f64).powi(2);
        bb += (v as f64).powi(2);
    }
    (rr / bb.max(1e-300)).sqrt()
}
