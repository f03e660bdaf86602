//! The whole chain of `gsis run` for one dataset (docs/dataset.md section 6), in the paper's
//! order: displacement → alignment → line integrals → sinograms → tomography → volume →
//! plume figures → files.
//!
//! `Run::process_frame` below is that chain for one frame, every camera through one stage
//! before the next. Work shared by every frame is done once (`setup`): references are read
//! and prepared once per camera, the alignment is fitted once per camera, and the slice
//! geometry is set up once for the run. When things happen (images decoded one frame ahead,
//! a frame's files written while the next is processed, stage times) is `schedule`'s
//! concern, and the streaming of sequences [`stream`]'s.

pub mod band;
mod camera;
pub mod displacement;
pub mod options;
mod outputs;
pub mod progress;
mod schedule;
mod setup;
pub mod stream;
pub mod summary;

use std::sync::Arc;

use ndarray::{Array2, Array3, ArrayView2, Axis};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::geometry::{RayModel, Rig};
use crate::io::dataset::Dataset;
use crate::{field, plume, tomo};
use setup::Setup;

pub use options::{Refine, RunOptions};
pub use progress::{Progress, Silent};
pub use schedule::run;
pub(crate) use schedule::{read_frame, Clock, Runner, Timings, WrittenFrame};
pub use stream::{run_stream, StreamOptions, StreamReport};
pub use summary::Summary;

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
    /// Per camera, in rig order (shared with the threads that write them early).
    pub cameras: Arc<Vec<CameraFrame>>,
    /// Δρ `(nz, n, n)`, kg/m³.
    pub volume: Arc<Array3<f32>>,
    /// Figures for summary.json.
    pub figures: plume::FrameFigures,
}

/// What the schedule lends [`Run::process_frame`]: where the stage times, the progress and the
/// results that can be written before the frame is done go.
pub(crate) struct Hooks<'h> {
    pub clock: &'h Clock,
    pub progress: &'h dyn Progress,
    pub early: &'h dyn EarlyOutputs,
}

/// Receives a frame's results as they become ready, so that their files can be written while
/// the rest of the frame is computed; by default nothing happens (they are written from the
/// [`FrameResult`]).
pub(crate) trait EarlyOutputs: Sync {
    /// Every camera's displacement and line integral are done.
    fn cameras_ready(&self, _cameras: &Arc<Vec<CameraFrame>>) {}
    /// The volume is reconstructed.
    fn volume_ready(&self, _volume: &Arc<Array3<f32>>) {}
}

/// Writes nothing early.
pub(crate) struct Later;
impl EarlyOutputs for Later {}

/// A run prepared for one dataset: the options, and what every frame shares ([`setup`]).
pub(crate) struct Run<'a> {
    ds: &'a Dataset,
    st: Setup,
    opts: RunOptions,
}

