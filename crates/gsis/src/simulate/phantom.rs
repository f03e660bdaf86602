//! 3D phantoms of the density excess Δρ = ρ − ρ0 (docs/dataset.md section 2): smoothed top-hat pipe
//! jets, Gaussian round jets that spread and decay along Z, hot (lighter) plumes, and
//! anisotropic Gaussian blobs, each with its analytic gradient and the region it occupies.

use serde::{Deserialize, Serialize};

use super::special::erfc;
use crate::error::{Error, Result};
use crate::geometry::Ambient;
use crate::physics;

/// Radial profile of a jet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// `½·erfc((r − R)/edge)`: flat core, smooth edge of width `edge_mm`, half height at `R`.
    #[default]
    Tophat,
    /// `exp(−r²/(2σ²))` with `σ = R/√(2 ln 2)`, so half height at `R`.
    Gaussian,
}

/// A round jet along +Z: `Δρ = A(Z)·P(r/R(Z))·N(Z)`, with radius `R(Z) = R0 + spread·(Z − Z_ref)`
/// downstream of `Z_ref` (and `R0` upstream of it),
/// amplitude `A(Z) = A0·(R0/R(Z))^decay_exponent` (a far-field round jet has exponent 1:
/// centre-line excess ∝ 1/Z while its width grows ∝ Z), centre drifting by `drift` per mm of Z,
/// and an optional nozzle exit where `N` rises from 0 to 1 over `nozzle_edge_mm`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Jet {
    /// Radial profile (default tophat).
    #[serde(default)]
    pub profile: Profile,
    /// Excess density on the axis at `z_ref_mm`, kg/m³ (negative for a hot plume). In a
    /// scene file it may instead follow from `co2_fraction` or `temperature_c`.
    #[serde(default)]
    pub delta_density_kg_m3: f64,
    /// Half-height radius `R0` at `z_ref_mm`, mm (a 22 mm pipe: 11).
    pub radius_mm: f64,
    /// Edge width of the tophat profile, mm (default 0.5).
    #[serde(default = "default_edge")]
    pub edge_mm: f64,
    /// Axis position (X, Y) at `z_ref_mm`, mm.
    #[serde(default)]
    pub centre_mm: [f64; 2],
    /// Z where radius, amplitude and centre take their given values, mm.
    #[serde(default)]
    pub z_ref_mm: f64,
    /// Growth of the radius per mm of Z (a round jet: about 0.08–0.1).
    #[serde(default)]
    pub spread: f64,
    /// Exponent of the amplitude's decay with radius (default 1, the round-jet law).
    #[serde(default = "default_decay")]
    pub decay_exponent: f64,
    /// Drift of the axis (dX/dZ, dY/dZ).
    #[serde(default)]
    pub drift: [f64; 2],
    /// Z of the nozzle exit; the jet is absent below it. None: the jet fills all Z.
    #[serde(default)]
    pub nozzle_z_mm: Option<f64>,
    /// Width of the rise at the nozzle exit, mm (default 2).
    #[serde(default = "default_nozzle_edge")]
    pub nozzle_edge_mm: f64,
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
fn default_decay() -> f64 {
    1.0
}
fn default_nozzle_edge() -> f64 {
    2.0
}

/// An anisotropic Gaussian blob, `A·exp(−½(ξ²/σ₁² + η²/σ₂² + (Z − Z_c)²/σ_z²))`, with (ξ, η) the
/// (X, Y) offsets from its centre turned by `angle_deg` about Z.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Blob {
    /// Peak excess density, kg/m³ (or from `co2_fraction` / `temperature_c` in a scene file).
    #[serde(default)]
    pub delta_density_kg_m3: f64,
    /// Centre (X, Y, Z), mm.
    pub centre_mm: [f64; 3],
    /// Standard deviations along its own axes ξ, η and along Z, mm.
    pub sigma_mm: [f64; 3],
    /// Angle of the ξ axis from +X toward +Y, degrees.
    #[serde(default)]
    pub angle_deg: f64,
    /// Instead of `delta_density_kg_m3`: a CO₂ volume fraction mixed into the ambient air.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub co2_fraction: Option<f64>,
    /// Instead of `delta_density_kg_m3`: the peak temperature of heated ambient air, °C.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature_c: Option<f64>,
}

/// One component of a phantom; a phantom is the sum of its components.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Phantom {
    /// A round jet ([`Jet`]).
    Jet(Jet),
    /// A Gaussian blob ([`Blob`]).
    Blob(Blob),
    /// A sharp-edged elliptic jet ([`super::shapes::EllipticJet`]).
    Ellipse(super::shapes::EllipticJet),
}

