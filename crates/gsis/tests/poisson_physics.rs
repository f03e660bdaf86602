//! ρ* from the ray displacement against exact line integrals: analytic plumes whose `w_ray` is
//! `−∇ρ*/c` in closed form, and the independent implementation's `lab-pipe-independent` truth.

use gsis::io::npy::read_npy;
use gsis::io::rig::load_rig;
use gsis::physics::{ambient_refractive_index, plume_gladstone_dale};
use gsis::poisson::{
    line_integral, line_integral_varying_c, peak_normalised_rms, BoundaryMode, PoissonParams,
};
use ndarray::{Array2, Array3, Ix2, Ix3};

/// An analytic ρ*(u, v) in kg/m² with its pixel derivatives: (ρ*, ∂u, ∂v).
type Field = dyn Fn(f64, f64) -> (f64, f64, f64);

const W: usize = 320;
const H: usize = 240;
const C: f64 = 1.1e-3;

/// Samples ρ* and `w_ray = −∇ρ*/c` on an H × W grid.
fn sample(field: &Field, c: &dyn Fn(f64, f64) -> f64) -> (Array3<f32>, Array2<f32>) {
    let mut w = Array3::<f32>::zeros((H, W, 2));
    let mut truth = Array2::<f32>::zeros((H, W));
    for v in 0..H {
        for u in 0..W {
            let (x, y) = (u as f64, v as f64);
            let (r, du, dv) = field(x, y);
            let cc = c(x, y);
            truth[[v, u]] = r as f32;
            w[[v, u, 0]] = (-du / cc) as f32;
            w[[v, u, 1]] = (-dv / cc) as f32;
        }
    }
    (w, truth)
}

/// A puff: Gaussian in u and v, inside the image (CO₂-like, ρ* > 0).
fn gaussian_puff(u: f64, v: f64) -> (f64, f64, f64) {
    let (a, uc, vc, su, sv) = (0.0132, 150.0, 125.0, 30.0, 14.0);
    let e = a * (-(u - uc).powi(2) / (2.0 * su * su) - (v - vc).powi(2) / (2.0 * sv * sv)).exp();
    (e, -e * (u - uc) / (su * su), -e * (v - vc) / (sv * sv))
}

/// A pipe along u across the whole image: smoothed top hat in v, radius 18 px, edge 1.5 px,
/// with a slow modulation along u so the side columns are not exactly flat.
fn smoothed_pipe(u: f64, v: f64) -> (f64, f64, f64) {
    let (a, vc, r, d) = (0.0132, 119.5, 18.0, 1.5);
    let t = v - vc;
    let s = t.signum();
    let th = ((t.abs() - r) / d).tanh();
    let p = 0.5 * (1.0 - th);
    let dp = -0.5 * (1.0 - th * th) / d * s;
    let m = 1.0 + 0.05 * (u / 80.0).sin();
    let dm = 0.05 / 80.0 * (u / 80.0).cos();
    (a * p * m, a * p * dm, a * dp * m)
}

/// A pulsing jet that enters at the left edge and leaves at the right, spreading slowly:
/// non-zero with ∂ρ*/∂u ≠ 0 on both side columns, clear of the first and last rows.
fn side_jet(u: f64, v: f64) -> (f64, f64, f64) {
    let (a, vc, s0, k) = (0.0132, 118.0, 10.0, 0.04);
    let s = s0 + k * (u + 40.0);
    let t = v - vc;
    let g = (-t * t / (2.0 * s * s)).exp();
    let ph = 2.0 * std::f64::consts::PI * u / 160.0 + 0.5;
    let pulse = 1.0 + 0.3 * ph.sin();
    let dpulse = 0.3 * ph.cos() * 2.0 * std::f64::consts::PI / 160.0;
    let amp = a * s0 / s * pulse;
    let damp = a * s0 * (dpulse / s - pulse * k / (s * s));
    let dg = g * t * t / (s * s * s) * k;
    (amp * g, damp * g + amp * dg, -amp * g * t / (s * s))
}

