//! Checks of the ray-driven projector against what it does not compute: the adjoint identity
//! with random data, and closed-form line integrals of Gaussian phantoms sampled on the grid
//! along road-rig pinhole rays.

use super::*;
use crate::geometry::pinhole::PinholeCamera;
use crate::io::rig::parse_rig;
use crate::simulate::rng::Rng;
use std::f64::consts::PI;
use std::path::Path;

fn grid(n: usize, voxel_mm: f64, nz: usize, dz_mm: f64) -> Grid {
    Grid { voxel_mm, n, diameter_mm: n as f64 * voxel_mm, z0_mm: -0.5 * (nz as f64 - 1.0) * dz_mm, dz_mm, nz }
}

/// Pinhole cameras of a road rig (3 m to the axis, boards 2 m beyond), images of w × h.
fn cameras(angles: &[f64], w: usize, h: usize) -> Vec<PinholeCamera> {
    let mut text = String::from("[rig]\nmodel = \"pinhole\"\n");
    for (k, a) in angles.iter().enumerate() {
        text += &format!(
            "[[camera]]\nname = \"c{k}\"\nangle_deg = {a}\nfocal_length_mm = 16.0\npixel_pitch_um = 9.82\n\
             distance_to_axis_mm = 3000.0\naxis_to_background_mm = 2000.0\n"
        );
    }
    let rig = parse_rig(&text, Path::new("rig.toml")).unwrap().rig;
    rig.cameras.iter().map(|c| PinholeCamera::new(c, w, h).unwrap()).collect()
}

/// Every `every`-th pixel's ray of each camera, over columns `cols` and all rows.
fn views(cams: &[PinholeCamera], cols: Range<usize>, h: usize, every: usize) -> Vec<Vec<Ray>> {
    cams.iter()
        .map(|c| {
            let mut rays = Vec::new();
            for v in (0..h).step_by(every) {
                for u in cols.clone().step_by(every) {
                    let r = c.ray(u as f64, v as f64);
                    rays.push(Ray { origin_mm: r.origin_mm, direction: r.direction });
                }
            }
            rays
        })
        .collect()
}

#[test]
fn adjoint_matches_forward_to_rounding() {
    let g = grid(60, 4.0, 7, 6.0);
    let cams = cameras(&[20.0, 55.0, 90.0, 125.0, 160.0], 640, 480);
    let p = RayProjector::new(&g, &views(&cams, 300..340, 480, 3)).unwrap();
    assert!(adjoint_gap(&p, 11) < 1e-10);
    let mut rng = Rng::new(12);
    let y: Vec<f64> = (0..p.rays()).map(|_| rng.normal()).collect();
    let mut aty = vec![0.0; p.voxels()];
    p.adjoint(&y, &mut aty);
    // Each view's adjoint alone sums to the whole.
    let mut sum = vec![0.0; p.voxels()];
    let mut one = vec![0.0; p.voxels()];
    for k in 0..p.views() {
        p.adjoint_view(k, &y[p.view_rays(k)], &mut one);
        sum.iter_mut().zip(&one).for_each(|(s, o)| *s += o);
    }
    let diff = sum.iter().zip(&aty).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(diff < 1e-12 * aty.iter().map(|a| a.abs()).fold(0.0, f64::max), "{diff}");
}

#[test]
fn gaussian_blob_line_integrals_along_pinhole_rays() {
    // An isotropic blob (σ 20 mm) off the axis, sampled at the voxel centres of a 2 mm grid:
    // along any line at distance b from its centre, ∫ = A·√(2π)·σ·exp(−b²/2σ²).
    let (amp, sigma, c) = (-0.25, 20.0, [45.0, -30.0, 6.0]);
    let g = grid(120, 2.0, 61, 2.0);
    let mut x = vec![0.0; g.nz * g.n * g.n];
    for iz in 0..g.nz {
        for iy in 0..g.n {
            for ix in 0..g.n {
                let d2 = (g.coord_mm(ix) - c[0]).powi(2)
                    + (g.coord_mm(iy) - c[1]).powi(2)
                    + (g.z_mm(iz) - c[2]).powi(2);
                x[(iz * g.n + iy) * g.n + ix] = amp * (-d2 / (2.0 * sigma * sigma)).exp();
            }
        }
    }
    let cams = cameras(&[20.0, 90.0, 160.0], 640, 480);
    let rays = views(&cams, 305..335, 480, 5);
    let p = RayProjector::new(&g, &rays).unwrap();
    let mut got = vec![0.0; p.rays()];
    p.forward(&x, &mut got);
    let peak = amp.abs() * (2.0 * PI).sqrt() * sigma;
    let mut worst = 0.0f64;
    let mut seen = 0;
    for (r, got) in rays.iter().flatten().zip(&got) {
        let a = r.direction;
        let oc = [c[0] - r.origin_mm[0], c[1] - r.origin_mm[1], c[2] - r.origin_mm[2]];
        let l = oc[0] * a[0] + oc[1] * a[1] + oc[2] * a[2];
        let b2 = (0..3).map(|i| (oc[i] - l * a[i]).powi(2)).sum::<f64>();
        let want = amp * (2.0 * PI).sqrt() * sigma * (-b2 / (2.0 * sigma * sigma)).exp();
        if want.abs() > 0.05 * peak {
            seen += 1;
        }
        worst = worst.max((got - want).abs() / peak);
    }
    assert!(seen > 50, "{seen} rays through the blob");
    // Linear interpolation errs by at most h²/8·|f''| per axis; along the ray the part of f''
    // in its own direction integrates to zero, leaving the two across it, each at most
    // (h/σ)²/8 of the peak line integral.
    let bound = 2.0 * (g.voxel_mm / sigma).powi(2) / 8.0;
    assert!(worst < bound, "worst error {worst} of the peak (bound {bound})");
}

