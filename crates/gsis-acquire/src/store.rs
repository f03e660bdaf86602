//! A node's frame store: each frame is its image file and a `<frame>.json` of [`FrameMeta`]
//! (SHA-256, size, trigger instants), both written under temporary names and renamed, the
//! metadata last; a frame stays until the coordinator acknowledges it, across restarts.

use std::path::{Path, PathBuf};

use gsis::{Error, Result};
use sha2::{Digest, Sha256};

use crate::auth::hex;
use crate::wire::{valid_name, FrameMeta};

/// The store folder of one node.
#[derive(Debug, Clone)]
pub struct Store {
    dir: PathBuf,
}

/// SHA-256 and size of a file, read in pieces.
pub fn sha256_file(path: &Path) -> Result<(String, u64)> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut n_total = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(|e| Error::io(path, e))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        n_total += n as u64;
    }
    Ok((hex(&h.finalize()), n_total))
}

impl Store {
    /// Opens (creating) `dir`; leftovers of an interrupted capture (temporary files, images
    /// without metadata) are removed, so only whole frames are ever served.
    pub fn open(dir: &Path) -> Result<Store> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let store = Store { dir: dir.to_path_buf() };
        let metas: Vec<String> = store.list()?.into_iter().map(|m| m.file).collect();
        for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let orphan = !name.ends_with(".json") && !metas.contains(&name);
            if orphan && e.path().is_file() {
                let _ = std::fs::remove_file(e.path());
            }
        }
        Ok(store)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Where a capture writes frame `frame` with extension `ext` before [`Store::commit`].
    pub fn staging_path(&self, frame: &str, ext: &str) -> PathBuf {
        self.dir.join(format!(".{frame}.capturing.{ext}"))
    }

    /// Takes the file a backend wrote at `staged` into the store: checksums it, renames it to
    /// `<frame>.<ext>` and writes the metadata (`meta.sha256`, `bytes` and `file` are filled in).
    pub fn commit(&self, staged: &Path, ext: &str, mut meta: FrameMeta) -> Result<FrameMeta> {
        if !valid_name(&meta.frame) {
            return Err(Error::param("frame", format!("`{}` is not a valid frame name", meta.frame)));
        }
        if self.get(&meta.frame).is_some() {
            return Err(Error::dataset(
                self.dir.join(format!("{}.json", meta.frame)),
                "frame is held already (not yet acknowledged); choose another name",
            ));
        }
        let (sha, bytes) = sha256_file(staged)?;
        meta.sha256 = sha;
        meta.bytes = bytes;
        meta.file = format!("{}.{ext}", meta.frame);
        let target = self.dir.join(&meta.file);
        std::fs::rename(staged, &target).map_err(|e| Error::io(&target, e))?;
        let json = serde_json::to_vec_pretty(&meta).expect("metadata serialises");
        gsis::io::atomic_write(&self.dir.join(format!("{}.json", meta.frame)), &json)?;
        Ok(meta)
    }

    /// Every frame held whose file is present with its recorded size, sorted by name.
    pub fn list(&self) -> Result<Vec<FrameMeta>> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))?.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') || !name.ends_with(".json") {
                continue;
            }
            let Ok(text) = std::fs::read(&p) else { continue };
            let Ok(meta) = serde_json::from_slice::<FrameMeta>(&text) else { continue };
            let len = std::fs::metadata(self.dir.join(&meta.file)).map(|m| m.len()).ok();
            if valid_name(&meta.frame) && len == Some(meta.bytes) {
                out.push(meta);
            }
        }
        out.sort_by(|a, b| a.frame.cmp(&b.frame));
        Ok(out)
    }

    /// Number of frames held (metadata files counted, not read).
    pub fn count(&self) -> usize {
        std::fs::read_dir(&self.dir)
            .map(|rd| {
                rd.flatten()
                    .filter(|e| {
                        let n = e.file_name();
                        let n = n.to_string_lossy();
                        n.ends_with(".json") && !n.starts_with('.')
                    })
                    .count()
            })
            .unwrap_or(0)
    }

    /// The frame `frame`, if held.
    pub fn get(&self, frame: &str) -> Option<FrameMeta> {
        if !valid_name(frame) {
            return None;
        }
        let text = std::fs::read(self.dir.join(format!("{frame}.json"))).ok()?;
        let meta: FrameMeta = serde_json::from_slice(&text).ok()?;
        (meta.frame == frame).then_some(meta)
    }

    /// The path of a held file `file` (`<frame>.<ext>`), if it belongs to a held frame.
    pub fn file_path(&self, file: &str) -> Option<(FrameMeta, PathBuf)> {
        let stem = file.rsplit_once('.').map(|(s, _)| s)?;
        let meta = self.get(stem)?;
        (meta.file == file).then(|| (meta.clone(), self.dir.join(&meta.file)))
    }

    /// Deletes frame `frame` (metadata first, so a crash leaves an orphan file, removed at the
    /// next open, never metadata without its file); false if it was not held.
    pub fn remove(&self, frame: &str) -> bool {
        let Some(meta) = self.get(frame) else { return false };
        let ok = std::fs::remove_file(self.dir.join(format!("{frame}.json"))).is_ok();
        let _ = std::fs::remove_file(self.dir.join(&meta.file));
        ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::Settings;

    fn meta(frame: &str) -> FrameMeta {
        FrameMeta {
            frame: frame.into(),
            file: String::new(),
            bytes: 0,
            sha256: String::new(),
            camera: "cam0".into(),
            scheduled_ns: 1,
            fired_ns: 2,
            trigger: "schedule".into(),
            settings: Settings::default(),
        }
    }

    #[test]
    fn frames_survive_reopen_until_removed_and_leftovers_go() {
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path()).unwrap();
        let st = s.staging_path("frame_0001", "png");
        std::fs::write(&st, b"abc").unwrap();
        let m = s.commit(&st, "png", meta("frame_0001")).unwrap();
        // FIPS 180-2: SHA-256("abc").
        assert_eq!(m.sha256, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!((m.bytes, m.file.as_str()), (3, "frame_0001.png"));
        let st2 = s.staging_path("frame_0001", "png");
        std::fs::write(&st2, b"x").unwrap();
        assert!(s.commit(&st2, "png", meta("frame_0001")).is_err(), "a held frame is never replaced");
        // An interrupted capture (staged file, no metadata) disappears on reopen.
        std::fs::write(s.staging_path("frame_0002", "png"), b"half").unwrap();
        let s = Store::open(d.path()).unwrap();
        assert_eq!(s.list().unwrap(), vec![m.clone()]);
        assert_eq!(s.count(), 1);
        assert!(!s.staging_path("frame_0002", "png").exists());
        assert_eq!(s.file_path("frame_0001.png").unwrap().0, m);
        assert!(s.file_path("../frame_0001.png").is_none() && s.file_path("frame_0001.jpg").is_none());
        assert!(s.remove("frame_0001") && !s.remove("frame_0001"));
        assert!(s.list().unwrap().is_empty());
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    }
}