/// Where a component is non-negligible in the slice at one Z: a disc, and an optional inner
/// disc inside which its gradient is negligible (the flat core of a top-hat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Support {
    /// Centre (X, Y), mm.
    pub centre_mm: [f64; 2],
    /// Outer radius: beyond it |Δρ| and |∇Δρ| are below ~1e-10 of the peak, mm.
    pub radius_mm: f64,
    /// Inner radius of the region without gradient, mm (0 if none).
    pub flat_radius_mm: f64,
    /// Length over which the component varies: the ray integration step, mm.
    pub feature_mm: f64,
}

/// Half-height radius to Gaussian σ.
const HALF_MAX_TO_SIGMA: f64 = 0.849_321_800_288_019_1; // 1/√(2 ln 2)
/// Top-hat reach: erfc(5) ≈ 1.5e-12.
const TOPHAT_REACH: f64 = 5.0;
/// Gaussian reach: exp(−6.5²/2) ≈ 7e-10.
const GAUSS_REACH: f64 = 6.5;

fn resolve_amplitude(
    what: &str,
    given: f64,
    co2: Option<f64>,
    temp: Option<f64>,
    ambient: &Ambient,
) -> Result<f64> {
    let rho0 = physics::ambient_density_kg_m3(ambient);
    match (co2, temp) {
        (Some(_), Some(_)) => Err(Error::param(what, "give co2_fraction or temperature_c, not both")),
        (Some(x), None) => {
            if !(0.0..=1.0).contains(&x) || given != 0.0 {
                return Err(Error::param(
                    format!("{what}.co2_fraction"),
                    format!("{x} must be a fraction in 0..1, without delta_density_kg_m3"),
                ));
            }
            Ok(physics::mixture_density_kg_m3(ambient, x) - rho0)
        }
        (None, Some(t)) => {
            if !(t > -100.0 && t < 2000.0) || given != 0.0 {
                return Err(Error::param(
                    format!("{what}.temperature_c"),
                    format!("{t} °C is out of range or given with delta_density_kg_m3"),
                ));
            }
            Ok(physics::hot_air_density_kg_m3(ambient, t) - rho0)
        }
        (None, None) => {
            if !given.is_finite() || given == 0.0 {
                return Err(Error::param(
                    format!("{what}.delta_density_kg_m3"),
                    "must be a non-zero number (or give co2_fraction / temperature_c)",
                ));
            }
            Ok(given)
        }
    }
}

impl Phantom {
    /// Replaces a `co2_fraction` or `temperature_c` by the excess density it means in
    /// `ambient`, and checks every parameter; `what` names the component in errors.
    pub fn resolve(&mut self, what: &str, ambient: &Ambient) -> Result<()> {
        let pos = |k: &str, x: f64| -> Result<()> {
            if x > 0.0 && x.is_finite() {
                Ok(())
            } else {
                Err(Error::param(format!("{what}.{k}"), format!("{x} must be positive")))
            }
        };
        match self {
            Phantom::Jet(j) => {
                j.delta_density_kg_m3 =
                    resolve_amplitude(what, j.delta_density_kg_m3, j.co2_fraction, j.temperature_c, ambient)?;
                j.co2_fraction = None;
                j.temperature_c = None;
                pos("radius_mm", j.radius_mm)?;
                pos("edge_mm", j.edge_mm)?;
                pos("nozzle_edge_mm", j.nozzle_edge_mm)?;
                if !(j.spread.abs() < 1.0 && j.decay_exponent.abs() <= 4.0) {
                    return Err(Error::param(format!("{what}.spread"), "spread must be below 1, decay 0..4"));
                }
            }
            Phantom::Blob(b) => {
                b.delta_density_kg_m3 =
                    resolve_amplitude(what, b.delta_density_kg_m3, b.co2_fraction, b.temperature_c, ambient)?;
                b.co2_fraction = None;
                b.temperature_c = None;
                for s in b.sigma_mm {
                    pos("sigma_mm", s)?;
                }
            }
            Phantom::Ellipse(e) => {
                e.delta_density_kg_m3 =
                    resolve_amplitude(what, e.delta_density_kg_m3, e.co2_fraction, e.temperature_c, ambient)?;
                e.co2_fraction = None;
                e.temperature_c = None;
                for a in e.semi_axes_mm {
                    pos("semi_axes_mm", a)?;
                }
                pos("edge_mm", e.edge_mm)?;
                if !(e.drift[0].is_finite() && e.drift[1].is_finite() && e.angle_deg.is_finite()) {
                    return Err(Error::param(format!("{what}.drift"), "drift and angle_deg must be finite"));
                }
            }
        }
        Ok(())
    }

