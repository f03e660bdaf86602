//! The camera's own motion between reference and frame. A camera that turns by a small angle
//! moves the whole image rigidly: the background texture's content at `q` in the reference is
//! found at `T(q) = A·(q − c) + c + t` in the frame (`c = (u_c, v_c)`; `A` a rotation by the
//! roll, times a scale and shear a change of focus or a tilt would add). Where no gas lies on
//! the ray the plume adds nothing, so the measured `w(q) = T(q) − q` there: `(A − I, t)` is
//! fitted to the block means of `w` over the background by iteratively reweighted least
//! squares (Tukey's biweight on the residual's length: the plume, occluders and the border
//! are outliers, with the scale from the median absolute residual).
//!
//! Removal: the frame's content at `x` is the motion-free frame's at `T⁻¹(x)`, so the plume's
//! own displacement is `w_plume(q) = T⁻¹(q + w(q)) − q` on the reference grid (exact for an
//! affine `T`), and the frame resampled at `T(q)` (cubic B-spline, an interpolator) is the
//! motion-free frame for the pixel-scale refinement.

use ndarray::{s, Array2, Array3, ArrayView2, ArrayView3};

use super::{median, solve_dense, tukey, Blocks, FieldParams};
use crate::flow::filters::{bspline_prefilter, bspline_weights};

/// An affine motion of the image `T(q) = A·(q − c) + c + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// The linear part, row-major, acting on (u, v).
    pub a: [[f64; 2]; 2],
    /// The shift at the centre, px.
    pub t: [f64; 2],
    /// The centre `c`, px.
    pub c: [f64; 2],
}

impl Motion {
    /// No motion about `c`.
    pub fn identity(c: [f64; 2]) -> Self {
        Motion { a: [[1.0, 0.0], [0.0, 1.0]], t: [0.0, 0.0], c }
    }

    /// A shift `t` and a roll of `roll_deg` (positive from +u toward +v) about `c`.
    pub(crate) fn rigid(t: [f64; 2], roll_deg: f64, c: [f64; 2]) -> Self {
        let (sn, cs) = roll_deg.to_radians().sin_cos();
        Motion { a: [[cs, -sn], [sn, cs]], t, c }
    }

    /// `T(q)`.
    pub fn map(&self, q: [f64; 2]) -> [f64; 2] {
        let (du, dv) = (q[0] - self.c[0], q[1] - self.c[1]);
        [
            self.a[0][0] * du + self.a[0][1] * dv + self.c[0] + self.t[0],
            self.a[1][0] * du + self.a[1][1] * dv + self.c[1] + self.t[1],
        ]
    }

    /// `T⁻¹(x)`.
    pub(crate) fn inverse_map(&self, x: [f64; 2]) -> [f64; 2] {
        let det = self.a[0][0] * self.a[1][1] - self.a[0][1] * self.a[1][0];
        let (du, dv) = (x[0] - self.c[0] - self.t[0], x[1] - self.c[1] - self.t[1]);
        [
            (self.a[1][1] * du - self.a[0][1] * dv) / det + self.c[0],
            (-self.a[1][0] * du + self.a[0][0] * dv) / det + self.c[1],
        ]
    }

    /// The roll: the angle of `A`'s rotation part, degrees, positive from +u toward +v.
    pub fn roll_deg(&self) -> f64 {
        (self.a[1][0] - self.a[0][1]).atan2(self.a[0][0] + self.a[1][1]).to_degrees()
    }

    /// The largest `|T(q) − q|` over a `w × h` image (at a corner: `T(q) − q` is affine).
    pub(crate) fn max_displacement_px(&self, w: usize, h: usize) -> f64 {
        let (wf, hf) = (w as f64 - 1.0, h as f64 - 1.0);
        [[0.0, 0.0], [wf, 0.0], [0.0, hf], [wf, hf]]
            .iter()
            .map(|&q| {
                let p = self.map(q);
                (p[0] - q[0]).hypot(p[1] - q[1])
            })
            .fold(0.0, f64::max)
    }
}

