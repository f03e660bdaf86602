//! One camera's share of a frame, stage by stage (Sect. 2.3–2.5): each function takes the
//! previous stage's value for camera `k` and returns the next one, so that
//! [`super::Run::process_frame`] can run every camera through one stage before the next.

use std::ops::Range;

use ndarray::{s, Array2, Array3};

use super::setup::Setup;
use super::{band, CameraFrame};
use crate::error::{Error, Result};
use crate::field::motion::Motion;
use crate::{align, field, flow, poisson};

/// The frame brought to the reference's brightness (field::photometry), before the estimate
/// can read a gain change as a displacement, and the optics blur of reference and frame
/// matched (field::blur), before either estimator compares their textures.
pub(super) struct Light {
    /// `None`: the field corrections are off and the frame is used as read.
    photo: Option<field::photometry::Photometry>,
    /// `None`: the frame's brightness already matches and the image is used as read.
    normalised: Option<Array2<f32>>,
    /// Relative blur, σ px (> 0: the frame is the blurrier).
    blur_px: f64,
    /// The frame blurred to the reference's blur (a reference blurrier than the frame).
    blurred_frame: Option<Array2<f32>>,
    /// A frame blurrier than its reference: the reference blurred to match, and the
    /// estimators' references prepared from it for this frame.
    blurred_reference: Option<BlurredReference>,
}

struct BlurredReference {
    image: Array2<f32>,
    flow: flow::Reference,
    refine: Option<flow::refine::RefineReference>,
}

impl Light {
    /// The frame as read, for a run without the field corrections.
    pub(super) fn as_taken() -> Light {
        Light { photo: None, normalised: None, blur_px: 0.0, blurred_frame: None, blurred_reference: None }
    }

    /// The image the later stages read: blurred to match, normalised, or `raw` as read.
    pub(super) fn image<'a>(&'a self, raw: &'a Array2<f32>) -> &'a Array2<f32> {
        self.blurred_frame.as_ref().or(self.normalised.as_ref()).unwrap_or(raw)
    }

    fn flow_ref<'a>(&'a self, st: &'a Setup, k: usize) -> &'a flow::Reference {
        self.blurred_reference.as_ref().map(|b| &b.flow).unwrap_or(&st.flow_refs[k])
    }

    fn refine_ref<'a>(&'a self, st: &'a Setup, k: usize) -> Option<&'a flow::refine::RefineReference> {
        match &self.blurred_reference {
            Some(b) => b.refine.as_ref(),
            None => st.refine_refs[k].as_ref(),
        }
    }

    /// The reference as the estimators compare it with this frame.
    fn reference<'a>(&'a self, st: &'a Setup, k: usize) -> &'a Array2<f32> {
        self.blurred_reference.as_ref().map(|b| &b.image).unwrap_or(&st.field_refs[k].image)
    }
}

/// The windowed estimate of the measured displacement and the normalised flow image it read.
pub(super) struct Measured {
    w: Array3<f32>,
    plane: flow::NormalisedFlow,
}

/// `w` after the field corrections: what no longer matches masked, the camera's own motion
/// removed (docs/dataset.md section 8).
pub(super) struct Corrected {
    w: Array3<f32>,
    plane: flow::NormalisedFlow,
    corr: field::Correction,
}

/// The ray displacement `w_ray` (the deflection at the camera, Sect. 2.3) and the grid it is on.
pub(super) enum Ray {
    /// The camera is left out of the frame: no `w_ray`, its ρ* is unknown.
    LeftOut,
    /// On the reference's grid (the camera did not move, or the run does not refine).
    Reference(Array3<f32>),
    /// On the frame's own grid: the camera moved by `motion` and the refinement read the frame
    /// as taken; `valid` is the mask carried to that grid.
    FrameGrid { w_ray: Array3<f32>, motion: Motion, valid: Option<Array2<bool>> },
}

