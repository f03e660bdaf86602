//! The fast solver's transforms in f32 for the Neumann–Neumann grid (DCT-II on both axes, see
//! [`crate::poisson::fast`]): functions of the 5-point Laplacian applied spectrally at half the memory
//! traffic of f64, for preconditioners (flow refinement) where f32's 1e-7 suffices.

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::dct_pair::DctPair;
use crate::poisson::{Error, Result};

/// A planned f32 spectral operator on an `(height, width)` grid with Neumann (mirror)
/// boundaries on all four edges.
pub struct NeumannSpectral32 {
    height: usize,
    width: usize,
    u: DctPair<f32>,
    v: DctPair<f32>,
    /// Laplacian eigenvalues per spectral index along u and v (f64: symbols are built from them).
    eig_u: Vec<f64>,
    eig_v: Vec<f64>,
}

/// Eigenvalues `−4 sin²(πk/2N)` of the Neumann second difference of length `n`.
fn eigenvalues(n: usize) -> Vec<f64> {
    (0..n).map(|k| -4.0 * (0.5 * std::f64::consts::PI * k as f64 / n as f64).sin().powi(2)).collect()
}

impl NeumannSpectral32 {
    /// Plans the transforms for `(height, width)` (each at least 2).
    pub fn new(height: usize, width: usize) -> Result<Self> {
        if height < 2 || width < 2 {
            return Err(Error::param("spectral grid", format!("{width}×{height} px is under 2×2")));
        }
        let mut fft = FftPlanner::new();
        Ok(NeumannSpectral32 {
            height,
            width,
            u: DctPair::new(&mut fft, width),
            v: DctPair::new(&mut fft, height),
            eig_u: eigenvalues(width),
            eig_v: eigenvalues(height),
        })
    }

    /// Laplacian eigenvalues per spectral index along u (length W) and v (length H).
    pub fn eigenvalues(&self) -> (&[f64], &[f64]) {
        (&self.eig_u, &self.eig_v)
    }

    /// `data ← C⁻¹ diag(symbol) C data` for a row-major `(H, W)` field, `symbol[ku·H + kv]` the
    /// eigenvalue of mode `(ku, kv)` (layout `(W, H)`); the transforms' normalisation is
    /// included. Panics on wrong lengths (a programming error).
    pub fn apply_symbol(&mut self, data: &mut [f32], symbol: &[f32]) {
        self.run(None, data, symbol, None);
    }

    /// `out ← C⁻¹ diag(symbol) C src` as [`Self::apply_symbol`], and returns `⟨src, out⟩`
    /// (f64): the preconditioning step of conjugate gradients (`z = M r` and `⟨r, z⟩`) in three
    /// sweeps over the field instead of a copy, five sweeps and a dot product.
    pub(crate) fn apply_symbol_dot(&mut self, src: &[f32], out: &mut [f32], symbol: &[f32]) -> f64 {
        assert!(src.len() == out.len(), "spectral grid: source and output lengths differ");
        self.run(Some(src), out, symbol, Some(src))
    }

    /// Row transforms (from `src` when given), column transforms with the symbol in strips of
    /// columns (each strip gathered into a cache-resident block, so the field is never
    /// transposed as a whole), inverse row transforms (with `⟨dot, data⟩` when given).
    fn run(&mut self, src: Option<&[f32]>, data: &mut [f32], symbol: &[f32], dot: Option<&[f32]>) -> f64 {
        let (h, w) = (self.height, self.width);
        assert!(data.len() == h * w && symbol.len() == h * w, "spectral grid {w}×{h}");
        let norm = 1.0 / (h * w) as f32;
        lines(src, data, w, &self.u);
        columns(data, w, h, &self.v, symbol, norm);
        inverse_lines(data, w, &self.u, dot)
    }
}

crate::simd::avx2_fn!(
    /// [`DctPair::forward`], its pre- and post-processing compiled for AVX2 where the CPU has
    /// it (the same arithmetic in wider lanes: the same bits).
    fn forward(t: &DctPair<f32>, a: &mut [f32], b: &mut [f32], s: &mut [Complex<f32>]) => DctPair::<f32>::forward
);

crate::simd::avx2_fn!(
    /// [`DctPair::forward_from`] as [`forward`].
    fn forward_from(
        t: &DctPair<f32>,
        sa: &[f32],
        sb: &[f32],
        a: &mut [f32],
        b: &mut [f32],
        s: &mut [Complex<f32>],
    ) => DctPair::<f32>::forward_from
);

crate::simd::avx2_fn!(
    /// [`DctPair::inverse`] as [`forward`].
    fn inverse(t: &DctPair<f32>, a: &mut [f32], b: &mut [f32], s: &mut [Complex<f32>]) => DctPair::<f32>::inverse
);

crate::simd::avx2_fn!(
    /// `line[i] *= norm·symbol[i]`, in AVX2 lanes where the CPU has them (the same bits).
    fn scale_line(line: &mut [f32], symbol: &[f32], norm: f32) => scale_line_body
);

