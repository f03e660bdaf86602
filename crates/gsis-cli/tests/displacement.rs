//! `gsis run DATASET --displacement DIR` against `gsis run DATASET` on a simulated dataset with
//! an injected misalignment (so the alignment path is taken), from the fields that `gsis flow`
//! and the image run itself wrote; and the errors of missing or mis-shaped fields.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ndarray::{Array2, Array3};

fn gsis(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_gsis"));
    for a in args {
        c.arg(a);
    }
    c.output().unwrap()
}

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "gsis failed: {}", String::from_utf8_lossy(&o.stderr));
    o
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn cameras(ds: &Path) -> Vec<String> {
    let rig: toml::Table = toml::from_str(&std::fs::read_to_string(ds.join("rig.toml")).unwrap()).unwrap();
    rig["camera"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap().to_string()).collect()
}

/// How far a figure of the per-frame run may be from the image run's, `(relative, absolute)`
/// by key (see the test): a beam's integrals move as ρ* does; a peak is one voxel; a slice's
/// area counts the voxels over half its peak, in whole voxels of 0.25 mm² (lab-pipe's 0.5 mm
/// grid), and its diameter and centre follow from them.
fn tolerance(key: &str) -> (f64, f64) {
    match key {
        "area_mm2" => (0.0, 8.0 * 0.25),
        "diameter_mm" => (0.0, 0.1),
        "centre_mm" => (0.0, 0.05),
        "peak_delta_density_kg_m3" | "peak_density_kg_m3" => (1e-3, 0.0),
        _ => (1e-4, 0.0),
    }
}

/// Every number of `a` and `b` (the frames' figures) within [`tolerance`] of its key; the
/// structure and every non-number equal. `worst` collects the largest relative difference per key.
fn close(
    a: &serde_json::Value,
    b: &serde_json::Value,
    key: &str,
    at: &str,
    worst: &mut std::collections::BTreeMap<String, f64>,
) {
    use serde_json::Value::*;
    match (a, b) {
        (Number(x), Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            let d = (x - y).abs();
            let r = if d == 0.0 { 0.0 } else { d / x.abs().max(y.abs()) };
            let (rel, abs) = tolerance(key);
            let w = worst.entry(key.to_string()).or_insert(0.0);
            *w = w.max(if abs > 0.0 { d } else { r });
            assert!(d <= abs || r <= rel, "{at}: {x} vs {y} ({r:.2e} relative, {d:.2e} absolute)");
        }
        (Array(x), Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}: lengths");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                close(p, q, key, &format!("{at}[{i}]"), worst);
            }
        }
        (Object(x), Object(y)) => {
            assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>(), "{at}: keys");
            for (k, p) in x {
                close(p, &y[k], k, &format!("{at}.{k}"), worst);
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// The figures of each frame (slices, beams, peaks), without the per-camera field figures
/// (section 8), which the displacement run cannot measure.
fn figures(summary: &serde_json::Value) -> Vec<serde_json::Value> {
    summary["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let mut f = f.clone();
            f.as_object_mut().unwrap().remove("cameras");
            f
        })
        .collect()
}

fn simulated(tmp: &Path) -> PathBuf {
    let ds = tmp.join("ds");
    ok(gsis(&[&"simulate", &"lab-pipe", &"--out", &ds, &"--seed", &"11"]));
    ds
}

