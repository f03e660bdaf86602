//! Plume figures: per-slice mask, diameter and centre, and each laser beam's path length and
//! column density (docs/dataset.md section 6; the paper's Sect. 3.3).
//!
//! [`slice_figures`] reads one cross-section, [`frame_figures`] a whole volume and its beams;
//! the serialised [`FrameFigures`] is one entry of summary.json's `frames` with exactly the
//! contract's keys (a few extra keys are added, as the contract allows).

mod beam;
pub(crate) mod confidence;
mod slice;
#[cfg(test)]
mod tests;

use ndarray::ArrayView3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use beam::{volume_chord, BeamFigures};
pub use slice::{fill_holes, slice_figures, SliceFigures, PLUME_SIGMA};

use crate::geometry::{Beam, Grid};

crate::error::stage_error!("plume-figure");

/// The contract's default mask threshold, a fraction of the slice peak (`--threshold`).
pub const DEFAULT_FRAC: f64 = 0.5;

/// One plume slice in summary.json (`frames[].slices[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SliceSummary {
    /// Z of the slice, mm.
    pub z_mm: f64,
    /// `2·√(N_mask·h²/π)`, mm.
    pub diameter_mm: f64,
    /// Mean (X, Y) of the mask, mm.
    pub centre_mm: [f64; 2],
    /// The slice's signed peak Δρ, kg/m³.
    pub peak_delta_density_kg_m3: f64,
    /// Extra key: mask area, mm².
    pub area_mm2: f64,
    /// 95 % interval of the diameter, mm (docs/dataset.md section 8; left out without intervals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter_ci95_mm: Option<[f64; 2]>,
}

/// One frame's figures (`frames[]` of summary.json, without `frame`, which the caller adds
/// by setting [`FrameFigures::frame`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameFigures {
    /// The frame's name; left out of the JSON while empty.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub frame: String,
    /// Signed Δρ of largest magnitude over the plume slices, kg/m³ (`null` without plume).
    pub peak_delta_density_kg_m3: Option<f64>,
    /// `ρ0 + peak`, kg/m³ (`null` without plume).
    pub peak_density_kg_m3: Option<f64>,
    /// The plume slices, in increasing Z.
    pub slices: Vec<SliceSummary>,
    /// One entry per beam, in the order given.
    pub beams: Vec<BeamFigures>,
    /// Extra key: what the hold-out test of the wedge fill found (`tv` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wedge_fill: Option<crate::tomo::FillCheck>,
    /// Every slice's figures and masks, index `iz` (not serialised; for pictures and reuse).
    #[serde(skip)]
    pub slice_figures: Vec<SliceFigures>,
}

impl FrameFigures {
    #[cfg(test)]
    /// The voxel `[iz, iy, ix]` at the plume's centre: the plume slice of largest |peak| and
    /// the voxel nearest its mask centre (`None` without plume slices).
    pub(crate) fn centre_voxel(&self, grid: &Grid) -> Option<[usize; 3]> {
        let (iz, s) = self
            .slice_figures
            .iter()
            .enumerate()
            .filter(|(_, s)| s.plume)
            // The first of equal peaks (`min_by` keeps the first minimum).
            .min_by(|a, b| {
                b.1.peak_delta_density_kg_m3.abs().total_cmp(&a.1.peak_delta_density_kg_m3.abs())
            })?;
        let c = s.centre_mm?;
        let idx = |x: f64| {
            (x / grid.voxel_mm + (grid.n as f64 - 1.0) / 2.0).round().clamp(0.0, grid.n as f64 - 1.0) as usize
        };
        Some([iz, idx(c[1]), idx(c[0])])
    }
}

/// The figures of one reconstructed frame: `volume` is Δρ `(nz, n, n)` `[iz, iy, ix]` in
/// kg/m³ on `grid`, `frac` the mask threshold (0.5 by default), `rho0_kg_m3` the ambient
/// density. Beams that miss the volume or the plume are reported with a path length of 0.
pub fn frame_figures(
    volume: ArrayView3<f32>,
    grid: &Grid,
    beams: &[Beam],
    frac: f64,
    rho0_kg_m3: f64,
) -> Result<FrameFigures> {
    let want = [grid.nz, grid.n, grid.n];
    if volume.shape() != want {
        return Err(Error::Shape {
            what: "plume volume (nz, n, n)".into(),
            expected: want.to_vec(),
            found: volume.shape().to_vec(),
        });
    }
    if !(frac > 0.0 && frac <= 1.0) {
        return Err(Error::param("threshold", format!("must lie in (0, 1], got {frac}")));
    }
    if !(grid.voxel_mm > 0.0) || !(grid.dz_mm > 0.0 || grid.nz == 1) {
        return Err(Error::param(
            "grid",
            format!("voxel_mm {} and dz_mm {} must be positive", grid.voxel_mm, grid.dz_mm),
        ));
    }
    let disc = slice::disc_mask(grid.n, grid.n, grid);
    let slices: Vec<SliceFigures> = (0..grid.nz)
        .into_par_iter()
        .map(|iz| slice::slice_figures_in(volume.index_axis(ndarray::Axis(0), iz), grid, frac, &disc))
        .collect();
    let plume: Vec<usize> = (0..grid.nz).filter(|&iz| slices[iz].plume).collect();
    let mut peak: Option<f64> = None;
    let mut summaries = Vec::with_capacity(plume.len());
    for &iz in &plume {
        let s = &slices[iz];
        let p = s.peak_delta_density_kg_m3;
        if peak.is_none_or(|q| p.abs() > q.abs()) {
            peak = Some(p);
        }
        summaries.push(SliceSummary {
            z_mm: grid.z_mm(iz),
            diameter_mm: s.diameter_mm,
            centre_mm: s.centre_mm.unwrap_or([0.0, 0.0]),
            peak_delta_density_kg_m3: p,
            area_mm2: s.area_mm2,
            diameter_ci95_mm: None,
        });
    }
    let field = beam::Field { volume, grid, slices: &slices, plume, frac };
    let beams = beams.iter().map(|b| beam::beam_figures(&field, b)).collect();
    Ok(FrameFigures {
        frame: String::new(),
        peak_delta_density_kg_m3: peak,
        peak_density_kg_m3: peak.map(|p| rho0_kg_m3 + p),
        slices: summaries,
        beams,
        wedge_fill: None,
        slice_figures: slices,
    })
}