impl Motion {
    /// The linear part's inverse.
    fn inverse_linear(&self) -> [[f64; 2]; 2] {
        let a = self.a;
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        [[a[1][1] / det, -a[0][1] / det], [-a[1][0] / det, a[0][0] / det]]
    }

    /// The affine offset `o(p) = T⁻¹(p) − p` as `(o_u, o_v) = (o[0] + o[1]·u + o[2]·v,
    /// o[3] + o[4]·u + o[5]·v)` in the coordinates of an image whose column 0 is column `col0`
    /// of this one (see [`crate::flow::refine::RefineReference::refine_ray_offset`]).
    pub(crate) fn offset_coeffs(&self, col0: usize) -> [f64; 6] {
        let b = self.inverse_linear();
        let (cu, cv) = (self.c[0] + self.t[0], self.c[1] + self.t[1]);
        let d = [self.c[0] - (b[0][0] * cu + b[0][1] * cv), self.c[1] - (b[1][0] * cu + b[1][1] * cv)];
        let a0 = col0 as f64;
        [(b[0][0] - 1.0) * a0 + d[0], b[0][0] - 1.0, b[0][1], b[1][0] * a0 + d[1], b[1][0], b[1][1] - 1.0]
    }
}

/// The plume's ray displacement carried from the reference grid to the moved frame's grid:
/// `w_f(p) = w(T⁻¹(p))` (bilinear; outside the image the nearest edge value). The refinement
/// of a moved frame starts from it.
pub(crate) fn to_frame_grid(w: ArrayView3<f32>, motion: &Motion) -> Array3<f32> {
    let (h, wd, k) = w.dim();
    let mut out = Array3::<f32>::zeros((h, wd, k));
    for v in 0..h {
        for u in 0..wd {
            let x = motion.inverse_map([u as f64, v as f64]);
            let fx = x[0].clamp(0.0, (wd - 1) as f64);
            let fy = x[1].clamp(0.0, (h - 1) as f64);
            let (x0, y0) = (
                (fx.floor() as usize).min(wd.saturating_sub(2)),
                (fy.floor() as usize).min(h.saturating_sub(2)),
            );
            let (tx, ty) = (fx - x0 as f64, fy - y0 as f64);
            let (x1, y1) = ((x0 + 1).min(wd - 1), (y0 + 1).min(h - 1));
            for c in 0..k {
                let a = w[[y0, x0, c]] as f64 * (1.0 - tx) + w[[y0, x1, c]] as f64 * tx;
                let b = w[[y1, x0, c]] as f64 * (1.0 - tx) + w[[y1, x1, c]] as f64 * tx;
                out[[v, u, c]] = (a * (1.0 - ty) + b * ty) as f32;
            }
        }
    }
    out
}

/// A scalar field on the moved frame's grid (ρ*) read back on the reference grid (or the
/// aligned one): `out(q) = factor · f(map(q))`, `map` giving the frame-grid position of `q`,
/// Catmull–Rom cubic (ρ* is continuous, so a cubic is accurate well below its noise).
pub(crate) fn from_frame_grid(
    f: ArrayView2<f32>,
    map: impl Fn([f64; 2]) -> [f64; 2],
    factor: f64,
) -> Array2<f32> {
    use crate::flow::filters::{cubic_index, cubic_weights};
    let (h, w) = f.dim();
    Array2::from_shape_fn((h, w), |(v, u)| {
        let p = map([u as f64, v as f64]);
        let (ix, tx) = cubic_index(p[0] as f32, w);
        let (iy, ty) = cubic_index(p[1] as f32, h);
        let (wx, wy) = (cubic_weights(tx), cubic_weights(ty));
        let mut acc = 0.0f64;
        for (j, &ry) in iy.iter().enumerate() {
            let mut row = 0.0f64;
            for (i, &cx) in ix.iter().enumerate() {
                row += wx[i] as f64 * f[[ry, cx]] as f64;
            }
            acc += wy[j] as f64 * row;
        }
        (factor * acc) as f32
    })
}

