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

fn mean_error_and_pipe_diameter(n: usize, method: Method) -> (f64, f64) {
    let rows = evaluate(n, method, &Params::default());
    let mean = rows.iter().map(|r| r.1).sum::<f64>() / rows.len() as f64;
    let pipe = rows.iter().find(|r| r.0 == "pipe").unwrap().2;
    (mean, pipe)
}

#[test]
fn default_method_meets_error_bound_on_exact_sinograms() {
    // Issue 5, must-show 2: six views over 40–140°, exact line integrals of a Gaussian jet,
    // an off-centre 22 mm pipe and two blobs; mean relative L2 ≤ 0.15 and the pipe's
    // half-maximum diameter within 0.2 mm, at N = 160, 320, 640.
    for n in [160, 320, 640] {
        let (mean, pipe) = mean_error_and_pipe_diameter(n, Method::default());
        assert!(mean <= 0.15, "N={n}: mean relative L2 {mean}");
        assert!((pipe - 22.0).abs() <= 0.2, "N={n}: pipe half-max diameter {pipe}");
    }
}

#[test]
fn paper_mode_reproduces_its_large_error() {
    // The paper's scheme (180 interpolated angles, one SART sweep, Gaussian filter) is far
    // worse on the same data: the issue measured 0.38–0.41.
    let (mean, _) = mean_error_and_pipe_diameter(160, Method::Paper);
    assert!((0.25..0.5).contains(&mean), "paper mean relative L2 {mean}");
}

#[test]
fn hot_plume_gets_negative_density() {
    // A plume lighter than ambient: the sign is read from the data and bounds flip.
    let g = geometry(160);
    let ph = Phantom::pipe().scaled(-1.0);
    let rec = reconstruct(ph.sinogram_kg_m2(&g).view(), &g, Method::Tv, &Params::default()).unwrap();
    assert!(rec.iter().all(|&v| v <= 0.0));
    let e = rel_l2(&rec, &ph.sample(&g, 4));
    assert!(e < 0.15, "{e}");
    assert!((half_max_diameter_mm(&rec, g.voxel_mm) - 22.0).abs() <= 0.2);
}

fn many_views(n: usize, views: usize) -> Geometry {
    let angles = (0..views).map(|i| i as f64 * 180.0 / views as f64).collect();
    Geometry::new(angles, n, 120.0 / n as f64, n, 120.0 / n as f64, 120.0).unwrap()
}

#[test]
fn fbp_and_sart_recover_a_jet_from_many_views() {
    // With 180 views over 180° both classical methods work (checks their scaling and signs).
    let g = many_views(96, 180);
    let ph = Phantom::jet();
    let sino = ph.sinogram_kg_m2(&g);
    let truth = ph.sample(&g, 4);
    let f = reconstruct(sino.view(), &g, Method::Fbp, &Params::default()).unwrap();
    let ef = rel_l2(&f, &truth);
    let mut p = Params::default();
    p.sart.iterations = 3;
    let s = reconstruct(sino.view(), &g, Method::Sart, &p).unwrap();
    let es = rel_l2(&s, &truth);
    assert!(ef < 0.05, "fbp {ef}");
    assert!(es < 0.05, "sart {es}");
}

#[test]
fn sart_beats_nothing_on_six_views_and_respects_bounds() {
    let g = geometry(96);
    let ph = Phantom::two_blobs();
    let mut p = Params::default();
    p.sart.bounds = Bounds::Range(0.0, 0.4);
    let x = reconstruct(ph.sinogram_kg_m2(&g).view(), &g, Method::Sart, &p).unwrap();
    assert!(x.iter().all(|&v| (0.0..=0.4).contains(&v)));
    assert!(rel_l2(&x, &ph.sample(&g, 4)) < 0.6);
}

