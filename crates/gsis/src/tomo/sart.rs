//! SART, the simultaneous algebraic reconstruction technique of Andersen and Kak (1984) used by
//! the paper (Sect. 2.6.2): one view at a time,
//! `x_j ← x_j + λ/C_j·Σ_i A_ij (b_i − (A x)_i)/R_i` with `R_i = Σ_j A_ij`, `C_j = Σ_i A_ij`
//! over that view's rays, then bounds and support.

use ndarray::{Array2, ArrayView2};

use super::projector::{Projector, Support};
use super::regularised::data_sign;
use crate::tomo::{Error, Result};

/// Order in which views are visited within a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Order {
    /// As given.
    Sequential,
    /// Each next view as far in angle from the previous ones as possible (golden-ratio
    /// stepping through the list), which speeds convergence.
    #[default]
    Spread,
}

/// Value bounds applied after every view update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Bounds {
    /// None.
    None,
    /// Δρ keeps the sign of the data (≥ 0 for a dense plume, ≤ 0 for a hot one).
    #[default]
    Sign,
    /// `[lo, hi]` in kg/m³.
    Range(f64, f64),
}

/// Parameters of [`sart`].
#[derive(Debug, Clone, PartialEq)]
pub struct SartParams {
    /// Sweeps through all views (default 10).
    pub iterations: usize,
    /// Relaxation λ in (0, 2) (default 0.5).
    pub relaxation: f64,
    /// View order (default spread).
    pub order: Order,
    /// Bounds (default: the sign of the data).
    pub bounds: Bounds,
    /// Warm start, Δρ in kg/m³ `(n, n)` (default zeros).
    pub init: Option<Array2<f32>>,
}

impl Default for SartParams {
    fn default() -> Self {
        SartParams { iterations: 10, relaxation: 0.5, order: Order::Spread, bounds: Bounds::Sign, init: None }
    }
}

impl SartParams {
    /// Checks every field's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        Error::check(self.iterations >= 1, "iterations", || "must be at least 1".into())?;
        Error::check(self.relaxation > 0.0 && self.relaxation < 2.0, "relaxation", || {
            format!("{} is outside (0, 2)", self.relaxation)
        })?;
        match self.bounds {
            Bounds::Range(lo, hi) if !(lo.is_finite() && hi.is_finite() && lo < hi) => {
                Err(Error::param("bounds", format!("[{lo}, {hi}] is not a range lo < hi")))
            }
            _ => Ok(()),
        }
    }
}

/// View order of one sweep.
pub(crate) fn view_order(views: usize, order: Order) -> Vec<usize> {
    match order {
        Order::Sequential => (0..views).collect(),
        Order::Spread => {
            let mut used = vec![false; views];
            let mut out = Vec::with_capacity(views);
            let golden = 0.618_033_988_75;
            let mut pos = 0.0f64;
            while out.len() < views {
                let mut k = ((pos * views as f64) as usize).min(views - 1);
                while used[k] {
                    k = (k + 1) % views;
                }
                used[k] = true;
                out.push(k);
                pos = (pos + golden).fract();
            }
            out
        }
    }
}

/// SART on the disc: `sino` is ρ* in kg/m² `(views, bins)`; returns Δρ in kg/m³ `(n, n)`.
pub fn sart(proj: &Projector, sino: ArrayView2<f32>, p: &SartParams) -> Result<Array2<f32>> {
    sart_on(proj, proj.disc(), sino, p)
}

/// SART restricted to `support`.
pub(crate) fn sart_on(
    proj: &Projector,
    support: &Support,
    sino: ArrayView2<f32>,
    p: &SartParams,
) -> Result<Array2<f32>> {
    let g = proj.geometry();
    let (n, nv, bins) = (g.n, g.views(), g.bins);
    if !(p.relaxation > 0.0 && p.relaxation < 2.0) {
        return Err(Error::param("sart.relaxation", format!("{} is outside (0, 2)", p.relaxation)));
    }
    let (lo, hi) = match p.bounds {
        Bounds::None => (f32::NEG_INFINITY, f32::INFINITY),
        Bounds::Sign => {
            if data_sign(sino) < 0.0 {
                (f32::NEG_INFINITY, 0.0)
            } else {
                (0.0, f32::INFINITY)
            }
        }
        Bounds::Range(a, b) => (a as f32, b as f32),
    };
    let mut x = vec![0.0f32; n * n];
    if let Some(init) = &p.init {
        if init.dim() != (n, n) {
            return Err(Error::Shape {
                what: "sart.init".into(),
                expected: vec![n, n],
                found: init.shape().to_vec(),
            });
        }
        let init = init.as_standard_layout();
        let src = init.as_slice().expect("standard");
        support.for_each(|q| x[q] = src[q]);
    }
    let b: Vec<f32> = sino.iter().map(|&v| v * 1e3).collect();
    let mut scratch = vec![0.0f64; proj.scratch_len()];
    let ones = vec![1.0f32; n * n];
    let mut row_sum = vec![0.0f32; nv * bins];
    proj.forward(&ones, support, &mut row_sum, &mut scratch);
    // One view's column sum is the voxel's whole weight h²/Δt (both interpolation weights),
    // the same for every voxel whose rays reach the detector.
    let col = (g.voxel_mm * g.voxel_mm / g.pixel_mm) as f32;
    let relax = p.relaxation as f32;
    let mut r = vec![0.0f32; bins];
    let mut upd = vec![0.0f32; n * n];
    let order = view_order(nv, p.order);
    for _ in 0..p.iterations {
        for &k in &order {
            proj.forward_views(k..k + 1, &x, support, &mut r, &mut scratch);
            for j in 0..bins {
                let rs = row_sum[k * bins + j];
                r[j] = if rs > 1e-6 { (b[k * bins + j] - r[j]) / rs } else { 0.0 };
            }
            proj.adjoint_views(k..k + 1, &r, support, &mut upd, &mut scratch);
            support.for_each(|q| x[q] = (x[q] + relax * upd[q] / col).clamp(lo, hi));
        }
    }
    Ok(Array2::from_shape_vec((n, n), x).expect("shape"))
}
