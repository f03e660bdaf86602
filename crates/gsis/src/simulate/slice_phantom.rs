//! Analytic plume phantoms (Gaussian jets, uniform pipes) with their exact parallel-beam line
//! integrals, the truth against which projectors and reconstructions are checked.

use ndarray::Array2;

use crate::tomo::Geometry;

/// One analytic component of a cross-section; densities Δρ in kg/m³, positions in mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Blob {
    /// `amp·exp(−r²/(2σ²))` about `(x, y)`.
    Gaussian {
        /// Centre X, mm.
        x_mm: f64,
        /// Centre Y, mm.
        y_mm: f64,
        /// Standard deviation σ, mm.
        sigma_mm: f64,
        /// Peak Δρ, kg/m³.
        amp_kg_m3: f64,
    },
    /// A uniform disc (the outflow of a pipe) of radius `r` about `(x, y)`.
    Disc {
        /// Centre X, mm.
        x_mm: f64,
        /// Centre Y, mm.
        y_mm: f64,
        /// Radius, mm.
        radius_mm: f64,
        /// Δρ inside, kg/m³.
        amp_kg_m3: f64,
    },
    /// An ellipse of semi-axes `a` (along the direction `angle_deg` from +X toward +Y) and `b`:
    /// uniform inside (`gaussian` false: a sharp-edged plume) or
    /// `amp·exp(−½(ξ²/a² + η²/b²))` (`gaussian` true: `a`, `b` are the σ).
    Ellipse {
        /// Centre X, mm.
        x_mm: f64,
        /// Centre Y, mm.
        y_mm: f64,
        /// Semi-axis (or σ) along `angle_deg`, mm.
        a_mm: f64,
        /// Semi-axis (or σ) across, mm.
        b_mm: f64,
        /// Direction of `a` from +X toward +Y, degrees.
        angle_deg: f64,
        /// Peak Δρ, kg/m³.
        amp_kg_m3: f64,
        /// Gaussian profile instead of a uniform one.
        gaussian: bool,
    },
}

/// Width of an ellipse of semi-axes `(a, b)` turned by `angle_deg` along the projection
/// direction `e_t = (−sin θ, cos θ)`: `w² = a²(e_t·u)² + b²(e_t·v)²`, with `u` the `a` axis.
fn ellipse_width_mm(a: f64, b: f64, angle_deg: f64, theta_deg: f64) -> f64 {
    let (s, c) = theta_deg.to_radians().sin_cos();
    let (sa, ca) = angle_deg.to_radians().sin_cos();
    let eu = -s * ca + c * sa;
    let ev = s * sa + c * ca;
    (a * a * eu * eu + b * b * ev * ev).sqrt()
}

impl Blob {
    /// Δρ at `(x, y)`, kg/m³.
    pub fn value(&self, x: f64, y: f64) -> f64 {
        match *self {
            Blob::Gaussian { x_mm, y_mm, sigma_mm, amp_kg_m3 } => {
                let r2 = (x - x_mm).powi(2) + (y - y_mm).powi(2);
                amp_kg_m3 * (-r2 / (2.0 * sigma_mm * sigma_mm)).exp()
            }
            Blob::Disc { x_mm, y_mm, radius_mm, amp_kg_m3 } => {
                let r2 = (x - x_mm).powi(2) + (y - y_mm).powi(2);
                if r2 <= radius_mm * radius_mm {
                    amp_kg_m3
                } else {
                    0.0
                }
            }
            Blob::Ellipse { x_mm, y_mm, a_mm, b_mm, angle_deg, amp_kg_m3, gaussian } => {
                let (sa, ca) = angle_deg.to_radians().sin_cos();
                let (dx, dy) = (x - x_mm, y - y_mm);
                let (xi, eta) = (dx * ca + dy * sa, -dx * sa + dy * ca);
                let q = (xi / a_mm).powi(2) + (eta / b_mm).powi(2);
                if gaussian {
                    amp_kg_m3 * (-0.5 * q).exp()
                } else if q <= 1.0 {
                    amp_kg_m3
                } else {
                    0.0
                }
            }
        }
    }

