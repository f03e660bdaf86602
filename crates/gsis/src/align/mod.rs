//! Marker alignment of each camera to the common reconstruction axis (Sect. 2.5 of the paper;
//! docs/dataset.md section 5): marker centroids, the least-squares similarity onto the axis row, and
//! its application to the displacement field.
//!
//! The raw → aligned map is `q = scale·R(a)·(x − c) + c + shift_px`, `c = (u_c, v_c)`,
//! `R(a) = [[cos a, −sin a], [sin a, cos a]]` on (u, v); displacements are carried as
//! `w_al(q) = scale·R(a)·w_raw(x)`.

mod fit;
mod markers;
mod warp;

use ndarray::{ArrayView2, ArrayView3};
use serde::{Deserialize, Serialize};

use crate::geometry::{AlignmentSpec, Camera};
pub use fit::fit;
pub use markers::{find_markers, find_markers_with_reference};
pub use warp::{apply_to_displacement, apply_to_displacements, apply_to_image};

crate::error::stage_error!("alignment");

/// Largest rotation the contract accepts, degrees.
pub const MAX_ROTATION_DEG: f64 = 45.0;
/// Largest relative scale error the contract accepts.
pub const MAX_SCALE_ERROR: f64 = 0.05;
/// Largest marker residual accepted, pixels.
pub const MAX_RESIDUAL_PX: f64 = 1.0;

/// One camera's fitted alignment, as written into summary.json (`alignment[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// The camera's name.
    pub camera: String,
    /// Rotation `a` of the raw → aligned map, degrees (positive turns +u toward +v).
    pub rotation_deg: f64,
    /// Scale of the raw → aligned map.
    pub scale: f64,
    /// Shift of the raw → aligned map, pixels `(u, v)`.
    pub shift_px: [f64; 2],
    /// RMS distance of the mapped markers from their targets, pixels.
    pub marker_residual_px: f64,
    /// Distance of each mapped marker (in order of increasing u) from its target, pixels.
    pub marker_residuals_px: Vec<f64>,
    /// Marker centroids found in the raw calibration image, `(u, v)` pixels.
    pub markers_px: Vec<[f64; 2]>,
    /// Centre `c = (u_c, v_c)` of the map, pixels.
    pub centre_px: [f64; 2],
}

impl Alignment {
    /// The identity alignment of `camera` for images of `width × height` (no `[alignment]`).
    pub fn identity(camera: &Camera, width: usize, height: usize) -> Self {
        Alignment {
            camera: camera.name.clone(),
            rotation_deg: 0.0,
            scale: 1.0,
            shift_px: [0.0, 0.0],
            marker_residual_px: 0.0,
            marker_residuals_px: Vec::new(),
            markers_px: Vec::new(),
            centre_px: camera.principal_point(width, height),
        }
    }

    /// Maps a raw pixel position to the aligned frame.
    pub fn raw_to_aligned(&self, x: [f64; 2]) -> [f64; 2] {
        let (s, co) = self.rotation_deg.to_radians().sin_cos();
        let [cu, cv] = self.centre_px;
        let (du, dv) = (x[0] - cu, x[1] - cv);
        [
            self.scale * (co * du - s * dv) + cu + self.shift_px[0],
            self.scale * (s * du + co * dv) + cv + self.shift_px[1],
        ]
    }

    /// Maps an aligned pixel position back to the raw frame (the inverse of [`Self::raw_to_aligned`]).
    pub fn aligned_to_raw(&self, q: [f64; 2]) -> [f64; 2] {
        let (s, co) = self.rotation_deg.to_radians().sin_cos();
        let [cu, cv] = self.centre_px;
        let (du, dv) =
            ((q[0] - cu - self.shift_px[0]) / self.scale, (q[1] - cv - self.shift_px[1]) / self.scale);
        [co * du + s * dv + cu, -s * du + co * dv + cv]
    }
}

/// Finds the markers in `calibration` (RGB `(3, H, W)` in 0..1) and fits the alignment of
/// `camera`; `reference` (the camera's background image, luminance) is the background to
/// remove, see [`find_markers_with_reference`]. Every error names the camera.
pub fn align_camera(
    calibration: ArrayView3<f32>,
    reference: Option<ArrayView2<f32>>,
    camera: &Camera,
    spec: &AlignmentSpec,
) -> Result<Alignment> {
    let (_, h, w) = calibration.dim();
    let markers =
        find_markers_with_reference(calibration, reference, spec).map_err(|e| name_camera(e, camera))?;
    fit(&markers, camera, w, h, spec)
}

/// Prefixes a stage error with the camera's name.
pub(crate) fn name_camera(e: Error, camera: &Camera) -> Error {
    match e {
        Error::Stage { stage, reason } => Error::stage(format!("{stage} ({})", camera.name), reason),
        other => other,
    }
}
