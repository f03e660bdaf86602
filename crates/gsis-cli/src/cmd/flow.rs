//! `gsis flow`: the measured displacement `w` of one image pair (docs/dataset.md sections 2 and 7).

use std::path::PathBuf;

use anyhow::Context;
use gsis::flow::{FarnebackParams, Method};
use ndarray::Array2;

/// Arguments of `gsis flow`.
#[derive(clap::Args)]
pub struct Args {
    /// Reference image (background without plume): PNG, TIFF or JPEG, grey or RGB.
    pub reference: PathBuf,
    /// Flow image (background seen through the plume), same size as REFERENCE.
    pub flow: PathBuf,
    /// Output: float32 .npy of shape (H, W, 2), [.., 0] = w_u, [.., 1] = w_v in pixels; the
    /// content at q of REFERENCE is found at q + w(q) in FLOW.
    #[arg(long)]
    pub out: PathBuf,
    /// Estimator: farneback (default, tuned for BOS) or dic (multi-pass correlation).
    #[arg(long, value_enum, default_value_t = MethodName::Farneback)]
    pub method: MethodName,
    /// Also write the ray displacement w_ray (I_flow(p) = I_ref(p − w_ray(p))), same layout:
    /// the estimate `gsis run` integrates (w inverted, then refined at pixel scale on the
    /// image equation; see --no-refine).
    #[arg(long, value_name = "W_RAY.npy")]
    pub ray_out: Option<PathBuf>,
    /// With --ray-out: write w inverted only, without the pixel-scale refinement.
    #[arg(long)]
    pub no_refine: bool,
    /// Write a picture of |w| in pixels with a colour bar (PNG).
    #[arg(long, value_name = "W.png")]
    pub preview: Option<PathBuf>,
    /// Farneback: scale between pyramid levels (OpenCV's pyr_scale).
    #[arg(long)]
    pub pyr_scale: Option<f32>,
    /// Farneback: levels coarser than the original (OpenCV's levels).
    #[arg(long)]
    pub levels: Option<u32>,
    /// Farneback: averaging window, pixels, odd (OpenCV's winsize).
    #[arg(long)]
    pub winsize: Option<u32>,
    /// Farneback: iterations per level (OpenCV's iterations).
    #[arg(long)]
    pub iterations: Option<u32>,
    /// Farneback: half-width of the polynomial expansion, pixels (OpenCV's poly_n).
    #[arg(long)]
    pub poly_n: Option<u32>,
    /// Farneback: σ of the expansion's Gaussian weight, pixels (OpenCV's poly_sigma).
    #[arg(long)]
    pub poly_sigma: Option<f32>,
    /// Farneback: box window instead of the Gaussian one (OpenCV without
    /// OPTFLOW_FARNEBACK_GAUSSIAN).
    #[arg(long)]
    pub box_window: bool,
    /// Farneback: OpenCV's algorithm (no image warping, no flow smoothing); with the flags
    /// above it reproduces an OpenCV setting.
    #[arg(long)]
    pub opencv: bool,
}

/// The estimators of `--method`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum MethodName {
    /// Farnebäck polynomial-expansion optical flow (the default, tuned for BOS).
    Farneback,
    /// Multi-pass FFT correlation with window deformation.
    Dic,
}

/// Reads both images, estimates w (and w_ray), writes the outputs.
pub fn run(a: Args) -> anyhow::Result<()> {
    let mut method = match a.method {
        MethodName::Farneback => Method::Farneback(FarnebackParams::default()),
        MethodName::Dic => Method::Dic(gsis::flow::DicParams::default()),
    };
    if let Method::Farneback(p) = &mut method {
        if a.opencv {
            *p = FarnebackParams { warp: false, flow_smooth_px: 0.0, ..p.clone() };
        }
        p.pyr_scale = a.pyr_scale.map_or(p.pyr_scale, f64::from);
        p.levels = a.levels.map_or(p.levels, |x| x as usize);
        p.winsize = a.winsize.map_or(p.winsize, |x| x as usize);
        p.iterations = a.iterations.map_or(p.iterations, |x| x as usize);
        p.poly_n = a.poly_n.map_or(p.poly_n, |x| x as usize);
        p.poly_sigma = a.poly_sigma.map_or(p.poly_sigma, f64::from);
        if a.box_window {
            p.gaussian_window = false;
        }
        p.validate().map_err(|e| anyhow::anyhow!("{e} (see --help)"))?;
    } else if a.opencv || a.box_window || a.levels.is_some() || a.winsize.is_some() || a.iterations.is_some()
    {
        anyhow::bail!("the Farneback options apply to --method farneback only");
    }
    let reporter = super::progress::Reporter::new(super::progress::quiet());
    if super::progress::verbose() {
        // As summary.json's options.flow: the method's name and its parameters.
        let (name, params) = match &method {
            Method::Farneback(p) => ("farneback", serde_json::to_value(p)?),
            Method::Dic(p) => ("dic", serde_json::to_value(p)?),
        };
        let used = serde_json::json!({ "method": name, "params": params });
        reporter.info(&format!("options used: {}", serde_json::to_string_pretty(&used)?));
    }
    let reference = gsis::io::image::read_luminance(&a.reference)?;
    let flow = gsis::io::image::read_luminance(&a.flow)?;
    if reference.dim() != flow.dim() {
        anyhow::bail!(
            "{} is {}×{} pixels but {} is {}×{}: the pair must have one size",
            a.flow.display(),
            flow.ncols(),
            flow.nrows(),
            a.reference.display(),
            reference.ncols(),
            reference.nrows()
        );
    }
    for (img, path) in [(&reference, &a.reference), (&flow, &a.flow)] {
        let (lo, hi) = img.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
        if hi <= lo {
            anyhow::bail!(
                "{}: image is flat (every pixel {lo}): no texture to measure a displacement on",
                path.display()
            );
        }
    }
    let w = reporter
        .step("flow: displacement", || gsis::flow::displacement(reference.view(), flow.view(), &method))
        .with_context(|| format!("displacement from {} to {}", a.reference.display(), a.flow.display()))?;
    gsis::io::npy::write_npy(&a.out, &w)?;
    if let Some(path) = &a.ray_out {
        let inverted = gsis::flow::ray_from_measured(&w);
        let w_ray = if a.no_refine {
            inverted
        } else {
            reporter
                .step("flow: w_ray refinement", || {
                    gsis::flow::refine_ray(
                        reference.view(),
                        flow.view(),
                        inverted.view(),
                        &Default::default(),
                    )
                })
                .with_context(|| format!("refining w_ray of {}", a.flow.display()))?
        };
        gsis::io::npy::write_npy(path, &w_ray)?;
    }
    if let Some(path) = &a.preview {
        let (h, wd, _) = w.dim();
        let mag = Array2::from_shape_fn((h, wd), |(v, u)| w[[v, u, 0]].hypot(w[[v, u, 1]]));
        let plot = gsis::volume::picture::FieldPlot {
            title: format!("|w| from {}", a.reference.file_name().unwrap_or_default().to_string_lossy()),
            x_label: "u (px)".into(),
            y_label: "v (px)".into(),
            unit: "|w| (px)".into(),
            x_range: (0.0, (wd - 1) as f64),
            y_range: (0.0, (h - 1) as f64),
            rows_down: true,
            colours: gsis::volume::picture::ColourMap::Sequential,
            ..Default::default()
        };
        reporter.step("flow: preview", || gsis::volume::picture::write_field_png(path, mag.view(), &plot))?;
    }
    Ok(())
}
