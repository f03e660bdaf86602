//! Exact O(N log N) solver of the 5-point Poisson problem (eq. (2)/(B10) of the paper) by
//! DCT-II (cell-centred Neumann axes) and DST-I (Dirichlet axes; Dirichlet rows solved directly
//! along v after the u transform), in f64.
//!
//! The discrete problem, per axis of length `N`:
//! - [`AxisBc::Neumann`]: `(L ρ)[n] = ρ[n−1] − 2ρ[n] + ρ[n+1]` with mirror ghosts `ρ[−1] = ρ[0]`,
//!   `ρ[N] = ρ[N−1]` (zero flux through the faces half a pixel outside the image). Its
//!   eigenvectors are `cos(πk(n+½)/N)` (DCT-II), eigenvalues `2cos(πk/N) − 2 = −4sin²(πk/2N)` (the sine
//!   form keeps the small ones accurate).
//! - [`AxisBc::Dirichlet`]: nodes `0` and `N−1` hold `ρ = 0` (the paper's first and last rows);
//!   the equation holds at `1..N−2`, eigenvectors `sin(π(k+1)j/(N−1))` (DST-I), eigenvalues
//!   `2cos(π(k+1)/(N−1)) − 2`.
//!
//! `L = L_u + L_v`. With both axes Neumann `L` is singular (constants); the solver removes the
//! mean of the right-hand side (the compatibility condition) and returns the zero-mean solution.
//! Inhomogeneous Neumann data (measured flux) is the caller's: it enters the right-hand side
//! (see [`crate::poisson::rhs`]).

mod dct_pair;
pub mod neumann32;
mod pack;

use std::sync::Arc;

use ndarray::Array2;
use rayon::prelude::*;
use rustdct::{DctPlanner, Dst1};
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use dct_pair::DctPair;

use crate::poisson::{Error, Result};

/// Boundary condition of one image axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisBc {
    /// Zero-flux (mirror) boundary half a pixel outside the first and last node; any measured
    /// flux enters through the right-hand side.
    Neumann,
    /// `ρ = 0` on the first and last node.
    Dirichlet,
}

enum Transform {
    Dct(DctPair),
    Dst(Arc<dyn Dst1<f64>>),
}

/// Per-worker scratch of the line transforms.
struct Scratch {
    complex: Vec<Complex<f64>>,
    real: Vec<f64>,
    /// Partner of an unpaired last line.
    spare: Vec<f64>,
}

/// One axis: its transform, eigenvalues and the normalisation of the inverse.
struct AxisPlan {
    n: usize,
    transform: Transform,
    /// Eigenvalue per spectral index (length `n`; for Dirichlet index `j` is mode `j−1` and the
    /// entries 0 and `n−1` are unused).
    eig: Vec<f64>,
    /// Factor that makes `inverse(forward(x)) = x`.
    norm: f64,
}

impl AxisPlan {
    fn new(planner: &mut DctPlanner<f64>, fft: &mut FftPlanner<f64>, n: usize, bc: AxisBc) -> Self {
        let pi = std::f64::consts::PI;
        match bc {
            AxisBc::Neumann => {
                let t = DctPair::new(fft, n);
                let eig = (0..n).map(|k| -4.0 * (0.5 * pi * k as f64 / n as f64).sin().powi(2)).collect();
                AxisPlan { n, transform: Transform::Dct(t), eig, norm: 1.0 / n as f64 }
            }
            AxisBc::Dirichlet => {
                let m = n - 2;
                let t = planner.plan_dst1(m);
                let mut eig = vec![1.0; n];
                for (j, e) in eig.iter_mut().enumerate().take(n - 1).skip(1) {
                    *e = -4.0 * (0.5 * pi * j as f64 / (m + 1) as f64).sin().powi(2);
                }
                AxisPlan { n, transform: Transform::Dst(t), eig, norm: 2.0 / (m + 1) as f64 }
            }
        }
    }

    fn scratch(&self) -> Scratch {
        let (c, r) = match &self.transform {
            Transform::Dct(t) => (t.scratch_len(), 0),
            Transform::Dst(t) => (0, t.get_scratch_len()),
        };
        Scratch { complex: vec![Complex::new(0.0, 0.0); c], real: vec![0.0; r], spare: vec![0.0; self.n] }
    }

    /// Forward transform of two lines.
    fn forward(&self, a: &mut [f64], b: &mut [f64], s: &mut Scratch) {
        match &self.transform {
            Transform::Dct(t) => t.forward(a, b, &mut s.complex),
            Transform::Dst(t) => {
                for line in [a, b] {
                    let n = self.n;
                    line[0] = 0.0;
                    line[n - 1] = 0.0;
                    // rustdct's DST-I leaves two entries of its FFT buffer unwritten and relies
                    // on them being 0: reused scratch must be cleared.
                    s.real.fill(0.0);
                    t.process_dst1_with_scratch(&mut line[1..n - 1], &mut s.real);
                }
            }
        }
    }

