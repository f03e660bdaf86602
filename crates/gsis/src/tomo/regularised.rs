//! The default few-view method: total variation with a sign constraint (Δρ ≥ 0 for a dense
//! plume, ≤ 0 for a hot one, the sign read from the data), the disc and the views' visual hull
//! as support, solved by the diagonally preconditioned primal–dual algorithm of Chambolle and
//! Pock (2011) for `min ½‖A x − b‖² + λ·TV(x)`.
//!
//! Why: six views over 100° leave a large null space; least squares alone (SART, SIRT) fills
//! it with streaks. The hull removes every voxel some view sees empty, the sign removes the
//! negative half of the null space, and TV picks the simplest plume that fits.

use ndarray::{Array2, ArrayView2};

use super::pdhg::{coarse_solve, pdhg, residual_rel, upsample_into, Discrepancy, Weights, Work};
use super::projector::{Projector, Support};
use crate::tomo::{Error, Result};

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
    /// TV weight λ relative to the largest projection, dimensionless (default 0.02): the
    /// prior weight that exact data need, and with [`TvParams::lambda_auto`] the least λ.
    pub lambda_rel: f64,
    /// Choose λ by the discrepancy principle (default true): as the iterations of a cold start
    /// go (every level), λ is raised from `lambda_rel` while the residual over the measured
    /// views is below the noise read from the sinogram (`noise_estimate`),
    /// `‖A x − b‖² < τ²·m·σ²`, and lowered again (not below `lambda_rel`) while it is above,
    /// at most 5-fold. Exact data keep `lambda_rel`; a warm start keeps its predecessor's λ.
    pub lambda_auto: bool,
    /// τ of the discrepancy rule (default 1).
    pub discrepancy_tau: f64,
    /// Visual hull: a voxel is kept only where every view's projection exceeds this fraction
    /// of the largest projection (default 0.01), and three noise deviations.
    pub hull_rel: f64,
    /// Voxels added around the hull (default 1).
    pub hull_margin_px: usize,
    /// Force the sign of Δρ (`Some(1.0)` dense, `Some(-1.0)` light); default from the data.
    pub sign: Option<f64>,
    /// Balance of the TV block against the projector in the preconditioner (default 1).
    pub tv_scale: f64,
    /// Iterations on the coarsest grid before the finer ones (default 60; 0 turns the
    /// coarse start off and the full-resolution budget is then `iterations`).
    pub coarse_iterations: usize,
    /// Iterations on each finer level after a coarse start (default 8).
    pub fine_iterations: usize,
    /// More than two levels (default true): halve the grid until it is under 128 voxels
    /// across, run `coarse_iterations` there and `fine_iterations` on every finer level. On
    /// the phantoms at N = 320 and 640 as accurate as two levels (mean relative L2 0.103
    /// against 0.104, 0.108 against 0.111) at about 60 % of the work.
    pub pyramid: bool,
    /// Iterations from a warm start (the previous slice of a batch; default 8: on a drifting
    /// jet volume of 240² × 640 slices 4 give the same volume error at 70 % of the time, but in
    /// the pipeline's short runs of slices (120² × 41, runs of 6) 4 left the lab pipe's
    /// vertical beam path 1.1 % short against 0.8 % with 8).
    pub warm_iterations: usize,
    /// In [`crate::tomo::reconstruct_batch`], start each slice from its predecessor's result
    /// (default true: neighbouring slices of a plume differ little).
    pub warm_start_batch: bool,
    /// Fill the missing wedge ([`crate::tomo::wedge`]): views are added, interpolated in angle,
    /// wherever neighbouring directions lie more than this many degrees apart (0: off; default
    /// 20: on six views over 40–140° it adds 160°, 180° and 200°; the jets' peak error goes
    /// from −8 % to −1 %, BENCHMARKS.md, tomography).
    pub fill_gap_deg: f64,
    /// Weight of the filled views in the data term, relative to the measured ones (default 1;
    /// weights of 0.3 and 0.5 give the same reconstructions).
    pub filled_view_weight: f64,
    /// How the filled views are made ([`crate::tomo::wedge::FillMode`]; default `Linear`, the
    /// paper's interpolation in angle, exact for round plumes; `Stretch`
    /// ([`TvParams::auto_fill`]) is exact for elliptic slices too, but on the simulated lab
    /// pipe its stretched views bias the vertical beam's path beyond 1 %).
    pub fill_mode: super::wedge::FillMode,
    /// The data decide whether the wedge is filled (0: always fill, the default; 0.05 in
    /// [`TvParams::auto_fill`]): the fill
    /// must first predict the measured views that bound the wedge, each left out in turn
    /// (`tomo::wedge::holdout_error`, pooled over a volume's slices), to within this
    /// relative L2 error above the noise; where it does not, the plume is not of a shape the
    /// fill knows (two blobs, puffs) and the wedge is left to TV, the hull and the sign alone.
    pub fill_check_rel: f64,
}

