//! What gsis may replace: every folder gsis writes as a whole (a run's OUT, a simulated
//! dataset, a frame's folder of a stream) carries a marker file, [`MARKER`], naming the run
//! that wrote it and every path it wrote. A folder is replaced only when everything in it is
//! proved to be gsis's: listed in its marker, a folder with a marker of its own and nothing
//! else, or a leftover of gsis's own staging naming whose process is dead. Anything else
//! makes the replacement refuse, naming what is in the way; and removal goes file by file
//! (never a recursive delete of the folder), so a file that appears in the meantime stops
//! it instead of being lost.

use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The marker file gsis writes into every output folder it stages.
pub const MARKER: &str = ".gsis-output.json";

/// The content of [`MARKER`]: who wrote the folder and what.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// `gsis <version>`.
    pub written_by: String,
    /// The command line of the writing run.
    pub command: Vec<String>,
    /// Its process id.
    pub pid: u32,
    /// When the folder was completed, milliseconds since the Unix epoch.
    pub created_unix_ms: u64,
    /// Every file and folder written, relative to the marked folder, `/`-separated.
    pub paths: Vec<String>,
}

impl Marker {
    /// A marker of this process listing `paths`.
    pub fn new(paths: Vec<String>) -> Self {
        Marker {
            written_by: format!("gsis {}", env!("CARGO_PKG_VERSION")),
            command: std::env::args().collect(),
            pid: std::process::id(),
            created_unix_ms: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_millis() as u64)
                .unwrap_or(0),
            paths,
        }
    }
}

/// Writes `dir/MARKER` listing `paths` (atomically).
pub(crate) fn write_marker(dir: &Path, paths: Vec<String>) -> Result<()> {
    let json =
        serde_json::to_vec_pretty(&Marker::new(paths)).map_err(|e| Error::stage("marker", e.to_string()))?;
    super::atomic_write(&dir.join(MARKER), &json)
}

/// Reads `dir/MARKER`; `None` when there is none or it is not a marker gsis wrote.
pub(crate) fn read_marker(dir: &Path) -> Option<Marker> {
    let p = dir.join(MARKER);
    let meta = std::fs::symlink_metadata(&p).ok()?;
    if !meta.is_file() || meta.len() > 64 << 20 {
        return None;
    }
    let m: Marker = serde_json::from_slice(&std::fs::read(&p).ok()?).ok()?;
    m.written_by.starts_with("gsis ").then_some(m)
}

/// Every file and folder below `dir`, relative, `/`-separated, sorted, markers left out.
pub(crate) fn list_tree(dir: &Path) -> Result<Vec<String>> {
    fn walk(dir: &Path, prefix: &str, out: &mut Vec<String>) -> Result<()> {
        for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
            let e = e.map_err(|e| Error::io(dir, e))?;
            let name = e.file_name().to_string_lossy().into_owned();
            if name == MARKER {
                continue;
            }
            let rel = if prefix.is_empty() { name } else { format!("{prefix}/{name}") };
            let ft = e.file_type().map_err(|err| Error::io(e.path(), err))?;
            out.push(rel.clone());
            if ft.is_dir() {
                walk(&e.path(), &rel, out)?;
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, "", &mut out)?;
    out.sort();
    Ok(out)
}

/// The process id in a name of gsis's staging: `.NAME.partial-PID`, `.NAME.replaced-PID`
/// (folders) or `.NAME.tmp-PID.EXT` (files of an atomic write).
pub(crate) fn leftover_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    for tag in [".partial-", ".replaced-"] {
        if let Some(i) = rest.rfind(tag) {
            let digits = &rest[i + tag.len()..];
            if i > 0 && !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
                return digits.parse().ok();
            }
        }
    }
    let i = rest.rfind(".tmp-")?;
    let tail = &rest[i + 5..];
    let digits = tail.split('.').next()?;
    (i > 0 && !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) && tail.contains('.'))
        .then(|| digits.parse().ok())
        .flatten()
}