    /// Δρ at `p` = (X, Y, Z) mm, kg/m³.
    pub fn value(&self, p: [f64; 3]) -> f64 {
        self.value_gradient(p).0
    }

    /// Δρ (kg/m³) and its gradient (kg/m³ per mm) at `p` = (X, Y, Z) mm.
    pub fn value_gradient(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        self.slice(p[2]).value_gradient(p[0], p[1])
    }

    /// The component in the slice at `z_mm`, with everything that depends on Z alone worked
    /// out once (a ray runs at fixed Z).
    pub fn slice(&self, z_mm: f64) -> Slice {
        match self {
            Phantom::Jet(j) => j.slice(z_mm),
            Phantom::Blob(b) => b.slice(z_mm),
            Phantom::Ellipse(e) => super::shapes::ellipse_slice(e, z_mm),
        }
    }

    /// The component's support in the slice at `z_mm`; None where it is negligible.
    pub fn support(&self, z_mm: f64) -> Option<Support> {
        self.slice(z_mm).support
    }

    /// Signed peak amplitude of the component (its largest |Δρ|), kg/m³.
    pub fn amplitude_kg_m3(&self) -> f64 {
        match self {
            Phantom::Jet(j) => j.delta_density_kg_m3,
            Phantom::Blob(b) => b.delta_density_kg_m3,
            Phantom::Ellipse(e) => e.delta_density_kg_m3,
        }
    }
}

/// One component at one Z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slice {
    /// Where it matters (None: negligible in this slice).
    pub support: Option<Support>,
    kind: SliceKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SliceKind {
    Jet {
        tophat: bool,
        /// Amplitude times the nozzle factor, and their Z derivatives' parts.
        amp_noz: f64,
        damp_dz_noz: f64,
        amp_dnoz: f64,
        r_z: f64,
        dr_dz: f64,
        edge_or_sigma: f64,
        centre: [f64; 2],
        drift: [f64; 2],
    },
    Blob {
        amp_z: f64,
        dz_over_s3: f64,
        centre: [f64; 2],
        cos_sin: (f64, f64),
        inv_s2: [f64; 2],
    },
    Ellipse(super::shapes::EllipseSlice),
}

impl Slice {
    /// A slice of a [`super::shapes::EllipticJet`].
    pub(crate) fn ellipse(support: Option<Support>, s: super::shapes::EllipseSlice) -> Self {
        Slice { support, kind: SliceKind::Ellipse(s) }
    }
}

impl Slice {
    /// Δρ (kg/m³) and its gradient (kg/m³ per mm) at (X, Y) of this slice.
    pub fn value_gradient(&self, x: f64, y: f64) -> (f64, [f64; 3]) {
        match self.kind {
            SliceKind::Jet {
                tophat,
                amp_noz,
                damp_dz_noz,
                amp_dnoz,
                r_z,
                dr_dz,
                edge_or_sigma,
                centre,
                drift,
            } => {
                let (dx, dy) = (x - centre[0], y - centre[1]);
                let r = (dx * dx + dy * dy).sqrt();
                // Profile value P, ∂P/∂r and ∂P/∂R at fixed r.
                let (prof, dp_dr, dp_dradius) = if tophat {
                    let e = edge_or_sigma;
                    let s = (r - r_z) / e;
                    let g = -(-s * s).exp() / (e * std::f64::consts::PI.sqrt());
                    (0.5 * erfc(s), g, -g)
                } else {
                    let sig = edge_or_sigma;
                    let q = (-0.5 * r * r / (sig * sig)).exp();
                    // ∂P/∂σ = r²/σ³·P and σ ∝ R.
                    (q, -r / (sig * sig) * q, r * r / (sig * sig * sig) * q * HALF_MAX_TO_SIGMA)
                };
                // Radial unit vector (0 on the axis, where ∂P/∂r = 0 for both profiles).
                let (ux, uy) = if r > 1e-12 { (dx / r, dy / r) } else { (0.0, 0.0) };
                let dr_dz_at_p = -(ux * drift[0] + uy * drift[1]);
                let gz = damp_dz_noz * prof
                    + amp_noz * (dp_dradius * dr_dz + dp_dr * dr_dz_at_p)
                    + amp_dnoz * prof;
                (amp_noz * prof, [amp_noz * dp_dr * ux, amp_noz * dp_dr * uy, gz])
            }
            SliceKind::Blob { amp_z, dz_over_s3, centre, cos_sin: (cs, sn), inv_s2 } => {
                let (dx, dy) = (x - centre[0], y - centre[1]);
                let xi = cs * dx + sn * dy;
                let eta = -sn * dx + cs * dy;
                let (a, b) = (xi * inv_s2[0], eta * inv_s2[1]);
                let v = amp_z * (-0.5 * (xi * a + eta * b)).exp();
                // ∂/∂x = ∂ξ/∂x·∂/∂ξ + ∂η/∂x·∂/∂η.
                (v, [-v * (cs * a - sn * b), -v * (sn * a + cs * b), -v * dz_over_s3])
            }
            SliceKind::Ellipse(e) => e.value_gradient(x, y),
        }
    }
}

