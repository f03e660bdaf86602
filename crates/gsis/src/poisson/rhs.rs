//! Right-hand side of the Poisson problem from the measured gradient `∇ρ* = −c·w_ray`
//! (DATASET.md section 2): the discrete divergence with the boundary data of each mode.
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
    let mut f = Array2::<f64>::zeros((h, w));
    for v in 0..h {
        for u in 0..w {
            let gu = g[[v, u, 0]];
            let gv = g[[v, u, 1]];
            // Right face minus left face, u direction.
            let right = if u + 1 < w { 0.5 * (gu + g[[v, u + 1, 0]]) } else { face_out(gu, cols) };
            let left = if u > 0 { 0.5 * (gu + g[[v, u - 1, 0]]) } else { face_out(gu, cols) };
            let down = if v + 1 < h { 0.5 * (gv + g[[v + 1, u, 1]]) } else { face_out(gv, rows) };
            let up = if v > 0 { 0.5 * (gv + g[[v - 1, u, 1]]) } else { face_out(gv, rows) };
            f[[v, u]] = right - left + down - up;
        }
    }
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