#[test]
fn batch_matches_single_slices() {
    // Without warm starts a batch is exactly its slices; with them (the default) each slice
    // still meets the error bound of a cold start.
    let g = geometry(96);
    let phs: Vec<Phantom> = (0..6)
        .map(|i| Phantom {
            blobs: vec![super::phantom::Blob::Gaussian {
                x_mm: -8.0 + i as f64,
                y_mm: 6.0,
                sigma_mm: 8.0 + 0.2 * i as f64,
                amp_kg_m3: 0.6,
            }],
        })
        .collect();
    let sinos: Vec<Array2<f32>> = phs.iter().map(|p| p.sinogram_kg_m2(&g)).collect();
    let stack = ndarray::stack(Axis(0), &sinos.iter().map(|s| s.view()).collect::<Vec<_>>()).unwrap();
    let mut cold = Params::default();
    cold.tv.warm_start_batch = false;
    let vol = reconstruct_batch(stack.view(), &g, Method::Tv, &cold).unwrap();
    let warm = reconstruct_batch(stack.view(), &g, Method::Tv, &Params::default()).unwrap();
    for (iz, s) in sinos.iter().enumerate() {
        let one = reconstruct(s.view(), &g, Method::Tv, &cold).unwrap();
        assert_eq!(vol.index_axis(Axis(0), iz), one);
        let truth = phs[iz].sample(&g, 4);
        let (e_cold, e_warm) =
            (rel_l2(&one, &truth), rel_l2(&warm.index_axis(Axis(0), iz).to_owned(), &truth));
        assert!(e_warm < 0.15 && e_warm < e_cold + 0.03, "slice {iz}: warm {e_warm} cold {e_cold}");
    }
}

