//! Optics blur between reference and frame: defocus after a knock or a temperature change,
//! vibration during the exposure, a lens misting over. A Gaussian blur of σ lowers the
//! contrast of the dot pattern (each dot of size σ_d becomes one of √(σ_d² + σ²)) but moves
//! nothing, so the estimators would see two images of different texture: Farnebäck's
//! polynomial expansion and the pixel-scale refinement's image equation
//! `I_flow(p) = I_ref(p + ∇φ)` both assume the same texture on both sides, and a mismatch
//! of σ 0.7 px on dots of σ 0.9 px biases the plume's peak by tens of per cent.
//!
//! The blur is measured from the ratio of block standard deviations, frame over reference,
//! over the background blocks (a displacement moves texture but keeps its contrast; the
//! median ignores the plume's and an occluder's blocks). The sharper image is then blurred
//! until its contrast ratio matches: the σ is found by bisection on the same kernel that is
//! applied, so the match does not depend on how well a sampled Gaussian approximates σ.

use ndarray::{Array2, ArrayView2};

use super::{block_stats, median, FieldReference};
use crate::flow::filters::{gaussian_half, smooth, Plane};

/// Largest blur (σ, px) searched for; beyond it the frame has lost its texture
/// ([`super::consistency`]'s `texture_lost`).
const MAX_SIGMA_PX: f64 = 3.0;

