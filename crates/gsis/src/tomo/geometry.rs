//! Parallel-beam slice geometry of docs/dataset.md sections 1–2: view angles, detector bins on the
//! projection coordinate `t = −X sin θ + Y cos θ`, and the `n × n` slice grid inside its disc.

use crate::geometry::Grid;
use crate::tomo::{Error, Result};

/// One slice's acquisition and reconstruction geometry, shared by every slice of a volume.
///
/// Views are camera angles θ as in rig.toml (rays along `−(cos θ, sin θ)`); detector bin `j`
/// sits at `t = (j − (bins−1)/2)·pixel_mm`; voxel `[iy, ix]` is centred at
/// `X = (ix − (n−1)/2)·voxel_mm`, `Y = (iy − (n−1)/2)·voxel_mm` and is part of the slice only
/// when that centre lies within the disc of `diameter_mm` (the rule of `gsis::geometry::Grid`).
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// View angles θ, degrees.
    pub angles_deg: Vec<f64>,
    /// Detector bins per view.
    pub bins: usize,
    /// Bin spacing along `t`, mm.
    pub pixel_mm: f64,
    /// Voxels per side of the slice.
    pub n: usize,
    /// Voxel size `h`, mm.
    pub voxel_mm: f64,
    /// Diameter of the reconstruction disc, mm.
    pub diameter_mm: f64,
}

impl Geometry {
    /// Checks and builds a geometry; every size and spacing must be positive and finite.
    pub fn new(
        angles_deg: Vec<f64>,
        bins: usize,
        pixel_mm: f64,
        n: usize,
        voxel_mm: f64,
        diameter_mm: f64,
    ) -> Result<Self> {
        if angles_deg.is_empty() {
            return Err(Error::param("angles_deg", "at least one view angle is needed"));
        }
        if let Some(a) = angles_deg.iter().find(|a| !a.is_finite()) {
            return Err(Error::param("angles_deg", format!("angle {a} is not finite")));
        }
        if bins < 2 {
            return Err(Error::param("bins", format!("{bins} detector bins; at least 2 are needed")));
        }
        if n == 0 || n > 16384 {
            return Err(Error::param("n", format!("{n} voxels per side is out of range 1..=16384")));
        }
        for (name, v) in [("pixel_mm", pixel_mm), ("voxel_mm", voxel_mm), ("diameter_mm", diameter_mm)] {
            if !(v > 0.0) || !v.is_finite() {
                return Err(Error::param(name, format!("{v} must be positive and finite")));
            }
        }
        Ok(Geometry { angles_deg, bins, pixel_mm, n, voxel_mm, diameter_mm })
    }

    /// The geometry of a cross-section of `grid` seen by views at `angles_deg` on a detector
    /// of `bins` bins spaced `pixel_mm`.
    pub fn from_grid(angles_deg: Vec<f64>, bins: usize, pixel_mm: f64, grid: &Grid) -> Result<Self> {
        Geometry::new(angles_deg, bins, pixel_mm, grid.n, grid.voxel_mm, grid.diameter_mm)
    }

    /// Number of views.
    pub fn views(&self) -> usize {
        self.angles_deg.len()
    }

    /// `t` of detector bin `j`, mm.
    pub fn bin_t_mm(&self, j: usize) -> f64 {
        (j as f64 - (self.bins as f64 - 1.0) / 2.0) * self.pixel_mm
    }

    /// World X (or Y) of voxel index `i`, mm.
    pub fn coord_mm(&self, i: usize) -> f64 {
        (i as f64 - (self.n as f64 - 1.0) / 2.0) * self.voxel_mm
    }

    /// Whether voxel `[iy, ix]` belongs to the disc.
    pub fn in_disc(&self, iy: usize, ix: usize) -> bool {
        let (x, y) = (self.coord_mm(ix), self.coord_mm(iy));
        let r = 0.5 * self.diameter_mm;
        x * x + y * y <= r * r
    }

    /// Projection coordinate `t = −X sin θ + Y cos θ` of the point `(x_mm, y_mm)` in view `k`.
    pub fn t_mm(&self, k: usize, x_mm: f64, y_mm: f64) -> f64 {
        let (s, c) = self.angles_deg[k].to_radians().sin_cos();
        -x_mm * s + y_mm * c
    }
}