#[test]
fn fields_of_gsis_flow_and_of_a_run_give_the_image_runs_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = simulated(tmp.path());
    let cams = cameras(&ds);
    // The image run without the pixel-scale refinement: the displacement run cannot refine
    // (it has no images), so this is the run it must reproduce.
    let img_out = tmp.path().join("img");
    ok(gsis(&[&"run", &ds, &"--out", &img_out, &"--refine", &"none", &"--no-pictures", &"-q"]));
    let img = json(&img_out.join("summary.json"));

    // Per camera: `gsis flow` of each raw pair, the same estimator on the same images as the
    // run, turned and aligned by the run as it does the images' w. The simulation has no
    // field conditions, so the run's field corrections change nothing (a fitted motion under
    // 0.005 px is not removed, a gain within 0.3 % not normalised; measured 1e-4 px, 4e-5): the same floats go through the
    // same inversion, alignment, Poisson solve and tomography, and the figures are equal.
    let flow_dir = tmp.path().join("flow");
    for c in &cams {
        std::fs::create_dir_all(flow_dir.join(c)).unwrap();
        ok(gsis(&[
            &"flow",
            &ds.join(c).join("reference.png"),
            &ds.join(c).join("frame_0001.png"),
            &"--out",
            &flow_dir.join(c).join("frame_0001.npy"),
        ]));
    }
    let out = tmp.path().join("from-flow");
    ok(gsis(&[&"run", &ds, &"--displacement", &flow_dir, &"--out", &out, &"--no-pictures", &"-q"]));
    let from_flow = json(&out.join("summary.json"));
    assert_eq!(figures(&from_flow), figures(&img));
    for c in &cams {
        let a = std::fs::read(img_out.join("frame_0001").join(c).join("line_integral.npy")).unwrap();
        let b = std::fs::read(out.join("frame_0001").join(c).join("line_integral.npy")).unwrap();
        assert!(a == b, "{c}: line_integral.npy differs");
    }
    let codes: Vec<&str> =
        from_flow["warnings"].as_array().unwrap().iter().map(|w| w["code"].as_str().unwrap()).collect();
    assert!(codes.contains(&"displacement_input"), "{codes:?}");
    assert!(from_flow["frames"][0]["cameras"][0]["gain"].is_null(), "gain is not measured here");

    // Per frame: the image run's own OUT (w already aligned). The image run inverted w in the
    // camera's pixels and then resampled both by the alignment; here the aligned w is
    // inverted. The two orders agree analytically (a similarity carries w_ray(p) = w(p − w_ray(p))
    // into itself) and differ by the bilinear interpolation of w at the pipe's shear layer,
    // where w changes by tenths of a pixel per pixel. Measured on seeds 7 and 11: beams' figures
    // 3.1e-5 relative at most, peaks 4.2e-4, slice areas 4 voxels, diameters 0.031 mm, centres
    // 0.014 mm; [`tolerance`] allows about twice that, well inside each figure's own error
    // (the refinement that this run cannot do moves the path lengths by 5 %).
    let out2 = tmp.path().join("from-run");
    ok(gsis(&[&"run", &ds, &"--displacement", &img_out, &"--out", &out2, &"--no-pictures", &"-q"]));
    let from_run = json(&out2.join("summary.json"));
    let mut worst = std::collections::BTreeMap::new();
    for (a, b) in figures(&from_run).iter().zip(&figures(&img)) {
        close(a, b, "", "frame", &mut worst);
    }
    eprintln!(
        "per-frame layout: largest difference per figure (relative, or absolute where in mm): {worst:?}"
    );
    // Its OUT, replaced, must not be the DIR being read.
    let o = gsis(&[&"run", &ds, &"--displacement", &img_out, &"--out", &img_out, &"-q"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds the --displacement folder"));
    assert!(img_out.join("summary.json").is_file());
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let q = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

fn used(summary: &serde_json::Value) -> Vec<bool> {
    summary["frames"][0]["cameras"].as_array().unwrap().iter().map(|c| c["used"].as_bool().unwrap()).collect()
}

#[test]
fn a_camera_the_run_left_out_is_left_out_again() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = simulated(tmp.path());
    let cams = cameras(&ds);
    // cam2's frame replaced by cam3's (cabled to the wrong port): the image run names it
    // `frames_swapped` and reconstructs the frame from the other five.
    let swapped = tmp.path().join("swapped");
    copy_tree(&ds, &swapped);
    std::fs::copy(ds.join(&cams[3]).join("frame_0001.png"), swapped.join(&cams[2]).join("frame_0001.png"))
        .unwrap();
    let img_out = tmp.path().join("img");
    ok(gsis(&[&"run", &swapped, &"--out", &img_out, &"--refine", &"none", &"--no-pictures", &"-q"]));
    let img = json(&img_out.join("summary.json"));
    assert_eq!(used(&img), vec![true, true, false, true, true, true]);
    let out = tmp.path().join("from-run");
    ok(gsis(&[&"run", &swapped, &"--displacement", &img_out, &"--out", &out, &"--no-pictures", &"-q"]));
    let again = json(&out.join("summary.json"));
    assert_eq!(used(&again), used(&img));
    let excluded: Vec<&str> = again["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w["code"] == "camera_excluded")
        .map(|w| w["camera"].as_str().unwrap())
        .collect();
    assert_eq!(excluded, vec![cams[2].as_str()]);
    let mut worst = std::collections::BTreeMap::new();
    for (a, b) in figures(&again).iter().zip(&figures(&img)) {
        close(a, b, "", "frame", &mut worst);
    }
    eprintln!("five cameras: largest difference per figure: {worst:?}");
}

/// Asserts a failed run whose message names `needles`, with no OUT left behind.
fn fails(ds: &Path, dir: &Path, out: &Path, needles: &[&str]) {
    let o = gsis(&[&"run", &ds, &"--displacement", &dir, &"--out", &out, &"-q"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "run succeeded");
    for n in needles {
        assert!(e.contains(n), "message lacks `{n}`: {e}");
    }
    assert!(!out.exists(), "OUT left behind");
}

#[test]
fn missing_and_misshaped_fields_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    // The independent example: its rig and references; fields written here.
    let ds = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent");
    let cams = cameras(&ds);
    let (h, w) = {
        let img = image::open(ds.join("cam0/reference.png")).unwrap();
        (img.height() as usize, img.width() as usize)
    };
    let dir = tmp.path().join("w");
    let out = tmp.path().join("out");
    let field = Array3::<f32>::zeros((h, w, 2));
    for c in &cams {
        gsis::io::npy::write_npy(&dir.join(c).join("frame_0001.npy"), &field).unwrap();
    }
    // A camera's field of one frame missing.
    let gone = dir.join(&cams[3]).join("frame_0001.npy");
    std::fs::remove_file(&gone).unwrap();
    fails(&ds, &dir, &out, &[&format!("{}", dir.join(&cams[3]).display()), "frame_0001", "missing"]);
    // Mis-shaped: (H, W) instead of (H, W, 2), and transposed.
    gsis::io::npy::write_npy(&gone, &Array2::<f32>::zeros((h, w))).unwrap();
    fails(&ds, &dir, &out, &[&gone.display().to_string(), &format!("shape [{h}, {w}]"), "expected"]);
    gsis::io::npy::write_npy(&gone, &Array3::<f32>::zeros((w, h, 2))).unwrap();
    fails(&ds, &dir, &out, &[&gone.display().to_string(), &format!("shape [{w}, {h}, 2]")]);
    // Mostly NaN.
    gsis::io::npy::write_npy(&gone, &Array3::<f32>::from_elem((h, w, 2), f32::NAN)).unwrap();
    fails(&ds, &dir, &out, &[&gone.display().to_string(), "not finite"]);
    // Not a field at all.
    std::fs::write(&gone, b"not an npy").unwrap();
    fails(&ds, &dir, &out, &[&gone.display().to_string()]);
    // A camera's folder missing.
    std::fs::remove_dir_all(dir.join(&cams[5])).unwrap();
    fails(&ds, &dir, &out, &[&dir.join(&cams[5]).display().to_string(), "missing folder"]);
    // Neither layout.
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    fails(&ds, &empty, &out, &[&empty.display().to_string(), "holds no displacement fields"]);
    fails(&ds, &tmp.path().join("none"), &out, &["none", "not a folder"]);
    // The per-frame layout with a camera's file missing.
    let runlike = tmp.path().join("runlike");
    for c in &cams[..5] {
        gsis::io::npy::write_npy(&runlike.join("frame_0001").join(c).join("displacement.npy"), &field)
            .unwrap();
    }
    let want = runlike.join("frame_0001").join(&cams[5]).join("displacement.npy");
    fails(&ds, &runlike, &out, &[&want.display().to_string(), "missing"]);
}
