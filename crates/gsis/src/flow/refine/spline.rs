//! B-spline interpolation of the reference image (cubic or quintic, Unser 1999): the
//! interpolation prefilter once per reference, then value and gradient at any point from
//! separable tap weights that are polynomials in the fractional position.

/// The `N = degree + 1` tap weights of the centred B-spline `β_d` about `t ∈ [0, 1)` as
/// polynomials in `t` (coefficients of `t^m`, ascending), and those of their derivatives.
///
/// Tap `i` sits at offset `o_i = i − (d − 1)/2` from `floor(x)` and weighs `β_d(t − o_i)`. With
/// the truncated-power form `β_d(x) = Σ_k (−1)^k C(d+1, k) (x + (d+1)/2 − k)₊^d / d!` only the
/// terms `k ≤ d − i` are active on `t ∈ (0, 1)`, so each weight is one polynomial of degree `d`
/// whose coefficients are exact rationals. Horner on `t ∈ [0, 1)` is then well conditioned
/// (unlike the truncated powers themselves, which cancel to four digits for the quintic).
#[derive(Debug, Clone)]
pub(crate) struct Basis {
    /// `w[i][m]`: coefficient of `t^m` in tap `i`'s weight.
    #[cfg_attr(not(test), allow(dead_code))]
    w: [[f32; 6]; 6],
    /// `dw[i][m]`: coefficient of `t^m` in the derivative.
    #[cfg_attr(not(test), allow(dead_code))]
    dw: [[f32; 6]; 6],
    /// The same by power, taps as lanes (`lw[m][i]`, lanes past the last tap 0): Horner runs
    /// on all taps at once.
    lw: [[f32; LANES]; 6],
    ldw: [[f32; LANES]; 6],
}

/// Lanes of the vectorised look-up (one AVX register of f32): up to 8 taps per axis.
pub(crate) const LANES: usize = 8;

impl Basis {
    pub(crate) fn new(degree: usize) -> Self {
        let d = degree;
        let binom =
            |n: usize, k: usize| -> f64 { (0..k).fold(1.0, |acc, j| acc * (n - j) as f64 / (j + 1) as f64) };
        let fact: f64 = (1..=d).map(|i| i as f64).product();
        let (mut w, mut dw) = ([[0.0f32; 6]; 6], [[0.0f32; 6]; 6]);
        for i in 0..=d {
            let mut c = [0.0f64; 6];
            for k in 0..=(d - i) {
                let j = (d - i - k) as f64;
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                let a = sign * binom(d + 1, k);
                // (t + j)^d = Σ_m C(d, m) j^(d−m) t^m
                for (m, cm) in c.iter_mut().enumerate().take(d + 1) {
                    *cm += a * binom(d, m) * j.powi((d - m) as i32);
                }
            }
            for m in 0..=d {
                w[i][m] = (c[m] / fact) as f32;
                if m > 0 {
                    dw[i][m - 1] = (m as f64 * c[m] / fact) as f32;
                }
            }
        }
        let (mut lw, mut ldw) = ([[0.0f32; LANES]; 6], [[0.0f32; LANES]; 6]);
        for i in 0..=d {
            for m in 0..=d {
                lw[m][i] = w[i][m];
                ldw[m][i] = dw[i][m];
            }
        }
        Basis { w, dw, lw, ldw }
    }

    /// Weights and derivative weights of all taps at `t ∈ [0, 1)` as `LANES`-wide vectors
    /// (taps past the last are 0); `N = degree + 1`. `FMA`: fused multiply–add (only where the
    /// CPU has it).
    #[inline(always)]
    pub(crate) fn lane_weights<const N: usize, const FMA: bool>(
        &self,
        t: f32,
    ) -> ([f32; LANES], [f32; LANES]) {
        let (mut w, mut d) = (self.lw[N - 1], self.ldw[N - 2]);
        for m in (0..N - 1).rev() {
            for i in 0..LANES {
                w[i] = madd::<FMA>(w[i], t, self.lw[m][i]);
            }
        }
        for m in (0..N - 2).rev() {
            for i in 0..LANES {
                d[i] = madd::<FMA>(d[i], t, self.ldw[m][i]);
            }
        }
        (w, d)
    }

