//! The datasets of a campaign folder: every folder with a `rig.toml` of its own, or with a
//! folder for every camera of the nearest `rig.toml` above it (a rig shared by the passes of
//! one site). Datasets do not nest: a dataset's own folders are not searched further.

use std::path::{Path, PathBuf};

use anyhow::Context;

/// One pass of the campaign.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CampaignDataset {
    /// Path relative to the campaign folder, `/`-separated: the dataset's name in the table
    /// and under OUT.
    pub id: String,
    /// The dataset folder.
    pub dir: PathBuf,
    /// Its rig.toml (its own, or the shared one above it).
    pub rig: PathBuf,
}

/// Camera names of a rig.toml, read leniently: discovery only needs the names, and a broken
/// rig file is reported by the dataset's own run, with the file, key and problem.
fn camera_names(rig: &Path) -> Vec<String> {
    let Ok(text) = std::fs::read_to_string(rig) else { return Vec::new() };
    let Ok(value) = text.parse::<toml::Table>() else { return Vec::new() };
    value
        .get("camera")
        .and_then(|c| c.as_array())
        .map(|cams| {
            cams.iter().filter_map(|c| c.get("name").and_then(|n| n.as_str()).map(str::to_string)).collect()
        })
        .unwrap_or_default()
}

/// Every dataset under `campaign`, sorted by id. `skip` (the batch's own output folder, when it
/// lies inside the campaign) and the `gsis-out` folders of earlier runs are not searched.
pub fn discover(campaign: &Path, skip: &[PathBuf]) -> anyhow::Result<Vec<CampaignDataset>> {
    let campaign =
        campaign.canonicalize().with_context(|| format!("{}: not a campaign folder", campaign.display()))?;
    anyhow::ensure!(campaign.is_dir(), "{}: not a folder", campaign.display());
    let skip: Vec<PathBuf> = skip.iter().filter_map(|p| p.canonicalize().ok()).collect();
    let mut found = Vec::new();
    walk(&campaign, &campaign, None, &skip, &mut found, 0)?;
    found.sort_by(|a, b| a.id.cmp(&b.id));
    Ok(found)
}

fn walk(
    campaign: &Path,
    dir: &Path,
    inherited: Option<(&Path, &[String])>,
    skip: &[PathBuf],
    found: &mut Vec<CampaignDataset>,
    depth: usize,
) -> anyhow::Result<()> {
    // Campaign trees are site / day / pass: a bound keeps a symlink loop from recursing forever.
    anyhow::ensure!(depth <= 32, "{}: campaign folders nested deeper than 32 levels", dir.display());
    let own = dir.join("rig.toml");
    let id = || {
        let rel = dir.strip_prefix(campaign).unwrap_or(dir);
        let s = rel.components().map(|c| c.as_os_str().to_string_lossy()).collect::<Vec<_>>().join("/");
        if s.is_empty() {
            ".".to_string()
        } else {
            s
        }
    };
    let own_names = if own.is_file() { camera_names(&own) } else { Vec::new() };
    let is_dataset_with = |names: &[String]| !names.is_empty() && names.iter().all(|n| dir.join(n).is_dir());
    if own.is_file() && (is_dataset_with(&own_names) || own_names.is_empty() && has_camera_like_folder(dir)) {
        found.push(CampaignDataset { id: id(), dir: dir.to_path_buf(), rig: own });
        return Ok(());
    }
    if own.is_file() && own_names.is_empty() {
        // A rig.toml that names no camera cannot be shared: let its run report it.
        found.push(CampaignDataset { id: id(), dir: dir.to_path_buf(), rig: own });
        return Ok(());
    }
    if let Some((rig, names)) = inherited {
        if !own.is_file() && is_dataset_with(names) {
            found.push(CampaignDataset { id: id(), dir: dir.to_path_buf(), rig: rig.to_path_buf() });
            return Ok(());
        }
    }
    // Not a dataset itself: a rig.toml here is shared with the folders below.
    let shared_names;
    let next = if own.is_file() {
        shared_names = own_names;
        Some((own.as_path(), shared_names.as_slice()))
    } else {
        inherited
    };
    let mut subdirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot list the folder", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    for sub in subdirs {
        let name = sub.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        if name.starts_with('.') || name == "gsis-out" || name == "truth" || name == "calibration" {
            continue;
        }
        if let Ok(c) = sub.canonicalize() {
            if skip.iter().any(|s| c.starts_with(s)) {
                continue;
            }
        }
        walk(campaign, &sub, next, skip, found, depth + 1)?;
    }
    Ok(())
}

/// A folder that holds at least one sub-folder with a `reference*` image: it looks like a
/// dataset even when its rig.toml could not be read.
fn has_camera_like_folder(dir: &Path) -> bool {
    let Ok(entries) = std::fs::read_dir(dir) else { return false };
    entries.filter_map(|e| e.ok()).any(|e| {
        e.path().is_dir()
            && std::fs::read_dir(e.path())
                .map(|mut it| {
                    it.any(|f| {
                        f.ok().is_some_and(|f| f.file_name().to_string_lossy().starts_with("reference"))
                    })
                })
                .unwrap_or(false)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    const RIG: &str = "[[camera]]\nname = \"a\"\n[[camera]]\nname = \"b\"\n";

    #[test]
    fn own_and_shared_rigs_and_skips() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path();
        // site1 shares its rig with two passes; site2/p1 has its own; site2/p2 lacks camera b.
        std::fs::create_dir_all(root.join("site1")).unwrap();
        std::fs::write(root.join("site1/rig.toml"), RIG).unwrap();
        for p in ["site1/day1/pass1", "site1/day1/pass2"] {
            touch(&root.join(p).join("a/reference.png"));
            touch(&root.join(p).join("b/reference.png"));
        }
        std::fs::create_dir_all(root.join("site2/p1/a")).unwrap();
        std::fs::create_dir_all(root.join("site2/p1/b")).unwrap();
        std::fs::write(root.join("site2/p1/rig.toml"), RIG).unwrap();
        std::fs::create_dir_all(root.join("site2/p2/a")).unwrap();
        // An output folder inside the campaign and a dataset's own gsis-out are not searched.
        std::fs::create_dir_all(root.join("out/runs/x/a")).unwrap();
        std::fs::write(root.join("out/runs/x/rig.toml"), RIG).unwrap();
        std::fs::create_dir_all(root.join("site2/p1/gsis-out")).unwrap();
        let found = discover(root, &[root.join("out")]).unwrap();
        let ids: Vec<&str> = found.iter().map(|d| d.id.as_str()).collect();
        assert_eq!(ids, ["site1/day1/pass1", "site1/day1/pass2", "site2/p1"]);
        assert_eq!(found[0].rig, root.canonicalize().unwrap().join("site1/rig.toml"));
        assert_eq!(found[2].rig, root.canonicalize().unwrap().join("site2/p1/rig.toml"));
    }

    #[test]
    fn a_single_dataset_is_a_campaign_of_one() {
        let t = tempfile::tempdir().unwrap();
        std::fs::write(t.path().join("rig.toml"), RIG).unwrap();
        touch(&t.path().join("a/reference.png"));
        touch(&t.path().join("b/reference.png"));
        let found = discover(t.path(), &[]).unwrap();
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].id, ".");
    }
}
