//! Dataset discovery (docs/dataset.md section 3): cameras, averaged references, frames common to
//! every camera, calibration images.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ndarray::Array2;

use crate::error::{Error, Result};
use crate::geometry::ZAxis;
use crate::io::image::{image_dimensions, read_luminance_sized, to_canonical};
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
    regular_file(&rig_path, "every dataset needs a rig.toml (docs/dataset.md section 4)")?;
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
        let mut entries = Vec::new();
        for e in std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
            let p = e.map_err(|e| Error::io(&dir, e))?.path();
            if !is_image(&p) || p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')) {
                continue;
            }
            match kind_of(&p) {
                None => entries.push(p),
                Some(kind) => warnings.push(format!(
                    "camera `{}`: {} {kind}, not an image file: left out",
                    cam.name,
                    p.display()
                )),
            }
        }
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
            let missing: Vec<String> = cameras
                .iter()
                .filter(|c| !have.contains(&c.name.as_str()))
                .map(|c| format!("`{}` (no {f}.png/.tif/.jpg in {})", c.name, root.join(&c.name).display()))
                .collect();
            warnings.push(format!("frame `{f}` skipped: missing in camera {}", missing.join(", ")));
        }
    }
    Ok(Dataset { root: root.to_path_buf(), rig, rig_path, cameras, frames, warnings })
}

/// `None` when `path` is a regular file (after links), else what it is instead.
fn kind_of(path: &Path) -> Option<String> {
    use std::os::unix::fs::FileTypeExt;
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => None,
        Ok(m) if m.is_dir() => Some("is a folder".into()),
        Ok(m) if m.file_type().is_fifo() => Some("is a FIFO (named pipe)".into()),
        Ok(m) if m.file_type().is_socket() => Some("is a socket".into()),
        Ok(m) if m.file_type().is_char_device() || m.file_type().is_block_device() => {
            Some("is a device".into())
        }
        Ok(_) => Some("is not a regular file".into()),
        Err(e) if e.raw_os_error() == Some(libc::ELOOP) => Some("is a symbolic link loop".into()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if std::fs::symlink_metadata(path).is_ok() {
                Some("is a symbolic link to nothing".into())
            } else {
                Some("is missing".into())
            }
        }
        Err(e) => Some(format!("cannot be read ({e})")),
    }
}

/// Requires `path` to be a regular file (following links): a folder, a FIFO or a link loop
/// is named as such, and a missing file with `why`.
pub(crate) fn regular_file(path: &Path, why: &str) -> Result<()> {
    match kind_of(path) {
        None => Ok(()),
        Some(k) if k == "is missing" => Err(Error::dataset(path, format!("missing: {why}"))),
        Some(k) => Err(Error::dataset(path, format!("{k}, not a regular file; {why}"))),
    }
}

/// The stored `(H, W)` of an image whose canonical (turned) size is `canonical`.
fn stored_size(canonical: (usize, usize), z: ZAxis) -> (usize, usize) {
    match z {
        ZAxis::Right | ZAxis::Left => canonical,
        ZAxis::Down | ZAxis::Up => (canonical.1, canonical.0),
    }
}

impl Dataset {
    fn load(&self, cam: usize, path: &Path, size: Option<(usize, usize)>) -> Result<Array2<f32>> {
        let name = &self.cameras[cam].name;
        let z = self.rig.rig.cameras[cam].z_axis_in_image;
        let img = read_luminance_sized(path, size.map(|s| stored_size(s, z))).map_err(|e| match e {
            Error::Image { path, reason } => {
                Error::Image { path, reason: format!("camera `{name}`: {reason}") }
            }
            Error::Io { path, error } => {
                Error::dataset(path, format!("camera `{name}`: cannot read the image: {error}"))
            }
            e => e,
        })?;
        let img = to_canonical(img, z);
        if let Some(sz) = size {
            if img.dim() != sz {
                return Err(Error::dataset(
                    path,
                    format!(
                        "is {}×{} but camera `{}`'s reference is {}×{} (all images of one camera must have one size)",
                        img.ncols(), img.nrows(), name, sz.1, sz.0
                    ),
                ));
            }
        }
        Ok(img)
    }

    /// Refuses a dataset with no frame present in every camera, naming for each frame the
    /// cameras (and folders) that lack it and any frame file that is not an image file.
    pub fn check_frames(&self) -> Result<()> {
        if !self.frames.is_empty() {
            return Ok(());
        }
        let mut why: Vec<String> = self
            .warnings
            .iter()
            .filter(|w| w.starts_with("frame `") || w.contains("not an image file"))
            .cloned()
            .collect();
        for c in &self.cameras {
            if c.frames.is_empty() {
                why.push(format!(
                    "camera `{}` holds no frame in {}",
                    c.name,
                    self.root.join(&c.name).display()
                ));
            }
        }
        Err(Error::dataset(
            &self.root,
            if why.is_empty() {
                "no frame is present in every camera".to_string()
            } else {
                format!("no frame is present in every camera: {}", why.join("; "))
            },
        ))
    }

    /// Each camera's canonical image size `(width, height)`, from its first reference's header
    /// alone (nothing decoded).
    pub(crate) fn image_sizes(&self) -> Result<Vec<(usize, usize)>> {
        self.cameras
            .iter()
            .zip(&self.rig.rig.cameras)
            .map(|(c, cam)| {
                let (w, h) = image_dimensions(&c.references[0]).map_err(|e| match e {
                    Error::Image { path, reason } => {
                        Error::Image { path, reason: format!("camera `{}`: {reason}", c.name) }
                    }
                    e => e,
                })?;
                let (h, w) = stored_size((h, w), cam.z_axis_in_image);
                Ok((w, h))
            })
            .collect()
    }

    /// Refuses a rig whose reconstruction needs more memory than the machine has available
    /// (estimated from the grid and the image sizes before any work; see
    /// [`crate::geometry::Rig::memory_estimate`]), naming the keys that set the grid.
    pub fn check_memory(&self) -> Result<()> {
        let sizes = self.image_sizes()?;
        let est = self.rig.rig.memory_estimate(&sizes);
        let (avail, source) = crate::geometry::available_memory_bytes();
        if est.bytes > avail as f64 {
            let r = &self.rig.rig.reconstruction;
            let show = |v: Option<f64>| v.map(|x| format!("{x}")).unwrap_or_else(|| "default".into());
            return Err(Error::config(
                self.root.join("rig.toml"),
                "reconstruction (voxel_mm, dz_mm, diameter_mm, z_range_mm)",
                format!(
                    "voxel_mm = {}, dz_mm = {}, diameter_mm = {}, z_range_mm = {} give a grid of {:.3e} × {:.3e} × {:.3e} voxels; \
                     the run would need about {:.3} GiB but {source} is {:.3} GiB; choose a larger voxel_mm or dz_mm, \
                     or a smaller diameter_mm or z_range_mm",
                    show(r.voxel_mm),
                    show(r.dz_mm),
                    show(r.diameter_mm),
                    r.z_range_mm.map(|[a, b]| format!("[{a}, {b}]")).unwrap_or_else(|| "default".into()),
                    est.n,
                    est.n,
                    est.nz,
                    est.bytes / (1u64 << 30) as f64,
                    avail as f64 / (1u64 << 30) as f64,
                ),
            ));
        }
        Ok(())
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
