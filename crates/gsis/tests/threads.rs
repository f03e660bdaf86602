//! The same input gives the same bits whatever the number of threads: a campaign processed
//! as Slurm tasks of one CPU must give the table that a two-core workstation gives.

use gsis::tomo::{self, Geometry, Method, Params};
use ndarray::Array3;

/// Exact projections of an off-centre disc of Δρ = 0.5 kg/m³ whose radius grows along Z.
fn disc_stack(geom: &Geometry, nz: usize) -> Array3<f32> {
    let mut s = Array3::<f32>::zeros((nz, geom.views(), geom.bins));
    for iz in 0..nz {
        let r = 8.0 + 0.2 * iz as f64;
        let (x0, y0) = (3.0, -2.0);
        for (k, a) in geom.angles_deg.iter().enumerate() {
            let th = a.to_radians();
            let t0 = -x0 * th.sin() + y0 * th.cos();
            for j in 0..geom.bins {
                let t = (j as f64 - (geom.bins as f64 - 1.0) / 2.0) * geom.pixel_mm - t0;
                let chord_mm = if t.abs() < r { 2.0 * (r * r - t * t).sqrt() } else { 0.0 };
                s[[iz, k, j]] = (0.5 * chord_mm * 1e-3) as f32;
            }
        }
    }
    s
}

#[test]
fn a_tv_volume_is_the_same_bits_on_one_two_and_five_threads() {
    let angles = vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0];
    let (bins, pixel_mm) = (96, 0.6);
    let d = bins as f64 * pixel_mm;
    let n = 80;
    let geom = Geometry::new(angles, bins, pixel_mm, n, d / n as f64, d).unwrap();
    let sinos = disc_stack(&geom, 21);
    let on =
        |threads: usize| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| {
                tomo::reconstruct_batch(sinos.view(), &geom, Method::Tv, &Params::default()).unwrap()
            })
        };
    let one = on(1);
    assert!(one.iter().any(|&x| x > 0.25), "the disc is reconstructed");
    for threads in [2, 5] {
        let other = on(threads);
        let same = one.iter().zip(other.iter()).all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{threads} threads give other bits than one");
    }
}