    /// Weights and derivative weights of the `N` taps at `t ∈ [0, 1)` (`N = degree + 1`); the
    /// plain per-tap form, the tests' reference for the vectorised look-ups.
    #[cfg(test)]
    pub(crate) fn weights<const N: usize>(&self, t: f32) -> ([f32; N], [f32; N]) {
        let (mut w, mut d) = ([0.0f32; N], [0.0f32; N]);
        for i in 0..N {
            let mut a = self.w[i][N - 1];
            for m in (0..N - 1).rev() {
                a = a * t + self.w[i][m];
            }
            w[i] = a;
            let mut b = self.dw[i][N - 2];
            for m in (0..N - 2).rev() {
                b = b * t + self.dw[i][m];
            }
            d[i] = b;
        }
        (w, d)
    }
}

/// `a·b + c`, fused where `FMA`.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// Poles of the B-spline interpolation prefilter of `degree` (Unser 1999).
fn poles(degree: usize) -> &'static [f64] {
    const CUBIC: [f64; 1] = [-0.267_949_192_431_122_7];
    const QUINTIC: [f64; 2] = [-0.430_575_347_099_973_7, -0.043_096_288_203_264_65];
    if degree == 5 {
        &QUINTIC
    } else {
        &CUBIC
    }
}

/// Whole-sample mirror of index `k` into `0..n`.
#[inline]
pub(crate) fn mirror(k: isize, n: usize) -> usize {
    let n = n as isize;
    let p = 2 * n - 2;
    let k = k.rem_euclid(p.max(1));
    (if k < n { k } else { p - k }) as usize
}

/// Overall gain of the prefilter (it restores unit DC gain of the recursive passes).
fn gain(degree: usize) -> f64 {
    poles(degree).iter().map(|&z| (1.0 - z) * (1.0 - 1.0 / z)).product()
}

/// Number of terms after which `z^k` is below 1e-12 (the causal initial value's horizon).
fn horizon(z: f64, n: usize) -> usize {
    (((1e-12f64).ln() / z.abs().ln()).ceil() as usize).min(4 * n)
}

/// In-place interpolation prefilter of one contiguous line (mirror boundaries).
fn prefilter_line(x: &mut [f64], degree: usize) {
    let n = x.len();
    if n < 2 {
        return;
    }
    let g = gain(degree);
    x.iter_mut().for_each(|v| *v *= g);
    for &z in poles(degree) {
        let mut s = 0.0;
        let mut zk = 1.0;
        for k in 0..horizon(z, n) {
            s += zk * x[mirror(k as isize, n)];
            zk *= z;
        }
        x[0] = s;
        for k in 1..n {
            x[k] += z * x[k - 1];
        }
        x[n - 1] = z / (z * z - 1.0) * (x[n - 1] + z * x[n - 2]);
        for k in (0..n - 1).rev() {
            x[k] = z * (x[k + 1] - x[k]);
        }
    }
}

/// The same filter along the columns of a row-major `(h, w)` array, all columns at once
/// (row sweeps: contiguous and vectorisable).
fn prefilter_columns(c: &mut [f64], w: usize, h: usize, degree: usize) {
    if h < 2 {
        return;
    }
    let g = gain(degree);
    c.iter_mut().for_each(|v| *v *= g);
    let mut s = vec![0.0f64; w];
    for &z in poles(degree) {
        s.fill(0.0);
        let mut zk = 1.0;
        for k in 0..horizon(z, h) {
            let r = mirror(k as isize, h);
            for (a, &b) in s.iter_mut().zip(&c[r * w..(r + 1) * w]) {
                *a += zk * b;
            }
            zk *= z;
        }
        c[..w].copy_from_slice(&s);
        for k in 1..h {
            let (prev, cur) = c[(k - 1) * w..(k + 1) * w].split_at_mut(w);
            for (a, &b) in cur.iter_mut().zip(prev.iter()) {
                *a += z * b;
            }
        }
        {
            let (prev, last) = c[(h - 2) * w..h * w].split_at_mut(w);
            let f = z / (z * z - 1.0);
            for (a, &b) in last.iter_mut().zip(prev.iter()) {
                *a = f * (*a + z * b);
            }
        }
        for k in (0..h - 1).rev() {
            let (cur, next) = c[k * w..(k + 2) * w].split_at_mut(w);
            for (a, &b) in cur.iter_mut().zip(next.iter()) {
                *a = z * (b - *a);
            }
        }
    }
}

