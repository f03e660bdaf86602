//! Polynomial expansion (Farnebäck 2003, Sect. 2): each pixel's neighbourhood fitted as
//! `f(x) ≈ xᵀA x + bᵀx + c` by Gaussian-weighted least squares, computed with separable filters.

use rayon::prelude::*;

use super::filters::{fill_padded, Plane};

/// Per-pixel expansion coefficients `[b_x, b_y, A_xx, A_yy, A_xy]` (x along u, y along v;
/// `A_xy` is the off-diagonal element of the symmetric `A`, half the coefficient of `x·y`).
pub type Coeffs = [f32; 5];

/// The Gaussian weights of the fit: `n` taps each side of the centre, standard deviation
/// `sigma_px` (OpenCV's `poly_n`, `poly_sigma`), with the moment sums that invert its Gram matrix.
#[derive(Debug, Clone)]
pub struct PolyBasis {
    g: Vec<f32>,
    inv_s0s2: f32,
    s2_over_s0: f32,
    inv_d: f32,
    inv_s2s2: f32,
}

impl PolyBasis {
    /// Weights `exp(−x²/2σ²)` for `|x| ≤ n`, normalised to unit sum.
    pub fn new(n: usize, sigma_px: f64) -> Self {
        let g: Vec<f64> =
            (0..=n).map(|i| (-(i as f64).powi(2) / (2.0 * sigma_px * sigma_px)).exp()).collect();
        let sum: f64 = g[0] + 2.0 * g[1..].iter().sum::<f64>();
        let g: Vec<f64> = g.iter().map(|x| x / sum).collect();
        // One-dimensional moments Σ xᵏ g(x); the 2-D Gram matrix of {1, x, y, x², y², xy}
        // under g(x)g(y) is made of products of these (odd moments vanish).
        let m = |k: i32| {
            g.iter()
                .enumerate()
                .map(|(i, &w)| (if i == 0 { 1.0 } else { 2.0 }) * w * (i as f64).powi(k))
                .sum::<f64>()
        };
        let (s0, s2, s4) = (if n == 0 { 1.0 } else { m(0) }, m(2), m(4));
        let d = s0 * s4 - s2 * s2;
        PolyBasis {
            g: g.iter().map(|&x| x as f32).collect(),
            inv_s0s2: (1.0 / (s0 * s2)) as f32,
            s2_over_s0: (s2 / s0) as f32,
            inv_d: (1.0 / d) as f32,
            inv_s2s2: (1.0 / (s2 * s2)) as f32,
        }
    }

    /// Expands `img` at every pixel (edges replicated). Rows run in parallel.
    pub(crate) fn expand(&self, img: &Plane) -> Vec<Coeffs> {
        let mut out = vec![[0.0f32; 5]; img.w * img.h];
        let mut hz = Vec::new();
        self.expand_into(img, &mut hz, &mut out);
        out
    }

    /// `PolyBasis::expand` into `out` (`w·h` coefficients), with `hz` as reusable scratch
    /// (grown to `3·w·h`): no allocation once the buffers have their size.
    pub fn expand_into(&self, img: &Plane, hz: &mut Vec<f32>, out: &mut [Coeffs]) {
        let (w, h) = (img.w, img.h);
        assert_eq!(out.len(), w * h, "expansion output size");
        hz.resize(3 * w * h, 0.0);
        let g = &self.g[..];
        // Pass 1 along u: Σ g·I, Σ x g·I, Σ x² g·I for every pixel.
        hz.par_chunks_mut(3 * w)
            .zip(img.data.par_chunks(w))
            .for_each_init(Vec::new, |pad: &mut Vec<f32>, (o, row)| expand_row_u(row, o, g, pad));
        // Pass 2 along v: the six moments, then the closed-form least-squares solution.
        let hz = &hz[..];
        out.par_chunks_mut(w).enumerate().for_each(|(v, o)| expand_row_v(self, hz, w, h, v, o));
    }
}

crate::simd::dispatch!(
    /// Pass 1 of the expansion on one row: the three moment rows `[Σg, Σxg, Σx²g]` into `o`.
    fn expand_row_u(row: &[f32], o: &mut [f32], g: &[f32], pad: &mut Vec<f32>) {
        let w = row.len();
        let n = g.len() - 1;
        fill_padded(row, n, pad);
        let (h0, rest) = o.split_at_mut(w);
        let (h1, h2) = rest.split_at_mut(w);
        let (h1, h2) = (&mut h1[..w], &mut h2[..w]);
        for ((a, (b, c)), &p) in h0.iter_mut().zip(h1.iter_mut().zip(h2.iter_mut())).zip(&pad[n..n + w]) {
            *a = g[0] * p;
            *b = 0.0;
            *c = 0.0;
        }
        for k in 1..=n {
            let (gk, xg, xxg) = (g[k], k as f32 * g[k], (k * k) as f32 * g[k]);
            let (lo, hi) = (&pad[n - k..n - k + w], &pad[n + k..n + k + w]);
            for ((a, (b, c)), (&l, &r)) in
                h0.iter_mut().zip(h1.iter_mut().zip(h2.iter_mut())).zip(lo.iter().zip(hi))
            {
                let (s, d) = (r + l, r - l);
                *a += gk * s;
                *b += xg * d;
                *c += xxg * s;
            }
        }
    }
);

