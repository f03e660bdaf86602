//! Checks of the ray tracer against truths it does not produce: exact line integrals of
//! Gaussian phantoms, the Poisson relation of section 2, and the physical sign of a lens.

use super::*;
use crate::geometry::{Ambient, Camera, ZAxis};
use crate::physics;
use crate::simulate::background::{DotBackground, DotPattern};
use crate::simulate::phantom::{Blob, Jet, Profile};

fn lab() -> Ambient {
    Ambient { temperature_c: 22.0, pressure_pa: 96_800.0, relative_humidity: 0.56 }
}

fn camera(angle_deg: f64) -> Camera {
    Camera {
        name: "cam".into(),
        angle_deg,
        focal_length_mm: 16.0,
        pixel_pitch_um: 9.82,
        distance_to_axis_mm: 1000.0,
        axis_to_background_mm: 800.0,
        principal_point_px: None,
        object_pixel_mm: None,
        z_axis_in_image: ZAxis::Right,
        address: None,
        position_mm: None,
        look_at_mm: None,
        roll_deg: None,
    }
}

fn constants() -> (f64, f64) {
    let amb = lab();
    (physics::ambient_refractive_index(&amb, 550.0), physics::effective_gladstone_dale_co2(&amb, 550.0))
}

fn gaussian_jet(amp: f64, half_max_radius_mm: f64, centre: [f64; 2], spread: f64) -> Phantom {
    Phantom::Jet(Jet {
        profile: Profile::Gaussian,
        delta_density_kg_m3: amp,
        radius_mm: half_max_radius_mm,
        edge_mm: 0.5,
        centre_mm: centre,
        z_ref_mm: 0.0,
        spread,
        decay_exponent: 1.0,
        drift: [0.0, 0.0],
        nozzle_z_mm: None,
        nozzle_edge_mm: 2.0,
        co2_fraction: None,
        temperature_c: None,
    })
}

/// Closed form: a Gaussian of σ (mm) and amplitude A integrates along any line at distance
/// `off` from its centre to `A·√(2π)·σ·exp(−off²/2σ²)`; the spec's relation then gives
/// `w = −(K/pitch)·(G/n0)·∇⊥ρ*` with K and pitch from eq. (A8) and the rig.
#[test]
fn displacement_matches_closed_form_of_gaussian_phantoms() {
    let (n0, g) = constants();
    let (w, h) = (160, 120);
    for angle in [40.0, 90.0, 140.0] {
        let cam = camera(angle);
        let view = CameraView::new(&cam, w, h, n0, g);
        let k_over_pitch = cam.lever_mm() / cam.pixel_pitch_mm();
        let s = cam.object_pixel_mm();
        let (uc, vc) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let theta = angle.to_radians();
        // An off-axis round jet (no Z dependence) and a 3D blob round in XY.
        let (a_jet, sig_jet, cj) = (0.6, 6.0, [3.0, -4.0]);
        let jet = gaussian_jet(a_jet, sig_jet / HALF_SIGMA, cj, 0.0);
        let (a_blob, sig_b, sig_z, cb) = (0.3, 5.0, 8.0, [-2.0, 1.5, 6.0]);
        let blob = Phantom::Blob(Blob {
            delta_density_kg_m3: a_blob,
            centre_mm: cb,
            sigma_mm: [sig_b, sig_b, sig_z],
            angle_deg: 17.0,
            co2_fraction: None,
            temperature_c: None,
        });
        let phantoms = [jet, blob];
        let tc = |c: [f64; 2]| -c[0] * theta.sin() + c[1] * theta.cos();
        let mut peak: f64 = 0.0;
        let mut worst: f64 = 0.0;
        let mut worst_rho: f64 = 0.0;
        let mut peak_rho: f64 = 0.0;
        for v in (0..h).step_by(3) {
            for u in (0..w).step_by(5) {
                let (z, t) = ((u as f64 - uc) * s, (v as f64 - vc) * s);
                let oj = t - tc(cj);
                let rj = a_jet
                    * (2.0 * std::f64::consts::PI).sqrt()
                    * sig_jet
                    * (-0.5 * oj * oj / sig_jet.powi(2)).exp();
                let ob = t - tc([cb[0], cb[1]]);
                let zb = z - cb[2];
                let rb = a_blob
                    * (2.0 * std::f64::consts::PI).sqrt()
                    * sig_b
                    * (-0.5 * ob * ob / sig_b.powi(2)).exp()
                    * (-0.5 * zb * zb / sig_z.powi(2)).exp();
                // ∂ρ*/∂Z and ∂ρ*/∂t with ρ* in kg/m³·mm, derivatives per mm.
                let d_z = -zb / sig_z.powi(2) * rb;
                let d_t = -oj / sig_jet.powi(2) * rj - ob / sig_b.powi(2) * rb;
                let want = [-k_over_pitch * g / n0 * d_z, -k_over_pitch * g / n0 * d_t];
                let got = trace(&view, &phantoms, u as f64, v as f64);
                peak = peak.max(want[0].abs()).max(want[1].abs());
                worst = worst.max((got.w_ray_px[0] - want[0]).abs()).max((got.w_ray_px[1] - want[1]).abs());
                let rho = (rj + rb) * 1e-3;
                peak_rho = peak_rho.max(rho);
                worst_rho = worst_rho.max((got.line_integral_kg_m2 - rho).abs());
            }
        }
        eprintln!("θ={angle}: max |w − closed form| = {worst:.3e} px of peak {peak:.4} px; ρ* {worst_rho:.3e} of {peak_rho:.4e}");
        assert!(peak > 0.1, "displacements of realistic size: peak {peak} px");
        assert!(worst < 0.005 * peak, "θ={angle}: error {worst} px of peak {peak} px");
        assert!(worst_rho < 0.005 * peak_rho, "θ={angle}: ρ* error {worst_rho} of {peak_rho}");
    }
}

