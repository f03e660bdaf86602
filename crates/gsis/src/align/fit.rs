//! Least-squares similarity (Umeyama's closed form, in 2-D as complex numbers) that puts the
//! marker centroids on the axis row `v = v_c` at the rig's spacing (docs/dataset.md section 5).

use super::{Alignment, MAX_RESIDUAL_PX, MAX_ROTATION_DEG, MAX_SCALE_ERROR};
use crate::align::{Error, Result};
use crate::geometry::{AlignmentSpec, Camera};

/// Fits the raw → aligned similarity of `camera` (images `width × height`) to the marker
/// centroids `markers` (raw pixels, any order; numbered by increasing u). Marker `i` targets
/// `(u_c + (i − (m−1)/2)·spacing/s, v_c)`. Errors (naming the camera): a marker count other than
/// `spec.markers`, a residual over [`MAX_RESIDUAL_PX`] (markers off the expected line or
/// spacing), a rotation over 45° or a scale off by more than 5 %.
pub fn fit(
    markers: &[[f64; 2]],
    camera: &Camera,
    width: usize,
    height: usize,
    spec: &AlignmentSpec,
) -> Result<Alignment> {
    let stage = format!("align ({})", camera.name);
    let m = spec.markers;
    if markers.len() != m {
        return Err(Error::stage(stage, format!("found {} markers, the rig configures {m}", markers.len())));
    }
    if m < 2 {
        return Err(Error::param("alignment.markers", format!("{m} markers cannot fix a similarity")));
    }
    if markers.iter().any(|p| !(p[0].is_finite() && p[1].is_finite())) {
        return Err(Error::stage(stage, "a marker centroid is not finite"));
    }
    let s_mm = camera.object_pixel_mm();
    if !(spec.marker_spacing_mm > 0.0 && s_mm > 0.0) {
        return Err(Error::param(
            "alignment.marker_spacing_mm",
            format!("{} mm is not positive", spec.marker_spacing_mm),
        ));
    }
    let mut raw = markers.to_vec();
    raw.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let centre = camera.principal_point(width, height);
    let spacing_px = spec.marker_spacing_mm / s_mm;
    // Relative to the centre c: Y_i = z·X_i + t, z = scale·e^{ia}, all as complex (u + iv).
    let xs: Vec<[f64; 2]> = raw.iter().map(|p| [p[0] - centre[0], p[1] - centre[1]]).collect();
    let ys: Vec<[f64; 2]> = (0..m).map(|i| [(i as f64 - (m as f64 - 1.0) / 2.0) * spacing_px, 0.0]).collect();
    let mean = |a: &[[f64; 2]]| {
        let n = a.len() as f64;
        [a.iter().map(|p| p[0]).sum::<f64>() / n, a.iter().map(|p| p[1]).sum::<f64>() / n]
    };
    let (mx, my) = (mean(&xs), mean(&ys));
    let (mut num_re, mut num_im, mut den) = (0.0, 0.0, 0.0);
    for (x, y) in xs.iter().zip(&ys) {
        let (a, b) = (x[0] - mx[0], x[1] - mx[1]);
        let (c, d) = (y[0] - my[0], y[1] - my[1]);
        // (c + id)·conj(a + ib)
        num_re += c * a + d * b;
        num_im += d * a - c * b;
        den += a * a + b * b;
    }
    if !(den > 0.0) {
        return Err(Error::stage(stage, "all markers coincide"));
    }
    let (zr, zi) = (num_re / den, num_im / den);
    let t = [my[0] - (zr * mx[0] - zi * mx[1]), my[1] - (zi * mx[0] + zr * mx[1])];
    let scale = zr.hypot(zi);
    let rotation_deg = zi.atan2(zr).to_degrees();
    let residuals: Vec<f64> = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| {
            let q = [zr * x[0] - zi * x[1] + t[0], zi * x[0] + zr * x[1] + t[1]];
            (q[0] - y[0]).hypot(q[1] - y[1])
        })
        .collect();
    let rms = (residuals.iter().map(|r| r * r).sum::<f64>() / m as f64).sqrt();
    if rotation_deg.abs() > MAX_ROTATION_DEG {
        return Err(Error::stage(
            stage,
            format!("rotation {rotation_deg:.2}° exceeds {MAX_ROTATION_DEG}° (check z_axis_in_image)"),
        ));
    }
    if (scale - 1.0).abs() > MAX_SCALE_ERROR {
        return Err(Error::stage(
            stage,
            format!("scale {scale:.4} is off by more than 5 % (check pixel_pitch_um, distances, marker_spacing_mm)"),
        ));
    }
    let worst = residuals.iter().cloned().fold(0.0, f64::max);
    if worst > MAX_RESIDUAL_PX {
        return Err(Error::stage(
            stage,
            format!(
                "marker residual {worst:.2} px exceeds {MAX_RESIDUAL_PX} px: markers off the expected line or \
                 spacing (residuals {residuals:.2?})"
            ),
        ));
    }
    Ok(Alignment {
        camera: camera.name.clone(),
        rotation_deg,
        scale,
        shift_px: t,
        marker_residual_px: rms,
        marker_residuals_px: residuals,
        markers_px: raw,
        centre_px: centre,
    })
}
