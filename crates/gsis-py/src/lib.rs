//! `gsis._gsis`: the Python extension over the gsis library. NumPy arrays in and out (float32
//! or float64 in, float32 out as the library computes), library errors as `gsis.GsisError`
//! with the command line's messages, the GIL released while the library computes.
//!
//! The Python-facing docstrings (with units) live in `python/gsis/__init__.py` and the stubs;
//! the functions here are the private `_gsis.*` it wraps.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ndarray::{ArrayD, ArrayView2, ArrayView3, ArrayViewD, Ix2, Ix3};
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

mod sim;

pyo3::create_exception!(
    _gsis,
    GsisError,
    PyValueError,
    "An error of the gsis library: bad input, file or parameter."
);
pyo3::create_exception!(
    _gsis,
    GsisWarning,
    pyo3::exceptions::PyUserWarning,
    "Something gsis reports that does not stop the work."
);

/// The library's error as a Python exception carrying the command line's message.
fn err(e: impl Into<gsis::Error>) -> PyErr {
    let e = e.into();
    match &e {
        gsis::Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        gsis::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => GsisError::new_err(e.to_string()),
    }
}

/// An anyhow chain printed as the command line prints it (`{e:#}`).
fn err_any(e: anyhow::Error) -> PyErr {
    match e.downcast_ref::<gsis::Error>() {
        Some(gsis::Error::Io { error, .. }) if error.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(format!("{e:#}"))
        }
        _ => GsisError::new_err(format!("{e:#}")),
    }
}

fn bad(msg: impl Into<String>) -> PyErr {
    GsisError::new_err(msg.into())
}

/// A float array from Python: a view of float32 input (any strides: no copy), float64
/// converted once to float32 (the library's type).
enum Floats<'py> {
    View(PyReadonlyArrayDyn<'py, f32>),
    Owned(ArrayD<f32>),
}

impl Floats<'_> {
    fn view(&self) -> ArrayViewD<'_, f32> {
        match self {
            Floats::View(r) => r.as_array(),
            Floats::Owned(a) => a.view(),
        }
    }
}

fn floats<'py>(obj: &Bound<'py, PyAny>, name: &str) -> PyResult<Floats<'py>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f32>>() {
        return Ok(Floats::View(
            a.try_readonly().map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?,
        ));
    }
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        let r = a.try_readonly().map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
        return Ok(Floats::Owned(r.as_array().mapv(|x| x as f32)));
    }
    let what = match obj.getattr("dtype") {
        Ok(d) => format!("an array of dtype {}", d.str().map(|s| s.to_string()).unwrap_or_default()),
        Err(_) => format!("a {}", obj.get_type().name().map(|s| s.to_string()).unwrap_or_default()),
    };
    Err(PyTypeError::new_err(format!(
        "{name}: expected a numpy.ndarray of float32 or float64, got {what} (convert with np.asarray(x, dtype=np.float32))"
    )))
}

fn dims2<'a>(a: &'a ArrayViewD<'a, f32>, name: &str, what: &str) -> PyResult<ArrayView2<'a, f32>> {
    a.view()
        .into_dimensionality::<Ix2>()
        .map_err(|_| bad(format!("{name}: expected a 2-D array {what}, found shape {:?}", a.shape())))
}

fn dims3_field<'a>(a: &'a ArrayViewD<'a, f32>, name: &str) -> PyResult<ArrayView3<'a, f32>> {
    let v = a.view().into_dimensionality::<Ix3>().ok().filter(|v| v.dim().2 == 2);
    v.ok_or_else(|| {
        bad(format!("{name}: expected shape (H, W, 2) (w_u, w_v in pixels), found {:?}", a.shape()))
    })
}

