//! Checks of the pinhole tracer against closed forms it does not compute: a Gaussian blob's
//! line integral and first-order background displacement along an arbitrary straight ray, and
//! the parallel tracer in the limit of docs/dataset.md section 9 (Z_CM → ∞ at fixed s).

use super::*;
use crate::geometry::pinhole::{add, cross, norm};
use crate::io::rig::parse_rig;
use crate::simulate::phantom::{Blob, Jet, Profile};
use crate::simulate::raytrace::{self, CameraView};
use std::path::Path;

const N0: f64 = 1.000_27;
const G: f64 = 2.26e-4;

fn camera(angle_deg: f64, zcm: f64, zmb: f64, focal_mm: f64, extra: &str) -> Camera {
    let text = format!(
        "[rig]\nmodel = \"pinhole\"\n[[camera]]\nname = \"c\"\nangle_deg = {angle_deg}\nfocal_length_mm = {focal_mm}\n\
         pixel_pitch_um = 9.82\ndistance_to_axis_mm = {zcm}\naxis_to_background_mm = {zmb}\n{extra}"
    );
    parse_rig(&text, Path::new("rig.toml")).unwrap().rig.cameras.remove(0)
}

fn blob(amp: f64, centre: [f64; 3], sigma: f64) -> Phantom {
    Phantom::Blob(Blob {
        delta_density_kg_m3: amp,
        centre_mm: centre,
        sigma_mm: [sigma; 3],
        angle_deg: 0.0,
        co2_fraction: None,
        temperature_c: None,
    })
}

/// The ray of pixel (u, v) written out from section 9 in the test's own terms, for a camera
/// at its nominal pose: C = Z_CM(cos θ, sin θ, 0), d = −(cos θ, sin θ, 0), r = +Z, e = d × r.
fn ray_by_hand(theta_deg: f64, zcm: f64, zcb: f64, f: f64, u: f64, v: f64) -> ([f64; 3], [f64; 3], f64) {
    let (s, c) = theta_deg.to_radians().sin_cos();
    let d = [-c, -s, 0.0];
    let r = [0.0, 0.0, 1.0];
    let e = cross(d, r);
    let zi = f * zcb / (zcb - f);
    let p = 9.82e-3;
    let dv = add(add(scale(d, zi), scale(r, (u - 319.5) * p)), scale(e, (v - 239.5) * p));
    let a = scale(dv, 1.0 / norm(dv));
    (scale([c, s, 0.0], zcm), a, zcb / dot(a, d))
}

#[test]
fn gaussian_blob_line_integral_and_displacement_match_closed_forms() {
    // A round hot blob (σ 45 mm) 72 mm off the axis, seen 3 m away with the background 2 m
    // beyond, through pixels far from the principal point.
    let (sigma, amp, centre) = (45.0, -0.3, [50.0, -52.0, 8.0]);
    let phantoms = [blob(amp, centre, sigma)];
    for theta in [20.0, 90.0, 160.0] {
        let cam = camera(theta, 3000.0, 2000.0, 16.0, "");
        let view = PinholeView::new(&cam, 640, 480, N0, G).unwrap();
        for (u, v) in [(330.0, 210.0), (300.0, 260.0), (326.0, 239.5), (319.5, 200.0)] {
            let (o, a, lb) = ray_by_hand(theta, 3000.0, 5000.0, 16.0, u, v);
            let lc = dot(sub(centre, o), a);
            let b = sub(add(o, scale(a, lc)), centre);
            let b2 = dot(b, b);
            let gauss =
                amp * (2.0 * std::f64::consts::PI).sqrt() * sigma * (-b2 / (2.0 * sigma * sigma)).exp();
            // ∫Δρ dl = A·√(2π)·σ·exp(−b²/2σ²) (kg/m³·mm → kg/m²: 1e-3).
            let got = trace(&view, &phantoms, u, v);
            let want_rho = gauss * 1e-3;
            assert!(
                (got.line_integral_kg_m2 - want_rho).abs() < 1e-9 * want_rho.abs().max(1e-6) + 1e-12,
                "θ {theta} ({u}, {v}): ρ* {} vs {want_rho}",
                got.line_integral_kg_m2
            );
            // ∇⊥Δρ = −(b/σ²)·Δρ along the ray, so ∫(L_B − l)∇⊥Δρ dl = −(b/σ²)·(L_B − l_c)·gauss
            // exactly (the odd part integrates to zero): δ in mm at the background.
            let delta = scale(b, -(G / N0) * (lb - lc) * gauss / (sigma * sigma));
            // The deflected ray's background point, seen from the pupil: to first order in δ,
            // Δ_px is the pixel of P_B + δ minus the pixel's own position.
            let pb = add(o, scale(a, lb));
            let q = view.camera.pixel_of(add(pb, delta)).unwrap();
            let want = [-(q[0] - u), -(q[1] - v)];
            let size = want[0].hypot(want[1]);
            assert!(size > 0.01, "the case must deflect: {size} px");
            for i in 0..2 {
                assert!(
                    (got.w_ray_px[i] - want[i]).abs() < 1e-4 * size + 1e-9,
                    "θ {theta} ({u}, {v}) [{i}]: {:?} vs {want:?}",
                    got.w_ray_px
                );
            }
        }
    }
}