#[inline(always)]
fn scale_line_body(line: &mut [f32], symbol: &[f32], norm: f32) {
    for (x, &m) in line.iter_mut().zip(symbol) {
        *x *= norm * m;
    }
}

/// Columns per strip of the column pass (a multiple of 2: the pair transform takes two).
const STRIP: usize = 16;

/// A pointer to the field shared by the strips, each of which touches only its own columns.
#[derive(Clone, Copy)]
struct Field(*mut f32);
// SAFETY: the strips write disjoint columns and nothing else reads the field meanwhile.
unsafe impl Send for Field {}
unsafe impl Sync for Field {}

impl Field {
    /// The pointer (a method, so that closures capture the whole `Sync` wrapper).
    fn ptr(self) -> *mut f32 {
        self.0
    }
}

/// Forward pair transform along v of every column of the row-major `(h, w)` `data`, the
/// symbol (`symbol[ku·h + kv]`, times `norm`), and the inverse transform, strip by strip.
fn columns(data: &mut [f32], w: usize, h: usize, t: &DctPair<f32>, symbol: &[f32], norm: f32) {
    let strips = w.div_ceil(STRIP);
    let field = Field(data.as_mut_ptr());
    (0..strips).into_par_iter().with_min_len(2).for_each_init(
        || (vec![Complex::new(0.0f32, 0.0); t.scratch_len()], vec![0.0f32; STRIP * h], vec![0.0f32; h]),
        |(s, block, spare), k| {
            let (c0, c1) = (k * STRIP, ((k + 1) * STRIP).min(w));
            let cols = c1 - c0;
            // SAFETY: the strip's own columns of rows 0..h, and `block` holds cols·h.
            unsafe { transpose(field.ptr().add(c0), w, block.as_mut_ptr(), h, h, cols) };
            let scale = |ku: usize, line: &mut [f32]| scale_line(line, &symbol[ku * h..(ku + 1) * h], norm);
            for (i, pair) in block[..cols * h].chunks_mut(2 * h).enumerate() {
                let ku = c0 + 2 * i;
                if pair.len() == 2 * h {
                    let (a, b) = pair.split_at_mut(h);
                    forward(t, a, b, s);
                    scale(ku, a);
                    scale(ku + 1, b);
                    inverse(t, a, b, s);
                } else {
                    spare.fill(0.0);
                    forward(t, pair, spare, s);
                    scale(ku, pair);
                    inverse(t, pair, spare, s);
                }
            }
            // SAFETY: as for the gather.
            unsafe { transpose(block.as_ptr(), h, field.ptr().add(c0), w, cols, h) };
        },
    );
}

/// `dst[c·ds + r] = src[r·ss + c]` for `r < rows`, `c < cols`: the strip's columns gathered as
/// lines (`transpose(field, w, block, h, h, cols)`) and scattered back
/// (`transpose(block, h, field, w, cols, h)`), 8×8 blocks by AVX where the CPU has it.
///
/// # Safety
/// `src` must be valid for `rows` rows of stride `ss` and `cols` columns, `dst` for `cols` rows
/// of stride `ds` and `rows` columns, and neither aliased meanwhile.
unsafe fn transpose(src: *const f32, ss: usize, dst: *mut f32, ds: usize, rows: usize, cols: usize) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx() {
        #[target_feature(enable = "avx")]
        unsafe fn wide(src: *const f32, ss: usize, dst: *mut f32, ds: usize, rows: usize, cols: usize) {
            let (c8, r8) = (cols / 8 * 8, rows / 8 * 8);
            for c in (0..c8).step_by(8) {
                for r in (0..r8).step_by(8) {
                    transpose8(src.add(r * ss + c), ss, dst.add(c * ds + r), ds);
                }
            }
            for c in 0..cols {
                let from = if c < c8 { r8 } else { 0 };
                for r in from..rows {
                    *dst.add(c * ds + r) = *src.add(r * ss + c);
                }
            }
        }
        return wide(src, ss, dst, ds, rows, cols);
    }
    for r in 0..rows {
        for c in 0..cols {
            *dst.add(c * ds + r) = *src.add(r * ss + c);
        }
    }
}

/// Transposes the 8×8 block at `src` (row stride `ss`) into `dst` (row stride `ds`).
///
/// # Safety
/// The CPU must have AVX; both blocks valid for 8 rows of 8 and not overlapping.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
unsafe fn transpose8(src: *const f32, ss: usize, dst: *mut f32, ds: usize) {
    use std::arch::x86_64::*;
    let r: [__m256; 8] = std::array::from_fn(|i| _mm256_loadu_ps(src.add(i * ss)));
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    let o = [
        _mm256_permute2f128_ps::<0x20>(u0, u4),
        _mm256_permute2f128_ps::<0x20>(u1, u5),
        _mm256_permute2f128_ps::<0x20>(u2, u6),
        _mm256_permute2f128_ps::<0x20>(u3, u7),
        _mm256_permute2f128_ps::<0x31>(u0, u4),
        _mm256_permute2f128_ps::<0x31>(u1, u5),
        _mm256_permute2f128_ps::<0x31>(u2, u6),
        _mm256_permute2f128_ps::<0x31>(u3, u7),
    ];
    for (i, v) in o.into_iter().enumerate() {
        _mm256_storeu_ps(dst.add(i * ds), v);
    }
}

