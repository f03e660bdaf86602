//! Field conditions (docs/dataset.md section 8): a frame taken minutes after its reference, outdoors,
//! differs from it by more than the plume. The camera has moved by a fraction of a pixel and
//! rolled, the exposure and the daylight have changed, a vehicle body covers part of the view.
//! BOS practice, applied here per frame and camera before the line integral:
//!
//! 1. [`photometry`]: the frame's brightness is brought to the reference's by a smooth gain
//!    field fitted to the ratio of local means over the background (the Farnebäck expansion
//!    reads a gain change `g` as a displacement bias proportional to `(g − 1)`).
//! 2. [`mask`]: blocks where the frame's texture no longer matches the reference (occluded,
//!    saturated, dark, textureless: the flow-compensated normalised cross-correlation or the
//!    local contrast collapses) are left out of everything that follows and are unknowns of the
//!    Poisson solve (filled harmonically from their surroundings).
//! 3. [`motion`]: the camera's rigid motion (an affine map, reported as shift and roll) is
//!    fitted robustly to the measured displacement over the background, where the plume's
//!    displacement is zero, and removed: the measured `w` is carried back through the inverse
//!    map, and the frame is resampled onto the reference grid for the pixel-scale refinement
//!    (whose curl-free field cannot hold a roll).
//! 4. [`consistency`]: what cannot be corrected is refused, as warnings naming the camera: a
//!    camera moved beyond what the correction holds (`camera_moved`), a frame that matches
//!    another camera's reference (`frames_swapped`), a view with too little usable texture
//!    (`texture_lost`), a view whose usable part does not cover the plume (`camera_excluded`);
//!    such a camera is left out of the frame's reconstruction.

pub mod blur;
pub mod consistency;
pub mod mask;
pub mod motion;
pub mod photometry;

crate::error::stage_error!("field-correction");

use ndarray::{Array2, ArrayView2};
use serde::{Deserialize, Serialize};

/// Settings of the field corrections.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldParams {
    /// Side of the square blocks on which brightness, texture and motion are measured, px.
    pub block_px: usize,
    /// Blocks closer than this to the image border are left out of the motion fit (windowed
    /// estimators are biased at the border), px.
    pub border_px: usize,
    /// A block is unusable when the flow-compensated normalised cross-correlation of frame and
    /// reference falls below this.
    pub min_ncc: f64,
    /// A block is unusable when its contrast (standard deviation, gain-corrected) falls below
    /// this fraction of the reference's (dark, saturated or featureless frame).
    pub min_contrast: f64,
    /// Masked blocks are widened by this many pixels (the windowed flow spreads an occluder's
    /// edge over its window).
    pub dilate_px: usize,
    /// A motion whose largest displacement over the image stays under this is not corrected
    /// (px): fifty times the fit's own noise on a clean pair (about 1e-4 px), and leaving it
    /// keeps a clean frame's bits.
    pub min_motion_px: f64,
    /// A gain field within this of 1 everywhere is not applied.
    pub min_gain_change: f64,
    /// A camera moved by at least this (px) is refused (`camera_moved`).
    pub max_motion_px: f64,
    /// A camera rolled by at least this (°) is refused (`camera_moved`).
    pub max_roll_deg: f64,
    /// A view with more than this share of its image unusable is refused (`texture_lost`).
    pub max_masked_fraction: f64,
    /// A view whose mask covers more than this share of the image part the reconstruction
    /// reads (the reconstructed Z columns × the disc's rows) is excluded (`camera_excluded`).
    pub max_masked_in_plume: f64,
    /// Contrast ratio (frame over reference, relative) within which no blur is looked for.
    pub blur_tolerance: f64,
    /// Relative blur (σ, px) from which the sharper image is blurred to match ([`blur`]).
    pub min_blur_px: f64,
    /// Margin (px) around masked pixels within which the refinement starts from zero
    /// displacement ((`mask::zero_where_masked`)): the windowed estimator's reach.
    pub init_margin_px: usize,
}