#[allow(clippy::too_many_arguments)]
fn farneback_method(
    method: &str,
    pyr_scale: Option<f64>,
    levels: Option<usize>,
    winsize: Option<usize>,
    iterations: Option<usize>,
    poly_n: Option<usize>,
    poly_sigma: Option<f64>,
    box_window: bool,
    opencv: bool,
) -> PyResult<gsis::flow::Method> {
    use gsis::flow::{FarnebackParams, Method};
    let mut m: Method = method.parse().map_err(err)?;
    if let Method::Farneback(p) = &mut m {
        if opencv {
            *p = FarnebackParams { warp: false, flow_smooth_px: 0.0, ..p.clone() };
        }
        p.pyr_scale = pyr_scale.unwrap_or(p.pyr_scale);
        p.levels = levels.unwrap_or(p.levels);
        p.winsize = winsize.unwrap_or(p.winsize);
        p.iterations = iterations.unwrap_or(p.iterations);
        p.poly_n = poly_n.unwrap_or(p.poly_n);
        p.poly_sigma = poly_sigma.unwrap_or(p.poly_sigma);
        if box_window {
            p.gaussian_window = false;
        }
        p.validate().map_err(err)?;
    } else if opencv
        || box_window
        || [levels, winsize, iterations, poly_n].iter().any(Option::is_some)
        || pyr_scale.is_some()
        || poly_sigma.is_some()
    {
        return Err(bad("the Farneback options apply to method=\"farneback\" only"));
    }
    Ok(m)
}

fn check_pair(r: &ArrayView2<f32>, f: &ArrayView2<f32>) -> PyResult<()> {
    if r.dim() != f.dim() {
        return Err(bad(format!(
            "image is {}×{} pixels but reference is {}×{}: the pair must have one size",
            f.ncols(),
            f.nrows(),
            r.ncols(),
            r.nrows()
        )));
    }
    Ok(())
}

/// The measured displacement w (H, W, 2) of one pair, as `gsis flow --out`.
#[pyfunction]
#[pyo3(signature = (reference, image, method="farneback", *, pyr_scale=None, levels=None, winsize=None, iterations=None, poly_n=None, poly_sigma=None, box_window=false, opencv=false))]
#[allow(clippy::too_many_arguments)]
fn flow<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    image: &Bound<'py, PyAny>,
    method: &str,
    pyr_scale: Option<f64>,
    levels: Option<usize>,
    winsize: Option<usize>,
    iterations: Option<usize>,
    poly_n: Option<usize>,
    poly_sigma: Option<f64>,
    box_window: bool,
    opencv: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let m = farneback_method(
        method, pyr_scale, levels, winsize, iterations, poly_n, poly_sigma, box_window, opencv,
    )?;
    let (r, f) = (floats(reference, "reference")?, floats(image, "image")?);
    let (rv, fv) = (r.view(), f.view());
    let (rv, fv) =
        (dims2(&rv, "reference", "(H, W) of luminance")?, dims2(&fv, "image", "(H, W) of luminance")?);
    check_pair(&rv, &fv)?;
    let w = py.detach(|| gsis::flow::displacement(rv, fv, &m)).map_err(err)?;
    Ok(w.into_dyn().into_pyarray(py))
}

/// The ray displacement w_ray (H, W, 2) that `gsis run` integrates, as `gsis flow --ray-out`.
#[pyfunction]
#[pyo3(signature = (reference, image, method="farneback", *, refine=true, pyr_scale=None, levels=None, winsize=None, iterations=None, poly_n=None, poly_sigma=None, box_window=false, opencv=false))]
#[allow(clippy::too_many_arguments)]
fn ray_displacement<'py>(
    py: Python<'py>,
    reference: &Bound<'py, PyAny>,
    image: &Bound<'py, PyAny>,
    method: &str,
    refine: bool,
    pyr_scale: Option<f64>,
    levels: Option<usize>,
    winsize: Option<usize>,
    iterations: Option<usize>,
    poly_n: Option<usize>,
    poly_sigma: Option<f64>,
    box_window: bool,
    opencv: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let m = farneback_method(
        method, pyr_scale, levels, winsize, iterations, poly_n, poly_sigma, box_window, opencv,
    )?;
    let (r, f) = (floats(reference, "reference")?, floats(image, "image")?);
    let (rv, fv) = (r.view(), f.view());
    let (rv, fv) =
        (dims2(&rv, "reference", "(H, W) of luminance")?, dims2(&fv, "image", "(H, W) of luminance")?);
    check_pair(&rv, &fv)?;
    let w_ray = py
        .detach(|| -> gsis::flow::Result<_> {
            let w = gsis::flow::displacement(rv, fv, &m)?;
            let inverted = gsis::flow::ray_from_measured(&w);
            if refine {
                gsis::flow::refine_ray(rv, fv, inverted.view(), &Default::default())
            } else {
                Ok(inverted)
            }
        })
        .map_err(err)?;
    Ok(w_ray.into_dyn().into_pyarray(py))
}