/// Forward pair transform of every line of length `n` of `data` (first copied from `src`
/// when given).
fn lines(src: Option<&[f32]>, data: &mut [f32], n: usize, t: &DctPair<f32>) {
    data.par_chunks_mut(2 * n).enumerate().with_min_len(4).for_each_init(
        || (vec![Complex::new(0.0f32, 0.0); t.scratch_len()], vec![0.0f32; n]),
        |(s, spare), (i, pair)| {
            let full = pair.len() == 2 * n;
            let (a, b) = if full {
                pair.split_at_mut(n)
            } else {
                spare.fill(0.0);
                (pair, spare.as_mut_slice())
            };
            match src {
                Some(src) if full => {
                    let (sa, sb) = src[i * 2 * n..(i + 1) * 2 * n].split_at(n);
                    forward_from(t, sa, sb, a, b, s);
                }
                Some(src) => {
                    a.copy_from_slice(&src[i * 2 * n..i * 2 * n + n]);
                    forward(t, a, b, s);
                }
                None => forward(t, a, b, s),
            }
        },
    );
}

/// Inverse pair transform of every line of length `n` of `data`; returns `⟨dot, data⟩`
/// (0 without `dot`).
fn inverse_lines(data: &mut [f32], n: usize, t: &DctPair<f32>, dot: Option<&[f32]>) -> f64 {
    data.par_chunks_mut(2 * n)
        .enumerate()
        .with_min_len(4)
        .map_init(
            || (vec![Complex::new(0.0f32, 0.0); t.scratch_len()], vec![0.0f32; n]),
            |(s, spare), (i, pair)| {
                {
                    let (a, b) = if pair.len() == 2 * n {
                        pair.split_at_mut(n)
                    } else {
                        spare.fill(0.0);
                        (&mut *pair, spare.as_mut_slice())
                    };
                    inverse(t, a, b, s);
                }
                match dot {
                    Some(d) => dot_f32(&d[i * 2 * n..i * 2 * n + pair.len()], pair),
                    None => 0.0,
                }
            },
        )
        .sum()
}

crate::simd::avx2_fn!(
    /// `⟨a, b⟩` of f32 vectors on one thread: eight f32 lanes per block of 256 (vectorisable;
    /// the lanes' sums are exact enough for 256 terms), blocks summed in f64.
    /// AVX2 lanes where the CPU has them (lane by lane the same sums: the same bits).
    pub(crate) fn dot_f32(a: &[f32], b: &[f32]) -> f64 => dot_body
);

#[inline(always)]
fn dot_body(a: &[f32], b: &[f32]) -> f64 {
    let mut total = 0.0f64;
    for (x, y) in a.chunks(256).zip(b.chunks(256)) {
        let mut lanes = [0.0f32; 8];
        let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
        let (xr, yr) = (xc.remainder(), yc.remainder());
        for (p, q) in xc.zip(yc) {
            for i in 0..8 {
                lanes[i] += p[i] * q[i];
            }
        }
        let tail: f32 = xr.iter().zip(yr).map(|(p, q)| p * q).sum();
        total += lanes.iter().map(|&l| l as f64).sum::<f64>() + tail as f64;
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poisson::fast::{apply_laplacian, AxisBc};
    use ndarray::Array2;

    /// With the symbol `1/(e_u + e_v)` it inverts the Neumann Laplacian (to f32 precision) on
    /// an odd-sized grid (unpaired last lines on both axes): `L(apply(L x)) = L x`.
    #[test]
    fn inverse_symbol_inverts_the_laplacian() {
        let (h, w) = (13, 17);
        let x = Array2::from_shape_fn((h, w), |(v, u)| ((v * 7 + u * 3) % 11) as f64 - 5.0 + 0.1 * u as f64);
        let lx = apply_laplacian(&x, AxisBc::Neumann, AxisBc::Neumann);
        let mut s = NeumannSpectral32::new(h, w).unwrap();
        let (eu, ev) = s.eigenvalues();
        let symbol: Vec<f32> = (0..w * h)
            .map(|i| {
                let (ku, kv) = (i / h, i % h);
                if ku == 0 && kv == 0 {
                    0.0
                } else {
                    (1.0 / (eu[ku] + ev[kv])) as f32
                }
            })
            .collect();
        let mut data: Vec<f32> = lx.iter().map(|&v| v as f32).collect();
        s.apply_symbol(&mut data, &symbol);
        let y = Array2::from_shape_vec((h, w), data.iter().map(|&v| v as f64).collect()).unwrap();
        let ly = apply_laplacian(&y, AxisBc::Neumann, AxisBc::Neumann);
        let scale = lx.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in ly.iter().zip(lx.iter()) {
            assert!((a - b).abs() < 1e-5 * scale, "{a} vs {b}");
        }
    }
}