/// A sampled Gaussian half kernel whose variance is `sigma_px²` (radius 3σ, at least one tap
/// each side). Below σ ≈ 0.6 px a Gaussian sampled at σ has a smaller variance than σ² (at
/// σ 0.3 px it is nearly a unit tap); the sampling width is raised until the variance is
/// right, so that σ means the same as an optical blur's (variances add).
pub(crate) fn gaussian_kernel(sigma_px: f64) -> Vec<f32> {
    let radius = ((3.0 * sigma_px).ceil() as usize).max(1);
    let variance =
        |k: &[f32]| 2.0 * k.iter().enumerate().map(|(i, &x)| (i * i) as f64 * x as f64).sum::<f64>();
    let target = sigma_px * sigma_px;
    if variance(&gaussian_half(sigma_px, radius)) >= target {
        return gaussian_half(sigma_px, radius);
    }
    let (mut lo, mut hi) = (sigma_px, sigma_px.max(0.5) * 3.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if variance(&gaussian_half(mid, radius.max((3.0 * mid).ceil() as usize))) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    gaussian_half(hi, radius.max((3.0 * hi).ceil() as usize))
}

/// `img` blurred by [`gaussian_kernel`]`(sigma_px)`, edges replicated.
pub(crate) fn gaussian_blur(img: ArrayView2<f32>, sigma_px: f64) -> Array2<f32> {
    let (h, w) = img.dim();
    let k = gaussian_kernel(sigma_px);
    let src = Plane { w, h, data: img.iter().copied().collect() };
    let mut dst = Plane::zeros(w, h);
    let mut tmp = Plane::zeros(w, h);
    smooth(&src, &mut dst, &k, &k, &mut tmp);
    Array2::from_shape_vec((h, w), dst.data).expect("plane of h·w values")
}

/// Median over `blocks` (indices) of the contrast ratio `sd(a)/sd(b)` block by block.
fn contrast_ratio(a: &[(f64, f64)], b: &[(f64, f64)], blocks: &[usize]) -> f64 {
    let mut r: Vec<f64> =
        blocks.iter().filter(|&&i| b[i].1 > 0.0 && a[i].1.is_finite()).map(|&i| a[i].1 / b[i].1).collect();
    if r.is_empty() {
        return 1.0;
    }
    median(&mut r)
}

/// The σ (px) that lowers `sharp`'s contrast over `blocks` by `target` (< 1): bisection on
/// [`gaussian_blur`], 0 when `target` is not below 1. `base` are `sharp`'s block statistics.
fn sigma_for_ratio(
    sharp: ArrayView2<f32>,
    base: &[(f64, f64)],
    fref: &FieldReference,
    blocks: &[usize],
    target: f64,
) -> f64 {
    if !(target < 1.0) {
        return 0.0;
    }
    let ratio_at =
        |s: f64| contrast_ratio(&block_stats(gaussian_blur(sharp, s).view(), &fref.blocks), base, blocks);
    if ratio_at(MAX_SIGMA_PX) > target {
        return MAX_SIGMA_PX;
    }
    let (mut lo, mut hi) = (0.0, MAX_SIGMA_PX);
    // 10 halvings: 3 px / 1024, below a hundredth of a pixel.
    for _ in 0..10 {
        let mid = 0.5 * (lo + hi);
        if ratio_at(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Relative blur of `frame` (at the reference's brightness) against `fref`'s reference over
/// the background blocks `inlier` (those the brightness fit kept): σ > 0 when the frame is
/// the blurrier (blur the reference by σ to match), σ < 0 when the reference is (blur the
/// frame by |σ|); 0 when the contrasts agree within `tol` (relative).
pub(crate) fn relative_blur_px(
    fref: &FieldReference,
    frame: ArrayView2<f32>,
    inlier: &[bool],
    tol: f64,
) -> f64 {
    let blocks: Vec<usize> = (0..inlier.len()).filter(|&i| inlier[i]).collect();
    if blocks.len() < 6 {
        return 0.0;
    }
    let fstats = block_stats(frame, &fref.blocks);
    let r = contrast_ratio(&fstats, &fref.stats, &blocks);
    if (r - 1.0).abs() <= tol {
        return 0.0;
    }
    if r < 1.0 {
        sigma_for_ratio(fref.image.view(), &fref.stats, fref, &blocks, r)
    } else {
        -sigma_for_ratio(frame, &fstats, fref, &blocks, 1.0 / r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldParams;

    /// A random dot pattern (σ_d 0.9 px, 0.12 dots/px², as the simulator's backgrounds), from
    /// a fixed linear congruential sequence.
    fn dots(w: usize, h: usize, seed: u64) -> Array2<f32> {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let n = (0.12 * (w * h) as f64) as usize;
        let pts: Vec<(f64, f64)> = (0..n).map(|_| (next() * w as f64, next() * h as f64)).collect();
        let mut img = Array2::<f32>::from_elem((h, w), 0.1);
        let sd = 0.9f64;
        for &(x, y) in &pts {
            let (u0, v0) = ((x - 4.0).max(0.0) as usize, (y - 4.0).max(0.0) as usize);
            for v in v0..((y + 4.0) as usize).min(h) {
                for u in u0..((x + 4.0) as usize).min(w) {
                    let d2 = (u as f64 - x).powi(2) + (v as f64 - y).powi(2);
                    img[[v, u]] += (0.3 * (-d2 / (2.0 * sd * sd)).exp()) as f32;
                }
            }
        }
        img
    }

    fn reference(img: &Array2<f32>) -> FieldReference {
        let (h, w) = img.dim();
        let c = [(w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0];
        FieldReference::new("cam", img.view(), c, (0, 0, 0, 0), &FieldParams::default())
    }

    /// The σ found reproduces the blur applied: blurring the reference by it gives the frame's
    /// contrast, and the sign says which side is the blurrier.
    #[test]
    fn the_blur_applied_is_found_with_its_sign() {
        let img = dots(256, 192, 7);
        let fref = reference(&img);
        let all = vec![true; fref.blocks.len()];
        for sigma in [0.4, 0.7, 1.2] {
            let frame = gaussian_blur(img.view(), sigma);
            let got = relative_blur_px(&fref, frame.view(), &all, 0.01);
            assert!((got - sigma).abs() < 0.02, "σ {sigma}: found {got}");
            // The reference blurred, the frame sharp: the same σ with the other sign.
            let fref_b = reference(&frame);
            let got = relative_blur_px(&fref_b, img.view(), &all, 0.01);
            assert!((got + sigma).abs() < 0.05, "σ −{sigma}: found {got}");
        }
        assert_eq!(relative_blur_px(&fref, img.view(), &all, 0.01), 0.0);
    }

    /// The kernel's variance is σ², also where a Gaussian sampled at σ falls short.
    #[test]
    fn the_kernel_has_the_variance_asked_for() {
        for sigma in [0.15, 0.3, 0.5, 0.7, 1.5] {
            let k = gaussian_kernel(sigma);
            let sum = k[0] as f64 + 2.0 * k[1..].iter().map(|&x| x as f64).sum::<f64>();
            let var = 2.0 * k.iter().enumerate().map(|(i, &x)| (i * i) as f64 * x as f64).sum::<f64>();
            assert!((sum - 1.0).abs() < 1e-6, "σ {sigma}: sum {sum}");
            assert!((var.sqrt() / sigma - 1.0).abs() < 0.01, "σ {sigma}: kernel σ {}", var.sqrt());
        }
    }

    /// A shifted frame (texture moved, not blurred) reports no blur beyond the dead band.
    #[test]
    fn a_shift_is_not_a_blur() {
        let img = dots(256, 192, 11);
        let fref = reference(&img);
        let all = vec![true; fref.blocks.len()];
        let shifted = Array2::from_shape_fn(img.dim(), |(v, u)| img[[v, u.saturating_sub(3)]]);
        let got = relative_blur_px(&fref, shifted.view(), &all, 0.03);
        assert!(got.abs() < 0.15, "{got}");
    }
}
