//! What the renderer asks of a camera's ray model (docs/dataset.md sections 1 and 9): trace a
//! pixel's ray, say whether it meets the phantom, and solve the measured displacement
//! `w(q) = w_ray(q + w(q))` of section 2.

use super::phantom::Phantom;
use super::raytrace::{self, pinhole, CameraView, RaySample};

/// A camera's rays and BOS constants, parallel (section 1) or pinhole (section 9).
pub trait Optics: Sync {
    /// `(u_c, v_c)`, px.
    fn centre_px(&self) -> [f64; 2];
    /// The nominal object pixel `s`, mm.
    fn s_mm(&self) -> f64;
    /// ρ* and `w_ray` of pixel `(u, v)`.
    fn trace(&self, phantoms: &[Phantom], u: f64, v: f64) -> RaySample;
    /// Whether the ray of pixel `(u, v)` meets the phantom.
    fn meets_support(&self, phantoms: &[Phantom], u: f64, v: f64) -> bool;
    /// `w_ray` of pixel `(u, v)`, zero where the ray misses the phantom.
    fn w_ray(&self, phantoms: &[Phantom], u: f64, v: f64) -> [f64; 2];
    /// The measured displacement at reference position `q` (section 2).
    fn solve_w_from(
        &self,
        phantoms: &[Phantom],
        q: [f64; 2],
        w_ray_q: [f64; 2],
        guess: Option<[[f64; 2]; 2]>,
    ) -> [f64; 2] {
        raytrace::solve_w_with(
            |u, v| self.w_ray(phantoms, u, v),
            || self.meets_support(phantoms, q[0], q[1]),
            q,
            w_ray_q,
            guess,
        )
    }
}

impl Optics for CameraView {
    fn centre_px(&self) -> [f64; 2] {
        self.centre_px
    }
    fn s_mm(&self) -> f64 {
        self.s_mm
    }
    fn trace(&self, phantoms: &[Phantom], u: f64, v: f64) -> RaySample {
        raytrace::trace(self, phantoms, u, v)
    }
    fn meets_support(&self, phantoms: &[Phantom], u: f64, v: f64) -> bool {
        raytrace::meets_support(self, phantoms, u, v)
    }
    fn w_ray(&self, phantoms: &[Phantom], u: f64, v: f64) -> [f64; 2] {
        raytrace::w_ray(self, phantoms, u, v)
    }
    fn solve_w_from(
        &self,
        phantoms: &[Phantom],
        q: [f64; 2],
        w_ray_q: [f64; 2],
        guess: Option<[[f64; 2]; 2]>,
    ) -> [f64; 2] {
        raytrace::solve_w_from(self, phantoms, q, w_ray_q, guess)
    }
}

impl Optics for pinhole::PinholeView {
    fn centre_px(&self) -> [f64; 2] {
        self.centre_px
    }
    fn s_mm(&self) -> f64 {
        self.s_mm
    }
    fn trace(&self, phantoms: &[Phantom], u: f64, v: f64) -> RaySample {
        pinhole::trace(self, phantoms, u, v)
    }
    fn meets_support(&self, phantoms: &[Phantom], u: f64, v: f64) -> bool {
        pinhole::meets_support(self, phantoms, u, v)
    }
    fn w_ray(&self, phantoms: &[Phantom], u: f64, v: f64) -> [f64; 2] {
        pinhole::w_ray(self, phantoms, u, v)
    }
}