impl Default for TvParams {
    fn default() -> Self {
        TvParams {
            iterations: 60,
            tolerance: 1e-4,
            lambda_rel: 0.02,
            lambda_auto: true,
            discrepancy_tau: 1.0,
            hull_rel: 0.01,
            hull_margin_px: 1,
            sign: None,
            tv_scale: 1.0,
            coarse_iterations: 60,
            fine_iterations: 8,
            pyramid: true,
            warm_iterations: 8,
            warm_start_batch: true,
            fill_gap_deg: 20.0,
            filled_view_weight: 1.0,
            fill_mode: super::wedge::FillMode::Linear,
            fill_check_rel: 0.0,
        }
    }
}

impl TvParams {
    /// The default with the wedge fill that lets the data decide: views stretched to the
    /// widths the measured views' second moments predict, and filled only where that fill
    /// predicts the measured views bounding the wedge (each left out in turn) to within 0.05
    /// above the noise; elsewhere TV, the hull and the sign alone fill the wedge.
    pub fn auto_fill() -> Self {
        TvParams { fill_mode: super::wedge::FillMode::Stretch, fill_check_rel: 0.05, ..TvParams::default() }
    }

    /// Checks every field's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        Error::check(self.iterations >= 1, "iterations", || "must be at least 1".into())?;
        Error::check(nonneg(self.tolerance), "tolerance", || format!("{} is not ≥ 0", self.tolerance))?;
        Error::check(pos(self.lambda_rel), "lambda_rel", || format!("{} is not positive", self.lambda_rel))?;
        Error::check(pos(self.discrepancy_tau), "discrepancy_tau", || {
            format!("{} is not positive", self.discrepancy_tau)
        })?;
        Error::check(nonneg(self.hull_rel) && self.hull_rel < 1.0, "hull_rel", || {
            format!("{} is not in [0, 1)", self.hull_rel)
        })?;
        Error::check(self.sign.is_none_or(|s| s == 1.0 || s == -1.0), "sign", || {
            format!("{:?} is not 1 (dense) or -1 (light)", self.sign.unwrap_or_default())
        })?;
        Error::check(pos(self.tv_scale), "tv_scale", || format!("{} is not positive", self.tv_scale))?;
        Error::check(self.fine_iterations >= 1, "fine_iterations", || "must be at least 1".into())?;
        Error::check(self.warm_iterations >= 1, "warm_iterations", || "must be at least 1".into())?;
        Error::check(nonneg(self.fill_gap_deg) && self.fill_gap_deg < 180.0, "fill_gap_deg", || {
            format!("{} is not in [0, 180) degrees", self.fill_gap_deg)
        })?;
        Error::check(nonneg(self.filled_view_weight), "filled_view_weight", || {
            format!("{} is not ≥ 0", self.filled_view_weight)
        })?;
        Error::check(nonneg(self.fill_check_rel), "fill_check_rel", || {
            format!("{} is not ≥ 0", self.fill_check_rel)
        })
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
    /// Robust estimate of the noise deviation of the measured views, kg/m².
    pub noise_kg_m2: f64,
    /// TV weight used, relative to the largest projection (`lambda_rel`, or what the
    /// discrepancy rule chose).
    pub lambda_rel: f64,
}

