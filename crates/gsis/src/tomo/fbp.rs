//! Filtered back projection for parallel beams, `f(x) = Σ_k Δθ·(p_k ∗ g)(t_k(x))` with the
//! Ram-Lak or Shepp–Logan ramp kernel `g` in closed form (Kak and Slaney 1988, eqs. 3.61, 3.70).

use ndarray::{Array2, ArrayView2};

use super::projector::Projector;

/// Ramp filter of [`fbp`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Filter {
    /// The band-limited ramp `|ω|` (Ram-Lak).
    RamLak,
    /// The ramp times a sinc window (Shepp–Logan), less noisy.
    #[default]
    SheppLogan,
}

/// Parameters of [`fbp`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FbpParams {
    /// Ramp kernel (default Shepp–Logan).
    pub filter: Filter,
}

/// Spatial ramp kernel at lag `k` bins for spacing `dt` (mm), 1/mm².
fn kernel(filter: Filter, k: i64, dt: f64) -> f64 {
    let pi2 = std::f64::consts::PI * std::f64::consts::PI;
    match filter {
        Filter::RamLak => {
            if k == 0 {
                1.0 / (4.0 * dt * dt)
            } else if k % 2 == 0 {
                0.0
            } else {
                -1.0 / (pi2 * (k * k) as f64 * dt * dt)
            }
        }
        Filter::SheppLogan => -2.0 / (pi2 * dt * dt * (4.0 * (k * k) as f64 - 1.0)),
    }
}

/// FBP of `sino` (ρ* in kg/m², `(views, bins)`), views taken as sampling 180° evenly
/// (`Δθ = π/views`); returns Δρ in kg/m³ `(n, n)`, 0 outside the disc.
pub fn fbp(proj: &Projector, sino: ArrayView2<f32>, p: &FbpParams) -> Array2<f32> {
    let g = proj.geometry();
    let (nv, bins, dt) = (g.views(), g.bins, g.pixel_mm);
    let taps: Vec<f64> = (0..bins as i64).map(|k| kernel(p.filter, k, dt)).collect();
    let mut q = vec![0.0f32; nv * bins];
    for k in 0..nv {
        for j in 0..bins {
            let mut acc = 0.0;
            for i in 0..bins {
                acc += taps[j.abs_diff(i)] * sino[[k, i]] as f64 * 1e3;
            }
            q[k * bins + j] = (acc * dt) as f32;
        }
    }
    let n = g.n;
    let mut x = vec![0.0f32; n * n];
    let mut scratch = vec![0.0f64; proj.scratch_len()];
    proj.adjoint(&q, proj.disc(), &mut x, &mut scratch);
    // Aᵀ weighs each view by h²/Δt; back projection wants Δθ.
    let scale = (std::f64::consts::PI / nv as f64 * dt / (g.voxel_mm * g.voxel_mm)) as f32;
    Array2::from_shape_vec((n, n), x.into_iter().map(|v| v * scale).collect()).expect("shape")
}