impl Default for FieldParams {
    fn default() -> Self {
        FieldParams {
            block_px: 16,
            border_px: 16,
            min_ncc: 0.4,
            min_contrast: 0.3,
            dilate_px: 8,
            min_motion_px: 0.005,
            min_gain_change: 0.003,
            max_motion_px: 5.0,
            max_roll_deg: 0.5,
            max_masked_fraction: 0.5,
            max_masked_in_plume: 0.02,
            blur_tolerance: 0.02,
            min_blur_px: 0.2,
            init_margin_px: 24,
        }
    }
}

impl FieldParams {
    /// Checks every field's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let share = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
        Error::check(self.block_px >= 4, "block_px", || {
            format!("{} px; at least 4 are needed", self.block_px)
        })?;
        Error::check((-1.0..1.0).contains(&self.min_ncc), "min_ncc", || {
            format!("{} is not in [-1, 1)", self.min_ncc)
        })?;
        for (name, v) in [
            ("min_contrast", self.min_contrast),
            ("min_motion_px", self.min_motion_px),
            ("min_gain_change", self.min_gain_change),
            ("blur_tolerance", self.blur_tolerance),
            ("min_blur_px", self.min_blur_px),
        ] {
            Error::check(nonneg(v), name, || format!("{v} is not ≥ 0"))?;
        }
        for (name, v) in [("max_motion_px", self.max_motion_px), ("max_roll_deg", self.max_roll_deg)] {
            Error::check(v.is_finite() && v > 0.0, name, || format!("{v} is not positive"))?;
        }
        for (name, v) in [
            ("max_masked_fraction", self.max_masked_fraction),
            ("max_masked_in_plume", self.max_masked_in_plume),
        ] {
            Error::check(share(v), name, || format!("{v} is not a share in [0, 1]"))?;
        }
        Ok(())
    }
}

/// The image cut into square blocks of `b` pixels (a last partial row or column of pixels
/// belongs to the last block).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Blocks {
    /// Block side, px.
    pub b: usize,
    /// Blocks along u.
    pub nu: usize,
    /// Blocks along v.
    pub nv: usize,
    /// Image width, px.
    pub w: usize,
    /// Image height, px.
    pub h: usize,
}

impl Blocks {
    /// Blocks of side `b` over a `w × h` image (at least one each way).
    pub fn new(w: usize, h: usize, b: usize) -> Self {
        let b = b.max(2);
        Blocks { b, nu: (w / b).max(1), nv: (h / b).max(1), w, h }
    }

    /// Number of blocks.
    pub fn len(&self) -> usize {
        self.nu * self.nv
    }

    /// Whether there are no blocks (never: at least one).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Pixel range `[u0, u1) × [v0, v1)` of block `(iu, iv)`.
    pub fn range(&self, iu: usize, iv: usize) -> (usize, usize, usize, usize) {
        let u0 = iu * self.b;
        let v0 = iv * self.b;
        let u1 = if iu + 1 == self.nu { self.w } else { u0 + self.b };
        let v1 = if iv + 1 == self.nv { self.h } else { v0 + self.b };
        (u0, u1, v0, v1)
    }

    /// Centre of block `(iu, iv)`, px.
    pub fn centre(&self, iu: usize, iv: usize) -> [f64; 2] {
        let (u0, u1, v0, v1) = self.range(iu, iv);
        [(u0 + u1) as f64 / 2.0 - 0.5, (v0 + v1) as f64 / 2.0 - 0.5]
    }

    #[cfg(test)]
    /// Block index of pixel `(u, v)`.
    pub(crate) fn of_pixel(&self, u: usize, v: usize) -> usize {
        let iu = (u / self.b).min(self.nu - 1);
        let iv = (v / self.b).min(self.nv - 1);
        iv * self.nu + iu
    }
}

