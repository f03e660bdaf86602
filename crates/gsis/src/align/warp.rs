//! Applying an alignment to a camera's fields (docs/dataset.md section 5): resampling by the inverse
//! of `q = scale·R(a)·(x − c) + c + shift_px` and turning the vectors, `w_al(q) = scale·R(a)·w_raw(x)`.

use ndarray::{Array2, Array3, ArrayView2, ArrayView3};
use rayon::prelude::*;

use super::Alignment;
use crate::align::{Error, Result};

/// Bilinear sample of channel `k` of `a` (H, W, K) at `(u, v)`, the position clamped into the
/// image (aligned pixels that map outside the raw image take the nearest edge value).
fn bilinear(a: &ArrayView3<f32>, k: usize, u: f64, v: f64) -> f64 {
    let (h, w, _) = a.dim();
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (u0, v0) =
        ((u.floor() as usize).min(w.saturating_sub(2)), (v.floor() as usize).min(h.saturating_sub(2)));
    let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
    let (fu, fv) = (u - u0 as f64, v - v0 as f64);
    let top = a[[v0, u0, k]] as f64 * (1.0 - fu) + a[[v0, u1, k]] as f64 * fu;
    let bot = a[[v1, u0, k]] as f64 * (1.0 - fu) + a[[v1, u1, k]] as f64 * fu;
    top * (1.0 - fv) + bot * fv
}

/// The aligned displacement `(H, W, 2)` from the raw one (same size): at each aligned pixel
/// `q`, `w_al(q) = scale·R(a)·w_raw(x)` with `x` the raw position of `q`, `w_raw` interpolated
/// bilinearly; positions outside the raw image take the nearest edge value.
pub fn apply_to_displacement(w_raw: ArrayView3<f32>, al: &Alignment) -> Result<Array3<f32>> {
    Ok(apply_to_displacements(&[w_raw], al)?.pop().expect("one field in, one out"))
}

/// [`apply_to_displacement`] of several fields of one camera (all `(H, W, 2)`, e.g. `w` and
/// `w_ray`) in one pass: the raw position and the interpolation weights of each aligned pixel
/// are computed once for all of them.
pub fn apply_to_displacements(fields: &[ArrayView3<f32>], al: &Alignment) -> Result<Vec<Array3<f32>>> {
    let Some(first) = fields.first() else { return Ok(Vec::new()) };
    let (h, w, _) = first.dim();
    for f in fields {
        let (fh, fw, k) = f.dim();
        if k != 2 || h < 2 || w < 2 || (fh, fw) != (h, w) {
            return Err(Error::Shape {
                what: format!("displacement of {}", al.camera),
                expected: vec![h, w, 2],
                found: vec![fh, fw, k],
            });
        }
    }
    let (s, c) = al.rotation_deg.to_radians().sin_cos();
    // The inverse map is affine: x = M·(q − c − shift)/scale + c, M = R(−a).
    let [cu, cv] = al.centre_px;
    let (m00, m01, m10, m11) = (c / al.scale, s / al.scale, -s / al.scale, c / al.scale);
    let (ou, ov) = (cu + al.shift_px[0], cv + al.shift_px[1]);
    let raws: Vec<_> = fields.iter().map(|f| f.as_standard_layout()).collect();
    let srcs: Vec<&[f32]> = raws.iter().map(|r| r.as_slice().expect("standard layout")).collect();
    let (rot_a, rot_b) = ((al.scale * c) as f32, (al.scale * s) as f32);
    let mut outs: Vec<Array3<f32>> = fields.iter().map(|_| Array3::<f32>::zeros((h, w, 2))).collect();
    // Rows in parallel; each row computes its pixels' taps once and applies them to every field.
    let mut rows: Vec<Vec<&mut [f32]>> = (0..h).map(|_| Vec::with_capacity(fields.len())).collect();
    for out in outs.iter_mut() {
        let dst = out.as_slice_mut().expect("fresh array");
        for (v, row) in dst.chunks_mut(2 * w).enumerate() {
            rows[v].push(row);
        }
    }
    let map =
        InverseMap { m: [m00, m01, m10, m11], centre: [cu, cv], origin: [ou, ov], rot: [rot_a, rot_b], w, h };
    rows.par_iter_mut().enumerate().for_each_init(
        || (vec![0usize; w], vec![0.0f32; w], vec![0.0f32; w]),
        |(idx, fu, fv), (v, dsts)| {
            aligned_row(&map, v, &srcs, &mut dsts[..], idx, fu, fv);
        },
    );
    Ok(outs)
}