#[test]
fn far_cameras_at_fixed_object_pixel_trace_as_the_parallel_model() {
    // A Gaussian jet on the axis (σ ≈ 20 mm); at fixed s = 1.2 mm and Z_MB = 2000 mm, the
    // pinhole tracer's ρ* and w_ray tend to the parallel tracer's as Z_CM grows.
    let jet = Phantom::Jet(Jet {
        profile: Profile::Gaussian,
        delta_density_kg_m3: 0.4,
        radius_mm: 24.0,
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
    });
    let phantoms = [jet];
    let (s_mm, zmb, pitch_mm) = (1.2, 2000.0, 9.82e-3);
    let mut last = f64::INFINITY;
    for zcm in [3e3, 3e4, 3e5] {
        let zi = pitch_mm * zcm / s_mm;
        let zcb = zcm + zmb;
        let f = zi * zcb / (zcb + zi);
        let cam = camera(70.0, zcm, zmb, f, "");
        let par = CameraView::new(&cam, 640, 480, N0, G);
        let pin = PinholeView::new(&cam, 640, 480, N0, G).unwrap();
        let mut worst = 0.0f64;
        for (u, v) in [(330.0, 225.0), (319.5, 255.0), (340.0, 250.0)] {
            let a = raytrace::trace(&par, &phantoms, u, v);
            let b = trace(&pin, &phantoms, u, v);
            let scale_w = a.w_ray_px[0].hypot(a.w_ray_px[1]);
            assert!(scale_w > 0.05, "{scale_w}");
            worst = worst
                .max((a.line_integral_kg_m2 - b.line_integral_kg_m2).abs() / a.line_integral_kg_m2.abs())
                .max((a.w_ray_px[0] - b.w_ray_px[0]).abs() / scale_w)
                .max((a.w_ray_px[1] - b.w_ray_px[1]).abs() / scale_w);
        }
        // The difference falls as 1/Z_CM: below 2 % at 3 m, a tenth of it at each decade.
        assert!(worst < 0.02 * 3e3 / zcm, "Z_CM {zcm}: {worst}");
        assert!(worst < last);
        last = worst;
    }
}

#[test]
fn the_lever_arm_grows_with_the_plume_offset_toward_the_camera() {
    // A thin blob (σ 5 mm) on the line of sight of the principal ray, 60 mm nearer the camera
    // than the axis: the displacement scales with (L_B − l) = Z_MB + 60 over Z_MB, while the
    // blob also looks bigger by Z_CM/(Z_CM − 60), which changes ∂/∂v of ρ*, not δ.
    let cam = camera(0.0, 3000.0, 2000.0, 16.0, "");
    let view = PinholeView::new(&cam, 640, 480, N0, G).unwrap();
    let at = |x: f64| {
        let ph = [blob(0.5, [x, 0.0, 0.0], 5.0)];
        // The pixel whose ray passes 5 mm beside the blob's centre, at its depth.
        let depth = 3000.0 - x;
        let dv = 5.0 / view.camera.pixel_at_depth_mm(depth);
        trace(&view, &ph, 319.5, 239.5 + dv).w_ray_px[1]
    };
    let ratio = at(60.0) / at(0.0);
    assert!((ratio - 2060.0 / 2000.0).abs() < 1e-3, "{ratio}");
}
