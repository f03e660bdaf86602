//! The whole chain of `gsis run` for one dataset (docs/dataset.md section 6): displacement →
//! alignment → line integrals → sinograms → tomography → volume → plume figures → files.
//!
//! Work shared by every frame is done once: references are read and turned once per camera,
//! the alignment is fitted once per camera, and the slice geometry (projector) is set up
//! once for the run.

pub mod band;
pub mod options;
mod outputs;
pub mod progress;
pub mod stream;
pub mod summary;

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use ndarray::{Array2, Array3, Axis};
use rayon::prelude::*;

use crate::align::{self, Alignment};
use crate::error::{Error, Result};
use crate::geometry::Grid;
use crate::io::dataset::Dataset;
use crate::io::image::{read_rgb, to_canonical};
use crate::{field, flow, physics, plume, poisson, tomo};

pub use options::RunOptions;
pub use progress::{Progress, Silent};
pub use stream::{run_stream, StreamOptions, StreamReport};
pub use summary::Summary;

/// What the run derives from the rig once, before any frame.
struct Setup {
    sizes: Vec<(usize, usize)>,
    alignments: Vec<Option<Alignment>>,
    grid: Grid,
    rho0_kg_m3: f64,
    n0: f64,
    gladstone_dale: f64,
    c_kg_m2: Vec<f64>,
    flow_method: flow::Method,
    tomo_method: tomo::Method,
    /// Per camera, the raw columns to refine (`None`: all), see [`band`].
    refine_bands: Vec<Option<(usize, usize)>>,
    /// Per camera, the reference prepared for the refinement of `w_ray` (over its band), once
    /// for every frame; `None` when the run does not refine.
    refine_refs: Vec<Option<flow::refine::RefineReference>>,
    /// Per camera, the reference prepared for the displacement estimator (pyramid and
    /// polynomial expansion of the reference), once for every frame.
    flow_refs: Vec<flow::Reference>,
    /// Per camera, the reference's share of the field corrections ([`crate::field`]).
    field_refs: Vec<field::FieldReference>,
    field_params: field::FieldParams,
    /// Per camera, what its aligned image covers (for the beams' `outside_view`).
    view_extents: Vec<plume::confidence::ViewExtent>,
}

fn timed<T>(timings: &mut BTreeMap<String, f64>, stage: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let t0 = Instant::now();
    let r = f();
    *timings.entry(stage.to_string()).or_insert(0.0) += t0.elapsed().as_secs_f64();
    r
}

/// One camera's share of the set-up: its reference, alignment and prepared flow reference.
type CameraSetup = (Array2<f32>, Option<Alignment>, flow::Reference);

fn setup(ds: &Dataset, opts: &RunOptions, progress: &dyn Progress) -> Result<Setup> {
    let rig = &ds.rig.rig;
    let flow_method: flow::Method = match &opts.flow_method {
        Some(m) => m.parse()?,
        None => flow::Method::default(),
    };
    // Two views cannot fix a general cross-section; the roadside rig assumes a round plume.
    let tomo_method = match opts.tomo_method.as_deref() {
        Some(m) => m.parse()?,
        None if rig.cameras.len() <= 2 => tomo::Method::Abel,
        None => tomo::Method::default(),
    };
    if rig.cameras.len() < 3 && tomo_method != tomo::Method::Abel {
        progress.warn(
            "fewer than three cameras: a few-view reconstruction is badly under-determined; abel is advised",
        );
    }
    // Each camera's reference and calibration are independent: read and fit them in parallel.
    progress.begin("references", rig.cameras.len() as u64);
    let per_camera: Vec<Result<CameraSetup>> = (0..rig.cameras.len())
        .into_par_iter()
        .map(|k| {
            let r = ds.reference(k)?;
            check_texture(&r, &ds.cameras[k].references[0])?;
            let al = camera_alignment(ds, k, &r, progress)?;
            let prepared = flow::Reference::new(r.view(), &flow_method)
                .map_err(|e| Error::dataset(&ds.cameras[k].references[0], e.to_string()))?;
            progress.advance(1);
            Ok((r, al, prepared))
        })
        .collect();
    let mut references = Vec::with_capacity(rig.cameras.len());
    let mut alignments = Vec::with_capacity(rig.cameras.len());
    let mut flow_refs = Vec::with_capacity(rig.cameras.len());
    for r in per_camera {
        let (reference, al, prepared) = r?;
        references.push(reference);
        alignments.push(al);
        flow_refs.push(prepared);
    }
    let sizes: Vec<(usize, usize)> = references.iter().map(|r| (r.ncols(), r.nrows())).collect();
    let grid = rig.grid(&sizes);
    let rho0_kg_m3 = physics::ambient_density_kg_m3(&rig.ambient);
    let n0 = physics::ambient_refractive_index(&rig.ambient, rig.rig.wavelength_nm);
    let gladstone_dale = physics::plume_gladstone_dale(&rig.plume, &rig.ambient, rig.rig.wavelength_nm);
    let c_kg_m2 = rig.cameras.iter().map(|c| c.poisson_c_kg_m2(n0, gladstone_dale)).collect();
    let refine_bands = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(k, cam)| match opts.refine.as_str() {
            "band" => band::refine_columns(cam, &grid, sizes[k], alignments[k].as_ref()),
            _ => None,
        })
        .collect::<Vec<_>>();
    let refine_refs = (0..rig.cameras.len())
        .into_par_iter()
        .map(|k| {
            if opts.refine == "none" {
                return Ok(None);
            }
            let reference = match refine_bands[k] {
                Some((a, b)) => references[k].slice(ndarray::s![.., a..b]),
                None => references[k].view(),
            };
            flow::refine::RefineReference::new(reference, &flow::RefineParams::default())
                .map(Some)
                .map_err(|e| Error::dataset(&ds.cameras[k].references[0], e.to_string()))
        })
        .collect::<Result<Vec<_>>>()?;
    let field_params = field::FieldParams::default();
    let field_refs = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(k, cam)| {
            let window = band::plume_window(cam, &grid, sizes[k], alignments[k].as_ref());
            let centre = cam.principal_point(sizes[k].0, sizes[k].1);
            field::FieldReference::new(&cam.name, references[k].view(), centre, window, &field_params)
        })
        .collect();
    let view_extents = rig
        .cameras
        .iter()
        .zip(&sizes)
        .map(|(cam, &(w, h))| {
            let s = cam.object_pixel_mm();
            let [uc, vc] = cam.principal_point(w, h);
            plume::confidence::ViewExtent {
                angle_deg: cam.angle_deg,
                t_range_mm: [-vc * s, (h as f64 - 1.0 - vc) * s],
                z_range_mm: [-uc * s, (w as f64 - 1.0 - uc) * s],
            }
        })
        .collect();
    Ok(Setup {
        field_refs,
        field_params,
        view_extents,
        flow_refs,
        refine_bands,
        refine_refs,
        sizes,
        alignments,
        grid,
        rho0_kg_m3,
        n0,
        gladstone_dale,
        c_kg_m2,
        flow_method,
        tomo_method,
    })
}