/// Mean and standard deviation of each block of `img`.
pub(crate) fn block_stats(img: ArrayView2<f32>, blocks: &Blocks) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(blocks.len());
    for iv in 0..blocks.nv {
        for iu in 0..blocks.nu {
            let (u0, u1, v0, v1) = blocks.range(iu, iv);
            let (mut s, mut s2) = (0.0f64, 0.0f64);
            for v in v0..v1 {
                for &x in img.row(v).iter().skip(u0).take(u1 - u0) {
                    let x = x as f64;
                    s += x;
                    s2 += x * x;
                }
            }
            let n = ((u1 - u0) * (v1 - v0)) as f64;
            let m = s / n;
            out.push((m, (s2 / n - m * m).max(0.0).sqrt()))
        }
    }
    out
}

/// What one camera's reference contributes to the corrections of every frame: the image and
/// its block statistics, computed once per run.
#[derive(Debug, Clone)]
pub struct FieldReference {
    /// The reference image `(H, W)`, canonical orientation.
    pub image: Array2<f32>,
    /// The block grid.
    pub blocks: Blocks,
    /// Per block, mean and standard deviation of the reference.
    pub stats: Vec<(f64, f64)>,
    /// `(u_c, v_c)`, the centre of the camera's roll, px.
    pub centre_px: [f64; 2],
    /// The part of the image the reconstruction reads, `(u0, u1, v0, v1)` px (half-open): the
    /// reconstructed Z's columns by the disc's rows. A mask there excludes the camera.
    pub plume_window: (usize, usize, usize, usize),
    /// The reference binned by [`consistency::BIN`], for the coarse checks.
    pub binned: Array2<f32>,
    /// The camera's name.
    pub camera: String,
}

impl FieldReference {
    /// Prepares `reference` with centre `centre_px`.
    /// Prepares `reference` with centre `centre_px` and the window the reconstruction reads.
    pub fn new(
        camera: &str,
        reference: ArrayView2<f32>,
        centre_px: [f64; 2],
        plume_window: (usize, usize, usize, usize),
        params: &FieldParams,
    ) -> Self {
        let (h, w) = reference.dim();
        let blocks = Blocks::new(w, h, params.block_px);
        let stats = block_stats(reference, &blocks);
        let binned = consistency::binned(reference);
        FieldReference {
            image: reference.to_owned(),
            blocks,
            stats,
            centre_px,
            plume_window,
            binned,
            camera: camera.to_string(),
        }
    }
}

/// One camera's field figures for one frame (docs/dataset.md section 8, `frames[].cameras[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraField {
    /// Camera name.
    pub camera: String,
    /// Shift of the background texture caused by the camera, reference → frame, px (u, v).
    pub motion_px: [f64; 2],
    /// Roll of the texture about `(u_c, v_c)`, positive from +u toward +v, degrees.
    pub roll_deg: f64,
    /// Frame / reference mean brightness over the background, before normalisation.
    pub gain: f64,
    /// Extra key: relative optics blur, σ px; > 0 when the frame is the blurrier (the
    /// reference was blurred by it to match), < 0 when the reference is ([`blur`]).
    pub blur_px: f64,
    /// Share of the image not used (occluded, saturated, textureless).
    pub masked_fraction: f64,
    /// RMS of w over the plume-free background after correction, px.
    pub background_residual_px: f64,
    /// Extra key: whether the camera took part in the frame's reconstruction.
    pub used: bool,
}

/// A warning of the run (docs/dataset.md section 8, `warnings[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Warning {
    /// The frame it concerns, or `null` for the whole run.
    pub frame: Option<String>,
    /// The camera it concerns, or `null`.
    pub camera: Option<String>,
    /// Short snake_case code (`camera_moved`, `frames_swapped`, `texture_lost`,
    /// `camera_excluded`, ...).
    pub code: String,
    /// What happened and what to do, for a person.
    pub message: String,
}

impl Warning {
    /// A warning of the run as a whole (no frame, no camera).
    pub fn run(code: &str, message: impl Into<String>) -> Self {
        Warning { frame: None, camera: None, code: code.to_string(), message: message.into() }
    }
}