const HALF_SIGMA: f64 = 0.849_321_800_288_019_1;

/// Section 2: `∇ρ* = −c·w_ray`. Integrating `−c·w_ray` from an edge where ρ* = 0
/// (cumulative trapezoid along columns, and along rows for a blob) returns the traced ρ*.
#[test]
fn poisson_relation_returns_line_integral() {
    let (n0, g) = constants();
    let (w, h) = (96, 80);
    let cam = camera(60.0);
    let view = CameraView::new(&cam, w, h, n0, g);
    let c = cam.poisson_c_kg_m2(n0, g);
    let jet = gaussian_jet(0.5, 5.0, [1.0, 2.0], 0.05);
    let blob = Phantom::Blob(Blob {
        delta_density_kg_m3: -0.3,
        centre_mm: [2.0, -3.0, 1.0],
        sigma_mm: [4.0, 2.5, 5.0],
        angle_deg: 40.0,
        co2_fraction: None,
        temperature_c: None,
    });
    for (phantoms, along_rows) in [(vec![jet], false), (vec![blob], true)] {
        let mut rho = vec![0.0; w * h];
        let mut wr = vec![[0.0; 2]; w * h];
        for v in 0..h {
            for u in 0..w {
                let r = trace(&view, &phantoms, u as f64, v as f64);
                rho[v * w + u] = r.line_integral_kg_m2;
                wr[v * w + u] = r.w_ray_px;
            }
        }
        let peak = rho.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(peak > 1e-3, "{peak}");
        let mut worst: f64 = 0.0;
        for u in 0..w {
            let mut acc = 0.0;
            for v in 1..h {
                acc -= c * 0.5 * (wr[(v - 1) * w + u][1] + wr[v * w + u][1]);
                worst = worst.max((acc - rho[v * w + u]).abs());
            }
        }
        if along_rows {
            for v in 0..h {
                let mut acc = 0.0;
                for u in 1..w {
                    acc -= c * 0.5 * (wr[v * w + u - 1][0] + wr[v * w + u][0]);
                    worst = worst.max((acc - rho[v * w + u]).abs());
                }
            }
        }
        eprintln!(
            "Poisson: max |ρ*_int − ρ*| = {worst:.3e} of peak {peak:.4e} kg/m² ({:.3} %)",
            100.0 * worst / peak
        );
        assert!(worst < 0.01 * peak, "error {worst} of peak {peak}");
    }
}