/// The fitted alignment of camera `k` from `calibration/`, or `None` (taken as aligned) when
/// the rig has no `[alignment]` or the camera has no calibration image.
fn camera_alignment(
    ds: &Dataset,
    k: usize,
    reference: &Array2<f32>,
    progress: &dyn Progress,
) -> Result<Option<Alignment>> {
    let rig = &ds.rig.rig;
    let cam = &rig.cameras[k];
    let Some(spec) = &rig.alignment else { return Ok(None) };
    let Some(path) = &ds.cameras[k].calibration else {
        progress.warn(&format!(
            "[alignment] is set but {} has no calibration image: camera `{}` is taken as aligned",
            ds.root.join("calibration").display(),
            cam.name
        ));
        return Ok(None);
    };
    let rgb = read_rgb(path)?;
    let rgb = turn_rgb(rgb, cam.z_axis_in_image);
    let (h, w) = reference.dim();
    if rgb.dim().1 != h || rgb.dim().2 != w {
        return Err(Error::dataset(
            path,
            format!("is {}×{} but camera `{}`'s images are {w}×{h}", rgb.dim().2, rgb.dim().1, cam.name),
        ));
    }
    let al = align::align_camera(rgb.view(), Some(reference.view()), cam, spec)
        .map_err(|e| Error::dataset(path, e.to_string()))?;
    Ok(Some(al))
}

/// A flat reference (lens cap on, wrong file) gives no displacement at all: say so early.
fn check_texture(img: &Array2<f32>, path: &Path) -> Result<()> {
    let mean = img.mean().unwrap_or(0.0);
    let var = img.iter().map(|&x| (x - mean) * (x - mean)).sum::<f32>() / img.len().max(1) as f32;
    if !(var.sqrt() > 1e-3 * mean.abs().max(1.0)) {
        return Err(Error::dataset(path, "the reference image is flat: no background texture to track"));
    }
    Ok(())
}

fn turn_rgb(rgb: Array3<f32>, z: crate::geometry::ZAxis) -> Array3<f32> {
    let planes: Vec<Array2<f32>> = rgb.outer_iter().map(|p| to_canonical(p.to_owned(), z)).collect();
    let views: Vec<_> = planes.iter().map(|p| p.view()).collect();
    ndarray::stack(Axis(0), &views).expect("planes of one image share a shape")
}

/// Per-camera results of one frame.
pub struct CameraFrame {
    /// Measured w in the aligned frame, `(H, W, 2)` px, the camera's own motion removed.
    pub displacement: Array3<f32>,
    /// ρ* in the aligned frame, `(H, W)` kg/m² (NaN where the camera is left out).
    pub line_integral: Array2<f32>,
    /// The field corrections' figures (docs/dataset.md section 8).
    pub field: field::CameraField,
    /// Why the camera is left out of the frame's reconstruction, if it is.
    pub refusal: Option<field::Warning>,
}

/// One processed frame.
pub struct FrameResult {
    /// Per camera, in rig order.
    pub cameras: Vec<CameraFrame>,
    /// Δρ `(nz, n, n)`, kg/m³.
    pub volume: Array3<f32>,
    /// Figures for summary.json.
    pub figures: plume::FrameFigures,
}

