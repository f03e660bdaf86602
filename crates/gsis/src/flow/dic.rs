//! Multi-pass digital image correlation (DIC, paper Sect. 2.3): zero-padded FFT
//! cross-correlation of interrogation windows, Gaussian three-point sub-pixel peaks, window
//! deformation with shrinking windows, normalised-median outlier replacement (Westerweel &
//! Scarano 2005), the result interpolated to every pixel with a per-pixel peak ratio.

use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use super::farneback::FlowPlanes;
use super::filters::{bspline_prefilter, bspline_weights, cubic_index, Plane};
use crate::flow::{Error, Result};

/// Parameters of [`dic`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DicParams {
    /// Interrogation window of each pass, pixels (each ≥ 8, non-increasing); every pass after
    /// the first correlates against the flow image deformed by the previous pass's result.
    pub windows_px: Vec<usize>,
    /// Overlap of neighbouring windows, fraction in [0, 0.9] (0.5: a step of half a window).
    pub overlap: f64,
    /// Normalised-median threshold above which a vector is an outlier (2 is usual).
    pub median_threshold: f64,
    /// Noise level ε of the normalised median test, pixels (0.1 is usual).
    pub median_eps_px: f64,
}

impl Default for DicParams {
    fn default() -> Self {
        DicParams {
            windows_px: vec![64, 32, 16, 16],
            overlap: 0.5,
            median_threshold: 2.0,
            median_eps_px: 0.1,
        }
    }
}

impl DicParams {
    /// Checks every field's range; errors name the field.
    pub fn validate(&self, w: usize, h: usize) -> Result<()> {
        if self.windows_px.is_empty() {
            return Err(Error::param("windows_px", "needs at least one pass"));
        }
        for (i, &n) in self.windows_px.iter().enumerate() {
            if n < 8 || n > w.min(h) {
                return Err(Error::param(
                    "windows_px",
                    format!("pass {i}: {n} px is not in 8..={}", w.min(h)),
                ));
            }
            if i > 0 && n > self.windows_px[i - 1] {
                return Err(Error::param("windows_px", "windows must not grow from pass to pass"));
            }
        }
        if !(self.overlap >= 0.0 && self.overlap <= 0.9) {
            return Err(Error::param("overlap", format!("{} is not in [0, 0.9]", self.overlap)));
        }
        if !(self.median_threshold > 0.0) || !(self.median_eps_px >= 0.0) {
            return Err(Error::param("median_threshold", "threshold must be > 0 and eps ≥ 0"));
        }
        Ok(())
    }
}

/// The DIC result: the flow at every pixel and the correlation peak ratio.
#[derive(Debug, Clone)]
pub struct DicResult {
    /// Displacement at every pixel (content at q of the reference is at q + w(q)).
    pub flow: FlowPlanes,
    /// Ratio of the highest to the second-highest correlation peak of the last pass,
    /// interpolated to every pixel (≳ 1.5: a trustworthy vector).
    pub quality: Plane,
}

/// A regular grid of window vectors: centres at `origin + i·step`.
struct Grid {
    nu: usize,
    nv: usize,
    step: usize,
    origin: f32,
    du: Vec<f32>,
    dv: Vec<f32>,
    ratio: Vec<f32>,
}

/// DIC from `a` to `b` (same size).
pub fn dic(a: &Plane, b: &Plane, p: &DicParams) -> Result<DicResult> {
    let (w, h) = (a.w, a.h);
    p.validate(w, h)?;
    let mut planner = FftPlanner::<f32>::new();
    let mut flow = FlowPlanes { u: Plane::zeros(w, h), v: Plane::zeros(w, h) };
    let mut coef: Vec<[f32; 1]> = b.data.iter().map(|&x| [x]).collect();
    bspline_prefilter(&mut coef, w, h);
    let mut last = None;
    for (pass, &n) in p.windows_px.iter().enumerate() {
        // Window deformation: the flow image resampled along the flow so far, so that each
        // window measures only a residual shift (small, unbiased by in-window gradients).
        let warped = if pass == 0 { b.clone() } else { warp(&coef, &flow) };
        let step = ((n as f64 * (1.0 - p.overlap)).round() as usize).max(1);
        let m = 2 * n;
        let fft = planner.plan_fft_forward(m);
        let ifft = planner.plan_fft_inverse(m);
        let mut grid = correlate(a, &warped, n, step, &fft, &ifft);
        if pass > 0 {
            // Residuals add to the predictor sampled at the window centres.
            for j in 0..grid.nv {
                for i in 0..grid.nu {
                    let (x, y) = (grid.origin + (i * step) as f32, grid.origin + (j * step) as f32);
                    let k = j * grid.nu + i;
                    grid.du[k] += bilinear(&flow.u, x, y);
                    grid.dv[k] += bilinear(&flow.v, x, y);
                }
            }
        }
        replace_outliers(&mut grid, p.median_threshold as f32, p.median_eps_px as f32);
        flow = FlowPlanes { u: to_pixels(&grid, &grid.du, w, h), v: to_pixels(&grid, &grid.dv, w, h) };
        last = Some(grid);
    }
    let grid = last.expect("at least one pass");
    Ok(DicResult { quality: to_pixels(&grid, &grid.ratio, w, h), flow })
}

