//! The BOS ray tracer: integrates Δρ and ∇⊥Δρ numerically along each pixel's parallel ray
//! through any phantom, giving ρ* = ∫Δρ dl and `w_ray = −(K/pitch)·(G/n0)·∫∇⊥Δρ dl`
//! (docs/dataset.md section 2; eqs. (A2), (A8) and (B4) of the paper), and solves `w(q) = w_ray(q + w(q))`.

use super::phantom::Phantom;
use crate::geometry::Camera;

/// A camera's parallel-ray geometry and BOS constants in one place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    /// Viewing direction `d`.
    pub d: [f64; 3],
    /// Row axis `e_t`.
    pub e_t: [f64; 3],
    /// Axis crossing `(u_c, v_c)`, px.
    pub centre_px: [f64; 2],
    /// Object pixel `s`, mm.
    pub s_mm: f64,
    /// BOS lever `K`, mm.
    pub k_mm: f64,
    /// Pixel pitch, mm.
    pub pitch_mm: f64,
    /// `−(K/pitch)·(G/n0)`: px of `w_ray` per kg/m³ of `∫∇⊥Δρ dl` (gradient per mm, dl in mm,
    /// which is the same number as per metre and metres).
    pub w_px_per_gradient: f64,
}

impl CameraView {
    /// The view of `camera` for stored (aligned) images of `width × height`, ambient index
    /// `n0` and Gladstone–Dale constant `g_m3_per_kg`.
    pub fn new(camera: &Camera, width: usize, height: usize, n0: f64, g_m3_per_kg: f64) -> Self {
        let k_mm = camera.lever_mm();
        let pitch_mm = camera.pixel_pitch_mm();
        CameraView {
            d: camera.view_direction(),
            e_t: camera.row_axis(),
            centre_px: camera.principal_point(width, height),
            s_mm: camera.object_pixel_mm(),
            k_mm,
            pitch_mm,
            w_px_per_gradient: -(k_mm / pitch_mm) * g_m3_per_kg / n0,
        }
    }

    /// (Z, t) in mm of the ray of (aligned) pixel `(u, v)`.
    pub(crate) fn ray_coords_mm(&self, u: f64, v: f64) -> (f64, f64) {
        ((u - self.centre_px[0]) * self.s_mm, (v - self.centre_px[1]) * self.s_mm)
    }
}

/// What one ray gives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RaySample {
    /// `ρ* = ∫Δρ dl`, kg/m².
    pub line_integral_kg_m2: f64,
    /// `(w_u, w_v)_ray`, px.
    pub w_ray_px: [f64; 2],
}

/// 8-point Gauss–Legendre nodes and weights on [−1, 1] (Abramowitz & Stegun Table 25.4).
const GL8: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329, 0.313_706_645_877_887_27),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_27),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_2, 0.101_228_536_290_376_26),
];

/// Traces the ray of aligned pixel `(u, v)` (sub-pixel positions allowed) through `phantoms`.
/// Each component is integrated over its own chord, in composite 8-point Gauss–Legendre
/// segments no longer than its feature length; a top-hat's flat core, where the gradient
/// vanishes, takes one segment.
pub fn trace(view: &CameraView, phantoms: &[Phantom], u: f64, v: f64) -> RaySample {
    let (z, t) = view.ray_coords_mm(u, v);
    let base = [t * view.e_t[0], t * view.e_t[1], z];
    let (mut rho_star, mut gz, mut gt) = (0.0, 0.0, 0.0);
    for comp in phantoms {
        let slice = comp.slice(z);
        let Some(sup) = slice.support else { continue };
        let c = sup.centre_mm;
        let off = t - (c[0] * view.e_t[0] + c[1] * view.e_t[1]);
        if off.abs() >= sup.radius_mm {
            continue;
        }
        let lc = c[0] * view.d[0] + c[1] * view.d[1];
        let half = (sup.radius_mm * sup.radius_mm - off * off).sqrt();
        let mut integrate = |a: f64, b: f64, step: f64| {
            let n = ((b - a) / step).ceil().max(1.0) as usize;
            let h = (b - a) / n as f64;
            for k in 0..n {
                let mid = a + (k as f64 + 0.5) * h;
                for &(x, wgt) in &GL8 {
                    let l = mid + 0.5 * h * x;
                    let (val, g) = slice.value_gradient(base[0] + l * view.d[0], base[1] + l * view.d[1]);
                    let wl = 0.5 * h * wgt;
                    rho_star += wl * val;
                    gz += wl * g[2];
                    gt += wl * (g[0] * view.e_t[0] + g[1] * view.e_t[1]);
                }
            }
        };
        if off.abs() < sup.flat_radius_mm {
            let inner = (sup.flat_radius_mm * sup.flat_radius_mm - off * off).sqrt();
            integrate(lc - half, lc - inner, sup.feature_mm);
            integrate(lc - inner, lc + inner, f64::INFINITY);
            integrate(lc + inner, lc + half, sup.feature_mm);
        } else {
            integrate(lc - half, lc + half, sup.feature_mm);
        }
    }
    RaySample {
        // dl in mm → m.
        line_integral_kg_m2: rho_star * 1e-3,
        w_ray_px: [view.w_px_per_gradient * gz, view.w_px_per_gradient * gt],
    }
}

