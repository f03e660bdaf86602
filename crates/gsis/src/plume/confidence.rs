//! Intervals and validity of the plume figures (docs/dataset.md section 8).
//!
//! The interval is the jackknife over the cameras: the frame is reconstructed again without
//! each camera in turn, and the spread of a figure over those reconstructions, each as
//! consistent with the data it was given as the full one, measures both sources of doubt at
//! once: every camera brings its own flow noise, and every camera fixes part of what the
//! limited angle leaves open (a figure that the views determine moves little when one is left
//! out; one that rests on an assumption about the missing wedge moves a lot). With `n`
//! leave-one-out values `θ_k` of mean `θ̄`, the jackknife variance is
//! `(n − 1)/n · Σ (θ_k − θ̄)²` (Efron and Stein 1981), and `t` times its root (Student's `t`
//! of `n − 1` degrees of freedom: wide where few cameras are) is the half-width. Fewer views
//! also bias a few-view reconstruction (the wedge it cannot see grows), and the jackknife
//! estimates that bias too, `(n − 1)·(θ̄ − θ)`: the interval spans the figure and its
//! bias-corrected value `θ − (n − 1)·(θ̄ − θ)`, each widened by the half-width.

use super::{FrameFigures, SliceSummary};
use crate::geometry::Grid;

/// `valid`'s value when summary.json does not hold it.
pub(crate) fn valid_default() -> bool {
    true
}

/// Flag: the beam does not cross the plume.
pub const MISSES_PLUME: &str = "misses_plume";
/// Flag: the beam's plume part reaches the edge of the reconstructed disc or Z range.
pub const LEAVES_VOLUME: &str = "leaves_volume";
/// Flag: the crossing lies outside some camera's image.
pub const OUTSIDE_VIEW: &str = "outside_view";
/// Flag: the interval is wider than [`LOW_CONFIDENCE_REL`] of the value.
pub const LOW_CONFIDENCE: &str = "low_confidence";
/// Flag: a camera was left out of this frame.
pub const CAMERA_EXCLUDED: &str = "camera_excluded";

/// Fewest cameras whose views can tell a round plume from another shape.
pub const MIN_VIEWS_FOR_SHAPE: usize = 3;

/// An interval wider than this fraction of its value is `low_confidence`.
pub const LOW_CONFIDENCE_REL: f64 = 0.10;

/// The 97.5 % quantile of Student's t with `dof` degrees of freedom (1..=30; the normal's
/// 1.96 beyond).
pub(crate) fn student_t975(dof: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
        2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
        2.045, 2.042,
    ];
    match dof {
        0 => f64::INFINITY,
        d if d <= 30 => T[d - 1],
        _ => 1.96,
    }
}

/// The jackknife 95 % interval of a figure `theta` from its leave-one-out values: the span of
/// `theta` and its bias-corrected value, widened by [`jackknife_half_width`] (`None` with fewer
/// than two values).
pub(crate) fn jackknife_interval(theta: f64, values: &[f64]) -> Option<[f64; 2]> {
    let h = jackknife_half_width(values)?;
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let corrected = theta - (n - 1.0) * (mean - theta);
    Some([theta.min(corrected) - h, theta.max(corrected) + h])
}

/// Half-width of the jackknife 95 % interval from the leave-one-out values (`None` with fewer
/// than two).
pub(crate) fn jackknife_half_width(values: &[f64]) -> Option<f64> {
    let n = values.len();
    if n < 2 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let var = (n as f64 - 1.0) / n as f64 * values.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
    Some(student_t975(n - 1) * var.sqrt())
}

/// Sets every beam's and slice's interval of `fig` from the figures of the leave-one-camera-out
/// reconstructions `loo` (same beams, same grid). A slice that some of them find without
/// plume takes the others; a figure with fewer than two values gets no interval.
pub(crate) fn set_intervals(fig: &mut FrameFigures, loo: &[FrameFigures]) {
    for (i, b) in fig.beams.iter_mut().enumerate() {
        let paths: Vec<f64> = loo.iter().filter_map(|f| f.beams.get(i)).map(|x| x.path_length_mm).collect();
        let cols: Vec<f64> =
            loo.iter().filter_map(|f| f.beams.get(i)).map(|x| x.column_density_kg_m2).collect();
        if let Some([lo, hi]) = jackknife_interval(b.path_length_mm, &paths) {
            b.path_length_ci95_mm = Some([lo.max(0.0), hi]);
        }
        b.column_density_ci95_kg_m2 = jackknife_interval(b.column_density_kg_m2, &cols);
    }
    for s in fig.slices.iter_mut() {
        let same = |x: &&SliceSummary| (x.z_mm - s.z_mm).abs() < 1e-6;
        let d: Vec<f64> =
            loo.iter().filter_map(|f| f.slices.iter().find(same)).map(|x| x.diameter_mm).collect();
        if let Some([lo, hi]) = jackknife_interval(s.diameter_mm, &d) {
            s.diameter_ci95_mm = Some([lo.max(0.0), hi]);
        }
    }
}

/// What one camera sees, in the world frame: its view angle, and the ranges of the projection
/// coordinate `t` and of Z that its (aligned) image covers, mm.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewExtent {
    /// View angle θ, degrees.
    pub angle_deg: f64,
    /// `t = −X sin θ + Y cos θ` covered by the image's rows, mm.
    pub t_range_mm: [f64; 2],
    /// Z covered by the image's columns, mm.
    pub z_range_mm: [f64; 2],
}

