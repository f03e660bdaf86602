//! Image planes and the separable filters, resampling and interpolation that the displacement
//! estimators are built from (Gaussian smoothing, pyramid levels, bilinear and bicubic look-ups).

use rayon::prelude::*;

/// A row-major `f32` image plane (`h` rows of `w` pixels), the working buffer of the estimators.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    /// Width, pixels.
    pub w: usize,
    /// Height, pixels.
    pub h: usize,
    /// `h·w` values, row `v` at `v·w..(v+1)·w`.
    pub data: Vec<f32>,
}

impl Plane {
    /// A plane of zeros.
    pub fn zeros(w: usize, h: usize) -> Self {
        Plane { w, h, data: vec![0.0; w * h] }
    }

    #[cfg(test)]
    /// Value at integer `(u, v)`, clamped to the border (replicated edges).
    #[inline]
    pub(crate) fn at_clamped(&self, u: isize, v: isize) -> f32 {
        let u = u.clamp(0, self.w as isize - 1) as usize;
        let v = v.clamp(0, self.h as isize - 1) as usize;
        self.data[v * self.w + u]
    }
}

/// Half of a symmetric kernel: `k[0]` is the centre tap, `k[i]` the taps at ±i.
pub type HalfKernel = Vec<f32>;

/// Normalised Gaussian half kernel of standard deviation `sigma_px` with `radius` taps each side.
pub(crate) fn gaussian_half(sigma_px: f64, radius: usize) -> HalfKernel {
    let raw: Vec<f64> =
        (0..=radius).map(|i| (-(i as f64).powi(2) / (2.0 * sigma_px * sigma_px)).exp()).collect();
    let sum = raw[0] + 2.0 * raw[1..].iter().sum::<f64>();
    raw.iter().map(|x| (x / sum) as f32).collect()
}

/// Normalised box half kernel of `2·radius + 1` equal taps.
pub(crate) fn box_half(radius: usize) -> HalfKernel {
    vec![1.0 / (2 * radius + 1) as f32; radius + 1]
}

crate::simd::dispatch!(
    /// Correlates one row with the symmetric half kernel `k` (edges replicated), into `dst`;
    /// `pad` is scratch.
    fn row_symmetric(src: &[f32], dst: &mut [f32], k: &[f32], pad: &mut Vec<f32>) {
        let r = k.len() - 1;
        let w = src.len();
        fill_padded(src, r, pad);
        let dst = &mut dst[..w];
        if r > MAX_TAPS {
            for x in 0..w {
                let mut acc = k[0] * pad[r + x];
                for (i, &ki) in k.iter().enumerate().skip(1) {
                    acc += ki * (pad[r + x - i] + pad[r + x + i]);
                }
                dst[x] = acc;
            }
            return;
        }
        // The taps at −i and +i of output x are entries x of the row shifted by ∓i.
        let empty: &[f32] = &[];
        let (mut lo, mut hi) = ([empty; MAX_TAPS + 1], [empty; MAX_TAPS + 1]);
        for i in 0..=r {
            (lo[i], hi[i]) = (&pad[r - i..r - i + w], &pad[r + i..r + i + w]);
        }
        symmetric_taps(&lo[..=r], &hi[..=r], k, dst);
    }
);

/// Copies `src` into `pad` with `r` replicated values each side.
#[inline]
pub(super) fn fill_padded(src: &[f32], r: usize, pad: &mut Vec<f32>) {
    let w = src.len();
    pad.clear();
    pad.extend(std::iter::repeat_n(src[0], r));
    pad.extend_from_slice(src);
    pad.extend(std::iter::repeat_n(src[w - 1], r));
}

