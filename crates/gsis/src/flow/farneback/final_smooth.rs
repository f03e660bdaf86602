//! The gated final smoothing of the Farnebäck flow: smoothed versions of the flow replace it
//! wherever their difference from it is noise, not bias (a multi-scale, multi-direction form of
//! the intersection of confidence intervals), which lowers the random error of sensor noise
//! where the field is smooth and leaves a plume's curved core alone.

use rayon::prelude::*;

use super::super::filters::{
    bilinear_taps, gaussian_half, lerp_row, mix_rows, resize_bilinear, smooth, Plane,
};
use super::{FarnebackParams, FlowPlanes};

/// The axis steps' test noise in units of the fine noise (see [`final_smoothing`]): measured
/// 9.6 along u (after the isotropic steps) and 6.0 along v (after that) on noisy 8-bit
/// translations at σ 48 px; one value between them for both.
const AXIS_GAIN: f32 = 8.0;

/// Coarsening of the axis steps along their axis (σ 48 px is 6 px of that grid).
const AXIS_COARSEN: usize = 8;

/// The axis steps assume a least test noise of this fraction of `final_floor_px`: on a clean
/// linear field (a rotation) their long kernels' edge bias would otherwise pass.
const AXIS_FLOOR: f32 = 0.25;

/// One smoothing step: σ along u and v (0: not along that axis), coarsening factor along each
/// smoothed axis, the test noise in units of the fine noise, and the floor's fraction.
struct Step {
    sx_px: f64,
    sy_px: f64,
    coarsen: usize,
    gain: f32,
    floor: f32,
}

/// Smooths `f` in gated steps: isotropic at `final_smooth_px / 2`, then at `final_smooth_px`,
/// then (with `final_axis_px`) along u alone and along v alone. A step's smoothed flow replaces
/// the current one where the local RMS (or, with `final_test_rms_px` 0, the value) of their
/// difference averaged over `final_test_px` is under `final_gate` standard deviations of that
/// statistic for noise, fading out to twice it: below, the difference is noise; above, it is
/// the smoothing's bias where the field curves. A plume varies slowly along its axis, so where
/// the isotropic steps are refused across its core the step along its axis still passes.
pub(super) fn final_smoothing(f: &mut FlowPlanes, p: &FarnebackParams) {
    let iso = |sigma: f64, coarsen, gain| Step { sx_px: sigma, sy_px: sigma, coarsen, gain, floor: 1.0 };
    let mut steps = vec![iso(0.5 * p.final_smooth_px, 2, 3.9), iso(p.final_smooth_px, 4, 7.9)];
    if p.final_axis_px > 0.0 {
        let a = p.final_axis_px;
        steps.push(Step { sx_px: a, sy_px: 0.0, coarsen: AXIS_COARSEN, gain: AXIS_GAIN, floor: AXIS_FLOOR });
        steps.push(Step { sx_px: 0.0, sy_px: a, coarsen: AXIS_COARSEN, gain: AXIS_GAIN, floor: AXIS_FLOOR });
    }
    // The noise level of the flow, from its finest-scale content (which no smooth field has,
    // however much of the frame a plume covers); each step's test noise is a fixed multiple of
    // it, set by the estimator's noise spectrum (measured on noisy 8-bit translations with the
    // default window: 3.9 and 7.9 for the isotropic steps).
    // It is measured on the first step's input, side by side with that step's smoothing.
    let mut fine = None;
    for st in &steps {
        gated_step(f, st, &mut fine, p);
    }
}

