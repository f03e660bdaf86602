//! The whole chain of `gsis run` for one dataset (DATASET.md section 6): displacement →
//! alignment → line integrals → sinograms → tomography → volume → plume figures → files.
//!
//! Work shared by every frame is done once: references are read and turned once per camera,
//! the alignment is fitted once per camera, and the slice geometry (projector) is set up
//! once for the run.

pub mod options;
mod outputs;
pub mod progress;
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
use crate::{flow, physics, plume, poisson, tomo};

pub use options::RunOptions;
pub use progress::{Progress, Silent};
pub use summary::Summary;

/// What the run derives from the rig once, before any frame.
struct Setup {
    sizes: Vec<(usize, usize)>,
    references: Vec<Array2<f32>>,
    alignments: Vec<Option<Alignment>>,
    grid: Grid,
    rho0_kg_m3: f64,
    n0: f64,
    gladstone_dale: f64,
    c_kg_m2: Vec<f64>,
    flow_method: flow::Method,
    tomo_method: tomo::Method,
}

fn timed<T>(timings: &mut BTreeMap<String, f64>, stage: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let t0 = Instant::now();
    let r = f();
    *timings.entry(stage.to_string()).or_insert(0.0) += t0.elapsed().as_secs_f64();
    r
}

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
    progress.begin("references", rig.cameras.len() as u64);
    let mut references = Vec::with_capacity(rig.cameras.len());
    for k in 0..rig.cameras.len() {
        let r = ds.reference(k)?;
        check_texture(&r, &ds.cameras[k].references[0])?;
        references.push(r);
        progress.advance(1);
    }
    let sizes: Vec<(usize, usize)> = references.iter().map(|r| (r.ncols(), r.nrows())).collect();
    let mut alignments = vec![None; rig.cameras.len()];
    if let Some(spec) = &rig.alignment {
        for (k, cam) in rig.cameras.iter().enumerate() {
            let Some(path) = &ds.cameras[k].calibration else {
                progress.warn(&format!(
                    "[alignment] is set but {} has no calibration image: camera `{}` is taken as aligned",
                    ds.root.join("calibration").display(),
                    cam.name
                ));
                continue;
            };
            let rgb = read_rgb(path)?;
            let rgb = turn_rgb(rgb, cam.z_axis_in_image);
            let (w, h) = sizes[k];
            if rgb.dim().1 != h || rgb.dim().2 != w {
                return Err(Error::dataset(
                    path,
                    format!(
                        "is {}×{} but camera `{}`'s images are {w}×{h}",
                        rgb.dim().2,
                        rgb.dim().1,
                        cam.name
                    ),
                ));
            }
            let al = align::align_camera(rgb.view(), Some(references[k].view()), cam, spec)
                .map_err(|e| Error::dataset(path, e.to_string()))?;
            alignments[k] = Some(al);
        }
    }
    let grid = rig.grid(&sizes);
    let rho0_kg_m3 = physics::ambient_density_kg_m3(&rig.ambient);
    let n0 = physics::ambient_refractive_index(&rig.ambient, rig.rig.wavelength_nm);
    let gladstone_dale = physics::plume_gladstone_dale(&rig.plume, &rig.ambient, rig.rig.wavelength_nm);
    let c_kg_m2 = rig.cameras.iter().map(|c| c.poisson_c_kg_m2(n0, gladstone_dale)).collect();
    Ok(Setup {
        sizes,
        references,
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
    /// Measured w in the aligned frame, `(H, W, 2)` px.
    pub displacement: Array3<f32>,
    /// ρ* in the aligned frame, `(H, W)` kg/m².
    pub line_integral: Array2<f32>,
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

/// One camera of one frame: displacement, ray displacement, alignment, line integral. The
/// timings add up CPU-side wall time per stage (cameras run in parallel).
fn process_camera(
    ds: &Dataset,
    st: &Setup,
    k: usize,
    frame: &str,
    opts: &RunOptions,
    timings: &mut BTreeMap<String, f64>,
) -> Result<CameraFrame> {
    let rig = &ds.rig.rig;
    let (w, h) = st.sizes[k];
    let img = timed(timings, "read", || ds.frame(k, frame, (h, w)))?;
    let cam_name = &rig.cameras[k].name;
    let wref = timed(timings, "flow", || {
        flow::displacement(st.references[k].view(), img.view(), &st.flow_method)
            .map_err(|e| Error::stage(format!("flow ({cam_name}, {frame})"), e.to_string()))
    })?;
    // w_ray: the windowed flow carried to the flow-image grid, then refined at pixel scale
    // on the image equation itself (flow::refine). Windowed estimators mis-integrate the
    // near-caustic spike of w_ray at a sharp edge (a pipe's shear layer) by a
    // texture-dependent few per cent of ρ*; the refinement resolves it (measured on the
    // independent lab-pipe example: bench/flow/RHO_RESULTS.md).
    let w_ray = timed(timings, "flow", || {
        let init = flow::ray_from_measured(&wref);
        flow::refine_ray(st.references[k].view(), img.view(), init.view(), &flow::RefineParams::default())
            .map_err(|e| Error::stage(format!("flow ({cam_name}, {frame}, refinement)"), e.to_string()))
    })?;
    let (w_meas, w_ray) = timed(timings, "align", || {
        Ok(match &st.alignments[k] {
            Some(al) => (
                align::apply_to_displacement(wref.view(), al)?,
                align::apply_to_displacement(w_ray.view(), al)?,
            ),
            None => (wref, w_ray),
        })
    })?;
    let params = poisson::PoissonParams { binning: opts.binning, ..Default::default() };
    let rho_star = timed(timings, "poisson", || {
        poisson::line_integral(w_ray.view(), st.c_kg_m2[k], &params)
            .map_err(|e| Error::stage(format!("poisson ({cam_name}, {frame})"), e.to_string()))
    })?;
    Ok(CameraFrame { displacement: w_meas, line_integral: rho_star })
}

fn process_frame(
    ds: &Dataset,
    st: &Setup,
    frame: &str,
    opts: &RunOptions,
    timings: &mut BTreeMap<String, f64>,
    progress: &dyn Progress,
) -> Result<FrameResult> {
    let rig = &ds.rig.rig;
    let ncam = rig.cameras.len();
    progress.begin(&format!("{frame}: displacement and line integrals"), ncam as u64);
    // Cameras in parallel: the pixel-scale refinement is serial within one image.
    let per_camera: Vec<Result<(CameraFrame, BTreeMap<String, f64>)>> = (0..ncam)
        .into_par_iter()
        .map(|k| {
            let mut t = BTreeMap::new();
            let cf = process_camera(ds, st, k, frame, opts, &mut t)?;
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
    let views: Vec<_> = cameras.iter().map(|c| c.line_integral.view()).collect();
    let volume = timed(timings, "tomo", || reconstruct(&views, rig, st, progress))?;
    let mut figures = timed(timings, "plume", || {
        plume::frame_figures(volume.view(), &st.grid, &rig.beams, opts.threshold, st.rho0_kg_m3)
    })?;
    figures.frame = frame.to_string();
    Ok(FrameResult { cameras, volume, figures })
}

fn reconstruct(
    line_integrals: &[ndarray::ArrayView2<f32>],
    rig: &crate::geometry::Rig,
    st: &Setup,
    progress: &dyn Progress,
) -> Result<Array3<f32>> {
    let (sinos, dt) = tomo::sinogram::build(line_integrals, &rig.cameras, &st.grid, &Default::default())?;
    let geom = tomo::sinogram::geometry(&rig.cameras, &st.grid, sinos.dim().2, dt)?;
    progress.begin("tomography", st.grid.nz as u64);
    let vol = tomo::reconstruct_batch(sinos.view(), &geom, st.tomo_method, &tomo::Params::default())?;
    progress.advance(st.grid.nz as u64);
    Ok(vol)
}

/// Runs every stage on every frame of `ds` and writes the outputs of section 6 into
/// `out_dir` (which the caller stages and renames when whole). Returns the summary, also
/// written as `summary.json`.
pub fn run(ds: &Dataset, out_dir: &Path, opts: &RunOptions, progress: &dyn Progress) -> Result<Summary> {
    let t0 = Instant::now();
    let mut timings = BTreeMap::new();
    opts.validate().map_err(|(k, why)| Error::param(k, why))?;
    if ds.frames.is_empty() {
        return Err(Error::dataset(&ds.root, "no frame is present in every camera"));
    }
    let mut warnings = ds.warnings.clone();
    for w in &warnings {
        progress.warn(w);
    }
    let st = timed(&mut timings, "setup", || setup(ds, opts, progress))?;
    let rig = &ds.rig.rig;
    let mut frames = Vec::with_capacity(ds.frames.len());
    let mut index = Vec::new();
    for frame in &ds.frames {
        let result = process_frame(ds, &st, frame, opts, &mut timings, progress)?;
        index.extend(timed(&mut timings, "write", || {
            outputs::write_frame(out_dir, frame, rig, &st.grid, st.rho0_kg_m3, &result, opts)
        })?);
        if result.figures.slices.is_empty() {
            let w = format!("frame `{frame}`: no slice has a plume standing clear of the noise");
            progress.warn(&w);
            warnings.push(w);
        }
        frames.push(result.figures);
    }
    timings.insert("total".into(), t0.elapsed().as_secs_f64());
    let mut methods = BTreeMap::new();
    methods.insert("flow".to_string(), st.flow_method.name().to_string());
    methods.insert("tomo".to_string(), st.tomo_method.to_string());
    let summary = Summary {
        gsis_version: crate::VERSION.to_string(),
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
        frames,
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
        warnings,
    };
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| Error::stage("summary", e.to_string()))?;
    crate::io::atomic_write(&out_dir.join("summary.json"), &json)?;
    if opts.pictures {
        index.insert(
            0,
            crate::volume::IndexEntry {
                title: "Summary".into(),
                file: "summary.json".into(),
                caption: "plume figures, beams, alignment and timings".into(),
            },
        );
        crate::volume::write_index_html(out_dir, &format!("gsis: {}", ds.root.display()), &index)?;
    }
    Ok(summary)
}
