//! `gsis run DATASET --displacement DIR`: the rest of the chain (alignment, line integrals,
//! tomography, volume, figures, files) from displacement fields measured elsewhere, instead of
//! from the frame images (docs/dataset.md section 7).
//!
//! DATASET still gives rig.toml, every camera's reference image (its size fixes the grid) and
//! `calibration/` (the alignment); its frame images are not read. DIR holds the measured `w`
//! (section 2) of every camera and frame, in one of two layouts:
//!
//! - **per camera** `DIR/<camera>/<frame>.<ext>`, the dataset's own layout with one field in
//!   place of each frame image: `.npy` float32 `(H, W, 2)` as `gsis flow --out` writes it, or
//!   any file `gsis import-displacement` reads (`.mat` of PIVlab, `.txt`/`.dat`/`.vec`/`.csv`
//!   of OpenPIV or DaVis, with the source's default axes), resampled onto the reference's grid.
//!   These fields are in the stored images' own pixels, as the tools measured them: they are
//!   turned like the images (`z_axis_in_image`) and carried through the camera's alignment.
//! - **per frame** `DIR/<frame>/<camera>/displacement.npy`, the layout of a run's output
//!   (section 6): those fields are already in the aligned frame, so they are used as they are;
//!   the OUT of an earlier run can be run again (with other options) from its fields. A camera
//!   that run left out of a frame (`"used": false` in its summary.json, section 8) is left out
//!   again, with a `camera_excluded` warning.
//!
//! Every frame must have a field for every camera. NaN (or infinite) vectors are invalid: left
//! out of the Poisson solve and filled there from their neighbours; a field with half or more
//! of its vectors invalid is refused. What needs the images is not done: no brightness
//! normalisation, no occlusion mask, no removal of the camera's motion, no blur matching
//! (section 8: `gain` and `blur_px` are null, `motion_px` zero), and `w_ray` is `w` inverted
//! (`w_ray(p) = w(p − w_ray(p))`) without the pixel-scale refinement on the image equation;
//! the summary says so in its warnings.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ndarray::{Array3, Ix3};
use rayon::prelude::*;

use std::sync::Arc;

use super::{CameraFrame, Clock, FrameResult, Progress, Refine, Run, RunOptions, Runner, Summary};
use crate::error::{Error, Result};
use crate::geometry::ZAxis;
use crate::io::dataset::Dataset;
use crate::io::interop::{self, ImportOptions};
use crate::{align, field, flow, poisson};

/// File extensions read in the per-camera layout: `.npy` and what [`interop`] reads.
pub const EXTENSIONS: [&str; 6] = ["npy", "mat", "txt", "dat", "vec", "csv"];

/// Name of a field in the per-frame layout (a run's output).
pub const OUTPUT_FILE: &str = "displacement.npy";

/// How DIR is laid out (see the module text).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `DIR/<camera>/<frame>.<ext>`: fields in the stored images' pixels.
    PerCamera,
    /// `DIR/<frame>/<camera>/displacement.npy`: fields in the aligned frame (a run's output).
    PerFrame,
}

impl Layout {
    fn describe(self) -> &'static str {
        match self {
            Layout::PerCamera => "<camera>/<frame>.<ext>, in the stored images' pixels",
            Layout::PerFrame => "<frame>/<camera>/displacement.npy, in the aligned frame",
        }
    }
}

/// The fields found in DIR: per frame (sorted), one file per camera in rig order.
#[derive(Debug, Clone)]
pub struct DisplacementDir {
    /// DIR.
    pub root: PathBuf,
    /// Its layout.
    pub layout: Layout,
    /// Frame names with each camera's file, in rig order.
    pub frames: Vec<(String, Vec<PathBuf>)>,
    /// Per-frame layout: the cameras that the run which wrote DIR left out of each frame
    /// (`used: false` in its summary.json, section 8), whose fields are not to be trusted.
    pub excluded: BTreeMap<String, Vec<String>>,
}