/// Whether process `pid` exists (this process included).
pub(crate) fn pid_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    let Ok(p) = libc::pid_t::try_from(pid) else { return false };
    if p <= 0 {
        // 0 and negative ids name process groups, never one of gsis's runs.
        return true;
    }
    // SAFETY: signal 0 only checks that the process exists and may be signalled.
    let r = unsafe { libc::kill(p, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// A leftover of gsis's staging whose process is dead (safe to remove: nobody writes it).
fn dead_leftover(name: &str) -> bool {
    leftover_pid(name).is_some_and(|pid| pid != std::process::id() && !pid_alive(pid))
}

/// What in `dir` gsis cannot prove it wrote (empty: `dir` may be replaced). A missing `dir`
/// holds nothing; a `dir` that is not a folder is itself in the way.
pub(crate) fn foreign_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let meta = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(dir, e)),
    };
    if !meta.is_dir() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let mut foreign = Vec::new();
    let listed: HashSet<String> = read_marker(dir).map(|m| m.paths.into_iter().collect()).unwrap_or_default();
    check(dir, "", &listed, &mut foreign)?;
    Ok(foreign)
}

/// Walks `dir` against `listed` (the paths of the nearest marker, relative to it; `prefix`
/// is `dir` relative to that marker's folder).
fn check(dir: &Path, prefix: &str, listed: &HashSet<String>, foreign: &mut Vec<PathBuf>) -> Result<()> {
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let path = e.path();
        let ft = e.file_type().map_err(|err| Error::io(&path, err))?;
        let rel = if prefix.is_empty() { name.clone() } else { format!("{prefix}/{name}") };
        if name == MARKER && ft.is_file() {
            continue;
        }
        if ft.is_symlink() {
            // gsis never writes links.
            foreign.push(path);
        } else if dead_leftover(&name) {
            // A staging leftover of a dead run: gsis's by its naming.
        } else if ft.is_dir() && read_marker(&path).is_some() {
            // A folder gsis wrote as a whole (a frame of a stream, a run inside a dataset).
            let own: HashSet<String> =
                read_marker(&path).map(|m| m.paths.into_iter().collect()).unwrap_or_default();
            check(&path, "", &own, foreign)?;
        } else if listed.contains(&rel) {
            if ft.is_dir() {
                check(&path, &rel, listed, foreign)?;
            }
        } else {
            foreign.push(path);
        }
    }
    Ok(())
}

/// Removes `dir`, which [`foreign_entries`] found to be all gsis's, file by file; a file that
/// appeared since stops the removal with an error (it is kept).
pub(crate) fn remove_owned(dir: &Path) -> Result<()> {
    fn walk(dir: &Path) -> Result<()> {
        for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
            let e = e.map_err(|e| Error::io(dir, e))?;
            let path = e.path();
            let ft = e.file_type().map_err(|err| Error::io(&path, err))?;
            if ft.is_dir() {
                walk(&path)?;
            } else {
                std::fs::remove_file(&path).map_err(|err| Error::io(&path, err))?;
            }
        }
        std::fs::remove_dir(dir).map_err(|e| Error::io(dir, e))
    }
    let foreign = foreign_entries(dir)?;
    if !foreign.is_empty() {
        return Err(in_the_way(dir, &foreign));
    }
    walk(dir)
}

/// The refusal naming what gsis did not write in `dir`.
pub(crate) fn in_the_way(dir: &Path, foreign: &[PathBuf]) -> Error {
    let shown: Vec<String> = foreign.iter().take(5).map(|p| p.display().to_string()).collect();
    let more = if foreign.len() > 5 { format!(" and {} more", foreign.len() - 5) } else { String::new() };
    Error::dataset(
        dir,
        format!(
            "exists and is not empty, and gsis did not write (or cannot prove it wrote: no {MARKER} lists it) {}{more}; \
             nothing was changed: choose another output folder or move these away",
            shown.join(", ")
        ),
    )
}

/// Removes the leftovers of dead gsis runs named `.NAME.partial-PID` and `.NAME.replaced-PID`
/// (`NAME` = `name`) in `parent`; nothing else is touched.
pub(crate) fn remove_stale_staging(parent: &Path, name: &str) {
    let Ok(entries) = std::fs::read_dir(parent) else { return };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let ours = [".partial-", ".replaced-"].iter().any(|tag| {
            n.strip_prefix(&format!(".{name}{tag}")).is_some_and(|d| d.bytes().all(|b| b.is_ascii_digit()))
        });
        if ours && dead_leftover(&n) && e.file_type().is_ok_and(|t| t.is_dir()) {
            let _ = remove_staging_tree(&e.path());
        }
    }
}

