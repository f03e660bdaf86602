//! A whole synthetic dataset in memory (docs/dataset.md section 3): every camera's images and
//! truth, the exact Δρ grid, rig.toml text and `truth.json`; the CLI writes it out.

use std::time::Instant;

use ndarray::Array3;
use rayon::prelude::*;
use serde_json::{json, Value};

use super::render::{try_render_camera, CameraRender};
use super::scene::Scene;
use super::truth::{beam_truth, slice_step_mm, slice_truth, truth_volume, SliceTruth};
use crate::error::{Error, Result};
use crate::geometry::Grid;
use crate::physics;
use crate::pipeline::{Progress, Silent};

/// The progress stage of the cameras' rendering (one step a camera).
pub const STAGE_CAMERAS: &str = "simulate: cameras";
/// The progress stage of the exact slices (one step a grid slice).
pub const STAGE_TRUTH: &str = "simulate: truth";

/// A simulated dataset, ready to be written.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// rig.toml text (the scene's rig serialised).
    pub rig_toml: String,
    /// Per camera, in rig order.
    pub cameras: Vec<CameraRender>,
    /// The truth grid (the rig's reconstruction grid for the stored image size).
    pub grid: Grid,
    /// Exact Δρ on `grid`, `(nz, n, n)`, kg/m³.
    pub delta_density: Array3<f32>,
    /// Frame names, `frame_0001`...
    pub frame_names: Vec<String>,
    /// `truth/truth.json`.
    pub truth: Value,
    /// `truth/grid.json`.
    pub grid_json: Value,
    /// `truth/field.json` (docs/dataset.md section 8: the field conditions applied to the frames),
    /// when the scene has a `[field]`.
    pub field_json: Option<Value>,
}

/// Convention of the alignment entries, as written in truth.json.
pub const ALIGNMENT_CONVENTION: &str =
    "raw->aligned: q = scale*R(rot)*(x-c) + c + shift, c=(u_c,v_c), R(a)=[[cos,-sin],[sin,cos]] on (u,v)";

/// Simulates `scene`: images of every camera, their truth, and the expected figures.
pub fn simulate(scene: &Scene) -> Result<Simulation> {
    simulate_with(scene, &Silent)
}

