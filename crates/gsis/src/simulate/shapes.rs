//! Plumes that are not round (issue 24): a sharp-edged elliptic jet as a phantom component of
//! its own, and built-in scenes of the non-round families (an elliptic outflow, an elongated
//! Gaussian plume, two tailpipes, a kidney-shaped jet in crossflow, turbulent puffs around a
//! drifting centreline, a jet whose axis is tilted against Z, and a non-round plume on the
//! two-camera roadside rig), each made of components whose Δρ and gradient are analytic, so
//! the simulator's truth is exact.

use serde::{Deserialize, Serialize};

use super::phantom::{Blob, Jet, Phantom, Profile, Slice, Support};
use super::scene::Scene;
use super::special::erfc;
use crate::error::Result;
use crate::geometry::{Beam, ReconstructionSpec};
use crate::physics;

/// An elliptic jet along +Z, `Δρ = A·½·erfc((ρ − 1)·√(a·b)/edge)` with
/// `ρ = √(ξ²/a² + η²/b²)`, (ξ, η) the offsets from the axis turned by `angle_deg`: uniform
/// inside the ellipse of semi-axes `a`, `b`, with a smooth edge about `edge_mm` wide (exactly
/// that for a circle); the axis drifts by `drift` per mm of Z from `centre_mm` at Z = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EllipticJet {
    /// Excess density inside, kg/m³ (or from `co2_fraction` / `temperature_c`).
    #[serde(default)]
    pub delta_density_kg_m3: f64,
    /// Semi-axes `a` (along `angle_deg`) and `b`, mm.
    pub semi_axes_mm: [f64; 2],
    /// Direction of `a` from +X toward +Y, degrees.
    #[serde(default)]
    pub angle_deg: f64,
    /// Edge width, mm (default 0.5).
    #[serde(default = "default_edge")]
    pub edge_mm: f64,
    /// Axis (X, Y) at Z = 0, mm.
    #[serde(default)]
    pub centre_mm: [f64; 2],
    /// Drift of the axis (dX/dZ, dY/dZ).
    #[serde(default)]
    pub drift: [f64; 2],
    /// Instead of `delta_density_kg_m3`: a CO₂ volume fraction mixed into the ambient air.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub co2_fraction: Option<f64>,
    /// Instead of `delta_density_kg_m3`: the core temperature of heated ambient air, °C.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature_c: Option<f64>,
}

fn default_edge() -> f64 {
    0.5
}

/// Reach of the erfc edge: erfc(5) ≈ 1.5e-12.
const EDGE_REACH: f64 = 5.0;

/// An elliptic jet in one slice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EllipseSlice {
    amp: f64,
    centre: [f64; 2],
    cos_sin: (f64, f64),
    axes: [f64; 2],
    /// `√(a·b)/edge`.
    steep: f64,
    drift: [f64; 2],
}

impl EllipticJet {
    /// The slice at `z_mm`: its support and its analytic value and gradient.
    pub fn slice(&self, z_mm: f64) -> (Option<Support>, EllipseSlice) {
        let [a, b] = self.semi_axes_mm;
        let centre = [self.centre_mm[0] + self.drift[0] * z_mm, self.centre_mm[1] + self.drift[1] * z_mm];
        let (sn, cs) = self.angle_deg.to_radians().sin_cos();
        let steep = (a * b).sqrt() / self.edge_mm;
        // ρ − 1 = ±5/steep at the edge's reach; on the long axis that is a·5/steep mm out.
        let reach = a.max(b) * (1.0 + EDGE_REACH / steep);
        let inner = a.min(b) * (1.0 - EDGE_REACH / steep);
        let support = Support {
            centre_mm: centre,
            radius_mm: reach,
            flat_radius_mm: inner.max(0.0),
            feature_mm: 1.5 * self.edge_mm * a.min(b) / (a * b).sqrt(),
        };
        let s = EllipseSlice {
            amp: self.delta_density_kg_m3,
            centre,
            cos_sin: (cs, sn),
            axes: [a, b],
            steep,
            drift: self.drift,
        };
        (Some(support), s)
    }
}

impl EllipseSlice {
    /// Δρ (kg/m³) and its gradient (kg/m³ per mm) at (X, Y).
    pub fn value_gradient(&self, x: f64, y: f64) -> (f64, [f64; 3]) {
        let (cs, sn) = self.cos_sin;
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        let xi = cs * dx + sn * dy;
        let eta = -sn * dx + cs * dy;
        let [a, b] = self.axes;
        let rho = ((xi / a).powi(2) + (eta / b).powi(2)).sqrt();
        let s = (rho - 1.0) * self.steep;
        let v = self.amp * 0.5 * erfc(s);
        if rho < 1e-12 {
            return (v, [0.0, 0.0, 0.0]);
        }
        // dv/ds = −amp·exp(−s²)/√π; ds/dξ = steep·ξ/(a²ρ), ds/dη = steep·η/(b²ρ).
        let dv_ds = -self.amp * (-s * s).exp() / std::f64::consts::PI.sqrt();
        let (ds_dxi, ds_deta) = (self.steep * xi / (a * a * rho), self.steep * eta / (b * b * rho));
        let gx = dv_ds * (ds_dxi * cs - ds_deta * sn);
        let gy = dv_ds * (ds_dxi * sn + ds_deta * cs);
        // The whole pattern moves with the axis: ∂/∂Z = −drift·∇.
        let gz = -(self.drift[0] * gx + self.drift[1] * gy);
        (v, [gx, gy, gz])
    }
}