/// Removes a staging folder of gsis (its own naming, written by one run): the files of the
/// run and nothing that is a link (a link is removed, never followed).
pub(crate) fn remove_staging_tree(dir: &Path) -> std::io::Result<()> {
    std::fs::remove_dir_all(dir)
}

/// `path` made absolute with every existing part resolved (links, `.`, `..`) and the rest
/// normalised by its names: the folder a path will name once created.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().map_err(|e| Error::io(path, e))?.join(path)
    };
    let comps: Vec<Component> = abs.components().collect();
    for k in (1..=comps.len()).rev() {
        let prefix: PathBuf = comps[..k].iter().collect();
        if let Ok(mut base) = prefix.canonicalize() {
            for c in &comps[k..] {
                match c {
                    Component::ParentDir => {
                        base.pop();
                    }
                    Component::Normal(n) => base.push(n),
                    _ => {}
                }
            }
            return Ok(base);
        }
    }
    Ok(abs)
}

/// Refuses an output folder `out` that is the dataset `dataset` or a folder above it.
pub fn refuse_dataset_as_output(out: &Path, dataset: &Path) -> Result<()> {
    let (o, d) = (resolve(out)?, resolve(dataset)?);
    if d.starts_with(&o) {
        let what = if o == d { "is the dataset itself" } else { "is a folder above the dataset" };
        return Err(Error::dataset(
            out,
            format!(
                "{what} ({}): gsis never writes its outputs over its input; choose another --out",
                d.display()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leftover_names_give_their_pid() {
        assert_eq!(leftover_pid(".gsis-out.partial-1234"), Some(1234));
        assert_eq!(leftover_pid(".frame_0001.replaced-7"), Some(7));
        assert_eq!(leftover_pid(".summary.json.tmp-99.json"), Some(99));
        assert_eq!(leftover_pid("gsis-out.partial-1234"), None);
        assert_eq!(leftover_pid(".partial-12"), None);
        assert_eq!(leftover_pid(".x.partial-12a"), None);
        assert_eq!(leftover_pid(".x.tmp-12"), None);
    }

    #[test]
    fn only_listed_or_marked_content_is_owned() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path().join("out");
        std::fs::create_dir_all(d.join("a/b")).unwrap();
        std::fs::write(d.join("a/b/f.npy"), b"x").unwrap();
        std::fs::write(d.join("summary.json"), b"{}").unwrap();
        // No marker: everything is foreign.
        assert_eq!(foreign_entries(&d).unwrap().len(), 2);
        write_marker(&d, list_tree(&d).unwrap()).unwrap();
        assert!(foreign_entries(&d).unwrap().is_empty());
        // A file gsis did not write is named.
        std::fs::write(d.join("a/thesis.tex"), b"precious").unwrap();
        assert_eq!(foreign_entries(&d).unwrap(), vec![d.join("a/thesis.tex")]);
        assert!(remove_owned(&d).is_err());
        assert!(d.join("a/thesis.tex").exists() && d.join("a/b/f.npy").exists());
        std::fs::remove_file(d.join("a/thesis.tex")).unwrap();
        // A nested folder with its own marker is owned through it.
        std::fs::create_dir(d.join("frame")).unwrap();
        std::fs::write(d.join("frame/x"), b"1").unwrap();
        write_marker(&d.join("frame"), vec!["x".into()]).unwrap();
        assert!(foreign_entries(&d).unwrap().is_empty());
        remove_owned(&d).unwrap();
        assert!(!d.exists());
    }

    #[test]
    fn the_dataset_and_its_parents_are_refused() {
        let t = tempfile::tempdir().unwrap();
        let ds = t.path().join("p/ds");
        std::fs::create_dir_all(&ds).unwrap();
        assert!(refuse_dataset_as_output(&ds, &ds).is_err());
        assert!(refuse_dataset_as_output(&t.path().join("p"), &ds).is_err());
        assert!(refuse_dataset_as_output(&ds.join(".."), &ds).is_err());
        assert!(refuse_dataset_as_output(&ds.join("gsis-out/../.."), &ds).is_err());
        assert!(refuse_dataset_as_output(&ds.join("gsis-out"), &ds).is_ok());
        assert!(refuse_dataset_as_output(&t.path().join("p/other"), &ds).is_ok());
    }
}
