//! Exact O(N log N) solver of the 5-point Poisson problem (eq. (2)/(B10) of the paper) by
//! DCT-II (cell-centred Neumann axes) and DST-I (Dirichlet axes), in f64.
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
//! (see [`super::rhs`]).

use std::sync::Arc;

use ndarray::Array2;
use rayon::prelude::*;
use rustdct::{DctPlanner, Dst1, TransformType2And3};

use crate::error::{Error, Result};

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
    Dct(Arc<dyn TransformType2And3<f64>>),
    Dst(Arc<dyn Dst1<f64>>),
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
    scratch_len: usize,
}

impl AxisPlan {
    fn new(planner: &mut DctPlanner<f64>, n: usize, bc: AxisBc) -> Self {
        let pi = std::f64::consts::PI;
        match bc {
            AxisBc::Neumann => {
                let t = planner.plan_dct2(n);
                let scratch_len = t.get_scratch_len();
                let eig = (0..n).map(|k| -4.0 * (0.5 * pi * k as f64 / n as f64).sin().powi(2)).collect();
                AxisPlan { n, transform: Transform::Dct(t), eig, norm: 2.0 / n as f64, scratch_len }
            }
            AxisBc::Dirichlet => {
                let m = n - 2;
                let t = planner.plan_dst1(m);
                let scratch_len = t.get_scratch_len();
                let mut eig = vec![1.0; n];
                for (j, e) in eig.iter_mut().enumerate().take(n - 1).skip(1) {
                    *e = -4.0 * (0.5 * pi * j as f64 / (m + 1) as f64).sin().powi(2);
                }
                AxisPlan { n, transform: Transform::Dst(t), eig, norm: 2.0 / (m + 1) as f64, scratch_len }
            }
        }
    }

    fn forward(&self, line: &mut [f64], scratch: &mut [f64]) {
        match &self.transform {
            Transform::Dct(t) => t.process_dct2_with_scratch(line, scratch),
            Transform::Dst(t) => {
                let n = self.n;
                line[0] = 0.0;
                line[n - 1] = 0.0;
                // rustdct's DST-I leaves two entries of its FFT buffer unwritten and relies on
                // them being 0: reused scratch must be cleared.
                scratch.fill(0.0);
                t.process_dst1_with_scratch(&mut line[1..n - 1], scratch);
            }
        }
    }

    fn inverse(&self, line: &mut [f64], scratch: &mut [f64]) {
        match &self.transform {
            Transform::Dct(t) => t.process_dct3_with_scratch(line, scratch),
            Transform::Dst(t) => {
                let n = self.n;
                scratch.fill(0.0);
                t.process_dst1_with_scratch(&mut line[1..n - 1], scratch);
                line[0] = 0.0;
                line[n - 1] = 0.0;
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
        let u = AxisPlan::new(&mut planner, width, cols);
        let v = AxisPlan::new(&mut planner, height, rows);
        Ok(FastPoisson { height, width, rows, cols, u, v, transposed: vec![0.0; width * height] })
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
    pub fn is_singular(&self) -> bool {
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
        let (h, w) = (self.height, self.width);
        let data =
            f.as_slice_mut().ok_or_else(|| Error::param("poisson right-hand side", "not contiguous"))?;
        let (u, v) = (&self.u, &self.v);
        rows_apply(data, w, u.scratch_len, |line, s| u.forward(line, s));
        transpose(data, &mut self.transposed, h, w);
        let t = &mut self.transposed;
        rows_apply(t, h, v.scratch_len, |line, s| v.forward(line, s));
        // Spectral division: row ku of `t` holds the v-spectrum of u-mode ku.
        let norm = u.norm * v.norm;
        t.par_chunks_mut(h).enumerate().for_each(|(ku, line)| {
            let eu = u.eig[ku];
            let u_mode = u.is_mode(ku);
            for (kv, x) in line.iter_mut().enumerate() {
                let denom = eu + v.eig[kv];
                *x = if u_mode && v.is_mode(kv) && denom != 0.0 { *x * norm / denom } else { 0.0 };
            }
        });
        rows_apply(t, h, v.scratch_len, |line, s| v.inverse(line, s));
        transpose(t, data, w, h);
        rows_apply(data, w, u.scratch_len, |line, s| u.inverse(line, s));
        Ok(())
    }
}

/// Applies `op` to every contiguous line of length `len`, in parallel, scratch per worker.
fn rows_apply(data: &mut [f64], len: usize, scratch_len: usize, op: impl Fn(&mut [f64], &mut [f64]) + Sync) {
    data.par_chunks_mut(len).with_min_len(8).for_each_init(|| vec![0.0; scratch_len], |s, line| op(line, s));
}

/// Blocked transpose of a row-major `(rows, cols)` array into `(cols, rows)`.
fn transpose(src: &[f64], dst: &mut [f64], rows: usize, cols: usize) {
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