/// `w` and `w_ray` in the aligned frame (Sect. 2.5), with what the Poisson solve needs.
pub(super) struct Aligned {
    w_meas: Array3<f32>,
    ray: Ray,
    /// Usable pixels on `ray`'s grid; `None` when all are.
    valid: Option<Array2<bool>>,
    corr: field::Correction,
}

pub(super) fn brightness(st: &Setup, k: usize, img: &Array2<f32>) -> Result<Light> {
    let p = &st.field_params;
    let (photo, normalised) = field::normalise_brightness(&st.field_refs[k], img.view(), p);
    let frame = normalised.as_ref().unwrap_or(img);
    let blur_px =
        field::blur::relative_blur_px(&st.field_refs[k], frame.view(), &photo.inlier, p.blur_tolerance);
    let blurred_frame =
        (blur_px <= -p.min_blur_px).then(|| field::blur::gaussian_blur(frame.view(), -blur_px));
    let mut light = Light { photo: Some(photo), normalised, blur_px, blurred_frame, blurred_reference: None };
    if blur_px >= p.min_blur_px {
        let image = field::blur::gaussian_blur(st.field_refs[k].image.view(), blur_px);
        let flow = flow::Reference::new(image.view(), &st.flow_method)?;
        let refine = match (&st.refine_refs[k], st.refine_bands[k]) {
            (None, _) => None,
            (Some(_), band) => {
                let part = match band {
                    Some((a, b)) => image.slice(s![.., a..b]),
                    None => image.view(),
                };
                Some(flow::refine::RefineReference::new(part, &st.refinement)?)
            }
        };
        light.blurred_reference = Some(BlurredReference { image, flow, refine });
    }
    Ok(light)
}

pub(super) fn displacement(
    st: &Setup,
    k: usize,
    cam: &str,
    frame: &str,
    img: &Array2<f32>,
    light: &Light,
) -> Result<Measured> {
    let (w, plane) = light
        .flow_ref(st, k)
        .displacement_and_plane(img.view())
        .map_err(|e| Error::within(format!("flow ({cam}, {frame})"), e))?;
    Ok(Measured { w, plane })
}

pub(super) fn field_corrections(
    st: &Setup,
    k: usize,
    cam: &str,
    frame: &str,
    img: &Array2<f32>,
    light: &Light,
    measured: Measured,
) -> Corrected {
    let Measured { mut w, plane } = measured;
    let Some(photo) = &light.photo else {
        return Corrected { w, plane, corr: uncorrected(cam) };
    };
    let mut corr = field::correct(&st.field_refs, k, cam, frame, img.view(), photo, &mut w, &st.field_params);
    corr.report.blur_px = light.blur_px;
    Corrected { w, plane, corr }
}

/// A camera's correction where the field corrections are off: nothing masked, no motion
/// removed, the camera used; gain, blur and residual are not measured (NaN, `null` in
/// summary.json, as for a run from displacement fields).
fn uncorrected(cam: &str) -> field::Correction {
    field::Correction {
        applied: None,
        valid: None,
        report: field::CameraField {
            camera: cam.into(),
            motion_px: [0.0, 0.0],
            roll_deg: 0.0,
            gain: f64::NAN,
            blur_px: f64::NAN,
            masked_fraction: 0.0,
            background_residual_px: f64::NAN,
            used: true,
        },
        refusal: None,
    }
}

/// The frame the refinement reads over columns `cols` where part of it is masked: the reference
/// there, so the masked part pulls the fit toward no displacement instead of toward an
/// occluder's edges; `None` when nothing is masked.
fn masked_frame(
    reference: &Array2<f32>,
    img: &Array2<f32>,
    valid: Option<&Array2<bool>>,
    cols: Range<usize>,
) -> Option<Array2<f32>> {
    let valid = valid?;
    let mut part = img.slice(s![.., cols.clone()]).to_owned();
    for ((v, j), x) in part.indexed_iter_mut() {
        if !valid[[v, cols.start + j]] {
            *x = reference[[v, cols.start + j]];
        }
    }
    Some(part)
}