/// Cross-correlates every `n × n` window of `a` with the same window of `b`: zero-padded to
/// `2n` (linear, not circular, correlation), normalised by the overlap area of each shift so
/// the triangular overlap does not pull the peak toward zero.
fn correlate(
    a: &Plane,
    b: &Plane,
    n: usize,
    step: usize,
    fft: &Arc<dyn Fft<f32>>,
    ifft: &Arc<dyn Fft<f32>>,
) -> Grid {
    let (w, h) = (a.w, a.h);
    let (nu, nv) = ((w - n) / step + 1, (h - n) / step + 1);
    let m = 2 * n;
    let results: Vec<(f32, f32, f32)> = (0..nu * nv)
        .into_par_iter()
        .map_init(
            || {
                (
                    vec![Complex32::default(); m * m],
                    vec![Complex32::default(); m * m],
                    vec![Complex32::default(); m],
                )
            },
            |(fa, fb, col), k| {
                let (i0, j0) = ((k % nu) * step, (k / nu) * step);
                load(a, i0, j0, n, m, fa);
                load(b, i0, j0, n, m, fb);
                fft2(fa, m, fft, col);
                fft2(fb, m, fft, col);
                // conj(A)·B: its inverse peaks at the shift s with b(x + s) = a(x).
                for (x, y) in fa.iter_mut().zip(fb.iter()) {
                    *x = x.conj() * y;
                }
                fft2(fa, m, ifft, col);
                peak(fa, n, m)
            },
        )
        .collect();
    Grid {
        nu,
        nv,
        step,
        origin: (n as f32 - 1.0) / 2.0,
        du: results.iter().map(|r| r.0).collect(),
        dv: results.iter().map(|r| r.1).collect(),
        ratio: results.iter().map(|r| r.2).collect(),
    }
}

/// The window at `(i0, j0)` minus its mean, into the top-left of a zeroed `m × m` buffer.
fn load(img: &Plane, i0: usize, j0: usize, n: usize, m: usize, buf: &mut [Complex32]) {
    buf.iter_mut().for_each(|c| *c = Complex32::default());
    let mean = (0..n).map(|j| img.data[(j0 + j) * img.w + i0..][..n].iter().sum::<f32>()).sum::<f32>()
        / (n * n) as f32;
    for j in 0..n {
        let row = &img.data[(j0 + j) * img.w + i0..][..n];
        for (c, &x) in buf[j * m..j * m + n].iter_mut().zip(row) {
            c.re = x - mean;
        }
    }
}

/// In-place 2-D FFT of an `m × m` buffer: rows, then columns through `col`.
fn fft2(buf: &mut [Complex32], m: usize, f: &Arc<dyn Fft<f32>>, col: &mut [Complex32]) {
    f.process(buf);
    for u in 0..m {
        for v in 0..m {
            col[v] = buf[v * m + u];
        }
        f.process(col);
        for v in 0..m {
            buf[v * m + u] = col[v];
        }
    }
}