/// Writes the files of section 6 for one frame: [`Runner::writer`] makes one; it owns what it
/// needs, so a frame's files can be written on another thread while the next frame is
/// processed (the writes, mostly the kernel's copying into the page cache, then fill the time
/// a core would otherwise wait in the frame's serial parts).
#[derive(Debug, Clone)]
pub struct FrameWriter {
    rig: crate::geometry::Rig,
    grid: crate::geometry::Grid,
    rho0_kg_m3: f64,
    opts: RunOptions,
}

/// A frame whose files are written: its index entries, figures and field figures and
/// warnings, for [`Runner::finish`].
#[derive(Debug)]
pub struct WrittenFrame {
    entries: Vec<crate::volume::IndexEntry>,
    figures: plume::FrameFigures,
    fields: Vec<field::CameraField>,
    warnings: Vec<field::Warning>,
}

/// The field figures and the warnings of a frame's cameras (a refused camera's, and a
/// `camera_excluded` for each camera left out for another reason).
fn frame_field(cameras: &[CameraFrame]) -> (Vec<field::CameraField>, Vec<field::Warning>) {
    let fields = cameras.iter().map(|c| c.field.clone()).collect();
    let mut warnings = Vec::new();
    for c in cameras {
        let Some(r) = &c.refusal else { continue };
        warnings.push(r.clone());
        if r.code != "camera_excluded" && !c.field.used {
            warnings.push(field::Warning {
                code: "camera_excluded".into(),
                message: format!(
                    "{}: left out; the frame is reconstructed from the other cameras",
                    c.field.camera
                ),
                ..r.clone()
            });
        }
    }
    (fields, warnings)
}

impl FrameWriter {
    /// Writes `result`'s files into `frame_dir` (named in index.html as `<frame>/…` under the
    /// output folder); `timings` receives the `write` seconds. The per-camera arrays are
    /// dropped once written.
    pub fn write(
        &self,
        frame_dir: &Path,
        result: FrameResult,
        timings: &mut BTreeMap<String, f64>,
    ) -> Result<WrittenFrame> {
        let entries = timed(timings, "write", || {
            outputs::write_frame(frame_dir, &self.rig, &self.grid, self.rho0_kg_m3, &result, &self.opts)
        })?;
        let (fields, warnings) = frame_field(&result.cameras);
        Ok(WrittenFrame { entries, figures: result.figures, fields, warnings })
    }
}

/// One camera of one frame: brightness, displacement, field corrections (mask, motion),
/// ray displacement, alignment, line integral. The timings add up CPU-side wall time per
/// stage (cameras run in parallel).
fn process_camera(
    st: &Setup,
    rig: &crate::geometry::Rig,
    k: usize,
    frame: &str,
    img: &Array2<f32>,
    opts: &RunOptions,
    timings: &mut BTreeMap<String, f64>,
) -> Result<CameraFrame> {
    let cam_name = &rig.cameras[k].name;
    // The frame at the reference's brightness (field::photometry), before the estimate reads a
    // gain change as a displacement.
    let (photo, normalised) = timed(timings, "field", || {
        Ok(field::normalise_brightness(&st.field_refs[k], img.view(), &st.field_params))
    })?;
    let img = normalised.as_ref().unwrap_or(img);
    let (mut wref, plane) = timed(timings, "flow", || {
        st.flow_refs[k]
            .displacement_and_plane(img.view())
            .map_err(|e| Error::stage(format!("flow ({cam_name}, {frame})"), e.to_string()))
    })?;
    // What no longer matches is masked, the camera's motion removed from w (in place).
    let corr = timed(timings, "field", || {
        Ok(field::correct(
            &st.field_refs,
            k,
            cam_name,
            frame,
            img.view(),
            &photo,
            &mut wref,
            &st.field_params,
        ))
    })?;
    if corr.refusal.is_some() && !corr.report.used {
        // Left out of the frame: its w is kept for inspection, its ρ* is unknown.
        let w_meas = match &st.alignments[k] {
            Some(al) => align::apply_to_displacement(wref.view(), al)?,
            None => wref,
        };
        let (h, w) = (w_meas.dim().0, w_meas.dim().1);
        return Ok(CameraFrame {
            displacement: w_meas,
            line_integral: Array2::from_elem((h, w), f32::NAN),
            field: corr.report,
            refusal: corr.refusal,
        });
    }
    if let (Some(m), Some(prepared)) = (&corr.applied, &st.refine_refs[k]) {
        return moved_camera(st, rig, k, frame, img, opts, timings, wref, corr.clone(), *m, prepared);
    }
    // The frame the refinement reads over columns `cols` where part of it is masked: the
    // reference there, so the masked part pulls the fit toward no displacement instead of
    // toward an occluder's edges; `None` when nothing is masked.
    let refine_frame = |cols: std::ops::Range<usize>| -> Option<Array2<f32>> {
        let valid = corr.valid.as_ref()?;
        let mut part = img.slice(ndarray::s![.., cols.clone()]).to_owned();
        let reference = &st.field_refs[k].image;
        for ((v, j), x) in part.indexed_iter_mut() {
            if !valid[[v, cols.start + j]] {
                *x = reference[[v, cols.start + j]];
            }
        }
        Some(part)
    };
    // w_ray: the windowed flow carried to the flow-image grid, then refined at pixel scale
    // on the image equation itself (flow::refine). Windowed estimators mis-integrate the
    // near-caustic spike of w_ray at a sharp edge (a pipe's shear layer) by a
    // texture-dependent few per cent of ρ*; the refinement resolves it (BENCHMARKS.md,
    // line integral).
    let w_ray = timed(timings, "flow", || {
        let init = flow::ray_from_measured(&wref);
        let Some(prepared) = &st.refine_refs[k] else { return Ok(init) };
        let failed =
            |e: Error| Error::stage(format!("flow ({cam_name}, {frame}, refinement)"), e.to_string());
        match st.refine_bands[k] {
            Some((a, b)) => {
                let corrected = refine_frame(a..b);
                let part_img = match &corrected {
                    Some(p) => p.view(),
                    None => img.slice(ndarray::s![.., a..b]),
                };
                let part =
                    prepared.refine_ray(part_img, init.slice(ndarray::s![.., a..b, ..])).map_err(failed)?;
                let mut full = init;
                band::paste(&mut full, part.view(), a);
                Ok(full)
            }
            // The whole image: the refinement's reference is the flow reference's, so the
            // flow image checked and normalised for the windowed estimate is taken over.
            None => match refine_frame(0..img.ncols()) {
                Some(p) => prepared.refine_ray(p.view(), init.view()).map_err(failed),
                None => prepared.refine_ray_normalised(&plane, init.view()).map_err(failed),
            },
        }
    })?;
    let (w_meas, w_ray) = timed(timings, "align", || {
        Ok(match &st.alignments[k] {
            Some(al) => {
                let mut both = align::apply_to_displacements(&[wref.view(), w_ray.view()], al)?;
                let w_ray = both.pop().expect("two fields");
                (both.pop().expect("two fields"), w_ray)
            }
            None => (wref, w_ray),
        })
    })?;
    // Masked pixels are unknowns of the solve, filled harmonically from their surroundings.
    let valid = match (&corr.valid, &st.alignments[k]) {
        (Some(v), Some(al)) => Some(field::mask::aligned_mask(v, al)),
        (v, _) => v.clone(),
    };
    let params = poisson::PoissonParams { binning: opts.binning, valid, ..Default::default() };
    let rho_star = timed(timings, "poisson", || {
        poisson::line_integral(w_ray.view(), st.c_kg_m2[k], &params)
            .map_err(|e| Error::stage(format!("poisson ({cam_name}, {frame})"), e.to_string()))
    })?;
    Ok(CameraFrame {
        displacement: w_meas,
        line_integral: rho_star,
        field: corr.report,
        refusal: corr.refusal,
    })
}

