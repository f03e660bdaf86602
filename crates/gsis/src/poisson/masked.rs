//! The Poisson problem of [`super::rhs`] with invalid pixels: a weighted 5-point operator solved
//! by conjugate gradients preconditioned by the exact fast solver ([`super::fast`]).
//!
//! Edges between two valid pixels carry weight 1 and the data `g_e`; an edge that touches an
//! invalid pixel carries the small `bridge_weight` and zero data (smoothness only). Inside an
//! invalid region ρ* is therefore harmonic in its surroundings, whatever the weight, and the
//! small weight keeps the bridges from pulling on valid pixels; the bridges also keep separated
//! valid regions tied together so that a single constant remains free.

use ndarray::{Array2, ArrayView3};

use super::fast::{AxisBc, FastPoisson};
use super::rhs::EdgeData;
use super::{axis, PoissonParams};
use crate::poisson::{Error, Result};

/// The weighted operator: edge weights and data along u (H, W−1) and v (H−1, W).
struct Weighted {
    au: Array2<f64>,
    av: Array2<f64>,
    rows: AxisBc,
    cols: AxisBc,
}

impl Weighted {
    fn is_fixed(&self, v: usize, u: usize, h: usize, w: usize) -> bool {
        (self.rows == AxisBc::Dirichlet && (v == 0 || v == h - 1))
            || (self.cols == AxisBc::Dirichlet && (u == 0 || u == w - 1))
    }

    /// `out = −L ρ` (positive semidefinite), 0 on Dirichlet nodes.
    fn apply_neg(&self, rho: &Array2<f64>, out: &mut Array2<f64>) {
        let (h, w) = rho.dim();
        for v in 0..h {
            for u in 0..w {
                if self.is_fixed(v, u, h, w) {
                    out[[v, u]] = 0.0;
                    continue;
                }
                let c = rho[[v, u]];
                let mut s = 0.0;
                if u > 0 {
                    s += self.au[[v, u - 1]] * (c - rho[[v, u - 1]]);
                }
                if u + 1 < w {
                    s += self.au[[v, u]] * (c - rho[[v, u + 1]]);
                }
                if v > 0 {
                    s += self.av[[v - 1, u]] * (c - rho[[v - 1, u]]);
                }
                if v + 1 < h {
                    s += self.av[[v, u]] * (c - rho[[v + 1, u]]);
                }
                out[[v, u]] = s;
            }
        }
    }
}

/// Solves the masked problem; `g` is the gradient (0 where invalid), `valid` the pixel mask.
pub(crate) fn solve_masked(
    g: ArrayView3<f64>,
    valid: &Array2<bool>,
    rows: EdgeData,
    cols: EdgeData,
    params: &PoissonParams,
) -> Result<Array2<f64>> {
    let (h, w, _) = g.dim();
    let delta = params.bridge_weight;
    let mut au = Array2::<f64>::zeros((h, w - 1));
    let mut av = Array2::<f64>::zeros((h - 1, w));
    // Right-hand side f of L ρ = f, built edge by edge like rhs::divergence.
    let mut f = Array2::<f64>::zeros((h, w));
    for v in 0..h {
        for u in 0..w {
            if u + 1 < w {
                let both = valid[[v, u]] && valid[[v, u + 1]];
                let (a, ge) =
                    if both { (1.0, 0.5 * (g[[v, u, 0]] + g[[v, u + 1, 0]])) } else { (delta, 0.0) };
                au[[v, u]] = a;
                f[[v, u]] += a * ge;
                f[[v, u + 1]] -= a * ge;
            }
            if v + 1 < h {
                let both = valid[[v, u]] && valid[[v + 1, u]];
                let (a, ge) =
                    if both { (1.0, 0.5 * (g[[v, u, 1]] + g[[v + 1, u, 1]])) } else { (delta, 0.0) };
                av[[v, u]] = a;
                f[[v, u]] += a * ge;
                f[[v + 1, u]] -= a * ge;
            }
        }
    }
    // Zero-flux faces outside the image (the paper's lateral condition): data without operator.
    if cols == EdgeData::ZeroFlux {
        for v in 0..h {
            if valid[[v, 0]] {
                f[[v, 0]] -= g[[v, 0, 0]];
            }
            if valid[[v, w - 1]] {
                f[[v, w - 1]] += g[[v, w - 1, 0]];
            }
        }
    }
    if rows == EdgeData::ZeroFlux {
        for u in 0..w {
            if valid[[0, u]] {
                f[[0, u]] -= g[[0, u, 1]];
            }
            if valid[[h - 1, u]] {
                f[[h - 1, u]] += g[[h - 1, u, 1]];
            }
        }
    }
    let op = Weighted { au, av, rows: axis(rows), cols: axis(cols) };
    let mut pre = FastPoisson::new(h, w, op.rows, op.cols)?;
    let singular = pre.is_singular();
    // SPD form: (−L) ρ = −f.
    let mut b = f.mapv(|x| -x);
    for v in 0..h {
        for u in 0..w {
            if op.is_fixed(v, u, h, w) {
                b[[v, u]] = 0.0;
            }
        }
    }
    if singular {
        let m = b.mean().unwrap_or(0.0);
        b.mapv_inplace(|x| x - m);
    }
    let b_norm = dot(&b, &b).sqrt();
    let mut x = Array2::<f64>::zeros((h, w));
    if b_norm == 0.0 {
        return Ok(x);
    }
    let precondition = |r: &Array2<f64>, pre: &mut FastPoisson| -> Result<Array2<f64>> {
        // P = −L₀: z = −solve(L₀ z' = r)·… ; L₀ z = −r.
        let mut z = r.mapv(|x| -x);
        pre.solve(&mut z)?;
        Ok(z)
    };
    let mut r = b.clone();
    let mut z = precondition(&r, &mut pre)?;
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut ap = Array2::<f64>::zeros((h, w));
    for _ in 0..params.max_iterations {
        op.apply_neg(&p, &mut ap);
        let pap = dot(&p, &ap);
        if !(pap > 0.0) {
            break;
        }
        let alpha = rz / pap;
        x.scaled_add(alpha, &p);
        r.scaled_add(-alpha, &ap);
        if singular {
            let m = r.mean().unwrap_or(0.0);
            r.mapv_inplace(|x| x - m);
        }
        if dot(&r, &r).sqrt() <= params.tolerance * b_norm {
            return Ok(x);
        }
        z = precondition(&r, &mut pre)?;
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        p.zip_mut_with(&z, |pi, &zi| *pi = zi + beta * *pi);
    }
    let rel = dot(&r, &r).sqrt() / b_norm;
    Err(Error::stage(
        "poisson",
        format!(
            "conjugate gradients did not reach tolerance {} in {} iterations (relative residual {rel:.2e}); \
             too many invalid pixels?",
            params.tolerance, params.max_iterations
        ),
    ))
}

fn dot(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
    a.iter().zip(b.iter()).map(|(x, y)| x * y).sum()
}