fn visible_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')) {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// Finds the fields of `ds`'s cameras in `dir` (see the module text for the layouts). Errors
/// name the folder or file and what is wrong: no layout recognised, a camera's folder or a
/// frame's field missing, a frame stored twice.
pub fn open_displacement_dir(dir: &Path, ds: &Dataset) -> Result<DisplacementDir> {
    if !dir.is_dir() {
        return Err(Error::dataset(dir, "--displacement: is not a folder"));
    }
    let names: Vec<&str> = ds.cameras.iter().map(|c| c.name.as_str()).collect();
    let present: Vec<&str> = names.iter().copied().filter(|n| dir.join(n).is_dir()).collect();
    if !present.is_empty() {
        if let Some(missing) = names.iter().find(|n| !present.contains(n)) {
            return Err(Error::dataset(
                dir.join(missing),
                format!(
                    "missing folder of camera `{missing}`: DIR holds folders of {} (layout <camera>/<frame>.<ext>), so every camera of rig.toml needs one",
                    present.join(", ")
                ),
            ));
        }
        return per_camera(dir, &names);
    }
    per_frame(dir, &names)
}

fn per_camera(dir: &Path, names: &[&str]) -> Result<DisplacementDir> {
    let mut files: Vec<BTreeMap<String, PathBuf>> = Vec::new();
    for name in names {
        let cdir = dir.join(name);
        let mut by_frame = BTreeMap::new();
        for p in visible_entries(&cdir)? {
            let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
            if !p.is_file() || !EXTENSIONS.contains(&ext.as_str()) {
                continue;
            }
            let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
            if let Some(prev) = by_frame.insert(stem.clone(), p.clone()) {
                return Err(Error::dataset(
                    &p,
                    format!("the field of frame `{stem}` is stored twice (also {})", prev.display()),
                ));
            }
        }
        files.push(by_frame);
    }
    let all: std::collections::BTreeSet<&String> = files.iter().flat_map(|f| f.keys()).collect();
    if all.is_empty() {
        return Err(Error::dataset(
            dir.join(names[0]),
            format!("no displacement field (.{}) in the camera folders", EXTENSIONS.join(", .")),
        ));
    }
    let mut frames = Vec::new();
    for frame in all {
        let mut per = Vec::new();
        for (k, f) in files.iter().enumerate() {
            match f.get(frame) {
                Some(p) => per.push(p.clone()),
                None => {
                    let had = names.iter().zip(&files).find(|(_, f)| f.contains_key(frame)).map(|(n, _)| *n);
                    return Err(Error::dataset(
                        dir.join(names[k]).join(format!("{frame}.npy")),
                        format!(
                            "missing: frame `{frame}` has a field of camera `{}` but none of `{}` (.{})",
                            had.unwrap_or("?"),
                            names[k],
                            EXTENSIONS.join(", .")
                        ),
                    ));
                }
            }
        }
        frames.push((frame.clone(), per));
    }
    Ok(DisplacementDir {
        root: dir.to_path_buf(),
        layout: Layout::PerCamera,
        frames,
        excluded: BTreeMap::new(),
    })
}

fn per_frame(dir: &Path, names: &[&str]) -> Result<DisplacementDir> {
    let mut frames = Vec::new();
    for p in visible_entries(dir)? {
        if !p.is_dir() || !names.iter().any(|n| p.join(n).join(OUTPUT_FILE).is_file()) {
            continue;
        }
        let frame = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let mut per = Vec::new();
        for n in names {
            let f = p.join(n).join(OUTPUT_FILE);
            if !f.is_file() {
                return Err(Error::dataset(
                    &f,
                    format!("missing: frame `{frame}` has fields of other cameras but none of `{n}`"),
                ));
            }
            per.push(f);
        }
        frames.push((frame, per));
    }
    if frames.is_empty() {
        return Err(Error::dataset(
            dir,
            format!(
                "holds no displacement fields: expected one folder per camera ({}) with <frame>.npy (or .mat, .txt, ...) files, or frame folders <frame>/<camera>/{OUTPUT_FILE} (a run's output)",
                names.join(", ")
            ),
        ));
    }
    let excluded = excluded_cameras(dir)?;
    Ok(DisplacementDir { root: dir.to_path_buf(), layout: Layout::PerFrame, frames, excluded })
}