/// Separable symmetric smoothing of `src` into `dst` (rows with `kx`, columns with `ky`), edges
/// replicated; `tmp` is a scratch plane of the same size. Rows run in parallel.
pub fn smooth(src: &Plane, dst: &mut Plane, kx: &[f32], ky: &[f32], tmp: &mut Plane) {
    let w = src.w;
    debug_assert!(dst.w == w && dst.h == src.h && tmp.w == w && tmp.h == src.h);
    // A one-tap unit kernel passes every value unchanged (1·x = x): that pass is skipped.
    let unit = |k: &[f32]| k == [1.0];
    if unit(kx) {
        column_symmetric(src, dst, ky);
        return;
    }
    let rows = if unit(ky) { &mut *dst } else { &mut *tmp };
    rows.data
        .par_chunks_mut(w)
        .zip(src.data.par_chunks(w))
        .for_each_init(Vec::new, |pad, (t, s)| row_symmetric(s, t, kx, pad));
    if !unit(ky) {
        column_symmetric(tmp, dst, ky);
    }
}

/// Width (pixels) of the column strips of [`column_symmetric`]: the 2r+1 input rows of a
/// 31-tap window, 31 × 256 × 4 B = 32 KB, stay in a 48 KB L1 cache from one output row to the
/// next; whole 640-pixel rows (80 KB) do not, and every tap would be read from L2.
const COLUMN_STRIP: usize = 256;

/// Output rows per parallel task of [`column_symmetric`]: a band reads its 2r input rows of
/// margin once per strip, so bands much taller than the window keep that overhead small.
const COLUMN_BAND: usize = 32;

/// Correlates every column of `src` with the symmetric half kernel `k`, edges replicated.
/// Each output pixel sums its taps in the same order whatever the strip and band, so the
/// result does not depend on them.
pub(crate) fn column_symmetric(src: &Plane, dst: &mut Plane, k: &[f32]) {
    let w = src.w;
    dst.data.par_chunks_mut(w * COLUMN_BAND).enumerate().for_each(|(b, band)| {
        for x0 in (0..w).step_by(COLUMN_STRIP) {
            let x1 = (x0 + COLUMN_STRIP).min(w);
            for (i, o) in band.chunks_mut(w).enumerate() {
                column_row(src, b * COLUMN_BAND + i, x0, &mut o[x0..x1], k);
            }
        }
    });
}

crate::simd::dispatch!(
    /// Output row `v` of the column correlation, columns `x0..x0 + o.len()`.
    fn column_row(src: &Plane, v: usize, x0: usize, o: &mut [f32], k: &[f32]) {
        let (w, h) = (src.w, src.h);
        let r = k.len() - 1;
        let n = o.len();
        let row = |j: isize| {
            let j = j.clamp(0, h as isize - 1) as usize;
            &src.data[j * w + x0..j * w + x0 + n]
        };
        let vi = v as isize;
        // The rows of the taps, resolved (clamped) once per output row rather than per block.
        if r > MAX_TAPS {
            for x in 0..n {
                let mut acc = k[0] * row(vi)[x];
                for (i, &ki) in k.iter().enumerate().skip(1) {
                    acc += ki * (row(vi - i as isize)[x] + row(vi + i as isize)[x]);
                }
                o[x] = acc;
            }
            return;
        }
        let empty: &[f32] = &[];
        let (mut lo, mut hi) = ([empty; MAX_TAPS + 1], [empty; MAX_TAPS + 1]);
        for i in 0..=r {
            (lo[i], hi[i]) = (row(vi - i as isize), row(vi + i as isize));
        }
        symmetric_taps(&lo[..=r], &hi[..=r], k, o);
    }
);

/// Largest half-kernel radius with its tap lines resolved once per output line.
const MAX_TAPS: usize = 48;

