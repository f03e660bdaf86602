//! Filling the missing wedge of a few-view sinogram (after the paper's angle interpolation,
//! Sect. 2.6.3): views spaced more than a given angle apart on the 180° circle of parallel
//! projections (`p(θ + 180°, t) = p(θ, −t)`) get extra views, linear in angle between the two
//! measured ones that bound the gap; the measured views are kept as they are.
//!
//! Why: six views over 100° leave an 80° wedge without data; any solver then smears a round
//! plume along the mean viewing direction (paths along it too long, peaks too low). A plume
//! whose projections change smoothly with angle is told so by the filled views.

use ndarray::{Array2, ArrayView2};

use super::geometry::Geometry;
use crate::error::Result;

/// A view to add: its angle (degrees) and the two measured views `(k, mirrored, weight)`
/// that it blends.
pub type FilledView = (f64, [(usize, bool, f64); 2]);

/// Angles (degrees) of the views to add so that no gap between neighbouring views on the
/// circle of directions (measured views and their mirrors at θ + 180°) exceeds `max_gap_deg`,
/// each with the two bounding views `(k, flipped, weight)`: the projection there is
/// `Σ weight·p_k(±t)`. Empty when the views are spread closely enough already.
pub fn fill_plan(angles_deg: &[f64], max_gap_deg: f64) -> Vec<FilledView> {
    if angles_deg.len() < 2 || !(max_gap_deg > 0.0) {
        return Vec::new();
    }
    let mut pts: Vec<(f64, usize, bool)> = Vec::new();
    for (k, a) in angles_deg.iter().enumerate() {
        pts.push((a.rem_euclid(360.0), k, false));
        pts.push(((a + 180.0).rem_euclid(360.0), k, true));
    }
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::new();
    // Only the gaps that start in [0, 180) are filled: the others are their mirrors.
    for i in 0..pts.len() {
        let lo = pts[i];
        let hi = pts[(i + 1) % pts.len()];
        let span = (hi.0 - lo.0).rem_euclid(360.0);
        if lo.0 >= 180.0 || span <= max_gap_deg * (1.0 + 1e-9) {
            continue;
        }
        let parts = (span / max_gap_deg).ceil() as usize;
        for j in 1..parts {
            let w = j as f64 / parts as f64;
            out.push((lo.0 + w * span, [(lo.1, lo.2, 1.0 - w), (hi.1, hi.2, w)]));
        }
    }
    out
}

/// The geometry with the filled views of [`fill_plan`] appended after the measured ones, and
/// the sinogram of that geometry for `sino` (`(views, bins)` of `geom`); `None` when nothing
/// is to be filled.
pub fn fill_geometry(geom: &Geometry, max_gap_deg: f64) -> Result<Option<Geometry>> {
    let plan = fill_plan(&geom.angles_deg, max_gap_deg);
    if plan.is_empty() {
        return Ok(None);
    }
    let mut angles = geom.angles_deg.clone();
    angles.extend(plan.iter().map(|p| p.0));
    Geometry::new(angles, geom.bins, geom.pixel_mm, geom.n, geom.voxel_mm, geom.diameter_mm).map(Some)
}

/// Centre of mass `(X, Y)` of the slice in bins, from the first moments of the views
/// (`t̄_k = −X sin θ_k + Y cos θ_k` holds exactly for every view of any slice), by least
/// squares; `(0, 0)` when the views are empty or all parallel.
fn centroid_bins(sino: ArrayView2<f32>, angles_deg: &[f64]) -> (f64, f64) {
    let bins = sino.ncols();
    let mid = (bins as f64 - 1.0) / 2.0;
    // Normal equations of Σ m_k·(t̄_k − (−X s_k + Y c_k))², weighted by each view's |mass|.
    let (mut a11, mut a12, mut a22, mut r1, mut r2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (row, a) in sino.outer_iter().zip(angles_deg) {
        let m: f64 = row.iter().map(|&v| v as f64).sum();
        if m.abs() < 1e-30 {
            continue;
        }
        let t: f64 = row.iter().enumerate().map(|(j, &v)| v as f64 * (j as f64 - mid)).sum::<f64>() / m;
        let (sn, cs) = a.to_radians().sin_cos();
        let w = m.abs();
        let (gx, gy) = (-sn, cs);
        a11 += w * gx * gx;
        a12 += w * gx * gy;
        a22 += w * gy * gy;
        r1 += w * gx * t;
        r2 += w * gy * t;
    }
    let det = a11 * a22 - a12 * a12;
    if !(det.abs() > 1e-9 * (a11 * a22).max(1e-300)) {
        return (0.0, 0.0);
    }
    ((a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det)
}

/// `sino` (`(views, bins)`, measured angles `angles_deg`) with the filled views of
/// [`fill_plan`] appended as further rows. Each filled view blends its two bounding views
/// after shifting them so that the slice's centre of mass projects where it must at the new
/// angle: a plume off the axis then moves across the wedge instead of appearing twice.
pub fn fill_sinogram(sino: ArrayView2<f32>, angles_deg: &[f64], max_gap_deg: f64) -> Array2<f32> {
    let plan = fill_plan(angles_deg, max_gap_deg);
    let (views, bins) = sino.dim();
    let mut out = Array2::<f32>::zeros((views + plan.len(), bins));
    out.slice_mut(ndarray::s![..views, ..]).assign(&sino);
    let (cx, cy) = centroid_bins(sino, angles_deg);
    let proj_c = |a: f64| {
        let (sn, cs) = a.to_radians().sin_cos();
        -cx * sn + cy * cs
    };
    let mid = (bins as f64 - 1.0) / 2.0;
    // p_k(±t) at bin position f (fractional), 0 beyond the detector.
    let sample = |k: usize, flip: bool, f: f64| -> f64 {
        let f = if flip { 2.0 * mid - f } else { f };
        if f < 0.0 || f > (bins - 1) as f64 {
            return 0.0;
        }
        let i = (f as usize).min(bins.saturating_sub(2));
        let a = f - i as f64;
        if i + 1 >= bins {
            return sino[[k, i]] as f64;
        }
        (1.0 - a) * sino[[k, i]] as f64 + a * sino[[k, i + 1]] as f64
    };
    for (i, (angle, src)) in plan.iter().enumerate() {
        let tc = proj_c(*angle);
        for j in 0..bins {
            let mut v = 0.0f64;
            for &(k, flip, w) in src {
                // The source view's own centre: its angle, plus 180° when mirrored.
                let a_src = angles_deg[k] + if flip { 180.0 } else { 0.0 };
                let shift = proj_c(a_src) - tc;
                // `shift` is along the source's own (mirrored) t; `sample` mirrors.
                v += w * sample(k, flip, j as f64 + shift);
            }
            out[[views + i, j]] = v as f32;
        }
    }
    out
}
