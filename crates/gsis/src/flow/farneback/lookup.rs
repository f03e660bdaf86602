//! Sub-pixel look-up for Farnebäck: the flow image's expansion coefficients sampled at
//! `q + d(q)` (bilinear, Catmull–Rom or cubic B-spline on prefiltered coefficients) and the
//! image warp of the incremental refinement.

use rayon::prelude::*;

use super::super::filters::{bspline_weights, cubic_index, cubic_weights, Plane};
use super::{FlowPlanes, Interp};

/// Coefficients of `r` at the sub-pixel position `(x, y)` (inside the image).
#[inline]
pub(super) fn sample<const N: usize>(
    r: &[[f32; N]],
    w: usize,
    h: usize,
    x: f32,
    y: f32,
    interp: Interp,
) -> [f32; N] {
    let mut out = [0.0f32; N];
    match interp {
        Interp::Linear => {
            let (x0, y0) = ((x.floor() as usize).min(w - 2), (y.floor() as usize).min(h - 2));
            let (fx, fy) = (x - x0 as f32, y - y0 as f32);
            let wts = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
            let idx = [y0 * w + x0, y0 * w + x0 + 1, (y0 + 1) * w + x0, (y0 + 1) * w + x0 + 1];
            for (&i, &wt) in idx.iter().zip(&wts) {
                for c in 0..N {
                    out[c] += wt * r[i][c];
                }
            }
        }
        Interp::Cubic | Interp::Spline => {
            let (cx, cy, xb, yb);
            let (fx, fy) = (x.floor(), y.floor());
            let (tx, ty) = (x - fx, y - fy);
            if interp == Interp::Cubic {
                (cx, cy) = (cubic_weights(tx), cubic_weights(ty));
            } else {
                (cx, cy) = (bspline_weights(tx), bspline_weights(ty));
            }
            (xb, yb) = (fx as isize - 1, fy as isize - 1);
            if xb >= 0 && yb >= 0 && xb + 4 <= w as isize && yb + 4 <= h as isize {
                // Interior: the 4×4 taps are four contiguous runs, no clamping.
                let base = yb as usize * w + xb as usize;
                for j in 0..4 {
                    let row: &[[f32; N]; 4] = r[base + j * w..base + j * w + 4].try_into().expect("4 taps");
                    let mut acc = [0.0f32; N];
                    for (c, wx) in row.iter().zip(cx) {
                        for k in 0..N {
                            acc[k] += wx * c[k];
                        }
                    }
                    for k in 0..N {
                        out[k] += cy[j] * acc[k];
                    }
                }
            } else {
                let (ix, tx) = cubic_index(x, w);
                let (iy, ty) = cubic_index(y, h);
                let wts = if interp == Interp::Cubic { cubic_weights } else { bspline_weights };
                let (cx, cy) = (wts(tx), wts(ty));
                for j in 0..4 {
                    let row = &r[iy[j] * w..(iy[j] + 1) * w];
                    let mut acc = [0.0f32; N];
                    for i in 0..4 {
                        let c = &row[ix[i]];
                        for k in 0..N {
                            acc[k] += cx[i] * c[k];
                        }
                    }
                    for k in 0..N {
                        out[k] += cy[j] * acc[k];
                    }
                }
            }
        }
    }
    out
}

/// Resamples the flow image (its samples or B-spline coefficients in `coef`) at `q + d(q)`.
pub(super) fn warp_image(coef: &[[f32; 1]], f: &FlowPlanes, interp: Interp, out: &mut Plane) {
    let w = out.w;
    out.data.par_chunks_mut(w).enumerate().for_each(|(v, o)| warp_row(coef, f, interp, v, o));
}

crate::flow::filters::dispatch!(
    /// Row `v` of [`warp_image`].
    fn warp_row(coef: &[[f32; 1]], f: &FlowPlanes, interp: Interp, v: usize, o: &mut [f32]) => warp_row_body
);

