//! Brightness between reference and frame: exposure (auto-exposure, aperture), daylight and its
//! gradient across the background change the frame's counts by a smooth factor `g(u, v)`.
//! A displacement leaves a block's mean brightness unchanged (the texture only moves), so the
//! ratio of block means, frame over reference, measures `g` wherever the frame still shows the
//! background; a quadratic `g(u, v)` is fitted to it by iteratively reweighted least squares
//! (Tukey's biweight: occluders and shadows are outliers) and the frame divided by it.
//! Blocks whose contrast collapsed (dark, saturated, featureless) are flagged unusable.

use ndarray::{Array2, ArrayView2};

use super::{block_stats, median, solve_dense, tukey, FieldParams, FieldReference};

/// Terms of the gain polynomial in normalised coordinates `x = (u − u_c)/W`, `y = (v − v_c)/H`.
const TERMS: usize = 6;

fn terms(x: f64, y: f64) -> [f64; TERMS] {
    [1.0, x, y, x * x, x * y, y * y]
}

/// The fitted brightness change of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Photometry {
    /// Coefficients of `g` over [`terms`].
    coeffs: [f64; TERMS],
    centre_px: [f64; 2],
    size: (usize, usize),
    /// Frame mean brightness over the reference's over the usable blocks (docs/dataset.md
    /// section 8 `gain`).
    pub gain: f64,
    /// Per block, whether its contrast collapsed (dark, saturated, featureless).
    pub unusable: Vec<bool>,
    /// Per block, whether it took part in the fit (an inlier of the background).
    pub inlier: Vec<bool>,
}

impl Photometry {
    /// `g` at pixel `(u, v)`.
    pub(crate) fn gain_at(&self, u: f64, v: f64) -> f64 {
        let (w, h) = self.size;
        let t = terms((u - self.centre_px[0]) / w as f64, (v - self.centre_px[1]) / h as f64);
        t.iter().zip(&self.coeffs).map(|(a, b)| a * b).sum()
    }

    /// Whether `g` stays within `tol` of 1 over the whole image (the four corners and the
    /// centre bound a quadratic's excursion closely enough for this test).
    pub(crate) fn is_identity(&self, tol: f64) -> bool {
        let (w, h) = self.size;
        let (wf, hf) = (w as f64 - 1.0, h as f64 - 1.0);
        let pts = [
            [0.0, 0.0],
            [wf, 0.0],
            [0.0, hf],
            [wf, hf],
            [wf / 2.0, hf / 2.0],
            [wf / 2.0, 0.0],
            [0.0, hf / 2.0],
        ];
        pts.iter().all(|p| (self.gain_at(p[0], p[1]) - 1.0).abs() < tol)
    }

    /// The frame divided by `g`: the reference's brightness.
    pub(crate) fn normalise(&self, frame: ArrayView2<f32>) -> Array2<f32> {
        let (h, w) = frame.dim();
        let mut out = Array2::<f32>::zeros((h, w));
        for v in 0..h {
            // g is quadratic in u along a row: evaluated per pixel, it is a handful of flops.
            for u in 0..w {
                let g = self.gain_at(u as f64, v as f64).max(1e-6);
                out[[v, u]] = (frame[[v, u]] as f64 / g) as f32;
            }
        }
        out
    }
}