crate::simd::dispatch!(
    /// Pass 2 of the expansion: output row `v` from the pass-1 rows `hz`.
    fn expand_row_v(basis: &PolyBasis, hz: &[f32], w: usize, h: usize, v: usize, o: &mut [Coeffs]) {
        let n = basis.g.len() - 1;
        // Where the pass-1 rows at v − k and v + k start (edges replicated), resolved once per row.
        const MAX_N: usize = 16;
        let start = |j: isize| 3 * w * j.clamp(0, h as isize - 1) as usize;
        let (mut lo, mut hi) = ([0usize; MAX_N], [0usize; MAX_N]);
        let (mut lo_big, mut hi_big): (Vec<usize>, Vec<usize>);
        let (lo, hi) = if n < MAX_N {
            (&mut lo[..=n], &mut hi[..=n])
        } else {
            // Wider than any validated poly_n: the offsets on the heap.
            (lo_big, hi_big) = (vec![0; n + 1], vec![0; n + 1]);
            (&mut lo_big[..], &mut hi_big[..])
        };
        for k in 0..=n {
            (lo[k], hi[k]) = (start(v as isize - k as isize), start(v as isize + k as isize));
        }
        let (lo, hi) = (&*lo, &*hi);
        let o = &mut o[..w];
        // Blocks of B columns keep the six moments in registers over all taps.
        let mut x0 = 0;
        while x0 + 16 <= w {
            expand_block::<16>(basis, hz, w, lo, hi, x0, &mut o[x0..x0 + 16]);
            x0 += 16;
        }
        while x0 < w {
            expand_block::<1>(basis, hz, w, lo, hi, x0, &mut o[x0..x0 + 1]);
            x0 += 1;
        }
    }
);

/// `B` columns from `x0` of [`expand_row_v`]: the six moments `Σg`, `Σxg`, `Σx²g`,
/// `Σyg`, `Σy²g`, `Σxyg`, then the closed-form least-squares solution.
#[inline(always)]
fn expand_block<const B: usize>(
    basis: &PolyBasis,
    hz: &[f32],
    w: usize,
    lo: &[usize],
    hi: &[usize],
    x0: usize,
    o: &mut [Coeffs],
) {
    let g = &basis.g[..];
    let at = |start: usize, c: usize| -> &[f32; B] {
        hz[start + c * w + x0..start + c * w + x0 + B].try_into().expect("B columns")
    };
    let (c0, c1, c2) = (at(lo[0], 0), at(lo[0], 1), at(lo[0], 2));
    let (mut m0, mut mx, mut mxx) = ([0.0f32; B], [0.0f32; B], [0.0f32; B]);
    let (mut my, mut myy, mut mxy) = ([0.0f32; B], [0.0f32; B], [0.0f32; B]);
    for l in 0..B {
        m0[l] = g[0] * c0[l];
        mx[l] = g[0] * c1[l];
        mxx[l] = g[0] * c2[l];
    }
    for k in 1..lo.len() {
        let (gk, yg, yyg) = (g[k], k as f32 * g[k], (k * k) as f32 * g[k]);
        let (a0, b0) = (at(lo[k], 0), at(hi[k], 0));
        let (a1, b1) = (at(lo[k], 1), at(hi[k], 1));
        let (a2, b2) = (at(lo[k], 2), at(hi[k], 2));
        for l in 0..B {
            let (s0, d0) = (b0[l] + a0[l], b0[l] - a0[l]);
            m0[l] += gk * s0;
            my[l] += yg * d0;
            myy[l] += yyg * s0;
            mx[l] += gk * (b1[l] + a1[l]);
            mxy[l] += yg * (b1[l] - a1[l]);
            mxx[l] += gk * (b2[l] + a2[l]);
        }
    }
    let (i02, r20, id, i22) = (basis.inv_s0s2, basis.s2_over_s0, basis.inv_d, basis.inv_s2s2);
    for l in 0..B {
        o[l] = [
            mx[l] * i02,
            my[l] * i02,
            (mxx[l] - r20 * m0[l]) * id,
            (myy[l] - r20 * m0[l]) * id,
            0.5 * mxy[l] * i22,
        ];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expansion_recovers_an_exact_quadratic() {
        // f = c + bᵀx + xᵀAx sampled exactly: the fit returns b and A at every interior pixel.
        let (w, h) = (32, 28);
        let (bx, by, axx, ayy, axy) = (0.7f64, -0.4, 0.03, -0.02, 0.015);
        let (u0, v0) = (15.0, 13.0);
        let mut img = Plane::zeros(w, h);
        for v in 0..h {
            for u in 0..w {
                let (x, y) = (u as f64 - u0, v as f64 - v0);
                img.data[v * w + u] =
                    (2.0 + bx * x + by * y + axx * x * x + ayy * y * y + 2.0 * axy * x * y) as f32;
            }
        }
        let basis = PolyBasis::new(5, 1.1);
        let c = basis.expand(&img);
        let r = c[13 * w + 15];
        for (got, want) in r.iter().zip([bx, by, axx, ayy, axy]) {
            assert!((*got as f64 - want).abs() < 1e-4, "{r:?}");
        }
        // At another interior pixel b shifts by 2A·offset, A is unchanged.
        let r = c[10 * w + 20];
        let (x, y) = (5.0, -3.0);
        assert!((r[0] as f64 - (bx + 2.0 * axx * x + 2.0 * axy * y)).abs() < 1e-4);
        assert!((r[1] as f64 - (by + 2.0 * ayy * y + 2.0 * axy * x)).abs() < 1e-4);
        assert!((r[4] as f64 - axy).abs() < 1e-5);
    }
}
