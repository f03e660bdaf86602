//! Benchmarks of the forward model: one lab-pipe camera (trace, Newton solve of w, images)
//! and the whole 6-camera lab-pipe simulation with its truth (Sect. 2.8; docs/dataset.md section 3).

use criterion::{criterion_group, criterion_main, Criterion};
use gsis::simulate::{builtin_scene, render::render_camera, simulate};

fn bench(c: &mut Criterion) {
    let scene = builtin_scene("lab-pipe").expect("built-in");
    let mut g = c.benchmark_group("simulate");
    g.sample_size(10);
    g.bench_function("lab-pipe one camera 640x480", |b| b.iter(|| render_camera(&scene, 0)));
    g.bench_function("lab-pipe 6 cameras + truth", |b| b.iter(|| simulate(&scene).expect("simulates")));
    let jet = builtin_scene("lab-co2-100").expect("built-in");
    g.bench_function("lab-co2-100 one camera 640x480", |b| b.iter(|| render_camera(&jet, 0)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