#[test]
fn z_uniform_plume_seen_by_slanted_rays_and_a_ray_through_the_axis() {
    // A Gaussian column constant in Z: a ray of unit direction a, passing at XY distance b
    // from its centre, integrates A·√(2π)·σ·exp(−b²/2σ²)/|a_xy|, also where the ray leaves
    // the volume's Z range (the end slices stand for what lies beyond).
    let (amp, sigma, c) = (0.4, 30.0, [-40.0, 25.0]);
    let g = grid(150, 2.0, 3, 20.0);
    let mut x = vec![0.0; g.nz * g.n * g.n];
    for iz in 0..g.nz {
        for iy in 0..g.n {
            for ix in 0..g.n {
                let d2 = (g.coord_mm(ix) - c[0]).powi(2) + (g.coord_mm(iy) - c[1]).powi(2);
                x[(iz * g.n + iy) * g.n + ix] = amp * (-d2 / (2.0 * sigma * sigma)).exp();
            }
        }
    }
    let slopes = [0.0, 0.05, -0.2, 0.6];
    let mut rays = Vec::new();
    for &s in &slopes {
        for b in [-80.0, -30.0, 0.0, 17.0, 55.0] {
            // Along (cos φ, sin φ) at XY distance b from the centre, rising s per mm of XY.
            let phi = 0.7f64;
            let (sn, cs) = phi.sin_cos();
            rays.push(Ray {
                origin_mm: [c[0] - 1000.0 * cs - b * sn, c[1] - 1000.0 * sn + b * cs, 3.0],
                direction: [cs, sn, s],
            });
        }
    }
    // The principal ray of a camera at 35°: through the axis, perpendicular to it.
    let cam = cameras(&[35.0], 640, 480)[0];
    let pr = cam.ray(319.5, 239.5);
    rays.push(Ray { origin_mm: pr.origin_mm, direction: pr.direction });
    let p = RayProjector::new(&g, &[rays.clone()]).unwrap();
    let mut got = vec![0.0; p.rays()];
    p.forward(&x, &mut got);
    let peak = amp * (2.0 * PI).sqrt() * sigma;
    for (r, got) in rays.iter().zip(&got) {
        let a = r.direction;
        let la = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let axy = (a[0] * a[0] + a[1] * a[1]).sqrt();
        // XY distance from the column's centre to the ray's XY line.
        let (ox, oy) = (r.origin_mm[0] - c[0], r.origin_mm[1] - c[1]);
        let b = (ox * a[1] - oy * a[0]).abs() / axy;
        let want = amp * (2.0 * PI).sqrt() * sigma * (-b * b / (2.0 * sigma * sigma)).exp() * la / axy;
        assert!((got - want).abs() < 1e-3 * peak, "ray {r:?}: {got} vs {want}");
    }
}

/// Adjoint identity `⟨A x, y⟩ = ⟨x, Aᵀ y⟩` of `p` with random data, relative to `‖A x‖‖y‖`.
fn adjoint_gap(p: &dyn RayOperator, seed: u64) -> f64 {
    let mut rng = Rng::new(seed);
    let x: Vec<f64> = (0..p.voxels()).map(|_| rng.normal()).collect();
    let y: Vec<f64> = (0..p.rays()).map(|_| rng.normal()).collect();
    let mut ax = vec![0.0; p.rays()];
    p.forward(&x, &mut ax);
    let mut aty = vec![0.0; p.voxels()];
    p.adjoint(&y, &mut aty);
    let lhs: f64 = ax.iter().zip(&y).map(|(a, b)| a * b).sum();
    let rhs: f64 = x.iter().zip(&aty).map(|(a, b)| a * b).sum();
    let scale = ax.iter().map(|a| a * a).sum::<f64>().sqrt() * y.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert!(scale > 0.0 && lhs.abs() > 1e-3 * scale, "the test must exercise the operator");
    (lhs - rhs).abs() / scale
}