fn err(field: &Field, boundary: BoundaryMode) -> f64 {
    let (w, truth) = sample(field, &|_, _| C);
    let params = PoissonParams { boundary, ..Default::default() };
    let rho = line_integral(w.view(), C, &params).unwrap();
    peak_normalised_rms(rho.view(), truth.view())
}

#[test]
fn analytic_plumes_are_recovered_within_one_percent() {
    for (name, f) in [
        ("gaussian puff", &gaussian_puff as &Field),
        ("smoothed pipe", &smoothed_pipe as &Field),
        ("side jet", &side_jet as &Field),
    ] {
        let e = err(f, BoundaryMode::MeasuredFlux);
        eprintln!("{name}: measured flux, peak-normalised RMS {e:.2e}");
        assert!(e < 0.01, "{name}: peak-normalised RMS {e}");
    }
    // Dirichlet rows with measured side flux is exact too where no plume reaches the rows.
    let e = err(&side_jet, BoundaryMode::DirichletRowsMeasuredColumns);
    eprintln!("side jet: Dirichlet rows + measured columns {e:.2e}");
    assert!(e < 0.01, "side jet, Dirichlet rows: {e}");
}

#[test]
fn paper_zero_flux_sides_fail_for_a_jet_that_leaves_the_image() {
    // The paper's lateral zero-flux condition is fine when nothing crosses the side columns
    // (the puff) and wrong for the side jet; the measured flux is right for both.
    let puff = err(&gaussian_puff, BoundaryMode::Paper);
    let jet = err(&side_jet, BoundaryMode::Paper);
    let jet_measured = err(&side_jet, BoundaryMode::MeasuredFlux);
    eprintln!("paper: puff {puff:.2e}, side jet {jet:.2e}; measured: side jet {jet_measured:.2e}");
    assert!(puff < 0.01, "paper mode, puff: {puff}");
    assert!(jet > 0.02, "paper mode should fail on the side jet, got {jet}");
    assert!(jet_measured < jet / 10.0);
}

#[test]
fn per_pixel_constant_enters_the_gradient_not_the_divergence() {
    // c varying by ±10 % across the image (per-pixel Z_CM, Z_MB): w = −∇ρ*/c(u, v).
    let c = |u: f64, v: f64| C * (1.0 + 0.1 * ((u - 160.0) / 160.0) + 0.05 * ((v - 120.0) / 120.0));
    let (w, truth) = sample(&side_jet, &c);
    let cmap = Array2::from_shape_fn((H, W), |(v, u)| c(u as f64, v as f64));
    let rho = line_integral_varying_c(w.view(), cmap.view(), &PoissonParams::default()).unwrap();
    let e = peak_normalised_rms(rho.view(), truth.view());
    assert!(e < 0.01, "per-pixel c: {e}");
}

#[test]
fn invalid_pixels_are_bridged() {
    let (mut w, truth) = sample(&gaussian_puff, &|_, _| C);
    let mut valid = Array2::from_elem((H, W), true);
    // A 12 × 12 block outside the plume, a 3 × 3 block on its flank and scattered NaNs.
    for v in 20..32 {
        for u in 250..262 {
            valid[[v, u]] = false;
        }
    }
    for v in 130..133 {
        for u in 160..163 {
            valid[[v, u]] = false;
        }
    }
    for k in 0..40 {
        let (v, u) = ((k * 37) % H, (k * 91) % W);
        w[[v, u, 0]] = f32::NAN;
    }
    let params = PoissonParams { valid: Some(valid), ..Default::default() };
    let rho = line_integral(w.view(), C, &params).unwrap();
    let e = peak_normalised_rms(rho.view(), truth.view());
    eprintln!("masked: {e:.2e}");
    assert!(e < 0.01, "masked: {e}");
}