/// A pixel mask on the reference grid carried to the moved frame's grid (nearest pixel).
pub(crate) fn mask_to_frame_grid(valid: &Array2<bool>, motion: &Motion) -> Array2<bool> {
    let (h, w) = valid.dim();
    Array2::from_shape_fn((h, w), |(v, u)| {
        let x = motion.inverse_map([u as f64, v as f64]);
        let (iu, iv) = (x[0].round().clamp(0.0, (w - 1) as f64), x[1].round().clamp(0.0, (h - 1) as f64));
        valid[[iv as usize, iu as usize]]
    })
}

/// A fitted motion and how well the background agrees with it.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionFit {
    /// The motion.
    pub motion: Motion,
    /// Per block, whether it is an inlier of the background (plume-free, usable).
    pub inlier: Vec<bool>,
    /// Blocks offered to the fit.
    pub candidates: usize,
    /// Robust scale of the block residuals, px.
    pub scale_px: f64,
}

impl MotionFit {
    /// Inlier blocks.
    pub(crate) fn inliers(&self) -> usize {
        self.inlier.iter().filter(|&&x| x).count()
    }
}

/// Block means of `w` `(H, W, 2)`.
fn block_means(w: ArrayView3<f32>, blocks: &Blocks) -> Vec<[f64; 2]> {
    let mut out = Vec::with_capacity(blocks.len());
    for iv in 0..blocks.nv {
        for iu in 0..blocks.nu {
            let (u0, u1, v0, v1) = blocks.range(iu, iv);
            let (mut su, mut sv, mut n) = (0.0f64, 0.0f64, 0usize);
            for v in v0..v1 {
                for u in u0..u1 {
                    let (a, b) = (w[[v, u, 0]] as f64, w[[v, u, 1]] as f64);
                    if a.is_finite() && b.is_finite() {
                        su += a;
                        sv += b;
                        n += 1;
                    }
                }
            }
            let n = n.max(1) as f64;
            out.push([su / n, sv / n]);
        }
    }
    out
}