/// Margin of mirrored coefficients around the image: the quintic reaches 2 taps left and 3
/// right of `floor(x)`, and `x` is clamped to the image.
const PAD: usize = 3;
/// Right margin: the vectorised look-up reads `LANES` coefficients from the first tap.
const PAD_RIGHT: usize = LANES;

/// B-spline coefficients of an image with a mirrored margin, for value and gradient look-ups.
#[derive(Debug, Clone)]
pub(crate) struct Spline {
    w: usize,
    h: usize,
    degree: usize,
    /// Padded row length `PAD + w + PAD_RIGHT`.
    wp: usize,
    /// `(h + 2·PAD) × wp` coefficients, f32 (the look-ups are memory-bound).
    c: Vec<f32>,
    basis: Basis,
}

impl Spline {
    /// Coefficients of the row-major `(h, w)` image `data` (degree 3 or 5).
    pub(crate) fn new(data: &[f32], w: usize, h: usize, degree: usize) -> Self {
        use rayon::prelude::*;
        let mut c: Vec<f64> = data.iter().map(|&x| f64::from(x)).collect();
        c.par_chunks_mut(w).for_each(|row| prefilter_line(row, degree));
        prefilter_columns(&mut c, w, h, degree);
        let wp = PAD + w + PAD_RIGHT;
        let mut cp = vec![0.0f32; (h + 2 * PAD) * wp];
        for (vp, row) in cp.chunks_mut(wp).enumerate() {
            let v = mirror(vp as isize - PAD as isize, h);
            let src = &c[v * w..(v + 1) * w];
            for (up, o) in row.iter_mut().enumerate() {
                *o = src[mirror(up as isize - PAD as isize, w)] as f32;
            }
        }
        Spline { w, h, degree, wp, c: cp, basis: Basis::new(degree) }
    }

    /// Degree of the spline (3 or 5).
    pub(crate) fn degree(&self) -> usize {
        self.degree
    }

    /// Value and gradient `(d/du, d/dv)` at `(x, y)` (clamped to the image), vectorised over the
    /// taps of a row: the rows are first combined with the v weights (`LANES`-wide), then the
    /// u weights reduce the two sums. Same result as [`Self::sample`] up to rounding.
    #[inline(always)]
    pub(crate) fn sample_lanes<const N: usize, const FMA: bool>(&self, x: f64, y: f64) -> (f32, f32, f32) {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        // Non-negative after the clamp: truncation is floor.
        // Through i32 (image sizes are far below 2³¹): cheaper conversions than usize's.
        let (ix, iy) = (x as i32, y as i32);
        let (wx, dx) = self.basis.lane_weights::<N, FMA>((x - ix as f64) as f32);
        let (wy, dy) = self.basis.lane_weights::<N, FMA>((y - iy as f64) as f32);
        let col = ix as usize + PAD - (N - 2) / 2;
        let row = iy as usize + PAD - (N - 2) / 2;
        let (mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES]);
        for j in 0..N {
            let start = (row + j) * self.wp + col;
            let taps: &[f32; LANES] = self.c[start..start + LANES].try_into().expect("padded row");
            for i in 0..LANES {
                a[i] = madd::<FMA>(wy[j], taps[i], a[i]);
                b[i] = madd::<FMA>(dy[j], taps[i], b[i]);
            }
        }
        let (mut val, mut gu, mut gv) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
        for i in 0..LANES {
            val[i] = wx[i] * a[i];
            gu[i] = dx[i] * a[i];
            gv[i] = wx[i] * b[i];
        }
        (hsum(val), hsum(gu), hsum(gv))
    }

    /// Value and gradient `(d/du, d/dv)` at `(x, y)` (clamped to the image) with `N = degree + 1`
    /// taps per axis; the per-tap reference of the tests.
    #[cfg(test)]
    pub(crate) fn sample<const N: usize>(&self, x: f64, y: f64) -> (f32, f32, f32) {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (fx, fy) = (x.floor(), y.floor());
        let (wx, dx) = self.basis.weights::<N>((x - fx) as f32);
        let (wy, dy) = self.basis.weights::<N>((y - fy) as f32);
        // First tap at floor − (N−2)/2, shifted by the margin.
        let col = fx as usize + PAD - (N - 2) / 2;
        let row = fy as usize + PAD - (N - 2) / 2;
        let (mut val, mut gu, mut gv) = (0.0f32, 0.0f32, 0.0f32);
        for j in 0..N {
            let start = (row + j) * self.wp + col;
            let taps = &self.c[start..start + N];
            let (mut a, mut b) = (0.0f32, 0.0f32);
            for i in 0..N {
                a += wx[i] * taps[i];
                b += dx[i] * taps[i];
            }
            val += wy[j] * a;
            gu += wy[j] * b;
            gv += dy[j] * a;
        }
        (val, gu, gv)
    }
}

