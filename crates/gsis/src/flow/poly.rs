//! Polynomial expansion (Farnebäck 2003, Sect. 2): each pixel's neighbourhood fitted as
//! `f(x) ≈ xᵀA x + bᵀx + c` by Gaussian-weighted least squares, computed with separable filters.

use rayon::prelude::*;

use super::filters::Plane;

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
    pub fn expand(&self, img: &Plane) -> Vec<Coeffs> {
        let mut out = vec![[0.0f32; 5]; img.w * img.h];
        let mut hz = Vec::new();
        self.expand_into(img, &mut hz, &mut out);
        out
    }

    /// [`PolyBasis::expand`] into `out` (`w·h` coefficients), with `hz` as reusable scratch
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
        out.par_chunks_mut(w)
            .enumerate()
            .for_each_init(|| vec![0.0f32; 6 * w], |acc, (v, o)| expand_row_v(self, hz, w, h, v, o, acc));
    }
}

super::filters::dispatch!(
    /// Pass 1 of the expansion on one row: the three moment rows `[Σg, Σxg, Σx²g]` into `o`.
    fn expand_row_u(row: &[f32], o: &mut [f32], g: &[f32], pad: &mut Vec<f32>) => expand_row_u_body
);

#[inline(always)]
fn expand_row_u_body(row: &[f32], o: &mut [f32], g: &[f32], pad: &mut Vec<f32>) {
    let w = row.len();
    let n = g.len() - 1;
    pad.clear();
    pad.extend(std::iter::repeat_n(row[0], n));
    pad.extend_from_slice(row);
    pad.extend(std::iter::repeat_n(row[w - 1], n));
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

super::filters::dispatch!(
    /// Pass 2 of the expansion: output row `v` from the pass-1 rows `hz` (`acc`: 6·w scratch).
    fn expand_row_v(basis: &PolyBasis, hz: &[f32], w: usize, h: usize, v: usize, o: &mut [Coeffs], acc: &mut [f32]) => expand_row_v_body
);

#[inline(always)]
fn expand_row_v_body(
    basis: &PolyBasis,
    hz: &[f32],
    w: usize,
    h: usize,
    v: usize,
    o: &mut [Coeffs],
    acc: &mut [f32],
) {
    let g = &basis.g[..];
    let n = g.len() - 1;
    let plane = |j: isize, c: usize| {
        let j = j.clamp(0, h as isize - 1) as usize;
        &hz[3 * w * j + c * w..3 * w * j + (c + 1) * w]
    };
    let (m0, rest) = acc.split_at_mut(w);
    let (mx, rest) = rest.split_at_mut(w);
    let (mxx, rest) = rest.split_at_mut(w);
    let (my, rest) = rest.split_at_mut(w);
    let (myy, mxy) = rest.split_at_mut(w);
    let mxy = &mut mxy[..w];
    let vi = v as isize;
    let (c0, c1, c2) = (plane(vi, 0), plane(vi, 1), plane(vi, 2));
    for u in 0..w {
        m0[u] = g[0] * c0[u];
        mx[u] = g[0] * c1[u];
        mxx[u] = g[0] * c2[u];
        my[u] = 0.0;
        myy[u] = 0.0;
        mxy[u] = 0.0;
    }
    for k in 1..=n {
        let (gk, yg, yyg) = (g[k], k as f32 * g[k], (k * k) as f32 * g[k]);
        let ki = k as isize;
        let (a0, b0) = (plane(vi - ki, 0), plane(vi + ki, 0));
        let (a1, b1) = (plane(vi - ki, 1), plane(vi + ki, 1));
        let (a2, b2) = (plane(vi - ki, 2), plane(vi + ki, 2));
        for u in 0..w {
            let (s0, d0) = (b0[u] + a0[u], b0[u] - a0[u]);
            m0[u] += gk * s0;
            my[u] += yg * d0;
            myy[u] += yyg * s0;
            mx[u] += gk * (b1[u] + a1[u]);
            mxy[u] += yg * (b1[u] - a1[u]);
            mxx[u] += gk * (b2[u] + a2[u]);
        }
    }
    let (i02, r20, id, i22) = (basis.inv_s0s2, basis.s2_over_s0, basis.inv_d, basis.inv_s2s2);
    for u in 0..w {
        o[u] = [
            mx[u] * i02,
            my[u] * i02,
            (mxx[u] - r20 * m0[u]) * id,
            (myy[u] - r20 * m0[u]) * id,
            0.5 * mxy[u] * i22,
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