    /// Exact `∫Δρ dl` (kg/m³·mm) along the ray of view angle `theta_deg` at `t_mm`.
    pub fn line_integral(&self, theta_deg: f64, t_mm: f64) -> f64 {
        let (s, c) = theta_deg.to_radians().sin_cos();
        match *self {
            Blob::Gaussian { x_mm, y_mm, sigma_mm, amp_kg_m3 } => {
                let tc = -x_mm * s + y_mm * c;
                let d = t_mm - tc;
                amp_kg_m3
                    * sigma_mm
                    * (2.0 * std::f64::consts::PI).sqrt()
                    * (-d * d / (2.0 * sigma_mm * sigma_mm)).exp()
            }
            Blob::Disc { x_mm, y_mm, radius_mm, amp_kg_m3 } => {
                let tc = -x_mm * s + y_mm * c;
                let d = t_mm - tc;
                let q = radius_mm * radius_mm - d * d;
                if q > 0.0 {
                    2.0 * amp_kg_m3 * q.sqrt()
                } else {
                    0.0
                }
            }
            Blob::Ellipse { x_mm, y_mm, a_mm, b_mm, angle_deg, amp_kg_m3, gaussian } => {
                let d = t_mm - (-x_mm * s + y_mm * c);
                let w = ellipse_width_mm(a_mm, b_mm, angle_deg, theta_deg);
                if gaussian {
                    // The projection of an elliptic Gaussian is a Gaussian of σ = w carrying
                    // the whole mass 2π·a·b·amp.
                    amp_kg_m3 * 2.0 * std::f64::consts::PI * a_mm * b_mm
                        / ((2.0 * std::f64::consts::PI).sqrt() * w)
                        * (-d * d / (2.0 * w * w)).exp()
                } else {
                    // The chord of the ellipse at distance d from its centre: 2ab·√(w² − d²)/w².
                    let q = w * w - d * d;
                    if q > 0.0 {
                        amp_kg_m3 * 2.0 * a_mm * b_mm * q.sqrt() / (w * w)
                    } else {
                        0.0
                    }
                }
            }
        }
    }
}

/// A cross-section made of blobs.
#[derive(Debug, Clone, PartialEq)]
pub struct Phantom {
    /// The components, summed.
    pub blobs: Vec<Blob>,
}

impl Phantom {
    /// A round Gaussian jet off the axis (σ = 8 mm, 0.6 kg/m³).
    pub fn jet() -> Self {
        Phantom { blobs: vec![Blob::Gaussian { x_mm: -8.0, y_mm: 6.0, sigma_mm: 8.0, amp_kg_m3: 0.6 }] }
    }

    /// The outflow of a 22 mm pipe, off-centre, uniform 0.59 kg/m³ (CO₂ into air).
    pub fn pipe() -> Self {
        Phantom { blobs: vec![Blob::Disc { x_mm: 12.0, y_mm: -8.0, radius_mm: 11.0, amp_kg_m3: 0.59 }] }
    }

    /// Two Gaussian blobs of different size and strength.
    pub fn two_blobs() -> Self {
        Phantom {
            blobs: vec![
                Blob::Gaussian { x_mm: -14.0, y_mm: 8.0, sigma_mm: 6.0, amp_kg_m3: 0.5 },
                Blob::Gaussian { x_mm: 12.0, y_mm: -6.0, sigma_mm: 4.0, amp_kg_m3: 0.35 },
            ],
        }
    }

    /// Non-round cross-sections at the lab's scale (a 60 mm disc, plumes of about 20 mm), the
    /// families of issue 24: `(name, phantom)`.
    pub fn non_round() -> Vec<(&'static str, Self)> {
        let e = |x_mm, y_mm, a_mm, b_mm, angle_deg, amp_kg_m3, gaussian| Blob::Ellipse {
            x_mm,
            y_mm,
            a_mm,
            b_mm,
            angle_deg,
            amp_kg_m3,
            gaussian,
        };
        let g = |x_mm, y_mm, sigma_mm, amp_kg_m3| Blob::Gaussian { x_mm, y_mm, sigma_mm, amp_kg_m3 };
        vec![
            // A sharp-edged elliptic outflow, 2:1, turned 35°.
            ("sharp-ellipse", Phantom { blobs: vec![e(1.5, -1.0, 12.0, 6.0, 35.0, 0.59, false)] }),
            // The elongated Gaussian: 7 × 2.5 mm σ at 35°.
            ("elongated", Phantom { blobs: vec![e(-1.0, 2.0, 7.0, 2.5, 35.0, 0.6, true)] }),
            // Two tailpipes 18 mm apart, uniform outflows of 5 mm radius.
            (
                "two-tailpipes",
                Phantom {
                    blobs: vec![
                        Blob::Disc { x_mm: -8.0, y_mm: 4.5, radius_mm: 5.0, amp_kg_m3: 0.5 },
                        Blob::Disc { x_mm: 7.5, y_mm: -3.5, radius_mm: 5.0, amp_kg_m3: 0.4 },
                    ],
                },
            ),
            // Two separate Gaussian blobs of different size and strength.
            ("two-blobs", Phantom { blobs: vec![g(-8.0, 5.0, 3.5, 0.5), g(8.0, -4.0, 2.5, 0.35)] }),
            // A jet bent by a crossflow along +X: the counter-rotating vortex pair makes a
            // kidney, two lobes joined by a thinner bridge on the upwind side.
            (
                "kidney",
                Phantom {
                    blobs: vec![
                        e(-0.5, 6.0, 5.0, 3.0, 70.0, 0.45, true),
                        e(-0.5, -6.0, 5.0, 3.0, -70.0, 0.45, true),
                        e(-3.5, 0.0, 2.0, 5.0, 0.0, 0.25, true),
                    ],
                },
            ),
            // Turbulent puffs around a drifting centreline.
            (
                "puffs",
                Phantom {
                    blobs: vec![
                        g(2.0, 1.0, 4.0, 0.35),
                        g(-5.0, 4.0, 2.5, 0.3),
                        g(6.0, -5.0, 3.0, 0.25),
                        g(-3.0, -6.0, 2.0, 0.3),
                    ],
                },
            ),
        ]
    }