impl Spline {
    /// [`Self::sample_lanes`] with AVX2/FMA intrinsics (the compiler does not vectorise the
    /// lane arrays by itself). Its fused multiply-adds round once where the portable copy
    /// rounds twice: the two agree to a relative `1e-4`, not bit for bit (see [`crate::simd`]).
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn sample_avx<const N: usize>(&self, x: f64, y: f64) -> (f32, f32, f32) {
        use std::arch::x86_64::*;
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        // Through i32 (image sizes are far below 2³¹): cheaper conversions than usize's.
        let (ix, iy) = (x as i32, y as i32);
        let (tx, ty) = (_mm256_set1_ps((x - ix as f64) as f32), _mm256_set1_ps((y - iy as f64) as f32));
        let b = &self.basis;
        let horner = |c: &[[f32; LANES]; 6], deg: usize, t: __m256| -> __m256 {
            let mut acc = _mm256_loadu_ps(c[deg].as_ptr());
            for m in (0..deg).rev() {
                acc = _mm256_fmadd_ps(acc, t, _mm256_loadu_ps(c[m].as_ptr()));
            }
            acc
        };
        let (wx, dx) = (horner(&b.lw, N - 1, tx), horner(&b.ldw, N - 2, tx));
        let (mut wy, mut dy) = ([0.0f32; LANES], [0.0f32; LANES]);
        _mm256_storeu_ps(wy.as_mut_ptr(), horner(&b.lw, N - 1, ty));
        _mm256_storeu_ps(dy.as_mut_ptr(), horner(&b.ldw, N - 2, ty));
        let col = ix as usize + PAD - (N - 2) / 2;
        let row = iy as usize + PAD - (N - 2) / 2;
        debug_assert!((row + N - 1) * self.wp + col + LANES <= self.c.len());
        let base = self.c.as_ptr().add(row * self.wp + col);
        let (mut a, mut g) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        for j in 0..N {
            let taps = _mm256_loadu_ps(base.add(j * self.wp));
            a = _mm256_fmadd_ps(_mm256_set1_ps(wy[j]), taps, a);
            g = _mm256_fmadd_ps(_mm256_set1_ps(dy[j]), taps, g);
        }
        // The three lane sums together, each as `((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7))`
        // (the order of [`hsum`]): halves added, then the value's and u-gradient's quarters
        // interleaved so that one add and one shuffle serve both.
        let half = |v: __m256| _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let (sa, sb, sc) =
            (half(_mm256_mul_ps(wx, a)), half(_mm256_mul_ps(dx, a)), half(_mm256_mul_ps(wx, g)));
        let p = _mm_add_ps(_mm_unpacklo_ps(sa, sb), _mm_unpackhi_ps(sa, sb));
        let ab = _mm_add_ps(p, _mm_movehl_ps(p, p));
        let c = _mm_add_ps(sc, _mm_movehl_ps(sc, sc));
        let c = _mm_add_ss(c, _mm_movehdup_ps(c));
        let mut out = [0.0f32; 4];
        _mm_storeu_ps(out.as_mut_ptr(), ab);
        (out[0], out[1], _mm_cvtss_f32(c))
    }
}

