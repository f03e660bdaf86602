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
    #[cfg(target_arch = "x86_64")]
    if interp == Interp::Spline && crate::simd::avx2() {
        let flat = coef.as_flattened();
        out.data.par_chunks_mut(w).enumerate().for_each(|(v, o)| {
            // SAFETY: AVX2 was just detected.
            unsafe { lanes::warp_row_spline(flat, f, v, o) }
        });
        return;
    }
    out.data.par_chunks_mut(w).enumerate().for_each(|(v, o)| warp_row(coef, f, interp, v, o));
}

crate::simd::dispatch!(
    /// Row `v` of [`warp_image`].
    fn warp_row(coef: &[[f32; 1]], f: &FlowPlanes, interp: Interp, v: usize, o: &mut [f32]) {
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
);

/// The B-spline warp of a row eight pixels at a time in AVX2 lanes: the 16 taps of each
/// pixel gathered, then the arithmetic of [`bspline_at`] lane by lane (the same operations in
/// the same order, no fused multiply-adds: the same bits). A block with a pixel whose taps
/// leave the image, or a non-finite position, takes the one-pixel path.
#[cfg(target_arch = "x86_64")]
mod lanes {
    use std::arch::x86_64::*;

    use super::{bspline_at, coef_rows, FlowPlanes};

    /// Row `v` of the warp of the cubic B-spline coefficients `coef` along `f` into `o`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn warp_row_spline(coef: &[f32], f: &FlowPlanes, v: usize, o: &mut [f32]) {
        let (w, h) = (f.u.w, f.u.h);
        let (wm, hm) = ((w - 1) as f32, (h - 1) as f32);
        let row = v * w..(v + 1) * w;
        let (fu, fv, o) = (&f.u.data[row.clone()], &f.v.data[row], &mut o[..w]);
        assert!(coef.len() >= w * h && w * h < i32::MAX as usize);
        let one_pixel = |u: usize, o: &mut [f32]| {
            let (x, y) = ((u as f32 + fu[u]).clamp(0.0, wm), (v as f32 + fv[u]).clamp(0.0, hm));
            o[u] = bspline_at(coef_rows(coef), w, h, x, y);
        };
        let s6 = _mm256_set1_ps(1.0 / 6.0);
        let (zero, one) = (_mm256_setzero_ps(), _mm256_set1_ps(1.0));
        let (three, six, four, minus_three) =
            (_mm256_set1_ps(3.0), _mm256_set1_ps(6.0), _mm256_set1_ps(4.0), _mm256_set1_ps(-3.0));
        let (wmv, hmv, vv) = (_mm256_set1_ps(wm), _mm256_set1_ps(hm), _mm256_set1_ps(v as f32));
        // ix ∈ 1..=w−3 and iy ∈ 1..=h−3: all 16 taps inside.
        let (x_hi, y_hi) = (_mm256_set1_epi32(w as i32 - 2), _mm256_set1_epi32(h as i32 - 2));
        let (ones_i, wi) = (_mm256_set1_epi32(1), _mm256_set1_epi32(w as i32));
        let lane = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        // The weights of `bspline_taps`, operation for operation.
        let taps = |t: __m256| -> [__m256; 4] {
            let s = _mm256_sub_ps(one, t);
            let t2 = _mm256_mul_ps(t, t);
            let t3 = _mm256_mul_ps(t2, t);
            let w0 = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(s6, s), s), s);
            let w1 = _mm256_mul_ps(
                s6,
                _mm256_add_ps(_mm256_sub_ps(_mm256_mul_ps(three, t3), _mm256_mul_ps(six, t2)), four),
            );
            let w2 = _mm256_mul_ps(
                s6,
                _mm256_add_ps(
                    _mm256_add_ps(
                        _mm256_add_ps(_mm256_mul_ps(minus_three, t3), _mm256_mul_ps(three, t2)),
                        _mm256_mul_ps(three, t),
                    ),
                    one,
                ),
            );
            [w0, w1, w2, _mm256_mul_ps(s6, t3)]
        };
        let pc = coef.as_ptr();
        let mut u0 = 0;
        while u0 + 8 <= w {
            let xs = _mm256_add_ps(
                _mm256_add_ps(_mm256_set1_ps(u0 as f32), lane),
                _mm256_loadu_ps(fu.as_ptr().add(u0)),
            );
            let ys = _mm256_add_ps(vv, _mm256_loadu_ps(fv.as_ptr().add(u0)));
            // Finite lanes only: `clamp` keeps a NaN, max/min would not. The bounds come first:
            // on equal operands max/min return the second, so −0.0 stays −0.0 as in `clamp`.
            let finite =
                _mm256_and_ps(_mm256_cmp_ps::<_CMP_ORD_Q>(xs, xs), _mm256_cmp_ps::<_CMP_ORD_Q>(ys, ys));
            let xs = _mm256_min_ps(wmv, _mm256_max_ps(zero, xs));
            let ys = _mm256_min_ps(hmv, _mm256_max_ps(zero, ys));
            let (ix, iy) = (_mm256_cvttps_epi32(xs), _mm256_cvttps_epi32(ys));
            let inside = _mm256_and_si256(
                _mm256_and_si256(
                    _mm256_cmpgt_epi32(ix, _mm256_setzero_si256()),
                    _mm256_cmpgt_epi32(x_hi, ix),
                ),
                _mm256_and_si256(
                    _mm256_cmpgt_epi32(iy, _mm256_setzero_si256()),
                    _mm256_cmpgt_epi32(y_hi, iy),
                ),
            );
            let ok = _mm256_and_si256(inside, _mm256_castps_si256(finite));
            if _mm256_movemask_ps(_mm256_castsi256_ps(ok)) != 0xFF {
                for u in u0..u0 + 8 {
                    one_pixel(u, o);
                }
                u0 += 8;
                continue;
            }
            let cx = taps(_mm256_sub_ps(xs, _mm256_cvtepi32_ps(ix)));
            let cy = taps(_mm256_sub_ps(ys, _mm256_cvtepi32_ps(iy)));
            let base = _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_sub_epi32(iy, ones_i), wi),
                _mm256_sub_epi32(ix, ones_i),
            );
            let mut out = zero;
            for (j, &wy) in cy.iter().enumerate() {
                let rb = _mm256_add_epi32(base, _mm256_set1_epi32((j * w) as i32));
                let r = |i: i32| _mm256_i32gather_ps::<4>(pc, _mm256_add_epi32(rb, _mm256_set1_epi32(i)));
                let d = _mm256_add_ps(_mm256_mul_ps(cx[0], r(0)), _mm256_mul_ps(cx[1], r(1)));
                let d =
                    _mm256_add_ps(_mm256_add_ps(d, _mm256_mul_ps(cx[2], r(2))), _mm256_mul_ps(cx[3], r(3)));
                out = _mm256_add_ps(out, _mm256_mul_ps(wy, d));
            }
            _mm256_storeu_ps(o.as_mut_ptr().add(u0), out);
            u0 += 8;
        }
        for u in u0..w {
            one_pixel(u, o);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The warp of [`warp_image`] (AVX2 lanes where the CPU has them) has the bits of the
    /// one-pixel row loop everywhere: interior blocks, blocks that touch the border, a ragged
    /// row end, positions pushed outside the image and non-finite flow.
    #[test]
    fn spline_warp_lanes_give_the_bits_of_the_row_loop() {
        let (w, h) = (45usize, 29usize);
        let mut coef: Vec<[f32; 1]> = (0..w * h).map(|i| [((i * 7919) % 1009) as f32 / 97.0 - 5.0]).collect();
        crate::flow::filters::bspline_prefilter(&mut coef, w, h);
        let wave = |i: usize, a: f32| a * ((i as f32 * 0.37).sin() + 0.3 * (i as f32 * 1.91).cos());
        let mut f = FlowPlanes {
            u: Plane { w, h, data: (0..w * h).map(|i| wave(i, 2.5)).collect() },
            v: Plane { w, h, data: (0..w * h).map(|i| wave(i + 11, 1.5)).collect() },
        };
        f.u.data[5 * w + 20] = f32::NAN;
        f.v.data[9 * w + 12] = f32::INFINITY;
        f.u.data[14 * w + 30] = -40.0;
        let mut lanes = Plane::zeros(w, h);
        warp_image(&coef, &f, Interp::Spline, &mut lanes);
        for v in 0..h {
            let mut row = vec![0.0f32; w];
            warp_row(&coef, &f, Interp::Spline, v, &mut row);
            for u in 0..w {
                let (a, b) = (lanes.data[v * w + u], row[u]);
                assert!(a.to_bits() == b.to_bits(), "({u}, {v}): lanes {a} row loop {b}");
            }
        }
    }
}