#[test]
fn binning_by_four_stays_within_one_percent() {
    let (w, truth) = sample(&side_jet, &|_, _| C);
    let params = PoissonParams { binning: 4, ..Default::default() };
    let rho = line_integral(w.view(), C, &params).unwrap();
    assert_eq!(rho.dim(), (H, W));
    let e = peak_normalised_rms(rho.view(), truth.view());
    eprintln!("binned by 4: {e:.2e}");
    assert!(e < 0.01, "binned: {e}");
}

#[test]
fn bad_input_is_an_error() {
    let w = Array3::<f32>::zeros((10, 10, 2));
    assert!(line_integral(w.view(), -1.0, &PoissonParams::default()).is_err());
    assert!(line_integral(w.view(), f64::NAN, &PoissonParams::default()).is_err());
    let p = PoissonParams { binning: 5, ..Default::default() };
    assert!(line_integral(w.view(), 1e-3, &p).is_err());
    let w3 = Array3::<f32>::zeros((10, 10, 3));
    assert!(line_integral(w3.view(), 1e-3, &PoissonParams::default()).is_err());
    let all_nan = Array3::<f32>::from_elem((10, 10, 2), f32::NAN);
    assert!(line_integral(all_nan.view(), 1e-3, &PoissonParams::default()).is_err());
}

#[test]
fn independent_lab_pipe_truth_is_reproduced() {
    // The independent implementation's w_ray and ρ* for cam0: catches sign and scale errors.
    let root = gsis::example_dataset();
    let rig = load_rig(&root.join("rig.toml")).unwrap().rig;
    let cam = rig.camera("cam0").unwrap();
    let n0 = ambient_refractive_index(&rig.ambient, rig.rig.wavelength_nm);
    let g = plume_gladstone_dale(&rig.plume, &rig.ambient, rig.rig.wavelength_nm);
    let c = cam.poisson_c_kg_m2(n0, g);
    assert_eq!(gsis::poisson::camera_c_kg_m2(&rig, cam), c);
    // By hand from section 2: s = pitch·Z_CM·(Z_CB − f)/(f·Z_CB), K = f·Z_MB/(Z_CB − f), all in m.
    let (f, pitch, zcm, zmb) = (16e-3, 9.82e-6, 1.0, 0.8);
    let s = pitch * zcm * (zcm + zmb - f) / (f * (zcm + zmb));
    let k = f * zmb / (zcm + zmb - f);
    let c_hand = pitch * s * n0 / (k * g);
    assert!((c / c_hand - 1.0).abs() < 1e-12, "c = {c}, by hand {c_hand}");
    let dir = root.join("truth/frame_0001/cam0");
    let w = read_npy(&dir.join("displacement_ray.npy")).unwrap().into_dimensionality::<Ix3>().unwrap();
    let truth = read_npy(&dir.join("line_integral.npy")).unwrap().into_dimensionality::<Ix2>().unwrap();
    // Binning by 4 (the paper's) leaves the 18 px pipe radius 4.5 binned pixels with a
    // square-root edge: the bilinear return to full resolution blurs it, a resolution loss
    // measured here at its own bound, not the solver's.
    for (boundary, binning, bound) in [
        (BoundaryMode::MeasuredFlux, 1, 0.01),
        (BoundaryMode::Paper, 1, 0.01),
        (BoundaryMode::MeasuredFlux, 4, 0.02),
    ] {
        let params = PoissonParams { boundary, binning, ..Default::default() };
        let rho = gsis::poisson::line_integral_for_camera(w.view(), &rig, cam, &params).unwrap();
        let e = peak_normalised_rms(rho.view(), truth.view());
        let peak = rho.iter().fold(0.0f32, |m, &x| m.max(x));
        let tpeak = truth.iter().fold(0.0f32, |m, &x| m.max(x));
        eprintln!(
            "lab-pipe cam0 {boundary:?} bin {binning}: RMS/peak {e:.2e}, peak {peak:.4e} vs {tpeak:.4e}"
        );
        assert!(e < bound, "{boundary:?}, binning {binning}: peak-normalised RMS {e}");
        assert!((peak / tpeak - 1.0).abs() < 0.02, "{boundary:?}: peak {peak} vs {tpeak}");
    }
}

