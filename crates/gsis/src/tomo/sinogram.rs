//! Sinograms per reconstructed Z from the aligned line integrals ρ* of all cameras (docs/dataset.md
//! section 2, "Tomography"), each camera sampled at its own object pixel `s_k`, and the paper's
//! out-of-disc correction (Sect. 2.6.3, Fig. 7).

use ndarray::{Array3, ArrayView2, ArrayViewMut2};

use super::geometry::Geometry;
use crate::geometry::{Camera, Grid};
use crate::tomo::{Error, Result};

/// Detector of the sinograms [`build`] makes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SinogramOptions {
    /// Bin spacing along `t`, mm (default: the grid's voxel size `h`).
    pub pixel_mm: Option<f64>,
    /// Bins per view (default: enough to cover the disc, `ceil(D/Δt) + 2`).
    pub bins: Option<usize>,
}

/// Bilinear sample of `img[v, u]`; `None` when more than half a pixel outside the image.
fn bilinear(img: &ArrayView2<f32>, u: f64, v: f64) -> Option<f64> {
    let (h, w) = img.dim();
    if u < -0.5 || v < -0.5 || u > w as f64 - 0.5 || v > h as f64 - 0.5 {
        return None;
    }
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (u0, v0) = (u.floor() as usize, v.floor() as usize);
    let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
    let (a, b) = (u - u0 as f64, v - v0 as f64);
    let top = img[[v0, u0]] as f64 * (1.0 - a) + img[[v0, u1]] as f64 * a;
    let bot = img[[v1, u0]] as f64 * (1.0 - a) + img[[v1, u1]] as f64 * a;
    Some(top * (1.0 - b) + bot * b)
}

/// Sinograms `(nz, cameras, bins)` of ρ* (kg/m²) and their bin spacing (mm).
///
/// Slice `iz` at `Z = grid.z_mm(iz)` takes camera `k`'s data at `u = u_c + Z/s_k`,
/// `v = v_c + t/s_k` (linear interpolation), `s_k = camera.object_pixel_mm()`,
/// `(u_c, v_c) = camera.principal_point(W, H)`: cameras at different distances see a given Z at
/// different columns. Rays that leave a camera's image (the disc wider than its view) read 0,
/// the Poisson stage's boundary value; a slice outside some camera's columns is an error.
pub fn build(
    line_integrals: &[ArrayView2<f32>],
    cameras: &[Camera],
    grid: &Grid,
    opts: &SinogramOptions,
) -> Result<(Array3<f32>, f64)> {
    if line_integrals.len() != cameras.len() {
        return Err(Error::Shape {
            what: "tomo::sinogram::build: line integrals per camera".into(),
            expected: vec![cameras.len()],
            found: vec![line_integrals.len()],
        });
    }
    if cameras.is_empty() {
        return Err(Error::param("cameras", "no camera to build a sinogram from"));
    }
    let dt = opts.pixel_mm.unwrap_or(grid.voxel_mm);
    if !(dt > 0.0) || !dt.is_finite() {
        return Err(Error::param("pixel_mm", format!("bin spacing {dt} must be positive")));
    }
    let bins = opts.bins.unwrap_or((grid.diameter_mm / dt).ceil() as usize + 2);
    let mut out = Array3::<f32>::zeros((grid.nz, cameras.len(), bins));
    for (k, (img, cam)) in line_integrals.iter().zip(cameras).enumerate() {
        let (h, w) = img.dim();
        if h < 2 || w < 1 {
            return Err(Error::Shape {
                what: format!("line integral of camera {}", cam.name),
                expected: vec![2, 1],
                found: vec![h, w],
            });
        }
        let s = cam.object_pixel_mm();
        if !(s > 0.0) || !s.is_finite() {
            return Err(Error::param(format!("camera {}: object_pixel_mm", cam.name), format!("{s}")));
        }
        let [uc, vc] = cam.principal_point(w, h);
        for iz in 0..grid.nz {
            let z = grid.z_mm(iz);
            let u = uc + z / s;
            if u < -0.5 || u > w as f64 - 0.5 {
                return Err(Error::param(
                    "z_range_mm",
                    format!(
                        "slice Z = {z:.3} mm lies at column {u:.1} of camera {}, outside its {w} columns",
                        cam.name
                    ),
                ));
            }
            for j in 0..bins {
                let t = (j as f64 - (bins as f64 - 1.0) / 2.0) * dt;
                let v = vc + t / s;
                out[[iz, k, j]] = bilinear(img, u, v).unwrap_or(0.0) as f32;
            }
        }
    }
    Ok((out, dt))
}

