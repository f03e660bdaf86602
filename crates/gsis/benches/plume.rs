//! Benchmarks of the back end at the contract's example size (n = 240, h = 0.5 mm, 161 slices
//! from −40 to 40 mm): plume and beam figures, the iso-surface, and the .vti writer.

use criterion::{criterion_group, criterion_main, Criterion};
use gsis::geometry::{Beam, Grid};
use ndarray::Array3;

/// A 22 mm pipe of +0.6 kg/m³ whose radius grows along Z, partial-volume edges, with a small
/// deterministic ripple as noise.
fn volume(g: &Grid) -> Array3<f32> {
    Array3::from_shape_fn((g.nz, g.n, g.n), |(z, y, x)| {
        let r0 = 11.0 + 0.05 * (g.z_mm(z) + 40.0);
        let r = (g.coord_mm(x).powi(2) + g.coord_mm(y).powi(2)).sqrt();
        let edge = ((r0 - r) / g.voxel_mm + 0.5).clamp(0.0, 1.0);
        let ripple = 0.002 * (((x * 7 + y * 13 + z * 3) % 17) as f64 - 8.0) / 8.0;
        if g.in_disc(y, x) {
            (0.6 * edge + ripple) as f32
        } else {
            0.0
        }
    })
}

fn bench(c: &mut Criterion) {
    let g = Grid { voxel_mm: 0.5, n: 240, diameter_mm: 120.0, z0_mm: -40.0, dz_mm: 0.5, nz: 161 };
    let v = volume(&g);
    let beams = vec![
        Beam { name: "res-horizontal".into(), origin_mm: [-500.0, 0.0, 0.0], direction: [1.0, 0.0, 0.0] },
        Beam { name: "oblique".into(), origin_mm: [-500.0, -300.0, -20.0], direction: [5.0, 3.0, 0.4] },
    ];
    let mut group = c.benchmark_group("plume");
    group.sample_size(10);
    group.bench_function("frame_figures 240x240x161 + 2 beams", |b| {
        b.iter(|| gsis::plume::frame_figures(v.view(), &g, &beams, 0.5, 1.1359).unwrap())
    });
    group.bench_function("iso_surface 240x240x161", |b| {
        b.iter(|| gsis::volume::iso_surface(v.view(), &g, 0.3).unwrap())
    });
    let dir = std::env::temp_dir().join(format!("gsis-bench-plume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    group.bench_function("write_vti 240x240x161", |b| {
        b.iter(|| gsis::volume::write_vti(&dir.join("d.vti"), &g, v.view(), 1.1359).unwrap())
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
