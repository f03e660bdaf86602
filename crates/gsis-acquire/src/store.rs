//! A node's frame store: each frame is its image file and a `<frame>.json` of [`FrameMeta`]
//! (SHA-256, size, trigger instants), both written under temporary names and renamed, the
//! metadata last; a frame stays until the coordinator acknowledges it, across restarts.
//!
//! The store removes only what it wrote: every frame is recorded in the store's manifest
//! ([`MANIFEST`]) before any of its files is created, and at start-up a file that no record
//! accounts for makes the node refuse the folder (naming the file) instead of deleting it.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};
use sha2::{Digest, Sha256};

use crate::auth::hex;
use crate::wire::{valid_name, FrameMeta};

/// The manifest: its first line names the format, each further line `frame <name> <ext>`
/// records a frame whose files the node creates.
pub const MANIFEST: &str = ".gsis-node-store";
const MANIFEST_HEADER: &str = "gsis-node-store 1";
/// The burst in progress, kept so that a restarted node takes the rest of it.
pub const SCHEDULE: &str = ".schedule.json";

/// A burst in progress, as kept in [`SCHEDULE`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Schedule {
    /// The request as accepted.
    pub request: crate::wire::CaptureRequest,
    /// The file extension of each frame.
    pub exts: Vec<String>,
}

/// The store folder of one node.
#[derive(Debug)]
pub struct Store {
    dir: PathBuf,
    /// Appends to the manifest; one writer at a time.
    manifest: std::sync::Mutex<()>,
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

/// `path` made absolute with `.` and `..` resolved and symbolic links followed as far as the
/// path exists (a folder not created yet is compared by name).
fn resolved(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().map(|d| d.join(path)).unwrap_or_else(|_| path.to_path_buf())
    };
    let mut existing = abs.clone();
    let mut rest = Vec::new();
    loop {
        if let Ok(c) = existing.canonicalize() {
            let mut out = c;
            for r in rest.iter().rev() {
                out.push(r);
            }
            return out;
        }
        match (existing.file_name().map(|n| n.to_os_string()), existing.parent()) {
            (Some(n), Some(p)) => {
                rest.push(n);
                existing = p.to_path_buf();
            }
            _ => break,
        }
    }
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

/// Refuses a store folder that is, lies inside, or holds `source` (a folder the backend reads,
/// such as the recording a `dir` node replays): the store's clean-up must never reach it.
pub fn check_apart(store: &Path, source: &Path) -> Result<()> {
    let (s, r) = (resolved(store), resolved(source));
    let why = if s == r {
        "is the folder the backend reads frames from"
    } else if s.starts_with(&r) {
        "lies inside the folder the backend reads frames from"
    } else if r.starts_with(&s) {
        "holds the folder the backend reads frames from"
    } else {
        return Ok(());
    };
    Err(Error::param(
        "store",
        format!("{} {why} ({}); give the store a folder of its own", store.display(), source.display()),
    ))
}

/// What one manifest record owns: the frame's image `<frame>.<ext>`, its metadata
/// `<frame>.json`, and the temporary names they are written under.
fn owned_names(frame: &str, ext: &str) -> [String; 4] {
    [
        format!("{frame}.{ext}"),
        format!("{frame}.json"),
        staging_name(frame, ext),
        format!(".{frame}.json.writing"),
    ]
}

fn staging_name(frame: &str, ext: &str) -> String {
    format!(".{frame}.capturing.{ext}")
}

/// An extension the store accepts: 1..8 ASCII letters or digits.
fn valid_ext(ext: &str) -> bool {
    (1..=8).contains(&ext.len()) && ext.bytes().all(|b| b.is_ascii_alphanumeric())
}

/// Writes `bytes` to `dir/.<name>.writing`, syncs, and renames it to `dir/<name>`.
fn write_renamed(dir: &Path, name: &str, bytes: &[u8]) -> Result<()> {
    let tmp = dir.join(format!(".{}.writing", name.trim_start_matches('.')));
    let target = dir.join(name);
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
        std::fs::rename(&tmp, &target)
    })();
    res.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(&target, e)
    })
}