/// [`process_camera`] for a camera that moved (`m` fitted and removed from `wref` by
/// [`field::correct`]) when the run refines `w_ray`: the refinement reads the frame as taken and
/// samples the reference at the motion-free positions (`refine_ray_offset`), so neither image
/// is resampled; its `w_ray` and the line integral are on the frame's grid, and ρ* (continuous)
/// is read back on the reference's (and aligned) grid.
#[allow(clippy::too_many_arguments)]
fn moved_camera(
    st: &Setup,
    rig: &crate::geometry::Rig,
    k: usize,
    frame: &str,
    img: &Array2<f32>,
    opts: &RunOptions,
    timings: &mut BTreeMap<String, f64>,
    wref: Array3<f32>,
    corr: field::Correction,
    m: field::motion::Motion,
    prepared: &flow::refine::RefineReference,
) -> Result<CameraFrame> {
    let cam_name = &rig.cameras[k].name;
    let failed = |e: Error| Error::stage(format!("flow ({cam_name}, {frame}, refinement)"), e.to_string());
    let valid_f = corr.valid.as_ref().map(|v| field::motion::mask_to_frame_grid(v, &m));
    let w_ray_f = timed(timings, "flow", || {
        let init = field::motion::to_frame_grid(flow::ray_from_measured(&wref).view(), &m);
        let mut img_f = img.clone();
        if let Some(valid) = &valid_f {
            let reference = &st.field_refs[k].image;
            for ((v, u), x) in img_f.indexed_iter_mut() {
                if !valid[[v, u]] {
                    *x = reference[[v, u]];
                }
            }
        }
        match st.refine_bands[k] {
            Some((a, b)) => {
                let part = prepared
                    .refine_ray_offset(
                        img_f.slice(ndarray::s![.., a..b]),
                        init.slice(ndarray::s![.., a..b, ..]),
                        m.offset_coeffs(a),
                    )
                    .map_err(failed)?;
                let mut full = init;
                band::paste(&mut full, part.view(), a);
                Ok(full)
            }
            None => prepared.refine_ray_offset(img_f.view(), init.view(), m.offset_coeffs(0)).map_err(failed),
        }
    })?;
    let params = poisson::PoissonParams { binning: opts.binning, valid: valid_f, ..Default::default() };
    let rho_f = timed(timings, "poisson", || {
        poisson::line_integral(w_ray_f.view(), st.c_kg_m2[k], &params)
            .map_err(|e| Error::stage(format!("poisson ({cam_name}, {frame})"), e.to_string()))
    })?;
    // Aligned q → raw reference x → frame p = T(x); ρ* scales by the alignment's scale² (its
    // gradient carries w_al = scale·R·w_raw, section 5).
    let (rho_star, w_meas) = timed(timings, "align", || {
        Ok(match &st.alignments[k] {
            Some(al) => (
                field::motion::from_frame_grid(
                    rho_f.view(),
                    |q| m.map(al.aligned_to_raw(q)),
                    al.scale * al.scale,
                ),
                align::apply_to_displacement(wref.view(), al)?,
            ),
            None => (field::motion::from_frame_grid(rho_f.view(), |q| m.map(q), 1.0), wref),
        })
    })?;
    Ok(CameraFrame {
        displacement: w_meas,
        line_integral: rho_star,
        field: corr.report,
        refusal: corr.refusal,
    })
}

