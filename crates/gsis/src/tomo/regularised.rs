//! The default few-view method: total variation with a sign constraint (Δρ ≥ 0 for a dense
//! plume, ≤ 0 for a hot one, the sign read from the data), the disc and the views' visual hull
//! as support, solved by the diagonally preconditioned primal–dual algorithm of Chambolle and
//! Pock (2011) for `min ½‖A x − b‖² + λ·TV(x)`.
//!
//! Why: six views over 100° leave a large null space; least squares alone (SART, SIRT) fills
//! it with streaks. The hull removes every voxel some view sees empty, the sign removes the
//! negative half of the null space, and TV picks the simplest plume that fits.

use ndarray::{Array2, ArrayView2};

use super::geometry::Geometry;
use super::projector::{Projector, Support};
use crate::error::{Error, Result};

/// Parameters of the TV reconstruction.
#[derive(Debug, Clone, PartialEq)]
pub struct TvParams {
    /// Most primal–dual iterations without the coarse start (default 60: on the phantoms the
    /// error is lowest near 60, later iterations flatten smooth plumes toward the TV
    /// minimiser).
    pub iterations: usize,
    /// Stop when the relative change of the slice over 10 iterations falls below this
    /// (default 1e-4).
    pub tolerance: f64,
    /// TV weight λ relative to the largest projection, dimensionless (default 0.02).
    pub lambda_rel: f64,
    /// Visual hull: a voxel is kept only where every view's projection exceeds this fraction
    /// of the largest projection (default 0.01), and three noise deviations.
    pub hull_rel: f64,
    /// Voxels added around the hull (default 1).
    pub hull_margin_px: usize,
    /// Force the sign of Δρ (`Some(1.0)` dense, `Some(-1.0)` light); default from the data.
    pub sign: Option<f64>,
    /// Balance of the TV block against the projector in the preconditioner (default 1).
    pub tv_scale: f64,
    /// Iterations on the half-resolution grid before the full one (default 60; 0 turns the
    /// coarse start off and the full-resolution budget is then `iterations`).
    pub coarse_iterations: usize,
    /// Full-resolution iterations after a coarse start (default 8).
    pub fine_iterations: usize,
    /// More than two levels: halve the grid until it is under 128 voxels across, run
    /// `coarse_iterations` there and `fine_iterations` on every finer level (default false).
    pub pyramid: bool,
    /// Iterations from a warm start (the previous slice of a batch; default 8: on a drifting
    /// jet volume 4, 8 and 15 give volume errors 0.062, 0.073, 0.077, so fewer is not worse
    /// while slices change slowly).
    pub warm_iterations: usize,
    /// In [`crate::tomo::reconstruct_batch`], start each slice from its predecessor's result
    /// (default true: neighbouring slices of a plume differ little).
    pub warm_start_batch: bool,
    /// Fill the missing wedge ([`crate::tomo::wedge`]): views are added, interpolated in angle,
    /// wherever neighbouring directions lie more than this many degrees apart (0: off; default
    /// 20: on six views over 40–140° it adds 160°, 180° and 200°; the jets' peak error goes
    /// from −8 % to −1 %, see bench/tomo/PIPELINE_RESULTS.md).
    pub fill_gap_deg: f64,
    /// Weight of the filled views in the data term, relative to the measured ones (default 1;
    /// 0.3 and 0.5 measured the same).
    pub filled_view_weight: f64,
}

impl Default for TvParams {
    fn default() -> Self {
        TvParams {
            iterations: 60,
            tolerance: 1e-4,
            lambda_rel: 0.02,
            hull_rel: 0.01,
            hull_margin_px: 1,
            sign: None,
            tv_scale: 1.0,
            coarse_iterations: 60,
            fine_iterations: 8,
            pyramid: false,
            warm_iterations: 8,
            warm_start_batch: true,
            fill_gap_deg: 20.0,
            filled_view_weight: 1.0,
        }
    }
}

/// What a TV reconstruction found besides the slice.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TvReport {
    /// Sign of Δρ used (+1 or −1; 0 for an empty slice).
    pub sign: f64,
    /// Voxels in the support (hull ∩ disc).
    pub support_voxels: usize,
    /// Iterations run.
    pub iterations: usize,
    /// Relative residual `‖A x − b‖/‖b‖` at the end.
    pub residual_rel: f64,
    /// Robust estimate of the noise deviation of the sinogram, kg/m².
    pub noise_kg_m2: f64,
}