/// The cameras with `"used": false` per frame in `dir/summary.json` (none without the file).
fn excluded_cameras(dir: &Path) -> Result<BTreeMap<String, Vec<String>>> {
    let path = dir.join("summary.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(BTreeMap::new()),
        Err(e) => return Err(Error::io(&path, e)),
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::dataset(&path, format!("not JSON: {e}")))?;
    let mut out = BTreeMap::new();
    for f in v["frames"].as_array().into_iter().flatten() {
        let Some(frame) = f["frame"].as_str() else { continue };
        let left_out: Vec<String> = f["cameras"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|c| c["used"] == serde_json::Value::Bool(false))
            .filter_map(|c| c["camera"].as_str().map(str::to_string))
            .collect();
        if !left_out.is_empty() {
            out.insert(frame.to_string(), left_out);
        }
    }
    Ok(out)
}

/// A field `(H, W, 2)` in stored-image pixels turned so that +Z runs to the right, as
/// [`crate::io::image::to_canonical`] turns the images: the grid is rotated and each vector
/// with it (a rotation, never a mirror).
pub(crate) fn field_to_canonical(w: Array3<f32>, z: ZAxis) -> Array3<f32> {
    let turned = |w: &Array3<f32>, comp: usize| {
        crate::io::image::to_canonical(w.index_axis(ndarray::Axis(2), comp).to_owned(), z)
    };
    if z == ZAxis::Right {
        return w;
    }
    let (a, b) = (turned(&w, 0), turned(&w, 1));
    // Stored (du, dv) in canonical axes: Down (u_c = v, v_c = W−1−u) gives (dv, −du); Left
    // (both reversed) (−du, −dv); Up (u_c = H−1−v, v_c = u) (−dv, du).
    let (cu, cv) = match z {
        ZAxis::Right => unreachable!("returned above"),
        ZAxis::Down => (b, a.mapv(|x| -x)),
        ZAxis::Left => (a.mapv(|x| -x), b.mapv(|x| -x)),
        ZAxis::Up => (b.mapv(|x| -x), a),
    };
    ndarray::stack(ndarray::Axis(2), &[cu.view(), cv.view()]).expect("components share a shape")
}

/// The stored images' `(height, width)` of a camera whose canonical size is `(w, h)`.
fn stored_shape((w, h): (usize, usize), z: ZAxis) -> (usize, usize) {
    match z {
        ZAxis::Right | ZAxis::Left => (h, w),
        ZAxis::Down | ZAxis::Up => (w, h),
    }
}

/// Reads one field as `(H, W, 2)` of the `want` `(H, W)`; the error names the file and the
/// shape found.
fn read_field(path: &Path, want: (usize, usize)) -> Result<Array3<f32>> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let w = if ext == "npy" {
        let a = crate::io::npy::read_npy(path)?;
        let shape = a.shape().to_vec();
        a.into_dimensionality::<Ix3>().ok().filter(|w| w.dim() == (want.0, want.1, 2)).ok_or_else(|| {
            Error::dataset(
                path,
                format!(
                    "shape {shape:?}, expected ({}, {}, 2): w_u, w_v in pixels on the camera's {}×{} image grid",
                    want.0, want.1, want.1, want.0
                ),
            )
        })?
    } else {
        interop::read_displacement(path, want.0, want.1, &ImportOptions::default())?
    };
    let invalid = w.iter().filter(|x| !x.is_finite()).count().div_ceil(2);
    let total = want.0 * want.1;
    if 2 * invalid >= total {
        return Err(Error::dataset(
            path,
            format!("{invalid} of {total} vectors are not finite: too few to integrate"),
        ));
    }
    Ok(w)
}

