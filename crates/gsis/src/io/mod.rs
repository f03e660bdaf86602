//! Files of the contract: rig.toml, dataset folders, images, `.npy`, and atomic writes.

pub mod dataset;
mod direct;
pub mod image;
pub mod interop;
pub mod npy;
pub mod pieces;
pub mod rig;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The temporary name beside `path` that [`atomic_write`] writes before renaming.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    // Keep the extension last so encoders that look at it still see it.
    path.with_file_name(format!(
        ".{}.tmp-{}.{}",
        name,
        std::process::id(),
        path.extension().and_then(|e| e.to_str()).unwrap_or("tmp")
    ))
}

/// Writes `bytes` to a temporary file beside `path` and renames it into place, so a reader
/// never sees a half-written file.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    atomic_write_pieces(path, &[pieces::Piece::Bytes(bytes)])
}

/// [`atomic_write`] of the bytes of `pieces`: large files are filled block by block from the
/// pieces and written past the page cache where the filesystem allows it (see `io/direct.rs`).
pub fn atomic_write_pieces(path: &Path, pieces: &[pieces::Piece]) -> Result<()> {
    atomic_write_with(path, |tmp| direct::write_pieces(tmp, pieces).map_err(|e| Error::io(path, e)))
}

/// Runs `write` on a temporary path beside `path`, then renames; on failure removes the
/// temporary file.
pub fn atomic_write_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
    }
    let tmp = temp_path(path);
    match write(&tmp) {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::io(path, e)
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// A folder that is filled under a temporary name and renamed when whole (datasets, run
/// outputs): dropping it without [`StagedDir::commit`] removes the partial folder.
#[derive(Debug)]
pub struct StagedDir {
    staging: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// Prepares `target`: fails if it exists and is not an empty folder (or, with
    /// `replace`, replaces it on commit).
    pub fn new(target: &Path, replace: bool) -> Result<Self> {
        if target.exists() && !replace {
            let empty = std::fs::read_dir(target).map(|mut d| d.next().is_none()).unwrap_or(false);
            if !empty {
                return Err(Error::dataset(
                    target,
                    "exists and is not empty; choose another path or remove it",
                ));
            }
        }
        let parent = target.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        let name =
            target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
        }
        std::fs::create_dir(&staging).map_err(|e| Error::io(&staging, e))?;
        Ok(StagedDir { staging, target: target.to_path_buf(), committed: false })
    }

    /// The folder to write into.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Moves the staged folder to its target name.
    pub fn commit(mut self) -> Result<PathBuf> {
        if self.target.exists() {
            std::fs::remove_dir_all(&self.target).map_err(|e| Error::io(&self.target, e))?;
        }
        std::fs::rename(&self.staging, &self.target).map_err(|e| Error::io(&self.target, e))?;
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}