/// Noise deviation of a sinogram from the median absolute second difference along `t`
/// (a smooth projection has almost none; white noise of deviation σ gives √6·σ).
pub(crate) fn noise_estimate(b: ArrayView2<f32>) -> f64 {
    let (views, bins) = b.dim();
    let mut d: Vec<f64> = Vec::with_capacity(views * bins.saturating_sub(2));
    for row in b.outer_iter() {
        for j in 2..bins {
            d.push((row[j - 2] as f64 - 2.0 * row[j - 1] as f64 + row[j] as f64).abs());
        }
    }
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    1.4826 * *m / 6f64.sqrt()
}

/// Margin (in bins) around an end of a kept interval within which [`visual_hull`] tests voxels
/// one by one: far above the rounding of the interval ends, far below a voxel.
const HULL_EPS_BINS: f64 = 1e-7;

/// The intervals of fractional bin position `f` where a view keeps voxels: off the detector
/// (`f < 0`, `f > bins − 1`) and where the linearly interpolated profile exceeds `threshold`;
/// sorted, disjoint, ends up to rounding (the hull tests voxels near them exactly).
fn kept_intervals(prof: &[f32], threshold: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut cur = (f64::NEG_INFINITY, 0.0);
    let mut push = |lo: f64, hi: f64, cur: &mut (f64, f64)| {
        if lo <= cur.1 {
            cur.1 = cur.1.max(hi);
        } else {
            out.push(*cur);
            *cur = (lo, hi);
        }
    };
    for (i, pair) in prof.windows(2).enumerate() {
        let (a, b, fi) = (pair[0] as f64, pair[1] as f64, i as f64);
        match (a > threshold, b > threshold) {
            (true, true) => push(fi, fi + 1.0, &mut cur),
            (true, false) => push(fi, fi + (a - threshold) / (a - b), &mut cur),
            (false, true) => push(fi + (threshold - a) / (b - a), fi + 1.0, &mut cur),
            (false, false) => {}
        }
    }
    let top = prof.len().saturating_sub(1) as f64;
    push(top, f64::INFINITY, &mut cur);
    out.push(cur);
    out
}

