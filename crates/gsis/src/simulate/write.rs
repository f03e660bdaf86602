//! A [`Simulation`] written as a dataset (docs/dataset.md section 3): `rig.toml`, one folder per
//! camera with `reference.png` and the frames, `calibration/` when the rig aligns, and `truth/`
//! (per frame Δρ, and per camera ρ*, w and w_ray; `truth.json`, `grid.json`, `scene.toml` and,
//! with field conditions, `field.json`). `gsis simulate` and the Python package's
//! `gsis.simulate` both write through [`write_dataset`], so their datasets are the same files.

use std::path::{Path, PathBuf};

use super::{Scene, Simulation};
use crate::error::{Error, Result};
use crate::io::{image, npy, StagedDir};

fn create_dir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))
}

fn write_file(p: &Path, bytes: impl AsRef<[u8]>) -> Result<()> {
    std::fs::write(p, bytes).map_err(|e| Error::io(p, e))
}

fn json(what: &Path, v: &impl serde::Serialize) -> Result<String> {
    serde_json::to_string_pretty(v).map_err(|e| Error::stage(what.display().to_string(), e.to_string()))
}

/// Writes `sim` of `scene` into `staged` and commits it to its target name; returns that name.
/// On any failure the staged folder is dropped, which removes it: nothing is left behind.
pub fn write_dataset(scene: &Scene, sim: &Simulation, staged: StagedDir) -> Result<PathBuf> {
    let root = staged.path().to_path_buf();
    write_file(&root.join("rig.toml"), &sim.rig_toml)?;
    let truth = root.join("truth");
    create_dir(&truth)?;
    if scene.rig.alignment.is_some() {
        create_dir(&root.join("calibration"))?;
    }
    for cam in &sim.cameras {
        let dir = root.join(&cam.name);
        create_dir(&dir)?;
        image::write_png16(&dir.join("reference.png"), &cam.reference)?;
        for (name, img) in sim.frame_names.iter().zip(&cam.frames) {
            image::write_png16(&dir.join(format!("{name}.png")), img)?;
        }
        if let Some(rgb) = &cam.calibration_rgb {
            image::write_png_rgb8(
                &root.join("calibration").join(format!("{}.png", cam.name)),
                scene.width_px,
                scene.height_px,
                rgb.clone(),
            )?;
        }
    }
    for name in &sim.frame_names {
        let fdir = truth.join(name);
        npy::write_npy(&fdir.join("delta_density.npy"), &sim.delta_density)?;
        for cam in &sim.cameras {
            let cdir = fdir.join(&cam.name);
            npy::write_npy(&cdir.join("line_integral.npy"), &cam.line_integral_kg_m2)?;
            npy::write_npy(&cdir.join("displacement.npy"), &cam.w_px)?;
            npy::write_npy(&cdir.join("displacement_ray.npy"), &cam.w_ray_px)?;
        }
    }
    let path = truth.join("truth.json");
    write_file(&path, json(&path, &sim.truth)?)?;
    let path = truth.join("grid.json");
    write_file(&path, json(&path, &sim.grid_json)?)?;
    write_file(&truth.join("scene.toml"), scene.to_toml()?)?;
    if let Some(f) = &sim.field_json {
        let path = truth.join("field.json");
        write_file(&path, json(&path, f)?)?;
    }
    // The rig must read back exactly as the tool will read it.
    let rig_path = root.join("rig.toml");
    let loaded = crate::io::rig::load_rig(&rig_path)?;
    if !loaded.warnings.is_empty() {
        return Err(Error::dataset(
            rig_path,
            format!("written with warnings (a simulator defect): {:?}", loaded.warnings),
        ));
    }
    staged.commit()
}
