//! The ray displacement from the measured one: `w_ray(p) = w(p − w_ray(p))` (docs/dataset.md
//! section 2), solved per pixel by fixed-point iteration with `w` sampled bilinearly.
//!
//! Each pixel is its own fixed-point problem, so eight neighbours of a row are iterated side
//! by side in AVX2 lanes (gathered corners, each lane frozen once it has converged) with the
//! very operations of the one-pixel loop: the same bits.

use ndarray::Array3;
use rayon::prelude::*;

/// Fixed-point steps at most per pixel.
const MAX_STEPS: usize = 30;

/// A pixel has converged when `|Δu| + |Δv|` of a step falls below this (px).
const TOLERANCE_PX: f32 = 1e-6;

/// `w_ray` from a measured `w` (both `(H, W, 2)`): `w_ray(p) = w(p − w_ray(p))`, `w` sampled
/// bilinearly (edges clamped); converges where |∇w| < 1, i.e. wherever the images are one-to-one.
pub fn ray_from_measured(w: &Array3<f32>) -> Array3<f32> {
    let (h, wd, _) = w.dim();
    let w = w.as_standard_layout();
    let src = w.as_slice().expect("standard layout");
    let mut out = Array3::<f32>::zeros((h, wd, 2));
    // Lanes need every value finite (no NaN through the clamps) and two columns and rows.
    let lanes = wd >= 2 && h >= 2 && src.iter().all(|x| x.is_finite());
    let field = Field { src, w: wd, h };
    // Rows are independent fixed-point problems: they run in parallel.
    out.as_slice_mut().expect("contiguous").par_chunks_mut(2 * wd).enumerate().for_each(|(v, row)| {
        let start = if lanes { field.row_lanes(v, row) } else { 0 };
        for u in start..wd {
            let (ru, rv) = field.solve_pixel(u, v);
            (row[2 * u], row[2 * u + 1]) = (ru, rv);
        }
    });
    out
}

/// The measured field, `(H, W, 2)` flat.
struct Field<'a> {
    src: &'a [f32],
    w: usize,
    h: usize,
}

