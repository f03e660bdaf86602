//! summary.json of `gsis run` (docs/dataset.md section 6): exactly the contract's keys, plus a few
//! extra ones the contract allows.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::align::Alignment;
use crate::field::{CameraField, Warning};
use crate::plume::FrameFigures;

/// The ambient state the run used.
#[derive(Debug, Clone, Serialize)]
pub struct AmbientSummary {
    /// ρ0, kg/m³.
    pub density_kg_m3: f64,
    /// n0.
    pub refractive_index: f64,
    /// Temperature, °C.
    pub temperature_c: f64,
    /// Pressure, Pa.
    pub pressure_pa: f64,
    /// Relative humidity, fraction.
    pub relative_humidity: f64,
}

/// The reconstruction grid.
#[derive(Debug, Clone, Serialize)]
pub struct GridSummary {
    /// h, mm.
    pub voxel_mm: f64,
    /// Voxels per side.
    pub n: usize,
    /// Z of slice 0, mm.
    pub z0_mm: f64,
    /// Δz, mm.
    pub dz_mm: f64,
    /// Slices.
    pub nz: usize,
    /// Disc diameter, mm.
    pub diameter_mm: f64,
}

/// Per-camera facts of the run (extra key `cameras`).
#[derive(Debug, Clone, Serialize)]
pub struct CameraSummary {
    /// Camera name.
    pub camera: String,
    /// Object pixel s, mm.
    pub s_mm: f64,
    /// Lever K, mm.
    pub k_mm: f64,
    /// Poisson constant c, kg/m².
    pub c_kg_m2: f64,
    /// Image width, px.
    pub width_px: usize,
    /// Image height, px.
    pub height_px: usize,
}

/// Everything `gsis run` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Version of gsis that wrote this.
    pub gsis_version: String,
    /// Ambient state.
    pub ambient: AmbientSummary,
    /// Effective Gladstone–Dale constant of the plume, m³/kg.
    pub gladstone_dale_m3_per_kg: f64,
    /// Reconstruction grid.
    pub grid: GridSummary,
    /// Fitted alignment per camera (empty when images are taken as aligned).
    pub alignment: Vec<Alignment>,
    /// One entry per processed frame.
    pub frames: Vec<FrameSummary>,
    /// Wall time per stage and in total, s (the stages of the processing follow one another;
    /// `read` and `write` run beside them on threads of their own).
    pub timing_s: BTreeMap<String, f64>,
    /// CPU seconds of the process, every core's, while each stage of the processing ran and in
    /// total (extra key; no `read` or `write`: their CPU falls within the stages they overlap).
    pub cpu_s: BTreeMap<String, f64>,
    /// Methods used (extra key).
    pub methods: BTreeMap<String, String>,
    /// Per-camera geometry (extra key).
    pub cameras: Vec<CameraSummary>,
    /// Warnings raised during the run (docs/dataset.md section 8: code, camera, frame, message).
    pub warnings: Vec<Warning>,
}

/// One entry of `frames`: the plume figures (section 6) and the per-camera field figures
/// (section 8, `cameras`; empty for a frame adopted from an interrupted run).
#[derive(Debug, Clone, Serialize)]
pub struct FrameSummary {
    /// The plume figures.
    #[serde(flatten)]
    pub figures: FrameFigures,
    /// Per camera, in rig order: motion, roll, gain, mask, background residual.
    pub cameras: Vec<CameraField>,
}

impl std::ops::Deref for FrameSummary {
    type Target = FrameFigures;
    fn deref(&self) -> &FrameFigures {
        &self.figures
    }
}