    /// Inverse transform of two lines (up to `norm`).
    fn inverse(&self, a: &mut [f64], b: &mut [f64], s: &mut Scratch) {
        match &self.transform {
            Transform::Dct(t) => t.inverse(a, b, &mut s.complex),
            Transform::Dst(t) => {
                for line in [a, b] {
                    let n = self.n;
                    s.real.fill(0.0);
                    t.process_dst1_with_scratch(&mut line[1..n - 1], &mut s.real);
                    line[0] = 0.0;
                    line[n - 1] = 0.0;
                }
            }
        }
    }

    /// Whether spectral index `j` is a real mode (Dirichlet end nodes are not).
    fn is_mode(&self, j: usize) -> bool {
        match self.transform {
            Transform::Dct(_) => true,
            Transform::Dst(_) => j > 0 && j + 1 < self.n,
        }
    }
}

/// A planned solver for one image size and pair of boundary conditions; reuse it across frames.
pub struct FastPoisson {
    height: usize,
    width: usize,
    rows: AxisBc,
    cols: AxisBc,
    u: AxisPlan,
    v: AxisPlan,
    /// Transposed work buffer `(W, H)`.
    transposed: Vec<f64>,
    /// Reciprocal pivots of the Dirichlet-rows sweeps, planned on first use.
    pivots: Vec<f64>,
}

impl FastPoisson {
    /// Plans the solver for `(height, width)` images; `rows` is the condition on the first and
    /// last row (the v axis), `cols` that on the first and last column (the u axis).
    pub fn new(height: usize, width: usize, rows: AxisBc, cols: AxisBc) -> Result<Self> {
        let min = |bc: AxisBc| if bc == AxisBc::Dirichlet { 3 } else { 2 };
        if height < min(rows) || width < min(cols) {
            return Err(Error::param(
                "poisson grid",
                format!("{width}×{height} px is too small for the boundary conditions ({cols:?} columns, {rows:?} rows)"),
            ));
        }
        let mut planner = DctPlanner::new();
        let mut fft = FftPlanner::new();
        let u = AxisPlan::new(&mut planner, &mut fft, width, cols);
        let v = AxisPlan::new(&mut planner, &mut fft, height, rows);
        Ok(FastPoisson {
            height,
            width,
            rows,
            cols,
            u,
            v,
            transposed: vec![0.0; width * height],
            pivots: Vec::new(),
        })
    }

    /// `(height, width)` of the planned grid.
    pub fn shape(&self) -> (usize, usize) {
        (self.height, self.width)
    }

    /// Boundary conditions `(rows, cols)`.
    pub fn boundary(&self) -> (AxisBc, AxisBc) {
        (self.rows, self.cols)
    }

    /// Whether the operator is singular (Neumann on both axes: ρ fixed up to a constant).
    pub(crate) fn is_singular(&self) -> bool {
        self.rows == AxisBc::Neumann && self.cols == AxisBc::Neumann
    }

    /// Solves `L ρ = f` in place: `f` (H, W) in, ρ out. Entries of `f` on Dirichlet nodes are
    /// ignored and ρ is 0 there. With Neumann on both axes the mean of `f` is removed first and
    /// the zero-mean solution returned.
    pub fn solve(&mut self, f: &mut Array2<f64>) -> Result<()> {
        if f.dim() != (self.height, self.width) {
            return Err(Error::Shape {
                what: "poisson right-hand side".into(),
                expected: vec![self.height, self.width],
                found: f.shape().to_vec(),
            });
        }
        let data =
            f.as_slice_mut().ok_or_else(|| Error::param("poisson right-hand side", "not contiguous"))?;
        self.solve_slice(data);
        Ok(())
    }

    /// [`Self::solve`] on a row-major `(H, W)` slice (length checked by the caller: panics on a
    /// wrong length, which is a programming error).
    pub(crate) fn solve_slice(&mut self, data: &mut [f64]) {
        if self.rows == AxisBc::Dirichlet {
            self.solve_dirichlet_rows(data);
            return;
        }
        let (u, v) = (&self.u, &self.v);
        let norm = u.norm * v.norm;
        // Non-modes (Dirichlet end nodes) and the null mode get an infinite or zero sum and
        // become 0.
        let ev: Vec<f64> =
            (0..v.n).map(|kv| if v.is_mode(kv) { v.eig[kv] } else { f64::NEG_INFINITY }).collect();
        let eu: Vec<f64> =
            (0..u.n).map(|ku| if u.is_mode(ku) { u.eig[ku] } else { f64::NEG_INFINITY }).collect();
        self.spectral(data, |ku, line| {
            let e_u = eu[ku];
            for (x, &e) in line.iter_mut().zip(&ev) {
                let denom = e_u + e;
                *x = if denom != 0.0 { *x * norm / denom } else { 0.0 };
            }
        });
    }