/// The slice geometry of the sinograms [`build`] returns for `cameras` on `grid`.
pub fn geometry(cameras: &[Camera], grid: &Grid, bins: usize, pixel_mm: f64) -> Result<Geometry> {
    Geometry::from_grid(cameras.iter().map(|c| c.angle_deg).collect(), bins, pixel_mm, grid)
}

/// Chord of the square `|X|, |Y| ≤ a` along the ray of angle `theta_deg` at `t_mm`, mm.
fn square_chord_mm(theta_deg: f64, t_mm: f64, a: f64) -> f64 {
    // Ray points: P(l) = t·e_t + l·d, e_t = (−sin, cos), d = −(cos, sin).
    let (s, c) = theta_deg.to_radians().sin_cos();
    let (px, py) = (-t_mm * s, t_mm * c);
    let (dx, dy) = (-c, -s);
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (p, d) in [(px, dx), (py, dy)] {
        if d.abs() < 1e-12 {
            if p.abs() > a {
                return 0.0;
            }
        } else {
            let (l0, l1) = ((-a - p) / d, (a - p) / d);
            lo = lo.max(l0.min(l1));
            hi = hi.min(l0.max(l1));
        }
    }
    (hi - lo).max(0.0)
}

/// The paper's out-of-disc correction (Sect. 2.6.3, Fig. 7): the reconstruction assumes a
/// disc, but the rays also cross the corners of the square field `|X|, |Y| ≤ field_mm/2`
/// around it. With the density there taken as a uniform `outside_kg_m3` (the boundary
/// condition), its projection `Δρ_out·(L_square − L_disc)·1e-3` (kg/m²) is subtracted from
/// `sino` (ρ*, kg/m², `(views, bins)` of `geom`) in place.
pub fn out_of_disc_correction(sino: ArrayViewMut2<f32>, geom: &Geometry, field_mm: f64, outside_kg_m3: f64) {
    let mut sino = sino;
    let r = 0.5 * geom.diameter_mm;
    for (k, mut row) in sino.outer_iter_mut().enumerate() {
        for (j, p) in row.iter_mut().enumerate() {
            let t = geom.bin_t_mm(j);
            let disc = if t.abs() < r { 2.0 * (r * r - t * t).sqrt() } else { 0.0 };
            let sq = square_chord_mm(geom.angles_deg[k], t, 0.5 * field_mm);
            *p -= (1e-3 * outside_kg_m3 * (sq - disc).max(0.0)) as f32;
        }
    }
}

/// Estimates the uniform outside density of [`out_of_disc_correction`] (kg/m³) by least
/// squares from the bins whose rays miss the disc but cross the square field (those see
/// nothing else); 0 when no bin does.
pub fn outside_density_kg_m3(sino: ArrayView2<f32>, geom: &Geometry, field_mm: f64) -> f64 {
    let r = 0.5 * geom.diameter_mm;
    let (mut num, mut den) = (0.0, 0.0);
    for (k, row) in sino.outer_iter().enumerate() {
        for (j, &p) in row.iter().enumerate() {
            let t = geom.bin_t_mm(j);
            if t.abs() >= r {
                let l_m = 1e-3 * square_chord_mm(geom.angles_deg[k], t, 0.5 * field_mm);
                num += p as f64 * l_m;
                den += l_m * l_m;
            }
        }
    }
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}
