//! `[processing.field] enabled = false` (docs/dataset.md section 4.1): the frames are used as
//! read. On frames that match their references it changes nothing that matters; on frames taken
//! with the camera moved and the light changed it leaves the error the corrections remove.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A copy of `src` (rig.toml and the camera folders' images; truth/ is read from `src`) with
/// `[processing.field] enabled = false` appended to its rig.toml when `off`.
fn copy(src: &Path, dst: &Path, off: bool) {
    std::fs::create_dir_all(dst).unwrap();
    let mut rig = std::fs::read_to_string(src.join("rig.toml")).unwrap();
    if off {
        rig.push_str("\n[processing.field]\nenabled = false\n");
    }
    std::fs::write(dst.join("rig.toml"), rig).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        let name = e.file_name();
        if !e.file_type().unwrap().is_dir() || name == "truth" {
            continue;
        }
        std::fs::create_dir_all(dst.join(&name)).unwrap();
        for f in std::fs::read_dir(e.path()).unwrap() {
            let f = f.unwrap();
            std::fs::copy(f.path(), dst.join(&name).join(f.file_name())).unwrap();
        }
    }
}

fn run(ds: &Path, out: &Path) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_gsis"))
        .arg("run")
        .arg(ds)
        .arg("--out")
        .arg(out)
        .arg("--no-pictures")
        .arg("-q")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap()
}

/// Mean slice diameter, first beam's path length and column density of frame 0.
fn figures(s: &serde_json::Value) -> [f64; 3] {
    let f = &s["frames"][0];
    let slices = f["slices"].as_array().unwrap();
    let dia = slices.iter().map(|x| x["diameter_mm"].as_f64().unwrap()).sum::<f64>() / slices.len() as f64;
    let b = &f["beams"][0];
    [dia, b["path_length_mm"].as_f64().unwrap(), b["column_density_kg_m2"].as_f64().unwrap()]
}

/// The truth the dataset's generator wrote: diameter, path length and column density.
fn truth(src: &Path) -> [f64; 3] {
    let t: serde_json::Value =
        serde_json::from_slice(&std::fs::read(src.join("truth/truth.json")).unwrap()).unwrap();
    let b = &t["beams"][0];
    [
        t["diameter_mm"].as_f64().unwrap(),
        b["path_length_mm"].as_f64().unwrap(),
        b["column_density_kg_m2"].as_f64().unwrap(),
    ]
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

#[test]
fn off_on_frames_that_match_their_references_gives_the_corrected_runs_figures() {
    let src = repo().join("data/lab-pipe-independent");
    let tmp = tempfile::tempdir().unwrap();
    let (on_ds, off_ds) = (tmp.path().join("on"), tmp.path().join("off"));
    copy(&src, &on_ds, false);
    copy(&src, &off_ds, true);
    let on = run(&on_ds, &tmp.path().join("on-out"));
    let off = run(&off_ds, &tmp.path().join("off-out"));
    assert_eq!(on["options"]["field_params"]["enabled"], true);
    assert_eq!(off["options"]["field_params"]["enabled"], false);
    let (t, a, b) = (truth(&src), figures(&on), figures(&off));
    for i in 0..3 {
        // Ideal frames: the corrections find nothing to correct (no gain, no motion, no mask).
        assert!(rel(b[i], a[i]) < 1e-6, "figure {i}: off {} on {}", b[i], a[i]);
        assert!(rel(b[i], t[i]) < 0.02, "figure {i}: off {} truth {}", b[i], t[i]);
    }
    // Nothing measured: the figures the corrections would report are null, every camera used.
    for c in off["frames"][0]["cameras"].as_array().unwrap() {
        assert!(c["gain"].is_null() && c["background_residual_px"].is_null(), "{c}");
        assert_eq!(c["masked_fraction"], 0.0, "{c}");
        assert_eq!(c["used"], true, "{c}");
    }
    assert!(off["warnings"].as_array().unwrap().is_empty(), "{}", off["warnings"]);
}

#[test]
fn off_on_frames_with_the_cameras_moved_leaves_the_error_that_the_corrections_remove() {
    // The shared example (truth/field.json): sub-pixel camera shifts and rolls, gain changes
    // and an occluder, applied by an independent generator.
    let src = repo().join("../shared/examples/lab-pipe-field");
    assert!(src.join("rig.toml").is_file(), "the shared example is missing at {}", src.display());
    let tmp = tempfile::tempdir().unwrap();
    let (on_ds, off_ds) = (tmp.path().join("on"), tmp.path().join("off"));
    copy(&src, &on_ds, false);
    copy(&src, &off_ds, true);
    let t = truth(&src);
    let on = figures(&run(&on_ds, &tmp.path().join("on-out")));
    let off = figures(&run(&off_ds, &tmp.path().join("off-out")));
    // Corrected: the bounds of issue 23 for perturbed frames (diameter 1.5 %, path 2 %).
    assert!(rel(on[0], t[0]) < 0.015 && rel(on[1], t[1]) < 0.02, "on {on:?} truth {t:?}");
    // As read: the cameras' shifts of tenths of a pixel and the gain changes are read as the
    // plume's displacement and integrated into ρ* across every row: the figures are nowhere
    // near the truth (on this example, the column density several times it).
    let worst = (0..3).map(|i| rel(off[i], t[i])).fold(0.0, f64::max);
    assert!(worst > 0.5, "off {off:?} truth {t:?}");
}
