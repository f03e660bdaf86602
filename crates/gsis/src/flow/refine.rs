//! Dense pixel-scale refinement of the ray displacement (DATASET.md section 2): the potential
//! `φ = ρ*/c` (px²) with `w_ray = −∇φ` is fitted by Gauss–Newton to the image equation
//! `I_flow(p) = I_ref(p + ∇φ(p))` itself, so that a near-caustic spike of `w_ray` at a sharp
//! edge is resolved at pixel scale instead of being averaged over a texture-weighted window.
//!
//! Each step linearises the warped reference, `I_ref(p + ∇φ + ∇δφ) ≈ J(p) + g(p)·∇δφ(p)` (quintic
//! B-spline reference, `g` its gradient at the warped point), and solves the normal equations
//! `(Dᵀ g gᵀ D + λ L²) δφ = Dᵀ g r − λ L² φ` (D the central-difference gradient, L the 5-point
//! Laplacian, `r = I_flow − J`) by conjugate gradients preconditioned with the exact Neumann
//! Poisson solver of [`crate::poisson::fast`]. The curl-free parametrisation is the physics
//! (`∇ρ* = −c·w_ray`) and removes the aperture problem of a per-pixel two-component fit.

use ndarray::{Array2, Array3};
use rayon::prelude::*;

use super::filters::{gaussian_half, smooth, Plane};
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
    /// Degree of the B-spline that interpolates the reference, 3 or 5: the quintic's smaller
    /// phase error lowers the texture-dependent sub-pixel bias that the fit inherits.
    pub spline_degree: usize,
    /// σ (px) of a Gaussian applied to both images before the fit (0: none): it takes out the
    /// content near the sampling limit that no interpolator reproduces (the source of
    /// pixel-locking bias).
    pub presmooth_px: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams {
            steps: 3,
            cg_iterations: 20,
            cg_tolerance: 1e-3,
            smoothness: 1.0,
            edge_scale: 0.02,
            spline_degree: 5,
            presmooth_px: 0.0,
        }
    }
}

/// B-spline coefficients of an image (degree 3 or 5), for value and gradient look-ups.
struct Spline {
    w: usize,
    h: usize,
    degree: usize,
    c: Vec<f64>,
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

/// In-place interpolation prefilter of one line with stride `stride` (mirror boundaries).
fn prefilter_line(x: &mut [f64], n: usize, stride: usize, degree: usize) {
    if n < 2 {
        return;
    }
    let at = |i: usize| i * stride;
    let mut gain = 1.0;
    for &z in poles(degree) {
        gain *= (1.0 - z) * (1.0 - 1.0 / z);
    }
    for i in 0..n {
        x[at(i)] *= gain;
    }
    for &z in poles(degree) {
        let horizon = ((1e-12f64).ln() / z.abs().ln()).ceil() as usize;
        let mut s = 0.0;
        let mut zk = 1.0;
        for k in 0..horizon.min(4 * n) {
            s += zk * x[at(mirror(k as isize, n))];
            zk *= z;
        }
        x[at(0)] = s;
        for k in 1..n {
            x[at(k)] += z * x[at(k - 1)];
        }
        x[at(n - 1)] = z / (z * z - 1.0) * (x[at(n - 1)] + z * x[at(n - 2)]);
        for k in (0..n - 1).rev() {
            x[at(k)] = z * (x[at(k + 1)] - x[at(k)]);
        }
    }
}

impl Spline {
    fn new(p: &Plane, degree: usize) -> Self {
        let (w, h) = (p.w, p.h);
        let mut c: Vec<f64> = p.data.iter().map(|&x| f64::from(x)).collect();
        c.par_chunks_mut(w).for_each(|row| prefilter_line(row, w, 1, degree));
        // Columns: transpose, filter rows, transpose back.
        let mut t = vec![0.0; w * h];
        for v in 0..h {
            for u in 0..w {
                t[u * h + v] = c[v * w + u];
            }
        }
        t.par_chunks_mut(h).for_each(|col| prefilter_line(col, h, 1, degree));
        for v in 0..h {
            for u in 0..w {
                c[v * w + u] = t[u * h + v];
            }
        }
        Spline { w, h, degree, c }
    }