/// Fits the brightness change of `frame` against `fref`'s reference.
pub fn fit(fref: &FieldReference, frame: ArrayView2<f32>, params: &FieldParams) -> Photometry {
    let blocks = &fref.blocks;
    let fstats = block_stats(frame, blocks);
    let n = blocks.len();
    // A block of the reference without contrast or light says nothing.
    let sd_ref_med = median(&mut fref.stats.iter().map(|s| s.1).collect::<Vec<_>>());
    let informative: Vec<bool> =
        fref.stats.iter().map(|&(m, sd)| m > 0.0 && sd > 0.05 * sd_ref_med).collect();
    let ratio: Vec<f64> =
        (0..n).map(|i| if informative[i] { fstats[i].0 / fref.stats[i].0 } else { f64::NAN }).collect();
    let g0 = median(&mut ratio.iter().copied().filter(|r| r.is_finite()).collect::<Vec<_>>());
    let g0 = if g0 > 0.0 { g0 } else { 1.0 };
    // Contrast collapse against the overall gain: the frame there cannot be tracked.
    let unusable: Vec<bool> =
        (0..n).map(|i| informative[i] && fstats[i].1 < params.min_contrast * g0 * fref.stats[i].1).collect();
    let (w, h) = (blocks.w, blocks.h);
    let c = fref.centre_px;
    let xy: Vec<[f64; TERMS]> = (0..n)
        .map(|i| {
            let p = blocks.centre(i % blocks.nu, i / blocks.nu);
            terms((p[0] - c[0]) / w as f64, (p[1] - c[1]) / h as f64)
        })
        .collect();
    let candidate: Vec<bool> =
        (0..n).map(|i| informative[i] && !unusable[i] && ratio[i].is_finite()).collect();
    let mut coeffs = [g0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut weight: Vec<f64> = candidate.iter().map(|&k| if k { 1.0 } else { 0.0 }).collect();
    for _ in 0..8 {
        let resid: Vec<f64> =
            (0..n).map(|i| ratio[i] - xy[i].iter().zip(&coeffs).map(|(a, b)| a * b).sum::<f64>()).collect();
        let mut abs: Vec<f64> = (0..n).filter(|&i| candidate[i]).map(|i| resid[i].abs()).collect();
        // Scale from the median absolute residual, floored at 0.1 % of the gain (block means
        // of a clean frame agree to about that).
        let sigma = (1.4826 * median(&mut abs)).max(1e-3 * g0);
        for i in 0..n {
            weight[i] = if candidate[i] { tukey(resid[i], 4.685 * sigma) } else { 0.0 };
        }
        let mut a = vec![0.0; TERMS * TERMS];
        let mut b = vec![0.0; TERMS];
        for i in 0..n {
            if weight[i] == 0.0 {
                continue;
            }
            for r in 0..TERMS {
                b[r] += weight[i] * xy[i][r] * ratio[i];
                for s in 0..TERMS {
                    a[r * TERMS + s] += weight[i] * xy[i][r] * xy[i][s];
                }
            }
        }
        match solve_dense(a, b) {
            Some(x) => coeffs.copy_from_slice(&x),
            None => break,
        }
    }
    let inlier: Vec<bool> = weight.iter().map(|&x| x > 0.0).collect();
    let (mut sf, mut sr) = (0.0, 0.0);
    for i in 0..n {
        if inlier[i] {
            sf += fstats[i].0;
            sr += fref.stats[i].0;
        }
    }
    let gain = if sr > 0.0 { sf / sr } else { g0 };
    Photometry { coeffs, centre_px: c, size: (w, h), gain, unusable, inlier }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A textured reference: a sum of incommensurate sinusoids and a hash, 40 ± 20 counts.
    pub(crate) fn texture(w: usize, h: usize) -> Array2<f32> {
        texture_seeded(w, h, 0)
    }

    /// [`texture`] of another pattern for each `seed`.
    pub(crate) fn texture_seeded(w: usize, h: usize, seed: usize) -> Array2<f32> {
        let k = 1.0 + 0.37 * seed as f64;
        Array2::from_shape_fn((h, w), |(v, u)| {
            let (x, y) = (u as f64, v as f64);
            let s = (0.9 * k * x + 0.3 * y).sin()
                + (0.7 * y - 0.2 * k * x).sin()
                + (1.3 * x).cos() * (1.1 * k * y).sin();
            let hash = ((u * 7919 + v * 104_729 + seed * 7) % 1013) as f64 / 1013.0 - 0.5;
            // Cells of 5 px with a pseudo-random level: structure at every scale, no period.
            let cell = ((u / 5) as u64 * 2_654_435_761) ^ (((v / 5) as u64 + 97 * seed as u64) * 40_503);
            let coarse = ((cell.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) % 1000) as f64 / 1000.0 - 0.5;
            (100.0 + 12.0 * s + 15.0 * hash + 25.0 * coarse) as f32
        })
    }

    #[test]
    fn gain_and_ramp_are_recovered_and_a_dark_body_is_flagged() {
        let (w, h) = (320, 240);
        let r = texture(w, h);
        let fref = FieldReference::new(
            "c",
            r.view(),
            [(w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0],
            (0, w, 0, h),
            &FieldParams::default(),
        );
        // Exposure ×1.2 and an illumination ramp 0.85 → 1.15 across u; a dark body (counts 3,
        // flat) over the lower left quarter.
        let g = |u: usize| 1.2 * (0.85 + 0.3 * u as f64 / (w as f64 - 1.0));
        let mut f = Array2::from_shape_fn((h, w), |(v, u)| (r[[v, u]] as f64 * g(u)) as f32);
        for v in 3 * h / 4..h {
            for u in 0..w / 2 {
                f[[v, u]] = 3.0;
            }
        }
        let p = fit(&fref, f.view(), &FieldParams::default());
        for &(u, v) in &[(10usize, 10usize), (300, 20), (160, 120), (300, 200)] {
            let e = p.gain_at(u as f64, v as f64) / g(u) - 1.0;
            assert!(e.abs() < 2e-3, "({u}, {v}): {e}");
        }
        // The mean over the background: the ramp's mean over the unoccluded blocks, 1.2 × ≈1.0.
        assert!((p.gain / 1.2 - 1.0).abs() < 0.02, "{}", p.gain);
        let b = &fref.blocks;
        let body = b.of_pixel(40, h - 10);
        assert!(p.unusable[body] && !p.inlier[body]);
        assert!(!p.unusable[b.of_pixel(250, 30)]);
        let n = p.normalise(f.view());
        assert!((n[[100, 250]] - r[[100, 250]]).abs() < 0.2, "{} {}", n[[100, 250]], r[[100, 250]]);
        // A frame like its reference is the identity.
        let same = fit(&fref, r.view(), &FieldParams::default());
        assert!(same.is_identity(1e-6) && (same.gain - 1.0).abs() < 1e-9);
    }
}
