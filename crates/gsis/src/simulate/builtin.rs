//! The built-in scenes: the paper's lab validation pipe (Sect. 3.3.1), its CO₂ jets (Table 1)
//! and heat-gun jet (Table 2), two asymmetric blobs, and the two-camera roadside rig
//! (Sect. 3.3.2, Table 4), on the paper's hardware (Sect. 2.2: IMX477, 16 mm lens).

use super::background::DotPattern;
use super::phantom::{Blob, Jet, Phantom, Profile};
use super::scene::{Misalignment, Scene};
use crate::error::{Error, Result};
use crate::geometry::{
    AlignmentSpec, Ambient, Beam, Camera, Gas, MarkerColor, PlumeSpec, ReconstructionSpec, Rig, RigSection,
    ZAxis,
};
use crate::physics;

/// Names of the built-in scenes, in the order `--help` lists them.
pub const BUILTIN_SCENES: [&str; 14] = [
    "lab-pipe",
    "lab-co2-50",
    "lab-co2-70",
    "lab-co2-100",
    "hot-air",
    "lab-blobs",
    "road-car",
    // The non-round families of `simulate::shapes`.
    "lab-ellipse",
    "lab-elongated",
    "lab-tailpipes",
    "lab-kidney",
    "lab-puffs",
    "lab-tilted",
    "road-kidney",
];

/// IMX477: 4056 px of 1.55 µm = 6.287 mm, stored at 640 px over the full width (docs/dataset.md
/// section 4 rounds the pitch to 9.82 µm).
const PITCH_UM: f64 = 9.82;
const FOCAL_MM: f64 = 16.0;

/// The paper's lab: 22 °C, 0.968 bar, RH 0.56 (Table 1).
fn lab_ambient() -> Ambient {
    Ambient { temperature_c: 22.0, pressure_pa: 96_800.0, relative_humidity: 0.56 }
}

fn camera(k: usize, angle_deg: f64, zcm: f64, zmb: f64) -> Camera {
    Camera {
        name: format!("cam{k}"),
        angle_deg,
        focal_length_mm: FOCAL_MM,
        pixel_pitch_um: PITCH_UM,
        distance_to_axis_mm: zcm,
        axis_to_background_mm: zmb,
        principal_point_px: None,
        object_pixel_mm: None,
        z_axis_in_image: ZAxis::Right,
        address: None,
        position_mm: None,
        look_at_mm: None,
        roll_deg: None,
    }
}

/// Six cameras at 40..140° every 20° (Sect. 2.2), 1000 mm from the axis (the 154 cm wide truss),
/// backgrounds 800 mm beyond it.
fn lab_rig(gas: Gas, g: Option<f64>, recon: ReconstructionSpec) -> Rig {
    let ambient = lab_ambient();
    let wavelength_nm = 550.0;
    let plume = PlumeSpec { gladstone_dale_m3_per_kg: None, gas };
    let g = g.unwrap_or_else(|| physics::plume_gladstone_dale(&plume, &ambient, wavelength_nm));
    Rig {
        rig: RigSection { wavelength_nm, ..Default::default() },
        ambient,
        plume: PlumeSpec { gladstone_dale_m3_per_kg: Some(g), gas },
        reconstruction: recon,
        alignment: Some(AlignmentSpec {
            markers: 5,
            marker_spacing_mm: 50.0,
            marker_color: MarkerColor::Green,
        }),
        cameras: (0..6).map(|k| camera(k, 40.0 + 20.0 * k as f64, 1000.0, 800.0)).collect(),
        beams: vec![
            Beam { name: "res-horizontal".into(), origin_mm: [-500.0, 0.0, 0.0], direction: [1.0, 0.0, 0.0] },
            Beam { name: "res-vertical".into(), origin_mm: [0.0, 500.0, 0.0], direction: [0.0, -1.0, 0.0] },
        ],
        processing: None,
    }
}

fn pattern() -> DotPattern {
    // 0.2 % rms sensor noise of 16-bit full scale.
    DotPattern { noise_rms_counts: 0.002 * 65535.0, ..Default::default() }
}