    /// Value and gradient (d/du, d/dv) at `(x, y)`, mirror-extended coefficients.
    #[inline]
    fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (bx, by) = (x.floor(), y.floor());
        let n = self.degree + 1;
        let (wx, dx) = weights(x - bx, self.degree);
        let (wy, dy) = weights(y - by, self.degree);
        let first = -((self.degree as isize - 1) / 2);
        let (bx, by) = (bx as isize + first, by as isize + first);
        let (mut val, mut gu, mut gv) = (0.0, 0.0, 0.0);
        for j in 0..n {
            let v = mirror(by + j as isize, self.h);
            let row = &self.c[v * self.w..(v + 1) * self.w];
            let (mut a, mut b) = (0.0, 0.0);
            for i in 0..n {
                let c = row[mirror(bx + i as isize, self.w)];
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
    let p = 2 * n - 2;
    let k = k.rem_euclid(p.max(1));
    (if k < n { k } else { p - k }) as usize
}

/// Weights of the taps `first..first+degree+1` (first = −1 cubic, −2 quintic) about `t ∈ [0, 1)`
/// and their derivatives, from the centred B-spline `β(x) = Σ_k (−1)^k C(d+1,k) (x+(d+1)/2−k)₊^d / d!`.
#[inline]
fn weights(t: f64, degree: usize) -> ([f64; 6], [f64; 6]) {
    let d = degree as i32;
    let m = degree + 1;
    let (mut w, mut dw) = ([0.0; 6], [0.0; 6]);
    let binom: [f64; 7] = if degree == 5 {
        [1.0, 6.0, 15.0, 20.0, 15.0, 6.0, 1.0]
    } else {
        [1.0, 4.0, 6.0, 4.0, 1.0, 0.0, 0.0]
    };
    let fact: f64 = (1..=degree).map(|i| i as f64).product();
    let first = -((degree as isize - 1) / 2);
    for i in 0..m {
        // Tap at offset `first + i` from floor: β(t − offset).
        let x = t - (first + i as isize) as f64 + 0.5 * m as f64;
        let (mut b, mut db) = (0.0, 0.0);
        for (k, &c) in binom.iter().enumerate().take(m + 1) {
            let y = x - k as f64;
            if y > 0.0 {
                let sign = if k % 2 == 0 { c } else { -c };
                b += sign * y.powi(d);
                db += sign * y.powi(d - 1);
            }
        }
        w[i] = b / fact;
        dw[i] = db * degree as f64 / fact;
    }
    (w, dw)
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
    let blur = |x: &Plane| {
        if p.presmooth_px <= 0.0 {
            return x.clone();
        }
        let k = gaussian_half(p.presmooth_px, (3.0 * p.presmooth_px).ceil() as usize);
        let (mut out, mut tmp) = (Plane::zeros(w, h), Plane::zeros(w, h));
        smooth(x, &mut out, &k, &k, &mut tmp);
        out
    };
    let (reference, flow) = (&blur(reference), &blur(flow));
    let spline = Spline::new(reference, p.spline_degree);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::cases::{render_pair, Field};
    use crate::simulate::background::DotPattern;

    /// CG needs the exact adjoint: ⟨D x, a⟩ = ⟨x, Dᵀ a⟩ for arbitrary fields.
    #[test]
    fn gradient_adjoint_is_exact() {
        let (h, w) = (7, 9);
        let x = Array2::from_shape_fn((h, w), |(v, u)| ((v * 13 + u * 7) % 11) as f64 - 5.0);
        let a = Array3::from_shape_fn((h, w, 2), |(v, u, c)| ((v * 5 + u * 3 + c * 17) % 7) as f64 - 3.0);
        let lhs: f64 = (&grad(&x) * &a).sum();
        let rhs: f64 = (&x * &grad_t(&a)).sum();
        assert!((lhs - rhs).abs() < 1e-9 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
    }

    /// From no prior estimate at all, a sub-pixel translation (w_ray = w) is found to a few
    /// thousandths of a pixel: the fit follows the image equation, not its initial value.
    #[test]
    fn translation_is_recovered_from_zero() {
        let (du, dv) = (0.4f32, -0.25f32);
        let p = render_pair(
            Field::Translation { du_px: du as f64, dv_px: dv as f64 },
            96,
            80,
            &DotPattern::default(),
            5,
        );
        let init = Array3::<f32>::zeros((80, 96, 2));
        let params = RefineParams { steps: 4, ..Default::default() };
        let w = crate::flow::refine_ray(p.reference.view(), p.flow.view(), init.view(), &params).unwrap();
        let (mut su, mut sv, mut n) = (0.0f64, 0.0f64, 0.0f64);
        for v in 8..72 {
            for u in 8..88 {
                su += w[[v, u, 0]] as f64;
                sv += w[[v, u, 1]] as f64;
                n += 1.0;
            }
        }
        let (mu, mv) = (su / n, sv / n);
        assert!((mu - du as f64).abs() < 5e-3 && (mv - dv as f64).abs() < 5e-3, "mean w_ray ({mu}, {mv})");
    }
}