fn poisson_params(
    boundary: &str,
    binning: usize,
    zero_level: &str,
) -> PyResult<gsis::poisson::PoissonParams> {
    use gsis::poisson::{BoundaryMode, PoissonParams, ZeroLevel};
    let boundary = match boundary {
        "auto" => BoundaryMode::Auto,
        "measured_flux" => BoundaryMode::MeasuredFlux,
        "dirichlet_rows" => BoundaryMode::DirichletRowsMeasuredColumns,
        "paper" => BoundaryMode::Paper,
        o => {
            return Err(bad(format!(
                "boundary: `{o}` is not one of auto, measured_flux, dirichlet_rows, paper"
            )))
        }
    };
    let zero_level = match zero_level {
        "edge_rows" => ZeroLevel::EdgeRows(2),
        "border" => ZeroLevel::Border,
        "mean" => ZeroLevel::Mean,
        o => return Err(bad(format!("zero_level: `{o}` is not one of edge_rows, border, mean"))),
    };
    if !(1..=16).contains(&binning) {
        return Err(bad(format!("binning: {binning} must be 1..16")));
    }
    Ok(PoissonParams { boundary, zero_level, binning, ..Default::default() })
}

/// ρ* (H, W) in kg/m² from w_ray (H, W, 2) and the Poisson constant c (kg/m²).
#[pyfunction]
#[pyo3(signature = (w_ray, c_kg_m2, *, boundary="auto", binning=1, zero_level="edge_rows", mask_nan=false))]
fn line_integral<'py>(
    py: Python<'py>,
    w_ray: &Bound<'py, PyAny>,
    c_kg_m2: f64,
    boundary: &str,
    binning: usize,
    zero_level: &str,
    mask_nan: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let params = poisson_params(boundary, binning, zero_level)?;
    let w = floats(w_ray, "w_ray")?;
    let wv = w.view();
    let wv = dims3_field(&wv, "w_ray")?;
    if !mask_nan {
        if let Some(k) = wv.iter().position(|x| !x.is_finite()) {
            let (wd, c) = (wv.dim().1, 2);
            let (v, u) = (k / c / wd, k / c % wd);
            return Err(bad(format!(
                "w_ray: non-finite value at row {v}, column {u} (pass mask_nan=True to leave such pixels out of the solve)"
            )));
        }
    }
    let rho = py.detach(|| gsis::poisson::line_integral(wv, c_kg_m2, &params)).map_err(err)?;
    Ok(rho.into_dyn().into_pyarray(py))
}

/// One slice Δρ (N, N) in kg/m³ from a sinogram (cameras, bins) of ρ* in kg/m², as `gsis tomo`.
#[pyfunction]
#[pyo3(signature = (sinogram, angles_deg, pixel_mm, method="tv", *, diameter_mm=None, n=None))]
fn tomo<'py>(
    py: Python<'py>,
    sinogram: &Bound<'py, PyAny>,
    angles_deg: Vec<f64>,
    pixel_mm: f64,
    method: &str,
    diameter_mm: Option<f64>,
    n: Option<usize>,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    use gsis::tomo::{Geometry, Method, Params};
    // The command line's checks, in its order and words (option names in snake case).
    let method: Method = method.parse().map_err(err)?;
    if !(pixel_mm > 0.0 && pixel_mm.is_finite()) {
        return Err(bad(format!("pixel_mm {pixel_mm} must be positive")));
    }
    if let Some(d) = diameter_mm {
        if !(d > 0.0 && d.is_finite()) {
            return Err(bad(format!("diameter_mm {d} must be positive")));
        }
    }
    if let Some(b) = angles_deg.iter().find(|v| !v.is_finite()) {
        return Err(bad(format!("angles_deg: {b} is not a number of degrees")));
    }
    if n == Some(0) {
        return Err(bad("n must be at least 1"));
    }
    let s = floats(sinogram, "sinogram")?;
    let sv = s.view();
    let sv = sv
        .view()
        .into_dimensionality::<Ix2>()
        .map_err(|_| bad(format!("sinogram must be 2-D (cameras, bins), found shape {:?}", sv.shape())))?;
    let (rows, bins) = sv.dim();
    if rows != angles_deg.len() {
        return Err(bad(format!("sinogram: {rows} rows but angles_deg gives {} angles", angles_deg.len())));
    }
    if bins < 2 {
        return Err(bad(format!("sinogram: {bins} bins per row; at least 2 are needed")));
    }
    if let Some(k) = sv.iter().position(|x| !x.is_finite()) {
        return Err(bad(format!("sinogram: non-finite value at row {}, bin {}", k / bins, k % bins)));
    }
    let d = diameter_mm.unwrap_or(bins as f64 * pixel_mm);
    let n = n.unwrap_or(((d / pixel_mm).round() as usize).max(1));
    if n > 16384 {
        return Err(bad(format!("n {n} is too large (at most 16384)")));
    }
    let geom = Geometry::new(angles_deg, bins, pixel_mm, n, d / n as f64, d).map_err(err)?;
    let slice = py.detach(|| gsis::tomo::reconstruct(sv, &geom, method, &Params::default())).map_err(err)?;
    Ok(slice.into_dyn().into_pyarray(py))
}

