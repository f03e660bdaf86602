//! The BOS ray tracer for `pinhole` rigs (docs/dataset.md section 9): each pixel's straight
//! ray runs from the camera's entrance pupil through the phantom to the background plane, and
//! to first order the deflected ray meets the background displaced by
//! `δ = (1/n0)·∫₀^{L_B} (L_B − l)·∇⊥n dl` (perpendicular to the ray), `∇n = G·∇Δρ`. That δ,
//! carried along the ray into the background plane, is Δ; its components along `(r, e)` over
//! the background's pixel size `pitch·Z_CB/Z_i` are `Δ_px`, and `w_ray = −Δ_px`.

use super::{RaySample, GL8};
use crate::geometry::pinhole::{dot, scale, sub, PinholeCamera, PixelRay};
use crate::geometry::Camera;
use crate::simulate::phantom::Phantom;

/// Supports are taken this much wider than a component's slice support: along a chord the
/// ray's Z changes by the chord times its slope (at most a few per cent at road scale), and a
/// drifting or spreading jet's support with it.
const SUPPORT_MARGIN: f64 = 1.05;

/// A camera's pinhole optics and BOS constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeView {
    /// The rays.
    pub camera: PinholeCamera,
    /// The principal point `(u_c, v_c)`, px.
    pub centre_px: [f64; 2],
    /// The nominal object pixel `s` (section 1), mm: places the calibration markers.
    pub s_mm: f64,
    /// `G/n0`, m³/kg: turns `∫(L_B − l)·∇Δρ dl` (kg/m³ per mm, mm, mm) into mm at the background.
    pub g_over_n0: f64,
}

impl PinholeView {
    /// The view of `camera` for (aligned) images of `width × height`; None where its pose is
    /// invalid (which rig validation refuses first).
    pub fn new(camera: &Camera, width: usize, height: usize, n0: f64, g_m3_per_kg: f64) -> Option<Self> {
        let pin = PinholeCamera::new(camera, width, height).ok()?;
        Some(PinholeView {
            camera: pin,
            centre_px: pin.principal_px,
            s_mm: camera.object_pixel_mm(),
            g_over_n0: g_m3_per_kg / n0,
        })
    }
}

/// The stretch `[l0, l1]` of `ray` within a component's support, None where it misses it.
fn chord(ray: &PixelRay, comp: &Phantom) -> Option<(f64, f64, f64)> {
    let [dx, dy, _] = ray.direction;
    let dd = dx * dx + dy * dy;
    if !(dd > 0.0) {
        return None;
    }
    // The support at the ray's Z where it passes the world axis, then again at its Z where it
    // passes that support's centre (the support moves with Z for a drifting jet).
    let mut z = ray.at(ray.nearest_axis_length_mm())[2];
    let mut found = None;
    for _ in 0..2 {
        let sup = comp.support(z)?;
        let c = sup.centre_mm;
        let lc = ((c[0] - ray.origin_mm[0]) * dx + (c[1] - ray.origin_mm[1]) * dy) / dd;
        let p = ray.at(lc);
        let off2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
        let radius = SUPPORT_MARGIN * sup.radius_mm;
        if off2 >= radius * radius {
            return None;
        }
        let half = (radius * radius - off2).sqrt() / dd.sqrt();
        found = Some((lc - half, lc + half, sup.feature_mm));
        z = p[2];
    }
    found
}

/// Whether the ray of pixel `(u, v)` meets any component's support (cheap pre-test).
pub(crate) fn meets_support(view: &PinholeView, phantoms: &[Phantom], u: f64, v: f64) -> bool {
    let ray = view.camera.ray(u, v);
    phantoms.iter().any(|comp| chord(&ray, comp).is_some())
}

/// Traces the ray of pixel `(u, v)`: `ρ* = ∫Δρ dl` along it and `w_ray` from the first-order
/// displacement at the background (section 9), each component over its own chord in composite
/// 8-point Gauss–Legendre segments no longer than its feature length.
pub fn trace(view: &PinholeView, phantoms: &[Phantom], u: f64, v: f64) -> RaySample {
    let cam = &view.camera;
    let ray = cam.ray(u, v);
    let lb = ray.background_length_mm;
    let mut rho_star = 0.0;
    // ∫(L_B − l)·∇Δρ dl, kg/m³ (gradient per mm times mm²).
    let mut lever = [0.0f64; 3];
    for comp in phantoms {
        let Some((a, b, step)) = chord(&ray, comp) else { continue };
        let n = ((b - a) / step).ceil().max(1.0) as usize;
        let h = (b - a) / n as f64;
        for k in 0..n {
            let mid = a + (k as f64 + 0.5) * h;
            for &(x, wgt) in &GL8 {
                let l = mid + 0.5 * h * x;
                let (val, g) = comp.value_gradient(ray.at(l));
                let wl = 0.5 * h * wgt;
                rho_star += wl * val;
                let arm = wl * (lb - l);
                for i in 0..3 {
                    lever[i] += arm * g[i];
                }
            }
        }
    }
    let w_ray_px = if lever == [0.0; 3] {
        [0.0, 0.0]
    } else {
        background_shift_px(cam, &ray, lever, view.g_over_n0).map(|x| -x)
    };
    RaySample { line_integral_kg_m2: rho_star * 1e-3, w_ray_px }
}

/// `Δ_px` of section 9 from `∫(L_B − l)·∇Δρ dl` along `ray`: its part perpendicular to the
/// ray, times `G/n0`, is δ (mm); carried along the ray into the background plane it is Δ,
/// whose components along `(r, e)` over the background pixel are `Δ_px`.
pub(crate) fn background_shift_px(
    cam: &PinholeCamera,
    ray: &PixelRay,
    lever: [f64; 3],
    g_over_n0: f64,
) -> [f64; 2] {
    let a = ray.direction;
    let delta = scale(sub(lever, scale(a, dot(lever, a))), g_over_n0);
    // Δ = δ − λ·a with Δ·d = 0: the point P_B + δ slid along the ray onto the plane.
    let big = sub(delta, scale(a, dot(delta, cam.d) / dot(a, cam.d)));
    let px = cam.background_pixel_mm();
    [dot(big, cam.r) / px, dot(big, cam.e) / px]
}

/// `w_ray` of pixel `(u, v)`, px; zero without tracing where no ray meets the phantom.
pub fn w_ray(view: &PinholeView, phantoms: &[Phantom], u: f64, v: f64) -> [f64; 2] {
    if meets_support(view, phantoms, u, v) {
        trace(view, phantoms, u, v).w_ray_px
    } else {
        [0.0, 0.0]
    }
}

#[cfg(test)]
mod tests;