fn jet(profile: Profile, delta: f64, radius_mm: f64) -> Jet {
    Jet {
        profile,
        delta_density_kg_m3: delta,
        radius_mm,
        edge_mm: 0.5,
        centre_mm: [0.0, 0.0],
        z_ref_mm: 0.0,
        spread: 0.0,
        decay_exponent: 1.0,
        drift: [0.0, 0.0],
        nozzle_z_mm: None,
        nozzle_edge_mm: 2.0,
        co2_fraction: None,
        temperature_c: None,
    }
}

fn scene(name: &str, description: &str, rig: Rig, phantoms: Vec<Phantom>) -> Result<Scene> {
    let misalignment = (0..rig.cameras.len()).map(Misalignment::default_for).collect();
    Scene {
        name: name.into(),
        description: description.into(),
        rig,
        width_px: 640,
        height_px: 480,
        pattern: pattern(),
        phantoms,
        misalignment,
        marker_diameter_mm: 10.0,
        seed: 1,
        frames: 1,
        field: Default::default(),
    }
    .finish()
}

/// Density and effective Gladstone–Dale constant of a hot exhaust: a CO₂ volume fraction
/// `x_co2` in ambient air, all at `temperature_c` and the ambient pressure, ideal gases; the
/// exhaust's own water vapour is left out. `G = (n − n0)/(ρ − ρ0)` (section 2).
pub fn exhaust_state(ambient: &Ambient, x_co2: f64, temperature_c: f64, wavelength_nm: f64) -> (f64, f64) {
    let rho_air = (1.0 - x_co2) * physics::hot_air_density_kg_m3(ambient, temperature_c);
    let rho_co2 = x_co2 * physics::co2_density_kg_m3(temperature_c, ambient.pressure_pa);
    let n_minus_1 = physics::gladstone_dale_air(wavelength_nm) * rho_air
        + physics::gladstone_dale_co2(wavelength_nm) * rho_co2;
    let rho = rho_air + rho_co2;
    let n0 = physics::ambient_refractive_index(ambient, wavelength_nm);
    (rho, (1.0 + n_minus_1 - n0) / (rho - physics::ambient_density_kg_m3(ambient)))
}

/// The lab jets' volume: a 200 mm disc of 1 mm voxels from the nozzle's full-strength plane
/// (Z = −120 mm) up to 110 mm, every 2 mm.
const LAB_JET_GRID: ReconstructionSpec = ReconstructionSpec {
    diameter_mm: Some(200.0),
    voxel_mm: Some(1.0),
    z_range_mm: Some([-120.0, 110.0]),
    dz_mm: Some(2.0),
};

/// Puts a lab jet's nozzle at Z = −130 mm, full strength from −120 mm (the first slice of
/// [`LAB_JET_GRID`]).
fn at_lab_nozzle(j: &mut Jet) {
    j.z_ref_mm = -120.0;
    j.nozzle_z_mm = Some(-130.0);
}