/// Whether the ray of aligned pixel `(u, v)` meets any component's support (cheap pre-test).
pub(crate) fn meets_support(view: &CameraView, phantoms: &[Phantom], u: f64, v: f64) -> bool {
    let (z, t) = view.ray_coords_mm(u, v);
    phantoms.iter().any(|comp| {
        comp.support(z).is_some_and(|s| {
            (t - (s.centre_mm[0] * view.e_t[0] + s.centre_mm[1] * view.e_t[1])).abs() < s.radius_mm
        })
    })
}

/// `w_ray` of aligned pixel `(u, v)`, px; zero without tracing where no ray meets the phantom.
pub fn w_ray(view: &CameraView, phantoms: &[Phantom], u: f64, v: f64) -> [f64; 2] {
    if meets_support(view, phantoms, u, v) {
        trace(view, phantoms, u, v).w_ray_px
    } else {
        [0.0, 0.0]
    }
}

/// The measured displacement at reference position `q`: the root of `w = w_ray(q + w)`
/// (section 2), by Newton's method with a finite-difference Jacobian, to 1e-7 px. Plain
/// fixed-point iteration contracts only by |∂w_ray/∂p|, which reaches 0.9 at a pipe's edge.
pub fn solve_w(view: &CameraView, phantoms: &[Phantom], q: [f64; 2]) -> [f64; 2] {
    solve_w_from(view, phantoms, q, w_ray(view, phantoms, q[0], q[1]), None)
}

/// [`solve_w`] given `w_ray(q)` already traced (the first guess) and optionally a guess of
/// `∂w_ray/∂p` near `q` (`[[∂w_u/∂u, ∂w_u/∂v], [∂w_v/∂u, ∂w_v/∂v]]`, e.g. from neighbouring
/// pixels); the Jacobian is re-measured by finite differences whenever a step fails to halve
/// the residual, so a poor guess costs time, never accuracy.
pub(crate) fn solve_w_from(
    view: &CameraView,
    phantoms: &[Phantom],
    q: [f64; 2],
    w_ray_q: [f64; 2],
    gradient_guess: Option<[[f64; 2]; 2]>,
) -> [f64; 2] {
    solve_w_with(
        |u, v| w_ray(view, phantoms, u, v),
        || meets_support(view, phantoms, q[0], q[1]),
        q,
        w_ray_q,
        gradient_guess,
    )
}

/// [`solve_w_from`] for any ray model: `w_ray_at(u, v)` gives `w_ray` of a pixel and
/// `meets_q()` whether the ray of `q` meets the phantom at all.
pub(crate) fn solve_w_with(
    w_ray_at: impl Fn(f64, f64) -> [f64; 2],
    meets_q: impl FnOnce() -> bool,
    q: [f64; 2],
    w_ray_q: [f64; 2],
    gradient_guess: Option<[[f64; 2]; 2]>,
) -> [f64; 2] {
    let f = |w: [f64; 2]| w_ray_at(q[0] + w[0], q[1] + w[1]);
    let mut w = w_ray_q;
    if w == [0.0, 0.0] && !meets_q() {
        return w;
    }
    const H: f64 = 1e-3;
    let jac = |g: [[f64; 2]; 2]| [[1.0 - g[0][0], -g[0][1]], [-g[1][0], 1.0 - g[1][1]]];
    // J = I − ∂w_ray/∂p.
    let mut j = gradient_guess.map(jac);
    let mut last = f64::INFINITY;
    for _ in 0..40 {
        let r0 = f(w);
        let res = [w[0] - r0[0], w[1] - r0[1]];
        let size = res[0].abs().max(res[1].abs());
        if size < 1e-7 {
            break;
        }
        if j.is_none() || size > 0.5 * last {
            let ru = f([w[0] + H, w[1]]);
            let rv = f([w[0], w[1] + H]);
            j = Some(jac([
                [(ru[0] - r0[0]) / H, (rv[0] - r0[0]) / H],
                [(ru[1] - r0[1]) / H, (rv[1] - r0[1]) / H],
            ]));
        }
        last = size;
        let jj = j.expect("set above");
        let det = jj[0][0] * jj[1][1] - jj[0][1] * jj[1][0];
        if !(det.abs() > 1e-6) {
            // A caustic: the flow image folds here; keep the fixed-point value.
            w = r0;
            continue;
        }
        w[0] -= (jj[1][1] * res[0] - jj[0][1] * res[1]) / det;
        w[1] -= (-jj[1][0] * res[0] + jj[0][0] * res[1]) / det;
    }
    w
}

pub mod pinhole;

#[cfg(test)]
mod tests;
