//! One camera's synthetic images and per-pixel truth: the flow image as the background seen
//! through the traced rays, `I_flow(p) = I_ref(p − w_ray(p))` (docs/dataset.md section 2), stored in
//! the camera's raw (misaligned) frame, a calibration image of the marker pipe (section 5), and
//! ρ*, `w_ray` and `w` in the aligned frame.

use ndarray::{Array2, Array3};
use rayon::prelude::*;

use super::background::{to_counts, DotBackground};
use super::optics::Optics;
use super::raytrace::{pinhole::PinholeView, CameraView};
use super::scene::Scene;
use crate::error::{Error, Result};
use crate::geometry::{MarkerColor, RayModel};

/// Everything simulated for one camera.
#[derive(Debug, Clone)]
pub struct CameraRender {
    /// The camera's name (its folder).
    pub name: String,
    /// Reference image, stored counts `(H, W)`, raw frame.
    pub reference: Array2<f32>,
    /// Flow frames, stored counts, raw frame (same plume, fresh noise each).
    pub frames: Vec<Array2<f32>>,
    /// Calibration image `(H, W, 3)` 8-bit RGB, raw frame, when the rig has `[alignment]`.
    pub calibration_rgb: Option<Vec<u8>>,
    /// ρ* at aligned pixels, kg/m².
    pub line_integral_kg_m2: Array2<f32>,
    /// `w_ray` at aligned pixels, px, `(H, W, 2)`.
    pub w_ray_px: Array3<f32>,
    /// Measured displacement `w` at aligned reference pixels, px, `(H, W, 2)`.
    pub w_px: Array3<f32>,
    /// Marker centres in the raw image, px (in order of increasing aligned u).
    pub markers_raw_px: Vec<[f64; 2]>,
    /// Marker centres in the aligned frame, px.
    pub markers_aligned_px: Vec<[f64; 2]>,
}

/// Seeds of the images of camera `k`: one pattern per camera, one noise stream per image.
pub(crate) fn seed(scene_seed: u64, k: usize, image: u64) -> u64 {
    scene_seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ ((k as u64 + 1) << 40)
        ^ image.wrapping_mul(0xD1B5_4A32_D192_ED03)
}

/// Renders camera `k` of `scene` through the rays of its rig's model (docs/dataset.md
/// sections 1 and 9). A scene's rig is validated when it is made ([`crate::io::rig`] refuses a
/// pinhole camera without a valid pose); [`try_render_camera`] reports one instead.
pub fn render_camera(scene: &Scene, k: usize) -> CameraRender {
    try_render_camera(scene, k).expect("rig validation refuses pinhole cameras without a valid pose")
}

/// [`render_camera`], or an error naming the camera whose pinhole pose is invalid.
pub fn try_render_camera(scene: &Scene, k: usize) -> Result<CameraRender> {
    let cam = &scene.rig.cameras[k];
    let (w, h) = (scene.width_px, scene.height_px);
    let (n0, g) = scene.optics();
    match scene.rig.rig.model {
        RayModel::Parallel => Ok(render_with(scene, k, &CameraView::new(cam, w, h, n0, g))),
        RayModel::Pinhole => match PinholeView::new(cam, w, h, n0, g) {
            Some(view) => Ok(render_with(scene, k, &view)),
            None => Err(Error::param(
                format!("camera {}", cam.name),
                "no valid pinhole pose (docs/dataset.md section 9)",
            )),
        },
    }
}