/// The images of one frame, every camera's, canonical orientation, checked against the
/// references' sizes (read in parallel: decoding is most of it).
pub fn read_frame(ds: &Dataset, frame: &str, sizes: &[(usize, usize)]) -> Result<Vec<Array2<f32>>> {
    (0..ds.cameras.len()).into_par_iter().map(|k| ds.frame(k, frame, (sizes[k].1, sizes[k].0))).collect()
}

fn reconstruct(
    line_integrals: &[ndarray::ArrayView2<f32>],
    rig: &crate::geometry::Rig,
    st: &Setup,
    progress: &dyn Progress,
) -> Result<(Array3<f32>, Option<tomo::FillCheck>)> {
    let (sinos, dt) = tomo::sinogram::build(line_integrals, &rig.cameras, &st.grid, &Default::default())?;
    let geom = tomo::sinogram::geometry(&rig.cameras, &st.grid, sinos.dim().2, dt)?;
    progress.begin("tomography", st.grid.nz as u64);
    let vol = tomo::reconstruct_batch_checked(sinos.view(), &geom, st.tomo_method, &tomo::Params::default())?;
    progress.advance(st.grid.nz as u64);
    Ok(vol)
}

/// The figures of the frame reconstructed without each camera in turn (the jackknife of
/// [`plume::confidence`]): the same sinograms with one view left out, the same method.
fn leave_one_out(
    line_integrals: &[ndarray::ArrayView2<f32>],
    rig: &crate::geometry::Rig,
    st: &Setup,
    frac: f64,
) -> Result<Vec<plume::FrameFigures>> {
    let (sinos, dt) = tomo::sinogram::build(line_integrals, &rig.cameras, &st.grid, &Default::default())?;
    let geom = tomo::sinogram::geometry(&rig.cameras, &st.grid, sinos.dim().2, dt)?;
    let views = geom.views();
    if views < 2 {
        return Ok(Vec::new());
    }
    (0..views)
        .map(|k| {
            let keep: Vec<usize> = (0..views).filter(|&i| i != k).collect();
            let sub = sinos.select(Axis(1), &keep);
            let angles = keep.iter().map(|&i| geom.angles_deg[i]).collect();
            let g = tomo::Geometry::new(
                angles,
                geom.bins,
                geom.pixel_mm,
                geom.n,
                geom.voxel_mm,
                geom.diameter_mm,
            )?;
            let vol = tomo::reconstruct_batch(sub.view(), &g, st.tomo_method, &tomo::Params::default())?;
            plume::frame_figures(vol.view(), &st.grid, &rig.beams, frac, st.rho0_kg_m3)
        })
        .collect()
}

/// A run prepared for one dataset: references, alignments, grid and physics are set up once
/// and shared by every frame, which is then processed and written one at a time, so memory
/// does not grow with the number of frames.
pub struct Runner<'a> {
    ds: &'a Dataset,
    st: Setup,
    opts: RunOptions,
    timings: BTreeMap<String, f64>,
    frames: Vec<plume::FrameFigures>,
    /// Per frame of `frames`, its cameras' field figures.
    frame_fields: Vec<Vec<field::CameraField>>,
    warnings: Vec<field::Warning>,
    index: Vec<crate::volume::IndexEntry>,
    t0: Instant,
}

impl<'a> Runner<'a> {
    /// Checks the options and sets up everything the frames share (references read and
    /// averaged, alignment fitted, grid and physics).
    pub fn new(ds: &'a Dataset, opts: &RunOptions, progress: &dyn Progress) -> Result<Self> {
        let t0 = Instant::now();
        let mut timings = BTreeMap::new();
        opts.validate().map_err(|(k, why)| Error::param(k, why))?;
        for w in &ds.warnings {
            progress.warn(w);
        }
        let warnings = ds.warnings.iter().map(|w| field::Warning::run("dataset", w.clone())).collect();
        let st = timed(&mut timings, "setup", || setup(ds, opts, progress))?;
        Ok(Runner {
            ds,
            st,
            opts: opts.clone(),
            timings,
            frames: Vec::new(),
            frame_fields: Vec::new(),
            warnings,
            index: Vec::new(),
            t0,
        })
    }

    /// Image size `(W, H)` of each camera, in rig order.
    pub fn sizes(&self) -> &[(usize, usize)] {
        &self.st.sizes
    }

    /// Processes one frame from its images (one per camera, as [`read_frame`] returns them)
    /// and returns the figures, volume and per-camera fields; `timings` receives this frame's
    /// per-stage seconds (CPU-side, summed over cameras) as well as the run's totals.
    pub fn process(
        &mut self,
        frame: &str,
        images: &[Array2<f32>],
        progress: &dyn Progress,
        timings: &mut BTreeMap<String, f64>,
    ) -> Result<FrameResult> {
        let cameras = self.process_cameras(frame, images, progress, timings)?;
        let (volume, fill) = self.reconstruct(&cameras, progress, timings)?;
        let figures = self.figures(frame, &volume, &cameras, fill, timings)?;
        Ok(FrameResult { cameras, volume, figures })
    }