/// Section 2's sign check, on rendered images: a denser plume is a converging lens and
/// magnifies the background seen through it; a lighter one shrinks it. Two isolated dots a few
/// pixels either side of the axis row are rendered through the plume and located again.
#[test]
fn denser_plume_magnifies_lighter_plume_shrinks() {
    let (n0, g) = constants();
    let (w, h) = (64, 64);
    let cam = camera(90.0);
    let view = CameraView::new(&cam, w, h, n0, g);
    let pattern = DotPattern { dot_sigma_px: 0.8, ..Default::default() };
    let (uc, vc) = (31.5, 31.5);
    let dots = vec![[uc, vc - 4.0], [uc, vc + 4.0]];
    let bg = DotBackground::from_dots(dots, w, h, 4.0, &pattern);
    let centroid_rows = |img: &ndarray::Array2<f64>| {
        let mut out = [0.0; 2];
        for (k, range) in [(0, 0..32), (1, 32..64)] {
            let (mut m, mut mv) = (0.0, 0.0);
            for v in range {
                for u in 20..44 {
                    let x = img[[v, u]] - pattern.background;
                    m += x;
                    mv += x * v as f64;
                }
            }
            out[k] = mv / m;
        }
        out[1] - out[0]
    };
    let reference = bg.render(w, h, |_, _| [0.0, 0.0]);
    let sep0 = centroid_rows(&reference);
    assert!((sep0 - 8.0).abs() < 1e-3, "{sep0}");
    for (amp, grows) in [(0.6, true), (-0.4, false)] {
        let phantoms = [gaussian_jet(amp, 8.0, [0.0, 0.0], 0.0)];
        let flow = bg.render(w, h, |u, v| w_ray(&view, &phantoms, u as f64, v as f64));
        let sep = centroid_rows(&flow);
        eprintln!("Δρ={amp}: dot separation {sep0:.4} → {sep:.4} px");
        assert!((sep > sep0 + 0.05) == grows && (sep - sep0).abs() > 0.05, "Δρ={amp}: {sep0} → {sep}");
    }
}

/// `w(q) = w_ray(q + w(q))` holds at the solution, also at a top-hat's steep edge.
#[test]
fn measured_displacement_solves_its_equation() {
    let (n0, g) = constants();
    let cam = camera(40.0);
    let view = CameraView::new(&cam, 640, 480, n0, g);
    let pipe = [Phantom::Jet(Jet {
        profile: Profile::Tophat,
        delta_density_kg_m3: 0.6,
        radius_mm: 11.0,
        edge_mm: 0.5,
        centre_mm: [0.0, 0.0],
        z_ref_mm: 0.0,
        spread: 0.0,
        decay_exponent: 1.0,
        drift: [0.0, 0.0],
        nozzle_z_mm: None,
        nozzle_edge_mm: 2.0,
        co2_fraction: None,
        temperature_c: None,
    })];
    let mut max_diff: f64 = 0.0;
    for v in 200..280 {
        let q = [300.0, v as f64];
        let sol = solve_w(&view, &pipe, q);
        let back = w_ray(&view, &pipe, q[0] + sol[0], q[1] + sol[1]);
        assert!(
            (sol[1] - back[1]).abs() < 1e-6 && (sol[0] - back[0]).abs() < 1e-6,
            "v={v}: {sol:?} {back:?}"
        );
        max_diff = max_diff.max((sol[1] - w_ray(&view, &pipe, q[0], q[1])[1]).abs());
    }
    // The pipe's edge makes w and w_ray differ by tenths of a pixel (section 2).
    assert!(max_diff > 0.05, "{max_diff}");
}

/// Against the independent implementation of the contract (data/lab-pipe-independent): the
/// same 22 mm CO₂ pipe and rig give the same ρ* and w_ray along a column of cam0, away from
/// the edge whose exact smoothing each implementation chooses for itself.
#[test]
fn lab_pipe_agrees_with_the_independent_dataset() {
    let root = crate::example_dataset();
    let dir = root.join("truth/frame_0001/cam0");
    if !dir.exists() {
        return;
    }
    let rho_ex = crate::io::npy::read_npy(&dir.join("line_integral.npy")).unwrap();
    let w_ex = crate::io::npy::read_npy(&dir.join("displacement_ray.npy")).unwrap();
    let scene = crate::simulate::builtin_scene("lab-pipe").unwrap();
    let (n0, g) = scene.optics();
    let view = CameraView::new(&scene.rig.cameras[0], 640, 480, n0, g);
    let s = view.s_mm;
    let (mut worst_rho, mut worst_w, mut n) = (0.0f64, 0.0f64, 0);
    for v in 0..480 {
        let t = (v as f64 - 239.5) * s;
        // Skip the 2 mm either side of the edge at |t| = 11 mm.
        if (t.abs() - 11.0).abs() < 2.0 {
            continue;
        }
        let r = trace(&view, &scene.phantoms, 320.0, v as f64);
        worst_rho = worst_rho.max((r.line_integral_kg_m2 - rho_ex[[v, 320]] as f64).abs());
        worst_w = worst_w.max((r.w_ray_px[1] - w_ex[[v, 320, 1]] as f64).abs());
        n += 1;
    }
    eprintln!("vs independent over {n} rows: max |Δρ*| {worst_rho:.3e} kg/m², max |Δw_v| {worst_w:.3e} px");
    // ρ* peaks at 0.0132 kg/m² and w_ray at 0.72 px; the two differ in ρ0 by 3e-5 kg/m³.
    assert!(worst_rho < 0.002 * 0.0132, "{worst_rho}");
    assert!(worst_w < 0.005, "{worst_w}");
}