/// Deterministic zero-mean noise on `w` (xorshift, uniform ±√3·σ per pixel, then a 15 × 15
/// box mean): correlated over ~15 px like the refined w_ray's error (flat spectrum up to
/// ~0.05 cycles/px, as the error maps of `gsis-bench`'s `rho_accuracy` show).
fn add_noise(w: &mut Array3<f32>, sigma_px: f64) {
    let (h, wd, _) = w.dim();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut raw = Array3::<f64>::zeros((h, wd, 2));
    for x in raw.iter_mut() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let r = (state >> 11) as f64 / (1u64 << 53) as f64;
        *x = (2.0 * r - 1.0) * 3f64.sqrt() * sigma_px;
    }
    let r = 7isize;
    for v in 0..h {
        for u in 0..wd {
            for c in 0..2 {
                let (mut s, mut n) = (0.0, 0.0);
                for dv in -r..=r {
                    for du in -r..=r {
                        let (vv, uu) = (v as isize + dv, u as isize + du);
                        if vv >= 0 && uu >= 0 && (vv as usize) < h && (uu as usize) < wd {
                            s += raw[[vv as usize, uu as usize, c]];
                            n += 1.0;
                        }
                    }
                }
                w[[v, u, c]] += (s / n) as f32;
            }
        }
    }
}

#[test]
fn auto_boundary_pins_plume_free_rows_and_keeps_flux_where_the_plume_reaches_them() {
    // With correlated noise on w (a drifting ρ*) the plume-free first and last rows are still
    // recognised: the default (Auto) is then the Dirichlet-rows solution.
    let (mut w, truth) = sample(&side_jet, &|_, _| C);
    add_noise(&mut w, 0.2);
    let solve = |boundary| {
        let rho = line_integral(w.view(), C, &PoissonParams { boundary, ..Default::default() }).unwrap();
        peak_normalised_rms(rho.view(), truth.view())
    };
    let (auto, flux, rows) = (
        solve(BoundaryMode::Auto),
        solve(BoundaryMode::MeasuredFlux),
        solve(BoundaryMode::DirichletRowsMeasuredColumns),
    );
    eprintln!("noisy side jet: auto {auto:.2e}, measured flux {flux:.2e}, Dirichlet rows {rows:.2e}");
    assert!((auto - rows).abs() < 1e-4 * rows, "plume-free rows: Auto is the Dirichlet-rows solve");
    // Not asserted: on this stationary synthetic noise pinning does not lower the error
    // (1.21e-2 against 1.12e-2); on the simulated scenes, whose w_ray errors sit at the plume
    // and offset the levels on its two sides, it does (`rho_accuracy` of `bench/harness`).
    assert!(auto < 0.02 && flux < 0.02, "auto {auto}, flux {flux}");
    // A puff centred on the first row: Dirichlet rows would be wrong there; Auto keeps the
    // measured flux and its exactness.
    let top_puff = |u: f64, v: f64| gaussian_puff(u, v + 125.0);
    let (w, truth) = sample(&top_puff, &|_, _| C);
    let rho = line_integral(w.view(), C, &PoissonParams::default()).unwrap();
    let flux = line_integral(
        w.view(),
        C,
        &PoissonParams {
            boundary: BoundaryMode::MeasuredFlux,
            zero_level: gsis::poisson::ZeroLevel::EdgeRows(2),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(rho, flux, "a plume on the first row keeps the measured flux");
    let e = peak_normalised_rms(rho.view(), truth.view());
    assert!(e < 0.01, "puff on the first row, Auto: {e}");
    let dirichlet = err(&top_puff, BoundaryMode::DirichletRowsMeasuredColumns);
    eprintln!("puff on the first row: Dirichlet rows {dirichlet:.2e}");
    assert!(dirichlet > 0.05, "Dirichlet rows should fail here: {dirichlet}");
}