impl Field<'_> {
    /// Component `c` of `w` at `(x, y)`, bilinear, the point clamped into the image.
    #[inline(always)]
    fn sample(&self, x: f32, y: f32, c: usize) -> f32 {
        let (wd, h, src) = (self.w, self.h, self.src);
        let x = x.clamp(0.0, (wd - 1) as f32);
        let y = y.clamp(0.0, (h - 1) as f32);
        let (x0, y0) = ((x as usize).min(wd.saturating_sub(2)), (y as usize).min(h.saturating_sub(2)));
        let (x1, y1) = ((x0 + 1).min(wd - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let at = |v: usize, u: usize| src[(v * wd + u) * 2 + c];
        let a = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
        let b = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
        a * (1.0 - fy) + b * fy
    }

    /// The fixed point at pixel `(u, v)`, starting from `w(u, v)`.
    #[inline(always)]
    fn solve_pixel(&self, u: usize, v: usize) -> (f32, f32) {
        let i = (v * self.w + u) * 2;
        let (mut ru, mut rv) = (self.src[i], self.src[i + 1]);
        for _ in 0..MAX_STEPS {
            let (x, y) = (u as f32 - ru, v as f32 - rv);
            let (nu, nv) = (self.sample(x, y, 0), self.sample(x, y, 1));
            let done = (nu - ru).abs() + (nv - rv).abs() < TOLERANCE_PX;
            (ru, rv) = (nu, nv);
            if done {
                break;
            }
        }
        (ru, rv)
    }

    /// Solves row `v`'s pixels eight at a time where the CPU has AVX2 (`row` its `(W, 2)`
    /// output); returns the first column left to the one-pixel loop.
    fn row_lanes(&self, v: usize, row: &mut [f32]) -> usize {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: the CPU was just checked to have AVX2; the caller checked every value
            // finite and the image at least 2×2, which the gathers' index bounds rely on.
            return unsafe { self.row_avx2(v, row) };
        }
        let _ = (v, row);
        0
    }

    /// [`Self::solve_pixel`] on eight pixels at once: the same steps in the same order per lane.
    /// Requires every value finite (clamping then maps each point into the image, so every
    /// gathered index lies in `src`) and `w, h ≥ 2`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn row_avx2(&self, v: usize, row: &mut [f32]) -> usize {
        use std::arch::x86_64::*;
        let (wd, h, src) = (self.w, self.h, self.src);
        debug_assert!(wd >= 2 && h >= 2 && row.len() == 2 * wd && v < h);
        let (x_hi, y_hi) = (_mm256_set1_ps((wd - 1) as f32), _mm256_set1_ps((h - 1) as f32));
        let (x0_max, y0_max) = (_mm256_set1_epi32((wd - 2) as i32), _mm256_set1_epi32((h - 2) as i32));
        let zero = _mm256_setzero_ps();
        let one = _mm256_set1_ps(1.0);
        let tol = _mm256_set1_ps(TOLERANCE_PX);
        let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
        let row_stride = _mm256_set1_epi32(2 * wd as i32);
        let vf = _mm256_set1_ps(v as f32);
        let lane = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let base = src.as_ptr();
        let mut u0 = 0;
        while u0 + 8 <= wd {
            // The start w(u, v) of eight pixels, de-interleaved into u and v components.
            let start = &src[(v * wd + u0) * 2..][..16];
            let (mut ru, mut rv) = ([0.0f32; 8], [0.0f32; 8]);
            for l in 0..8 {
                (ru[l], rv[l]) = (start[2 * l], start[2 * l + 1]);
            }
            let mut ru = _mm256_loadu_ps(ru.as_ptr());
            let mut rv = _mm256_loadu_ps(rv.as_ptr());
            let uf = _mm256_add_ps(_mm256_set1_ps(u0 as f32), lane);
            // All ones in a lane still iterating.
            let mut active = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
            for _ in 0..MAX_STEPS {
                let x = _mm256_sub_ps(uf, ru);
                let y = _mm256_sub_ps(vf, rv);
                // f32::clamp of a finite value.
                let x = _mm256_min_ps(_mm256_max_ps(x, zero), x_hi);
                let y = _mm256_min_ps(_mm256_max_ps(y, zero), y_hi);
                let x0 = _mm256_min_epi32(_mm256_cvttps_epi32(x), x0_max);
                let y0 = _mm256_min_epi32(_mm256_cvttps_epi32(y), y0_max);
                let fx = _mm256_sub_ps(x, _mm256_cvtepi32_ps(x0));
                let fy = _mm256_sub_ps(y, _mm256_cvtepi32_ps(y0));
                // Index of component 0 at (y0, x0); (x0 + 1) is 2 further, (y0 + 1) a row.
                let i00 = _mm256_add_epi32(_mm256_mullo_epi32(y0, row_stride), _mm256_slli_epi32::<1>(x0));
                let i10 = _mm256_add_epi32(i00, row_stride);
                let (gx, gy) = (_mm256_sub_ps(one, fx), _mm256_sub_ps(one, fy));
                let bilinear = |c: isize| {
                    let p = base.offset(c);
                    let a00 = _mm256_i32gather_ps::<4>(p, i00);
                    let a01 = _mm256_i32gather_ps::<4>(p.add(2), i00);
                    let a10 = _mm256_i32gather_ps::<4>(p, i10);
                    let a11 = _mm256_i32gather_ps::<4>(p.add(2), i10);
                    let a = _mm256_add_ps(_mm256_mul_ps(a00, gx), _mm256_mul_ps(a01, fx));
                    let b = _mm256_add_ps(_mm256_mul_ps(a10, gx), _mm256_mul_ps(a11, fx));
                    _mm256_add_ps(_mm256_mul_ps(a, gy), _mm256_mul_ps(b, fy))
                };
                let (nu, nv) = (bilinear(0), bilinear(1));
                let du = _mm256_and_ps(_mm256_sub_ps(nu, ru), abs_mask);
                let dv = _mm256_and_ps(_mm256_sub_ps(nv, rv), abs_mask);
                let done = _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_add_ps(du, dv), tol);
                ru = _mm256_blendv_ps(ru, nu, active);
                rv = _mm256_blendv_ps(rv, nv, active);
                active = _mm256_andnot_ps(done, active);
                if _mm256_movemask_ps(active) == 0 {
                    break;
                }
            }
            let (mut ou, mut ov) = ([0.0f32; 8], [0.0f32; 8]);
            _mm256_storeu_ps(ou.as_mut_ptr(), ru);
            _mm256_storeu_ps(ov.as_mut_ptr(), rv);
            for l in 0..8 {
                (row[2 * (u0 + l)], row[2 * (u0 + l) + 1]) = (ou[l], ov[l]);
            }
            u0 += 8;
        }
        u0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every pixel by the one-pixel loop alone (the reference the lanes are held to).
    fn one_by_one(w: &Array3<f32>) -> Array3<f32> {
        let (h, wd, _) = w.dim();
        let field = Field { src: w.as_slice().unwrap(), w: wd, h };
        let mut out = Array3::<f32>::zeros((h, wd, 2));
        for v in 0..h {
            for u in 0..wd {
                let (a, b) = field.solve_pixel(u, v);
                (out[[v, u, 0]], out[[v, u, 1]]) = (a, b);
            }
        }
        out
    }

    /// A smooth field with strong gradients, displacements that leave the image at its edges
    /// (clamped samples) and a ring where the iteration cycles without converging, on widths
    /// that are and are not multiples of eight: the lanes give the one-pixel loop's bits.
    #[test]
    fn lanes_give_the_bits_of_one_pixel_at_a_time() {
        for (h, wd) in [(37, 61), (24, 64), (9, 13), (2, 9)] {
            let w = Array3::from_shape_fn((h, wd, 2), |(v, u, c)| {
                let (x, y) = (u as f32 / wd as f32, v as f32 / h as f32);
                let r2 = (x - 0.5).powi(2) + (y - 0.5).powi(2);
                let jet = 3.0 * (-r2 / 0.02).exp();
                let ring = if (r2 - 0.1).abs() < 0.01 { 0.9 * (u as f32 * 1.7).sin() } else { 0.0 };
                if c == 0 {
                    jet * (x - 0.5) * 8.0 + ring + 4.0 * (x - 0.5)
                } else {
                    jet * (y - 0.5) * 6.0 - ring + 5.0 * (y - 0.5)
                }
            });
            let got = ray_from_measured(&w);
            let want = one_by_one(&w);
            let same = got.iter().zip(want.iter()).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{h}×{wd}: the lanes differ from the one-pixel loop");
        }
    }

    /// A non-finite value sends every pixel through the one-pixel loop (NaN propagates as there).
    #[test]
    fn non_finite_values_take_the_one_pixel_loop() {
        let mut w = Array3::<f32>::from_elem((5, 17, 2), 0.25);
        w[[2, 3, 0]] = f32::NAN;
        let got = ray_from_measured(&w);
        let want = one_by_one(&w);
        assert!(got.iter().zip(want.iter()).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    /// The fixed point holds: `w_ray(p) = w(p − w_ray(p))` for a linear field, whose exact
    /// solution is `w_ray = (I + A)⁻¹ A p`-like in closed form per axis: `w = a·(x − c)` gives
    /// `r = a·(x − r − c)`, `r = a·(x − c)/(1 + a)`.
    #[test]
    fn a_linear_field_has_its_closed_form() {
        let (h, wd, a, c) = (20, 40, 0.05f32, 20.0f32);
        let w = Array3::from_shape_fn((h, wd, 2), |(_, u, k)| if k == 0 { a * (u as f32 - c) } else { 0.0 });
        let r = ray_from_measured(&w);
        for u in 2..wd - 2 {
            let want = a * (u as f32 - c) / (1.0 + a);
            assert!((r[[7, u, 0]] - want).abs() < 1e-5, "u {u}: {} vs {want}", r[[7, u, 0]]);
        }
    }
}