/// The brightness change of `frame` against `fref` and, unless it is the identity within
/// [`FieldParams::min_gain_change`], the frame brought to the reference's brightness.
pub fn normalise_brightness(
    fref: &FieldReference,
    frame: ArrayView2<f32>,
    params: &FieldParams,
) -> (photometry::Photometry, Option<Array2<f32>>) {
    let p = photometry::fit(fref, frame, params);
    let normalised = (!p.is_identity(params.min_gain_change)).then(|| p.normalise(frame));
    (p, normalised)
}

/// What [`correct`] found and did for one camera of one frame.
#[derive(Debug, Clone)]
pub struct Correction {
    /// The motion removed from `w` (and to be removed from the frame for the refinement);
    /// `None` when it was within the fit's noise or the camera is refused.
    pub applied: Option<motion::Motion>,
    /// Usable pixels (`true`); `None` when all are.
    pub valid: Option<Array2<bool>>,
    /// The section 8 figures.
    pub report: CameraField,
    /// Why the camera is left out of the frame (`camera_moved`, `frames_swapped`,
    /// `texture_lost`, `camera_excluded`), if it is.
    pub refusal: Option<Warning>,
}

/// After the displacement estimate: masks what no longer matches, fits and removes the
/// camera's motion from the measured `w` (in place, reference grid), and decides whether the
/// camera can be used. `refs` are every camera's references (for the swap check), `k` this
/// camera's index, `frame_n` the frame at the reference's brightness, `photo` its photometry.
#[allow(clippy::too_many_arguments)]
pub fn correct(
    refs: &[FieldReference],
    k: usize,
    camera: &str,
    frame: &str,
    frame_n: ArrayView2<f32>,
    photo: &photometry::Photometry,
    w: &mut ndarray::Array3<f32>,
    params: &FieldParams,
) -> Correction {
    let fref = &refs[k];
    let blocks = &fref.blocks;
    let n = blocks.len();
    let sd_med = median(&mut fref.stats.iter().map(|s| s.1).collect::<Vec<_>>());
    let informative: Vec<bool> = fref.stats.iter().map(|&(m, sd)| m > 0.0 && sd > 0.05 * sd_med).collect();
    let ncc = mask::flow_ncc(fref.image.view(), frame_n, w.view(), blocks);
    let unusable: Vec<bool> =
        (0..n).map(|i| informative[i] && (photo.unusable[i] || ncc[i] < params.min_ncc)).collect();
    let n_inf = informative.iter().filter(|&&x| x).count().max(1);
    let lost_share = unusable.iter().filter(|&&x| x).count() as f64 / n_inf as f64;
    let cells =
        mask::edge_cells(fref.image.view(), frame_n, w.view(), blocks, &unusable, &informative, params);
    let valid = mask::pixel_mask_with_cells(blocks, &unusable, &cells, params);
    let masked_fraction =
        valid.as_ref().map(|v| mask::masked_share(v, (0, blocks.w), (0, blocks.h))).unwrap_or(0.0);
    let mut report = CameraField {
        camera: camera.to_string(),
        motion_px: [0.0, 0.0],
        roll_deg: 0.0,
        gain: photo.gain,
        blur_px: 0.0,
        masked_fraction,
        background_residual_px: f64::NAN,
        used: false,
    };
    let warn = |code: &str, message: String| Warning {
        frame: Some(frame.to_string()),
        camera: Some(camera.to_string()),
        code: code.to_string(),
        message,
    };
    let fit = motion::fit(w.view(), blocks, &unusable, fref.centre_px, params);
    let fit_failed = fit.inliers() < 6 || (fit.inliers() as f64) < 0.2 * fit.candidates as f64;
    if lost_share > params.max_masked_fraction || fit_failed {
        let refusal = lost_texture(refs, k, camera, frame_n, lost_share, &mut report);
        return Correction { applied: None, valid, report, refusal: Some(warn(refusal.0, refusal.1)) };
    }
    let m = fit.motion;
    report.motion_px = m.t;
    report.roll_deg = m.roll_deg();
    let shift = m.t[0].hypot(m.t[1]);
    if shift >= params.max_motion_px || report.roll_deg.abs() >= params.max_roll_deg {
        let msg = format!(
            "{camera} moved {shift:.1} px / {:.2} deg against its reference: beyond what the motion correction holds; left out of this frame (take a new reference)",
            report.roll_deg
        );
        return Correction { applied: None, valid, report, refusal: Some(warn("camera_moved", msg)) };
    }
    // The rigid part (shift and roll) is what a camera's motion is; the fit's scale and shear
    // absorb, where a plume covers much of the view, part of its far field, and are not removed.
    let rigid = motion::Motion::rigid(m.t, report.roll_deg, m.c);
    let applied = (rigid.max_displacement_px(blocks.w, blocks.h) >= params.min_motion_px).then_some(rigid);
    if let Some(m) = &applied {
        motion::remove(w, m);
    }
    report.background_residual_px = background_rms(w.view(), blocks, &fit.inlier);
    report.used = true;
    let (u0, u1, v0, v1) = fref.plume_window;
    let in_plume = valid.as_ref().map(|v| mask::masked_share(v, (u0, u1), (v0, v1))).unwrap_or(0.0);
    let refusal = (in_plume > params.max_masked_in_plume).then(|| {
        report.used = false;
        warn(
            "camera_excluded",
            format!(
                "{camera}: {:.0} % of the image part the reconstruction reads is occluded or unusable; the frame is reconstructed from the other cameras",
                100.0 * in_plume
            ),
        )
    });
    Correction { applied, valid, report, refusal }
}