/// One gated step, its test computed on the step's coarse grid; `fine` is the fine noise,
/// measured here on the first call.
fn gated_step(f: &mut FlowPlanes, st: &Step, fine: &mut Option<f32>, p: &FarnebackParams) {
    let (w, h) = (f.u.w, f.u.h);
    let (wc, hc) = (
        if st.sx_px > 0.0 { w.div_ceil(st.coarsen).max(1) } else { w },
        if st.sy_px > 0.0 { h.div_ceil(st.coarsen).max(1) } else { h },
    );
    let (su, sv) = (wc as f64 / w as f64, hc as f64 / h as f64);
    let kernel = |sigma_px: f64| half(sigma_px * su, sigma_px * sv);
    let (kx, ky) = half(st.sx_px * su, st.sy_px * sv);
    // The two components are independent: side by side, which keeps both cores busy on the
    // small coarse planes.
    let (((lo_u, sm_u), (lo_v, sm_v)), noise) = rayon::join(
        || {
            rayon::join(
                || smooth_on(&f.u, wc, hc, &kx, &ky, p.final_order),
                || smooth_on(&f.v, wc, hc, &kx, &ky, p.final_order),
            )
        },
        || fine.is_none().then(|| fine_noise(f)),
    );
    let fine = *fine.get_or_insert_with(|| noise.unwrap_or(0.0));
    let mut alpha = Plane { w: wc, h: hc, data: vec![1.0; wc * hc] };
    if p.final_gate > 0.0 {
        // The test statistic: the difference averaged over `final_test_px`, so that a smooth
        // bias stands out of the (finer-grained) noise.
        let (tx, ty) = kernel(p.final_test_px);
        let diff = |sm: &Plane, lo: &Plane| Plane {
            w: wc,
            h: hc,
            data: sm.data.iter().zip(&lo.data).map(|(a, b)| a - b).collect(),
        };
        let (tu, tv) = rayon::join(
            || smoothed(&diff(&sm_u, &lo_u), &tx, &ty),
            || smoothed(&diff(&sm_v, &lo_v), &tx, &ty),
        );
        let mut r =
            Plane { w: wc, h: hc, data: tu.data.iter().zip(&tv.data).map(|(a, b)| a.hypot(*b)).collect() };
        // Where the smoothing's bias changes sign across the field (the negative lobes of the
        // quadratic-passing kernel over a plume), the averaged difference passes through zero
        // and would pass the test on a narrow band of biased pixels; its local RMS does not.
        if p.final_test_rms_px > 0.0 {
            let (rx, ry) = kernel(p.final_test_rms_px);
            r.data.iter_mut().for_each(|x| *x *= *x);
            r = smoothed(&r, &rx, &ry);
            r.data.iter_mut().for_each(|x| *x = x.max(0.0).sqrt());
        }
        let sd = (st.gain * fine).max(p.final_floor_px as f32 * st.floor);
        let inv = 1.0 / (p.final_gate as f32 * sd * std::f32::consts::SQRT_2).max(1e-12);
        alpha.data.iter_mut().zip(&r.data).for_each(|(a, &r)| *a = (2.0 - r * inv).clamp(0.0, 1.0));
    }
    blend_upsampled(f, [&sm_u, &sm_v, &alpha]);
}

/// `f ← f + α·(s − f)` per component, with the smoothed components `s` and the weight `α`
/// brought from the step's grid to `f`'s by [`resize_bilinear`]'s two passes: each coarse row
/// interpolated along x once, then every output row mixed from two of those and blended at
/// once (the same bits as resampling the three planes whole, without the full-size planes).
fn blend_upsampled(f: &mut FlowPlanes, planes: [&Plane; 3]) {
    let (w, h) = (f.u.w, f.u.h);
    let (wc, hc) = (planes[0].w, planes[0].h);
    let same = (wc, hc) == (w, h);
    let (cols, rows) = (bilinear_taps(wc, w), bilinear_taps(hc, h));
    let along: Vec<Plane> = if same {
        Vec::new()
    } else {
        planes
            .iter()
            .map(|pl| {
                let mut a = Plane::zeros(w, hc);
                a.data.par_chunks_mut(w).zip(pl.data.par_chunks(wc)).for_each(|(o, r)| lerp_row(r, &cols, o));
                a
            })
            .collect()
    };
    f.u.data.par_chunks_mut(w).zip(f.v.data.par_chunks_mut(w)).zip(&rows).enumerate().for_each_init(
        || vec![0.0f32; 3 * w],
        |buf, (v, ((fu, fv), &(y0, y1, fy)))| {
            for (k, line) in buf.chunks_mut(w).enumerate() {
                if same {
                    line.copy_from_slice(&planes[k].data[v * w..(v + 1) * w]);
                } else {
                    let a = &along[k].data;
                    mix_rows(&a[y0 * w..(y0 + 1) * w], &a[y1 * w..(y1 + 1) * w], fy, line);
                }
            }
            let (s_u, rest) = buf.split_at(w);
            let (s_v, al) = rest.split_at(w);
            blend_row(fu, fv, s_u, s_v, al);
        },
    );
}