/// Fits the camera's motion to the measured `w` `(H, W, 2)` over the blocks not `excluded`
/// (unusable texture) and clear of the border by `params.border_px`. Without enough blocks
/// (fewer than 6, or all on one line) the motion is the identity with no inliers.
pub fn fit(
    w: ArrayView3<f32>,
    blocks: &Blocks,
    excluded: &[bool],
    c: [f64; 2],
    params: &FieldParams,
) -> MotionFit {
    let n = blocks.len();
    let means = block_means(w, blocks);
    let border = params.border_px;
    let candidate: Vec<bool> = (0..n)
        .map(|i| {
            let (u0, u1, v0, v1) = blocks.range(i % blocks.nu, i / blocks.nu);
            !excluded[i]
                && u0 >= border
                && v0 >= border
                && u1 + border <= blocks.w
                && v1 + border <= blocks.h
                && means[i][0].is_finite()
                && means[i][1].is_finite()
        })
        .collect();
    let candidates = candidate.iter().filter(|&&x| x).count();
    let failed =
        MotionFit { motion: Motion::identity(c), inlier: vec![false; n], candidates, scale_px: f64::NAN };
    if candidates < 6 {
        return failed;
    }
    // Start: the median shift (robust to a plume over up to half the blocks).
    let med =
        |k: usize| median(&mut (0..n).filter(|&i| candidate[i]).map(|i| means[i][k]).collect::<Vec<_>>());
    // Parameters p = (t_u, t_v, a00 − 1, a01, a10, a11 − 1); w_u = t_u + (a00−1)du + a01 dv,
    // w_v = t_v + a10 du + (a11−1) dv, with (du, dv) = (q − c) scaled by `sc` for conditioning.
    let sc = (blocks.w.max(blocks.h) as f64 / 2.0).max(1.0);
    let mut p = [med(0), med(1), 0.0, 0.0, 0.0, 0.0];
    let xy: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let q = blocks.centre(i % blocks.nu, i / blocks.nu);
            [(q[0] - c[0]) / sc, (q[1] - c[1]) / sc]
        })
        .collect();
    let model = |p: &[f64; 6], i: usize| {
        [p[0] + p[2] * xy[i][0] + p[3] * xy[i][1], p[1] + p[4] * xy[i][0] + p[5] * xy[i][1]]
    };
    let mut weight = vec![0.0; n];
    let mut scale = f64::NAN;
    for _ in 0..12 {
        let resid: Vec<f64> = (0..n)
            .map(|i| {
                let m = model(&p, i);
                (means[i][0] - m[0]).hypot(means[i][1] - m[1])
            })
            .collect();
        let mut abs: Vec<f64> = (0..n).filter(|&i| candidate[i]).map(|i| resid[i]).collect();
        // The length of a 2-D Gaussian residual has median 1.1774 σ; floored at 1 mpx (the
        // block means of a clean pair scatter by a few).
        scale = (median(&mut abs) / 1.1774).max(1e-3);
        for i in 0..n {
            weight[i] = if candidate[i] { tukey(resid[i], 4.685 * scale) } else { 0.0 };
        }
        // Two decoupled 3-parameter weighted fits, one per component.
        let mut next = p;
        for k in 0..2 {
            let mut a = vec![0.0; 9];
            let mut b = vec![0.0; 3];
            for i in 0..n {
                if weight[i] == 0.0 {
                    continue;
                }
                let f = [1.0, xy[i][0], xy[i][1]];
                for r in 0..3 {
                    b[r] += weight[i] * f[r] * means[i][k];
                    for s in 0..3 {
                        a[r * 3 + s] += weight[i] * f[r] * f[s];
                    }
                }
            }
            let Some(x) = solve_dense(a, b) else { return failed };
            next[k] = x[0];
            next[2 + 2 * k] = x[1];
            next[3 + 2 * k] = x[2];
        }
        let change = (0..6).map(|j| (next[j] - p[j]).abs()).fold(0.0, f64::max);
        p = next;
        if change < 1e-7 {
            break;
        }
    }
    let inlier: Vec<bool> = weight.iter().map(|&x| x > 0.0).collect();
    let motion =
        Motion { a: [[1.0 + p[2] / sc, p[3] / sc], [p[4] / sc, 1.0 + p[5] / sc]], t: [p[0], p[1]], c };
    MotionFit { motion, inlier, candidates, scale_px: scale }
}

/// The plume's displacement on the reference grid from the measured one (in place):
/// `w(q) ← T⁻¹(q + w(q)) − q`.
pub fn remove(w: &mut Array3<f32>, motion: &Motion) {
    let (h, wd, _) = w.dim();
    for v in 0..h {
        for u in 0..wd {
            let q = [u as f64, v as f64];
            let x = [q[0] + w[[v, u, 0]] as f64, q[1] + w[[v, u, 1]] as f64];
            let p = motion.inverse_map(x);
            w[[v, u, 0]] = (p[0] - q[0]) as f32;
            w[[v, u, 1]] = (p[1] - q[1]) as f32;
        }
    }
}

