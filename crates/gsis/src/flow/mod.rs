//! Dense displacement between a reference and a flow image (paper Sect. 2.3; docs/dataset.md
//! section 2): the measured `w` on the reference grid by Farnebäck optical flow or multi-pass
//! correlation (DIC), and the ray displacement `w_ray` with `w(q) = w_ray(q + w(q))`.
// Index loops over small fixed arrays (coefficients, taps) read as the equations do.
#![allow(clippy::needless_range_loop)]

#[cfg(test)]
use crate::simulate::flow_cases as cases;
pub mod dic;
pub mod farneback;
pub mod filters;
pub mod poly;
mod ray;
pub mod refine;

use std::str::FromStr;

use ndarray::{Array3, ArrayView2};

pub use dic::DicParams;
pub use farneback::{FarnebackParams, Interp};
use filters::Plane;
pub use ray::ray_from_measured;
pub use refine::RefineParams;

crate::error::stage_error!("optical-flow", wraps {
    /// The refinement's Poisson solve (the shared spectral solver) failed.
    Poisson(crate::poisson::Error),
});

/// The estimator and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Method {
    /// Farnebäck polynomial-expansion optical flow.
    Farneback(FarnebackParams),
    /// Multi-pass FFT cross-correlation with window deformation.
    Dic(DicParams),
}

impl Default for Method {
    /// The most accurate method on the displacement benchmark (`BENCHMARKS.md`): Farnebäck with BOS parameters.
    fn default() -> Self {
        Method::Farneback(FarnebackParams::default())
    }
}

impl FromStr for Method {
    type Err = Error;
    /// `"farneback"` or `"dic"`, each with its default parameters.
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "farneback" => Ok(Method::Farneback(FarnebackParams::default())),
            "dic" => Ok(Method::Dic(DicParams::default())),
            other => Err(Error::param("method", format!("`{other}` is not one of farneback, dic"))),
        }
    }
}

impl Method {
    /// The method's name as `FromStr` reads it.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Farneback(_) => "farneback",
            Method::Dic(_) => "dic",
        }
    }
}

/// The measured displacement `w` (docs/dataset.md section 2), shape `(H, W, 2)`, `[.., 0] = w_u`,
/// `[.., 1] = w_v`, pixels: the content at `q` of `reference` is at `q + w(q)` in `flow`.
/// Errors: images of different sizes or under 16 px a side (`Shape`), a flat or non-finite
/// image (`Param`), invalid parameters (`Param`). For many flow images against one reference
/// (every frame of a camera), prepare the reference once with [`Reference::new`].
pub fn displacement(
    reference: ArrayView2<f32>,
    flow: ArrayView2<f32>,
    method: &Method,
) -> Result<Array3<f32>> {
    if reference.dim() != flow.dim() {
        return Err(flow_shape_error(reference.shape(), flow.shape()));
    }
    // On one worker of the pool throughout (see `Reference::displacement`).
    rayon::scope(|_| Reference::new(reference, method)?.displacement(flow))
}

/// A reference image prepared once for [`Reference::displacement`] against any number of flow
/// images: its normalisation and, for Farnebäck, its pyramid and polynomial expansion on every
/// level (the reference's whole share of the work), so a frame costs only its own side.
/// The pipeline keeps one per camera. Results are identical to [`displacement`]'s.
#[derive(Debug, Clone)]
pub struct Reference {
    method: Method,
    image: Plane,
    mean: f32,
    inv_sd: f32,
    pyramid: Option<farneback::ReferencePyramid>,
}

impl Reference {
    /// Checks `reference` (at least 16×16, finite, not flat) and the method's parameters, and
    /// prepares the reference side.
    pub fn new(reference: ArrayView2<f32>, method: &Method) -> Result<Self> {
        let (h, w) = reference.dim();
        check_reference_size(h, w)?;
        let (mean, sd) = image_stats(reference, "reference image")?;
        // Both images get the reference's offset and scale: separate scales would read a
        // contrast change as a displacement.
        let (mean, inv_sd) = (mean as f32, (1.0 / sd) as f32);
        let image = normalised(reference, mean, inv_sd);
        let pyramid = match method {
            Method::Farneback(p) => Some(farneback::ReferencePyramid::new(&image, p)?),
            Method::Dic(_) => None,
        };
        Ok(Reference { method: method.clone(), image, mean, inv_sd, pyramid })
    }

    /// The method the reference was prepared for.
    pub fn method(&self) -> &Method {
        &self.method
    }

    /// `w` from this reference to `flow` (see [`displacement`]). Errors: a flow image of
    /// another size (`Shape`), flat or non-finite (`Param`).
    pub fn displacement(&self, flow: ArrayView2<f32>) -> Result<Array3<f32>> {
        Ok(self.displacement_and_plane(flow)?.0)
    }

    /// [`Self::displacement`] and the checked, normalised flow image it was measured on, for a
    /// [`refine::RefineReference`] of the same reference to take over
    /// ([`refine::RefineReference::refine_ray_normalised`]) instead of checking and
    /// normalising the image again.
    pub(crate) fn displacement_and_plane(
        &self,
        flow: ArrayView2<f32>,
    ) -> Result<(Array3<f32>, NormalisedFlow)> {
        // The whole estimate on one worker of the pool: called from outside it (the command
        // line, a benchmark), each of its many short parallel loops would otherwise hand the
        // work over to the pool and put the caller to sleep, a pair of context switches apiece.
        rayon::scope(|_| self.displacement_in_pool(flow))
    }