/// The JSON of `gsis gas` as a dict.
#[pyfunction]
#[pyo3(signature = (temperature_c, pressure_pa, rh, co2=0.0, wavelength_nm=550.0))]
fn gas<'py>(
    py: Python<'py>,
    temperature_c: f64,
    pressure_pa: f64,
    rh: f64,
    co2: f64,
    wavelength_nm: f64,
) -> PyResult<Bound<'py, PyAny>> {
    use gsis::physics;
    if !(-100.0..1500.0).contains(&temperature_c) {
        return Err(bad(format!("temperature_c {temperature_c} is out of range")));
    }
    if !(pressure_pa > 1000.0 && pressure_pa < 1e7) {
        return Err(bad(format!("pressure_pa {pressure_pa} is out of range (Pa)")));
    }
    if !(0.0..=1.0).contains(&rh) {
        return Err(bad(format!("rh {rh} must be a fraction in 0..1")));
    }
    if !(0.0..=1.0).contains(&co2) {
        return Err(bad(format!("co2 {co2} must be a fraction in 0..1")));
    }
    if !(wavelength_nm > 200.0 && wavelength_nm < 2000.0) {
        return Err(bad(format!("wavelength_nm {wavelength_nm} is out of range")));
    }
    let ambient = gsis::geometry::Ambient { temperature_c, pressure_pa, relative_humidity: rh };
    let d = PyDict::new(py);
    d.set_item("ambient_density_kg_m3", physics::ambient_density_kg_m3(&ambient))?;
    d.set_item("co2_density_kg_m3", physics::co2_density_kg_m3(temperature_c, pressure_pa))?;
    d.set_item("mixture_density_kg_m3", physics::mixture_density_kg_m3(&ambient, co2))?;
    d.set_item("refractive_index", physics::ambient_refractive_index(&ambient, wavelength_nm))?;
    d.set_item("gladstone_dale_air_m3_per_kg", physics::gladstone_dale_air(wavelength_nm))?;
    d.set_item(
        "plume_gladstone_dale_m3_per_kg",
        physics::effective_gladstone_dale_co2(&ambient, wavelength_nm),
    )?;
    d.set_item("co2_fraction", co2)?;
    d.set_item("wavelength_nm", wavelength_nm)?;
    Ok(d.into_any())
}

/// An image file as the command line reads it: luminance (H, W) float32.
#[pyfunction]
fn read_image<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    let img = py.detach(|| gsis::io::image::read_luminance(&path)).map_err(err)?;
    Ok(img.into_dyn().into_pyarray(py))
}

/// Collects the pipeline's warnings to hand them to Python's `warnings` once it returns.
struct Collect(Mutex<Vec<String>>);