    /// Dirichlet rows: transform along u only; each u-mode `ku` is then the tridiagonal system
    /// `x[j−1] + (e_u − 2) x[j] + x[j+1] = f̂[j]` along v with `x = 0` on the first and last
    /// row, solved directly (Thomas; diagonally dominant since e_u ≤ 0). This is the same
    /// discrete solution as the DST-I route, without its transform: for 480 rows that is a
    /// length-958 = 2·479 FFT (479 is prime), four times the cost of the whole DCT solve.
    /// The sweeps run down the rows with all modes of a row side by side (contiguous, no
    /// transpose); the reciprocal pivots depend only on the grid and are planned once.
    fn solve_dirichlet_rows(&mut self, data: &mut [f64]) {
        let (h, w) = (self.height, self.width);
        assert_eq!(data.len(), h * w, "poisson grid {w}×{h}");
        let u = &self.u;
        if self.pivots.is_empty() {
            self.pivots = thomas_pivots(u, h);
        }
        rows_apply(data, u, AxisPlan::forward);
        let inv = &self.pivots;
        let norm = u.norm;
        data[..w].fill(0.0);
        data[(h - 1) * w..].fill(0.0);
        for (x, &p) in data[w..2 * w].iter_mut().zip(&inv[w..2 * w]) {
            *x *= norm * p;
        }
        for j in 2..h - 1 {
            let (done, rest) = data.split_at_mut(j * w);
            let prev = &done[(j - 1) * w..];
            for ((x, &p), &y) in rest[..w].iter_mut().zip(&inv[j * w..(j + 1) * w]).zip(prev) {
                *x = (*x * norm - y) * p;
            }
        }
        for j in (1..h - 2).rev() {
            let (head, next) = data.split_at_mut((j + 1) * w);
            let row = &mut head[j * w..];
            for ((x, &p), &y) in row.iter_mut().zip(&inv[j * w..(j + 1) * w]).zip(&next[..w]) {
                *x -= p * y;
            }
        }
        for ku in (0..w).filter(|&ku| !u.is_mode(ku)) {
            for j in 0..h {
                data[j * w + ku] = 0.0;
            }
        }
        rows_apply(data, u, AxisPlan::inverse);
    }

    /// Eigenvalues of `L` per spectral index along u (length W) and v (length H): a function of
    /// the operator is applied by [`Self::apply_symbol`] with a symbol built from them.
    /// For a Dirichlet axis the entries 0 and `n−1` are not modes.
    pub fn eigenvalues(&self) -> (&[f64], &[f64]) {
        (&self.u.eig, &self.v.eig)
    }

    /// Applies the operator that the transforms diagonalise with eigenvalue `symbol[ku·H + kv]`
    /// for mode `(ku, kv)` (layout `(W, H)`): `data ← C⁻¹ diag(symbol) C data`. With
    /// `symbol = 1/(e_u + e_v)` (0 for the null mode) this is `Self::solve_slice`; other
    /// functions of the Laplacian (a preconditioner of `L²`, a smoothing) cost the same.
    pub fn apply_symbol(&mut self, data: &mut [f64], symbol: &[f64]) {
        let (h, w) = (self.height, self.width);
        assert_eq!(symbol.len(), h * w, "symbol of a {w}×{h} grid");
        let norm = self.u.norm * self.v.norm;
        let (du, dv) = (self.cols == AxisBc::Dirichlet, self.rows == AxisBc::Dirichlet);
        self.spectral(data, |ku, line| {
            if du && (ku == 0 || ku + 1 == w) {
                line.fill(0.0);
                return;
            }
            for (kv, (x, &s)) in line.iter_mut().zip(&symbol[ku * h..(ku + 1) * h]).enumerate() {
                *x = if dv && (kv == 0 || kv + 1 == h) { 0.0 } else { *x * norm * s };
            }
        });
    }