/// `w_ray`: the windowed flow carried to the flow image's grid, then refined at pixel scale on
/// the image equation itself (flow::refine). Windowed estimators mis-integrate the
/// near-caustic spike of `w_ray` at a sharp edge (a pipe's shear layer) by a texture-dependent
/// few per cent of ρ*; the refinement resolves it (BENCHMARKS.md, line integral).
pub(super) fn ray_displacement(
    st: &Setup,
    k: usize,
    cam: &str,
    frame: &str,
    img: &Array2<f32>,
    light: &Light,
    c: &Corrected,
) -> Result<Ray> {
    if c.corr.refusal.is_some() && !c.corr.report.used {
        return Ok(Ray::LeftOut);
    }
    let failed = |e: flow::Error| Error::within(format!("flow ({cam}, {frame}, refinement)"), e);
    let Some(prepared) = light.refine_ref(st, k) else {
        return Ok(Ray::Reference(flow::ray_from_measured(&c.w)));
    };
    let reference = light.reference(st, k);
    if let Some(m) = c.corr.applied {
        return moved_ray_displacement(st, k, img, reference, c, m, prepared).map_err(failed);
    }
    let mut init = flow::ray_from_measured(&c.w);
    let valid = c.corr.valid.as_ref();
    field::mask::zero_where_masked(&mut init, valid, st.field_params.init_margin_px);
    let w_ray = match st.refine_bands[k] {
        Some((a, b)) => {
            let corrected = masked_frame(reference, img, valid, a..b);
            let part_img = match &corrected {
                Some(p) => p.view(),
                None => img.slice(s![.., a..b]),
            };
            let part = match valid {
                Some(v) => prepared.refine_ray_masked(
                    part_img,
                    init.slice(s![.., a..b, ..]),
                    None,
                    &v.slice(s![.., a..b]).to_owned(),
                ),
                None => prepared.refine_ray(part_img, init.slice(s![.., a..b, ..])),
            }
            .map_err(failed)?;
            let mut full = init;
            band::paste(&mut full, part.view(), a);
            full
        }
        // The whole image: the refinement's reference is the flow reference's, so the flow
        // image checked and normalised for the windowed estimate is taken over.
        None => match masked_frame(reference, img, valid, 0..img.ncols()) {
            Some(p) => prepared
                .refine_ray_masked(p.view(), init.view(), None, valid.expect("a masked frame has a mask"))
                .map_err(failed)?,
            None => prepared.refine_ray_normalised(&c.plane, init.view()).map_err(failed)?,
        },
    };
    Ok(Ray::Reference(w_ray))
}

/// [`ray_displacement`] for a camera that moved (`m` fitted and removed from `w` by
/// [`field::correct`]): the refinement reads the frame as taken and samples the reference at
/// the motion-free positions (`refine_ray_offset`), so neither image is resampled; `w_ray` is
/// on the frame's grid.
fn moved_ray_displacement(
    st: &Setup,
    k: usize,
    img: &Array2<f32>,
    reference: &Array2<f32>,
    c: &Corrected,
    m: Motion,
    prepared: &flow::refine::RefineReference,
) -> flow::Result<Ray> {
    let valid = c.corr.valid.as_ref().map(|v| field::motion::mask_to_frame_grid(v, &m));
    let mut init = field::motion::to_frame_grid(flow::ray_from_measured(&c.w).view(), &m);
    field::mask::zero_where_masked(&mut init, valid.as_ref(), st.field_params.init_margin_px);
    let mut img_f = img.clone();
    if let Some(valid) = &valid {
        // The masked part shows the reference as the moved camera would see it,
        // I_ref(T⁻¹(p)), so that the image equation holds there at w_ray = 0.
        let reference = field::motion::from_frame_grid(reference.view(), |p| m.inverse_map(p), 1.0);
        for ((v, u), x) in img_f.indexed_iter_mut() {
            if !valid[[v, u]] {
                *x = reference[[v, u]];
            }
        }
    }
    let w_ray = match st.refine_bands[k] {
        Some((a, b)) => {
            let part = match &valid {
                Some(v) => prepared.refine_ray_masked(
                    img_f.slice(s![.., a..b]),
                    init.slice(s![.., a..b, ..]),
                    Some(m.offset_coeffs(a)),
                    &v.slice(s![.., a..b]).to_owned(),
                ),
                None => prepared.refine_ray_offset(
                    img_f.slice(s![.., a..b]),
                    init.slice(s![.., a..b, ..]),
                    m.offset_coeffs(a),
                ),
            }?;
            let mut full = init;
            band::paste(&mut full, part.view(), a);
            full
        }
        None => match &valid {
            Some(v) => prepared.refine_ray_masked(img_f.view(), init.view(), Some(m.offset_coeffs(0)), v)?,
            None => prepared.refine_ray_offset(img_f.view(), init.view(), m.offset_coeffs(0))?,
        },
    };
    Ok(Ray::FrameGrid { w_ray, motion: m, valid })
}

