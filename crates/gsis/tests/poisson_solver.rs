//! The fast Poisson solver against manufactured solutions of its discrete problem (exact to
//! rounding) and against a smooth analytic solution under grid refinement (second order).

use gsis::poisson::fast::{apply_laplacian, AxisBc, FastPoisson};
use gsis::poisson::{line_integral, BoundaryMode, PoissonParams, ZeroLevel};
use ndarray::{Array2, Array3};

/// Deterministic pseudo-random numbers in [−1, 1) (xorshift), so the test needs no crate.
fn noise(seed: u64, n: usize) -> Vec<f64> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

/// Relative error of solving `L ρ = L_h ρ` for ρ = a smooth field plus `roughness` × white noise.
fn manufactured(h: usize, w: usize, rows: AxisBc, cols: AxisBc, seed: u64, roughness: f64) -> f64 {
    let white = noise(seed, h * w);
    let mut rho = Array2::from_shape_fn((h, w), |(v, u)| {
        let (x, y) = (u as f64 / w as f64, v as f64 / h as f64);
        (-((x - 0.4).powi(2) + (y - 0.6).powi(2)) / 0.03).exp()
            + 0.5 * (5.0 * x + 1.0).sin() * (3.0 * y).cos()
            + roughness * white[v * w + u]
    });
    for v in 0..h {
        for u in 0..w {
            let fixed = (rows == AxisBc::Dirichlet && (v == 0 || v == h - 1))
                || (cols == AxisBc::Dirichlet && (u == 0 || u == w - 1));
            if fixed {
                rho[[v, u]] = 0.0;
            }
        }
    }
    if rows == AxisBc::Neumann && cols == AxisBc::Neumann {
        let m = rho.mean().unwrap();
        rho.mapv_inplace(|x| x - m);
    }
    let mut f = apply_laplacian(&rho, rows, cols);
    let mut solver = FastPoisson::new(h, w, rows, cols).unwrap();
    solver.solve(&mut f).unwrap();
    let err = (&f - &rho).mapv(|x| x * x).sum().sqrt();
    err / rho.mapv(|x| x * x).sum().sqrt()
}

#[test]
fn manufactured_discrete_solution_is_recovered_to_rounding() {
    use AxisBc::*;
    for &(h, w) in &[(480, 640), (37, 53), (3, 5), (64, 2)] {
        for &(rows, cols) in
            &[(Dirichlet, Neumann), (Neumann, Neumann), (Neumann, Dirichlet), (Dirichlet, Dirichlet)]
        {
            if (rows == Dirichlet && h < 3) || (cols == Dirichlet && w < 3) {
                continue;
            }
            let seed = (h * 1000 + w) as u64;
            let e = manufactured(h, w, rows, cols, seed, 0.01);
            eprintln!("{h}×{w} {rows:?}/{cols:?}: smooth relative error {e:.2e}");
            assert!(e <= 1e-10, "{h}×{w} rows {rows:?} cols {cols:?}: relative error {e:.3e}");
            // Pure white noise: every mode carries the same weight, the small eigenvalues too.
            let e = manufactured(h, w, rows, cols, seed, 1e6);
            eprintln!("{h}×{w} {rows:?}/{cols:?}: white-noise relative error {e:.2e}");
            assert!(e <= 1e-10, "{h}×{w} rows {rows:?} cols {cols:?}: white-noise relative error {e:.3e}");
        }
    }
}

#[test]
fn solver_rejects_bad_shapes() {
    assert!(FastPoisson::new(2, 10, AxisBc::Dirichlet, AxisBc::Neumann).is_err());
    let mut s = FastPoisson::new(10, 10, AxisBc::Neumann, AxisBc::Neumann).unwrap();
    assert!(s.solve(&mut Array2::zeros((10, 11))).is_err());
}

/// A smooth field on the unit square with non-zero value and normal derivative on every edge:
/// returns (ρ, ∂ρ/∂x, ∂ρ/∂y) with x along u, y along v.
fn smooth(x: f64, y: f64) -> (f64, f64, f64) {
    let (a, b) = (0.37, 0.58);
    let e = (-((x - a).powi(2) + (y - b).powi(2)) / 0.05).exp();
    let k = std::f64::consts::PI * 1.3;
    let s = (k * x).sin() * (0.7 * k * y).cos();
    let rho = e + 0.3 * s + 0.2 * x * y;
    let dx = e * (-2.0 * (x - a) / 0.05) + 0.3 * k * (k * x).cos() * (0.7 * k * y).cos() + 0.2 * y;
    let dy = e * (-2.0 * (y - b) / 0.05) - 0.3 * 0.7 * k * (k * x).sin() * (0.7 * k * y).sin() + 0.2 * x;
    (rho, dx, dy)
}

/// RMS error of integrating the exact gradient of [`smooth`] on an n × n grid of the unit square.
fn refinement_error(n: usize, boundary: BoundaryMode) -> f64 {
    let hpx = 1.0 / n as f64;
    let mut w = Array3::<f32>::zeros((n, n, 2));
    let mut truth = Array2::<f64>::zeros((n, n));
    let c = 1.0;
    for v in 0..n {
        for u in 0..n {
            let (x, y) = ((u as f64 + 0.5) * hpx, (v as f64 + 0.5) * hpx);
            let (r, dx, dy) = smooth(x, y);
            truth[[v, u]] = r;
            // ∇ρ* = −c·w in pixel derivatives.
            w[[v, u, 0]] = (-dx * hpx / c) as f32;
            w[[v, u, 1]] = (-dy * hpx / c) as f32;
        }
    }
    let params = PoissonParams { boundary, zero_level: ZeroLevel::Mean, ..Default::default() };
    let rho = line_integral(w.view(), c, &params).unwrap();
    let m = truth.mean().unwrap();
    let n2 = (n * n) as f64;
    (rho.iter().zip(truth.iter()).map(|(&a, &b)| (a as f64 - (b - m)).powi(2)).sum::<f64>() / n2).sqrt()
}

#[test]
fn smooth_analytic_solution_converges_at_second_order() {
    // f32 storage of w limits the attainable error to ~1e-7; stay well above it.
    let sizes = [24, 48, 96, 192];
    let errs: Vec<f64> = sizes.iter().map(|&n| refinement_error(n, BoundaryMode::MeasuredFlux)).collect();
    eprintln!("refinement errors {errs:?}");
    for k in 1..sizes.len() {
        let order = (errs[k - 1] / errs[k]).log2();
        assert!(
            order > 1.8 && order < 2.3,
            "order {order:.3} between n={} and n={} (errors {errs:?})",
            sizes[k - 1],
            sizes[k]
        );
    }
    assert!(errs[3] < 1e-4, "error at n=192: {}", errs[3]);
}