/// Visual hull ∩ disc: voxels where every view's projection (interpolated at the voxel's `t`)
/// exceeds `threshold`, grown by `margin` voxels. Views that do not cover a voxel's `t` leave
/// it in.
pub(crate) fn visual_hull(proj: &Projector, b: ArrayView2<f32>, threshold: f64, margin: usize) -> Support {
    let g = proj.geometry();
    let n = g.n;
    let bins = g.bins;
    let views = g.views();
    let b = b.as_standard_layout();
    let bs = b.as_slice().expect("standard layout");
    let trig: Vec<(f64, f64)> = g.angles_deg.iter().map(|a| a.to_radians().sin_cos()).collect();
    let mut mask = vec![false; n * n];
    // Each view bounds the hull to the strip t_lo ≤ t ≤ t_hi where it sees anything; per row
    // the strips give a column range, and only voxels there are tested in full.
    let r_disc = 0.5 * g.diameter_mm;
    let strips: Vec<(f64, f64)> = (0..views)
        .map(|k| {
            let row = &bs[k * bins..][..bins];
            let lo = row.iter().position(|&v| v as f64 > threshold);
            let hi = row.iter().rposition(|&v| v as f64 > threshold);
            match (lo, hi) {
                // Voxels beyond a detector that does not cover the disc stay in: no bound.
                _ if g.bin_t_mm(0) > -r_disc || g.bin_t_mm(bins - 1) < r_disc => {
                    (f64::NEG_INFINITY, f64::INFINITY)
                }
                // A plume reaching the detector's end may go on beyond it: no bound there.
                (Some(lo), Some(hi)) => (
                    if lo == 0 { f64::NEG_INFINITY } else { g.bin_t_mm(lo - 1) },
                    if hi + 1 >= bins { f64::INFINITY } else { g.bin_t_mm(hi + 1) },
                ),
                _ => (f64::INFINITY, f64::NEG_INFINITY),
            }
        })
        .collect();
    // −X·sin θ per view and column: the test below evaluates t exactly as
    // `Geometry::t_mm` does, so the hull does not depend on how it is computed.
    let xs: Vec<f64> = trig.iter().flat_map(|&(s, _)| (0..n).map(move |ix| -g.coord_mm(ix) * s)).collect();
    let (mid, top) = ((bins as f64 - 1.0) / 2.0, (bins - 1) as f64);
    let mut keep = vec![false; n];
    let mut view_keep = vec![false; n];
    let intervals: Vec<Vec<(f64, f64)>> =
        (0..views).map(|k| kept_intervals(&bs[k * bins..][..bins], threshold)).collect();
    let (mut r0, mut r1, mut c0, mut c1) = (n, 0, n, 0);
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
        let (ca, cb) = (lo.max(a as f64) as usize, hi.min(e as f64 - 1.0) as usize + 1);
        let keep = &mut keep[ca..cb];
        keep.fill(true);
        // View by view over the row: a voxel stays where every view's interpolated projection
        // exceeds the threshold (views that do not cover its t leave it in). Along a row the
        // fractional bin is linear in ix, f = α + β·ix, so each kept interval of the profile
        // is a run of columns; only the voxels within reach of an interval's ends are tested
        // one by one, with the exact arithmetic of the per-voxel test.
        for (k, &(s, c)) in trig.iter().enumerate() {
            let yc = y * c;
            let prof = &bs[k * bins..][..bins];
            let xk = &xs[k * n..k * n + n];
            let exact = |ix: usize| -> bool {
                let f = (xk[ix] + yc) / g.pixel_mm + mid;
                let covered = (f >= 0.0) & (f <= top);
                let fc = f.clamp(0.0, top);
                let i = (fc as usize).min(bins - 2);
                let w = fc - i as f64;
                let v = (1.0 - w) * prof[i] as f64 + w * prof[i + 1] as f64;
                !covered | (v > threshold)
            };
            let tmp = &mut view_keep[ca..cb];
            let alpha = (-g.coord_mm(0) * s + yc) / g.pixel_mm + mid;
            let beta = -g.voxel_mm * s / g.pixel_mm;
            if beta == 0.0 {
                for (ix, kp) in (ca..cb).zip(tmp.iter_mut()) {
                    *kp = exact(ix);
                }
            } else {
                tmp.fill(false);
                // Real column of fractional bin f, and an integer column range clamped to the row.
                let col = |f: f64| (f - alpha) / beta;
                let clamp_range = |u: f64, v: f64| -> Option<(usize, usize)> {
                    let (lo, hi) = (u.min(v).max(ca as f64), v.max(u).min(cb as f64 - 1.0));
                    (lo <= hi).then_some((lo as usize, hi as usize))
                };
                for &(e1, e2) in &intervals[k] {
                    let (u1, u2) = (col(e1 + HULL_EPS_BINS), col(e2 - HULL_EPS_BINS));
                    if let Some((lo, hi)) = clamp_range(u1.min(u2).ceil() + 1.0, u1.max(u2).floor() - 1.0) {
                        tmp[lo - ca..=hi - ca].fill(true);
                    }
                    for e in [e1, e2] {
                        if !e.is_finite() {
                            continue;
                        }
                        let (v1, v2) = (col(e - HULL_EPS_BINS), col(e + HULL_EPS_BINS));
                        if let Some((lo, hi)) = clamp_range(v1.min(v2).floor() - 1.0, v1.max(v2).ceil() + 1.0)
                        {
                            for ix in lo..=hi {
                                tmp[ix - ca] = exact(ix);
                            }
                        }
                    }
                }
            }
            for (kp, &t) in keep.iter_mut().zip(tmp.iter()) {
                *kp &= t;
            }
        }
        let row = iy as usize * n;
        mask[row + ca..row + cb].copy_from_slice(keep);
        if keep.iter().any(|&v| v) {
            r0 = r0.min(iy as usize);
            r1 = r1.max(iy as usize + 1);
            c0 = c0.min(ca);
            c1 = c1.max(cb);
        }
    }
    // Growth by `margin` voxels, within the hull's bounding box grown as it goes.
    for _ in 0..margin {
        if r0 >= r1 {
            break;
        }
        (r0, r1, c0, c1) = (r0.saturating_sub(1), (r1 + 1).min(n), c0.saturating_sub(1), (c1 + 1).min(n));
        let prev: Vec<bool> = mask[r0 * n..r1 * n].to_vec();
        for iy in r0..r1 {
            for ix in c0..c1 {
                let p = (iy - r0) * n + ix;
                if !prev[p]
                    && ((ix > 0 && prev[p - 1])
                        || (ix + 1 < n && prev[p + 1])
                        || (iy > r0 && prev[p - n])
                        || (iy + 1 < r1 && prev[p + n]))
                {
                    mask[iy * n + ix] = true;
                }
            }
        }
    }
    Support::from_mask_within(&mask, proj.disc())
}