/// Integer peak of the overlap-normalised correlation within ±n/2, its Gaussian three-point
/// sub-pixel refinement, and the ratio to the highest value outside its 5×5 neighbourhood.
fn peak(c: &[Complex32], n: usize, m: usize) -> (f32, f32, f32) {
    let r = (n / 2) as isize;
    let val = |s: isize, t: isize| {
        let (iu, iv) = (s.rem_euclid(m as isize) as usize, t.rem_euclid(m as isize) as usize);
        let overlap = ((n as isize - s.abs()) * (n as isize - t.abs())) as f32;
        c[iv * m + iu].re / overlap
    };
    let (mut best, mut bs, mut bt) = (f32::NEG_INFINITY, 0isize, 0isize);
    for t in -r..=r {
        for s in -r..=r {
            let x = val(s, t);
            if x > best {
                (best, bs, bt) = (x, s, t);
            }
        }
    }
    let mut second = f32::NEG_INFINITY;
    for t in -r..=r {
        for s in -r..=r {
            if (s - bs).abs() > 2 || (t - bt).abs() > 2 {
                second = second.max(val(s, t));
            }
        }
    }
    let ratio = if second > 0.0 { best / second } else { f32::INFINITY.min(1e3) };
    let sub = |lo: f32, mid: f32, hi: f32| {
        // Gaussian fit through three positive values; parabola where one is not positive.
        if lo > 0.0 && mid > 0.0 && hi > 0.0 {
            let (l, c, h) = (lo.ln(), mid.ln(), hi.ln());
            let d = 2.0 * (l - 2.0 * c + h);
            if d < 0.0 {
                return ((l - h) / d).clamp(-0.5, 0.5);
            }
        }
        let d = 2.0 * (lo - 2.0 * mid + hi);
        if d < 0.0 {
            ((lo - hi) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let du = if bs.abs() < r { sub(val(bs - 1, bt), best, val(bs + 1, bt)) } else { 0.0 };
    let dv = if bt.abs() < r { sub(val(bs, bt - 1), best, val(bs, bt + 1)) } else { 0.0 };
    (bs as f32 + du, bt as f32 + dv, ratio)
}

/// Normalised median test over the 8 neighbours; outliers take the neighbours' median.
fn replace_outliers(g: &mut Grid, threshold: f32, eps: f32) {
    let (nu, nv) = (g.nu, g.nv);
    let mut bad = vec![false; nu * nv];
    let median = |v: &mut Vec<f32>| {
        v.sort_by(|a, b| a.total_cmp(b));
        let k = v.len();
        if k % 2 == 1 {
            v[k / 2]
        } else {
            0.5 * (v[k / 2 - 1] + v[k / 2])
        }
    };
    let mut meds = vec![(0.0f32, 0.0f32); nu * nv];
    let mut nb = Vec::with_capacity(8);
    for comp in 0..2 {
        let d = if comp == 0 { &g.du } else { &g.dv };
        for j in 0..nv {
            for i in 0..nu {
                nb.clear();
                for (di, dj) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
                    let (x, y) = (i as isize + di, j as isize + dj);
                    if x >= 0 && y >= 0 && (x as usize) < nu && (y as usize) < nv {
                        nb.push(d[y as usize * nu + x as usize]);
                    }
                }
                if nb.len() < 3 {
                    continue;
                }
                let med = median(&mut nb);
                let mut res: Vec<f32> = nb.iter().map(|x| (x - med).abs()).collect();
                let rm = median(&mut res);
                let k = j * nu + i;
                if (d[k] - med).abs() / (rm + eps) > threshold {
                    bad[k] = true;
                }
                if comp == 0 {
                    meds[k].0 = med;
                } else {
                    meds[k].1 = med;
                }
            }
        }
    }
    for k in 0..nu * nv {
        if bad[k] {
            g.du[k] = meds[k].0;
            g.dv[k] = meds[k].1;
        }
    }
}

/// Bilinear interpolation of grid values to every pixel (constant beyond the outer centres).
fn to_pixels(g: &Grid, vals: &[f32], w: usize, h: usize) -> Plane {
    let mut out = Plane::zeros(w, h);
    let coord = |x: usize, n: usize| {
        let t = ((x as f32 - g.origin) / g.step as f32).clamp(0.0, (n - 1) as f32);
        let i0 = (t.floor() as usize).min(n.saturating_sub(2));
        let i1 = (i0 + 1).min(n - 1);
        (i0, i1, t - i0 as f32)
    };
    out.data.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let (j0, j1, fy) = coord(v, g.nv);
        for (u, px) in row.iter_mut().enumerate() {
            let (i0, i1, fx) = coord(u, g.nu);
            let a = vals[j0 * g.nu + i0] * (1.0 - fx) + vals[j0 * g.nu + i1] * fx;
            let b = vals[j1 * g.nu + i0] * (1.0 - fx) + vals[j1 * g.nu + i1] * fx;
            *px = a * (1.0 - fy) + b * fy;
        }
    });
    out
}

/// Bilinear look-up of a plane at `(x, y)`, clamped to the image.
fn bilinear(p: &Plane, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (p.w - 1) as f32);
    let y = y.clamp(0.0, (p.h - 1) as f32);
    let (x0, y0) = ((x as usize).min(p.w - 2), (y as usize).min(p.h - 2));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |u: usize, v: usize| p.data[v * p.w + u];
    (at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx) * (1.0 - fy)
        + (at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx) * fy
}

/// The flow image (B-spline coefficients `coef`) resampled at `q + d(q)`.
fn warp(coef: &[[f32; 1]], f: &FlowPlanes) -> Plane {
    let (w, h) = (f.u.w, f.u.h);
    let mut out = Plane::zeros(w, h);
    out.data.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, px) in row.iter_mut().enumerate() {
            let i = v * w + u;
            let (ix, tx) = cubic_index(u as f32 + f.u.data[i], w);
            let (iy, ty) = cubic_index(v as f32 + f.v.data[i], h);
            let (cx, cy) = (bspline_weights(tx), bspline_weights(ty));
            let mut acc = 0.0;
            for j in 0..4 {
                let r = iy[j] * w;
                acc += cy[j] * (0..4).map(|k| cx[k] * coef[r + ix[k]][0]).sum::<f32>();
            }
            *px = acc;
        }
    });
    out
}