impl Jet {
    fn radius_at(&self, z: f64) -> (f64, f64) {
        // Upstream of z_ref the jet keeps its exit radius and amplitude (the potential core
        // next to the nozzle); a contracting jet (spread < 0) keeps a floor of R0/10.
        if z <= self.z_ref_mm {
            return (self.radius_mm, 0.0);
        }
        let r = self.radius_mm + self.spread * (z - self.z_ref_mm);
        let floor = 0.1 * self.radius_mm;
        if r > floor {
            (r, self.spread)
        } else {
            (floor, 0.0)
        }
    }

    fn centre_at(&self, z: f64) -> [f64; 2] {
        let dz = z - self.z_ref_mm;
        [self.centre_mm[0] + self.drift[0] * dz, self.centre_mm[1] + self.drift[1] * dz]
    }

    fn nozzle(&self, z: f64) -> (f64, f64) {
        match self.nozzle_z_mm {
            None => (1.0, 0.0),
            Some(z0) => {
                let e = self.nozzle_edge_mm;
                let s = (z - z0) / e;
                (0.5 * erfc(-s), (-s * s).exp() / (e * std::f64::consts::PI.sqrt()))
            }
        }
    }

    fn slice(&self, z: f64) -> Slice {
        let (r_z, dr_dz) = self.radius_at(z);
        let amp = if r_z == self.radius_mm {
            self.delta_density_kg_m3
        } else {
            self.delta_density_kg_m3 * (self.radius_mm / r_z).powf(self.decay_exponent)
        };
        let damp_dz = -self.decay_exponent * amp * dr_dz / r_z;
        let (noz, dnoz_dz) = self.nozzle(z);
        let tophat = self.profile == Profile::Tophat;
        let sig = r_z * HALF_MAX_TO_SIGMA;
        let centre = self.centre_at(z);
        let below_nozzle = self.nozzle_z_mm.is_some_and(|z0| z < z0 - TOPHAT_REACH * self.nozzle_edge_mm);
        let support = (!below_nozzle).then(|| {
            let (radius_mm, flat_radius_mm, feature_mm) = if tophat {
                (
                    r_z + TOPHAT_REACH * self.edge_mm,
                    (r_z - TOPHAT_REACH * self.edge_mm).max(0.0),
                    // 8-point Gauss–Legendre over 1.5 edge widths integrates the edge's
                    // exp(−s²) to ~1e-9 relative.
                    1.5 * self.edge_mm,
                )
            } else {
                // Over 2σ the Gaussian is a degree-15 polynomial to ~1e-10.
                (GAUSS_REACH * sig, 0.0, 2.0 * sig)
            };
            Support { centre_mm: centre, radius_mm, flat_radius_mm, feature_mm }
        });
        Slice {
            support,
            kind: SliceKind::Jet {
                tophat,
                amp_noz: amp * noz,
                damp_dz_noz: damp_dz * noz,
                amp_dnoz: amp * dnoz_dz,
                r_z,
                dr_dz,
                edge_or_sigma: if tophat { self.edge_mm } else { sig },
                centre,
                drift: self.drift,
            },
        }
    }
}

impl Blob {
    fn slice(&self, z: f64) -> Slice {
        let [s1, s2, s3] = self.sigma_mm;
        let dz = z - self.centre_mm[2];
        let (sn, cs) = self.angle_deg.to_radians().sin_cos();
        let support = (dz.abs() <= GAUSS_REACH * s3).then(|| Support {
            centre_mm: [self.centre_mm[0], self.centre_mm[1]],
            radius_mm: GAUSS_REACH * s1.max(s2),
            flat_radius_mm: 0.0,
            feature_mm: 2.0 * s1.min(s2),
        });
        Slice {
            support,
            kind: SliceKind::Blob {
                amp_z: self.delta_density_kg_m3 * (-0.5 * dz * dz / (s3 * s3)).exp(),
                dz_over_s3: dz / (s3 * s3),
                centre: [self.centre_mm[0], self.centre_mm[1]],
                cos_sin: (cs, sn),
                inv_s2: [1.0 / (s1 * s1), 1.0 / (s2 * s2)],
            },
        }
    }
}

