//! The paper's reconstruction (Sect. 2.6.3), kept as a reference: the few-view sinogram is
//! interpolated (and, through `p(θ + 180°, t) = p(θ, −t)`, extrapolated) to 180 angles, one
//! SART sweep is run on it, and the slice is smoothed by a Gaussian filter.

use ndarray::{Array2, ArrayView2};

use super::geometry::Geometry;
use super::projector::Projector;
use super::sart::{sart, Bounds, Order, SartParams};
use crate::tomo::{Error, Result};

/// Parameters of [`paper`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperParams {
    /// Angles of the extended sinogram over 180° (default 180).
    pub angles: usize,
    /// SART sweeps (default 1, as the paper).
    pub iterations: usize,
    /// SART relaxation (default 0.15, scikit-image's `iradon_sart`).
    pub relaxation: f64,
    /// Gaussian filter σ, voxels (default 1, scikit-image's `gaussian`).
    pub sigma_px: f64,
}

impl Default for PaperParams {
    fn default() -> Self {
        PaperParams { angles: 180, iterations: 1, relaxation: 0.15, sigma_px: 1.0 }
    }
}

impl PaperParams {
    /// Checks every field's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        Error::check(self.angles >= 2, "angles", || {
            format!("{} angles; at least 2 are needed", self.angles)
        })?;
        Error::check(self.iterations >= 1, "iterations", || "must be at least 1".into())?;
        Error::check(self.relaxation > 0.0 && self.relaxation < 2.0, "relaxation", || {
            format!("{} is outside (0, 2)", self.relaxation)
        })?;
        Error::check(self.sigma_px.is_finite() && self.sigma_px >= 0.0, "sigma_px", || {
            format!("{} is not ≥ 0", self.sigma_px)
        })
    }
}

/// The sinogram at `angles` evenly spaced angles over 180°, linear in angle between the
/// measured views and their mirrors at θ + 180° (which see `t` reversed).
pub(crate) fn extend_sinogram(
    sino: ArrayView2<f32>,
    geom: &Geometry,
    angles: usize,
) -> (Array2<f32>, Vec<f64>) {
    let bins = geom.bins;
    // Measured views and mirrors on the circle [0, 360).
    let mut pts: Vec<(f64, usize, bool)> = Vec::new();
    for (k, a) in geom.angles_deg.iter().enumerate() {
        pts.push((a.rem_euclid(360.0), k, false));
        pts.push(((a + 180.0).rem_euclid(360.0), k, true));
    }
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let value = |k: usize, flip: bool, j: usize| if flip { sino[[k, bins - 1 - j]] } else { sino[[k, j]] };
    let out_angles: Vec<f64> = (0..angles).map(|i| i as f64 * 180.0 / angles as f64).collect();
    let mut out = Array2::zeros((angles, bins));
    for (i, &a) in out_angles.iter().enumerate() {
        // Neighbours on the circle.
        let up = pts.iter().position(|p| p.0 >= a).unwrap_or(pts.len());
        let (lo, hi) =
            if up == 0 || up == pts.len() { (pts[pts.len() - 1], pts[0]) } else { (pts[up - 1], pts[up]) };
        let span = (hi.0 - lo.0).rem_euclid(360.0);
        let w = if span > 0.0 { (a - lo.0).rem_euclid(360.0) / span } else { 0.0 };
        for j in 0..bins {
            // Mirrored views only match bin for bin when the bins are symmetric about t = 0,
            // which they are (bin j at (j − (bins−1)/2)·Δt).
            out[[i, j]] = ((1.0 - w) * value(lo.1, lo.2, j) as f64 + w * value(hi.1, hi.2, j) as f64) as f32;
        }
    }
    (out, out_angles)
}

/// Separable Gaussian filter of σ voxels (truncated at 4σ), then 0 outside the disc.
pub(crate) fn gaussian_filter(x: &Array2<f32>, sigma_px: f64, geom: &Geometry) -> Array2<f32> {
    if !(sigma_px > 0.0) {
        return x.clone();
    }
    let r = (4.0 * sigma_px).ceil() as i64;
    let w: Vec<f64> = (-r..=r).map(|k| (-(k * k) as f64 / (2.0 * sigma_px * sigma_px)).exp()).collect();
    let sum: f64 = w.iter().sum();
    let w: Vec<f64> = w.iter().map(|v| v / sum).collect();
    let n = x.nrows();
    // Edges reflected, as scikit-image's default `mode='nearest'` roughly does.
    let clampi = |i: i64| i.clamp(0, n as i64 - 1) as usize;
    let mut tmp = Array2::<f32>::zeros((n, n));
    for iy in 0..n {
        for ix in 0..n {
            let acc: f64 =
                (-r..=r).map(|k| w[(k + r) as usize] * x[[iy, clampi(ix as i64 + k)]] as f64).sum();
            tmp[[iy, ix]] = acc as f32;
        }
    }
    Array2::from_shape_fn((n, n), |(iy, ix)| {
        if !geom.in_disc(iy, ix) {
            return 0.0;
        }
        let acc: f64 = (-r..=r).map(|k| w[(k + r) as usize] * tmp[[clampi(iy as i64 + k), ix]] as f64).sum();
        acc as f32
    })
}

/// The paper's scheme on `sino` (ρ* in kg/m², `(views, bins)` of `geom`).
pub fn paper(sino: ArrayView2<f32>, geom: &Geometry, p: &PaperParams) -> Result<Array2<f32>> {
    if p.angles < 2 {
        return Err(Error::param("paper.angles", format!("{} angles; at least 2 are needed", p.angles)));
    }
    let (ext, angles) = extend_sinogram(sino, geom, p.angles);
    let g180 = Geometry::new(angles, geom.bins, geom.pixel_mm, geom.n, geom.voxel_mm, geom.diameter_mm)?;
    let proj = Projector::new(&g180);
    let sp = SartParams {
        iterations: p.iterations,
        relaxation: p.relaxation,
        order: Order::Spread,
        bounds: Bounds::None,
        init: None,
    };
    let x = sart(&proj, ext.view(), &sp)?;
    Ok(gaussian_filter(&x, p.sigma_px, geom))
}