#[test]
fn lockstep_lanes_give_the_bits_of_one_slice_after_another() {
    // Runs of unequal length, dense and light plumes that drift, grow and vanish, an empty
    // slice, a plume at the grid's first column, noise (so the cold starts' λ differs from run
    // to run) and, in the second set of parameters (no filled views), lanes that stop early at
    // different iterations: the lockstep batch must give
    // every slice exactly what the slice-by-slice batch gives it.
    let g = geometry(64);
    let nz = 23;
    let mut stack = ndarray::Array3::<f32>::zeros((nz, g.views(), g.bins));
    let mut seed = 11u64;
    for iz in 0..nz {
        if iz == 9 {
            continue;
        }
        let z = iz as f64 / nz as f64;
        let light = (12..16).contains(&iz);
        let mut blobs = vec![super::phantom::Blob::Gaussian {
            x_mm: -10.0 + 25.0 * z,
            y_mm: 8.0 - 12.0 * z,
            sigma_mm: 5.0 + 6.0 * z,
            amp_kg_m3: if light { -0.3 } else { 0.6 },
        }];
        if iz % 5 == 2 {
            blobs.push(super::phantom::Blob::Disc {
                x_mm: 20.0,
                y_mm: -15.0,
                radius_mm: 6.0,
                amp_kg_m3: 0.4,
            });
        }
        if iz % 7 == 3 {
            // At the grid's first column (a support run from column 0).
            blobs.push(super::phantom::Blob::Disc { x_mm: -53.0, y_mm: 1.0, radius_mm: 7.0, amp_kg_m3: 1.0 });
        }
        let mut s = Phantom { blobs }.sinogram_kg_m2(&g);
        s.iter_mut().for_each(|v| {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            *v += 2e-6 * ((seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) as f32;
        });
        stack.index_axis_mut(Axis(0), iz).assign(&s);
    }
    let mut early = Params::default();
    early.tv.warm_iterations = 35;
    early.tv.tolerance = 2e-2;
    // Without the filled views, whose blends in angle lose a plume this far off centre.
    early.tv.fill_gap_deg = 0.0;
    for params in [Params::default(), early] {
        let one_by_one = reconstruct_batch_by(stack.view(), &g, Method::Tv, &params, false).unwrap();
        let lanes = reconstruct_batch_by(stack.view(), &g, Method::Tv, &params, true).unwrap();
        for iz in 0..nz {
            let (a, b) = (one_by_one.index_axis(Axis(0), iz), lanes.index_axis(Axis(0), iz));
            let same = a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "slice {iz} differs (warm iterations {})", params.tv.warm_iterations);
        }
        assert!(one_by_one.iter().any(|&v| v > 0.1) && one_by_one.iter().any(|&v| v < -0.05));
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let g = geometry(32);
    let wrong = Array2::<f32>::zeros((5, 32));
    assert!(matches!(
        reconstruct(wrong.view(), &g, Method::Tv, &Params::default()),
        Err(Error::Shape { .. })
    ));
    let mut nan = Array2::<f32>::zeros((6, 32));
    nan[[2, 3]] = f32::NAN;
    assert!(reconstruct(nan.view(), &g, Method::Sart, &Params::default()).is_err());
    assert!("nonsense".parse::<Method>().is_err());
    for m in METHOD_NAMES {
        assert_eq!(m.parse::<Method>().unwrap().to_string(), *m);
    }
    // An empty (all-zero) sinogram gives an empty slice.
    let zero = Array2::<f32>::zeros((6, 32));
    let x = reconstruct(zero.view(), &g, Method::Tv, &Params::default()).unwrap();
    assert!(x.iter().all(|&v| v == 0.0));
}

#[test]
fn sinogram_build_samples_each_camera_at_its_own_scale() {
    // Two cameras at different distances (s = 0.25 and 0.4 mm) image a plume whose strength
    // varies along Z; each slice's sinogram must equal the exact line integrals at its Z.
    use crate::geometry::{Camera, Grid};
    let cam = |name: &str, angle: f64, s: f64| Camera {
        name: name.into(),
        angle_deg: angle,
        focal_length_mm: 16.0,
        pixel_pitch_um: 9.82,
        distance_to_axis_mm: 1000.0,
        axis_to_background_mm: 800.0,
        principal_point_px: Some([50.0, 100.0]),
        object_pixel_mm: Some(s),
        z_axis_in_image: Default::default(),
        address: None,
        position_mm: None,
        look_at_mm: None,
        roll_deg: None,
    };
    let cams = [cam("a", 40.0, 0.25), cam("b", 120.0, 0.4)];
    let blob = |z: f64| Phantom {
        blobs: vec![super::phantom::Blob::Gaussian {
            x_mm: 3.0,
            y_mm: -2.0,
            sigma_mm: 5.0,
            amp_kg_m3: 0.5 + 0.01 * z,
        }],
    };
    let (h, w) = (201, 101);
    let images: Vec<Array2<f32>> = cams
        .iter()
        .map(|c| {
            let s = c.object_pixel_mm();
            Array2::from_shape_fn((h, w), |(v, u)| {
                let (z, t) = ((u as f64 - 50.0) * s, (v as f64 - 100.0) * s);
                (1e-3 * blob(z).line_integral(c.angle_deg, t)) as f32
            })
        })
        .collect();
    let grid = Grid { voxel_mm: 0.3, n: 100, diameter_mm: 30.0, z0_mm: -6.0, dz_mm: 3.0, nz: 5 };
    let views: Vec<_> = images.iter().map(|a| a.view()).collect();
    let (stack, dt) = sinogram::build(&views, &cams, &grid, &Default::default()).unwrap();
    assert_eq!(dt, 0.3);
    assert_eq!(stack.dim(), (5, 2, 102));
    let g = sinogram::geometry(&cams, &grid, 102, dt).unwrap();
    for iz in 0..grid.nz {
        let want = blob(grid.z_mm(iz)).sinogram_kg_m2(&g);
        let got = stack.index_axis(Axis(0), iz).to_owned();
        // Linear interpolation of a σ = 5 mm profile sampled every 0.4 mm: ~0.1 %.
        let e = rel_l2(&got, &want);
        assert!(e < 3e-3, "slice {iz}: {e}");
    }
    // A slice beyond a camera's columns is an error naming it.
    let far = Grid { z0_mm: 30.0, ..grid };
    let err = sinogram::build(&views, &cams, &far, &Default::default()).unwrap_err().to_string();
    assert!(err.contains("camera"), "{err}");
}

#[test]
fn out_of_disc_correction_removes_a_uniform_outside_level() {
    // The paper's Fig. 7: density 0.05 kg/m³ over the square field outside the disc adds
    // 0.05·(L_square − L_disc) to every ray; estimated from the bins beyond the disc and
    // subtracted, the plume's own sinogram remains.
    let d = 60.0;
    let angles = vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0];
    let g = Geometry::new(angles, 200, 0.4, 150, 0.4, d).unwrap();
    let ph = Phantom::pipe();
    let clean = ph.sinogram_kg_m2(&g);
    let field = 80.0;
    let mut dirty = clean.clone();
    sinogram::out_of_disc_correction(dirty.view_mut(), &g, field, -0.05);
    let level = sinogram::outside_density_kg_m3(dirty.view(), &g, field);
    assert!((level - 0.05).abs() < 1e-4, "{level}");
    sinogram::out_of_disc_correction(dirty.view_mut(), &g, field, level);
    assert!(rel_l2(&dirty, &clean) < 1e-3);
}

