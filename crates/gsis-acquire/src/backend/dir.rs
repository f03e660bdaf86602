//! Replays recorded images (tests, demos): frame `f` is `<dir>/f.<ext>` if present; otherwise
//! a reference name takes the first `reference*` file and `…_n` the n-th other image (sorted,
//! cyclically), so a short recording serves a long burst.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use gsis::io::dataset::IMAGE_EXTENSIONS;

use super::{frame_number, is_reference, Backend};
use crate::wire::Settings;

/// A folder of image files.
#[derive(Debug, Clone)]
pub struct Dir {
    root: PathBuf,
}

impl Dir {
    /// Replays `root`, which must hold at least one image.
    pub fn new(root: &Path) -> Result<Dir> {
        let d = Dir { root: root.to_path_buf() };
        if d.images()?.is_empty() {
            return Err(Error::dataset(root, "holds no image to replay (png, tif, jpg)"));
        }
        Ok(d)
    }

    fn images(&self) -> Result<Vec<PathBuf>> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&self.root)
            .map_err(|e| Error::io(&self.root, e))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.is_file()
                    && p.extension()
                        .and_then(|e| e.to_str())
                        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
                    && !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'))
            })
            .collect();
        v.sort();
        Ok(v)
    }

    /// The file replayed for `frame`.
    pub fn source(&self, frame: &str) -> Result<PathBuf> {
        let all = self.images()?;
        let stem = |p: &PathBuf| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        if let Some(p) = all.iter().find(|p| stem(p) == frame) {
            return Ok(p.clone());
        }
        let (refs, others): (Vec<&PathBuf>, Vec<&PathBuf>) = all.iter().partition(|p| is_reference(&stem(p)));
        let pick = if is_reference(frame) {
            refs.first().copied()
        } else if others.is_empty() {
            None
        } else {
            let n = frame_number(frame).unwrap_or(1).max(1);
            Some(others[(n - 1) % others.len()])
        };
        pick.cloned()
            .ok_or_else(|| Error::dataset(&self.root, format!("no image to replay for frame `{frame}`")))
    }
}

impl Backend for Dir {
    fn name(&self) -> &'static str {
        "dir"
    }

    fn extension(&self, frame: &str, _settings: &Settings) -> Result<String> {
        let p = self.source(frame)?;
        Ok(p.extension().and_then(|e| e.to_str()).unwrap_or("png").to_ascii_lowercase())
    }

    fn capture(&self, frame: &str, _settings: &Settings, out: &Path) -> Result<()> {
        let p = self.source(frame)?;
        std::fs::copy(&p, out).map(|_| ()).map_err(|e| Error::io(&p, e))
    }

    fn source_dir(&self) -> Option<&Path> {
        Some(&self.root)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_names_then_cyclic_replay() {
        let d = tempfile::tempdir().unwrap();
        assert!(Dir::new(d.path()).is_err());
        for n in ["reference.png", "a.png", "b.tif", "frame_0009.png", ".hidden.png", "notes.txt"] {
            std::fs::write(d.path().join(n), n).unwrap();
        }
        let r = Dir::new(d.path()).unwrap();
        let name = |f: &str| r.source(f).unwrap().file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(name("frame_0009"), "frame_0009.png");
        assert_eq!(name("reference_0003"), "reference.png");
        // Others sorted: a.png, b.tif, frame_0009.png.
        assert_eq!(name("frame_0001"), "a.png");
        assert_eq!(name("frame_0002"), "b.tif");
        assert_eq!(name("frame_0004"), "a.png");
        assert_eq!(r.extension("frame_0002", &Settings::default()).unwrap(), "tif");
        let out = d.path().join("out.bin");
        r.capture("frame_0002", &Settings::default(), &out).unwrap();
        assert_eq!(std::fs::read(out).unwrap(), b"b.tif");
    }
}