/// Sum of the lanes (pairwise: the compiler keeps it in registers).
#[inline(always)]
fn hsum(x: [f32; LANES]) -> f32 {
    let a = [x[0] + x[4], x[1] + x[5], x[2] + x[6], x[3] + x[7]];
    (a[0] + a[2]) + (a[1] + a[3])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vectorised look-up agrees with the per-tap one.
    #[test]
    fn lane_lookup_matches_per_tap_lookup() {
        let (w, h) = (29, 19);
        let data: Vec<f32> = (0..w * h).map(|i| (((i * 53) % 97) as f32 - 48.0) / 9.0).collect();
        for d in [3usize, 5] {
            let s = Spline::new(&data, w, h, d);
            for &(x, y) in &[(0.0, 0.0), (28.0, 18.0), (3.3, 7.9), (27.6, 0.2), (14.5, 17.99)] {
                let (p, q) = if d == 5 {
                    (s.sample::<6>(x, y), s.sample_lanes::<6, false>(x, y))
                } else {
                    (s.sample::<4>(x, y), s.sample_lanes::<4, false>(x, y))
                };
                for (a, b) in [(p.0, q.0), (p.1, q.1), (p.2, q.2)] {
                    assert!((a - b).abs() < 1e-4 * a.abs().max(1.0), "degree {d} ({x},{y}): {p:?} {q:?}");
                }
                #[cfg(target_arch = "x86_64")]
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: just checked.
                    let r = unsafe {
                        if d == 5 {
                            s.sample_avx::<6>(x, y)
                        } else {
                            s.sample_avx::<4>(x, y)
                        }
                    };
                    for (a, b) in [(p.0, r.0), (p.1, r.1), (p.2, r.2)] {
                        assert!((a - b).abs() < 1e-4 * a.abs().max(1.0), "avx degree {d}: {p:?} {r:?}");
                    }
                }
            }
        }
    }

    /// Weights are a partition of unity, their derivatives sum to zero, and the quintic's
    /// centre tap at t = 0 is β5(0) = 66/120.
    #[test]
    fn basis_is_the_b_spline() {
        for d in [3usize, 5] {
            let b = Basis::new(d);
            for &t in &[0.0f32, 0.25, 0.5, 0.9] {
                let (s, ds) = if d == 5 {
                    let (w, dw) = b.weights::<6>(t);
                    (w.iter().sum::<f32>(), dw.iter().sum::<f32>())
                } else {
                    let (w, dw) = b.weights::<4>(t);
                    (w.iter().sum::<f32>(), dw.iter().sum::<f32>())
                };
                assert!((s - 1.0).abs() < 1e-6 && ds.abs() < 1e-5, "degree {d} t {t}: {s} {ds}");
            }
        }
        let (w, _) = Basis::new(5).weights::<6>(0.0);
        assert!((w[2] - 66.0 / 120.0).abs() < 1e-6 && (w[1] - 26.0 / 120.0).abs() < 1e-6, "{w:?}");
        let (w, _) = Basis::new(3).weights::<4>(0.0);
        assert!((w[1] - 4.0 / 6.0).abs() < 1e-6 && (w[0] - 1.0 / 6.0).abs() < 1e-6, "{w:?}");
    }

    /// The prefiltered spline interpolates: at the pixel centres it returns the samples, and a
    /// linear ramp (reproduced exactly by any B-spline of degree ≥ 1) has its exact value and
    /// gradient between the samples, away from the borders (the mirror extension bends the
    /// ramp there, and the recursive prefilter carries that ~0.43^distance inwards).
    #[test]
    fn spline_interpolates_samples_and_ramps() {
        let (w, h) = (23, 17);
        let data: Vec<f32> = (0..w * h).map(|i| (((i * 37) % 101) as f32 - 50.0) / 7.0).collect();
        for d in [3usize, 5] {
            let s = Spline::new(&data, w, h, d);
            for v in 0..h {
                for u in 0..w {
                    let (val, _, _) = if d == 5 {
                        s.sample::<6>(u as f64, v as f64)
                    } else {
                        s.sample::<4>(u as f64, v as f64)
                    };
                    assert!((val - data[v * w + u]).abs() < 2e-4, "degree {d} ({u},{v}): {val}");
                }
            }
        }
        let (w, h) = (64, 48);
        let ramp: Vec<f32> = (0..w * h).map(|i| 0.3 * (i % w) as f32 - 0.2 * (i / w) as f32).collect();
        let s = Spline::new(&ramp, w, h, 5);
        for &(x, y) in &[(30.3, 22.7), (31.01, 24.99), (33.5, 20.25)] {
            let (val, gu, gv) = s.sample::<6>(x, y);
            let exact = 0.3 * x as f32 - 0.2 * y as f32;
            assert!((val - exact).abs() < 1e-4 && (gu - 0.3).abs() < 1e-4 && (gv + 0.2).abs() < 1e-4);
        }
    }
}