    fn displacement_in_pool(&self, flow: ArrayView2<f32>) -> Result<(Array3<f32>, NormalisedFlow)> {
        let (h, w) = (self.image.h, self.image.w);
        if flow.dim() != (h, w) {
            return Err(flow_shape_error(&[h, w], flow.shape()));
        }
        image_stats(flow, "flow image")?;
        let b = normalised(flow, self.mean, self.inv_sd);
        let f = match (&self.method, &self.pyramid) {
            (Method::Farneback(_), Some(pyr)) => farneback::farneback_from(pyr, &b, None)?,
            (Method::Dic(p), _) => dic::dic(&self.image, &b, p)?.flow,
            (Method::Farneback(_), None) => unreachable!("a Farnebäck reference has its pyramid"),
        };
        Ok((to_array(&f), NormalisedFlow { plane: b, mean: self.mean, inv_sd: self.inv_sd }))
    }
}

/// A flow image checked (finite, not flat) and normalised with a reference's offset and scale
/// (`(I − mean)·inv_sd`), as `Reference::displacement_and_plane` leaves it.
#[derive(Debug, Clone)]
pub struct NormalisedFlow {
    plane: Plane,
    mean: f32,
    inv_sd: f32,
}

/// The estimators need a reference of at least 16×16 pixels.
fn check_reference_size(h: usize, w: usize) -> Result<()> {
    if h < 16 || w < 16 {
        return Err(Error::Shape {
            what: "reference image (at least 16×16 pixels)".into(),
            expected: vec![16, 16],
            found: vec![h, w],
        });
    }
    Ok(())
}

fn flow_shape_error(reference: &[usize], flow: &[usize]) -> Error {
    Error::Shape {
        what: "flow image (must match the reference image)".into(),
        expected: reference.to_vec(),
        found: flow.to_vec(),
    }
}

/// Mean and standard deviation of an image; errors on non-finite pixels and flat images.
fn image_stats(img: ArrayView2<f32>, name: &str) -> Result<(f64, f64)> {
    let n = img.len() as f64;
    let mut sum = 0.0f64;
    for &x in img.iter() {
        if !x.is_finite() {
            return Err(Error::param(name, "holds a non-finite pixel value"));
        }
        sum += x as f64;
    }
    let mean = sum / n;
    let sd = (img.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
    // A flat picture has no texture to follow.
    if !(sd >= 1e-3) {
        return Err(Error::param(name, "image is flat (no texture to measure a displacement on)"));
    }
    Ok((mean, sd))
}

/// `(img − mean)·inv_sd` as a plane.
fn normalised(img: ArrayView2<f32>, mean: f32, inv_sd: f32) -> Plane {
    let (h, w) = img.dim();
    Plane { w, h, data: img.iter().map(|&x| (x - mean) * inv_sd).collect() }
}

/// The ray displacement `w_ray` (docs/dataset.md section 2: `I_flow(p) = I_ref(p − w_ray(p))`),
/// same layout as [`displacement`]: the measured `w` carried to the flow-image grid by
/// solving `w_ray(p) = w(p − w_ray(p))` by fixed-point iteration.
pub fn ray_displacement(
    reference: ArrayView2<f32>,
    flow: ArrayView2<f32>,
    method: &Method,
) -> Result<Array3<f32>> {
    let w = displacement(reference, flow, method)?;
    Ok(ray_from_measured(&w))
}

/// `w_ray` refined at pixel scale on the image equation `I_flow(p) = I_ref(p − w_ray(p))`
/// from a first estimate `w_ray_init` `(H, W, 2)` (e.g. [`ray_from_measured`] of a windowed
/// flow): see [`refine`]. The result is curl-free (`w_ray = −∇φ`, central differences). For
/// many flow images against one reference, prepare it once with
/// [`refine::RefineReference::new`].
pub fn refine_ray(
    reference: ArrayView2<f32>,
    flow: ArrayView2<f32>,
    w_ray_init: ndarray::ArrayView3<f32>,
    params: &RefineParams,
) -> Result<Array3<f32>> {
    if reference.dim() != flow.dim() {
        return Err(flow_shape_error(reference.shape(), flow.shape()));
    }
    refine::RefineReference::new(reference, params)?.refine_ray(flow, w_ray_init)
}

/// Checks the pair and returns both images as planes scaled to zero mean and unit variance
/// (the estimators' regularisation is then independent of bit depth and exposure).
#[cfg(test)]
fn prepare(reference: ArrayView2<f32>, flow: ArrayView2<f32>) -> Result<(Plane, Plane)> {
    if reference.dim() != flow.dim() {
        return Err(flow_shape_error(reference.shape(), flow.shape()));
    }
    let (h, w) = reference.dim();
    check_reference_size(h, w)?;
    let (mean, sd) = image_stats(reference, "reference image")?;
    image_stats(flow, "flow image")?;
    let (m, inv) = (mean as f32, (1.0 / sd) as f32);
    Ok((normalised(reference, m, inv), normalised(flow, m, inv)))
}

/// Two flow planes as the `(H, W, 2)` array of the contract.
fn to_array(f: &farneback::FlowPlanes) -> Array3<f32> {
    let (w, h) = (f.u.w, f.u.h);
    let mut out = Array3::<f32>::zeros((h, w, 2));
    for (i, px) in out.as_slice_mut().expect("contiguous").chunks_mut(2).enumerate() {
        px[0] = f.u.data[i];
        px[1] = f.v.data[i];
    }
    out
}

#[cfg(test)]
mod tests;