/// Sign of a sinogram's content: that of the view sum largest in magnitude.
pub(crate) fn data_sign(b: ArrayView2<f32>) -> f64 {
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
    let n = proj.geometry().n;
    let mut out = Array2::zeros((n, n));
    let report = reconstruct_tv_into(
        proj,
        sino,
        p,
        init,
        measured,
        out.as_slice_mut().expect("own"),
        &mut Work::default(),
    )?;
    Ok((out, report))
}

/// [`reconstruct_tv_filled`] into `out` (row-major `n × n`, overwritten) with the buffers of
/// `work`, which a batch reuses from slice to slice.
pub(crate) fn reconstruct_tv_into(
    proj: &Projector,
    sino: ArrayView2<f32>,
    p: &TvParams,
    init: Option<ArrayView2<f32>>,
    measured: usize,
    out: &mut [f32],
    work: &mut Work,
) -> Result<TvReport> {
    let g = proj.geometry();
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
    if let Some(init) = init {
        if init.dim() != (n, n) {
            return Err(Error::Shape {
                what: "tv warm start".into(),
                expected: vec![n, n],
                found: init.shape().to_vec(),
            });
        }
    }
    let measured = measured.clamp(1, views);
    let view_w = view_weights(views, measured, p);
    let mut b = std::mem::take(&mut work.b);
    let SliceData { noise, sign, bmax } = slice_data(sino, p, measured, &mut b);
    let mut report = TvReport { sign, noise_kg_m2: noise, lambda_rel: p.lambda_rel, ..Default::default() };
    out.fill(0.0);
    if sign == 0.0 {
        work.b = b;
        return Ok(report);
    }
    let mut x = std::mem::take(&mut work.x);
    let result =
        solve(proj, &b, bmax, noise * 1e3, p, init, sign, &view_w, measured, &mut x, &mut report, work);
    if result.is_ok() && bmax > 0.0 {
        let s = sign as f32;
        for (o, &v) in out.iter_mut().zip(&x) {
            *o = v * s;
        }
    }
    work.b = b;
    work.x = x;
    result.map(|()| report)
}

/// Each view's weight in the data term: 1 for the `measured` (the first), the filled views'
/// weight for the others.
pub(crate) fn view_weights(views: usize, measured: usize, p: &TvParams) -> Vec<f32> {
    (0..views).map(|k| if k < measured { 1.0 } else { p.filled_view_weight as f32 }).collect()
}

/// What the solver needs to know of a slice's sinogram besides the data.
pub(crate) struct SliceData {
    /// Noise deviation of the measured views, kg/m².
    pub(crate) noise: f64,
    /// Sign of Δρ (0: an empty sinogram, and then no data).
    pub(crate) sign: f64,
    /// Largest value of the data, kg/m³·mm.
    pub(crate) bmax: f64,
}