#[test]
fn noisy_data_still_reconstructs() {
    // 1 % white noise (of the peak projection): the hull threshold and TV absorb it.
    let g = geometry(160);
    let mut seed = 5u64;
    let mut gauss = || {
        let mut acc = 0.0;
        for _ in 0..12 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            acc += (seed >> 11) as f64 / (1u64 << 53) as f64;
        }
        acc - 6.0
    };
    for ph in [Phantom::jet(), Phantom::pipe()] {
        let mut sino = ph.sinogram_kg_m2(&g);
        let peak = sino.iter().cloned().fold(0.0, f32::max) as f64;
        sino.mapv_inplace(|v| v + (0.01 * peak * gauss()) as f32);
        let rec = reconstruct(sino.view(), &g, Method::Tv, &Params::default()).unwrap();
        let e = rel_l2(&rec, &ph.sample(&g, 4));
        eprintln!("noisy {ph:?}: {e:.4}");
        assert!(e < 0.2, "{e}");
    }
}

/// `sino` plus white noise of deviation `frac` of its peak.
fn with_noise(sino: &Array2<f32>, frac: f64, seed: u64) -> Array2<f32> {
    let mut noisy = sino.clone();
    super::phantom::add_white_noise(&mut noisy, frac, seed);
    noisy
}

#[test]
fn automatic_weight_keeps_the_bounds_with_noise() {
    // Must-show 2 with 1 % white noise (of the peak projection) on the exact sinograms, λ
    // chosen by the discrepancy rule: the bounds still hold.
    for n in [160, 320, 640] {
        let g = geometry(n);
        let proj = Projector::new(&g);
        let ext = wedge::fill_geometry(&g, 20.0).unwrap().map(|ge| Projector::new(&ge)).unwrap();
        // The paper's linear fill, always on: the explicit path against `reconstruct_with`.
        let p = TvParams { fill_mode: FillMode::Linear, fill_check_rel: 0.0, ..TvParams::default() };
        let params = Params { tv: p.clone(), ..Params::default() };
        let (mut sum, mut pipe) = (0.0, 0.0);
        for (i, ph) in [Phantom::jet(), Phantom::pipe(), Phantom::two_blobs()].iter().enumerate() {
            let noisy = with_noise(&ph.sinogram_kg_m2(&g), 0.01, 11 + i as u64);
            let filled = wedge::fill_sinogram(noisy.view(), &g.angles_deg, p.fill_gap_deg);
            let (rec, rep) =
                regularised::reconstruct_tv_filled(&ext, filled.view(), &p, None, g.views()).unwrap();
            assert_eq!(rec, reconstruct_with(&proj, noisy.view(), Method::Tv, &params).unwrap());
            let e = rel_l2(&rec, &ph.sample(&g, 4));
            eprintln!("N={n} noisy {ph:?}: rel L2 {e:.4}, λ_rel {:.4}", rep.lambda_rel);
            sum += e;
            if i == 1 {
                pipe = half_max_diameter_mm(&rec, g.voxel_mm);
            }
        }
        assert!(sum / 3.0 <= 0.15, "N={n}: mean relative L2 {}", sum / 3.0);
        assert!((pipe - 22.0).abs() <= 0.2, "N={n}: pipe half-max diameter {pipe}");
    }
}