/// Renders camera `k` of `scene` through `view`.
fn render_with<V: Optics>(scene: &Scene, k: usize, view: &V) -> CameraRender {
    let cam = &scene.rig.cameras[k];
    let (w, h) = (scene.width_px, scene.height_px);
    let mis = scene.misalignment[k];
    let c = view.centre_px();
    let phantoms = &scene.phantoms;

    // Truth in the aligned frame at integer pixels: ρ* and w_ray first, then w, whose Newton
    // solve starts from the neighbours' slope of w_ray.
    let mut rho = Array2::<f32>::zeros((h, w));
    let mut wr64 = vec![[0.0f64; 2]; w * h];
    rho.as_slice_mut()
        .expect("contiguous")
        .par_chunks_mut(w)
        .zip(wr64.par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, (rho_row, wr_row))| {
            for u in 0..w {
                let (uf, vf) = (u as f64, v as f64);
                if view.meets_support(phantoms, uf, vf) {
                    let r = view.trace(phantoms, uf, vf);
                    rho_row[u] = r.line_integral_kg_m2 as f32;
                    wr_row[u] = r.w_ray_px;
                }
            }
        });
    let mut wm = Array3::<f32>::zeros((h, w, 2));
    wm.as_slice_mut().expect("contiguous").par_chunks_mut(2 * w).enumerate().for_each(|(v, row)| {
        for u in 0..w {
            let (uf, vf) = (u as f64, v as f64);
            if !view.meets_support(phantoms, uf, vf) {
                continue;
            }
            let at = |uu: usize, vv: usize| wr64[vv * w + uu];
            let (u0, u1) = (u.saturating_sub(1), (u + 1).min(w - 1));
            let (v0, v1) = (v.saturating_sub(1), (v + 1).min(h - 1));
            let (du, dv) = ((u1 - u0).max(1) as f64, (v1 - v0).max(1) as f64);
            let g = [
                [(at(u1, v)[0] - at(u0, v)[0]) / du, (at(u, v1)[0] - at(u, v0)[0]) / dv],
                [(at(u1, v)[1] - at(u0, v)[1]) / du, (at(u, v1)[1] - at(u, v0)[1]) / dv],
            ];
            let m = view.solve_w_from(phantoms, [uf, vf], at(u, v), Some(g));
            row[2 * u] = m[0] as f32;
            row[2 * u + 1] = m[1] as f32;
        }
    });
    let wr =
        Array3::from_shape_vec((h, w, 2), wr64.iter().flat_map(|x| [x[0] as f32, x[1] as f32]).collect())
            .expect("h*w*2 values");

    // Images in the raw frame: raw pixel x sees the aligned ray at q(x); the texture, fixed in
    // raw coordinates, moves by w_raw(x) = R(−a)·w_ray_al(q(x))/scale. Without misalignment
    // the aligned grid's w_ray is that field already.
    let bg = DotBackground::new(w, h, 8.0, &scene.pattern, seed(scene.seed, k, 0));
    let reference_i = bg.render(w, h, |_, _| [0.0, 0.0]);
    let flow_i = if mis.is_identity() {
        bg.render(w, h, |u, v| wr64[v * w + u])
    } else {
        bg.render(w, h, |u, v| {
            let q = mis.raw_to_aligned([u as f64, v as f64], c);
            mis.w_to_raw(view.w_ray(phantoms, q[0], q[1]))
        })
    };
    let reference = to_counts(&reference_i, &scene.pattern, seed(scene.seed, k, 1));
    // Field conditions (section 8) change the frames only: the reference was taken before.
    let field = scene.field.applied(&cam.name);
    let geometry = super::field::FrameGeometry { centre_px: c, misalignment: mis };
    // A moved camera sees the background and the plume exactly where its rays now go: the
    // analytic background at the moved positions, the plume traced there (no resampling).
    let moved_i = field.moves().then(|| {
        let w_raw = |s: [f64; 2]| {
            if mis.is_identity() {
                view.w_ray(phantoms, s[0], s[1])
            } else {
                let q = mis.raw_to_aligned(s, c);
                mis.w_to_raw(view.w_ray(phantoms, q[0], q[1]))
            }
        };
        bg.render(w, h, |u, v| geometry.background_shift(&field, [u as f64, v as f64], w_raw))
    });
    let frames = (0..scene.frames)
        .map(|f| {
            let s = seed(scene.seed, k, 2 + f as u64);
            if field.leaves_pixels() {
                to_counts(&flow_i, &scene.pattern, s)
            } else {
                let moved = moved_i.clone().unwrap_or_else(|| flow_i.clone());
                super::field::render_frame(moved, &field, &scene.pattern, s, seed(scene.seed, k, 3_000_000))
            }
        })
        .collect();

    // Markers on the axis row, i − (m−1)/2 spacings from u_c (section 5), drawn where the
    // misaligned camera sees them.
    let (mut markers_raw_px, mut markers_aligned_px) = (Vec::new(), Vec::new());
    let calibration_rgb = scene.rig.alignment.map(|al| {
        let spacing_px = al.marker_spacing_mm / view.s_mm();
        for i in 0..al.markers {
            let q = [c[0] + (i as f64 - (al.markers as f64 - 1.0) / 2.0) * spacing_px, c[1]];
            markers_aligned_px.push(q);
            markers_raw_px.push(mis.aligned_to_raw(q, c));
        }
        let radius_px = 0.5 * scene.marker_diameter_mm / view.s_mm() / mis.scale;
        let grey = to_counts(&reference_i, &scene.pattern, seed(scene.seed, k, 1_000_000));
        let colour: [f64; 3] = match al.marker_color {
            MarkerColor::Green => [0.12, 0.72, 0.18],
            MarkerColor::Dark => [0.02, 0.02, 0.02],
            MarkerColor::Bright => [0.97, 0.97, 0.97],
        };
        calibration(&grey, scene.pattern.full_scale(), &markers_raw_px, radius_px, colour)
    });

    CameraRender {
        name: cam.name.clone(),
        reference,
        frames,
        calibration_rgb,
        line_integral_kg_m2: rho,
        w_ray_px: wr,
        w_px: wm,
        markers_raw_px,
        markers_aligned_px,
    }
}