/// Noise deviation of a sinogram from the median absolute second difference along `t`
/// (a smooth projection has almost none; white noise of deviation σ gives √6·σ).
pub fn noise_estimate(b: ArrayView2<f32>) -> f64 {
    let mut d: Vec<f64> = Vec::new();
    for row in b.outer_iter() {
        for w in row.as_slice().map(|s| s.windows(3).collect::<Vec<_>>()).unwrap_or_default() {
            d.push((w[0] as f64 - 2.0 * w[1] as f64 + w[2] as f64).abs());
        }
    }
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    1.4826 * *m / 6f64.sqrt()
}

/// Visual hull ∩ disc: voxels where every view's projection (interpolated at the voxel's `t`)
/// exceeds `threshold`, grown by `margin` voxels. Views that do not cover a voxel's `t` leave
/// it in.
pub fn visual_hull(proj: &Projector, b: ArrayView2<f32>, threshold: f64, margin: usize) -> Support {
    let g = proj.geometry();
    let n = g.n;
    let bins = g.bins;
    let trig: Vec<(f64, f64)> = g.angles_deg.iter().map(|a| a.to_radians().sin_cos()).collect();
    let mut mask = vec![false; n * n];
    // Each view bounds the hull to the strip t_lo ≤ t ≤ t_hi where it sees anything; per row
    // the strips give a column range, and only voxels there are tested in full.
    let r_disc = 0.5 * g.diameter_mm;
    let strips: Vec<(f64, f64)> = (0..g.views())
        .map(|k| {
            let above: Vec<usize> = (0..bins).filter(|&j| b[[k, j]] as f64 > threshold).collect();
            match (above.first(), above.last()) {
                // Voxels beyond a detector that does not cover the disc stay in: no bound.
                _ if g.bin_t_mm(0) > -r_disc || g.bin_t_mm(bins - 1) < r_disc => {
                    (f64::NEG_INFINITY, f64::INFINITY)
                }
                // A plume reaching the detector's end may go on beyond it: no bound there.
                (Some(&lo), Some(&hi)) => (
                    if lo == 0 { f64::NEG_INFINITY } else { g.bin_t_mm(lo - 1) },
                    if hi + 1 >= bins { f64::INFINITY } else { g.bin_t_mm(hi + 1) },
                ),
                _ => (f64::INFINITY, f64::NEG_INFINITY),
            }
        })
        .collect();
    let test = |p: usize| -> bool {
        let (x, y) = (g.coord_mm(p % n), g.coord_mm(p / n));
        trig.iter().enumerate().all(|(k, &(s, c))| {
            let f = (-x * s + y * c) / g.pixel_mm + (bins as f64 - 1.0) / 2.0;
            if f < 0.0 || f > (bins - 1) as f64 {
                return true;
            }
            let i = (f as usize).min(bins - 2);
            let a = f - i as f64;
            let v = (1.0 - a) * b[[k, i]] as f64 + a * b[[k, i + 1]] as f64;
            v > threshold
        })
    };
    for &(iy, a, e) in proj.disc().runs() {
        let (mut lo, mut hi) = (a as f64, e as f64 - 1.0);
        let y = g.coord_mm(iy as usize);
        for (k, &(s, c)) in trig.iter().enumerate() {
            let (t_lo, t_hi) = strips[k];
            // t(ix) = −X(ix)·sin θ + Y·cos θ, X(ix) = coord(0) + ix·h.
            let t0 = -g.coord_mm(0) * s + y * c;
            let dt = -g.voxel_mm * s;
            if t_lo > t_hi {
                lo = f64::INFINITY;
                break;
            }
            if dt.abs() < 1e-12 {
                if t0 < t_lo || t0 > t_hi {
                    lo = f64::INFINITY;
                    break;
                }
                continue;
            }
            let (i1, i2) = ((t_lo - t0) / dt, (t_hi - t0) / dt);
            lo = lo.max(i1.min(i2).floor());
            hi = hi.min(i1.max(i2).ceil());
        }
        if lo > hi {
            continue;
        }
        let row = iy as usize * n;
        for ix in lo.max(a as f64) as usize..=(hi.min(e as f64 - 1.0) as usize) {
            mask[row + ix] = test(row + ix);
        }
    }
    for _ in 0..margin {
        let prev = mask.clone();
        for iy in 0..n {
            for ix in 0..n {
                let p = iy * n + ix;
                if !prev[p]
                    && ((ix > 0 && prev[p - 1])
                        || (ix + 1 < n && prev[p + 1])
                        || (iy > 0 && prev[p - n])
                        || (iy + 1 < n && prev[p + n]))
                {
                    mask[p] = true;
                }
            }
        }
    }
    let disc = proj.disc().mask();
    Support::from_fn(n, |iy, ix| mask[iy * n + ix] && disc[iy * n + ix])
}

