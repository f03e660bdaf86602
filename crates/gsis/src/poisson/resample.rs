//! Binning of the gradient field before the solve and bilinear interpolation of ρ* back to full
//! resolution (the paper bins its images by 4, Sect. 2.4).

use ndarray::{Array2, Array3};

/// Averages the valid pixels of each `b × b` block of `g` (kg/m² per full pixel) and scales to
/// kg/m² per binned pixel (×b). A block is valid when at least half its pixels are. Trailing
/// rows and columns that do not fill a block are dropped.
pub(crate) fn bin_gradient(g: &Array3<f64>, valid: &Array2<bool>, b: usize) -> (Array3<f64>, Array2<bool>) {
    let (h, w, _) = g.dim();
    let (hb, wb) = (h / b, w / b);
    let mut out = Array3::<f64>::zeros((hb, wb, 2));
    let mut ok = Array2::from_elem((hb, wb), false);
    for i in 0..hb {
        for j in 0..wb {
            let (mut su, mut sv, mut n) = (0.0, 0.0, 0usize);
            for v in i * b..(i + 1) * b {
                for u in j * b..(j + 1) * b {
                    if valid[[v, u]] {
                        su += g[[v, u, 0]];
                        sv += g[[v, u, 1]];
                        n += 1;
                    }
                }
            }
            if 2 * n >= b * b {
                out[[i, j, 0]] = su / n as f64 * b as f64;
                out[[i, j, 1]] = sv / n as f64 * b as f64;
                ok[[i, j]] = true;
            }
        }
    }
    (out, ok)
}

/// Bilinear interpolation of the binned `rho` to `(h, w)`: full pixel `x` lies at binned
/// coordinate `(x − (b−1)/2)/b`, clamped to the outermost binned centres.
pub(crate) fn upsample(rho: &Array2<f64>, b: usize, h: usize, w: usize) -> Array2<f64> {
    let (hb, wb) = rho.dim();
    let coord = |x: usize, n: usize| -> (usize, usize, f64) {
        let t = ((x as f64 - (b as f64 - 1.0) / 2.0) / b as f64).clamp(0.0, (n - 1) as f64);
        let i0 = (t.floor() as usize).min(n.saturating_sub(2));
        let i1 = (i0 + 1).min(n - 1);
        (i0, i1, t - i0 as f64)
    };
    let cols: Vec<_> = (0..w).map(|u| coord(u, wb)).collect();
    let mut out = Array2::<f64>::zeros((h, w));
    for v in 0..h {
        let (r0, r1, fv) = coord(v, hb);
        for (u, &(c0, c1, fu)) in cols.iter().enumerate() {
            let top = rho[[r0, c0]] * (1.0 - fu) + rho[[r0, c1]] * fu;
            let bot = rho[[r1, c0]] * (1.0 - fu) + rho[[r1, c1]] * fu;
            out[[v, u]] = top * (1.0 - fv) + bot * fv;
        }
    }
    out
}