/// Δρ of a whole phantom (the sum of its components) at `p`, kg/m³.
pub fn field_value(phantoms: &[Phantom], p: [f64; 3]) -> f64 {
    phantoms.iter().map(|c| c.value(p)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jets() -> Vec<Phantom> {
        vec![
            Phantom::Jet(Jet {
                profile: Profile::Gaussian,
                delta_density_kg_m3: 0.4,
                radius_mm: 8.0,
                edge_mm: 0.5,
                centre_mm: [1.0, -2.0],
                z_ref_mm: -10.0,
                spread: 0.08,
                decay_exponent: 1.0,
                drift: [0.02, -0.03],
                nozzle_z_mm: Some(-12.0),
                nozzle_edge_mm: 2.0,
                co2_fraction: None,
                temperature_c: None,
            }),
            Phantom::Jet(Jet {
                profile: Profile::Tophat,
                delta_density_kg_m3: -0.3,
                radius_mm: 6.0,
                edge_mm: 0.7,
                centre_mm: [0.0, 0.0],
                z_ref_mm: 0.0,
                spread: 0.05,
                decay_exponent: 2.0,
                drift: [0.01, 0.0],
                nozzle_z_mm: None,
                nozzle_edge_mm: 2.0,
                co2_fraction: None,
                temperature_c: None,
            }),
            Phantom::Blob(Blob {
                delta_density_kg_m3: 0.2,
                centre_mm: [3.0, 1.0, 2.0],
                sigma_mm: [4.0, 2.0, 6.0],
                angle_deg: 30.0,
                co2_fraction: None,
                temperature_c: None,
            }),
        ]
    }

    #[test]
    fn analytic_gradient_matches_central_differences() {
        let h = 1e-4;
        for c in jets() {
            for p in
                [[2.0, -1.0, -5.0], [6.5, 1.0, 3.0], [-3.0, 4.0, 10.0], [1.0, -2.0, -11.0], [0.3, 5.9, 0.7]]
            {
                let (_, g) = c.value_gradient(p);
                for k in 0..3 {
                    let (mut a, mut b) = (p, p);
                    a[k] += h;
                    b[k] -= h;
                    // erfc is a 1.2e-7 fit, so its numerical derivative carries ~1e-7/h noise.
                    let fd = (c.value(a) - c.value(b)) / (2.0 * h);
                    assert!(
                        (fd - g[k]).abs() < 2e-3 * c.amplitude_kg_m3().abs(),
                        "{c:?} {p:?} {k}: {fd} {}",
                        g[k]
                    );
                }
            }
        }
    }

    #[test]
    fn half_height_at_radius_and_negligible_beyond_support() {
        for c in jets() {
            if let Phantom::Jet(j) = &c {
                let z = 5.0;
                let (r_z, _) = j.radius_at(z);
                let cz = j.centre_at(z);
                let on_axis = c.value([cz[0], cz[1], z]);
                let at_r = c.value([cz[0] + r_z, cz[1], z]);
                assert!((at_r / on_axis - 0.5).abs() < 1e-6, "{at_r} {on_axis}");
            }
            let s = c.support(2.0).unwrap();
            let edge = [s.centre_mm[0] + s.radius_mm, s.centre_mm[1], 2.0];
            assert!(c.value(edge).abs() < 1e-9 * c.amplitude_kg_m3().abs());
        }
    }

    #[test]
    fn amplitudes_from_gas_state() {
        let amb = Ambient { temperature_c: 22.0, pressure_pa: 96_800.0, relative_humidity: 0.56 };
        let mut j = jets()[0].clone();
        if let Phantom::Jet(jj) = &mut j {
            jj.delta_density_kg_m3 = 0.0;
            jj.co2_fraction = Some(1.0);
        }
        j.resolve("phantom[0]", &amb).unwrap();
        // Paper Table 1: 1.736 kg/m³ for 100 % CO₂; ρ0 = 1.1359.
        assert!((j.amplitude_kg_m3() - (1.736 - 1.1359)).abs() < 2e-3);
        let mut bad = jets()[2].clone();
        if let Phantom::Blob(b) = &mut bad {
            b.delta_density_kg_m3 = 0.0;
        }
        let e = bad.resolve("phantom[2]", &amb).unwrap_err().to_string();
        assert!(e.contains("phantom[2]"), "{e}");
    }
}
