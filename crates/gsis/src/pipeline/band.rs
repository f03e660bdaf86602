//! The image columns a run's reconstruction reads (docs/dataset.md section 1: the slice at Z takes
//! camera k's data at column `u_c + Z/s_k`), so that the costly pixel-scale refinement of
//! `w_ray` is done where it changes the result and nowhere else.
//!
//! A rig that reconstructs a short Z range (the lab pipe's 20 mm are 33 of 640 columns) needs
//! the refined field only in a band of columns; elsewhere the windowed estimate carried to the
//! ray grid is kept for the per-camera outputs. The band is widened by [`MARGIN_PX`] on each
//! side so that the refinement's free edges and the seam with the windowed field lie well away
//! from every column the sinograms sample, and the Poisson solve still runs over the whole
//! image, so ρ* stays one consistent field.

use ndarray::{s, Array3, ArrayView3};

use crate::align::Alignment;
use crate::geometry::{Camera, Grid};

/// Columns added on each side of the sampled band before refining.
pub const MARGIN_PX: usize = 40;
/// Columns at each inner edge of a refined band that are not pasted (the refinement's free
/// boundary is least constrained there).
pub const GUARD_PX: usize = 8;
/// A band wider than this fraction of the image is refined whole.
pub const FULL_FRACTION: f64 = 0.7;

/// Raw-image columns `[start, end)` of a camera to refine for `grid`, or `None` for all of them.
pub(crate) fn refine_columns(
    cam: &Camera,
    grid: &Grid,
    size: (usize, usize),
    al: Option<&Alignment>,
) -> Option<(usize, usize)> {
    let (w, h) = size;
    let [uc, _] = cam.principal_point(w, h);
    let s_mm = cam.object_pixel_mm();
    let z_lo = grid.z0_mm.min(grid.z_mm(grid.nz.saturating_sub(1)));
    let z_hi = grid.z0_mm.max(grid.z_mm(grid.nz.saturating_sub(1)));
    // Aligned columns sampled (linear interpolation reads one more on each side).
    let (a_lo, a_hi) = (uc + z_lo / s_mm - 1.0, uc + z_hi / s_mm + 1.0);
    let corners = [[a_lo, 0.0], [a_lo, h as f64 - 1.0], [a_hi, 0.0], [a_hi, h as f64 - 1.0]];
    let raw_u = corners.map(|q| al.map(|a| a.aligned_to_raw(q)[0]).unwrap_or(q[0]));
    let margin = MARGIN_PX as f64;
    let lo = raw_u.iter().copied().fold(f64::INFINITY, f64::min).floor() - margin;
    let hi = raw_u.iter().copied().fold(f64::NEG_INFINITY, f64::max).ceil() + 1.0 + margin;
    let (start, end) = (lo.max(0.0) as usize, (hi.min(w as f64).max(0.0)) as usize);
    if end <= start || (end - start) as f64 >= FULL_FRACTION * w as f64 {
        return None;
    }
    Some((start, end))
}

/// The part `(u0, u1, v0, v1)` (raw pixels, half-open) of a camera's image that the
/// reconstruction reads: the columns of the reconstructed Z range (plus one for the
/// interpolation) by the rows of the reconstruction disc.
pub(crate) fn plume_window(
    cam: &Camera,
    grid: &Grid,
    size: (usize, usize),
    al: Option<&Alignment>,
) -> (usize, usize, usize, usize) {
    let (w, h) = size;
    let [uc, vc] = cam.principal_point(w, h);
    let s_mm = cam.object_pixel_mm();
    let z_lo = grid.z0_mm.min(grid.z_mm(grid.nz.saturating_sub(1)));
    let z_hi = grid.z0_mm.max(grid.z_mm(grid.nz.saturating_sub(1)));
    let r_px = grid.diameter_mm / 2.0 / s_mm;
    let (a_lo, a_hi) = (uc + z_lo / s_mm - 1.0, uc + z_hi / s_mm + 1.0);
    let corners = [[a_lo, vc - r_px], [a_lo, vc + r_px], [a_hi, vc - r_px], [a_hi, vc + r_px]];
    let raw = corners.map(|q| al.map(|a| a.aligned_to_raw(q)).unwrap_or(q));
    let lo = |k: usize| raw.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
    let hi = |k: usize, n: usize| {
        (raw.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max).ceil() + 1.0).clamp(0.0, n as f64)
            as usize
    };
    (lo(0).min(w), hi(0, w), lo(1).min(h), hi(1, h))
}