impl ViewExtent {
    /// Whether the world point `p` (mm) lies within this camera's image.
    pub fn sees(&self, p: [f64; 3]) -> bool {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let t = -p[0] * s + p[1] * c;
        let within = |v: f64, r: [f64; 2]| v >= r[0].min(r[1]) && v <= r[0].max(r[1]);
        within(t, self.t_range_mm) && within(p[2], self.z_range_mm)
    }
}

/// Sets `valid` and `flags` of every beam of `fig` (docs/dataset.md section 8): `views` are the
/// cameras' extents, `excluded` the names of cameras left out of this frame. A beam is valid
/// unless flagged for anything but `camera_excluded` (the interval already holds what the
/// missing camera costs). With fewer than [`MIN_VIEWS_FOR_SHAPE`] cameras every beam through
/// the plume is `low_confidence`: its figure rests on the round shape that the inversion
/// assumes, and two views cannot test it (a plume mirror-symmetric about the bisector of the
/// two views projects the same into both, round or not), so no spread of the
/// reconstructions can show the doubt.
pub(crate) fn set_validity(fig: &mut FrameFigures, grid: &Grid, views: &[ViewExtent], excluded: &[String]) {
    let r_disc = 0.5 * grid.diameter_mm;
    let z_last = grid.z_mm(grid.nz.saturating_sub(1));
    // A crossing within a voxel of the disc's rim or half a slice of the Z range's ends is
    // where the reconstruction stops, not where the plume does.
    let near_edge = |p: [f64; 3]| {
        let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
        r >= r_disc - 1.5 * grid.voxel_mm
            || (grid.nz > 1 && (p[2] <= grid.z0_mm + 0.5 * grid.dz_mm || p[2] >= z_last - 0.5 * grid.dz_mm))
    };
    for b in fig.beams.iter_mut() {
        let mut flags: Vec<String> = Vec::new();
        match (b.entry_mm, b.exit_mm) {
            (Some(a), Some(e)) => {
                if near_edge(a) || near_edge(e) {
                    flags.push(LEAVES_VOLUME.into());
                }
                let mid = [0.5 * (a[0] + e[0]), 0.5 * (a[1] + e[1]), 0.5 * (a[2] + e[2])];
                if views.iter().any(|v| !(v.sees(a) && v.sees(e) && v.sees(mid))) {
                    flags.push(OUTSIDE_VIEW.into());
                }
            }
            _ => flags.push(MISSES_PLUME.into()),
        }
        let wide =
            |ci: Option<[f64; 2]>, v: f64| ci.is_some_and(|c| c[1] - c[0] > LOW_CONFIDENCE_REL * v.abs());
        if b.path_length_mm > 0.0
            && (wide(b.path_length_ci95_mm, b.path_length_mm)
                || wide(b.column_density_ci95_kg_m2, b.column_density_kg_m2)
                || views.len() < MIN_VIEWS_FOR_SHAPE)
        {
            flags.push(LOW_CONFIDENCE.into());
        }
        if !excluded.is_empty() {
            flags.push(CAMERA_EXCLUDED.into());
        }
        b.valid = flags.iter().all(|f| f == CAMERA_EXCLUDED);
        b.flags = flags;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jackknife_of_a_mean_is_its_standard_error() {
        // For the mean of n values the jackknife variance is exactly s²/n (s² the sample
        // variance): the leave-one-out means are θ_k = (nθ̄ − x_k)/(n − 1).
        let x = [3.0, 5.0, 4.0, 8.0, 6.0, 4.0];
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let loo: Vec<f64> = x.iter().map(|v| (n * mean - v) / (n - 1.0)).collect();
        let s2 = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let want = 2.571 * (s2 / n).sqrt();
        assert!((jackknife_half_width(&loo).unwrap() - want).abs() < 1e-12);
        assert_eq!(jackknife_half_width(&[1.0]), None);
        // The bias of a plug-in variance (divisor n) is −σ²/n; the jackknife corrects it to
        // the unbiased sample variance, exactly.
        let var_n = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / v.len() as f64
        };
        let theta = var_n(&x);
        let loo_var: Vec<f64> = (0..x.len())
            .map(|k| {
                var_n(&x.iter().enumerate().filter(|(i, _)| *i != k).map(|(_, v)| *v).collect::<Vec<_>>())
            })
            .collect();
        let [lo, hi] = jackknife_interval(theta, &loo_var).unwrap();
        let h = jackknife_half_width(&loo_var).unwrap();
        assert!((lo - (theta - h)).abs() < 1e-12, "{lo}");
        assert!((hi - (s2 + h)).abs() < 1e-9, "{hi} vs {}", s2 + h);
    }

    #[test]
    fn a_view_sees_points_within_its_image_only() {
        let v = ViewExtent { angle_deg: 90.0, t_range_mm: [-20.0, 20.0], z_range_mm: [-5.0, 5.0] };
        // θ = 90°: t = −X.
        assert!(v.sees([10.0, 100.0, 0.0]));
        assert!(!v.sees([25.0, 0.0, 0.0]));
        assert!(!v.sees([0.0, 0.0, 6.0]));
    }
}