/// Composites anti-aliased marker discs (coverage by 8×8 supersampling) over the grey
/// texture and returns 8-bit RGB.
fn calibration(
    grey: &Array2<f32>,
    full: f64,
    centres: &[[f64; 2]],
    radius_px: f64,
    colour: [f64; 3],
) -> Vec<u8> {
    let (h, w) = grey.dim();
    let mut rgb = vec![0u8; h * w * 3];
    rgb.par_chunks_mut(3 * w).enumerate().for_each(|(v, row)| {
        for u in 0..w {
            let g = grey[[v, u]] as f64 / full;
            let mut cover = 0.0;
            for m in centres {
                let (du, dv) = (u as f64 - m[0], v as f64 - m[1]);
                if du.abs() > radius_px + 1.0 || dv.abs() > radius_px + 1.0 {
                    continue;
                }
                let mut n = 0;
                for a in 0..8 {
                    for b in 0..8 {
                        let (x, y) = (du + (a as f64 + 0.5) / 8.0 - 0.5, dv + (b as f64 + 0.5) / 8.0 - 0.5);
                        if x * x + y * y <= radius_px * radius_px {
                            n += 1;
                        }
                    }
                }
                cover += n as f64 / 64.0;
            }
            let cover = cover.min(1.0);
            for ch in 0..3 {
                let x = (1.0 - cover) * g + cover * colour[ch];
                row[3 * u + ch] = (255.0 * x).round().clamp(0.0, 255.0) as u8;
            }
        }
    });
    rgb
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The markers drawn into the raw calibration image, found again as green blobs and mapped
    /// by the injected raw → aligned map, land on the axis row at `u_c + (i − 2)·spacing/s`
    /// (section 5): the map is applied in the direction the alignment stage will invert.
    #[test]
    fn calibration_markers_map_onto_the_axis_row() {
        let mut scene = crate::simulate::builtin_scene("lab-pipe").unwrap();
        scene.height_px = 100;
        scene.misalignment[0] =
            crate::simulate::Misalignment { rotation_deg: 0.8, scale: 1.012, shift_px: [3.0, -2.0] };
        let r = render_camera(&scene, 0);
        let rgb = r.calibration_rgb.expect("rig has [alignment]");
        let (w, h) = (scene.width_px, scene.height_px);
        let view = CameraView::new(&scene.rig.cameras[0], w, h, 1.0, 1.0);
        let c = view.centre_px;
        let spacing_px = 50.0 / view.s_mm;
        for i in 0..5 {
            let want = [c[0] + (i as f64 - 2.0) * spacing_px, c[1]];
            let guess = scene.misalignment[0].aligned_to_raw(want, c);
            // Coverage-weighted centroid of the green excess around the guess.
            let (mut m, mut mu, mut mv) = (0.0, 0.0, 0.0);
            for v in 0..h {
                for u in 0..w {
                    if (u as f64 - guess[0]).abs() > 15.0 || (v as f64 - guess[1]).abs() > 15.0 {
                        continue;
                    }
                    let p = &rgb[3 * (v * w + u)..3 * (v * w + u) + 3];
                    let g = (p[1] as f64 - p[0] as f64).max(0.0);
                    m += g;
                    mu += g * u as f64;
                    mv += g * v as f64;
                }
            }
            let raw = [mu / m, mv / m];
            let q = scene.misalignment[0].raw_to_aligned(raw, c);
            assert!(
                (q[0] - want[0]).abs() < 0.1 && (q[1] - want[1]).abs() < 0.1,
                "marker {i}: {q:?} vs {want:?}"
            );
        }
        assert_eq!(r.markers_aligned_px.len(), 5);
    }

    /// A road-rig pinhole scene (docs/dataset.md section 9): every pixel's ρ* is the exact line
    /// integral of the Gaussian column along that pixel's own ray from the pupil, written out
    /// here from the section's ray formula, `A·√(2π)·σ·exp(−b²/2σ²)/|a_xy|` (b the ray's
    /// distance from the column's centre in XY, a its unit direction), not the parallel
    /// model's (which would put every column at the same t and leave out the slant).
    #[test]
    fn pinhole_scene_line_integrals_are_exact_along_each_pixels_ray() {
        use crate::geometry::pinhole::{add, cross, scale};
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenes/road-round-8.toml");
        let (mut scene, _) = crate::simulate::Scene::load(&path).unwrap();
        assert_eq!(scene.rig.rig.model, RayModel::Pinhole);
        scene.height_px = 200;
        let amp = scene.phantoms[0].amplitude_kg_m3();
        assert!(amp < 0.0, "hot exhaust is lighter than the ambient: {amp}");
        let (sigma, c) = (45.0, [60.0, -40.0]);
        let (w, h) = (scene.width_px, scene.height_px);
        for k in [0, 3, 7] {
            let cam = &scene.rig.cameras[k];
            let r = render_camera(&scene, k);
            let (sn, cs) = cam.angle_deg.to_radians().sin_cos();
            let pupil = [3000.0 * cs, 3000.0 * sn, 0.0];
            let d = [-cs, -sn, 0.0];
            let (right, down) = ([0.0, 0.0, 1.0], cross(d, [0.0, 0.0, 1.0]));
            let zi = 16.0 * 5000.0 / (5000.0 - 16.0);
            let peak = amp.abs() * (2.0 * std::f64::consts::PI).sqrt() * sigma * 1e-3;
            let mut worst = 0.0f64;
            for v in 0..h {
                for u in 0..w {
                    let (du, dv) =
                        ((u as f64 - 319.5) * 9.82e-3, (v as f64 - 0.5 * (h as f64 - 1.0)) * 9.82e-3);
                    let a = add(add(scale(d, zi), scale(right, du)), scale(down, dv));
                    let axy = a[0].hypot(a[1]);
                    let la = (axy * axy + a[2] * a[2]).sqrt();
                    let (ox, oy) = (pupil[0] - c[0], pupil[1] - c[1]);
                    let b = (ox * a[1] - oy * a[0]).abs() / axy;
                    let want = amp
                        * (2.0 * std::f64::consts::PI).sqrt()
                        * sigma
                        * (-b * b / (2.0 * sigma * sigma)).exp()
                        * la
                        / axy
                        * 1e-3;
                    let got = r.line_integral_kg_m2[[v, u]] as f64;
                    worst = worst.max((got - want).abs() / peak);
                }
            }
            assert!(worst < 1e-5, "camera {k}: worst ρ* error {worst} of the peak");
            // The principal ray passes through the axis: b is the column's distance from the
            // line of sight through the origin, |t| of its centre.
            let t = -c[0] * sn + c[1] * cs;
            let want0 = amp
                * (2.0 * std::f64::consts::PI).sqrt()
                * sigma
                * (-t * t / (2.0 * sigma * sigma)).exp()
                * 1e-3;
            let v0 = 0.5 * (h as f64 - 1.0);
            let got0 = 0.5
                * (r.line_integral_kg_m2[[v0.floor() as usize, 319]]
                    + r.line_integral_kg_m2[[v0.ceil() as usize, 320]]);
            assert!((got0 as f64 - want0).abs() < 0.02 * peak, "camera {k}: {got0} vs {want0}");
        }
    }
}
