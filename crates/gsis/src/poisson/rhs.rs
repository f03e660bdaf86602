//! Right-hand side of the Poisson problem from the measured gradient `∇ρ* = −c·w_ray`
//! (docs/dataset.md section 2): the discrete divergence with the boundary data of each mode.
//!
//! The gradient `g` is known per pixel; on the edge between two neighbours it is taken as their
//! mean, `g_e`. The equation of node `i` is the flux balance of its cell,
//! `Σ_faces (ρ_j − ρ_i) = Σ_faces ±g_e`, which is the 5-point Laplacian = central divergence
//! inside the image. It is also the normal equation of the least-squares integration
//! `min Σ_e (ρ_j − ρ_i − g_e)²`. On a face half a pixel outside the image:
//! - measured flux: the flux is known to be `g·n` there and appears on both sides of the
//!   balance, so it cancels: the face is simply left out (exact where a jet leaves the image);
//! - zero flux (the paper's lateral Neumann condition): the operator takes the face flux as 0
//!   while the data carry the boundary pixel's gradient, which is wrong wherever `∂ρ*/∂u ≠ 0`.

use ndarray::{Array2, ArrayView3};

/// How the data on a pair of opposite image edges enter the right-hand side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeData {
    /// Neumann with the measured flux `∂ρ*/∂n = −c·(w·n)` (cancels from the balance).
    MeasuredFlux,
    /// Neumann with zero flux imposed on the operator; the data keep their boundary gradient.
    ZeroFlux,
    /// Dirichlet `ρ* = 0` on the first and last line: their own equations are not formed.
    Dirichlet,
}

/// Divergence right-hand side `f` (H, W) from the gradient `g` (H, W, 2), `[..,0] = ∂ρ*/∂u`,
/// `[..,1] = ∂ρ*/∂v` in kg/m² per pixel. `rows` applies to the first and last row, `cols` to
/// the first and last column.
pub fn divergence(g: ArrayView3<f64>, rows: EdgeData, cols: EdgeData) -> Array2<f64> {
    let (h, w, _) = g.dim();
    let g = g.as_standard_layout();
    divergence_flat(g.as_slice().expect("standard layout"), h, w, 1.0, rows, cols)
}

/// [`divergence`] of `scale·w` from a flat (H, W, 2) slice (the displacement itself, f32 or f64).
pub(crate) fn divergence_flat<T: Copy + Into<f64> + Sync>(
    g: &[T],
    h: usize,
    w: usize,
    scale: f64,
    rows: EdgeData,
    cols: EdgeData,
) -> Array2<f64> {
    use rayon::prelude::*;
    let mut f = Array2::<f64>::zeros((h, w));
    if h < 2 || w < 2 {
        return f;
    }
    let line = |v: usize| &g[v * w * 2..(v + 1) * w * 2];
    f.as_slice_mut().expect("fresh array").par_chunks_mut(w).enumerate().for_each(|(v, out)| {
        let cur = line(v);
        let gu = |u: usize| scale * cur[2 * u].into();
        // u: right face minus left face; inside, the pixel's own value cancels.
        out[0] = 0.5 * (gu(0) + gu(1)) - face_out(gu(0), cols);
        for (u, o) in out.iter_mut().enumerate().take(w - 1).skip(1) {
            *o = 0.5 * (gu(u + 1) - gu(u - 1));
        }
        out[w - 1] = face_out(gu(w - 1), cols) - 0.5 * (gu(w - 2) + gu(w - 1));
        // v: lower face minus upper face.
        let gv = |row: &[T], u: usize| scale * row[2 * u + 1].into();
        if v == 0 {
            let next = line(1);
            for (u, o) in out.iter_mut().enumerate() {
                let c = gv(cur, u);
                *o += 0.5 * (c + gv(next, u)) - face_out(c, rows);
            }
        } else if v == h - 1 {
            let prev = line(h - 2);
            for (u, o) in out.iter_mut().enumerate() {
                let c = gv(cur, u);
                *o += face_out(c, rows) - 0.5 * (gv(prev, u) + c);
            }
        } else {
            let (prev, next) = (line(v - 1), line(v + 1));
            for (u, o) in out.iter_mut().enumerate() {
                *o += 0.5 * (gv(next, u) - gv(prev, u));
            }
        }
    });
    f
}

/// Data flux on a face outside the image.
fn face_out(g_boundary: f64, mode: EdgeData) -> f64 {
    match mode {
        // Cancels against the operator's own (measured) face flux.
        EdgeData::MeasuredFlux => 0.0,
        // The operator claims 0 while the data say g: the paper's lateral error.
        EdgeData::ZeroFlux => g_boundary,
        // Dirichlet lines have no equation; the value is never used.
        EdgeData::Dirichlet => 0.0,
    }
}
