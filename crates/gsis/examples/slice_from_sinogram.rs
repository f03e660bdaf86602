//! One cross-section from six views: the exact sinogram of a uniform 22 mm pipe outflow off the
//! axis, reconstructed with the default few-view method (TV with the missing wedge filled).
//!
//! The projection of camera θ is `p(t) = ∫ Δρ dl` with `t = −X sin θ + Y cos θ` (docs/dataset.md
//! section 2); for a disc of radius R and density Δρ0 centred at (X0, Y0) it is the chord
//! `2·√(R² − (t − t0)²)` times Δρ0, `t0` the centre's own projection. Run with
//! `cargo run --release --example slice_from_sinogram`.

use gsis::tomo::{reconstruct, Geometry, Method, Params};
use ndarray::Array2;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let angles_deg: Vec<f64> = vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0];
    let (diameter_mm, n) = (120.0, 160);
    let (bins, bin_mm) = (160, 0.75);
    let (radius_mm, centre_mm, delta_rho_kg_m3) = (11.0, [12.0, -8.0], 0.59);

    // ρ* in kg/m²: kg/m³ times the chord in metres.
    let sino = Array2::from_shape_fn((angles_deg.len(), bins), |(k, j)| {
        let th = angles_deg[k].to_radians();
        let t0 = -centre_mm[0] * th.sin() + centre_mm[1] * th.cos();
        let t = (j as f64 - (bins as f64 - 1.0) / 2.0) * bin_mm;
        let half = (radius_mm * radius_mm - (t - t0) * (t - t0)).max(0.0).sqrt();
        (delta_rho_kg_m3 * 2.0 * half * 1e-3) as f32
    });
    let geom = Geometry::new(angles_deg, bins, bin_mm, n, diameter_mm / n as f64, diameter_mm)?;
    let slice = reconstruct(sino.view(), &geom, Method::Tv, &Params::default())?;

    // The contract's diameter: voxels at or above half the peak, 2·√(N·h²/π).
    let h = geom.voxel_mm;
    let peak = slice.iter().cloned().fold(f32::MIN, f32::max) as f64;
    let n_mask = slice.iter().filter(|&&x| x as f64 >= 0.5 * peak).count();
    let diameter = 2.0 * (n_mask as f64 * h * h / std::f64::consts::PI).sqrt();
    // Mean Δρ well inside the pipe (2 mm from its edge).
    let inside: Vec<f64> = slice
        .indexed_iter()
        .filter(|((iy, ix), _)| {
            let (x, y) = (geom.coord_mm(*ix) - centre_mm[0], geom.coord_mm(*iy) - centre_mm[1]);
            (x * x + y * y).sqrt() < radius_mm - 2.0
        })
        .map(|(_, &v)| v as f64)
        .collect();
    let mean = inside.iter().sum::<f64>() / inside.len() as f64;
    println!(
        "pipe: diameter {:.2} mm (true {:.2}), mean Δρ inside {mean:.4} kg/m³ (true {delta_rho_kg_m3})",
        diameter,
        2.0 * radius_mm
    );
    if (diameter - 2.0 * radius_mm).abs() > 0.5 || (mean / delta_rho_kg_m3 - 1.0).abs() > 0.03 {
        return Err("the slice is off its analytic truth (diameter > 0.5 mm or mean Δρ > 3 %)".into());
    }
    Ok(())
}