/// `out[x] = k[0]·lo[0][x] + Σᵢ k[i]·(lo[i][x] + hi[i][x])` (`lo[i]`, `hi[i]`: the lines at −i
/// and +i). Blocks of B outputs accumulate every tap in registers (one store per output instead
/// of one per tap); every path sums a pixel's taps in the same order (centre, then ±1, ±2, …),
/// so a pixel's value does not depend on which path computed it.
#[inline(always)]
fn symmetric_taps(lo: &[&[f32]], hi: &[&[f32]], k: &[f32], out: &mut [f32]) {
    let w = out.len();
    let r = k.len() - 1;
    let mut x0 = 0;
    while x0 + 64 <= w {
        tap_block::<64>(lo, hi, x0, k, &mut out[x0..x0 + 64]);
        x0 += 64;
    }
    while x0 + 8 <= w {
        tap_block::<8>(lo, hi, x0, k, &mut out[x0..x0 + 8]);
        x0 += 8;
    }
    for x in x0..w {
        let mut acc = k[0] * lo[0][x];
        for i in 1..=r {
            acc += k[i] * (lo[i][x] + hi[i][x]);
        }
        out[x] = acc;
    }
}

/// `B` outputs from `x0` of [`symmetric_taps`].
#[inline(always)]
fn tap_block<const B: usize>(lo: &[&[f32]], hi: &[&[f32]], x0: usize, k: &[f32], out: &mut [f32]) {
    let c: &[f32; B] = lo[0][x0..x0 + B].try_into().expect("B columns");
    let mut acc = [0.0f32; B];
    for l in 0..B {
        acc[l] = k[0] * c[l];
    }
    for (i, (a, b)) in lo.iter().zip(hi).enumerate().skip(1) {
        let a: &[f32; B] = a[x0..x0 + B].try_into().expect("B columns");
        let b: &[f32; B] = b[x0..x0 + B].try_into().expect("B columns");
        let ki = k[i];
        for l in 0..B {
            acc[l] += ki * (a[l] + b[l]);
        }
    }
    out.copy_from_slice(&acc);
}

/// Resamples `src` bilinearly to `w × h`, pixel centres aligned (`x_src = (x + ½)·W/w − ½`).
/// Used after anti-alias smoothing to build pyramid levels, and to carry flow between levels.
/// Separable: every source row is interpolated along x once (the gathers), then each output
/// row mixes two of those rows; each value is the same expression as interpolating x within
/// both rows and then y, so the result does not depend on the split.
pub(crate) fn resize_bilinear(src: &Plane, w: usize, h: usize) -> Plane {
    // The column taps are the same on every row: computed once.
    let cols = bilinear_taps(src.w, w);
    let rows = bilinear_taps(src.h, h);
    let mut along_x = Plane::zeros(w, src.h);
    along_x
        .data
        .par_chunks_mut(w.max(1))
        .zip(src.data.par_chunks(src.w.max(1)))
        .for_each(|(o, r)| lerp_row(r, &cols, o));
    let mut out = Plane::zeros(w, h);
    out.data.par_chunks_mut(w.max(1)).zip(&rows).for_each(|(o, &(y0, y1, fy))| {
        let (a, b) = (&along_x.data[y0 * w..(y0 + 1) * w], &along_x.data[y1 * w..(y1 + 1) * w]);
        mix_rows(a, b, fy, o);
    });
    out
}

/// The taps of [`resize_bilinear`] along an axis of `n_src` samples resampled to `n`: per output
/// index the two source indices and the weight of the second (pixel centres aligned).
pub(crate) fn bilinear_taps(n_src: usize, n: usize) -> Vec<(usize, usize, f32)> {
    let s = n_src as f64 / n as f64;
    (0..n)
        .map(|i| {
            let x = ((i as f64 + 0.5) * s - 0.5).clamp(0.0, (n_src - 1) as f64);
            let x0 = (x.floor() as usize).min(n_src.saturating_sub(2));
            (x0, (x0 + 1).min(n_src - 1), (x - x0 as f64) as f32)
        })
        .collect()
}

/// One source row `r` interpolated along x at the taps `cols` into `o` (the first pass of
/// [`resize_bilinear`]).
#[inline]
pub(crate) fn lerp_row(r: &[f32], cols: &[(usize, usize, f32)], o: &mut [f32]) {
    for (px, &(x0, x1, fx)) in o.iter_mut().zip(cols) {
        *px = r[x0] * (1.0 - fx) + r[x1] * fx;
    }
}

