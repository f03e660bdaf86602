//! What must be refused. A correction is only as good as the model behind it: sub-pixel
//! motion, a smooth gain, a masked minority of the image. Beyond that the frame is not
//! corrected but named:
//!
//! - `camera_moved`: the fitted motion reaches [`super::FieldParams::max_motion_px`] or
//!   [`super::FieldParams::max_roll_deg`] (the reference no longer holds for this camera: the rig's
//!   geometry and the background's calibration moved with it), or the flow lost the background
//!   and a coarse search finds it again at a large shift;
//! - `frames_swapped`: the frame's background is another camera's (cabled to the wrong port,
//!   files mixed up): the frame matches that camera's reference far better than its own;
//! - `texture_lost`: most of the image no longer matches the reference at all.
//!
//! The coarse checks compare 4×4-binned images by normalised cross-correlation, which a
//! plume's sub-pixel displacements and a sub-pixel motion hardly change, but a different
//! background pattern decorrelates completely.

use ndarray::{Array2, ArrayView2};

/// Binning factor of the coarse comparison.
pub const BIN: usize = 4;

/// `img` averaged over `BIN × BIN` blocks (trailing pixels dropped).
pub fn binned(img: ArrayView2<f32>) -> Array2<f32> {
    let (h, w) = img.dim();
    let (bh, bw) = (h / BIN, w / BIN);
    let mut out = Array2::<f32>::zeros((bh, bw));
    for v in 0..bh * BIN {
        for u in 0..bw * BIN {
            out[[v / BIN, u / BIN]] += img[[v, u]];
        }
    }
    out.mapv_inplace(|x| x / (BIN * BIN) as f32);
    out
}

/// Normalised cross-correlation of `a(q)` and `b(q + shift)` over the overlap (binned px);
/// 0 when the overlap is under a quarter of the image or flat.
pub(crate) fn shifted_ncc(a: ArrayView2<f32>, b: ArrayView2<f32>, shift: (isize, isize)) -> f64 {
    let (h, w) = a.dim();
    let (su, sv) = shift;
    let u0 = 0.max(-su) as usize;
    let u1 = (w as isize).min(w as isize - su).max(0) as usize;
    let v0 = 0.max(-sv) as usize;
    let v1 = (h as isize).min(h as isize - sv).max(0) as usize;
    if u1 <= u0 || v1 <= v0 || (u1 - u0) * (v1 - v0) * 4 < w * h {
        return 0.0;
    }
    let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for v in v0..v1 {
        for u in u0..u1 {
            let x = a[[v, u]] as f64;
            let y = b[[(v as isize + sv) as usize, (u as isize + su) as usize]] as f64;
            sa += x;
            sb += y;
            saa += x * x;
            sbb += y * y;
            sab += x * y;
        }
    }
    let n = ((u1 - u0) * (v1 - v0)) as f64;
    let va = saa - sa * sa / n;
    let vb = sbb - sb * sb / n;
    if !(va > 0.0 && vb > 0.0) {
        return 0.0;
    }
    (sab - sa * sb / n) / (va * vb).sqrt()
}

/// The binned shift (within ±`reach` binned px) that best matches `b` to `a`, and its
/// correlation: an exhaustive search (it runs only for a frame that lost its background).
pub(crate) fn coarse_search(a: ArrayView2<f32>, b: ArrayView2<f32>, reach: isize) -> ((isize, isize), f64) {
    let mut best = ((0, 0), shifted_ncc(a, b, (0, 0)));
    for sv in -reach..=reach {
        for su in -reach..=reach {
            let c = shifted_ncc(a, b, (su, sv));
            if c > best.1 {
                best = ((su, sv), c);
            }
        }
    }
    best
}

/// `b` rotated back by `roll_deg` about its centre, `out(q) = b(R(roll)(q − c) + c)`
/// (bilinear, edges replicated): a frame whose content was rolled by `roll_deg` comes back
/// upright.
pub(crate) fn unrolled(b: ArrayView2<f32>, roll_deg: f64) -> Array2<f32> {
    let (h, w) = b.dim();
    let (cu, cv) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let (sn, cs) = roll_deg.to_radians().sin_cos();
    Array2::from_shape_fn((h, w), |(v, u)| {
        let (x, y) = (u as f64 - cu, v as f64 - cv);
        let (pu, pv) = (
            (cs * x - sn * y + cu).clamp(0.0, w as f64 - 1.0),
            (sn * x + cs * y + cv).clamp(0.0, h as f64 - 1.0),
        );
        let (u0, v0) = (pu.floor() as usize, pv.floor() as usize);
        let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
        let (fu, fv) = (pu - u0 as f64, pv - v0 as f64);
        let top = b[[v0, u0]] as f64 * (1.0 - fu) + b[[v0, u1]] as f64 * fu;
        let bottom = b[[v1, u0]] as f64 * (1.0 - fu) + b[[v1, u1]] as f64 * fu;
        (top * (1.0 - fv) + bottom * fv) as f32
    })
}

/// [`coarse_search`] over rolls too: the frame unrolled by each of `rolls_deg` in turn.
/// Returns the best binned shift, its correlation and the roll (°). A knock turns a camera
/// as well as shifting it; 2° moves the corners of a 640-px image by 11 px, enough to
/// decorrelate a shift-only search.
pub(crate) fn coarse_search_rolled(
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    reach: isize,
    rolls_deg: &[f64],
) -> ((isize, isize), f64, f64) {
    let (s, c) = coarse_search(a, b, reach);
    let mut best = (s, c, 0.0);
    for &r in rolls_deg {
        let (s, c) = coarse_search(a, unrolled(b, r).view(), reach);
        if c > best.1 {
            best = (s, c, r);
        }
    }
    best
}

/// A binned correlation at which two images show the same background.
pub const SAME_BACKGROUND: f64 = 0.5;

#[cfg(test)]
mod tests {
    use super::super::photometry::tests::{texture, texture_seeded};
    use super::*;

    #[test]
    fn the_coarse_search_finds_a_large_shift_and_tells_backgrounds_apart() {
        let big = texture(360, 280);
        let a = big.slice(ndarray::s![20..260, 20..340]).to_owned();
        // Content at q of a is at q + (24, −12) in b.
        let b = big.slice(ndarray::s![32..272, 0..320]).to_owned();
        let (ab, bb) = (binned(a.view()), binned(b.view()));
        let (s, c) = coarse_search(ab.view(), bb.view(), 10);
        assert_eq!(s, (5, -3), "{c}");
        assert!(c > 0.9, "{c}");
        let other = texture_seeded(320, 240, 3);
        let c_other = shifted_ncc(ab.view(), binned(other.view()).view(), (0, 0));
        let c_self = shifted_ncc(ab.view(), ab.view(), (0, 0));
        assert!((c_self - 1.0).abs() < 1e-9);
        assert!(c_other < SAME_BACKGROUND, "{c_other}");
    }
}
