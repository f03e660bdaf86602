//! The files of one frame (docs/dataset.md section 6) and the pictures people look at.
//!
//! Three parts that depend on different results: each camera's files (ready once the cameras
//! are processed), the volume's raw files (once the tomography is done) and the volume's
//! pictures (which show the plume figures). [`write_frame`] writes all three together; a run's
//! last frame, which has no next frame to hide its writes behind, writes the first two while
//! the tomography and the plume figures are computed (`schedule::EarlyWriter`).

use std::path::Path;

use ndarray::{Array3, ArrayView3};
use rayon::prelude::*;

use super::{CameraFrame, FrameResult, RunOptions};
use crate::error::Result;
use crate::geometry::{Grid, Rig};
use crate::io::npy::write_npy;
use crate::plume::FrameFigures;
use crate::volume::{self, IndexEntry};

/// Writes `OUT/<frame>/` into `dir`: `delta_density.npy`, `density.vti`, per camera
/// `displacement.npy` and `line_integral.npy`, and (with `opts.pictures`) the pictures and
/// iso-surface; returns the entries for index.html (paths relative to OUT).
pub(super) fn write_frame(
    dir: &Path,
    rig: &Rig,
    grid: &Grid,
    rho0_kg_m3: f64,
    result: &FrameResult,
    opts: &RunOptions,
) -> Result<Vec<IndexEntry>> {
    let frame = result.figures.frame.as_str();
    // The volume's files and pictures, and each camera's, are independent: write them in
    // parallel (PNG encoding and the iso-surface dominate), keeping the index in order.
    let volume_part = || -> Result<Vec<IndexEntry>> {
        let mut entries = vec![write_volume_files(dir, frame, grid, &result.volume, rho0_kg_m3)?];
        entries.extend(write_volume_pictures(dir, rig, grid, result.volume.view(), &result.figures, opts)?);
        Ok(entries)
    };
    let cameras_part = || write_camera_files(dir, rig, frame, &result.cameras, opts, true);
    let (vol, cams) = rayon::join(volume_part, cameras_part);
    let mut entries = vol?;
    entries.extend(cams?);
    Ok(entries)
}

/// `delta_density.npy` and `density.vti` of one frame; returns the volume's index entry.
pub(super) fn write_volume_files(
    dir: &Path,
    frame: &str,
    grid: &Grid,
    volume: &Array3<f32>,
    rho0_kg_m3: f64,
) -> Result<IndexEntry> {
    write_npy(&dir.join("delta_density.npy"), volume)?;
    volume::write_vti(&dir.join("density.vti"), grid, volume.view(), rho0_kg_m3)?;
    Ok(IndexEntry {
        title: format!("{frame}: density volume (VTK ImageData)"),
        file: format!("{frame}/density.vti"),
        caption: "open in ParaView: point arrays density and delta_density, kg/m³".into(),
    })
}

/// The volume's pictures and iso-surface (none without `opts.pictures`).
pub(super) fn write_volume_pictures(
    dir: &Path,
    rig: &Rig,
    grid: &Grid,
    volume: ArrayView3<f32>,
    figures: &FrameFigures,
    opts: &RunOptions,
) -> Result<Vec<IndexEntry>> {
    if !opts.pictures {
        return Ok(Vec::new());
    }
    let mut entries =
        volume::write_frame_pictures(dir, &figures.frame, volume, grid, figures, &rig.beams, opts.threshold)?;
    entries.extend(volume::write_profile(dir, &figures.frame, figures, opts.figure_format)?);
    Ok(entries)
}

/// Writes `index.html` (and the plots over the frames) into `out_dir` from the summary as
/// written, titled by the dataset folder's name; returns the files written, relative to
/// `out_dir`.
pub(super) fn write_report(
    out_dir: &Path,
    dataset: &Path,
    summary: &super::Summary,
    entries: &[IndexEntry],
    opts: &RunOptions,
) -> Result<Vec<String>> {
    let value =
        serde_json::to_value(summary).map_err(|e| crate::error::Error::stage("report", e.to_string()))?;
    let name = std::fs::canonicalize(dataset)
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .or_else(|| dataset.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| "dataset".into());
    Ok(volume::write_report(
        out_dir,
        &volume::Report {
            title: format!("gsis: {name}"),
            summary: &value,
            entries,
            figure_format: opts.figure_format,
        },
    )?)
}

/// Each camera's `displacement.npy` and `line_integral.npy` (and pictures), the cameras in
/// parallel on the rayon pool when `parallel`, else one after another on the calling thread
/// (a thread of its own beside a busy pool: its writes mostly wait on the disk, and a pool
/// worker waiting on the disk would hold up the work beside it).
pub(super) fn write_camera_files(
    dir: &Path,
    rig: &Rig,
    frame: &str,
    cameras: &[CameraFrame],
    opts: &RunOptions,
    parallel: bool,
) -> Result<Vec<IndexEntry>> {
    let one = |(cam, cf): (&crate::geometry::Camera, &CameraFrame)| -> Result<Vec<IndexEntry>> {
        let cdir = dir.join(&cam.name);
        write_npy(&cdir.join("displacement.npy"), &cf.displacement)?;
        write_npy(&cdir.join("line_integral.npy"), &cf.line_integral)?;
        if !opts.pictures {
            return Ok(Vec::new());
        }
        Ok(volume::write_camera_pictures(
            &cdir,
            &format!("{frame}/{}", cam.name),
            &cam.name,
            cf.displacement.view(),
            cf.line_integral.view(),
            Some(volume::ObjectPlane::of(cam, cf.line_integral.ncols(), cf.line_integral.nrows())),
        )?)
    };
    let per_camera: Vec<Result<Vec<IndexEntry>>> = if parallel {
        rig.cameras.par_iter().zip(cameras).map(one).collect()
    } else {
        rig.cameras.iter().zip(cameras).map(one).collect()
    };
    let mut entries = Vec::new();
    for e in per_camera {
        entries.extend(e?);
    }
    Ok(entries)
}
