//! Checks of the pinhole rays against the geometry of docs/dataset.md sections 1 and 9 worked
//! out by hand: where the principal ray goes, the plane of a column's rays, the parallel limit,
//! the roll, and full poses equal to the nominal one.

use super::*;
use crate::io::rig::parse_rig;
use std::path::Path;

fn camera(angle_deg: f64, zcm: f64, zmb: f64, focal_mm: f64, extra: &str) -> Camera {
    let text = format!(
        "[rig]\nmodel = \"pinhole\"\n[[camera]]\nname = \"c\"\nangle_deg = {angle_deg}\nfocal_length_mm = {focal_mm}\n\
         pixel_pitch_um = 9.82\ndistance_to_axis_mm = {zcm}\naxis_to_background_mm = {zmb}\n{extra}"
    );
    parse_rig(&text, Path::new("rig.toml")).unwrap().rig.cameras.remove(0)
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol)
}

#[test]
fn principal_ray_meets_the_world_axis_at_the_nominal_pose() {
    for angle in [20.0, 75.0, 160.0, -35.0] {
        let cam = camera(angle, 3000.0, 2000.0, 16.0, "");
        let p = PinholeCamera::new(&cam, 640, 480).unwrap();
        let ray = p.ray(319.5, 239.5);
        // The pupil stands 3000 mm from the axis in the XY plane: 3000 mm on, the ray is at O.
        assert!(close(ray.at(3000.0), [0.0, 0.0, 0.0], 1e-9), "{angle}: {:?}", ray.at(3000.0));
        assert!((ray.nearest_axis_length_mm() - 3000.0).abs() < 1e-9);
        // And it reaches the background, 2000 mm beyond the axis, at its full length.
        assert!((ray.background_length_mm - 5000.0).abs() < 1e-9);
    }
}

#[test]
fn rays_of_the_reference_column_lie_in_the_plane_z0() {
    let cam = camera(50.0, 3000.0, 2000.0, 16.0, "");
    let p = PinholeCamera::new(&cam, 640, 480).unwrap();
    for v in [0.0, 100.0, 239.5, 479.0] {
        let ray = p.ray(319.5, v);
        for l in [0.0, 1000.0, 3000.0, 5000.0] {
            assert!(ray.at(l)[2].abs() < 1e-12, "v {v}, l {l}: Z = {}", ray.at(l)[2]);
        }
    }
    // Any other column's rays leave the plane, growing in Z with u (u along +Z).
    let ray = p.ray(400.0, 239.5);
    assert!(ray.at(3000.0)[2] > 0.0);
}

#[test]
fn large_distance_at_fixed_object_pixel_gives_the_parallel_rays() {
    // Section 1: pixel (u, v) sees the ray along d = −(cos θ, sin θ, 0) through the point of
    // the axis plane with Z = (u − u_c)·s and t = (v − v_c)·s, t along e_t = (−sin θ, cos θ, 0).
    let (theta, s_mm, zmb, pitch_mm) = (35.0f64, 0.6, 800.0, 9.82e-3);
    let (st, ct) = theta.to_radians().sin_cos();
    let d_par = [-ct, -st, 0.0];
    let e_t = [-st, ct, 0.0];
    let mut last = f64::INFINITY;
    for zcm in [1e4, 1e5, 1e6] {
        // The focal length that keeps s = pitch·Z_CM/Z_i fixed.
        let zi = pitch_mm * zcm / s_mm;
        let zcb = zcm + zmb;
        let f = zi * zcb / (zcb + zi);
        let cam = camera(theta, zcm, zmb, f, "");
        let p = PinholeCamera::new(&cam, 640, 480).unwrap();
        let (mut point_mm, mut angle) = (0.0f64, 0.0f64);
        for (u, v) in [(0.0, 0.0), (639.0, 479.0), (100.0, 400.0), (319.5, 239.5)] {
            let ray = p.ray(u, v);
            // Where the ray crosses the plane through the axis perpendicular to d.
            let l = zcm / dot(ray.direction, d_par);
            let x = ray.at(l);
            let want = add(scale(e_t, (v - 239.5) * s_mm), [0.0, 0.0, (u - 319.5) * s_mm]);
            point_mm = point_mm.max(norm(sub(x, want)));
            angle = angle.max(norm(sub(ray.direction, d_par)));
        }
        // The rays cross the axis plane at section 1's points; their directions tend to d as
        // the field's half-width over Z_CM (400 px · 0.6 mm / Z_CM).
        assert!(point_mm < 1e-9 * zcm, "Z_CM {zcm}: {point_mm} mm");
        assert!(angle < 1.01 * 240.0 / zcm && angle < last / 9.0, "Z_CM {zcm}: {angle}");
        last = angle;
    }
}

