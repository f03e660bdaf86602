//! The fast solver's transforms in f32 for the Neumann–Neumann grid (DCT-II on both axes, see
//! [`super::fast`]): functions of the 5-point Laplacian applied spectrally at half the memory
//! traffic of f64, for preconditioners (flow refinement) where f32's 1e-7 suffices.

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::dct_pair::DctPair;
use crate::error::{Error, Result};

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
    pub fn apply_symbol_dot(&mut self, src: &[f32], out: &mut [f32], symbol: &[f32]) -> f64 {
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

/// Columns per strip of the column pass (a multiple of 2: the pair transform takes two).
const STRIP: usize = 16;

/// A pointer to the field shared by the strips, each of which touches only its own columns.
#[derive(Clone, Copy)]
struct Field(*mut f32);
// SAFETY: the strips write disjoint columns and nothing else reads the field meanwhile.
unsafe impl Send for Field {}
unsafe impl Sync for Field {}

/// Forward pair transform along v of every column of the row-major `(h, w)` `data`, the
/// symbol (`symbol[ku·h + kv]`, times `norm`), and the inverse transform, strip by strip.
fn columns(data: &mut [f32], w: usize, h: usize, t: &DctPair<f32>, symbol: &[f32], norm: f32) {
    let strips = w.div_ceil(STRIP);
    let field = Field(data.as_mut_ptr());
    (0..strips).into_par_iter().with_min_len(2).for_each_init(
        || (vec![Complex::new(0.0f32, 0.0); t.scratch_len()], vec![0.0f32; STRIP * h], vec![0.0f32; h]),
        |(s, block, spare), k| {
            let field = field;
            let (c0, c1) = (k * STRIP, ((k + 1) * STRIP).min(w));
            let cols = c1 - c0;
            // SAFETY: rows of `data` (length h·w), this strip's columns c0..c1 only (disjoint
            // from every other strip's), not aliased by any other live reference.
            let row = |r: usize| unsafe { std::slice::from_raw_parts_mut(field.0.add(r * w + c0), cols) };
            for r in 0..h {
                for (j, &x) in row(r).iter().enumerate() {
                    block[j * h + r] = x;
                }
            }
            let scale = |ku: usize, line: &mut [f32]| {
                for (x, &m) in line.iter_mut().zip(&symbol[ku * h..(ku + 1) * h]) {
                    *x *= norm * m;
                }
            };
            for (i, pair) in block[..cols * h].chunks_mut(2 * h).enumerate() {
                let ku = c0 + 2 * i;
                if pair.len() == 2 * h {
                    let (a, b) = pair.split_at_mut(h);
                    t.forward(a, b, s);
                    scale(ku, a);
                    scale(ku + 1, b);
                    t.inverse(a, b, s);
                } else {
                    spare.fill(0.0);
                    t.forward(pair, spare, s);
                    scale(ku, pair);
                    t.inverse(pair, spare, s);
                }
            }
            for r in 0..h {
                for (j, x) in row(r).iter_mut().enumerate() {
                    *x = block[j * h + r];
                }
            }
        },
    );
}

/// Forward pair transform of every line of length `n` of `data` (first copied from `src`
/// when given).
fn lines(src: Option<&[f32]>, data: &mut [f32], n: usize, t: &DctPair<f32>) {
    data.par_chunks_mut(2 * n).enumerate().with_min_len(4).for_each_init(
        || (vec![Complex::new(0.0f32, 0.0); t.scratch_len()], vec![0.0f32; n]),
        |(s, spare), (i, pair)| {
            if let Some(src) = src {
                pair.copy_from_slice(&src[i * 2 * n..i * 2 * n + pair.len()]);
            }
            let (a, b) = if pair.len() == 2 * n {
                pair.split_at_mut(n)
            } else {
                spare.fill(0.0);
                (pair, spare.as_mut_slice())
            };
            t.forward(a, b, s);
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
                    t.inverse(a, b, s);
                }
                match dot {
                    Some(d) => dot_f32(&d[i * 2 * n..i * 2 * n + pair.len()], pair),
                    None => 0.0,
                }
            },
        )
        .sum()
}

/// `⟨a, b⟩` of f32 vectors on one thread: eight f32 lanes per block of 256 (vectorisable;
/// the lanes' sums are exact enough for 256 terms), blocks summed in f64.
#[inline]
pub(crate) fn dot_f32(a: &[f32], b: &[f32]) -> f64 {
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