/// The frame resampled at `T(q)` for the columns `cols` of the reference grid: `(H, cols.len())`,
/// the motion-free frame there. Cubic B-spline interpolation (prefiltered, so it interpolates
/// the samples and keeps most of the texture's contrast up to the sampling limit); points that
/// fall outside the image take the mirrored edge.
pub fn warp(frame: ArrayView2<f32>, motion: &Motion, cols: std::ops::Range<usize>) -> Array2<f32> {
    let (h, w) = frame.dim();
    // Only the rows and columns the warped band reads are prefiltered (plus the filter's reach).
    let reach = motion.max_displacement_px(w, h).ceil() as usize + 24;
    let (c0, c1) = (cols.start.saturating_sub(reach), (cols.end + reach).min(w));
    let sub = frame.slice(s![.., c0..c1]);
    let sw = c1 - c0;
    let mut coef: Vec<[f32; 1]> = sub.iter().map(|&x| [x]).collect();
    bspline_prefilter::<1>(&mut coef, sw, h);
    let at = |iu: isize, iv: isize| -> f32 {
        let m = |k: isize, n: usize| -> usize {
            let n = n as isize;
            let p = 2 * n - 2;
            let k = k.rem_euclid(p.max(1));
            (if k < n { k } else { p - k }) as usize
        };
        coef[m(iv, h) * sw + m(iu, sw)][0]
    };
    let mut out = Array2::<f32>::zeros((h, cols.len()));
    for v in 0..h {
        for (j, u) in cols.clone().enumerate() {
            let p = motion.map([u as f64, v as f64]);
            let (x, y) = (p[0] - c0 as f64, p[1]);
            let (bx, by) = (x.floor(), y.floor());
            let (wx, wy) = (bspline_weights((x - bx) as f32), bspline_weights((y - by) as f32));
            let (bx, by) = (bx as isize, by as isize);
            let mut acc = 0.0f32;
            for (dy, &ky) in wy.iter().enumerate() {
                let mut row = 0.0f32;
                for (dx, &kx) in wx.iter().enumerate() {
                    row += kx * at(bx + dx as isize - 1, by + dy as isize - 1);
                }
                acc += ky * row;
            }
            out[[v, j]] = acc;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(m: &Motion, w: usize, h: usize) -> Array3<f32> {
        Array3::from_shape_fn((h, w, 2), |(v, u, k)| {
            let p = m.map([u as f64, v as f64]);
            (p[k] - [u as f64, v as f64][k]) as f32
        })
    }

    #[test]
    fn map_and_inverse_and_roll() {
        let m = Motion::rigid([0.4, -0.25], 0.2, [319.5, 239.5]);
        let q = [12.0, 400.0];
        let back = m.inverse_map(m.map(q));
        assert!((back[0] - q[0]).abs() < 1e-9 && (back[1] - q[1]).abs() < 1e-9);
        assert!((m.roll_deg() - 0.2).abs() < 1e-12);
        // Positive roll turns +u toward +v: the point right of the centre moves down.
        let p = m.map([419.5, 239.5]);
        assert!(p[1] - 239.5 + 0.25 > 0.3, "{p:?}");
    }

    /// A known shift and roll with a plume band (large w), an occluder (garbage) and a noisy
    /// border: the fit recovers the applied motion to well within 0.05 px / 0.01°.
    #[test]
    fn fit_recovers_shift_and_roll_through_outliers() {
        let (w, h) = (640, 480);
        let c = [319.5, 239.5];
        for &(t, roll) in &[([1.1, -0.4], 0.2), ([-0.3, -0.9], -0.15), ([0.0, 0.0], 0.0), ([1.5, 1.5], 0.25)]
        {
            let m = Motion::rigid(t, roll, c);
            let mut wf = field(&m, w, h);
            let mut state = 12345u64;
            let mut noise = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.04
            };
            for v in 0..h {
                for u in 0..w {
                    for k in 0..2 {
                        wf[[v, u, k]] += noise() as f32;
                    }
                    // A pipe along u through the centre rows: a lens field of up to 0.6 px.
                    let dv = v as f64 - 239.5;
                    if dv.abs() < 20.0 {
                        wf[[v, u, 1]] += (0.6 * dv / 20.0) as f32;
                    }
                    // An occluder, lower left: garbage.
                    if v >= 384 && u < 256 {
                        wf[[v, u, 0]] = ((u * 31 + v * 17) % 7) as f32 - 3.0;
                    }
                    // The border, biased.
                    if u < 4 || v < 4 {
                        wf[[v, u, 0]] += 0.5;
                    }
                }
            }
            let blocks = Blocks::new(w, h, 16);
            let fit = fit(wf.view(), &blocks, &vec![false; blocks.len()], c, &FieldParams::default());
            let got = fit.motion;
            assert!((got.t[0] - t[0]).abs() < 0.01 && (got.t[1] - t[1]).abs() < 0.01, "{t:?} {:?}", got.t);
            assert!((got.roll_deg() - roll).abs() < 0.002, "{roll} {}", got.roll_deg());
            // The plume and the occluder are outliers.
            assert!(!fit.inlier[blocks.of_pixel(100, 240)]);
            assert!(!fit.inlier[blocks.of_pixel(100, 420)]);
            assert!(fit.inlier[blocks.of_pixel(500, 100)]);
        }
    }

    #[test]
    fn removal_leaves_the_plume_displacement() {
        let (w, h) = (64, 48);
        let m = Motion::rigid([0.7, -0.3], 0.12, [31.5, 23.5]);
        // The frame's content: plume displacement d(q) first, then the camera's motion.
        let d = |q: [f64; 2]| [0.1 * (q[1] / 10.0).sin(), 0.2 * (q[0] / 7.0).cos()];
        let mut wf = Array3::from_shape_fn((h, w, 2), |(v, u, k)| {
            let q = [u as f64, v as f64];
            let dq = d(q);
            let p = m.map([q[0] + dq[0], q[1] + dq[1]]);
            (p[k] - q[k]) as f32
        });
        remove(&mut wf, &m);
        for &(u, v) in &[(3usize, 5usize), (60, 40), (30, 20)] {
            let dq = d([u as f64, v as f64]);
            assert!(
                (wf[[v, u, 0]] as f64 - dq[0]).abs() < 1e-5 && (wf[[v, u, 1]] as f64 - dq[1]).abs() < 1e-5
            );
        }
    }

    #[test]
    fn offsets_and_grid_transfers_follow_the_motion() {
        let m = Motion::rigid([1.1, -0.4], 0.2, [319.5, 239.5]);
        let o = m.offset_coeffs(100);
        for &(u, v) in &[(0.0f64, 0.0f64), (50.0, 400.0), (13.0, 7.0)] {
            let inv = m.inverse_map([u + 100.0, v]);
            let e = [
                o[0] + o[1] * u + o[2] * v - (inv[0] - u - 100.0),
                o[3] + o[4] * u + o[5] * v - (inv[1] - v),
            ];
            assert!(e[0].abs() < 1e-9 && e[1].abs() < 1e-9, "{e:?}");
        }
        // A linear scalar field moved to the frame grid and back is itself.
        let (w, h) = (80usize, 60usize);
        let m = Motion::rigid([0.7, -0.3], 0.25, [39.5, 29.5]);
        let f = |x: [f64; 2]| 2.0 + 0.1 * x[0] - 0.05 * x[1];
        let frame = Array2::from_shape_fn((h, w), |(v, u)| f(m.inverse_map([u as f64, v as f64])) as f32);
        let back = from_frame_grid(frame.view(), |q| m.map(q), 1.0);
        for &(u, v) in &[(5usize, 5usize), (40, 30), (70, 50)] {
            assert!((back[[v, u]] as f64 - f([u as f64, v as f64])).abs() < 1e-4);
        }
        let wr = Array3::from_shape_fn((h, w, 2), |(v, u, k)| {
            (if k == 0 { f([u as f64, v as f64]) } else { 0.5 }) as f32
        });
        let wf = to_frame_grid(wr.view(), &m);
        let x = m.inverse_map([40.0, 30.0]);
        assert!((wf[[30, 40, 0]] as f64 - f(x)).abs() < 1e-4 && (wf[[30, 40, 1]] - 0.5).abs() < 1e-6);
    }

    #[test]
    fn warp_undoes_a_known_motion_of_a_smooth_image() {
        let (w, h) = (96, 80);
        let img =
            |x: f64, y: f64| 50.0 + 10.0 * (0.31 * x + 0.17 * y).sin() + 8.0 * (0.23 * y - 0.11 * x).cos();
        let m = Motion::rigid([0.6, -0.35], 0.25, [47.5, 39.5]);
        // The frame: content at q found at T(q), i.e. frame(x) = img(T⁻¹(x)).
        let frame = Array2::from_shape_fn((h, w), |(v, u)| {
            let q = m.inverse_map([u as f64, v as f64]);
            img(q[0], q[1]) as f32
        });
        let out = warp(frame.view(), &m, 20..70);
        for v in 10..70 {
            for j in 0..50 {
                let e = out[[v, j]] as f64 - img((20 + j) as f64, v as f64);
                assert!(e.abs() < 0.05, "({v}, {j}): {e}");
            }
        }
    }
}