/// [`simulate`], reporting to `progress` the cameras rendered (stage `simulate: cameras`) and
/// the truth slices computed (stage `simulate: truth`): the forward model of a lab scene runs
/// for many seconds.
pub fn simulate_with(scene: &Scene, progress: &dyn Progress) -> Result<Simulation> {
    let rig = &scene.rig;
    let rig_toml = toml::to_string(rig).map_err(|e| Error::stage("simulate", format!("rig.toml: {e}")))?;
    let t = Instant::now();
    progress.begin(STAGE_CAMERAS, rig.cameras.len() as u64);
    let mut cameras: Vec<CameraRender> = (0..rig.cameras.len())
        .into_par_iter()
        .map(|k| {
            let r = try_render_camera(scene, k);
            progress.advance(1);
            r
        })
        .collect::<Result<_>>()?;
    progress.end(STAGE_CAMERAS, t.elapsed().as_secs_f64());
    // "Cabled to the wrong port": the two cameras' frame files exchanged, references in place.
    let names: Vec<String> = rig.cameras.iter().map(|c| c.name.clone()).collect();
    for (i, j) in scene.field.swaps(&names) {
        let fi = std::mem::take(&mut cameras[i].frames);
        cameras[i].frames = std::mem::replace(&mut cameras[j].frames, fi);
    }
    let field_json = scene.field.present.then(|| scene.field.truth_json(&names));
    let grid = rig.grid(&vec![(scene.width_px, scene.height_px); rig.cameras.len()]);
    let delta_density = truth_volume(&scene.phantoms, &grid);
    let frame_names: Vec<String> = (1..=scene.frames).map(|f| format!("frame_{f:04}")).collect();

    let step = slice_step_mm(&grid);
    let t = Instant::now();
    progress.begin(STAGE_TRUTH, grid.nz as u64);
    let slices: Vec<SliceTruth> = (0..grid.nz)
        .into_par_iter()
        .filter_map(|iz| {
            let s = slice_truth(&scene.phantoms, grid.diameter_mm, grid.z_mm(iz), step);
            progress.advance(1);
            s
        })
        .collect();
    progress.end(STAGE_TRUTH, t.elapsed().as_secs_f64());
    let beams: Vec<_> =
        rig.beams.iter().map(|b| beam_truth(&scene.phantoms, &grid, &slices, b, 0.01)).collect();

    let rho0 = physics::ambient_density_kg_m3(&rig.ambient);
    let (n0, g) = scene.optics();
    let peak = slices.iter().fold(None::<&SliceTruth>, |best, s| match best {
        Some(b) if b.peak_delta_density_kg_m3.abs() >= s.peak_delta_density_kg_m3.abs() => Some(b),
        _ => Some(s),
    });
    // The figures "at the reference Z" are those of the plume slice nearest Z = 0.
    let reference = slices.iter().min_by(|a, b| a.z_mm.abs().total_cmp(&b.z_mm.abs()));

    let cams_json: Vec<Value> = cameras
        .iter()
        .zip(&rig.cameras)
        .zip(&scene.misalignment)
        .map(|((r, cam), m)| {
            let max_abs = |a: &Array3<f32>, k: Option<usize>| -> f64 {
                let mut best = 0.0f64;
                for px in a.as_slice().expect("contiguous").chunks(2) {
                    let x = match k {
                        Some(k) => (px[k] as f64).abs(),
                        None => (px[0] as f64).hypot(px[1] as f64),
                    };
                    best = best.max(x);
                }
                best
            };
            let max_rho = r.line_integral_kg_m2.iter().fold(0.0f64, |b, &x| {
                if (x as f64).abs() > b.abs() {
                    x as f64
                } else {
                    b
                }
            });
            json!({
                "name": cam.name,
                "angle_deg": cam.angle_deg,
                "s_mm": cam.object_pixel_mm(),
                "K_mm": cam.lever_mm(),
                "pixel_pitch_um": cam.pixel_pitch_um,
                "principal_point_px": cam.principal_point(scene.width_px, scene.height_px),
                "poisson_c_kg_m2": cam.poisson_c_kg_m2(n0, g),
                "max_abs_w_px": max_abs(&r.w_px, None),
                "max_abs_w_u_px": max_abs(&r.w_px, Some(0)),
                "max_abs_w_v_px": max_abs(&r.w_px, Some(1)),
                "max_abs_w_ray_px": max_abs(&r.w_ray_px, None),
                "max_line_integral_kg_m2": max_rho,
                "alignment": {
                    "camera": cam.name,
                    "rotation_deg": m.rotation_deg,
                    "scale": m.scale,
                    "shift_px": m.shift_px,
                    "convention": ALIGNMENT_CONVENTION,
                },
                "markers_aligned_px": r.markers_aligned_px,
                "markers_raw_px": r.markers_raw_px,
            })
        })
        .collect();

    let p = &scene.pattern;
    let truth = json!({
        "scene": scene.name,
        "description": scene.description,
        "gsis_version": crate::VERSION,
        "seed": scene.seed,
        "frames": frame_names,
        "image": {
            "width_px": scene.width_px, "height_px": scene.height_px, "bits": p.bits,
            "noise_rms_counts": p.noise_rms_counts, "dot_density_per_px2": p.density_per_px2,
            "dot_sigma_px": p.dot_sigma_px, "blur_px": p.blur_px,
            "frame_in": "raw (misaligned) camera frame; truth arrays in the aligned frame",
        },
        "ambient": {
            "density_kg_m3": rho0,
            "refractive_index": n0,
            "temperature_c": rig.ambient.temperature_c,
            "pressure_pa": rig.ambient.pressure_pa,
            "relative_humidity": rig.ambient.relative_humidity,
        },
        "gladstone_dale_m3_per_kg": g,
        "gladstone_dale_air_m3_per_kg": physics::gladstone_dale_air(rig.rig.wavelength_nm),
        "z_range_mm": [grid.z0_mm, grid.z_mm(grid.nz.saturating_sub(1))],
        "reference_z_mm": reference.map(|s| s.z_mm),
        "peak_delta_density_kg_m3": peak.map(|s| s.peak_delta_density_kg_m3),
        "peak_z_mm": peak.map(|s| s.z_mm),
        "peak_density_kg_m3": peak.map(|s| rho0 + s.peak_delta_density_kg_m3),
        "diameter_mm": reference.map(|s| s.diameter_mm),
        "centre_mm": reference.map(|s| s.centre_mm),
        "slices": slices,
        "beams": beams,
        "cameras": cams_json,
        "alignment": scene.misalignment.iter().zip(&rig.cameras).map(|(m, c)| json!({
            "camera": c.name, "rotation_deg": m.rotation_deg, "scale": m.scale, "shift_px": m.shift_px,
            "marker_residual_px": 0.0,
        })).collect::<Vec<_>>(),
        "phantom": scene.phantoms,
        "notes": "slices: half-max mask of the exact field (peak sign, holes filled, inside the disc) at every grid Z that holds a plume by the 5-sigma rule; diameter_mm/centre_mm: the slice at reference_z_mm; beams: exact field sampled every 0.01 mm, clipped to the disc and Z range, threshold at the slice peaks interpolated in Z; displacement.npy = w at aligned reference positions, displacement_ray.npy = w_ray of each aligned pixel; images are in the raw camera frame (alignment = the raw->aligned map), truth in the aligned frame; frames share one plume, with fresh noise each.",
    });
    let grid_json = json!({
        "n": grid.n,
        "voxel_mm": grid.voxel_mm,
        "diameter_mm": grid.diameter_mm,
        "nz": grid.nz,
        "z0_mm": grid.z0_mm,
        "dz_mm": grid.dz_mm,
        "z_mm": (0..grid.nz).map(|i| grid.z_mm(i)).collect::<Vec<_>>(),
        "index": "[iz, iy, ix]",
        "x_mm": "(ix - (n-1)/2) * voxel_mm",
        "y_mm": "(iy - (n-1)/2) * voxel_mm",
    });
    Ok(Simulation { rig_toml, cameras, grid, delta_density, frame_names, truth, grid_json, field_json })
}
