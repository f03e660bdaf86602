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
use crate::tomo::Result;

/// A view to add: its angle (degrees) and the two measured views `(k, mirrored, weight)`
/// that it blends.
pub type FilledView = (f64, [(usize, bool, f64); 2]);

/// Angles (degrees) of the views to add so that no gap between neighbouring views on the
/// circle of directions (measured views and their mirrors at θ + 180°) exceeds `max_gap_deg`,
/// each with the two bounding views `(k, flipped, weight)`: the projection there is
/// `Σ weight·p_k(±t)`. Empty when the views are spread closely enough already.
pub(crate) fn fill_plan(angles_deg: &[f64], max_gap_deg: f64) -> Vec<FilledView> {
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

/// The geometry with the filled views of `fill_plan` appended after the measured ones, and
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
    centroid_bins_over(sino, angles_deg, false)
}

/// The run of bins above [`MOMENT_LEVEL`] of a view's peak that holds the peak, `[lo, hi]`,
/// with the peak (signed); `None` for an empty view.
fn peak_run(row: ndarray::ArrayView1<f32>) -> Option<(usize, usize, f64)> {
    let peak = row.iter().fold(0.0f32, |m, &v| if v.abs() > m.abs() { v } else { m }) as f64;
    if peak == 0.0 {
        return None;
    }
    let top = row.iter().position(|&v| v as f64 == peak)?;
    let above = |j: usize| row[j] as f64 / peak > MOMENT_LEVEL;
    let (mut lo, mut hi) = (top, top);
    while lo > 0 && above(lo - 1) {
        lo -= 1;
    }
    while hi + 1 < row.len() && above(hi + 1) {
        hi += 1;
    }
    Some((lo, hi, peak))
}