/// The data of `sino` (ρ*, kg/m²) in kg/m³·mm, the projector's unit, with the plume made
/// positive, into `b`; with its noise (of the `measured` views only: the filled ones are blends,
/// with less of it), sign and largest value.
pub(crate) fn slice_data(
    sino: ArrayView2<f32>,
    p: &TvParams,
    measured: usize,
    b: &mut Vec<f32>,
) -> SliceData {
    let noise = noise_estimate(sino.slice(ndarray::s![..measured, ..]));
    let sign = p.sign.unwrap_or_else(|| data_sign(sino));
    b.clear();
    if sign == 0.0 {
        return SliceData { noise, sign, bmax: 0.0 };
    }
    b.extend(sino.iter().map(|&v| (v as f64 * 1e3 * sign) as f32));
    let bmax = b.iter().cloned().fold(0.0f32, f32::max) as f64;
    SliceData { noise, sign, bmax }
}

/// The visual hull's threshold (kg/m³·mm): a fraction of the largest projection, and three
/// noise deviations `sigma` (kg/m³·mm).
pub(crate) fn hull_threshold(p: &TvParams, bmax: f64, sigma: f64) -> f64 {
    (p.hull_rel * bmax).max(3.0 * sigma)
}

/// `x` on `support` from the neighbouring slice `init` (Δρ, kg/m³), made positive by `sign` and
/// clipped at 0; `x` is 0 elsewhere already.
pub(crate) fn warm_start(support: &Support, init: ArrayView2<f32>, sign: f64, x: &mut [f32]) {
    let n = support.n();
    let s = sign as f32;
    support.for_each(|q| x[q] = (init[[q / n, q % n]] * s).max(0.0));
}

/// The solve of [`reconstruct_tv_into`] on data `b` (kg/m³·mm, plume positive, largest
/// `bmax`): fills `x` (`n × n`, 0 off the support) and the report.
#[allow(clippy::too_many_arguments)]
fn solve(
    proj: &Projector,
    b: &[f32],
    bmax: f64,
    sigma: f64,
    p: &TvParams,
    init: Option<ArrayView2<f32>>,
    sign: f64,
    view_w: &[f32],
    measured: usize,
    x: &mut Vec<f32>,
    report: &mut TvReport,
    work: &mut Work,
) -> Result<()> {
    let g = proj.geometry();
    let (n, views, bins) = (g.n, g.views(), g.bins);
    x.clear();
    x.resize(n * n, 0.0);
    if !(bmax > 0.0) {
        return Ok(());
    }
    let b_arr = ArrayView2::from_shape((views, bins), b).expect("shape");
    let threshold = hull_threshold(p, bmax, sigma);
    let support = visual_hull(proj, b_arr, threshold, p.hull_margin_px);
    report.support_voxels = support.len();
    if support.is_empty() {
        return Ok(());
    }
    let lambda0 = (p.lambda_rel * bmax) as f32;
    let w = Weights { lambda: lambda0, view_w };
    let disc = (p.lambda_auto && sigma > 0.0).then_some(Discrepancy {
        sigma,
        tau: p.discrepancy_tau,
        measured_views: measured,
        lambda_min: lambda0,
        lambda_max: 5.0 * lambda0,
    });
    let mut lambda = lambda0;
    let mut fine_iterations = p.iterations;
    let mut fine_disc = disc;
    if let Some(init) = init {
        warm_start(&support, init, sign, x);
        fine_iterations = p.warm_iterations;
        fine_disc = None;
    } else if p.coarse_iterations > 0 && n >= 64 && bins >= 32 {
        // Coarse-to-fine: most iterations on grids twice (or more) as coarse, then a few at
        // full resolution from the upsampled result, with the λ the coarse level chose.
        let (xc, gc, l) = coarse_solve(proj, b_arr, threshold, p, w, disc, work)?;
        upsample_into(&xc, &gc, g, &support, x);
        lambda = l;
        fine_iterations = p.fine_iterations;
    }
    let w = Weights { lambda, view_w };
    let (it, lambda) = pdhg(proj, &support, b, x, fine_iterations, p, w, fine_disc, work);
    report.iterations = it;
    report.lambda_rel = lambda as f64 / bmax;
    if !work.skip_residual {
        report.residual_rel = residual_rel(proj, &support, x, b, work);
    }
    Ok(())
}
