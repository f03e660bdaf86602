//! Multi-pass digital image correlation (DIC): FFT cross-correlation of interrogation windows
//! with window deformation, shrinking windows and normalised-median outlier replacement.

use super::farneback::FlowPlanes;
use super::filters::Plane;
use crate::error::{Error, Result};

/// Parameters of [`dic`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DicParams {
    /// Interrogation window of each pass, pixels (powers of two, non-increasing).
    pub windows_px: Vec<usize>,
    /// Overlap of neighbouring windows, fraction (0.5: a step of half a window).
    pub overlap: f64,
}

impl Default for DicParams {
    fn default() -> Self {
        DicParams { windows_px: vec![64, 32, 16], overlap: 0.5 }
    }
}

/// The DIC result: the flow at every pixel and the correlation peak ratio.
#[derive(Debug, Clone)]
pub struct DicResult {
    /// Displacement at every pixel.
    pub flow: FlowPlanes,
    /// Correlation peak ratio (first to second peak) of the last pass, per pixel.
    pub quality: Plane,
}

/// DIC from `a` to `b`.
pub fn dic(_a: &Plane, _b: &Plane, _p: &DicParams) -> Result<DicResult> {
    Err(Error::stage("flow", "dic is not built yet"))
}