/// [`centroid_bins`], each view's first moment over all its bins, or (`in_run`) over its
/// [`peak_run`] only: a measured ρ* carries a baseline of a few per cent of its peak far out
/// (the Poisson solve's boundary), which the sum over all bins weighs with the distance.
fn centroid_bins_over(sino: ArrayView2<f32>, angles_deg: &[f64], in_run: bool) -> (f64, f64) {
    let bins = sino.ncols();
    let mid = (bins as f64 - 1.0) / 2.0;
    // Normal equations of Σ m_k·(t̄_k − (−X s_k + Y c_k))², weighted by each view's |mass|.
    let (mut a11, mut a12, mut a22, mut r1, mut r2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (row, a) in sino.outer_iter().zip(angles_deg) {
        let (lo, hi) = if in_run {
            match peak_run(row) {
                Some((lo, hi, _)) => (lo, hi),
                None => continue,
            }
        } else {
            (0, bins - 1)
        };
        let part = || row.iter().enumerate().take(hi + 1).skip(lo);
        let m: f64 = part().map(|(_, &v)| v as f64).sum();
        if m.abs() < 1e-30 {
            continue;
        }
        let t: f64 = part().map(|(j, &v)| v as f64 * (j as f64 - mid)).sum::<f64>() / m;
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

/// How a filled view is made from the two measured views that bound its gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FillMode {
    /// Linear in angle, each source shifted so that the slice's centre of mass projects where
    /// it must: exact for a round slice (every projection the same profile).
    Linear,
    /// As `Linear`, each source also stretched along `t` (mass kept) to the width that the
    /// views' second moments predict at the new angle: the second central moment of a
    /// projection is a quadratic form `e_θᵀ·M·e_θ` in `e_θ = (−sin θ, cos θ)` for any slice, and
    /// every projection of an ellipse (uniform or Gaussian) is one profile stretched to that
    /// width, so the fill is exact for elliptic slices as well as round ones.
    #[default]
    Stretch,
}

/// Moments of a sinogram: the centroid `(X, Y)` in bins ([`centroid_bins`]) and the fitted
/// second-moment form `M = [[m11, m12], [m12, m22]]` in bins², `None` where it cannot be fitted
/// (fewer than three views with mass, or a form that is not positive).
struct Moments {
    c: (f64, f64),
    m: Option<[f64; 3]>,
}

impl Moments {
    /// The linear fill takes the centroid over every bin (the paper's fill as it was); the
    /// stretched one the centroid and the widths over each view's [`peak_run`].
    fn of(sino: ArrayView2<f32>, angles_deg: &[f64], mode: FillMode) -> Self {
        match mode {
            FillMode::Linear => Moments { c: centroid_bins(sino, angles_deg), m: None },
            FillMode::Stretch => {
                let c = centroid_bins_over(sino, angles_deg, true);
                Moments { c, m: second_moment_form(sino, angles_deg, c) }
            }
        }
    }

    /// Projection of the centroid at angle `a` (degrees), bins from the detector's middle.
    fn t_centre(&self, a: f64) -> f64 {
        let (sn, cs) = a.to_radians().sin_cos();
        -self.c.0 * sn + self.c.1 * cs
    }

    /// Predicted standard width of the projection at angle `a` (bins).
    fn width(&self, a: f64) -> Option<f64> {
        let [m11, m12, m22] = self.m?;
        let (sn, cs) = a.to_radians().sin_cos();
        let v = m11 * sn * sn - 2.0 * m12 * sn * cs + m22 * cs * cs;
        (v > 0.0).then(|| v.sqrt())
    }
}

/// Level (fraction of a view's peak) that bounds the run of bins whose moments the stretched
/// fill takes: above the noise of a measured ρ*, and the same fraction in every view, so that
/// self-similar projections are cut alike. (0.15, above the few per cent of baseline that the
/// Poisson solve's boundary leaves far out, cuts a narrow view's run to a few bins: the
/// elongated Gaussian's exact hold-out error rose from 0.005 to 0.052.)
const MOMENT_LEVEL: f64 = 0.05;

/// Least-squares fit of `var_k = m11·s² − 2·m12·s·c + m22·c²` to the views' second central
/// moments about the projected centroid, over the run of bins above [`MOMENT_LEVEL`] of each
/// view's peak that holds the peak (the tails carry noise, not width). Weighted by each view's mass.
fn second_moment_form(sino: ArrayView2<f32>, angles_deg: &[f64], c: (f64, f64)) -> Option<[f64; 3]> {
    let bins = sino.ncols();
    let mid = (bins as f64 - 1.0) / 2.0;
    let mut ata = [[0.0f64; 3]; 3];
    let mut atb = [0.0f64; 3];
    let mut used = 0;
    for (row, a) in sino.outer_iter().zip(angles_deg) {
        let (sn, cs) = a.to_radians().sin_cos();
        let tc = -c.0 * sn + c.1 * cs;
        // Over the run of bins above the level that holds the peak only: a noise spike or a
        // baseline far out in the tails weighs with its distance squared.
        let Some((lo, hi, peak)) = peak_run(row) else { continue };
        let (mut m0, mut m2) = (0.0, 0.0);
        for (j, &v) in row.iter().enumerate().take(hi + 1).skip(lo) {
            let v = (v as f64 / peak).max(0.0);
            let d = j as f64 - mid - tc;
            m0 += v;
            m2 += v * d * d;
        }
        if m0 <= 0.0 {
            continue;
        }
        let var = m2 / m0;
        let r = [sn * sn, -2.0 * sn * cs, cs * cs];
        let w = m0;
        for (row_a, (b_i, &r_i)) in ata.iter_mut().zip(atb.iter_mut().zip(&r)) {
            for (a_ij, &r_j) in row_a.iter_mut().zip(&r) {
                *a_ij += w * r_i * r_j;
            }
            *b_i += w * r_i * var;
        }
        used += 1;
    }
    if used < 3 {
        return None;
    }
    let m = solve3(ata, atb)?;
    // A positive form: both eigenvalues above 0.
    let (tr, det) = (m[0] + m[2], m[0] * m[2] - m[1] * m[1]);
    (tr > 0.0 && det > 0.0).then_some(m)
}

/// `A·x = b` for a symmetric 3 × 3 system by Cramer's rule; `None` when singular.
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(a);
    let scale = a.iter().flatten().fold(0.0f64, |s, v| s.max(v.abs()));
    if !(d.abs() > 1e-12 * scale.powi(3)) {
        return None;
    }
    let mut x = [0.0; 3];
    for (i, xi) in x.iter_mut().enumerate() {
        let mut m = a;
        for (row, &b_r) in m.iter_mut().zip(&b) {
            row[i] = b_r;
        }
        *xi = det3(m) / d;
    }
    Some(x)
}

/// The projection at `angle` (degrees) blended from the views `src` of `sino` as [`FillMode`]
/// says, into `out` (`bins` values).
fn blend_view(
    sino: ArrayView2<f32>,
    angles_deg: &[f64],
    mom: &Moments,
    angle: f64,
    src: &[(usize, bool, f64); 2],
    mode: FillMode,
    out: &mut [f32],
) {
    let bins = sino.ncols();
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
    let tc = mom.t_centre(angle);
    let w_target = if mode == FillMode::Stretch { mom.width(angle) } else { None };
    let parts: Vec<(usize, bool, f64, f64, f64)> = src
        .iter()
        .map(|&(k, flip, w)| {
            // The source view's own centre: its angle, plus 180° when mirrored.
            let a_src = angles_deg[k] + if flip { 180.0 } else { 0.0 };
            let ratio = match (w_target, mom.width(a_src)) {
                (Some(wt), Some(ws)) if wt > 0.0 => ws / wt,
                _ => 1.0,
            };
            (k, flip, w, mom.t_centre(a_src), ratio)
        })
        .collect();
    for (j, o) in out.iter_mut().enumerate() {
        let d = j as f64 - mid - tc;
        let mut v = 0.0f64;
        for &(k, flip, w, c_src, r) in &parts {
            // Position along the source's own (mirrored) t; `sample` mirrors. The factor r
            // keeps the projection's mass (the slice's mass, the same in every view).
            v += w * r * sample(k, flip, mid + c_src + d * r);
        }
        *o = v as f32;
    }
}

/// `sino` (`(views, bins)`, measured angles `angles_deg`) with the filled views of
/// `fill_plan` appended as further rows, by [`FillMode::Linear`]. Each filled view blends
/// its two bounding views after shifting them so that the slice's centre of mass projects
/// where it must at the new angle: a plume off the axis then moves across the wedge instead of
/// appearing twice.
pub fn fill_sinogram(sino: ArrayView2<f32>, angles_deg: &[f64], max_gap_deg: f64) -> Array2<f32> {
    fill_sinogram_by(sino, angles_deg, max_gap_deg, FillMode::Linear)
}

/// [`fill_sinogram`] with the filled views made as `mode` says.
pub(crate) fn fill_sinogram_by(
    sino: ArrayView2<f32>,
    angles_deg: &[f64],
    max_gap_deg: f64,
    mode: FillMode,
) -> Array2<f32> {
    let plan = fill_plan(angles_deg, max_gap_deg);
    let (views, bins) = sino.dim();
    let mut out = Array2::<f32>::zeros((views + plan.len(), bins));
    out.slice_mut(ndarray::s![..views, ..]).assign(&sino);
    if plan.is_empty() {
        return out;
    }
    let mom = Moments::of(sino, angles_deg, mode);
    for (i, (angle, src)) in plan.iter().enumerate() {
        let row = out.row_mut(views + i).into_slice().expect("standard layout");
        blend_view(sino, angles_deg, &mom, *angle, src, mode, row);
    }
    out
}

/// How well the wedge fill predicts a measured view that it did not see: each view that bounds
/// a gap the fill closes is left out in turn, and predicted from the nearest remaining
/// directions on either side (their mirrors included) exactly as a filled view would be; the
/// result sums `‖prediction − measured‖²` and `‖measured‖²` over those views (kg²/m⁴), so that
/// a volume's slices can be pooled. A round slice (any mode) or an elliptic one
/// ([`FillMode::Stretch`]) is predicted to the noise; two blobs or puffs are not.
pub(crate) fn holdout_error(
    sino: ArrayView2<f32>,
    angles_deg: &[f64],
    max_gap_deg: f64,
    mode: FillMode,
) -> (f64, f64) {
    let views = sino.nrows();
    let plan = fill_plan(angles_deg, max_gap_deg);
    if views < 4 || plan.is_empty() {
        return (0.0, 0.0);
    }
    let mut tested: Vec<usize> = plan.iter().flat_map(|p| p.1.iter().map(|s| s.0)).collect();
    tested.sort_unstable();
    tested.dedup();
    let (mut err2, mut ref2) = (0.0, 0.0);
    let bins = sino.ncols();
    let mut pred = vec![0.0f32; bins];
    for &k in &tested {
        let keep: Vec<usize> = (0..views).filter(|&i| i != k).collect();
        let sub = sino.select(ndarray::Axis(0), &keep);
        let sub_angles: Vec<f64> = keep.iter().map(|&i| angles_deg[i]).collect();
        let Some(src) = bounding_views(&sub_angles, angles_deg[k]) else { continue };
        let mom = Moments::of(sub.view(), &sub_angles, mode);
        blend_view(sub.view(), &sub_angles, &mom, angles_deg[k], &src, mode, &mut pred);
        for (p, &m) in pred.iter().zip(sino.row(k)) {
            err2 += ((p - m) as f64).powi(2);
            ref2 += (m as f64).powi(2);
        }
    }
    (err2, ref2)
}

/// The two directions (views or their mirrors) of `angles_deg` nearest to `target` on either
/// side on the circle, with linear weights in angle: `[(k, mirrored, weight); 2]`.
fn bounding_views(angles_deg: &[f64], target: f64) -> Option<[(usize, bool, f64); 2]> {
    let t = target.rem_euclid(360.0);
    // (distance in degrees, view, mirrored) of the nearest direction on each side.
    type Nearest = Option<(f64, usize, bool)>;
    let (mut below, mut above): (Nearest, Nearest) = (None, None);
    for (k, a) in angles_deg.iter().enumerate() {
        for flip in [false, true] {
            let d = (a + if flip { 180.0 } else { 0.0 }).rem_euclid(360.0);
            let back = (t - d).rem_euclid(360.0);
            let fwd = (d - t).rem_euclid(360.0);
            if back > 1e-9 && below.is_none_or(|b| back < b.0) {
                below = Some((back, k, flip));
            }
            if fwd > 1e-9 && above.is_none_or(|b| fwd < b.0) {
                above = Some((fwd, k, flip));
            }
        }
    }
    let (b, a) = (below?, above?);
    let span = b.0 + a.0;
    Some([(b.1, b.2, a.0 / span), (a.1, a.2, b.0 / span)])
}
