//! Criterion benchmarks of the Poisson stage (eq. (2)/(B10)): the exact fast solver and the whole
//! `line_integral` on a 640 × 480 field, on one core (a one-thread rayon pool) and on all cores.

use criterion::{criterion_group, criterion_main, Criterion};
use gsis::poisson::fast::neumann32::NeumannSpectral32;
use gsis::poisson::{line_integral, AxisBc, FastPoisson, PoissonParams};
use ndarray::{Array2, Array3};
use std::hint::black_box;

const W: usize = 640;
const H: usize = 480;
const C: f64 = 1.1e-3;

/// The pulsing side jet of the tests: w_ray = −∇ρ*/c (the same field as bench/poisson/peer.py).
fn side_jet_w() -> Array3<f32> {
    let mut w = Array3::<f32>::zeros((H, W, 2));
    for v in 0..H {
        for u in 0..W {
            let (uf, vf) = (u as f64, v as f64);
            let (a, vc, s0, k) = (0.0132, 236.0, 20.0, 0.04);
            let s = s0 + k * (uf + 80.0);
            let t = vf - vc;
            let g = (-t * t / (2.0 * s * s)).exp();
            let ph = 2.0 * std::f64::consts::PI * uf / 320.0 + 0.5;
            let pulse = 1.0 + 0.3 * ph.sin();
            let dpulse = 0.3 * ph.cos() * 2.0 * std::f64::consts::PI / 320.0;
            let amp = a * s0 / s * pulse;
            let damp = a * s0 * (dpulse / s - pulse * k / (s * s));
            let dg = g * t * t / (s * s * s) * k;
            w[[v, u, 0]] = (-(damp * g + amp * dg) / C) as f32;
            w[[v, u, 1]] = (amp * g * t / (s * s) / C) as f32;
        }
    }
    w
}

fn bench(c: &mut Criterion) {
    let w = side_jet_w();
    let rhs = Array2::from_shape_fn((H, W), |(v, u)| ((v * 31 + u * 17) % 97) as f64 - 48.0);
    for threads in [1usize, 0] {
        // Criterion itself is not Send: each timed call enters the pool instead.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let tag = if threads == 1 { "1core" } else { "allcores" };
        for (name, rows) in [("neumann", AxisBc::Neumann), ("dirichlet_rows", AxisBc::Dirichlet)] {
            let mut solver = FastPoisson::new(H, W, rows, AxisBc::Neumann).unwrap();
            let mut f = rhs.clone();
            c.bench_function(&format!("poisson_fast_{name}_640x480_{tag}"), |b| {
                b.iter(|| {
                    f.assign(&rhs);
                    pool.install(|| solver.solve(black_box(&mut f)).unwrap());
                })
            });
        }
        // The f32 spectral operator (the flow refinement's preconditioner), inverse-Laplacian symbol.
        let mut spectral = NeumannSpectral32::new(H, W).unwrap();
        let (eu, ev) = spectral.eigenvalues();
        let symbol: Vec<f32> = (0..W * H)
            .map(|i| {
                let (ku, kv) = (i / H, i % H);
                if i == 0 {
                    0.0
                } else {
                    (1.0 / (eu[ku] + ev[kv])) as f32
                }
            })
            .collect();
        let rhs32: Vec<f32> = rhs.iter().map(|&x| x as f32).collect();
        let mut f32buf = rhs32.clone();
        c.bench_function(&format!("poisson_spectral32_neumann_640x480_{tag}"), |b| {
            b.iter(|| {
                f32buf.copy_from_slice(&rhs32);
                pool.install(|| spectral.apply_symbol(black_box(&mut f32buf), &symbol));
            })
        });
        let params = PoissonParams::default();
        c.bench_function(&format!("poisson_line_integral_640x480_{tag}"), |b| {
            b.iter(|| pool.install(|| line_integral(black_box(w.view()), C, &params).unwrap()))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