/// Pastes a refinement of columns `[start, end)` into the full field, leaving out
/// [`GUARD_PX`] columns at each edge that is not the image's own.
pub(crate) fn paste(full: &mut Array3<f32>, band: ArrayView3<f32>, start: usize) {
    let w = full.dim().1;
    let end = start + band.dim().1;
    let from = if start == 0 { 0 } else { GUARD_PX };
    let to = if end == w { band.dim().1 } else { band.dim().1.saturating_sub(GUARD_PX) };
    if to > from {
        full.slice_mut(s![.., start + from..start + to, ..]).assign(&band.slice(s![.., from..to, ..]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn camera(object_pixel_mm: f64) -> Camera {
        let text = format!(
            "[[camera]]\nname = \"c\"\nangle_deg = 90.0\nfocal_length_mm = 16.0\npixel_pitch_um = 10.0\n\
             distance_to_axis_mm = 1000.0\naxis_to_background_mm = 800.0\nobject_pixel_mm = {object_pixel_mm}\n"
        );
        crate::io::rig::parse_rig(&text, Path::new("rig.toml")).unwrap().rig.cameras.remove(0)
    }

    fn grid(z0_mm: f64, nz: usize) -> Grid {
        Grid { voxel_mm: 0.5, n: 120, diameter_mm: 60.0, z0_mm, dz_mm: 0.5, nz }
    }

    #[test]
    fn band_covers_the_sampled_columns_plus_the_margin() {
        // s = 0.5 mm, Z from −10 to +10 mm: columns u_c ± 20 = 299.5 … 339.5 of a 640-wide image.
        let cam = camera(0.5);
        let (a, b) = refine_columns(&cam, &grid(-10.0, 41), (640, 480), None).unwrap();
        let m = MARGIN_PX as f64;
        let (a, b) = (a as f64, b as f64);
        // The sampled columns, one more each side for interpolation, then the margin; at most
        // one column more for rounding (`b` is exclusive).
        assert!(a <= 299.5 - 1.0 - m && a >= 299.5 - 2.0 - m, "{a}");
        assert!(b >= 339.5 + 2.0 + m && b <= 339.5 + 3.0 + m, "{b}");
        // A volume over most of the image is refined whole.
        assert!(refine_columns(&cam, &grid(-150.0, 601), (640, 480), None).is_none());
    }

    #[test]
    fn a_rotated_camera_widens_the_band_by_its_tilt_over_the_rows() {
        let cam = camera(0.5);
        let g = grid(-10.0, 41);
        let (a0, b0) = refine_columns(&cam, &g, (640, 480), None).unwrap();
        let mut al = Alignment::identity(&cam, 640, 480);
        al.rotation_deg = 2.0;
        let (a, b) = refine_columns(&cam, &g, (640, 480), Some(&al)).unwrap();
        // Rows ±239.5 px from the centre at 2° move the column by up to 239.5·sin 2° ≈ 8.4 px.
        let tilt = 239.5 * 2f64.to_radians().sin();
        assert!((a0 as f64 - a as f64 - tilt).abs() <= 1.5, "{a0} {a}");
        assert!((b as f64 - b0 as f64 - tilt).abs() <= 1.5, "{b0} {b}");
    }

    #[test]
    fn paste_keeps_the_guard_columns_of_the_window_field() {
        let mut full = Array3::<f32>::zeros((4, 100, 2));
        let band = Array3::<f32>::ones((4, 30, 2));
        paste(&mut full, band.view(), 20);
        assert_eq!(full[[0, 20 + GUARD_PX - 1, 0]], 0.0);
        assert_eq!(full[[0, 20 + GUARD_PX, 0]], 1.0);
        assert_eq!(full[[3, 50 - GUARD_PX - 1, 1]], 1.0);
        assert_eq!(full[[3, 50 - GUARD_PX, 1]], 0.0);
        let mut full = Array3::<f32>::zeros((4, 100, 2));
        paste(&mut full, band.view(), 0);
        assert_eq!(full[[0, 0, 0]], 1.0);
    }
}