/// Names of the non-round built-in scenes.
pub const NON_ROUND_SCENES: [&str; 7] =
    ["lab-ellipse", "lab-elongated", "lab-tailpipes", "lab-kidney", "lab-puffs", "lab-tilted", "road-kidney"];

fn blob(delta: f64, centre_mm: [f64; 3], sigma_mm: [f64; 3], angle_deg: f64) -> Phantom {
    Phantom::Blob(Blob {
        delta_density_kg_m3: delta,
        centre_mm,
        sigma_mm,
        angle_deg,
        co2_fraction: None,
        temperature_c: None,
    })
}

fn tophat(delta: f64, radius_mm: f64, centre_mm: [f64; 2], drift: [f64; 2]) -> Phantom {
    Phantom::Jet(Jet {
        profile: Profile::Tophat,
        delta_density_kg_m3: delta,
        radius_mm,
        edge_mm: 0.5,
        centre_mm,
        z_ref_mm: 0.0,
        spread: 0.0,
        decay_exponent: 1.0,
        drift,
        nozzle_z_mm: None,
        nozzle_edge_mm: 2.0,
        co2_fraction: None,
        temperature_c: None,
    })
}

fn beam(name: &str, origin_mm: [f64; 3], direction: [f64; 3]) -> Beam {
    Beam { name: name.into(), origin_mm, direction }
}

