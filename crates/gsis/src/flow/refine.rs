//! Dense pixel-scale refinement of the ray displacement (DATASET.md section 2): the potential
//! `φ = ρ*/c` (px²) with `w_ray = −∇φ` is fitted by Gauss–Newton to the image equation
//! `I_flow(p) = I_ref(p + ∇φ(p))` itself, so that a near-caustic spike of `w_ray` at a sharp
//! edge is resolved at pixel scale instead of being averaged over a texture-weighted window.
//!
//! Each step linearises the warped reference, `I_ref(p + ∇φ + ∇δφ) ≈ J(p) + g(p)·∇δφ(p)` (cubic
//! B-spline reference, `g` its gradient at the warped point), and solves the normal equations
//! `(Dᵀ g gᵀ D + λ L²) δφ = Dᵀ g r − λ L² φ` (D the central-difference gradient, L the 5-point
//! Laplacian, `r = I_flow − J`) by conjugate gradients preconditioned with the exact Neumann
//! Poisson solver of [`crate::poisson::fast`]. The curl-free parametrisation is the physics
//! (`∇ρ* = −c·w_ray`) and removes the aperture problem of a per-pixel two-component fit.

use ndarray::{Array2, Array3};
use rayon::prelude::*;

use super::filters::{bspline_prefilter, Plane};
use crate::error::Result;
use crate::poisson::fast::{apply_laplacian, AxisBc, FastPoisson};

/// Parameters of [`refine_potential`].
#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Gauss–Newton steps.
    pub steps: usize,
    /// Conjugate-gradient iterations per step (at most).
    pub cg_iterations: usize,
    /// Relative residual at which conjugate gradients stop.
    pub cg_tolerance: f64,
    /// Weight of the curvature prior `Σ(Δφ)²` relative to the mean squared texture gradient
    /// (per component): small, so that a one-pixel spike of `w_ray` survives, yet enough to fix
    /// the checkerboard that central differences do not see.
    pub smoothness: f64,
    /// Scale (px/px) of `|Δφ| = |div w_ray|` above which the prior relaxes (Charbonnier,
    /// weight `1/√(1 + (Δφ/scale)²)` refreshed every step): the prior can then be strong on
    /// the noise of a smooth field yet let a sharp edge's divergence spike through. 0: quadratic.
    pub edge_scale: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams { steps: 3, cg_iterations: 20, cg_tolerance: 1e-3, smoothness: 1.0, edge_scale: 0.02 }
    }
}

/// Cubic B-spline coefficients of an image, for value and gradient look-ups.
struct Spline {
    w: usize,
    h: usize,
    c: Vec<[f32; 1]>,
}

impl Spline {
    fn new(p: &Plane) -> Self {
        let mut c: Vec<[f32; 1]> = p.data.iter().map(|&x| [x]).collect();
        bspline_prefilter(&mut c, p.w, p.h);
        Spline { w: p.w, h: p.h, c }
    }

    /// Value and gradient (d/du, d/dv) at `(x, y)`, mirror-clamped taps.
    #[inline]
    fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (bx, by) = (x.floor(), y.floor());
        let (tx, ty) = (x - bx, y - by);
        let (wx, dx) = weights(tx);
        let (wy, dy) = weights(ty);
        let (bx, by) = (bx as isize, by as isize);
        let (mut val, mut gu, mut gv) = (0.0, 0.0, 0.0);
        for j in 0..4 {
            let v = mirror(by + j as isize - 1, self.h);
            let row = &self.c[v * self.w..(v + 1) * self.w];
            let (mut a, mut b) = (0.0, 0.0);
            for i in 0..4 {
                let c = row[mirror(bx + i as isize - 1, self.w)][0] as f64;
                a += wx[i] * c;
                b += dx[i] * c;
            }
            val += wy[j] * a;
            gu += wy[j] * b;
            gv += dy[j] * a;
        }
        (val, gu, gv)
    }
}