impl Store {
    /// Opens `dir`, creating it (and its manifest) if it does not exist. A folder without a
    /// manifest must be empty, and every file of a folder with one must be a file the
    /// manifest records; otherwise the store is refused with an error naming the file, and
    /// nothing is touched. Leftovers of an interrupted capture (temporary files, images
    /// without metadata) that the manifest records are removed, so only whole frames are
    /// ever served.
    pub fn open(dir: &Path) -> Result<Store> {
        match std::fs::symlink_metadata(dir) {
            Ok(m) if !m.is_dir() => return Err(Error::dataset(dir, "store: exists and is not a folder")),
            Ok(_) => {}
            Err(_) => std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?,
        }
        let store = Store { dir: dir.to_path_buf(), manifest: std::sync::Mutex::new(()) };
        let mpath = dir.join(MANIFEST);
        let mut entries: Vec<String> = Vec::new();
        for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
            let e = e.map_err(|e| Error::io(dir, e))?;
            entries.push(e.file_name().to_string_lossy().into_owned());
        }
        entries.sort();
        let foreign = |name: &str, why: &str| {
            Error::dataset(
                dir.join(name),
                format!(
                    "store: {why}; the node removes only files it wrote, so it will not use this \
                     folder: move it away or give --store an empty or new folder"
                ),
            )
        };
        let text = match std::fs::read(&mpath) {
            Ok(t) => String::from_utf8(t).map_err(|_| foreign(MANIFEST, "is not a node store manifest"))?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                if let Some(first) = entries.first() {
                    return Err(foreign(
                        first,
                        "was not written by a gsis node (the folder has no store manifest)",
                    ));
                }
                write_renamed(dir, MANIFEST, format!("{MANIFEST_HEADER}\n").as_bytes())?;
                return Ok(store);
            }
            Err(e) => return Err(Error::io(&mpath, e)),
        };
        let mut lines = text.lines();
        if lines.next() != Some(MANIFEST_HEADER) {
            return Err(foreign(MANIFEST, "is not a node store manifest of this version"));
        }
        // Which record owns each name; a torn last line (a crash while appending) records
        // nothing, and its frame's files were never created.
        let mut owner: BTreeMap<String, (String, String)> = BTreeMap::new();
        for l in lines {
            let mut w = l.split(' ');
            if let (Some("frame"), Some(f), Some(x), None) = (w.next(), w.next(), w.next(), w.next()) {
                if valid_name(f) && valid_ext(x) {
                    for n in owned_names(f, x) {
                        owner.insert(n, (f.to_string(), x.to_string()));
                    }
                }
            }
        }
        let own_files = [
            MANIFEST.to_string(),
            SCHEDULE.to_string(),
            ".schedule.json.writing".into(),
            ".gsis-node-store.writing".into(),
        ];
        let mut frames: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
        for name in &entries {
            if own_files.contains(name) {
                continue;
            }
            let Some(rec) = owner.get(name) else {
                return Err(foreign(name, "is not a file this node recorded writing"));
            };
            if !std::fs::symlink_metadata(dir.join(name)).map(|m| m.is_file()).unwrap_or(false) {
                return Err(foreign(name, "is not a regular file, and the node writes only regular files"));
            }
            frames.entry(rec.clone()).or_default().push(name.clone());
        }
        let mut kept = String::from(MANIFEST_HEADER);
        kept.push('\n');
        for ((f, x), names) in &frames {
            if store.get(f).is_some_and(|m| m.file == format!("{f}.{x}")) && store.whole(f) {
                for n in names.iter().filter(|n| n.starts_with('.')) {
                    let _ = std::fs::remove_file(dir.join(n));
                }
                kept.push_str(&format!("frame {f} {x}\n"));
            } else {
                for n in names {
                    let _ = std::fs::remove_file(dir.join(n));
                }
            }
        }
        let _ = std::fs::remove_file(dir.join(".gsis-node-store.writing"));
        let _ = std::fs::remove_file(dir.join(".schedule.json.writing"));
        write_renamed(dir, MANIFEST, kept.as_bytes())?;
        Ok(store)
    }

    /// True if frame `frame`'s metadata is readable and its file has the recorded size.
    fn whole(&self, frame: &str) -> bool {
        self.get(frame)
            .is_some_and(|m| std::fs::metadata(self.dir.join(&m.file)).map(|d| d.len()).ok() == Some(m.bytes))
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Records frame `frame` with extension `ext` in the manifest and returns the path the
    /// backend writes it to before [`Store::commit`].
    pub fn stage(&self, frame: &str, ext: &str) -> Result<PathBuf> {
        if !valid_name(frame) {
            return Err(Error::param("frame", format!("`{frame}` is not a valid frame name")));
        }
        if !valid_ext(ext) {
            return Err(Error::param("extension", format!("`{ext}` is not a valid file extension")));
        }
        let path = self.dir.join(MANIFEST);
        let _one = self.manifest.lock().unwrap_or_else(|p| p.into_inner());
        let mut f = std::fs::OpenOptions::new().append(true).open(&path).map_err(|e| Error::io(&path, e))?;
        // On disk before any file of the frame exists: a crash can leave a record without
        // files, never a file without its record.
        f.write_all(format!("frame {frame} {ext}\n").as_bytes())
            .and_then(|_| f.sync_data())
            .map_err(|e| Error::io(&path, e))?;
        Ok(self.dir.join(staging_name(frame, ext)))
    }

    /// Takes the file a backend wrote at `staged` (from [`Store::stage`]) into the store:
    /// checksums it, renames it to `<frame>.<ext>` and writes the metadata (`meta.sha256`,
    /// `bytes` and `file` are filled in).
    pub fn commit(&self, staged: &Path, ext: &str, mut meta: FrameMeta) -> Result<FrameMeta> {
        if !valid_name(&meta.frame) {
            return Err(Error::param("frame", format!("`{}` is not a valid frame name", meta.frame)));
        }
        if staged != self.dir.join(staging_name(&meta.frame, ext)) {
            return Err(Error::param(
                "staged",
                format!("{} is not where the store stages this frame", staged.display()),
            ));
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
        write_renamed(&self.dir, &format!("{}.json", meta.frame), &json)?;
        Ok(meta)
    }
    /// Keeps `s` as the burst in progress (replacing an earlier one).
    pub fn save_schedule(&self, s: &Schedule) -> Result<()> {
        write_renamed(&self.dir, SCHEDULE, &serde_json::to_vec(s).expect("schedule serialises"))
    }

    /// The burst that was in progress when the node stopped, if any; a schedule that cannot be
    /// read is an error naming the file (the node wrote it, so it was altered).
    pub fn load_schedule(&self) -> Result<Option<Schedule>> {
        let p = self.dir.join(SCHEDULE);
        match std::fs::read(&p) {
            Ok(b) => serde_json::from_slice(&b).map(Some).map_err(|e| {
                Error::dataset(&p, format!("store: unreadable burst schedule: {e}; move it away"))
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(Error::io(&p, e)),
        }
    }

    /// The burst is over.
    pub fn clear_schedule(&self) {
        let _ = std::fs::remove_file(self.dir.join(SCHEDULE));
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
        // The file must be the frame's own `<frame>.<ext>`: never a path elsewhere.
        let own_file = meta.file.strip_prefix(frame).and_then(|r| r.strip_prefix('.')).is_some_and(valid_ext);
        (meta.frame == frame && own_file).then_some(meta)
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

    fn names(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn frames_survive_reopen_until_removed_and_leftovers_go() {
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path()).unwrap();
        let st = s.stage("frame_0001", "png").unwrap();
        std::fs::write(&st, b"abc").unwrap();
        let m = s.commit(&st, "png", meta("frame_0001")).unwrap();
        // FIPS 180-2: SHA-256("abc").
        assert_eq!(m.sha256, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!((m.bytes, m.file.as_str()), (3, "frame_0001.png"));
        let st2 = s.stage("frame_0001", "png").unwrap();
        std::fs::write(&st2, b"x").unwrap();
        assert!(s.commit(&st2, "png", meta("frame_0001")).is_err(), "a held frame is never replaced");
        std::fs::remove_file(&st2).unwrap();
        // An interrupted capture (staged file, no metadata) disappears on reopen.
        let st3 = s.stage("frame_0002", "png").unwrap();
        std::fs::write(&st3, b"half").unwrap();
        drop(s);
        let s = Store::open(d.path()).unwrap();
        assert_eq!(s.list().unwrap(), vec![m.clone()]);
        assert_eq!(s.count(), 1);
        assert!(!st3.exists());
        assert_eq!(s.file_path("frame_0001.png").unwrap().0, m);
        assert!(s.file_path("../frame_0001.png").is_none() && s.file_path("frame_0001.jpg").is_none());
        assert!(s.remove("frame_0001") && !s.remove("frame_0001"));
        assert!(s.list().unwrap().is_empty());
        drop(s);
        let _s = Store::open(d.path()).unwrap();
        assert_eq!(names(d.path()), vec![MANIFEST]);
    }

    #[test]
    fn a_store_holding_files_it_did_not_write_is_refused_untouched() {
        // A folder of someone's files (no manifest): refused, naming a file, nothing deleted.
        let d = tempfile::tempdir().unwrap();
        for n in ["thesis.tex", "a.png", "b.json"] {
            std::fs::write(d.path().join(n), n).unwrap();
        }
        let e = Store::open(d.path()).unwrap_err().to_string();
        assert!(e.contains("a.png") && e.contains("not written by a gsis node"), "{e}");
        assert_eq!(names(d.path()), vec!["a.png", "b.json", "thesis.tex"]);
        for n in ["a.png", "b.json", "thesis.tex"] {
            assert_eq!(std::fs::read(d.path().join(n)).unwrap(), n.as_bytes());
        }
        // A store of the node's own, with a stranger's file added (even one named like a
        // frame, or like an image without metadata that the old clean-up removed).
        let d = tempfile::tempdir().unwrap();
        let s = Store::open(d.path()).unwrap();
        let st = s.stage("frame_0001", "png").unwrap();
        std::fs::write(&st, b"abc").unwrap();
        s.commit(&st, "png", meta("frame_0001")).unwrap();
        drop(s);
        for stranger in ["frame_0002.png", "notes.txt", ".frame_0003.capturing.png"] {
            std::fs::write(d.path().join(stranger), b"mine").unwrap();
            let e = Store::open(d.path()).unwrap_err().to_string();
            assert!(e.contains(stranger) && e.contains("not a file this node recorded"), "{e}");
            assert_eq!(std::fs::read(d.path().join(stranger)).unwrap(), b"mine");
            std::fs::remove_file(d.path().join(stranger)).unwrap();
        }
        std::fs::create_dir(d.path().join("frame_0001.png.d")).unwrap();
        assert!(Store::open(d.path()).is_err());
        std::fs::remove_dir(d.path().join("frame_0001.png.d")).unwrap();
        let s = Store::open(d.path()).unwrap();
        assert_eq!(s.count(), 1);
        // A file in place of the folder.
        let f = d.path().join("file");
        std::fs::write(&f, b"x").unwrap();
        assert!(Store::open(&f).unwrap_err().to_string().contains("not a folder"));
        assert_eq!(std::fs::read(&f).unwrap(), b"x");
    }

    #[test]
    fn store_and_replayed_folder_must_be_apart() {
        let d = tempfile::tempdir().unwrap();
        let rec = d.path().join("rec");
        std::fs::create_dir_all(&rec).unwrap();
        assert!(check_apart(&rec, &rec).unwrap_err().to_string().contains("is the folder"));
        assert!(check_apart(&rec.join("."), &rec).is_err());
        assert!(check_apart(&rec.join("store"), &rec).unwrap_err().to_string().contains("inside"));
        assert!(check_apart(d.path(), &rec).unwrap_err().to_string().contains("holds"));
        assert!(check_apart(&d.path().join("x/../rec"), &rec).is_err());
        assert!(check_apart(&d.path().join("store"), &rec).is_ok());
        assert!(check_apart(&d.path().join("recorded"), &rec).is_ok());
    }
}