impl gsis::pipeline::Progress for Collect {
    fn begin(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn end(&self, _: &str, _: f64) {}
    fn warn(&self, message: &str) {
        if let Ok(mut v) = self.0.lock() {
            v.push(message.to_string());
        }
    }
}

fn emit_warnings(py: Python<'_>, messages: &[String]) -> PyResult<()> {
    let warnings = py.import("warnings")?;
    let category = py.get_type::<GsisWarning>();
    for m in messages {
        warnings.call_method1("warn", (m.as_str(), &category, 2))?;
    }
    Ok(())
}

fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// The command line's allocator setting (its `keep_freed_memory`) for the length of a run: the
/// pipeline allocates image-sized planes every stage, and glibc would serve each from a fresh
/// `mmap`, faulted in and zeroed again and again (15 % of a `gsis run`); kept on the heap they
/// are reused. Restored to glibc's defaults afterwards so the interpreter's memory is returned
/// to the system as usual.
struct KeepFreedMemory;

impl KeepFreedMemory {
    fn new() -> Self {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: mallopt only sets allocator parameters.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        }
        KeepFreedMemory
    }
}

impl Drop for KeepFreedMemory {
    fn drop(&mut self) {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: as above; 128 KiB is glibc's default for both.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 128 * 1024);
        }
    }
}

/// `gsis run DATASET [--out OUT] [--displacement DIR]`: the pipeline, returning summary.json
/// as a dict.
#[pyfunction]
#[pyo3(signature = (dataset, out=None, *, pictures=true, flow_method=None, tomo_method=None, threshold=None, binning=None, refine=None, intervals=false, displacement=None))]
#[allow(clippy::too_many_arguments)]
fn run<'py>(
    py: Python<'py>,
    dataset: PathBuf,
    out: Option<PathBuf>,
    pictures: bool,
    flow_method: Option<String>,
    tomo_method: Option<String>,
    threshold: Option<f64>,
    binning: Option<usize>,
    refine: Option<String>,
    intervals: bool,
    displacement: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    if displacement.is_some() && (flow_method.is_some() || refine.is_some()) {
        return Err(bad(
            "displacement: flow_method and refine do not apply when the run reads displacement fields",
        ));
    }
    let progress = Collect(Mutex::new(Vec::new()));
    let _heap = KeepFreedMemory::new();
    let result = py.detach(|| -> anyhow::Result<String> {
        let ds = gsis::io::dataset::open_dataset(&dataset)?;
        // rig.toml's [processing] with the keyword arguments over it, as the command line.
        let mut opts = gsis::pipeline::RunOptions::from_processing(
            ds.rig.rig.processing.as_ref(),
            &dataset.join("rig.toml"),
        )?;
        if let Some(m) = flow_method {
            opts.set_flow_method(&m)?;
        }
        if let Some(m) = tomo_method {
            opts.set_tomo_method(&m)?;
        }
        if let Some(t) = threshold {
            opts.threshold = t;
        }
        if let Some(r) = refine {
            opts.refine = r.parse()?;
        }
        if let Some(b) = binning {
            opts.binning = b;
        }
        if !pictures {
            opts.pictures = false;
        }
        if intervals {
            opts.intervals = true;
        }
        opts.validate().map_err(|(k, why)| anyhow::anyhow!("{k}: {why}"))?;
        let out = out.unwrap_or_else(|| dataset.join("gsis-out"));
        let fields = match &displacement {
            Some(dir) => {
                if let (Ok(o), Ok(d)) = (std::fs::canonicalize(&out), std::fs::canonicalize(dir)) {
                    anyhow::ensure!(
                        !d.starts_with(&o),
                        "out {}: holds the displacement folder {}; choose another out",
                        out.display(),
                        dir.display()
                    );
                }
                Some(gsis::pipeline::displacement::open_displacement_dir(dir, &ds)?)
            }
            None => None,
        };
        // Only an earlier gsis output (it has summary.json) is replaced.
        let staged = gsis::io::StagedDir::new(&out, out.join("summary.json").is_file())?;
        let summary = match &fields {
            Some(f) => {
                gsis::pipeline::displacement::run_from_displacement(&ds, f, staged.path(), &opts, &progress)?
            }
            None => gsis::pipeline::run(&ds, staged.path(), &opts, &progress)?,
        };
        staged
            .commit()
            .map_err(|e| anyhow::anyhow!("moving the finished output to {}: {e}", out.display()))?;
        Ok(serde_json::to_string(&summary)?)
    });
    let messages = progress.0.into_inner().unwrap_or_default();
    emit_warnings(py, &messages)?;
    json_to_py(py, &result.map_err(err_any)?)
}