#[test]
fn weight_is_automatic_and_scale_free() {
    // Exact data keep the prior weight, strong noise (5 %) raises it; the slice of a sinogram
    // scaled by 10 (with its noise) is the slice scaled by 10, because λ follows the data and
    // the noise, not a constant.
    let g = geometry(160);
    let ext = wedge::fill_geometry(&g, 20.0).unwrap().map(|ge| Projector::new(&ge)).unwrap();
    let p = TvParams::default();
    let solve = |s: &Array2<f32>| {
        let filled = wedge::fill_sinogram(s.view(), &g.angles_deg, p.fill_gap_deg);
        regularised::reconstruct_tv_filled(&ext, filled.view(), &p, None, g.views()).unwrap()
    };
    let exact = Phantom::pipe().sinogram_kg_m2(&g);
    let (_, rep) = solve(&exact);
    assert!((rep.lambda_rel - p.lambda_rel).abs() < 1e-6 * p.lambda_rel, "{}", rep.lambda_rel);
    let noisy = with_noise(&exact, 0.05, 3);
    let (a, ra) = solve(&noisy);
    let (b, rb) = solve(&noisy.mapv(|v| 10.0 * v));
    assert!(ra.lambda_rel > 1.2 * p.lambda_rel, "λ_rel {} with 5 % noise", ra.lambda_rel);
    assert!(
        (ra.lambda_rel - rb.lambda_rel).abs() <= 1e-3 * ra.lambda_rel,
        "{} vs {}",
        ra.lambda_rel,
        rb.lambda_rel
    );
    assert!(rel_l2(&b.mapv(|v| v / 10.0), &a) < 1e-3);
}

#[test]
fn visual_hull_matches_brute_force() {
    // The strip-bounded hull equals testing every disc voxel against every view: detectors
    // wider than the disc (strip bounds used), as wide, and narrower (plume cut off); the six
    // views, and views along the axes (0°, 90°, 180°: a row parallel to the rays) with the
    // wedge-filling ones.
    let six = vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0];
    let axes = vec![0.0, 40.0, 90.0, 140.0, 160.0, 180.0, 200.0];
    for (bins, ph, angles) in [
        (100, Phantom::two_blobs(), &six),
        (100, Phantom::pipe(), &six),
        (96, Phantom::two_blobs(), &six),
        (40, Phantom::jet(), &six),
        (96, Phantom::jet(), &axes),
        (100, Phantom::two_blobs(), &axes),
    ] {
        let g = Geometry::new(angles.clone(), bins, 1.25, 96, 1.25, 120.0).unwrap();
        let proj = Projector::new(&g);
        let b = ph.sinogram_kg_m2(&g).mapv(|v| v * 1e3);
        let thr = 0.01 * b.iter().cloned().fold(0.0, f32::max) as f64;
        let fast = regularised::visual_hull(&proj, b.view(), thr, 0).mask();
        let n = g.n;
        for iy in 0..n {
            for ix in 0..n {
                let inside = g.in_disc(iy, ix)
                    && (0..g.views()).all(|k| {
                        let f = g.t_mm(k, g.coord_mm(ix), g.coord_mm(iy)) / g.pixel_mm
                            + (bins as f64 - 1.0) / 2.0;
                        if f < 0.0 || f > (bins - 1) as f64 {
                            return true;
                        }
                        let i = (f as usize).min(bins - 2);
                        let a = f - i as f64;
                        (1.0 - a) * b[[k, i]] as f64 + a * b[[k, i + 1]] as f64 > thr
                    });
                assert_eq!(fast[iy * n + ix], inside, "bins {bins}, voxel [{iy}, {ix}]");
            }
        }
    }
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
    if let Some(v) = std::env::var("COARSE").ok().and_then(|s| s.parse().ok()) {
        params.tv.coarse_iterations = v;
    }
    if let Some(v) = std::env::var("WARM").ok().and_then(|s| s.parse().ok()) {
        params.tv.warm_iterations = v;
    }
    if std::env::var("PYRAMID").is_ok() {
        params.tv.pyramid = true;
    }
    if let Some(v) = std::env::var("FINE").ok().and_then(|s| s.parse().ok()) {
        params.tv.fine_iterations = v;
    }
    let method: Method = std::env::var("METHOD").unwrap_or("tv".into()).parse().unwrap();
    if let Some(nz) = std::env::var("BATCH").ok().and_then(|s| s.parse::<usize>().ok()) {
        // A drifting jet volume, as the criterion bench, but of `nz` slices of 240².
        let g = geometry(240);
        let mut stack = ndarray::Array3::<f32>::zeros((nz, g.views(), g.bins));
        let mut truth = ndarray::Array3::<f32>::zeros((nz, 240, 240));
        for iz in 0..nz {
            let z = iz as f64 / nz as f64;
            let ph = Phantom {
                blobs: vec![super::phantom::Blob::Gaussian {
                    x_mm: -8.0 + 6.0 * z,
                    y_mm: 6.0 - 4.0 * z,
                    sigma_mm: 6.0 + 4.0 * z,
                    amp_kg_m3: 0.6 - 0.3 * z,
                }],
            };
            stack.index_axis_mut(Axis(0), iz).assign(&ph.sinogram_kg_m2(&g));
            truth.index_axis_mut(Axis(0), iz).assign(&ph.sample(&g, 2));
        }
        let t0 = std::time::Instant::now();
        let vol = reconstruct_batch(stack.view(), &g, method, &params).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        let num: f64 = vol.iter().zip(&truth).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum();
        let den: f64 = truth.iter().map(|b| (*b as f64).powi(2)).sum();
        eprintln!(
            "batch 240² x {nz}: {dt:.2} s wall on {} threads, volume rel L2 {:.4}",
            rayon::current_num_threads(),
            (num / den).sqrt()
        );
        return;
    }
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