/// The inverse map of [`apply_to_displacements`]: `x = M·(q − origin) + centre`, and the vector
/// turn `scale·R(a)` as `(cos, sin)·scale`.
struct InverseMap {
    m: [f64; 4],
    centre: [f64; 2],
    origin: [f64; 2],
    rot: [f32; 2],
    w: usize,
    h: usize,
}

crate::simd::dispatch!(
    /// Aligned row `v` of every field (`srcs` → `dsts`): each pixel's raw position and bilinear
    /// weights (into the scratch `idx`, `fu`, `fv`) once, then applied to every field. Compiled
    /// for the CPU's widest lanes (the same arithmetic: the same bits).
    fn aligned_row(
        map: &InverseMap,
        v: usize,
        srcs: &[&[f32]],
        dsts: &mut [&mut [f32]],
        idx: &mut [usize],
        fu: &mut [f32],
        fv: &mut [f32],
    ) {
        let (w, h) = (map.w, map.h);
        let [m00, m01, m10, m11] = map.m;
        let [cu, cv] = map.centre;
        let [ou, ov] = map.origin;
        let [rot_a, rot_b] = map.rot;
        let (wm, hm) = ((w - 1) as f64, (h - 1) as f64);
        let (idx, fu, fv) = (&mut idx[..w], &mut fu[..w], &mut fv[..w]);
        let dv = v as f64 - ov;
        for u in 0..w {
            let du = u as f64 - ou;
            let x = (m00 * du + m01 * dv + cu).clamp(0.0, wm);
            let y = (m10 * du + m11 * dv + cv).clamp(0.0, hm);
            let (u0, v0) = ((x as usize).min(w - 2), (y as usize).min(h - 2));
            idx[u] = 2 * (v0 * w + u0);
            fu[u] = (x - u0 as f64) as f32;
            fv[u] = (y - v0 as f64) as f32;
        }
        for (src, row) in srcs.iter().zip(dsts.iter_mut()) {
            for u in 0..w {
                let (i00, fu, fv) = (idx[u], fu[u], fv[u]);
                let i10 = i00 + 2 * w;
                let lerp = |k: usize| {
                    let top = src[i00 + k] + (src[i00 + 2 + k] - src[i00 + k]) * fu;
                    let bot = src[i10 + k] + (src[i10 + 2 + k] - src[i10 + k]) * fu;
                    top + (bot - top) * fv
                };
                let (a, b) = (lerp(0), lerp(1));
                row[2 * u] = rot_a * a - rot_b * b;
                row[2 * u + 1] = rot_b * a + rot_a * b;
            }
        }
    }
);

/// A scalar image `(H, W)` carried to the aligned frame (resampled, no vector turn), e.g. to
/// align reference and flow images before the displacement is measured.
pub fn apply_to_image(image: ArrayView2<f32>, al: &Alignment) -> Array2<f32> {
    let (h, w) = image.dim();
    let view = image.to_shape((h, w, 1)).expect("(H, W) reshapes to (H, W, 1)");
    let view = view.view();
    let mut out = Array2::<f32>::zeros((h, w));
    if h < 2 || w < 2 {
        return image.to_owned();
    }
    for v in 0..h {
        for u in 0..w {
            let [x, y] = al.aligned_to_raw([u as f64, v as f64]);
            out[[v, u]] = bilinear(&view, 0, x, y) as f32;
        }
    }
    out
}