/// `gsis simulate SCENE --out DATASET`: writes the dataset, returns truth.json as a dict.
#[pyfunction]
#[pyo3(signature = (scene, out, *, seed=None, frames=None, noise=None, bits=None, misalignment=true, force=false))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    scene: String,
    out: PathBuf,
    seed: Option<u64>,
    frames: Option<usize>,
    noise: Option<f64>,
    bits: Option<u32>,
    misalignment: bool,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let args = sim::Args { scene, seed, frames, noise, bits, no_misalignment: !misalignment, force };
    let mut warnings = Vec::new();
    let result = py.detach(|| sim::run(&args, &out, &mut warnings));
    emit_warnings(py, &warnings)?;
    json_to_py(py, &result.map_err(err_any)?)
}

/// A PIVlab / OpenPIV / DaVis displacement file resampled onto an (H, W) image grid as w.
#[pyfunction]
#[pyo3(signature = (path, shape, *, source=None, frame=0, y_axis=None, index_base=None, position_scale=1.0, vector_scale=1.0, pivlab_vectors="original", outside="nearest"))]
#[allow(clippy::too_many_arguments)]
fn read_displacement<'py>(
    py: Python<'py>,
    path: PathBuf,
    shape: (usize, usize),
    source: Option<&str>,
    frame: usize,
    y_axis: Option<&str>,
    index_base: Option<f64>,
    position_scale: f64,
    vector_scale: f64,
    pivlab_vectors: &str,
    outside: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    use gsis::io::interop::{self, ImportOptions};
    let opts = ImportOptions {
        source: source.map(str::parse).transpose().map_err(err)?,
        frame,
        y_axis: y_axis.map(str::parse).transpose().map_err(err)?,
        index_base,
        position_scale,
        vector_scale,
        pivlab_vectors: pivlab_vectors.to_string(),
        outside: outside.parse().map_err(err)?,
    };
    let w = py.detach(|| interop::read_displacement(&path, shape.0, shape.1, &opts)).map_err(err)?;
    Ok(w.into_dyn().into_pyarray(py))
}

/// The Poisson constant c (kg/m²) of camera `camera` of rig.toml `rig`.
#[pyfunction]
fn camera_c_kg_m2(rig: PathBuf, camera: &str) -> PyResult<f64> {
    let (rig, cam) = load_camera(&rig, camera)?;
    Ok(gsis::poisson::camera_c_kg_m2(&rig, &cam))
}

fn load_camera(path: &Path, camera: &str) -> PyResult<(gsis::geometry::Rig, gsis::geometry::Camera)> {
    let rig = gsis::io::rig::load_rig(path).map_err(err)?.rig;
    let cam = rig.camera(camera).cloned().ok_or_else(|| {
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        bad(format!("{}: no camera `{camera}`; the rig has {}", path.display(), names.join(", ")))
    })?;
    Ok((rig, cam))
}

/// Blocks until `seconds` of Rust work pass with the GIL released (tests of parallel threads).
#[pyfunction]
fn _busy_without_gil(py: Python<'_>, seconds: f64) {
    py.detach(|| {
        let t0 = std::time::Instant::now();
        let mut x = 0u64;
        while t0.elapsed().as_secs_f64() < seconds {
            x = std::hint::black_box(x.wrapping_add(1));
        }
    });
}

#[pymodule]
fn _gsis(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("GsisError", m.py().get_type::<GsisError>())?;
    m.add("GsisWarning", m.py().get_type::<GsisWarning>())?;
    m.add("__version__", gsis::VERSION)?;
    m.add_function(wrap_pyfunction!(flow, m)?)?;
    m.add_function(wrap_pyfunction!(ray_displacement, m)?)?;
    m.add_function(wrap_pyfunction!(line_integral, m)?)?;
    m.add_function(wrap_pyfunction!(tomo, m)?)?;
    m.add_function(wrap_pyfunction!(gas, m)?)?;
    m.add_function(wrap_pyfunction!(read_image, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(read_displacement, m)?)?;
    m.add_function(wrap_pyfunction!(camera_c_kg_m2, m)?)?;
    m.add_function(wrap_pyfunction!(_busy_without_gil, m)?)?;
    Ok(())
}
