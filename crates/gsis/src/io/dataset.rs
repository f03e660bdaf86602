//! Dataset discovery (DATASET.md section 3): cameras, averaged references, frames common to
//! every camera, calibration images.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ndarray::Array2;

use crate::error::{Error, Result};
use crate::io::image::{read_luminance, to_canonical};
use crate::io::rig::{load_rig, LoadedRig};

/// Image file extensions the tool reads.
pub const IMAGE_EXTENSIONS: [&str; 5] = ["png", "tif", "tiff", "jpg", "jpeg"];

/// The files of one camera.
#[derive(Debug, Clone)]
pub struct CameraFiles {
    /// Camera (and folder) name.
    pub name: String,
    /// `reference*` images, averaged into one.
    pub references: Vec<PathBuf>,
    /// Frames by name (file stem).
    pub frames: BTreeMap<String, PathBuf>,
    /// `calibration/<name>.*`, if present.
    pub calibration: Option<PathBuf>,
}

/// An opened dataset.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset folder.
    pub root: PathBuf,
    /// rig.toml, parsed.
    pub rig: LoadedRig,
    /// The rig file it was read from (`root/rig.toml` unless a shared one was given).
    pub rig_path: PathBuf,
    /// One entry per `[[camera]]`, in rig order.
    pub cameras: Vec<CameraFiles>,
    /// Frames present in every camera, sorted.
    pub frames: Vec<String>,
    /// Warnings: unknown keys, frames skipped because a camera lacks them.
    pub warnings: Vec<String>,
}

fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

/// Opens `root`: reads rig.toml and lists every camera's images.
pub fn open_dataset(root: &Path) -> Result<Dataset> {
    open_dataset_with_rig(root, &root.join("rig.toml"))
}

/// Opens `root` with the rig file `rig_path` (a rig shared by the datasets of one site,
/// `gsis run --rig`): camera folders and calibration are `root`'s.
pub fn open_dataset_with_rig(root: &Path, rig_path: &Path) -> Result<Dataset> {
    if !root.is_dir() {
        return Err(Error::dataset(root, "is not a dataset folder"));
    }
    let rig_path = rig_path.to_path_buf();
    if !rig_path.is_file() {
        return Err(Error::dataset(
            &rig_path,
            "missing: every dataset needs a rig.toml (DATASET.md section 4)",
        ));
    }
    let rig = load_rig(&rig_path)?;
    let mut warnings = rig.warnings.clone();
    let mut cameras = Vec::new();
    for cam in &rig.rig.cameras {
        let dir = root.join(&cam.name);
        if !dir.is_dir() {
            return Err(Error::dataset(
                &dir,
                format!("missing folder of camera `{}` named in rig.toml", cam.name),
            ));
        }
        let mut references = Vec::new();
        let mut frames = BTreeMap::new();
        let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| Error::io(&dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image(p))
            .collect();
        entries.sort();
        for p in entries {
            let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
            if stem.starts_with('.') {
                continue;
            }
            if stem.starts_with("reference") {
                references.push(p);
            } else if let Some(prev) = frames.insert(stem.clone(), p.clone()) {
                return Err(Error::dataset(
                    &p,
                    format!("frame `{stem}` is stored twice (also {})", prev.display()),
                ));
            }
        }
        if references.is_empty() {
            return Err(Error::dataset(
                &dir,
                "no reference image (reference.png or reference*.{png,tif,jpg})",
            ));
        }
        let calibration = IMAGE_EXTENSIONS
            .iter()
            .map(|e| root.join("calibration").join(format!("{}.{e}", cam.name)))
            .find(|p| p.is_file());
        cameras.push(CameraFiles { name: cam.name.clone(), references, frames, calibration });
    }
    let mut all: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for c in &cameras {
        for f in c.frames.keys() {
            all.entry(f).or_default().push(&c.name);
        }
    }
    let mut frames = Vec::new();
    for (f, have) in all {
        if have.len() == cameras.len() {
            frames.push(f.to_string());
        } else {
            let missing: Vec<&str> =
                cameras.iter().map(|c| c.name.as_str()).filter(|n| !have.contains(n)).collect();
            warnings.push(format!("frame `{f}` skipped: missing in camera(s) {}", missing.join(", ")));
        }
    }
    Ok(Dataset { root: root.to_path_buf(), rig, rig_path, cameras, frames, warnings })
}

impl Dataset {
    fn load(&self, cam: usize, path: &Path, size: Option<(usize, usize)>) -> Result<Array2<f32>> {
        let img = read_luminance(path)?;
        let img = to_canonical(img, self.rig.rig.cameras[cam].z_axis_in_image);
        if let Some(sz) = size {
            if img.dim() != sz {
                return Err(Error::dataset(
                    path,
                    format!(
                        "is {}×{} but camera `{}`'s reference is {}×{} (all images of one camera must have one size)",
                        img.ncols(), img.nrows(), self.cameras[cam].name, sz.1, sz.0
                    ),
                ));
            }
        }
        Ok(img)
    }

    /// The camera's reference: every `reference*` image averaged pixel-wise, canonical orientation.
    pub fn reference(&self, cam: usize) -> Result<Array2<f32>> {
        let files = &self.cameras[cam].references;
        let mut acc = self.load(cam, &files[0], None)?;
        for p in &files[1..] {
            acc += &self.load(cam, p, Some(acc.dim()))?;
        }
        acc /= files.len() as f32;
        Ok(acc)
    }

    /// One frame of one camera, canonical orientation, checked against `size` (the reference's).
    pub fn frame(&self, cam: usize, frame: &str, size: (usize, usize)) -> Result<Array2<f32>> {
        let path = self.cameras[cam].frames.get(frame).ok_or_else(|| {
            Error::dataset(self.root.join(&self.cameras[cam].name), format!("no frame `{frame}`"))
        })?;
        self.load(cam, path, Some(size))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn independent_example_is_discovered() {
        let root = &crate::example_dataset();
        if !root.exists() {
            return;
        }
        let d = open_dataset(root).unwrap();
        assert_eq!(d.cameras.len(), 6);
        assert_eq!(d.frames, vec!["frame_0001".to_string()]);
        let r = d.reference(0).unwrap();
        assert_eq!(r.dim(), (480, 640));
        assert!(r.iter().cloned().fold(0.0, f32::max) > 255.0, "16-bit counts kept");
    }
}