#[test]
fn stored_matrix_is_the_plain_projector_to_single_precision_weights() {
    // Every entry of the stored matrix is the plain projector's weights of that voxel summed
    // and rounded to f32 (relative error ≤ 2⁻²⁴), so per ray |A_s x − A x| ≤ 2⁻²⁴·(A|x|) and
    // per voxel |A_sᵀ y − Aᵀ y| ≤ 2⁻²⁴·(Aᵀ|y|), up to f64 rounding: the bound uses the plain
    // projector alone (its weights are positive).
    let g = grid(60, 4.0, 7, 6.0);
    let cams = cameras(&[20.0, 55.0, 90.0, 125.0, 160.0], 640, 480);
    let p = RayProjector::new(&g, &views(&cams, 300..340, 480, 3)).unwrap();
    let m = SparseRays::new(&p).unwrap();
    assert_eq!((m.rays(), m.voxels(), m.views()), (p.rays(), p.voxels(), p.views()));
    for k in 0..p.views() {
        assert_eq!(m.view_rays(k), p.view_rays(k));
    }
    let mut rng = Rng::new(5);
    let x: Vec<f64> = (0..p.voxels()).map(|_| rng.normal()).collect();
    let y: Vec<f64> = (0..p.rays()).map(|_| rng.normal()).collect();
    let abs = |v: &[f64]| v.iter().map(|a| a.abs()).collect::<Vec<f64>>();
    let (mut ax, mut ax_s, mut bound) = (vec![0.0; p.rays()], vec![0.0; p.rays()], vec![0.0; p.rays()]);
    p.forward(&x, &mut ax);
    m.forward(&x, &mut ax_s);
    p.forward(&abs(&x), &mut bound);
    let tol = 2f64.powi(-24) * (1.0 + 1e-6);
    let mut reached = 0;
    for i in 0..p.rays() {
        assert!((ax_s[i] - ax[i]).abs() <= tol * bound[i] + 1e-12, "ray {i}: {} vs {}", ax_s[i], ax[i]);
        reached += (bound[i] > 0.0) as usize;
    }
    assert!(reached > p.rays() / 4, "{reached} of {} rays cross the volume", p.rays());
    let (mut aty, mut aty_s, mut bound) =
        (vec![0.0; p.voxels()], vec![0.0; p.voxels()], vec![0.0; p.voxels()]);
    p.adjoint(&y, &mut aty);
    m.adjoint(&y, &mut aty_s);
    p.adjoint(&abs(&y), &mut bound);
    for q in 0..p.voxels() {
        assert!((aty_s[q] - aty[q]).abs() <= tol * bound[q] + 1e-12, "voxel {q}: {} vs {}", aty_s[q], aty[q]);
    }
    // One view's back projection alone, as SART uses it.
    let (mut one, mut one_s) = (vec![0.0; p.voxels()], vec![1.0; p.voxels()]);
    let k = 3;
    p.adjoint_view(k, &y[p.view_rays(k)], &mut one);
    m.adjoint_view(k, &y[p.view_rays(k)], &mut one_s);
    p.adjoint_view(k, &abs(&y[p.view_rays(k)]), &mut bound);
    for q in 0..p.voxels() {
        assert!((one_s[q] - one[q]).abs() <= tol * bound[q] + 1e-12, "view {k}, voxel {q}");
    }
    assert!(adjoint_gap(&m, 17) < 1e-10);
}

/// Exact line integral (kg/m²) along `r` of a Z-uniform Gaussian column of Δρ `amp` (kg/m³),
/// σ mm, centred at `c` in XY: `A·√(2π)·σ·exp(−b²/2σ²)/|a_xy|` (unit `a`).
fn column_integral_kg_m2(r: &crate::geometry::pinhole::PixelRay, amp: f64, sigma: f64, c: [f64; 2]) -> f64 {
    let a = r.direction;
    let axy = a[0].hypot(a[1]);
    let (ox, oy) = (r.origin_mm[0] - c[0], r.origin_mm[1] - c[1]);
    let bb = (ox * a[1] - oy * a[0]).abs() / axy;
    amp * (2.0 * PI).sqrt() * sigma * (-bb * bb / (2.0 * sigma * sigma)).exp() / axy * 1e-3
}

