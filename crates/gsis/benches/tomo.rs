//! Benchmarks of the tomography stage (issue 5): the projector pair, one slice per method at
//! N = 320 (six views over 40–140°, exact sinograms of the plume phantoms), and the volume of
//! 240² × 640 slices on `RAYON_NUM_THREADS` threads.
//!
//! `cargo bench -p gsis --bench tomo`; accuracy figures come with `bench/tomo/run.sh`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use gsis::simulate::slice_phantom::Phantom;
use gsis::tomo::{self, Geometry, Method, Params, Projector};
use ndarray::{Array3, Axis};

fn geometry(n: usize) -> Geometry {
    let d = 120.0;
    Geometry::new(vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0], n, d / n as f64, n, d / n as f64, d).unwrap()
}

fn projector(c: &mut Criterion) {
    let g = geometry(320);
    let p = Projector::new(&g);
    let x = Phantom::jet().sample(&g, 1);
    let sino = p.project(x.view());
    c.bench_function("tomo/forward/N320/disc", |b| b.iter(|| p.project(x.view())));
    c.bench_function("tomo/adjoint/N320/disc", |b| b.iter(|| p.back_project(sino.view())));
}

fn slices(c: &mut Criterion) {
    let mut group = c.benchmark_group("tomo/slice/N320");
    group.sample_size(20);
    let g = geometry(320);
    let proj = Projector::new(&g);
    let params = Params::default();
    for (name, ph) in [("jet", Phantom::jet()), ("pipe", Phantom::pipe()), ("blobs", Phantom::two_blobs())] {
        let sino = ph.sinogram_kg_m2(&g);
        for method in [Method::Tv, Method::Sart] {
            group.bench_with_input(BenchmarkId::new(method.to_string(), name), &sino, |b, s| {
                b.iter(|| tomo::reconstruct_with(&proj, s.view(), method, &params).unwrap())
            });
        }
    }
    group.sample_size(10);
    let sino = Phantom::pipe().sinogram_kg_m2(&g);
    group.bench_function("paper/pipe", |b| {
        b.iter(|| tomo::reconstruct(sino.view(), &g, Method::Paper, &params).unwrap())
    });
    group.finish();
}

fn batch(c: &mut Criterion) {
    // The 240² × 640-slice volume of a jet whose strength and position drift along Z,
    // on RAYON_NUM_THREADS threads (also `examples/tomo_speed.rs volume`).
    let g = geometry(240);
    let nz = 640;
    let mut stack = Array3::<f32>::zeros((nz, g.views(), g.bins));
    for (iz, mut s) in stack.axis_iter_mut(Axis(0)).enumerate() {
        let z = iz as f64 / nz as f64;
        let ph = Phantom {
            blobs: vec![gsis::simulate::slice_phantom::Blob::Gaussian {
                x_mm: -8.0 + 6.0 * z,
                y_mm: 6.0 - 4.0 * z,
                sigma_mm: 6.0 + 4.0 * z,
                amp_kg_m3: 0.6 - 0.3 * z,
            }],
        };
        s.assign(&ph.sinogram_kg_m2(&g));
    }
    let mut group = c.benchmark_group("tomo/batch");
    group.sample_size(10);
    group.bench_function("tv/N240x640", |b| {
        b.iter(|| tomo::reconstruct_batch(stack.view(), &g, Method::Tv, &Params::default()).unwrap())
    });
    group.finish();
}

criterion_group!(benches, projector, slices, batch);
criterion_main!(benches);