    /// [`Self::process`] and then [`FrameWriter::write`] into `frame_dir`, with the writes
    /// moved forward: each camera's files are written on a thread of their own while the
    /// tomography runs, the volume's raw files while the plume figures are computed, so that a
    /// frame with no next frame to hide its writes behind (a run's last, or only, frame) waits
    /// on the disk for as little as it can. The same files and figures as the two calls.
    pub fn process_and_write(
        &mut self,
        frame: &str,
        images: &[Array2<f32>],
        frame_dir: &Path,
        progress: &dyn Progress,
        timings: &mut BTreeMap<String, f64>,
    ) -> Result<WrittenFrame> {
        let cameras = self.process_cameras(frame, images, progress, timings)?;
        let (rig, grid, opts) = (&self.ds.rig.rig, &self.st.grid, &self.opts);
        let rho0_kg_m3 = self.st.rho0_kg_m3;
        let timed_write = |f: &dyn Fn() -> Result<Vec<crate::volume::IndexEntry>>| {
            let t0 = Instant::now();
            (f(), t0.elapsed().as_secs_f64())
        };
        let joined = |job: std::thread::ScopedJoinHandle<'_, _>| {
            job.join().unwrap_or_else(|_| (Err(Error::stage("write", "a writing thread panicked")), 0.0))
        };
        let this = &*self;
        let (volume, camera_files) = std::thread::scope(|scope| {
            let cameras_job = scope.spawn(|| {
                timed_write(&|| outputs::write_camera_files(frame_dir, rig, frame, &cameras, opts, false))
            });
            let volume = this.reconstruct(&cameras, progress, timings);
            (volume, joined(cameras_job))
        });
        let (volume, fill) = volume?;
        let (figures, volume_files) = std::thread::scope(|scope| {
            let volume_job = scope.spawn(|| {
                timed_write(&|| {
                    Ok(vec![outputs::write_volume_files(frame_dir, frame, grid, &volume, rho0_kg_m3)?])
                })
            });
            (this.figures(frame, &volume, &cameras, fill, timings), joined(volume_job))
        });
        let figures = figures?;
        let mut entries = volume_files.0?;
        let pictures = timed(timings, "write", || {
            outputs::write_volume_pictures(frame_dir, rig, grid, volume.view(), &figures, opts)
        })?;
        entries.extend(pictures);
        entries.extend(camera_files.0?);
        *timings.entry("write".to_string()).or_insert(0.0) += camera_files.1 + volume_files.1;
        let (fields, warnings) = frame_field(&cameras);
        Ok(WrittenFrame { entries, figures, fields, warnings })
    }

    /// The cameras of one frame, in parallel: displacement, ray displacement, alignment, ρ*.
    fn process_cameras(
        &self,
        frame: &str,
        images: &[Array2<f32>],
        progress: &dyn Progress,
        timings: &mut BTreeMap<String, f64>,
    ) -> Result<Vec<CameraFrame>> {
        let rig = &self.ds.rig.rig;
        let ncam = rig.cameras.len();
        if images.len() != ncam {
            return Err(Error::stage(frame, format!("{} images for {ncam} cameras", images.len())));
        }
        let (st, opts) = (&self.st, &self.opts);
        progress.begin(&format!("{frame}: displacement and line integrals"), ncam as u64);
        // Cameras in parallel: the pixel-scale refinement is serial within one image.
        let per_camera: Vec<Result<(CameraFrame, BTreeMap<String, f64>)>> = (0..ncam)
            .into_par_iter()
            .map(|k| {
                let mut t = BTreeMap::new();
                let cf = process_camera(st, rig, k, frame, &images[k], opts, &mut t)?;
                progress.advance(1);
                Ok((cf, t))
            })
            .collect();
        let mut cameras = Vec::with_capacity(ncam);
        for r in per_camera {
            let (cf, t) = r?;
            for (stage, secs) in t {
                *timings.entry(stage).or_insert(0.0) += secs;
            }
            cameras.push(cf);
        }
        for w in frame_field(&cameras).1 {
            progress.warn(&format!("frame `{frame}`: [{}] {}", w.code, w.message));
        }
        if cameras.iter().all(|c| !c.field.used) {
            return Err(Error::stage(
                frame,
                "every camera is left out (see the warnings): nothing to reconstruct",
            ));
        }
        Ok(cameras)
    }

    /// Δρ of one frame from its cameras' ρ*, and what the wedge-fill test found.
    fn reconstruct(
        &self,
        cameras: &[CameraFrame],
        progress: &dyn Progress,
        timings: &mut BTreeMap<String, f64>,
    ) -> Result<(Array3<f32>, Option<tomo::FillCheck>)> {
        // Only the cameras in use: tomo takes the views it is given with their geometry.
        let rig = &self.ds.rig.rig;
        let used: Vec<usize> = (0..cameras.len()).filter(|&k| cameras[k].field.used).collect();
        let views: Vec<_> = used.iter().map(|&k| cameras[k].line_integral.view()).collect();
        if used.len() == cameras.len() {
            return timed(timings, "tomo", || reconstruct(&views, rig, &self.st, progress));
        }
        let subset = self.used_rig(cameras);
        timed(timings, "tomo", || reconstruct(&views, &subset, &self.st, progress))
    }

    /// The rig of the cameras in use in this frame (all of them unless the field corrections
    /// left some out).
    fn used_rig(&self, cameras: &[CameraFrame]) -> crate::geometry::Rig {
        let rig = &self.ds.rig.rig;
        let mut subset = rig.clone();
        subset.cameras =
            (0..cameras.len()).filter(|&k| cameras[k].field.used).map(|k| rig.cameras[k].clone()).collect();
        subset
    }

    /// The plume figures of one frame's volume, with their intervals (from the cameras' ρ*,
    /// [`leave_one_out`]) unless the options turn them off, and every beam's validity.
    fn figures(
        &self,
        frame: &str,
        volume: &Array3<f32>,
        cameras: &[CameraFrame],
        fill: Option<tomo::FillCheck>,
        timings: &mut BTreeMap<String, f64>,
    ) -> Result<plume::FrameFigures> {
        let (rig, st) = (&self.ds.rig.rig, &self.st);
        let mut figures = timed(timings, "plume", || {
            plume::frame_figures(volume.view(), &st.grid, &rig.beams, self.opts.threshold, st.rho0_kg_m3)
        })?;
        // The cameras left out of this frame by the field corrections (docs/dataset.md section 8)
        // take no part in the intervals, and flag every beam `camera_excluded`.
        let used: Vec<usize> = (0..cameras.len()).filter(|&k| cameras[k].field.used).collect();
        let excluded: Vec<String> =
            cameras.iter().filter(|c| !c.field.used).map(|c| c.field.camera.clone()).collect();
        if self.opts.intervals {
            let views: Vec<_> = used.iter().map(|&k| cameras[k].line_integral.view()).collect();
            let subset = self.used_rig(cameras);
            let loo =
                timed(timings, "intervals", || leave_one_out(&views, &subset, st, self.opts.threshold))?;
            plume::confidence::set_intervals(&mut figures, &loo);
        }
        let extents: Vec<_> = used.iter().map(|&k| st.view_extents[k].clone()).collect();
        plume::confidence::set_validity(&mut figures, &st.grid, &extents, &excluded);
        figures.wedge_fill = fill;
        figures.frame = frame.to_string();
        Ok(figures)
    }

    /// What writes a frame's files, owning its share of the run's settings, so that it can
    /// run on a thread of its own while the next frame is processed (see [`FrameWriter`]).
    pub fn writer(&self) -> FrameWriter {
        FrameWriter {
            rig: self.ds.rig.rig.clone(),
            grid: self.st.grid,
            rho0_kg_m3: self.st.rho0_kg_m3,
            opts: self.opts.clone(),
        }
    }

    /// Takes a written frame into the run: its index entries, its figures for the summary
    /// (returned), a warning if no slice held a plume.
    pub fn finish(&mut self, written: WrittenFrame, progress: &dyn Progress) -> plume::FrameFigures {
        let WrittenFrame { entries, mut figures, fields, warnings } = written;
        self.index.extend(entries);
        self.warnings.extend(warnings);
        if figures.slices.is_empty() {
            let w = format!("frame `{}`: no slice has a plume standing clear of the noise", figures.frame);
            progress.warn(&w);
            self.warnings.push(field::Warning {
                frame: Some(figures.frame.clone()),
                camera: None,
                code: "no_plume".into(),
                message: w,
            });
        }
        let doubtful: Vec<&str> = figures
            .beams
            .iter()
            .filter(|b| b.flags.iter().any(|f| f == plume::confidence::LOW_CONFIDENCE))
            .map(|b| b.name.as_str())
            .collect();
        if !doubtful.is_empty() {
            let w = format!(
                "frame `{}`: the 95 % interval of beam(s) {} is wider than 10 % of the value",
                figures.frame,
                doubtful.join(", ")
            );
            progress.warn(&w);
            self.warnings.push(field::Warning {
                frame: Some(figures.frame.clone()),
                camera: None,
                code: plume::confidence::LOW_CONFIDENCE.into(),
                message: w,
            });
        }
        figures.slice_figures = Vec::new();
        self.frames.push(figures.clone());
        self.frame_fields.push(fields);
        figures
    }

    /// Adds `frame`'s stage times to the run's totals.
    pub fn add_timings(&mut self, frame_timings: &BTreeMap<String, f64>) {
        for (stage, secs) in frame_timings {
            *self.timings.entry(stage.clone()).or_insert(0.0) += secs;
        }
    }

    /// Records a warning for the summary (already shown by the caller).
    pub fn push_warning(&mut self, warning: field::Warning) {
        self.warnings.push(warning);
    }

    /// Figures of frames processed in an earlier, interrupted run (streaming resume), kept
    /// in the summary before this run's.
    pub fn adopt_frames(&mut self, frames: Vec<plume::FrameFigures>) {
        self.frame_fields.splice(0..0, frames.iter().map(|_| Vec::new()));
        self.frames.splice(0..0, frames);
    }

    /// The summary of every frame so far.
    pub fn summary(&self) -> Summary {
        let (ds, st) = (self.ds, &self.st);
        let rig = &ds.rig.rig;
        let mut timings = self.timings.clone();
        timings.insert("total".into(), self.t0.elapsed().as_secs_f64());
        let mut methods = BTreeMap::new();
        methods.insert("flow".to_string(), st.flow_method.name().to_string());
        methods.insert("tomo".to_string(), st.tomo_method.to_string());
        Summary {
            schema_version: summary::SCHEMA_VERSION,
            gsis_version: crate::VERSION.to_string(),
            dataset: summary::dataset_path(&ds.root),
            started_at: summary::rfc3339_utc(std::time::SystemTime::now() - self.t0.elapsed()),
            options: summary::options_used(&self.opts, &st.flow_method, st.tomo_method, &st.field_params),
            ambient: summary::AmbientSummary {
                density_kg_m3: st.rho0_kg_m3,
                refractive_index: st.n0,
                temperature_c: rig.ambient.temperature_c,
                pressure_pa: rig.ambient.pressure_pa,
                relative_humidity: rig.ambient.relative_humidity,
            },
            gladstone_dale_m3_per_kg: st.gladstone_dale,
            grid: summary::GridSummary {
                voxel_mm: st.grid.voxel_mm,
                n: st.grid.n,
                z0_mm: st.grid.z0_mm,
                dz_mm: st.grid.dz_mm,
                nz: st.grid.nz,
                diameter_mm: st.grid.diameter_mm,
            },
            alignment: st.alignments.iter().flatten().cloned().collect(),
            frames: self
                .frames
                .iter()
                .zip(&self.frame_fields)
                .map(|(f, c)| summary::FrameSummary { figures: f.clone(), cameras: c.clone() })
                .collect(),
            timing_s: timings,
            methods,
            cameras: rig
                .cameras
                .iter()
                .zip(&st.sizes)
                .zip(&st.c_kg_m2)
                .map(|((c, &(w, h)), &ck)| summary::CameraSummary {
                    camera: c.name.clone(),
                    s_mm: c.object_pixel_mm(),
                    k_mm: c.lever_mm(),
                    c_kg_m2: ck,
                    width_px: w,
                    height_px: h,
                })
                .collect(),
            warnings: self.warnings.clone(),
        }
    }

    /// Writes `summary.json` (atomically) and, with pictures, `index.html` into `out_dir`.
    pub fn write_summary(&self, out_dir: &Path) -> Result<Summary> {
        let summary = self.summary();
        let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::stage("summary", e.to_string()))?;
        crate::io::atomic_write(&out_dir.join("summary.json"), &json)?;
        if self.opts.pictures {
            outputs::write_report(out_dir, &self.ds.root, &summary, &self.index, &self.opts)?;
        }
        Ok(summary)
    }
}

