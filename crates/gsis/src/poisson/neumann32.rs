//! The fast solver's transforms in f32 for the Neumann–Neumann grid (DCT-II on both axes, see
//! [`super::fast`]): functions of the 5-point Laplacian applied spectrally at half the memory
//! traffic of f64, for preconditioners (flow refinement) where f32's 1e-7 suffices.

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::dct_pair::DctPair;
use super::fast::transpose;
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
    transposed: Vec<f32>,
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
            transposed: vec![0.0; width * height],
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
        let (h, w) = (self.height, self.width);
        assert!(data.len() == h * w && symbol.len() == h * w, "spectral grid {w}×{h}");
        let norm = 1.0 / (h * w) as f32;
        lines(data, w, &self.u, true);
        transpose(data, &mut self.transposed, h, w);
        let v = &self.v;
        self.transposed.par_chunks_mut(2 * h).enumerate().with_min_len(4).for_each_init(
            || (vec![Complex::new(0.0f32, 0.0); v.scratch_len()], vec![0.0f32; h]),
            |(s, spare), (i, pair)| {
                let scale = |ku: usize, line: &mut [f32]| {
                    for (x, &m) in line.iter_mut().zip(&symbol[ku * h..(ku + 1) * h]) {
                        *x *= norm * m;
                    }
                };
                if pair.len() == 2 * h {
                    let (a, b) = pair.split_at_mut(h);
                    v.forward(a, b, s);
                    scale(2 * i, a);
                    scale(2 * i + 1, b);
                    v.inverse(a, b, s);
                } else {
                    spare.fill(0.0);
                    v.forward(pair, spare, s);
                    scale(2 * i, pair);
                    v.inverse(pair, spare, s);
                }
            },
        );
        transpose(&self.transposed, data, w, h);
        lines(data, w, &self.u, false);
    }
}

/// Forward or inverse pair transform of every line of length `n` of `data`.
fn lines(data: &mut [f32], n: usize, t: &DctPair<f32>, forward: bool) {
    data.par_chunks_mut(2 * n).with_min_len(4).for_each_init(
        || (vec![Complex::new(0.0f32, 0.0); t.scratch_len()], vec![0.0f32; n]),
        |(s, spare), pair| {
            let (a, b) = if pair.len() == 2 * n {
                pair.split_at_mut(n)
            } else {
                spare.fill(0.0);
                (pair, spare.as_mut_slice())
            };
            if forward {
                t.forward(a, b, s);
            } else {
                t.inverse(a, b, s);
            }
        },
    );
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