impl Run<'_> {
    /// One camera of one frame from its field: turned and aligned (per-camera layout), inverted
    /// to `w_ray`, integrated to ρ*.
    fn camera_from_field(&self, k: usize, frame: &str, path: &Path, layout: Layout) -> Result<CameraFrame> {
        let rig = &self.ds.rig.rig;
        let cam = &rig.cameras[k];
        let (w_px, h_px) = self.st.sizes[k];
        let (w_meas, w_ray) = match layout {
            Layout::PerFrame => {
                let w = read_field(path, (h_px, w_px))?;
                let w_ray = flow::ray_from_measured(&w);
                (w, w_ray)
            }
            Layout::PerCamera => {
                let stored = read_field(path, stored_shape((w_px, h_px), cam.z_axis_in_image))?;
                let w = field_to_canonical(stored, cam.z_axis_in_image);
                // As the images' w: inverted in the camera's own pixels, then both carried into
                // the aligned frame (section 5).
                let w_ray = flow::ray_from_measured(&w);
                match &self.st.alignments[k] {
                    Some(al) => {
                        let mut both = align::apply_to_displacements(&[w.view(), w_ray.view()], al)?;
                        let w_ray = both.pop().expect("two fields");
                        (both.pop().expect("two fields"), w_ray)
                    }
                    None => (w, w_ray),
                }
            }
        };
        let invalid = w_meas.iter().filter(|x| !x.is_finite()).count().div_ceil(2);
        let params = poisson::PoissonParams { binning: self.opts.binning, ..Default::default() };
        let rho_star = poisson::line_integral(w_ray.view(), self.st.c_kg_m2[k], &params)
            .map_err(|e| Error::within(format!("poisson ({}, {frame}, {})", cam.name, path.display()), e))?;
        let report = field::CameraField {
            camera: cam.name.clone(),
            motion_px: [0.0, 0.0],
            roll_deg: 0.0,
            gain: f64::NAN,
            masked_fraction: invalid as f64 / (w_px * h_px) as f64,
            background_residual_px: f64::NAN,
            // Relative blur is found by comparing the images: not measured here.
            blur_px: f64::NAN,
            used: true,
        };
        Ok(CameraFrame { displacement: w_meas, line_integral: rho_star, field: report, refusal: None })
    }

    /// One frame from its fields (one file per camera, rig order): the cameras in parallel,
    /// those named in `excluded` left out of the reconstruction, then the tomography and the
    /// figures as for images.
    pub(crate) fn process_fields(
        &self,
        frame: &str,
        files: &[PathBuf],
        layout: Layout,
        excluded: &[String],
        progress: &dyn Progress,
        clock: &Clock,
    ) -> Result<FrameResult> {
        progress.begin(&format!("{frame}: line integrals from displacement fields"), files.len() as u64);
        let this = self;
        let cameras = clock.stage("poisson", || {
            (0..files.len())
            .into_par_iter()
            .map(|k| {
                let name = &this.ds.rig.rig.cameras[k].name;
                let cf = this.camera_from_field(k, frame, &files[k], layout).map(|mut cf| {
                    if excluded.contains(name) {
                        // As the image run left it: w kept for inspection, ρ* unknown.
                        cf.line_integral.fill(f32::NAN);
                        cf.field.used = false;
                        cf.refusal = Some(field::Warning {
                            frame: Some(frame.to_string()),
                            camera: Some(name.clone()),
                            code: "camera_excluded".into(),
                            message: format!(
                                "{name}: left out of this frame by the run that wrote {} (its summary.json); the frame is reconstructed from the other cameras",
                                files[k].display()
                            ),
                        });
                    }
                    cf
                });
                progress.advance(1);
                cf
            })
            .collect::<Result<Vec<_>>>()
        })?;
        if cameras.iter().all(|c| !c.field.used) {
            return Err(Error::stage(frame, "every camera was left out by the run that wrote the fields"));
        }
        for c in &cameras {
            if let Some(w) = &c.refusal {
                progress.warn(&format!("frame `{frame}`: [{}] {}", w.code, w.message));
            }
        }
        let (volume, fill) = clock.stage("tomo", || self.reconstruct(&cameras, progress))?;
        let figures = self.figures(frame, &volume, &cameras, fill, clock)?;
        Ok(FrameResult { cameras: Arc::new(cameras), volume: Arc::new(volume), figures })
    }
}