/// Runs every stage on every frame of `ds` and writes the outputs of section 6 into
/// `out_dir` (which the caller stages and renames when whole). Returns the summary, also
/// written as `summary.json`. The next frame's images are decoded on a second thread while
/// the current one is processed (one frame ahead, so memory stays bounded).
pub fn run(ds: &Dataset, out_dir: &Path, opts: &RunOptions, progress: &dyn Progress) -> Result<Summary> {
    if ds.frames.is_empty() {
        return Err(Error::dataset(&ds.root, "no frame is present in every camera"));
    }
    let mut runner = Runner::new(ds, opts, progress)?;
    let sizes = runner.sizes().to_vec();
    let writer = runner.writer();
    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<stream::Delivery>(1);
        let (sizes, writer) = (&sizes, &writer);
        scope.spawn(move || {
            let once = StreamOptions::default();
            stream::reader(ds, sizes, &Default::default(), &once, tx, progress)
        });
        // Frame k's files are written on their own thread while frame k + 1 is processed.
        type Job<'s> = std::thread::ScopedJoinHandle<'s, (Result<WrittenFrame>, BTreeMap<String, f64>)>;
        let settle = |job: Job, runner: &mut Runner| -> Result<()> {
            let (written, t) =
                job.join().map_err(|_| Error::stage("write", "the writing thread panicked"))?;
            runner.finish(written?, progress);
            runner.add_timings(&t);
            Ok(())
        };
        let mut in_flight: Option<Job> = None;
        let last = ds.frames.last().cloned();
        for (frame, read_s, images) in rx {
            let mut t = BTreeMap::new();
            t.insert("read".to_string(), read_s);
            let dir = out_dir.join(&frame);
            if Some(&frame) == last.as_ref() {
                // Nothing follows to hide this frame's writes behind: they start as its
                // results do.
                let written = runner.process_and_write(&frame, &images?, &dir, progress, &mut t)?;
                if let Some(job) = in_flight.take() {
                    settle(job, &mut runner)?;
                }
                runner.finish(written, progress);
                runner.add_timings(&t);
                continue;
            }
            let result = runner.process(&frame, &images?, progress, &mut t)?;
            if let Some(job) = in_flight.take() {
                settle(job, &mut runner)?;
            }
            in_flight = Some(scope.spawn(move || (writer.write(&dir, result, &mut t), t)));
        }
        if let Some(job) = in_flight.take() {
            settle(job, &mut runner)?;
        }
        Ok(())
    })?;
    runner.write_summary(out_dir)
}