#[inline(always)]
fn warp_row_body(coef: &[[f32; 1]], f: &FlowPlanes, interp: Interp, v: usize, o: &mut [f32]) {
    let (w, h) = (f.u.w, f.u.h);
    let (wm, hm) = ((w - 1) as f32, (h - 1) as f32);
    let row = v * w..(v + 1) * w;
    let (fu, fv, o) = (&f.u.data[row.clone()], &f.v.data[row], &mut o[..w]);
    if interp != Interp::Spline {
        for (u, (px, (&du, &dv))) in o.iter_mut().zip(fu.iter().zip(fv)).enumerate() {
            let (x, y) = ((u as f32 + du).clamp(0.0, wm), (v as f32 + dv).clamp(0.0, hm));
            *px = sample(coef, w, h, x, y, interp)[0];
        }
        return;
    }
    // Blocks of B pixels: positions and weights first (loops that vectorise), then the 4×4
    // taps of each pixel; the arithmetic per pixel is that of `bspline_at`.
    const B: usize = 16;
    let coef: &[f32] = coef.as_flattened();
    let mut u0 = 0;
    while u0 < w {
        let n = B.min(w - u0);
        let (mut xs, mut ys) = ([0.0f32; B], [0.0f32; B]);
        for l in 0..n {
            xs[l] = ((u0 + l) as f32 + fu[u0 + l]).clamp(0.0, wm);
            ys[l] = (v as f32 + fv[u0 + l]).clamp(0.0, hm);
        }
        let (mut ix, mut iy) = ([0usize; B], [0usize; B]);
        let (mut cx, mut cy) = ([[0.0f32; 4]; B], [[0.0f32; 4]; B]);
        for l in 0..B {
            (ix[l], iy[l]) = (xs[l] as usize, ys[l] as usize);
            cx[l] = bspline_taps(xs[l] - ix[l] as f32);
            cy[l] = bspline_taps(ys[l] - iy[l] as f32);
        }
        for l in 0..n {
            let (ix, iy) = (ix[l], iy[l]);
            o[u0 + l] = if ix >= 1 && iy >= 1 && ix + 3 <= w && iy + 3 <= h {
                let base = (iy - 1) * w + ix - 1;
                let (cx, cy) = (&cx[l], &cy[l]);
                let mut out = 0.0;
                for (j, &wy) in cy.iter().enumerate() {
                    let r: &[f32; 4] = coef[base + j * w..base + j * w + 4].try_into().expect("4 taps");
                    out += wy * (cx[0] * r[0] + cx[1] * r[1] + cx[2] * r[2] + cx[3] * r[3]);
                }
                out
            } else {
                bspline_at(coef_rows(coef), w, h, xs[l], ys[l])
            };
        }
        u0 += n;
    }
}

/// The flat coefficients as one-channel pixels again.
#[inline(always)]
fn coef_rows(c: &[f32]) -> &[[f32; 1]] {
    // SAFETY: `[f32; 1]` has the layout of `f32`.
    unsafe { std::slice::from_raw_parts(c.as_ptr().cast::<[f32; 1]>(), c.len()) }
}

/// Cubic B-spline weights of the taps at −1, 0, 1, 2 around `t ∈ [0, 1)` (multiplications
/// only: this runs once per pixel and warp).
#[inline(always)]
fn bspline_taps(t: f32) -> [f32; 4] {
    const S: f32 = 1.0 / 6.0;
    let s = 1.0 - t;
    let t2 = t * t;
    let t3 = t2 * t;
    [S * s * s * s, S * (3.0 * t3 - 6.0 * t2 + 4.0), S * (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0), S * t3]
}

/// The cubic B-spline with coefficients `coef` at `(x, y)` (inside the image, so `≥ 0`: the
/// cast truncates as `floor` would).
#[inline(always)]
fn bspline_at(coef: &[[f32; 1]], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let (ix, iy) = (x as usize, y as usize);
    if ix >= 1 && iy >= 1 && ix + 3 <= w && iy + 3 <= h {
        let (cx, cy) = (bspline_taps(x - ix as f32), bspline_taps(y - iy as f32));
        let base = (iy - 1) * w + ix - 1;
        let mut out = 0.0;
        for (j, &wy) in cy.iter().enumerate() {
            let r: &[[f32; 1]; 4] = coef[base + j * w..base + j * w + 4].try_into().expect("4 taps");
            out += wy * (cx[0] * r[0][0] + cx[1] * r[1][0] + cx[2] * r[2][0] + cx[3] * r[3][0]);
        }
        out
    } else {
        sample(coef, w, h, x, y, Interp::Spline)[0]
    }
}