/// `w` and `w_ray` carried into the aligned frame (Sect. 2.5). A `w_ray` on a moved camera's
/// frame grid stays there: its ρ* is solved on that grid and read back in [`line_integral`].
pub(super) fn alignment(st: &Setup, k: usize, c: Corrected, ray: Ray) -> Result<Aligned> {
    let Corrected { w, corr, .. } = c;
    let al = st.alignments[k].as_ref();
    let (w_meas, ray) = match (ray, al) {
        (Ray::Reference(w_ray), Some(al)) => {
            let mut both = align::apply_to_displacements(&[w.view(), w_ray.view()], al)?;
            let w_ray = both.pop().expect("two fields");
            (both.pop().expect("two fields"), Ray::Reference(w_ray))
        }
        (ray, Some(al)) => (align::apply_to_displacement(w.view(), al)?, ray),
        (ray, None) => (w, ray),
    };
    // Masked pixels are unknowns of the solve, filled harmonically from their surroundings.
    let valid = match (&ray, al) {
        (Ray::FrameGrid { valid, .. }, _) => valid.clone(),
        (_, Some(al)) => corr.valid.as_ref().map(|v| field::mask::aligned_mask(v, al)),
        (_, None) => corr.valid.clone(),
    };
    Ok(Aligned { w_meas, ray, valid, corr })
}

/// ρ* from `w_ray` by the Poisson equation (Sect. 2.4, App. B), in the aligned frame.
pub(super) fn line_integral(
    st: &Setup,
    k: usize,
    cam: &str,
    frame: &str,
    binning: usize,
    a: Aligned,
) -> Result<CameraFrame> {
    let Aligned { w_meas, ray, valid, corr } = a;
    let failed = |e: poisson::Error| Error::within(format!("poisson ({cam}, {frame})"), e);
    let params = poisson::PoissonParams { binning, valid, ..Default::default() };
    let line_integral = match ray {
        Ray::LeftOut => Array2::from_elem((w_meas.dim().0, w_meas.dim().1), f32::NAN),
        Ray::Reference(w_ray) => {
            poisson::line_integral(w_ray.view(), st.c_kg_m2[k], &params).map_err(failed)?
        }
        Ray::FrameGrid { w_ray, motion: m, .. } => {
            let rho_f = poisson::line_integral(w_ray.view(), st.c_kg_m2[k], &params).map_err(failed)?;
            // Aligned q → raw reference x → frame p = T(x); ρ* scales by the alignment's
            // scale² (its gradient carries w_al = scale·R·w_raw, section 5).
            match &st.alignments[k] {
                Some(al) => field::motion::from_frame_grid(
                    rho_f.view(),
                    |q| m.map(al.aligned_to_raw(q)),
                    al.scale * al.scale,
                ),
                None => field::motion::from_frame_grid(rho_f.view(), |q| m.map(q), 1.0),
            }
        }
    };
    Ok(CameraFrame { displacement: w_meas, line_integral, field: corr.report, refusal: corr.refusal })
}