/// RMS of `w` over the pixels of the `inlier` blocks.
fn background_rms(w: ndarray::ArrayView3<f32>, blocks: &Blocks, inlier: &[bool]) -> f64 {
    let (mut s, mut n) = (0.0f64, 0usize);
    for (i, _) in inlier.iter().enumerate().filter(|(_, &x)| x) {
        let (u0, u1, v0, v1) = blocks.range(i % blocks.nu, i / blocks.nu);
        for v in v0..v1 {
            for u in u0..u1 {
                let (a, b) = (w[[v, u, 0]] as f64, w[[v, u, 1]] as f64);
                if a.is_finite() && b.is_finite() {
                    s += a * a + b * b;
                    n += 1;
                }
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// The frame's background no longer matches its reference over most of the image: another
/// camera's background (`frames_swapped`), its own at a large shift (`camera_moved`), or
/// nothing (`texture_lost`). Returns the code and the message; fills the report's motion when
/// a shift is found.
fn lost_texture(
    refs: &[FieldReference],
    k: usize,
    camera: &str,
    frame_n: ArrayView2<f32>,
    lost_share: f64,
    report: &mut CameraField,
) -> (&'static str, String) {
    let fb = consistency::binned(frame_n);
    let bin = consistency::BIN as f64;
    let reach = (KNOCK_SEARCH_PX / bin).ceil() as isize;
    let own = consistency::coarse_search(refs[k].binned.view(), fb.view(), reach);
    let others: Vec<(usize, f64)> = refs
        .iter()
        .enumerate()
        .filter(|(j, r)| *j != k && r.binned.dim() == fb.dim())
        .map(|(j, r)| (j, consistency::coarse_search(r.binned.view(), fb.view(), reach).1))
        .collect();
    let best_other = others.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((j, c)) = best_other {
        if c >= consistency::SAME_BACKGROUND && c > own.1 + 0.2 {
            return (
                "frames_swapped",
                format!(
                    "{camera}'s frame shows {}'s background (binned correlation {c:.2} against {:.2} with its own reference): frames swapped or cabled to the wrong port; left out of this frame",
                    refs[j].camera, own.1
                ),
            );
        }
    }
    // Not found by shifts alone: rolls of up to ±4° too (the frame is refused either way; the
    // search only decides what it is called).
    let own = if own.1 >= consistency::SAME_BACKGROUND {
        (own.0, own.1, 0.0)
    } else {
        let rolls: Vec<f64> = (1..=8).flat_map(|i| [0.5 * i as f64, -0.5 * i as f64]).collect();
        consistency::coarse_search_rolled(refs[k].binned.view(), fb.view(), reach, &rolls)
    };
    if own.1 >= consistency::SAME_BACKGROUND {
        let s = [own.0 .0 as f64 * bin, own.0 .1 as f64 * bin];
        report.motion_px = s;
        report.roll_deg = own.2;
        let shift = s[0].hypot(s[1]);
        return (
            "camera_moved",
            format!(
                "{camera} moved about {shift:.0} px / {:.1} deg against its reference (the background is found again only by a coarse search): take a new reference; left out of this frame",
                own.2
            ),
        );
    }
    (
        "texture_lost",
        format!(
            "{camera}: {:.0} % of the background no longer matches the reference (occluded, dark, saturated or out of focus); left out of this frame",
            100.0 * lost_share
        ),
    )
}

/// How far (px) a knocked camera's background is searched for, to name it `camera_moved`.
const KNOCK_SEARCH_PX: f64 = 48.0;

/// Solves the small dense system `a x = b` (n×n, row-major) by Gaussian elimination with
/// partial pivoting; `None` when it is singular.
pub(crate) fn solve_dense(mut a: Vec<f64>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(f64::MIN_POSITIVE);
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if !(a[piv * n + col].abs() > 1e-12 * scale) {
            return None;
        }
        if piv != col {
            for k in 0..n {
                a.swap(col * n + k, piv * n + k);
            }
            b.swap(col, piv);
        }
        for r in col + 1..n {
            let f = a[r * n + col] / a[col * n + col];
            if f != 0.0 {
                for k in col..n {
                    a[r * n + k] -= f * a[col * n + k];
                }
                b[r] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r * n + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * n + r];
    }
    Some(x)
}

/// Median of a non-empty slice (reordered); 0 when empty.
pub(crate) fn median(x: &mut [f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let mid = x.len() / 2;
    let (_, m, _) = x.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let m = *m;
    if x.len() % 2 == 1 {
        m
    } else {
        let lower = x[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (m + lower)
    }
}

/// Tukey's biweight of a residual `r` at scale `c` (0 beyond `c`).
pub(crate) fn tukey(r: f64, c: f64) -> f64 {
    let x = r / c;
    if x.abs() >= 1.0 {
        0.0
    } else {
        (1.0 - x * x).powi(2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A correlation bar outside [−1, 1) is the field stage's own parameter error, named, and
    /// the library's error reaches it as that type.
    #[test]
    fn a_bad_field_parameter_is_the_field_stages_own_error() {
        let p = FieldParams { min_ncc: 2.0, ..FieldParams::default() };
        let e: crate::Error = p.validate().unwrap_err().into();
        let typed = e.stage_error().and_then(|s| s.downcast_ref::<Error>());
        assert!(matches!(typed, Some(Error::Param { name, .. }) if name == "min_ncc"), "{e:?}");
        assert!(e.to_string().starts_with("invalid parameter min_ncc: "), "{e}");
        assert!(FieldParams::default().validate().is_ok());
    }

    #[test]
    fn dense_solve_and_median() {
        let x = solve_dense(vec![2.0, 1.0, 1.0, 3.0], vec![3.0, 5.0]).unwrap();
        assert!((x[0] - 0.8).abs() < 1e-12 && (x[1] - 1.4).abs() < 1e-12, "{x:?}");
        assert!(solve_dense(vec![1.0, 2.0, 2.0, 4.0], vec![1.0, 2.0]).is_none());
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn blocks_cover_the_image() {
        let b = Blocks::new(70, 33, 16);
        assert_eq!((b.nu, b.nv), (4, 2));
        assert_eq!(b.range(3, 1), (48, 70, 16, 33));
        assert_eq!(b.of_pixel(69, 32), 7);
        assert_eq!(b.centre(0, 0), [7.5, 7.5]);
    }
}