#[test]
fn roll_turns_the_image_axes_counter_clockwise_seen_from_behind() {
    let nominal = PinholeCamera::new(&camera(60.0, 3000.0, 2000.0, 16.0, ""), 640, 480).unwrap();
    let rolled =
        PinholeCamera::new(&camera(60.0, 3000.0, 2000.0, 16.0, "roll_deg = 90.0"), 640, 480).unwrap();
    // Seen from behind, image right is r and image up is −e; a quarter turn counter-clockwise
    // brings right to up: the rolled r is the nominal −e, the rolled e the nominal r.
    assert!(close(rolled.r, scale(nominal.e, -1.0), 1e-12));
    assert!(close(rolled.e, nominal.r, 1e-12));
    let a = rolled.ray(329.5, 239.5);
    let b = nominal.ray(319.5, 229.5);
    assert!(close(a.direction, b.direction, 1e-12));
    // 30°: r turns by 30° toward up, and e stays d × r.
    let r30 = PinholeCamera::new(&camera(60.0, 3000.0, 2000.0, 16.0, "roll_deg = 30.0"), 640, 480).unwrap();
    let (s, c) = 30f64.to_radians().sin_cos();
    assert!(close(r30.r, add(scale(nominal.r, c), scale(nominal.e, -s)), 1e-12));
    assert!(close(r30.e, cross(r30.d, r30.r), 1e-12));
}

#[test]
fn full_pose_equal_to_the_nominal_gives_the_same_rays() {
    let theta = 110.0f64;
    let (st, ct) = theta.to_radians().sin_cos();
    let extra = format!(
        "position_mm = [{}, {}, 0.0]\nlook_at_mm = [0.0, 0.0, 0.0]\nroll_deg = 0.0\n",
        3000.0 * ct,
        3000.0 * st
    );
    let a = PinholeCamera::new(&camera(theta, 3000.0, 2000.0, 16.0, ""), 640, 480).unwrap();
    let b = PinholeCamera::new(&camera(theta, 3000.0, 2000.0, 16.0, &extra), 640, 480).unwrap();
    for (u, v) in [(0.0, 0.0), (639.0, 10.0), (319.5, 239.5)] {
        let (ra, rb) = (a.ray(u, v), b.ray(u, v));
        assert!(close(ra.origin_mm, rb.origin_mm, 1e-9) && close(ra.direction, rb.direction, 1e-12));
        assert!((ra.background_length_mm - rb.background_length_mm).abs() < 1e-9);
    }
    assert!((b.axis_distance_mm().unwrap() - 3000.0).abs() < 1e-9);
}

#[test]
fn a_moved_camera_sees_its_look_at_point_on_its_principal_pixel() {
    let extra = "position_mm = [2900.0, 300.0, 150.0]\nlook_at_mm = [10.0, -20.0, 40.0]\nroll_deg = 5.0\n";
    let p = PinholeCamera::new(&camera(0.0, 3000.0, 2000.0, 16.0, extra), 640, 480).unwrap();
    let ray = p.ray(319.5, 239.5);
    let to = sub([10.0, -20.0, 40.0], [2900.0, 300.0, 150.0]);
    assert!(close(ray.direction, scale(to, 1.0 / norm(to)), 1e-12));
    // pixel_of inverts ray.
    for (u, v) in [(12.0, 400.0), (600.0, 3.0)] {
        let q = p.pixel_of(p.ray(u, v).at(2500.0)).unwrap();
        assert!((q[0] - u).abs() < 1e-9 && (q[1] - v).abs() < 1e-9);
    }
    // Background pixel: pitch·Z_CB/Z_i with Z_i = f·Z_CB/(Z_CB − f).
    let zi = 16.0 * 5000.0 / (5000.0 - 16.0);
    assert!((p.background_pixel_mm() - 9.82e-3 * 5000.0 / zi).abs() < 1e-15);
}

#[test]
fn a_camera_looking_along_the_axis_is_refused() {
    let text =
        "[rig]\nmodel = \"pinhole\"\n[[camera]]\nname = \"up\"\nangle_deg = 0.0\nfocal_length_mm = 16.0\n\
                pixel_pitch_um = 9.82\ndistance_to_axis_mm = 3000.0\naxis_to_background_mm = 2000.0\n\
                position_mm = [0.0, 0.0, -3000.0]\nlook_at_mm = [0.0, 0.0, 0.0]\n";
    let e = parse_rig(text, Path::new("rig.toml")).unwrap_err().to_string();
    assert!(e.contains("rig.toml") && e.contains("camera[0] (up).look_at_mm") && e.contains("axis"), "{e}");
}
