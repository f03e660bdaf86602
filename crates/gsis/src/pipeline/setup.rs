//! What a run derives from the rig once, before any frame: each camera's reference read and
//! prepared for the displacement estimate, its alignment fitted (Sect. 2.5), the
//! reconstruction grid, the ambient state and the Poisson constants (App. A, B).

use std::path::Path;

use ndarray::{Array2, Array3, Axis};
use rayon::prelude::*;

use super::options::Refine;
use super::{band, Progress, RunOptions};
use crate::align::{self, Alignment};
use crate::error::{Error, Result};
use crate::geometry::Grid;
use crate::io::dataset::Dataset;
use crate::io::image::{read_rgb, to_canonical};
use crate::{field, flow, physics, plume, tomo};

/// What the run derives from the rig once, before any frame.
pub(super) struct Setup {
    pub(super) sizes: Vec<(usize, usize)>,
    pub(super) alignments: Vec<Option<Alignment>>,
    pub(super) grid: Grid,
    pub(super) rho0_kg_m3: f64,
    pub(super) n0: f64,
    pub(super) gladstone_dale: f64,
    pub(super) c_kg_m2: Vec<f64>,
    pub(super) flow_method: flow::Method,
    pub(super) tomo_method: tomo::Method,
    /// Parameters of the `w_ray` refinement (for references prepared per frame, see
    /// [`super::camera::brightness`]).
    pub(super) refinement: flow::RefineParams,
    /// Per camera, the raw columns to refine (`None`: all), see [`band`].
    pub(super) refine_bands: Vec<Option<(usize, usize)>>,
    /// Per camera, the reference prepared for the refinement of `w_ray` (over its band), once
    /// for every frame; `None` when the run does not refine.
    pub(super) refine_refs: Vec<Option<flow::refine::RefineReference>>,
    /// Per camera, the reference prepared for the displacement estimator (pyramid and
    /// polynomial expansion of the reference), once for every frame.
    pub(super) flow_refs: Vec<flow::Reference>,
    /// Per camera, the reference's share of the field corrections ([`crate::field`]).
    pub(super) field_refs: Vec<field::FieldReference>,
    pub(super) field_params: field::FieldParams,
    /// Per camera, what its aligned image covers (for the beams' `outside_view`).
    pub(super) view_extents: Vec<plume::confidence::ViewExtent>,
}

/// One camera's share of the set-up: its reference, alignment and prepared flow reference.
type CameraSetup = (Array2<f32>, Option<Alignment>, flow::Reference);

pub(super) fn setup(ds: &Dataset, opts: &RunOptions, progress: &dyn Progress) -> Result<Setup> {
    let rig = &ds.rig.rig;
    let flow_method = opts.flow.clone();
    // Two views cannot fix a general cross-section; the roadside rig assumes a round plume.
    let tomo_method = match opts.tomo {
        Some(m) => m,
        None if rig.cameras.len() <= 2 => tomo::Method::Abel,
        None => tomo::Method::default(),
    };
    // Rays that cross slices (docs/dataset.md section 9) are reconstructed as one volume, by
    // SART over the ray-driven projector: the slice methods do not apply.
    let tomo_method = if rig.rig.model == crate::geometry::RayModel::Pinhole {
        if opts.tomo.is_some_and(|m| m != tomo::Method::Sart) {
            progress.warn(&format!(
                "model = \"pinhole\": the volume is reconstructed by sart over the cameras' rays; method {} applies to the parallel model only",
                tomo_method
            ));
        }
        tomo::Method::Sart
    } else {
        tomo_method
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
                .map_err(|e| Error::within(ds.cameras[k].references[0].display(), e))?;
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
        .map(|(k, cam)| match opts.refine {
            Refine::Band => band::refine_columns(cam, &grid, sizes[k], alignments[k].as_ref()),
            Refine::Full | Refine::None => None,
        })
        .collect::<Vec<_>>();
    let refine_refs = (0..rig.cameras.len())
        .into_par_iter()
        .map(|k| {
            if opts.refine == Refine::None {
                return Ok(None);
            }
            let reference = match refine_bands[k] {
                Some((a, b)) => references[k].slice(ndarray::s![.., a..b]),
                None => references[k].view(),
            };
            flow::refine::RefineReference::new(reference, &opts.refinement)
                .map(Some)
                .map_err(|e| Error::within(ds.cameras[k].references[0].display(), e))
        })
        .collect::<Result<Vec<_>>>()?;
    let field_params = opts.field.clone();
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
        refinement: opts.refinement.clone(),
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
        .map_err(|e| Error::within(path.display(), e))?;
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