/// The lab's beams and two more: along X at `y_mm`, and diagonal through the axis at Z = 3 mm.
fn lab_beams(y_mm: f64) -> Vec<Beam> {
    vec![
        beam("res-horizontal", [-500.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        beam("res-vertical", [0.0, 500.0, 0.0], [0.0, -1.0, 0.0]),
        beam("res-offset", [-500.0, y_mm, -4.0], [1.0, 0.0, 0.0]),
        beam("res-diagonal", [-400.0, -400.0, 3.0], [1.0, 1.0, 0.0]),
    ]
}

/// What makes a lab scene: name, description, phantoms and beams on the lab's rig.
pub(crate) type LabScene<'a> = &'a dyn Fn(&str, &str, Vec<Phantom>, Vec<Beam>) -> Result<Scene>;

/// The non-round built-in `name` (one of [`NON_ROUND_SCENES`]), or `None` for another name.
/// `lab` makes the lab scene (the 6-camera rig of `lab-pipe`) with the given phantoms.
pub(crate) fn non_round_scene(
    name: &str,
    lab: LabScene,
    road: &dyn Fn() -> Result<Scene>,
) -> Option<Result<Scene>> {
    let amb =
        crate::geometry::Ambient { temperature_c: 22.0, pressure_pa: 96_800.0, relative_humidity: 0.56 };
    let rho0 = physics::ambient_density_kg_m3(&amb);
    let co2 = |x: f64| physics::mixture_density_kg_m3(&amb, x) - rho0;
    // Columns along Z: a σ_z far beyond the ±10 mm volume.
    const LONG: f64 = 400.0;
    Some(match name {
        "lab-ellipse" => lab(
            name,
            "sharp-edged elliptic outflow of 100 % CO2, 24 x 12 mm, turned 35 deg",
            vec![Phantom::Ellipse(EllipticJet {
                delta_density_kg_m3: co2(1.0),
                semi_axes_mm: [12.0, 6.0],
                angle_deg: 35.0,
                edge_mm: 0.5,
                centre_mm: [1.5, -1.0],
                drift: [0.0, 0.0],
                co2_fraction: None,
                temperature_c: None,
            })],
            lab_beams(3.0),
        ),
        "lab-elongated" => lab(
            name,
            "elongated Gaussian plume of CO2, 7 x 2.5 mm sigma, turned 35 deg",
            vec![blob(co2(1.0), [-1.0, 2.0, 0.0], [7.0, 2.5, LONG], 35.0)],
            lab_beams(4.0),
        ),
        "lab-tailpipes" => lab(
            name,
            "two tailpipes 18 mm apart: uniform outflows of 10 mm, 100 % and 70 % CO2",
            vec![
                tophat(co2(1.0), 5.0, [-8.0, 4.5], [0.0, 0.0]),
                tophat(co2(0.7), 5.0, [7.5, -3.5], [0.0, 0.0]),
            ],
            lab_beams(4.5),
        ),
        "lab-kidney" => lab(
            name,
            "jet bent by a crossflow along +X: two lobes of the vortex pair and the bridge upwind",
            vec![
                blob(co2(0.8), [-0.5, 6.0, 0.0], [5.0, 3.0, LONG], 70.0),
                blob(co2(0.8), [-0.5, -6.0, 0.0], [5.0, 3.0, LONG], -70.0),
                blob(co2(0.45), [-3.5, 0.0, 0.0], [2.0, 5.0, LONG], 0.0),
            ],
            lab_beams(6.0),
        ),
        "lab-puffs" => {
            // Puffs shed along a centreline drifting by 0.3 mm per mm of Z, each off it by a
            // few mm, of different sizes and strengths.
            let puffs = [
                (-9.0, [1.5, -2.0], [3.5, 2.5, 3.0], 20.0, 0.6),
                (-5.0, [-2.5, 2.0], [3.0, 3.0, 3.5], 0.0, 0.8),
                (-1.0, [3.0, 2.5], [4.0, 2.5, 3.0], -40.0, 0.7),
                (2.5, [-3.0, -2.0], [2.5, 3.5, 3.0], 60.0, 0.9),
                (6.0, [2.0, -3.0], [3.5, 3.0, 3.5], 10.0, 0.6),
                (9.5, [-1.0, 3.5], [3.0, 2.0, 3.0], -15.0, 0.7),
            ];
            let ph = puffs
                .iter()
                .map(|&(z, off, sig, ang, x)| blob(co2(x), [0.3 * z + off[0], off[1], z], sig, ang))
                .collect();
            lab(
                name,
                "turbulent puffs of CO2 around a centreline drifting 0.3 mm/mm in X",
                ph,
                lab_beams(2.5),
            )
        }
        "lab-tilted" => lab(
            name,
            "16 mm pipe jet of CO2 whose axis leans 21 deg against Z (drift 0.35, 0.15)",
            vec![tophat(co2(1.0), 8.0, [1.0, -1.0], [0.35, 0.15])],
            lab_beams(-1.0),
        ),
        "road-kidney" => road().and_then(|mut s| {
            // The car's exhaust bent by the wind into two lobes, 120 mm across, on the roadside
            // rig's two cameras: a shape Abel inversion cannot hold.
            let amp = s.phantoms[0].amplitude_kg_m3();
            s.name = name.into();
            s.description = "roadside 2-camera rig, exhaust plume bent into two lobes 120 mm across".into();
            s.phantoms = vec![
                blob(amp, [-5.0, 30.0, 0.0], [30.0, 15.0, 2000.0], 70.0),
                blob(amp, [-5.0, -30.0, 0.0], [30.0, 15.0, 2000.0], -70.0),
            ];
            s.rig.beams.push(beam("res-offset", [-3000.0, 30.0, 20.0], [1.0, 0.0, 0.0]));
            s.finish()
        }),
        _ => return None,
    })
}

/// The recon grid of the lab's non-round scenes: that of `lab-pipe`.
pub(crate) const LAB_GRID: ReconstructionSpec = ReconstructionSpec {
    diameter_mm: Some(60.0),
    voxel_mm: Some(0.5),
    z_range_mm: Some([-10.0, 10.0]),
    dz_mm: None,
};

/// [`EllipseSlice`] as a phantom's slice.
pub(crate) fn ellipse_slice(e: &EllipticJet, z_mm: f64) -> Slice {
    let (support, s) = e.slice(z_mm);
    Slice::ellipse(support, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elliptic_jet_gradient_matches_finite_differences_and_area() {
        let e = EllipticJet {
            delta_density_kg_m3: 0.6,
            semi_axes_mm: [12.0, 6.0],
            angle_deg: 35.0,
            edge_mm: 0.5,
            centre_mm: [1.5, -1.0],
            drift: [0.2, -0.1],
            co2_fraction: None,
            temperature_c: None,
        };
        let f = |p: [f64; 3]| e.slice(p[2]).1.value_gradient(p[0], p[1]);
        for p in [[9.0, 5.0, 0.3], [1.0, -7.0, -2.0], [11.0, 8.5, 1.0], [-6.0, -6.0, 4.0]] {
            let (_, g) = f(p);
            for i in 0..3 {
                let mut a = p;
                let mut b = p;
                a[i] -= 1e-5;
                b[i] += 1e-5;
                let fd = (f(b).0 - f(a).0) / 2e-5;
                assert!((fd - g[i]).abs() <= 1e-5 * (1.0 + fd.abs()), "{p:?} axis {i}: {fd} vs {}", g[i]);
            }
        }
        // Area of the half-level set: π·a·b (the edge is symmetric about ρ = 1 to first order).
        let h = 0.05;
        let mut cells = 0usize;
        for iy in -400..400 {
            for ix in -400..400 {
                let (x, y) = (1.5 + ix as f64 * h, -1.0 + iy as f64 * h);
                if e.slice(0.0).1.value_gradient(x, y).0 >= 0.3 {
                    cells += 1;
                }
            }
        }
        let area = cells as f64 * h * h;
        let want = std::f64::consts::PI * 72.0;
        assert!((area / want - 1.0).abs() < 0.01, "{area} vs {want}");
    }
}