/// Runs the chain from the fields of `fields` (see [`open_displacement_dir`]) with the rig,
/// references and calibration of `ds`, writing the outputs of section 6 into `out_dir` (which
/// the caller stages and renames when whole). Returns the summary, also written.
pub fn run_from_displacement(
    ds: &Dataset,
    fields: &DisplacementDir,
    out_dir: &Path,
    opts: &RunOptions,
    progress: &dyn Progress,
) -> Result<Summary> {
    // The refinement reads the images: its references are not prepared.
    let opts = RunOptions { refine: Refine::None, ..opts.clone() };
    let mut runner = Runner::new(ds, &opts, progress)?;
    let note = format!(
        "displacement fields read from {} ({}): no brightness normalisation, occlusion mask or camera-motion removal, and w_ray is w inverted without the pixel-scale refinement (these need the images)",
        fields.root.display(),
        fields.layout.describe()
    );
    progress.warn(&note);
    runner.push_warning(field::Warning::run("displacement_input", note));
    let writer = runner.writer();
    for (frame, files) in &fields.frames {
        let clock = Clock::default();
        let excluded = fields.excluded.get(frame).map(Vec::as_slice).unwrap_or(&[]);
        let result = runner.run().process_fields(frame, files, fields.layout, excluded, progress, &clock)?;
        let written = writer.write(&out_dir.join(frame), result)?;
        runner.finish(written, clock.take(), progress);
    }
    runner.write_summary(out_dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    /// The gradient of a scalar picture, turned with the picture, is the turned gradient: the
    /// finite differences of the canonical picture (an independent computation) against
    /// [`field_to_canonical`] of the stored picture's.
    #[test]
    fn turned_field_is_the_gradient_of_the_turned_picture() {
        let (h, w) = (5, 7);
        let phi = Array2::from_shape_fn((h, w), |(v, u)| {
            (0.3 * u as f64 - 0.7 * v as f64 + 0.05 * (u * v) as f64) as f32
        });
        for z in [ZAxis::Right, ZAxis::Down, ZAxis::Left, ZAxis::Up] {
            // Central differences at the pixel, so that the turned grid samples the same points.
            let central = |p: &Array2<f32>| {
                let (h, w) = p.dim();
                Array3::from_shape_fn((h, w, 2), |(v, u, c)| match c {
                    0 if u > 0 && u + 1 < w => (p[[v, u + 1]] - p[[v, u - 1]]) / 2.0,
                    1 if v > 0 && v + 1 < h => (p[[v + 1, u]] - p[[v - 1, u]]) / 2.0,
                    _ => f32::NAN,
                })
            };
            let stored = central(&phi);
            let canon = crate::io::image::to_canonical(phi.clone(), z);
            let want = central(&canon);
            let got = field_to_canonical(stored, z);
            assert_eq!(got.dim(), want.dim(), "{z:?}");
            let mut compared = 0;
            for (a, b) in got.iter().zip(want.iter()) {
                if a.is_finite() && b.is_finite() {
                    assert!((a - b).abs() < 1e-5, "{z:?}: {a} vs {b}");
                    compared += 1;
                }
            }
            assert!(compared > 20, "{z:?}: {compared}");
        }
    }
}