#[test]
fn filled_wedge_views_match_exact_projections_of_an_off_centre_disc() {
    // A disc projects to the same chord profile at every angle, centred at the projection of
    // its centre: the centre-shifted blend of the two views bounding the wedge is then exact,
    // while a plain blend at fixed t (the paper's) shows the disc twice.
    let g = geometry(160);
    let ph = Phantom::pipe();
    let sino = ph.sinogram_kg_m2(&g);
    let filled = wedge::fill_sinogram(sino.view(), &g.angles_deg, 20.0);
    let ge = wedge::fill_geometry(&g, 20.0).unwrap().expect("the 80° wedge gets views");
    assert_eq!(ge.views(), filled.nrows());
    assert!(ge.views() > g.views());
    let exact = ph.sinogram_kg_m2(&ge);
    let (plain, _) = paper::extend_sinogram(sino.view(), &g, 18);
    for k in g.views()..ge.views() {
        let row_err = |row: ndarray::ArrayView1<f32>| {
            let num: f64 = (0..ge.bins).map(|j| ((row[j] - exact[[k, j]]) as f64).powi(2)).sum();
            let den: f64 = (0..ge.bins).map(|j| (exact[[k, j]] as f64).powi(2)).sum();
            (num / den).sqrt()
        };
        let err = row_err(filled.row(k));
        eprintln!("view at {}°: relative L2 {err:.4}", ge.angles_deg[k]);
        assert!(err < 0.03, "view at {}°: relative L2 {err}", ge.angles_deg[k]);
        // The fixed-t blend of the paper at the same angle (18 angles hold 160°, 180°, 200°).
        let i = ((ge.angles_deg[k].rem_euclid(180.0) / 10.0).round() as usize) % 18;
        let mirrored = ge.angles_deg[k] >= 180.0;
        let row: Vec<f32> =
            (0..ge.bins).map(|j| plain[[i, if mirrored { ge.bins - 1 - j } else { j }]]).collect();
        let plain_err = row_err(ndarray::ArrayView1::from(&row[..]));
        assert!(plain_err > 5.0 * err, "fixed-t blend {plain_err} vs shifted {err}");
    }
    // Views already spread closely get nothing added.
    assert!(wedge::fill_plan(&[0.0, 30.0, 60.0, 90.0, 120.0, 150.0], 30.0).is_empty());
}