/// Sign of a sinogram's content: that of the view sum largest in magnitude.
pub fn data_sign(b: ArrayView2<f32>) -> f64 {
    let best = b
        .outer_iter()
        .map(|r| r.iter().map(|&v| v as f64).sum::<f64>())
        .max_by(|a, b| a.abs().total_cmp(&b.abs()))
        .unwrap_or(0.0);
    if best > 0.0 {
        1.0
    } else if best < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Weights of the objective: TV weight λ (kg/m³·mm) and each view's data weight.
#[derive(Clone, Copy)]
struct Weights<'a> {
    lambda: f32,
    view_w: &'a [f32],
}

/// Solves on the grid of half the resolution: returns the coarse slice and its geometry.
fn coarse_solve(
    proj: &Projector,
    b: ArrayView2<f32>,
    threshold: f64,
    p: &TvParams,
    w: Weights,
) -> Result<(Vec<f32>, Geometry)> {
    let g = proj.geometry();
    let nc = g.n / 2;
    let bc = g.bins.div_ceil(2);
    let gc = Geometry::new(
        g.angles_deg.clone(),
        bc,
        2.0 * g.pixel_mm,
        nc,
        g.voxel_mm * g.n as f64 / nc as f64,
        g.diameter_mm,
    )?;
    // Coarse bins average the fine ones with a triangle of ±Δt (weights ¼, ½, ¼).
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
    let pc = Projector::new(&gc);
    let bview = ArrayView2::from_shape((g.views(), bc), &bcoarse).expect("shape");
    let support = visual_hull(&pc, bview, threshold, p.hull_margin_px);
    let mut x = vec![0.0f32; nc * nc];
    if !support.is_empty() {
        if p.pyramid && nc / 2 >= 64 && bc >= 64 {
            // A further level below: its result starts this one.
            let (xcc, gcc) = coarse_solve(&pc, bview, threshold, p, w)?;
            upsample_into(&xcc, &gcc, &gc, &support, &mut x);
            pdhg(&pc, &support, &bcoarse, &mut x, p.fine_iterations, p, w);
        } else {
            pdhg(&pc, &support, &bcoarse, &mut x, p.coarse_iterations, p, w);
        }
    }
    Ok((x, gc))
}