/// SART on the rays of 8 road cameras (columns in runs of `bin`, each run's data the mean of
/// its pixels' exact line integrals) of a hot column (σ 45 mm) 72 mm off the axis: each
/// slice of the reconstruction holds the column's mass per length `A·2πσ²` (every view's
/// projection integrates to it) centred where the column stands.
fn sart_recovers_an_off_axis_column(bin: usize, stored: bool) {
    let (amp, sigma, c) = (-0.35, 45.0, [60.0, -40.0]);
    let g = grid(100, 4.8, 3, 20.0);
    let angles: Vec<f64> = (0..8).map(|k| 20.0 + 20.0 * k as f64).collect();
    let cams = cameras(&angles, 640, 480);
    let mut views = Vec::new();
    let mut b = Vec::new();
    for cam in &cams {
        let s = cam.pixel_at_depth_mm(3000.0);
        let (pixels, rays) = camera_rays(cam, s, &g, 640, 480, bin);
        for px in &pixels {
            let sum: f64 =
                px.u.clone()
                    .map(|u| column_integral_kg_m2(&cam.ray(u as f64, px.v as f64), amp, sigma, c))
                    .sum();
            b.push(sum / px.u.len() as f64);
        }
        views.push(rays);
    }
    let p = RayProjector::new(&g, &views).unwrap();
    let params = crate::tomo::SartParams { iterations: 20, ..Default::default() };
    let x = if stored { sart(&SparseRays::new(&p).unwrap(), &b, &params) } else { sart(&p, &b, &params) }
        .unwrap();
    assert!(x.iter().all(|&v| v <= 0.0), "sign bound of lighter-than-ambient data");
    let area = g.voxel_mm * g.voxel_mm;
    let want = amp * 2.0 * PI * sigma * sigma;
    for iz in 0..g.nz {
        let sl = &x[iz * g.n * g.n..(iz + 1) * g.n * g.n];
        let mass: f64 = sl.iter().sum::<f64>() * area;
        let (mut cx, mut cy) = (0.0, 0.0);
        for (q, v) in sl.iter().enumerate() {
            cx += v * area * g.coord_mm(q % g.n);
            cy += v * area * g.coord_mm(q / g.n);
        }
        let (cx, cy) = (cx / mass, cy / mass);
        assert!((mass / want - 1.0).abs() < 0.01, "slice {iz}: mass {mass} vs {want}");
        assert!((cx - c[0]).hypot(cy - c[1]) < 2.0, "slice {iz}: centre ({cx}, {cy})");
    }
}

#[test]
fn sart_on_road_rig_rays_recovers_an_off_axis_column() {
    sart_recovers_an_off_axis_column(1, false);
}

#[test]
fn sart_on_the_stored_matrix_of_binned_columns_recovers_an_off_axis_column() {
    // Slices 20 mm apart, 1.8 mm pixels at the axis: runs of 10 columns per ray.
    let s = cameras(&[20.0], 640, 480)[0].pixel_at_depth_mm(3000.0);
    let bin = column_bin(&grid(100, 4.8, 3, 20.0), s);
    assert!(bin >= 10, "{bin} columns per ray at {s} mm per pixel");
    sart_recovers_an_off_axis_column(bin, true);
}

#[test]
fn depth_moments_place_a_blob_where_it_stands_along_the_ray() {
    // A blob symmetric about its centre: along any ray through it, the |x|-weighted mean
    // distance from the pupil is the distance to the ray's point nearest the centre.
    let (sigma, c) = (15.0, [50.0, -35.0, 4.0]);
    let g = grid(100, 2.0, 21, 2.0);
    let mut x = vec![0.0; g.nz * g.n * g.n];
    for iz in 0..g.nz {
        for iy in 0..g.n {
            for ix in 0..g.n {
                let d2 = (g.coord_mm(ix) - c[0]).powi(2)
                    + (g.coord_mm(iy) - c[1]).powi(2)
                    + (g.z_mm(iz) - c[2]).powi(2);
                x[(iz * g.n + iy) * g.n + ix] = -0.3 * (-d2 / (2.0 * sigma * sigma)).exp();
            }
        }
    }
    let cams = cameras(&[30.0, 120.0], 640, 480);
    let rays = views(&cams, 310..330, 480, 7);
    let p = RayProjector::new(&g, &rays).unwrap();
    let m = p.depth_moments(&x);
    let mut seen = 0;
    for (r, &(m0, m1)) in rays.iter().flatten().zip(&m) {
        let a = r.direction;
        let oc = [c[0] - r.origin_mm[0], c[1] - r.origin_mm[1], c[2] - r.origin_mm[2]];
        let l = oc[0] * a[0] + oc[1] * a[1] + oc[2] * a[2];
        let b2 = (0..3).map(|i| (oc[i] - l * a[i]).powi(2)).sum::<f64>();
        if b2 < (sigma * sigma) {
            seen += 1;
            // Within a tenth of a voxel: the sampled |x| is symmetric about the centre up to
            // interpolation.
            assert!((m1 / m0 - l).abs() < 0.2, "mean depth {} vs {l}", m1 / m0);
        }
    }
    assert!(seen > 5, "{seen}");
}