#[inline]
fn mirror(k: isize, n: usize) -> usize {
    let n = n as isize;
    let k = if k < 0 { -k } else { k };
    let k = if k >= n { 2 * n - 2 - k } else { k };
    k.clamp(0, n - 1) as usize
}

/// Cubic B-spline weights and their derivatives for taps −1..=2 about `t ∈ [0, 1)`.
#[inline]
fn weights(t: f64) -> ([f64; 4], [f64; 4]) {
    let s = 1.0 - t;
    let t2 = t * t;
    (
        [
            s * s * s / 6.0,
            (3.0 * t2 * t - 6.0 * t2 + 4.0) / 6.0,
            (-3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
            t2 * t / 6.0,
        ],
        [-0.5 * s * s, 1.5 * t2 - 2.0 * t, -1.5 * t2 + t + 0.5, 0.5 * t2],
    )
}

/// Central-difference gradient of `phi` (one-sided on the first and last row/column):
/// `(d/du, d/dv)` interleaved `(H, W, 2)`.
fn grad(phi: &Array2<f64>) -> Array3<f64> {
    let (h, w) = phi.dim();
    let mut g = Array3::zeros((h, w, 2));
    for v in 0..h {
        for u in 0..w {
            let du = if u == 0 {
                phi[[v, 1]] - phi[[v, 0]]
            } else if u == w - 1 {
                phi[[v, w - 1]] - phi[[v, w - 2]]
            } else {
                0.5 * (phi[[v, u + 1]] - phi[[v, u - 1]])
            };
            let dv = if v == 0 {
                phi[[1, u]] - phi[[0, u]]
            } else if v == h - 1 {
                phi[[h - 1, u]] - phi[[h - 2, u]]
            } else {
                0.5 * (phi[[v + 1, u]] - phi[[v - 1, u]])
            };
            g[[v, u, 0]] = du;
            g[[v, u, 1]] = dv;
        }
    }
    g
}

/// The adjoint of [`grad`]: `Dᵀ a` for a field `a` `(H, W, 2)`.
fn grad_t(a: &Array3<f64>) -> Array2<f64> {
    let (h, w, _) = a.dim();
    let mut y = Array2::zeros((h, w));
    for v in 0..h {
        for u in 0..w {
            let au = a[[v, u, 0]];
            if u == 0 {
                y[[v, 0]] -= au;
                y[[v, 1]] += au;
            } else if u == w - 1 {
                y[[v, w - 1]] += au;
                y[[v, w - 2]] -= au;
            } else {
                y[[v, u + 1]] += 0.5 * au;
                y[[v, u - 1]] -= 0.5 * au;
            }
            let av = a[[v, u, 1]];
            if v == 0 {
                y[[0, u]] -= av;
                y[[1, u]] += av;
            } else if v == h - 1 {
                y[[h - 1, u]] += av;
                y[[h - 2, u]] -= av;
            } else {
                y[[v + 1, u]] += 0.5 * av;
                y[[v - 1, u]] -= 0.5 * av;
            }
        }
    }
    y
}

fn dot(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
    a.as_slice().unwrap().par_iter().zip(b.as_slice().unwrap()).map(|(x, y)| x * y).sum()
}

/// Refines the potential `phi` (px², `w_ray = −∇φ`) so that `flow(p) = reference(p + ∇φ(p))`;
/// both planes normalised alike (as [`super::displacement`] prepares them). Returns the refined
/// potential (zero mean).
pub fn refine_potential(
    reference: &Plane,
    flow: &Plane,
    phi: Array2<f64>,
    p: &RefineParams,
) -> Result<Array2<f64>> {
    let (h, w) = (reference.h, reference.w);
    let spline = Spline::new(reference);
    let mut phi = phi;
    let mut pre = FastPoisson::new(h, w, AxisBc::Neumann, AxisBc::Neumann)?;
    let nn = AxisBc::Neumann;
    for _ in 0..p.steps {
        let d = grad(&phi);
        // Residual and texture gradient at the warped points.
        let mut gr = Array3::<f64>::zeros((h, w, 2));
        let mut gg = Array3::<f64>::zeros((h, w, 3));
        let fl = &flow.data;
        gr.as_slice_mut()
            .unwrap()
            .par_chunks_mut(2 * w)
            .zip(gg.as_slice_mut().unwrap().par_chunks_mut(3 * w))
            .enumerate()
            .for_each(|(v, (grow, ggrow))| {
                for u in 0..w {
                    let (x, y) = (u as f64 + d[[v, u, 0]], v as f64 + d[[v, u, 1]]);
                    let (j, gu, gv) = spline.eval(x, y);
                    let r = fl[v * w + u] as f64 - j;
                    grow[2 * u] = gu * r;
                    grow[2 * u + 1] = gv * r;
                    ggrow[3 * u] = gu * gu;
                    ggrow[3 * u + 1] = gu * gv;
                    ggrow[3 * u + 2] = gv * gv;
                }
            });
        let sigma2 = gg.iter().sum::<f64>() / (2.0 * (h * w) as f64);
        let lambda = p.smoothness * sigma2;
        let lap_phi = apply_laplacian(&phi, nn, nn);
        let weight = lap_phi.mapv(|l| {
            if p.edge_scale > 0.0 {
                1.0 / (1.0 + (l / p.edge_scale).powi(2)).sqrt()
            } else {
                1.0
            }
        });
        let lap2 = |x: &Array2<f64>| {
            let mut l = apply_laplacian(x, nn, nn);
            l *= &weight;
            apply_laplacian(&l, nn, nn)
        };
        let apply = |x: &Array2<f64>| -> Array2<f64> {
            let dx = grad(x);
            let mut a = Array3::<f64>::zeros((h, w, 2));
            for v in 0..h {
                for u in 0..w {
                    let (xu, xv) = (dx[[v, u, 0]], dx[[v, u, 1]]);
                    a[[v, u, 0]] = gg[[v, u, 0]] * xu + gg[[v, u, 1]] * xv;
                    a[[v, u, 1]] = gg[[v, u, 1]] * xu + gg[[v, u, 2]] * xv;
                }
            }
            let mut y = grad_t(&a);
            y.scaled_add(lambda, &lap2(x));
            y
        };
        let mut b = grad_t(&gr);
        b.scaled_add(-lambda, &lap2(&phi));
        let b_norm = dot(&b, &b).sqrt();
        if b_norm == 0.0 {
            break;
        }
        let precond = |r: &Array2<f64>, pre: &mut FastPoisson| -> Result<Array2<f64>> {
            let mut z = r.clone();
            pre.solve(&mut z)?;
            z.mapv_inplace(|x| -x / sigma2);
            Ok(z)
        };
        let mut x = Array2::<f64>::zeros((h, w));
        let mut r = b;
        let mut z = precond(&r, &mut pre)?;
        let mut q = z.clone();
        let mut rz = dot(&r, &z);
        for _ in 0..p.cg_iterations {
            let aq = apply(&q);
            let alpha = rz / dot(&q, &aq);
            x.scaled_add(alpha, &q);
            r.scaled_add(-alpha, &aq);
            if dot(&r, &r).sqrt() < p.cg_tolerance * b_norm {
                break;
            }
            z = precond(&r, &mut pre)?;
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            q.zip_mut_with(&z, |qq, &zz| *qq = zz + beta * *qq);
        }
        phi += &x;
    }
    let mean = phi.mean().unwrap_or(0.0);
    phi.mapv_inplace(|x| x - mean);
    Ok(phi)
}

/// `w_ray = −∇φ` as the `(H, W, 2)` f32 array of the contract.
pub fn ray_from_potential(phi: &Array2<f64>) -> Array3<f32> {
    grad(phi).mapv(|x| -x as f32)
}