crate::simd::dispatch!(
    /// `f ← f + α·(s − f)` along one row of both components, in the CPU's widest lanes (the
    /// same bits).
    fn blend_row(fu: &mut [f32], fv: &mut [f32], s_u: &[f32], s_v: &[f32], al: &[f32]) {
        let w = fu.len();
        let (fv, s_u, s_v, al) = (&mut fv[..w], &s_u[..w], &s_v[..w], &al[..w]);
        for u in 0..w {
            fu[u] += al[u] * (s_u[u] - fu[u]);
            fv[u] += al[u] * (s_v[u] - fv[u]);
        }
    }
);

/// Gaussian half kernels of σ `sx` and `sy` (coarse pixels; 0: the identity).
fn half(sx: f64, sy: f64) -> (Vec<f32>, Vec<f32>) {
    let k = |s: f64| if s > 0.0 { gaussian_half(s, (3.5 * s).ceil() as usize) } else { vec![1.0] };
    (k(sx), k(sy))
}

/// `pl` brought to `wc × hc` (anti-alias σ = (1/s − 1)/2 per coarsened axis, as the pyramid)
/// and, on that grid, smoothed by `kx ⊗ ky` (order 2: `1 − (1 − G)² = 2G − G∗G`, which passes
/// quadratic fields): returns (coarse, smoothed). An axis not smoothed keeps full resolution,
/// so a field that curves across it is not biased by the resampling.
fn smooth_on(pl: &Plane, wc: usize, hc: usize, kx: &[f32], ky: &[f32], order: usize) -> (Plane, Plane) {
    let (w, h) = (pl.w, pl.h);
    let lo = if (wc, hc) == (w, h) {
        pl.clone()
    } else {
        let aa = |n: usize, nc: usize| {
            let sigma = (n as f64 / nc as f64 - 1.0) * 0.5;
            if sigma > 0.0 {
                gaussian_half(sigma, (3.0 * sigma).ceil() as usize)
            } else {
                vec![1.0]
            }
        };
        let (mut out, mut tmp) = (Plane::zeros(w, h), Plane::zeros(w, h));
        smooth(pl, &mut out, &aa(w, wc), &aa(h, hc), &mut tmp);
        resize_bilinear(&out, wc, hc)
    };
    let mut a = smoothed(&lo, kx, ky);
    if order >= 2 {
        let b = smoothed(&a, kx, ky);
        a.data.iter_mut().zip(&b.data).for_each(|(x, y)| *x = 2.0 * *x - y);
    }
    (lo, a)
}

/// `pl` smoothed by `kx ⊗ ky`, edges replicated.
fn smoothed(pl: &Plane, kx: &[f32], ky: &[f32]) -> Plane {
    let (mut out, mut tmp) = (Plane::zeros(pl.w, pl.h), Plane::zeros(pl.w, pl.h));
    smooth(pl, &mut out, kx, ky, &mut tmp);
    out
}

/// Robust σ of the flow's finest-scale content `f − box₃(f)` (both components pooled), pixels:
/// on any smooth field this is noise only.
fn fine_noise(f: &FlowPlanes) -> f32 {
    let (w, h) = (f.u.w, f.u.h);
    let mut d = Vec::new();
    for pl in [&f.u, &f.v] {
        for y in (1..h.saturating_sub(1)).step_by(2) {
            for x in (1..w.saturating_sub(1)).step_by(2) {
                let mut m = 0.0;
                for j in y - 1..=y + 1 {
                    m += pl.data[j * w + x - 1] + pl.data[j * w + x] + pl.data[j * w + x + 1];
                }
                d.push((pl.data[y * w + x] - m / 9.0).abs());
            }
        }
    }
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    1.4826 * *d.select_nth_unstable_by(mid, f32::total_cmp).1
}