impl Run<'_> {
    /// One frame from its images (one per camera, in rig order, canonical orientation).
    pub(crate) fn process_frame(
        &self,
        frame: &str,
        images: &[Array2<f32>],
        at: &Hooks,
    ) -> Result<FrameResult> {
        let (st, clock) = (&self.st, at.clock);
        let names: Vec<&str> = self.rig().cameras.iter().map(|c| c.name.as_str()).collect();
        if images.len() != names.len() {
            return Err(Error::stage(frame, format!("{} images for {} cameras", images.len(), names.len())));
        }
        at.progress.begin(&format!("{frame}: displacement and line integrals"), names.len() as u64);
        // Sect. 2.3: the displacement w of the background between reference and frame, the
        // frame first brought to the reference's brightness; then what no longer matches is
        // masked and the camera's own motion removed (docs/dataset.md section 8).
        let light = clock.stage("field", || {
            each(&names, |k, _| match self.opts.field_corrections {
                true => camera::brightness(st, k, &images[k]),
                false => Ok(camera::Light::as_taken()),
            })
        })?;
        let img = |k: usize| light[k].image(&images[k]);
        let measured = clock.stage("flow", || {
            each(&names, |k, c| camera::displacement(st, k, c, frame, img(k), &light[k]))
        })?;
        let corrected = clock.stage("field", || {
            each_owned(measured, |k, m| {
                Ok(camera::field_corrections(st, k, names[k], frame, img(k), &light[k], m))
            })
        })?;
        // Sect. 2.3: the ray displacement w_ray, refined at pixel scale on the image equation.
        let rays = clock.stage("flow", || {
            each(&names, |k, c| camera::ray_displacement(st, k, c, frame, img(k), &light[k], &corrected[k]))
        })?;
        // Sect. 2.5: into the aligned frame of the calibration markers.
        let aligned = clock.stage("align", || {
            each_owned(corrected.into_iter().zip(rays).collect(), |k, (c, r)| camera::alignment(st, k, c, r))
        })?;
        // Sect. 2.4, App. B: the line-integrated density ρ* from w_ray by the Poisson equation.
        let cameras = clock.stage("poisson", || {
            each_owned(aligned, |k, a| {
                let cf = camera::line_integral(st, k, names[k], frame, self.opts.binning, a);
                at.progress.advance(1);
                cf
            })
        })?;
        let cameras = Arc::new(self.checked_cameras(frame, cameras, at.progress)?);
        at.early.cameras_ready(&cameras);
        // Sect. 2.6–2.7: the sinograms of the cameras in use, each slice reconstructed, the
        // slices stacked into the volume Δρ.
        let (volume, fill) = clock.stage("tomo", || self.reconstruct(&cameras, at.progress))?;
        let volume = Arc::new(volume);
        at.early.volume_ready(&volume);
        // Sect. 3.3: diameter, centre and each beam's path length and column density.
        let figures = self.figures(frame, &volume, &cameras, fill, clock)?;
        Ok(FrameResult { cameras, volume, figures })
    }

    fn rig(&self) -> &Rig {
        &self.ds.rig.rig
    }

    /// The cameras' warnings shown, and an error if every camera is left out.
    fn checked_cameras(
        &self,
        frame: &str,
        cameras: Vec<CameraFrame>,
        progress: &dyn Progress,
    ) -> Result<Vec<CameraFrame>> {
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

    /// The rig of the cameras in use in this frame (all of them unless the field corrections
    /// left some out), and their line integrals: tomo takes the views it is given with their
    /// geometry.
    fn used<'c>(&self, cameras: &'c [CameraFrame]) -> (Rig, Vec<ArrayView2<'c, f32>>) {
        let rig = self.rig();
        let used: Vec<usize> = (0..cameras.len()).filter(|&k| cameras[k].field.used).collect();
        let mut subset = rig.clone();
        subset.cameras = used.iter().map(|&k| rig.cameras[k].clone()).collect();
        (subset, used.iter().map(|&k| cameras[k].line_integral.view()).collect())
    }

    /// Δρ of one frame from its cameras' ρ*, and what the wedge-fill test found.
    fn reconstruct(
        &self,
        cameras: &[CameraFrame],
        progress: &dyn Progress,
    ) -> Result<(Array3<f32>, Option<tomo::FillCheck>)> {
        let (rig, views) = self.used(cameras);
        let st = &self.st;
        if rig.rig.model == RayModel::Pinhole {
            progress.begin("tomography", st.grid.nz as u64);
            let vol = self.reconstruct_pinhole(&views, &rig)?;
            progress.advance(st.grid.nz as u64);
            return Ok((vol, None));
        }
        let (sinos, dt) = tomo::sinogram::build(&views, &rig.cameras, &st.grid, &Default::default())?;
        let geom = tomo::sinogram::geometry(&rig.cameras, &st.grid, sinos.dim().2, dt)?;
        progress.begin("tomography", st.grid.nz as u64);
        let vol =
            tomo::reconstruct_batch_checked(sinos.view(), &geom, st.tomo_method, &self.opts.tomo_params)?;
        progress.advance(st.grid.nz as u64);
        Ok(vol)
    }

    /// Δρ of one frame of a `pinhole` rig (docs/dataset.md section 9) from its cameras' ρ*:
    /// every run of pixels whose ray crosses the volume (as many columns as one slice spacing
    /// spans, [`tomo::rays::column_bin`]) is one row of the ray-driven projector
    /// ([`tomo::rays`]), the rays crossing slices as they do, and SART solves the volume at
    /// once on the projector's stored matrix ([`tomo::rays::SparseRays`]).
    ///
    /// The Poisson step integrates each camera with its constant at the axis (pixel size `s`,
    /// lever `Z_MB`). Along a pinhole ray the bending happens where the plume is: at distance
    /// `l` from the pupil a pixel spans `pitch·l·(a·d)/Z_i` and the lever to the background is
    /// `L_B − l` (section 9), so `∇ρ* = −c(l)·w_ray` with `c(l) = p(l)·p_B/(L_B − l)` (n0/G
    /// aside; `p_B` the background pixel) instead of the axis' `pitch·s/K`. A first volume
    /// says where along each ray the plume lies (its |Δρ|-weighted mean `l`); each pixel's ρ*
    /// is rescaled by `c(l)/c_axis` and the volume solved again from the first.
    fn reconstruct_pinhole(&self, line_integrals: &[ArrayView2<f32>], rig: &Rig) -> Result<Array3<f32>> {
        let grid = &self.st.grid;
        let mut views = Vec::with_capacity(rig.cameras.len());
        let mut b = Vec::new();
        // Per ray: its background length L_B, a·d, and the camera's constants.
        let mut per_ray: Vec<(f64, f64, usize)> = Vec::new();
        let mut consts = Vec::with_capacity(rig.cameras.len());
        for (k, (img, cam)) in line_integrals.iter().zip(&rig.cameras).enumerate() {
            let (h, w) = img.dim();
            let pin = crate::geometry::pinhole::PinholeCamera::new(cam, w, h)
                .map_err(|(key, why)| Error::param(format!("camera {}: {key}", cam.name), why))?;
            let s_mm = cam.object_pixel_mm();
            let bin = tomo::rays::column_bin(grid, s_mm);
            let (pixels, rays) = tomo::rays::camera_rays(&pin, s_mm, grid, w, h, bin);
            for px in &pixels {
                let sum: f64 = px.u.clone().map(|u| img[[px.v, u]] as f64).sum();
                b.push(sum / px.u.len() as f64);
                let r = pin.ray(0.5 * (px.u.start + px.u.end - 1) as f64, px.v as f64);
                per_ray.push((r.background_length_mm, crate::geometry::pinhole::dot(r.direction, pin.d), k));
            }
            let c_axis_mm = cam.pixel_pitch_mm() * cam.object_pixel_mm() / cam.lever_mm();
            consts.push((pin.pitch_mm / pin.image_distance_mm, pin.background_pixel_mm(), c_axis_mm));
            views.push(rays);
        }
        let proj = tomo::rays::RayProjector::new(grid, &views)?;
        let matrix = tomo::rays::SparseRays::new(&proj)?;
        let p = &self.opts.tomo_params.sart;
        let first = tomo::rays::sart(&matrix, &b, p)?;
        let moments = proj.depth_moments(&first);
        let floor = 1e-3 * moments.iter().map(|m| m.0).fold(0.0, f64::max);
        let mut changed = false;
        for (bi, (&(m0, m1), &(lb, ad, k))) in b.iter_mut().zip(moments.iter().zip(&per_ray)) {
            if !(m0 > floor) {
                continue;
            }
            let l = m1 / m0;
            let (pitch_over_zi, pb, c_axis) = consts[k];
            if !(l > 0.0 && l < lb) {
                continue;
            }
            let c_l = pitch_over_zi * l * ad * pb / (lb - l);
            *bi *= c_l / c_axis;
            changed = true;
        }
        let x = if changed { tomo::rays::sart_from(&matrix, &b, p, Some(&first))? } else { first };
        Ok(Array3::from_shape_vec((grid.nz, grid.n, grid.n), x.iter().map(|&v| v as f32).collect())
            .expect("the projector's volume is the grid's"))
    }

    /// The plume figures of one frame's volume, with their intervals (from the cameras' ρ*,
    /// [`Self::leave_one_out`]) unless the options turn them off, and every beam's validity.
    fn figures(
        &self,
        frame: &str,
        volume: &Array3<f32>,
        cameras: &[CameraFrame],
        fill: Option<tomo::FillCheck>,
        clock: &Clock,
    ) -> Result<plume::FrameFigures> {
        let (rig, st) = (self.rig(), &self.st);
        let mut figures = clock.stage("plume", || {
            plume::frame_figures(volume.view(), &st.grid, &rig.beams, self.opts.threshold, st.rho0_kg_m3)
        })?;
        // The cameras left out of this frame by the field corrections (docs/dataset.md section 8)
        // take no part in the intervals, and flag every beam `camera_excluded`.
        let used: Vec<usize> = (0..cameras.len()).filter(|&k| cameras[k].field.used).collect();
        let excluded: Vec<String> =
            cameras.iter().filter(|c| !c.field.used).map(|c| c.field.camera.clone()).collect();
        if self.opts.intervals {
            let (subset, views) = self.used(cameras);
            let (loo, again) = clock.stage("intervals", || self.leave_one_out(volume, &views, &subset))?;
            plume::confidence::set_intervals(&mut figures, &loo, again.as_ref());
        }
        let extents: Vec<_> = used.iter().map(|&k| st.view_extents[k].clone()).collect();
        plume::confidence::set_validity(&mut figures, &st.grid, &extents, &excluded);
        figures.wedge_fill = fill;
        figures.frame = frame.to_string();
        Ok(figures)
    }

    /// The figures of the frame reconstructed without each camera in turn (the jackknife of
    /// [`plume::confidence`]): the same sinograms with one view left out, the same method; and
    /// those of `volume` projected into the same views and reconstructed again (what the
    /// reconstruction does to an answer it is given: the bias the cameras share).
    fn leave_one_out(
        &self,
        volume: &Array3<f32>,
        line_integrals: &[ArrayView2<f32>],
        rig: &Rig,
    ) -> Result<(Vec<plume::FrameFigures>, Option<plume::FrameFigures>)> {
        let st = &self.st;
        let frac = self.opts.threshold;
        // A pinhole rig's intervals are the jackknife alone: its re-projection would need the
        // ray-driven projector's two-pass depth correction too, and is not made.
        if rig.rig.model == RayModel::Pinhole {
            if line_integrals.len() < 2 {
                return Ok((Vec::new(), None));
            }
            return (0..line_integrals.len())
                .map(|k| {
                    let mut sub = rig.clone();
                    sub.cameras.remove(k);
                    let views: Vec<ArrayView2<f32>> = line_integrals
                        .iter()
                        .enumerate()
                        .filter(|&(i, _)| i != k)
                        .map(|(_, v)| v.view())
                        .collect();
                    let vol = self.reconstruct_pinhole(&views, &sub)?;
                    Ok(plume::frame_figures(vol.view(), &st.grid, &rig.beams, frac, st.rho0_kg_m3)?)
                })
                .collect::<Result<Vec<_>>>()
                .map(|loo| (loo, None));
        }
        let (sinos, dt) = tomo::sinogram::build(line_integrals, &rig.cameras, &st.grid, &Default::default())?;
        let geom = tomo::sinogram::geometry(&rig.cameras, &st.grid, sinos.dim().2, dt)?;
        let views = geom.views();
        if views < 2 {
            return Ok((Vec::new(), None));
        }
        let proj = tomo::Projector::new(&geom);
        let mut re = Array3::<f32>::zeros(sinos.dim());
        re.outer_iter_mut()
            .into_par_iter()
            .zip(volume.outer_iter().into_par_iter())
            // The projector integrates kg/m³ over mm; ρ* is in kg/m².
            .for_each(|(mut dst, x)| dst.assign(&(proj.project(x) * 1e-3)));
        let vol = tomo::reconstruct_batch(re.view(), &geom, st.tomo_method, &self.opts.tomo_params)?;
        let again = Some(plume::frame_figures(vol.view(), &st.grid, &rig.beams, frac, st.rho0_kg_m3)?);
        let loo = (0..views)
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
                let vol = tomo::reconstruct_batch(sub.view(), &g, st.tomo_method, &self.opts.tomo_params)?;
                Ok(plume::frame_figures(vol.view(), &st.grid, &rig.beams, frac, st.rho0_kg_m3)?)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok((loo, again))
    }
}

/// `f(k, camera name)` for every camera, in parallel (each stage is parallel within one image
/// too; the cameras in parallel keep both levels' cores busy).
fn each<T: Send>(names: &[&str], f: impl Fn(usize, &str) -> Result<T> + Sync) -> Result<Vec<T>> {
    names.par_iter().enumerate().map(|(k, c)| f(k, c)).collect()
}

/// `f(k, value)` for every camera's value of the stage before, in parallel.
fn each_owned<S: Send, T: Send>(values: Vec<S>, f: impl Fn(usize, S) -> Result<T> + Sync) -> Result<Vec<T>> {
    values.into_par_iter().enumerate().map(|(k, v)| f(k, v)).collect()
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
