//! Reconstruction accuracy on exact (analytic) sinograms of the plume phantoms.

use super::phantom::Phantom;
use super::*;

pub(crate) fn geometry(n: usize) -> Geometry {
    let d = 120.0;
    let angles = vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0];
    Geometry::new(angles, n, d / n as f64, n, d / n as f64, d).unwrap()
}

pub(crate) fn rel_l2(a: &Array2<f32>, b: &Array2<f32>) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum();
    let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
    (num / den).sqrt()
}

/// Half-maximum diameter `2·√(N·h²/π)` of the voxels at or above half the peak.
pub(crate) fn half_max_diameter_mm(x: &Array2<f32>, h: f64) -> f64 {
    let peak = x.iter().cloned().fold(0.0f32, |a, b| if b.abs() > a.abs() { b } else { a });
    let count = x.iter().filter(|&&v| v * peak.signum() >= 0.5 * peak.abs()).count();
    2.0 * (count as f64 * h * h / std::f64::consts::PI).sqrt()
}

fn evaluate(n: usize, method: Method, params: &Params) -> Vec<(String, f64, f64)> {
    let g = geometry(n);
    let mut rows = Vec::new();
    for (name, ph) in [("jet", Phantom::jet()), ("pipe", Phantom::pipe()), ("blobs", Phantom::two_blobs())] {
        let truth = ph.sample(&g, 4);
        let sino = ph.sinogram_kg_m2(&g);
        let t0 = std::time::Instant::now();
        let rec = reconstruct(sino.view(), &g, method, params).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        let e = rel_l2(&rec, &truth);
        let d = half_max_diameter_mm(&rec, g.voxel_mm);
        eprintln!("{method} N={n} {name}: rel L2 {e:.4} half-max diameter {d:.3} mm, {:.1} ms", dt * 1e3);
        rows.push((name.to_string(), e, d));
    }
    rows
}

#[test]
#[ignore]
fn explore() {
    let n: usize = std::env::var("N").ok().and_then(|s| s.parse().ok()).unwrap_or(160);
    let mut params = Params::default();
    if let Some(v) = std::env::var("LAMBDA").ok().and_then(|s| s.parse().ok()) {
        params.tv.lambda_rel = v;
    }
    if let Some(v) = std::env::var("GAMMA").ok().and_then(|s| s.parse().ok()) {
        params.tv.tv_scale = v;
    }
    if let Some(v) = std::env::var("ITERS").ok().and_then(|s| s.parse().ok()) {
        params.tv.iterations = v;
    }
    let method: Method = std::env::var("METHOD").unwrap_or("tv".into()).parse().unwrap();
    evaluate(n, method, &params);
    let g = geometry(n);
    let t0 = std::time::Instant::now();
    let proj = Projector::new(&g);
    eprintln!("projector setup {:.2} ms", t0.elapsed().as_secs_f64() * 1e3);
    {
        let sino = Phantom::jet().sinogram_kg_m2(&g);
        let b = sino.mapv(|v| v * 1e3);
        let t0 = std::time::Instant::now();
        let sup =
            regularised::visual_hull(&proj, b.view(), 0.01 * b.iter().cloned().fold(0.0, f32::max) as f64, 1);
        eprintln!("hull {:.2} ms, {} voxels", t0.elapsed().as_secs_f64() * 1e3, sup.len());
        let x = vec![1.0f32; n * n];
        let mut y = vec![0.0f32; g.views() * g.bins];
        let mut xo = vec![0.0f32; n * n];
        let mut sc = vec![0.0; proj.scratch_len()];
        let t0 = std::time::Instant::now();
        for _ in 0..100 {
            proj.forward(&x, &sup, &mut y, &mut sc);
        }
        eprintln!("forward {:.3} ms", t0.elapsed().as_secs_f64() * 10.0);
        let t0 = std::time::Instant::now();
        for _ in 0..100 {
            proj.adjoint(&y, &sup, &mut xo, &mut sc);
        }
        eprintln!("adjoint {:.3} ms", t0.elapsed().as_secs_f64() * 10.0);
    }
    for ph in [Phantom::jet(), Phantom::pipe(), Phantom::two_blobs()] {
        let sino = ph.sinogram_kg_m2(&g);
        let t0 = std::time::Instant::now();
        let (_, rep) = regularised::reconstruct_tv(&proj, sino.view(), &params.tv).unwrap();
        eprintln!("{rep:?} {:.2} ms", t0.elapsed().as_secs_f64() * 1e3);
    }
}