crate::simd::dispatch!(
    /// `out = a·(1 − t) + b·t`, element-wise.
    pub(crate) fn mix_rows(a: &[f32], b: &[f32], t: f32, out: &mut [f32]) {
        for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
            *o = a * (1.0 - t) + b * t;
        }
    }
);

/// Weights of the Catmull–Rom cubic (Keys, a = −½) for the taps at −1, 0, 1, 2 around a
/// fractional offset `t ∈ [0, 1)`: exact for quadratics, far less biased toward integer
/// positions ("pixel locking") than linear interpolation.
#[inline]
pub(crate) fn cubic_weights(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2]
}

/// Where a sub-pixel look-up at `x` falls: the integer base and fractional part, clamped so
/// the 4 cubic taps `base−1 ..= base+2` stay in `0..n` (positions outside are clamped to the edge).
#[inline]
pub(crate) fn cubic_index(x: f32, n: usize) -> ([usize; 4], f32) {
    let xc = x.clamp(0.0, (n - 1) as f32);
    let b = (xc.floor() as isize).min(n as isize - 2).max(0);
    let t = xc - b as f32;
    let idx = |o: isize| (b + o).clamp(0, n as isize - 1) as usize;
    ([idx(-1), idx(0), idx(1), idx(2)], t)
}