    /// The same phantom with every density multiplied by `factor` (−1 for a hot plume).
    pub fn scaled(&self, factor: f64) -> Self {
        let blobs = self
            .blobs
            .iter()
            .map(|b| match *b {
                Blob::Gaussian { x_mm, y_mm, sigma_mm, amp_kg_m3 } => {
                    Blob::Gaussian { x_mm, y_mm, sigma_mm, amp_kg_m3: amp_kg_m3 * factor }
                }
                Blob::Disc { x_mm, y_mm, radius_mm, amp_kg_m3 } => {
                    Blob::Disc { x_mm, y_mm, radius_mm, amp_kg_m3: amp_kg_m3 * factor }
                }
                Blob::Ellipse { x_mm, y_mm, a_mm, b_mm, angle_deg, amp_kg_m3, gaussian } => Blob::Ellipse {
                    x_mm,
                    y_mm,
                    a_mm,
                    b_mm,
                    angle_deg,
                    amp_kg_m3: amp_kg_m3 * factor,
                    gaussian,
                },
            })
            .collect();
        Phantom { blobs }
    }

    /// Δρ at `(x, y)`, kg/m³.
    pub fn value(&self, x: f64, y: f64) -> f64 {
        self.blobs.iter().map(|b| b.value(x, y)).sum()
    }

    /// Exact line integral, kg/m³·mm.
    pub fn line_integral(&self, theta_deg: f64, t_mm: f64) -> f64 {
        self.blobs.iter().map(|b| b.line_integral(theta_deg, t_mm)).sum()
    }

    /// The slice on the grid of `geom`: each voxel holds the mean of `ss × ss` point samples
    /// (so a pipe's edge voxels hold their area fraction), 0 outside the disc.
    pub fn sample(&self, geom: &Geometry, ss: usize) -> Array2<f32> {
        let n = geom.n;
        let h = geom.voxel_mm;
        let ss = ss.max(1);
        Array2::from_shape_fn((n, n), |(iy, ix)| {
            if !geom.in_disc(iy, ix) {
                return 0.0;
            }
            let (x0, y0) = (geom.coord_mm(ix), geom.coord_mm(iy));
            let mut acc = 0.0;
            for a in 0..ss {
                for b in 0..ss {
                    let ox = ((b as f64 + 0.5) / ss as f64 - 0.5) * h;
                    let oy = ((a as f64 + 0.5) / ss as f64 - 0.5) * h;
                    acc += self.value(x0 + ox, y0 + oy);
                }
            }
            (acc / (ss * ss) as f64) as f32
        })
    }

    /// Exact sinogram `(views, bins)` of ρ* in kg/m² (line integrals in metres) on the
    /// detector of `geom`.
    pub fn sinogram_kg_m2(&self, geom: &Geometry) -> Array2<f32> {
        Array2::from_shape_fn((geom.views(), geom.bins), |(k, j)| {
            (1e-3 * self.line_integral(geom.angles_deg[k], geom.bin_t_mm(j))) as f32
        })
    }
}

/// Adds deterministic white noise of deviation `frac` of the largest |value| of `sino`, for
/// noisy-data tests and benchmarks: each sample is the sum of 12 uniforms from a 64-bit LCG
/// seeded with `seed`, minus 6 (Irwin–Hall, close to a unit Gaussian).
pub fn add_white_noise(sino: &mut Array2<f32>, frac: f64, seed: u64) {
    let mut state = seed;
    let peak = sino.iter().fold(0.0f32, |a, &b| a.max(b.abs())) as f64;
    sino.mapv_inplace(|v| {
        let mut acc = 0.0;
        for _ in 0..12 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            acc += (state >> 11) as f64 / (1u64 << 53) as f64;
        }
        v + (frac * peak * (acc - 6.0)) as f32
    });
}
