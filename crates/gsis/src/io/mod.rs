//! Files of the contract: rig.toml, dataset folders, images, `.npy`, and atomic writes.

pub mod dataset;
mod direct;
pub mod image;
pub mod interop;
pub mod interrupt;
pub mod npy;
pub mod owned;
pub mod pieces;
pub mod rig;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The temporary name beside `path` that [`atomic_write`] writes before renaming.
pub(crate) fn temp_path(path: &Path) -> PathBuf {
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
pub(crate) fn atomic_write_pieces(path: &Path, pieces: &[pieces::Piece]) -> Result<()> {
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
/// outputs): dropping it without [`StagedDir::commit`] removes the partial folder, and so does
/// SIGTERM or SIGINT once [`interrupt::install_signal_cleanup`] ran. The committed folder
/// carries the marker of [`owned`], listing everything in it.
#[derive(Debug)]
pub struct StagedDir {
    staging: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// Prepares `target`: it must be absent or an empty folder or (with `replace`) an earlier
    /// gsis output that holds nothing gsis did not write (see [`owned`]); otherwise the error
    /// names what is in the way. Staging folders of dead gsis runs for the same target are
    /// removed.
    pub fn new(target: &Path, replace: bool) -> Result<Self> {
        Self::check_target(target, replace)?;
        let parent = target.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        let name =
            target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
        owned::remove_stale_staging(parent, &name);
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if staging.exists() {
            owned::remove_staging_tree(&staging).map_err(|e| Error::io(&staging, e))?;
        }
        std::fs::create_dir(&staging).map_err(|e| Error::io(&staging, e))?;
        interrupt::register(&staging);
        Ok(StagedDir { staging, target: target.to_path_buf(), committed: false })
    }

    fn check_target(target: &Path, replace: bool) -> Result<()> {
        let meta = match std::fs::symlink_metadata(target) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(Error::io(target, e)),
        };
        if !meta.is_dir() {
            return Err(Error::dataset(
                target,
                "exists and is not a folder (a file or a link); choose another path or remove it",
            ));
        }
        let empty = std::fs::read_dir(target).map_err(|e| Error::io(target, e))?.next().is_none();
        if empty {
            return Ok(());
        }
        if !replace {
            return Err(Error::dataset(target, "exists and is not empty; choose another path or remove it"));
        }
        let foreign = owned::foreign_entries(target)?;
        if !foreign.is_empty() {
            return Err(owned::in_the_way(target, &foreign));
        }
        Ok(())
    }

    /// The folder to write into.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Writes the marker and moves the staged folder to its target name; an earlier output
    /// there is checked again (something may have been put in it since), moved aside and
    /// removed as far as it is gsis's.
    pub fn commit(mut self) -> Result<PathBuf> {
        owned::write_marker(&self.staging, owned::list_tree(&self.staging)?)?;
        let mut guard = interrupt::commit_guard();
        let aside = if self.target.exists() {
            let foreign = owned::foreign_entries(&self.target)?;
            if !foreign.is_empty() {
                return Err(owned::in_the_way(&self.target, &foreign));
            }
            let name = self.target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let aside = self.target.with_file_name(format!(".{name}.replaced-{}", std::process::id()));
            std::fs::rename(&self.target, &aside).map_err(|e| Error::io(&self.target, e))?;
            guard.register_replaced(&aside);
            Some(aside)
        } else {
            None
        };
        if let Err(e) = std::fs::rename(&self.staging, &self.target) {
            if let Some(a) = &aside {
                // Put the earlier output back where it was.
                let _ = std::fs::rename(a, &self.target);
                guard.forget(a);
            }
            return Err(Error::io(&self.target, e));
        }
        guard.forget(&self.staging);
        self.committed = true;
        drop(guard);
        if let Some(a) = aside {
            // Whatever is left (a file put there while the run wrote) stays, under the aside
            // name, and is named.
            let removed = owned::remove_owned(&a);
            interrupt::unregister(&a);
            removed.map_err(|e| {
                Error::dataset(
                    &self.target,
                    format!("written; the earlier output, moved to {}, was not removed: {e}", a.display()),
                )
            })?;
        }
        Ok(self.target.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = owned::remove_staging_tree(&self.staging);
            interrupt::unregister(&self.staging);
        }
    }
}