    /// Forward transforms on both axes, `scale(ku, line over kv)` on the spectrum, inverse
    /// transforms.
    fn spectral(&mut self, data: &mut [f64], scale: impl Fn(usize, &mut [f64]) + Sync) {
        let (h, w) = (self.height, self.width);
        assert_eq!(data.len(), h * w, "poisson grid {w}×{h}");
        let (u, v) = (&self.u, &self.v);
        rows_apply(data, u, AxisPlan::forward);
        transpose(data, &mut self.transposed, h, w);
        let t = &mut self.transposed;
        // Along v, line ku of `t` is u-mode ku: transform, scale and transform back while the
        // pair of lines is in cache.
        t.par_chunks_mut(2 * h).enumerate().with_min_len(4).for_each_init(
            || v.scratch(),
            |s, (i, pair)| {
                let ku = 2 * i;
                if pair.len() == 2 * h {
                    let (a, b) = pair.split_at_mut(h);
                    v.forward(a, b, s);
                    scale(ku, a);
                    scale(ku + 1, b);
                    v.inverse(a, b, s);
                } else {
                    let mut spare = std::mem::take(&mut s.spare);
                    spare.fill(0.0);
                    v.forward(pair, &mut spare, s);
                    scale(ku, pair);
                    v.inverse(pair, &mut spare, s);
                    s.spare = spare;
                }
            },
        );
        transpose(t, data, w, h);
        rows_apply(data, u, AxisPlan::inverse);
    }
}

/// Reciprocal Thomas pivots `1/(d − 1/previous)` with `d = e_u − 2`, row-major `(H, W)`, for
/// the Dirichlet-rows sweeps (rows 0 and H−1 unused).
fn thomas_pivots(u: &AxisPlan, h: usize) -> Vec<f64> {
    let w = u.n;
    let mut inv = vec![0.0; h * w];
    for ku in 0..w {
        let d = u.eig[ku] - 2.0;
        let mut p = 1.0 / d;
        inv[w + ku] = p;
        for j in 2..h - 1 {
            p = 1.0 / (d - p);
            inv[j * w + ku] = p;
        }
    }
    inv
}

/// Applies the pair transform `op` of `axis` to every contiguous line of `data`, two at a time,
/// in parallel with scratch per worker.
fn rows_apply(data: &mut [f64], axis: &AxisPlan, op: fn(&AxisPlan, &mut [f64], &mut [f64], &mut Scratch)) {
    let len = axis.n;
    data.par_chunks_mut(2 * len).with_min_len(4).for_each_init(
        || axis.scratch(),
        |s, pair| {
            if pair.len() == 2 * len {
                let (a, b) = pair.split_at_mut(len);
                op(axis, a, b, s);
            } else {
                let mut spare = std::mem::take(&mut s.spare);
                spare.fill(0.0);
                op(axis, pair, &mut spare, s);
                s.spare = spare;
            }
        },
    );
}

/// Blocked transpose of a row-major `(rows, cols)` array into `(cols, rows)`.
pub(super) fn transpose<T: Copy + Send + Sync>(src: &[T], dst: &mut [T], rows: usize, cols: usize) {
    const B: usize = 32;
    dst.par_chunks_mut(rows * B).enumerate().for_each(|(cb, out)| {
        let c0 = cb * B;
        let c1 = (c0 + B).min(cols);
        for r0 in (0..rows).step_by(B) {
            let r1 = (r0 + B).min(rows);
            for c in c0..c1 {
                let o = &mut out[(c - c0) * rows..(c - c0 + 1) * rows];
                for r in r0..r1 {
                    o[r] = src[r * cols + c];
                }
            }
        }
    });
}

/// Applies the discrete operator `L` of this module (for tests and residuals): `out = L ρ` on
/// equation nodes, 0 on Dirichlet nodes.
pub fn apply_laplacian(rho: &Array2<f64>, rows: AxisBc, cols: AxisBc) -> Array2<f64> {
    let (h, w) = rho.dim();
    let mut out = Array2::zeros((h, w));
    let at = |v: isize, u: isize| -> f64 {
        // Neumann mirrors the ghost onto the boundary node; Dirichlet nodes are 0 and never
        // reached as ghosts since their own equation is not formed.
        let vv = v.clamp(0, h as isize - 1) as usize;
        let uu = u.clamp(0, w as isize - 1) as usize;
        rho[[vv, uu]]
    };
    for v in 0..h {
        if rows == AxisBc::Dirichlet && (v == 0 || v == h - 1) {
            continue;
        }
        for u in 0..w {
            if cols == AxisBc::Dirichlet && (u == 0 || u == w - 1) {
                continue;
            }
            let (vi, ui) = (v as isize, u as isize);
            let c = rho[[v, u]];
            out[[v, u]] = at(vi - 1, ui) + at(vi + 1, ui) + at(vi, ui - 1) + at(vi, ui + 1) - 4.0 * c;
        }
    }
    out
}
