//! The files of one frame (DATASET.md section 6) and the pictures people look at.

use std::path::Path;

use rayon::prelude::*;

use super::{FrameResult, RunOptions};
use crate::error::Result;
use crate::geometry::{Grid, Rig};
use crate::io::npy::write_npy;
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
        write_npy(&dir.join("delta_density.npy"), &result.volume)?;
        volume::write_vti(&dir.join("density.vti"), grid, result.volume.view(), rho0_kg_m3)?;
        let mut entries = vec![IndexEntry {
            title: format!("{frame}: density volume (VTK ImageData)"),
            file: format!("{frame}/density.vti"),
            caption: "open in ParaView: point arrays density and delta_density, kg/m³".into(),
        }];
        if opts.pictures {
            entries.extend(volume::write_frame_pictures(
                dir,
                frame,
                result.volume.view(),
                grid,
                &result.figures,
                &rig.beams,
                opts.threshold,
            )?);
        }
        Ok(entries)
    };
    let cameras_part = || -> Result<Vec<Vec<IndexEntry>>> {
        rig.cameras
            .par_iter()
            .zip(&result.cameras)
            .map(|(cam, cf)| {
                let cdir = dir.join(&cam.name);
                write_npy(&cdir.join("displacement.npy"), &cf.displacement)?;
                write_npy(&cdir.join("line_integral.npy"), &cf.line_integral)?;
                if !opts.pictures {
                    return Ok(Vec::new());
                }
                volume::write_camera_pictures(
                    &cdir,
                    &format!("{frame}/{}", cam.name),
                    &cam.name,
                    cf.displacement.view(),
                    cf.line_integral.view(),
                )
            })
            .collect()
    };
    let (vol, cams) = rayon::join(volume_part, cameras_part);
    let mut entries = vol?;
    entries.extend(cams?.into_iter().flatten());
    Ok(entries)
}