/// The built-in scene `name`; the error lists the known names.
pub fn builtin_scene(name: &str) -> Result<Scene> {
    let amb = lab_ambient();
    let rho0 = physics::ambient_density_kg_m3(&amb);
    let recon_pipe = ReconstructionSpec {
        diameter_mm: Some(60.0),
        voxel_mm: Some(0.5),
        z_range_mm: Some([-10.0, 10.0]),
        dz_mm: None,
    };
    match name {
        "lab-pipe" => {
            // Sect. 3.3.1: pipe of 22 mm internal diameter, 100 % CO₂, measured near the exit:
            // a top-hat with a 0.5 mm edge (the shear layer), the same at every Z.
            let delta = physics::mixture_density_kg_m3(&amb, 1.0) - rho0;
            scene(
                name,
                "paper's lab validation: 22 mm pipe of 100 % CO2 on the axis, 6 cameras at 40–140°",
                lab_rig(Gas::Co2, None, recon_pipe),
                vec![Phantom::Jet(jet(Profile::Tophat, delta, 11.0))],
            )
        }
        "lab-co2-50" | "lab-co2-70" | "lab-co2-100" => {
            let x: f64 = name.trim_start_matches("lab-co2-").parse::<f64>().expect("known names") / 100.0;
            // Table 1: 1.436 / 1.556 / 1.736 kg/m³ at the nozzle. A round jet from a 22 mm
            // nozzle at Z = −130 mm (full strength from −120): Gaussian profile, half-width growing 0.08 per mm, centre
            // line excess ∝ 1/width (the far-field round-jet law).
            let mut j = jet(Profile::Gaussian, physics::mixture_density_kg_m3(&amb, x) - rho0, 11.0);
            at_lab_nozzle(&mut j);
            j.spread = 0.08;
            // The volume starts at the nozzle's density (the paper measures "very close to
            // the nozzle").
            scene(
                name,
                &format!(
                    "round jet of {} % CO2 from a 22 mm nozzle, spreading and decaying along Z",
                    x * 100.0
                ),
                lab_rig(Gas::Co2, None, LAB_JET_GRID),
                vec![Phantom::Jet(j)],
            )
        }
        "hot-air" => {
            // Table 2: the 350 °C heat-gun setting gives 0.761 kg/m³ at the core, i.e. air at
            // about 167 °C where it is measured; ideal gas at the ambient vapour pressure.
            let t_core_c = (amb.temperature_c + physics::ZERO_C_K)
                * physics::hot_air_density_kg_m3(&amb, amb.temperature_c)
                / 0.761
                - physics::ZERO_C_K;
            let mut j = jet(Profile::Gaussian, 0.0, 10.0);
            j.temperature_c = Some(t_core_c);
            j.delta_density_kg_m3 = 0.0;
            at_lab_nozzle(&mut j);
            j.spread = 0.1;
            scene(
                name,
                "heat-gun jet (350 °C setting, 0.761 kg/m³ at the core), lighter than ambient",
                lab_rig(Gas::Air, None, LAB_JET_GRID),
                vec![Phantom::Jet(j)],
            )
        }
        "lab-blobs" => {
            // Not axisymmetric: a dense CO₂ pocket and a hot pocket, elongated and turned.
            let co2 = physics::mixture_density_kg_m3(&amb, 0.5) - rho0;
            let blobs = vec![
                Phantom::Blob(Blob {
                    delta_density_kg_m3: co2,
                    centre_mm: [-8.0, 5.0, -3.0],
                    sigma_mm: [7.0, 3.5, 12.0],
                    angle_deg: 30.0,
                    co2_fraction: None,
                    temperature_c: None,
                }),
                Phantom::Blob(Blob {
                    delta_density_kg_m3: physics::hot_air_density_kg_m3(&amb, 80.0) - rho0,
                    centre_mm: [10.0, -6.0, 4.0],
                    sigma_mm: [4.0, 6.0, 9.0],
                    angle_deg: -20.0,
                    co2_fraction: None,
                    temperature_c: None,
                }),
            ];
            let recon = ReconstructionSpec {
                diameter_mm: Some(80.0),
                voxel_mm: Some(0.5),
                z_range_mm: Some([-30.0, 30.0]),
                dz_mm: Some(1.0),
            };
            scene(
                name,
                "two asymmetric blobs: 50 % CO2 (denser) and 80 °C air (lighter), off axis",
                lab_rig(Gas::Co2, None, recon),
                blobs,
            )
        }
        "road-car" => road_car(),
        other if super::shapes::NON_ROUND_SCENES.contains(&other) => {
            let lab = |name: &str, description: &str, phantoms: Vec<Phantom>, beams: Vec<Beam>| {
                let mut rig = lab_rig(Gas::Co2, None, super::shapes::LAB_GRID);
                rig.beams = beams;
                scene(name, description, rig, phantoms)
            };
            super::shapes::non_round_scene(other, &lab, &road_car).expect("a known non-round name")
        }
        other => Err(Error::param(
            "SCENE",
            format!(
                "unknown scene `{other}`: not a scene file, nor a built-in ({})",
                BUILTIN_SCENES.join(", ")
            ),
        )),
    }
}