/// Bilinear interpolation of the coarse slice onto the fine support.
fn upsample_into(xc: &[f32], gc: &Geometry, g: &Geometry, support: &Support, x: &mut [f32]) {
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
/// `b` is the data in kg/m³·mm with the plume positive. Returns the iterations run.
fn pdhg(
    proj: &Projector,
    support: &Support,
    b: &[f32],
    x: &mut [f32],
    iterations: usize,
    p: &TvParams,
    w: Weights,
) -> usize {
    let Weights { lambda, view_w } = w;
    let g = proj.geometry();
    let (n, views, bins) = (g.n, g.views(), g.bins);
    let m = views * bins;
    let mut scratch = vec![0.0f64; proj.scratch_len()];
    // Diagonal preconditioners (Pock & Chambolle 2011, α = 1): row and column sums of |K|.
    let ones = vec![1.0f32; n * n];
    let mut row_sum = vec![0.0f32; m];
    proj.forward(&ones, support, &mut row_sum, &mut scratch);
    let ones_m = vec![1.0f32; m];
    let mut col_sum = vec![0.0f32; n * n];
    proj.adjoint(&ones_m, support, &mut col_sum, &mut scratch);
    let gamma = p.tv_scale as f32;
    let sigma_y: Vec<f32> = row_sum.iter().map(|&r| if r > 1e-6 { 1.0 / r } else { 0.0 }).collect();
    let mut tau = vec![0.0f32; n * n];
    support.for_each(|q| tau[q] = 1.0 / (col_sum[q] + 4.0 * gamma));
    let sigma_z = 1.0 / (2.0 * gamma);
    let bound = lambda / gamma;
    // TV region: the support's bounding box grown by two voxels.
    let (mut r0, mut r1, mut c0, mut c1) = (n, 0, n, 0);
    for &(iy, a, bb) in support.runs() {
        r0 = r0.min(iy as usize);
        r1 = r1.max(iy as usize + 1);
        c0 = c0.min(a as usize);
        c1 = c1.max(bb as usize);
    }
    let (r0, r1, c0, c1) = (r0.saturating_sub(2), (r1 + 2).min(n), c0.saturating_sub(2), (c1 + 2).min(n));

    let mut xbar = x.to_vec();
    let mut y = vec![0.0f32; m];
    let mut zx = vec![0.0f32; n * n];
    let mut zy = vec![0.0f32; n * n];
    let mut ax = vec![0.0f32; m];
    let mut aty = vec![0.0f32; n * n];
    let mut it = 0;
    while it < iterations {
        it += 1;
        proj.forward(&xbar, support, &mut ax, &mut scratch);
        for i in 0..m {
            let s = sigma_y[i];
            let w = view_w[i / bins];
            y[i] = if w > 0.0 { (y[i] + s * (ax[i] - b[i])) / (1.0 + s / w) } else { 0.0 };
        }
        for iy in r0..r1 {
            for ix in c0..c1 {
                let q = iy * n + ix;
                let gx = if ix + 1 < c1 { xbar[q + 1] - xbar[q] } else { 0.0 };
                let gy = if iy + 1 < r1 { xbar[q + n] - xbar[q] } else { 0.0 };
                let ux = zx[q] + sigma_z * gamma * gx;
                let uy = zy[q] + sigma_z * gamma * gy;
                let norm = (ux * ux + uy * uy).sqrt();
                let shrink = if norm > bound { bound / norm } else { 1.0 };
                zx[q] = ux * shrink;
                zy[q] = uy * shrink;
            }
        }
        proj.adjoint(&y, support, &mut aty, &mut scratch);
        let mut change = 0.0f64;
        let mut norm = 0.0f64;
        for &(iy, a, bb) in support.runs() {
            let iy = iy as usize;
            for ix in a as usize..bb as usize {
                let q = iy * n + ix;
                // ∇ᵀz = −div z with the region's boundary terms.
                let mut div = 0.0;
                if ix + 1 < c1 {
                    div += zx[q];
                }
                if ix > c0 {
                    div -= zx[q - 1];
                }
                if iy + 1 < r1 {
                    div += zy[q];
                }
                if iy > r0 {
                    div -= zy[q - n];
                }
                let old = x[q];
                let new = (old - tau[q] * (aty[q] - gamma * div)).max(0.0);
                x[q] = new;
                xbar[q] = 2.0 * new - old;
                change += ((new - old) as f64).powi(2);
                norm += (new as f64).powi(2);
            }
        }
        if it % 10 == 0 && norm > 0.0 && (change / norm).sqrt() < p.tolerance {
            break;
        }
    }
    it
}

/// TV reconstruction of one slice: `sino` holds ρ* in kg/m² `(views, bins)` for the
/// projector's geometry; returns Δρ in kg/m³ `(n, n)`, 0 outside the support.
pub fn reconstruct_tv(
    proj: &Projector,
    sino: ArrayView2<f32>,
    p: &TvParams,
) -> Result<(Array2<f32>, TvReport)> {
    reconstruct_tv_warm(proj, sino, p, None)
}

/// [`reconstruct_tv`] started from `init` (Δρ in kg/m³ `(n, n)`, e.g. the neighbouring slice
/// of a volume): then only [`TvParams::warm_iterations`] run at full resolution and no coarse
/// start.
pub fn reconstruct_tv_warm(
    proj: &Projector,
    sino: ArrayView2<f32>,
    p: &TvParams,
    init: Option<ArrayView2<f32>>,
) -> Result<(Array2<f32>, TvReport)> {
    let views = proj.geometry().views();
    reconstruct_tv_filled(proj, sino, p, init, views)
}

/// [`reconstruct_tv_warm`] on a sinogram whose first `measured` views are measured and the
/// rest filled in ([`crate::tomo::wedge`]), those weighted by [`TvParams::filled_view_weight`].
pub fn reconstruct_tv_filled(
    proj: &Projector,
    sino: ArrayView2<f32>,
    p: &TvParams,
    init: Option<ArrayView2<f32>>,
    measured: usize,
) -> Result<(Array2<f32>, TvReport)> {
    let g = proj.geometry();
    let view_w: Vec<f32> =
        (0..g.views()).map(|k| if k < measured { 1.0 } else { p.filled_view_weight as f32 }).collect();
    let (n, views, bins) = (g.n, g.views(), g.bins);
    if sino.dim() != (views, bins) {
        return Err(Error::Shape {
            what: "tomo sinogram".into(),
            expected: vec![views, bins],
            found: sino.shape().to_vec(),
        });
    }
    if let Some(v) = sino.iter().find(|v| !v.is_finite()) {
        return Err(Error::stage("tomo", format!("sinogram holds a non-finite value {v}")));
    }
    let noise = noise_estimate(sino);
    let sign = p.sign.unwrap_or_else(|| data_sign(sino));
    let mut report = TvReport { sign, noise_kg_m2: noise, ..Default::default() };
    let mut out = Array2::zeros((n, n));
    if sign == 0.0 {
        return Ok((out, report));
    }
    // Data in kg/m³·mm, the projector's unit, with the plume made positive.
    let b: Vec<f32> = sino.iter().map(|&v| (v as f64 * 1e3 * sign) as f32).collect();
    let bmax = b.iter().cloned().fold(0.0f32, f32::max) as f64;
    if !(bmax > 0.0) {
        return Ok((out, report));
    }
    let b_arr = ArrayView2::from_shape((views, bins), &b).expect("shape");
    let threshold = (p.hull_rel * bmax).max(3.0 * noise * 1e3);
    let support = visual_hull(proj, b_arr, threshold, p.hull_margin_px);
    report.support_voxels = support.len();
    if support.is_empty() {
        return Ok((out, report));
    }
    let lambda = (p.lambda_rel * bmax) as f32;
    let mut x = vec![0.0f32; n * n];
    let mut fine_iterations = p.iterations;
    if let Some(init) = init {
        if init.dim() != (n, n) {
            return Err(Error::Shape {
                what: "tv warm start".into(),
                expected: vec![n, n],
                found: init.shape().to_vec(),
            });
        }
        let s = sign as f32;
        support.for_each(|q| x[q] = (init[[q / n, q % n]] * s).max(0.0));
        fine_iterations = p.warm_iterations;
    } else if p.coarse_iterations > 0 && n >= 64 && bins >= 32 {
        // Coarse-to-fine: most iterations on a grid twice as coarse (a quarter of the voxels,
        // half the bins), then a few at full resolution from its upsampled result.
        let (xc, gc) = coarse_solve(proj, b_arr, threshold, p, Weights { lambda, view_w: &view_w })?;
        upsample_into(&xc, &gc, g, &support, &mut x);
        fine_iterations = p.fine_iterations;
    }
    let it = pdhg(proj, &support, &b, &mut x, fine_iterations, p, Weights { lambda, view_w: &view_w });
    let m = views * bins;
    let mut ax = vec![0.0f32; m];
    let mut scratch = vec![0.0f64; proj.scratch_len()];
    report.iterations = it;
    proj.forward(&x, &support, &mut ax, &mut scratch);
    let (mut rr, mut bb2) = (0.0f64, 0.0f64);
    for i in 0..m {
        rr += ((ax[i] - b[i]) as f64).powi(2);
        bb2 += (b[i] as f64).powi(2);
    }
    report.residual_rel = (rr / bb2.max(1e-300)).sqrt();
    let s = sign as f32;
    support.for_each(|q| out[[q / n, q % n]] = x[q] * s);
    Ok((out, report))
}