/// Cubic B-spline weights for the taps at −1, 0, 1, 2 around `t ∈ [0, 1)`; applied to
/// coefficients from [`bspline_prefilter`] they interpolate with a far smaller phase error
/// (the cause of sub-pixel bias) than Catmull–Rom.
#[inline]
pub(crate) fn bspline_weights(t: f32) -> [f32; 4] {
    let s = 1.0 - t;
    let t2 = t * t;
    [
        s * s * s / 6.0,
        (3.0 * t2 * t - 6.0 * t2 + 4.0) / 6.0,
        (-3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
        t2 * t / 6.0,
    ]
}

/// Index `k ≥ 0` of the mirror-symmetric extension (`…, 2, 1, 0, 1, 2, …`) of `n ≥ 2` samples.
#[inline]
fn mirror(k: usize, n: usize) -> usize {
    let p = 2 * n - 2;
    let k = k % p;
    if k < n {
        k
    } else {
        p - k
    }
}

/// Turns samples into cubic B-spline coefficients in place (Unser's recursive filter, pole
/// √3 − 2, mirror boundaries), along rows then columns; `N` interleaved channels per pixel.
pub(crate) fn bspline_prefilter<const N: usize>(data: &mut [[f32; N]], w: usize, h: usize) {
    let z = 3.0f32.sqrt() - 2.0;
    // Truncate the causal initialisation where z^k < 1e-7.
    let horizon = ((1e-7f32).ln() / z.abs().ln()).ceil() as usize;
    data.par_chunks_mut(w).for_each(|row| {
        if w < 2 {
            return;
        }
        let mut init = [0.0f32; N];
        let mut zk = 1.0;
        for k in 0..horizon {
            let x = &row[mirror(k, w)];
            for c in 0..N {
                init[c] += zk * x[c];
            }
            zk *= z;
        }
        row[0] = init;
        for k in 1..w {
            for c in 0..N {
                row[k][c] += z * row[k - 1][c];
            }
        }
        let last = row[w - 1];
        for c in 0..N {
            row[w - 1][c] = z / (z * z - 1.0) * (last[c] + z * row[w - 2][c]);
        }
        for k in (0..w - 1).rev() {
            for c in 0..N {
                row[k][c] = z * (row[k + 1][c] - row[k][c]);
            }
        }
        for x in row.iter_mut() {
            for c in x.iter_mut() {
                *c *= 6.0;
            }
        }
    });
    if h < 2 {
        return;
    }
    // Columns: the recursion runs down the rows, each step a whole row (vectorises).
    let row = |d: &[[f32; N]], v: usize| d[v * w..(v + 1) * w].to_vec();
    let mut init = vec![[0.0f32; N]; w];
    let mut zk = 1.0;
    for k in 0..horizon {
        let v = mirror(k, h);
        for (a, x) in init.iter_mut().zip(&data[v * w..(v + 1) * w]) {
            for c in 0..N {
                a[c] += zk * x[c];
            }
        }
        zk *= z;
    }
    data[..w].copy_from_slice(&init);
    for v in 1..h {
        let (done, rest) = data.split_at_mut(v * w);
        let prev = &done[(v - 1) * w..];
        for (x, p) in rest[..w].iter_mut().zip(prev) {
            for c in 0..N {
                x[c] += z * p[c];
            }
        }
    }
    let last = row(data, h - 1);
    let before = row(data, h - 2);
    for ((x, l), b) in data[(h - 1) * w..].iter_mut().zip(&last).zip(&before) {
        for c in 0..N {
            x[c] = z / (z * z - 1.0) * (l[c] + z * b[c]);
        }
    }
    for v in (0..h - 1).rev() {
        let (head, tail) = data.split_at_mut((v + 1) * w);
        let next = &tail[..w];
        for (x, n) in head[v * w..].iter_mut().zip(next) {
            for c in 0..N {
                x[c] = z * (n[c] - x[c]);
            }
        }
    }
    data.par_iter_mut().for_each(|x| {
        for c in x.iter_mut() {
            *c *= 6.0;
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_preserves_linear_ramps_and_constants() {
        // A symmetric normalised kernel maps a linear ramp onto itself away from the edges.
        let (w, h) = (40, 30);
        let mut p = Plane::zeros(w, h);
        for v in 0..h {
            for u in 0..w {
                p.data[v * w + u] = 3.0 + 0.5 * u as f32 - 0.25 * v as f32;
            }
        }
        let (mut out, mut tmp) = (Plane::zeros(w, h), Plane::zeros(w, h));
        let k = gaussian_half(1.5, 5);
        smooth(&p, &mut out, &k, &k, &mut tmp);
        for v in 6..h - 6 {
            for u in 6..w - 6 {
                assert!((out.data[v * w + u] - p.data[v * w + u]).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn blocked_smoothing_equals_the_direct_sum() {
        // Widths and heights that exercise the 64- and 8-wide blocks, the scalar tail and the
        // replicated edges: every pixel equals the direct sum Σ k_|i| I(clamped), taps in the
        // same order (centre, then ±1, ±2, …), to the bit.
        for (w, h, r) in [(150, 40, 5), (13, 9, 7), (64, 70, 15)] {
            let mut p = Plane::zeros(w, h);
            for (i, x) in p.data.iter_mut().enumerate() {
                *x = ((i * 7919) % 1013) as f32 / 101.0 - 4.0;
            }
            let k = gaussian_half(0.4 * r as f64, r);
            let (mut out, mut tmp) = (Plane::zeros(w, h), Plane::zeros(w, h));
            smooth(&p, &mut out, &k, &k, &mut tmp);
            let mut rows = Plane::zeros(w, h);
            for v in 0..h {
                for u in 0..w {
                    let at = |du: isize| p.at_clamped(u as isize + du, v as isize);
                    let mut acc = k[0] * at(0);
                    for i in 1..=r {
                        acc += k[i] * (at(-(i as isize)) + at(i as isize));
                    }
                    rows.data[v * w + u] = acc;
                }
            }
            for v in 0..h {
                for u in 0..w {
                    let at = |dv: isize| rows.at_clamped(u as isize, v as isize + dv);
                    let mut acc = k[0] * at(0);
                    for i in 1..=r {
                        acc += k[i] * (at(-(i as isize)) + at(i as isize));
                    }
                    assert_eq!(out.data[v * w + u].to_bits(), acc.to_bits(), "({u}, {v}) of {w}×{h}");
                }
            }
        }
    }

    /// A unit kernel on one axis (its pass skipped) leaves the other axis's pass alone: the
    /// bits of the direct sum along that axis.
    #[test]
    fn unit_kernel_axis_is_skipped_exactly() {
        let (w, h, r) = (70, 23, 6);
        let mut p = Plane::zeros(w, h);
        for (i, x) in p.data.iter_mut().enumerate() {
            *x = ((i * 7919) % 1013) as f32 / 101.0 - 4.0;
        }
        let k = gaussian_half(0.4 * r as f64, r);
        let (mut out, mut tmp) = (Plane::zeros(w, h), Plane::zeros(w, h));
        for along_u in [true, false] {
            let unit = vec![1.0f32];
            let (kx, ky) = if along_u { (&k, &unit) } else { (&unit, &k) };
            smooth(&p, &mut out, kx, ky, &mut tmp);
            for v in 0..h {
                for u in 0..w {
                    let at = |d: isize| {
                        if along_u {
                            p.at_clamped(u as isize + d, v as isize)
                        } else {
                            p.at_clamped(u as isize, v as isize + d)
                        }
                    };
                    let mut acc = k[0] * at(0);
                    for i in 1..=r {
                        acc += k[i] * (at(-(i as isize)) + at(i as isize));
                    }
                    assert_eq!(
                        out.data[v * w + u].to_bits(),
                        acc.to_bits(),
                        "({u}, {v}), along u: {along_u}"
                    );
                }
            }
        }
    }

    #[test]
    fn cubic_is_exact_on_quadratics() {
        let f = |x: f32| 1.0 + 0.3 * x - 0.07 * x * x;
        let vals: Vec<f32> = (0..10).map(|i| f(i as f32)).collect();
        for &x in &[2.0f32, 3.25, 4.5, 6.9] {
            let (ix, t) = cubic_index(x, 10);
            let c = cubic_weights(t);
            let got: f32 = (0..4).map(|k| c[k] * vals[ix[k]]).sum();
            assert!((got - f(x)).abs() < 1e-5, "{x}: {got} vs {}", f(x));
        }
    }

    #[test]
    fn bspline_interpolates_samples_and_smooth_signals() {
        // Prefiltered coefficients reproduce the samples at integers and a slow sinusoid
        // between them far better than Catmull–Rom.
        let (w, h) = (64, 3);
        let f = |x: f32| (0.6 * x).sin() + 0.2 * (0.25 * x + 1.0).cos();
        let mut d: Vec<[f32; 1]> = (0..w * h).map(|i| [f((i % w) as f32)]).collect();
        let raw = d.clone();
        bspline_prefilter(&mut d, w, h);
        let eval = |x: f32, coef: &[[f32; 1]], wts: fn(f32) -> [f32; 4]| {
            let (ix, t) = cubic_index(x, w);
            let c = wts(t);
            (0..4).map(|k| c[k] * coef[w + ix[k]][0]).sum::<f32>()
        };
        for u in 10..50 {
            assert!((eval(u as f32, &d, bspline_weights) - f(u as f32)).abs() < 1e-4);
        }
        let (mut eb, mut ec) = (0.0f32, 0.0f32);
        for k in 0..200 {
            let x = 12.0 + 0.173 * k as f32;
            eb = eb.max((eval(x, &d, bspline_weights) - f(x)).abs());
            ec = ec.max((eval(x, &raw, cubic_weights) - f(x)).abs());
        }
        assert!(eb < 2e-3 && eb < 0.3 * ec, "B-spline {eb}, Catmull-Rom {ec}");
    }

    #[test]
    fn resize_keeps_constant_and_centres() {
        let mut p = Plane::zeros(8, 6);
        for v in 0..6 {
            for u in 0..8 {
                p.data[v * 8 + u] = u as f32;
            }
        }
        let r = resize_bilinear(&p, 4, 3);
        // Coarse pixel 1 covers fine pixels 2 and 3: centre at 2.5.
        assert!((r.data[1] - 2.5).abs() < 1e-6);
    }
}