/// Roadside: two cameras on the kerb-side truss looking across the lane at pattern boards,
/// the plume axis along the road. 45° and 135° put the two views 90° apart, the pair of
/// projections that share least (the best-conditioned two-view tomography of a round plume),
/// symmetric about the vertical so both boards stand at the same distance. Z_CM = 1200 mm and
/// Z_MB = 2500 mm (boards beyond the lane) give s ≈ 0.73 mm and a 350 mm field of view, room
/// for the 90 mm plume of the car of Table 4.
fn road_car() -> Result<Scene> {
    let ambient = Ambient { temperature_c: 15.0, pressure_pa: 101_325.0, relative_humidity: 0.7 };
    let wavelength_nm = 550.0;
    // Exhaust a short way behind the tailpipe: 150 °C with 10 % CO₂ (raw exhaust holds
    // about 13 %).
    let (rho, g) = exhaust_state(&ambient, 0.10, 150.0, wavelength_nm);
    let rho0 = physics::ambient_density_kg_m3(&ambient);
    let mut j = jet(Profile::Gaussian, rho - rho0, 45.0);
    j.centre_mm = [0.0, 0.0];
    // 90 mm across at Z = 0, widening slowly downstream.
    j.spread = 0.02;
    j.z_ref_mm = 0.0;
    let rig = Rig {
        rig: RigSection { wavelength_nm, ..Default::default() },
        ambient,
        plume: PlumeSpec { gladstone_dale_m3_per_kg: Some(g), gas: Gas::Air },
        reconstruction: ReconstructionSpec {
            diameter_mm: Some(300.0),
            voxel_mm: Some(2.0),
            z_range_mm: Some([-100.0, 100.0]),
            dz_mm: Some(4.0),
        },
        alignment: Some(AlignmentSpec {
            markers: 5,
            marker_spacing_mm: 50.0,
            marker_color: MarkerColor::Green,
        }),
        cameras: vec![camera(0, 45.0, 1200.0, 2500.0), camera(1, 135.0, 1200.0, 2500.0)],
        beams: vec![Beam {
            name: "res-across-road".into(),
            origin_mm: [-3000.0, 0.0, 0.0],
            direction: [1.0, 0.0, 0.0],
        }],
        processing: None,
    };
    scene(
        "road-car",
        "roadside 2-camera rig, axisymmetric car exhaust plume 90 mm across (150 C, 10 % CO2)",
        rig,
        vec![Phantom::Jet(j)],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_builds_with_realistic_numbers() {
        for name in BUILTIN_SCENES {
            let s = builtin_scene(name).unwrap();
            assert_eq!(s.misalignment.len(), s.rig.cameras.len());
            crate::io::rig::validate_rig(&s.rig, std::path::Path::new(name)).unwrap();
        }
        let e = builtin_scene("lab-pip").unwrap_err().to_string();
        assert!(e.contains("lab-pip") && e.contains("lab-pipe"), "{e}");
    }

    #[test]
    fn lab_and_jet_amplitudes_follow_the_paper() {
        let rho0 = 1.1359;
        let pipe = builtin_scene("lab-pipe").unwrap();
        assert!((pipe.phantoms[0].amplitude_kg_m3() - 0.600).abs() < 2e-3);
        for (name, want) in [("lab-co2-50", 1.436), ("lab-co2-70", 1.556), ("lab-co2-100", 1.736)] {
            let a = builtin_scene(name).unwrap().phantoms[0].amplitude_kg_m3();
            assert!((a + rho0 - want).abs() < 2e-3, "{name}: {}", a + rho0);
        }
        let hot = builtin_scene("hot-air").unwrap().phantoms[0].amplitude_kg_m3();
        assert!((hot + rho0 - 0.761).abs() < 2e-3, "{}", hot + rho0);
    }

    #[test]
    fn exhaust_constant_lies_between_air_and_co2() {
        let amb = Ambient { temperature_c: 15.0, pressure_pa: 101_325.0, relative_humidity: 0.7 };
        let (rho, g) = exhaust_state(&amb, 0.1, 150.0, 550.0);
        // Hot exhaust is lighter than the ambient; its G stays within a few per cent of air's.
        assert!(rho < physics::ambient_density_kg_m3(&amb));
        let ga = physics::gladstone_dale_air(550.0);
        assert!((g / ga - 1.0).abs() < 0.02, "{g} vs {ga}");
        // Heated air alone has the G of air exactly.
        let (_, g_air) = exhaust_state(&amb, 0.0, 150.0, 550.0);
        assert!((g_air / ga - 1.0).abs() < 1e-9, "{g_air}");
    }
}
