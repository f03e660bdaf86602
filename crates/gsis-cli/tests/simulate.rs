//! End-to-end tests of `gsis simulate` and `gsis demo`'s argument handling: a complete dataset
//! from a small scene file, read back through the library's own readers, and the failures
//! that must name their cause and leave nothing behind.

use std::path::Path;
use std::process::Command;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

/// A small two-camera scene (160×120 px, coarse object pixel) so the test runs in a second.
const SMALL: &str = r#"
[scene]
name = "small"
width_px = 160
height_px = 120
frames = 2
misalignment = "default"
marker_diameter_mm = 15.0

[background]
noise_rms_counts = 50.0

[ambient]
temperature_c = 22.0
pressure_pa = 96800.0
relative_humidity = 0.56

[plume]
gas = "co2"

[reconstruction]
diameter_mm = 60.0
voxel_mm = 1.0
z_range_mm = [-10.0, 10.0]
dz_mm = 5.0

[alignment]
markers = 5
marker_spacing_mm = 30.0

[[camera]]
name = "left"
angle_deg = 45.0
focal_length_mm = 16.0
pixel_pitch_um = 39.28
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0

[[camera]]
name = "right"
angle_deg = 135.0
focal_length_mm = 16.0
pixel_pitch_um = 39.28
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0

[[beam]]
name = "across"
origin_mm = [-500.0, 0.0, 0.0]
direction = [1.0, 0.0, 0.0]

[[phantom]]
kind = "jet"
profile = "tophat"
co2_fraction = 1.0
radius_mm = 11.0
edge_mm = 1.0
"#;

fn no_partial_left(parent: &Path) {
    for e in std::fs::read_dir(parent).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains("partial"), "left behind: {name}");
    }
}

#[test]
fn small_scene_gives_a_complete_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("small.toml");
    std::fs::write(&scene, SMALL).unwrap();
    let out = dir.path().join("ds");
    let o = gsis().args(["simulate"]).arg(&scene).arg("--out").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Layout of docs/dataset.md section 3, with truth/ like the independent example.
    let rig = gsis::io::rig::load_rig(&out.join("rig.toml")).unwrap();
    assert!(rig.warnings.is_empty(), "{:?}", rig.warnings);
    assert_eq!(rig.rig.cameras.len(), 2);
    let ds = gsis::io::dataset::open_dataset(&out).unwrap();
    assert_eq!(ds.frames.len(), 2, "{:?}", ds.frames);
    for cam in ["left", "right"] {
        for f in ["reference.png", "frame_0001.png", "frame_0002.png"] {
            let img = gsis::io::image::read_luminance(&out.join(cam).join(f)).unwrap();
            assert_eq!(img.dim(), (120, 160));
        }
        let cal = gsis::io::image::read_rgb(&out.join("calibration").join(format!("{cam}.png"))).unwrap();
        // Green markers on the grey texture.
        let green = (0..120)
            .flat_map(|v| (0..160).map(move |u| (v, u)))
            .filter(|&(v, u)| cal[[1, v, u]] > 0.6 && cal[[0, v, u]] < 0.25)
            .count();
        assert!(green > 5 * 20, "{cam}: {green} green pixels");
        for (f, shape) in [
            ("line_integral.npy", vec![120, 160]),
            ("displacement.npy", vec![120, 160, 2]),
            ("displacement_ray.npy", vec![120, 160, 2]),
        ] {
            let a = gsis::io::npy::read_npy(&out.join("truth/frame_0002").join(cam).join(f)).unwrap();
            assert_eq!(a.shape(), &shape[..], "{f}");
        }
    }
    let grid = gsis::io::npy::read_npy(&out.join("truth/frame_0001/delta_density.npy")).unwrap();
    assert_eq!(grid.shape(), &[5, 60, 60]);
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth/truth.json")).unwrap()).unwrap();
    for key in
        ["peak_delta_density_kg_m3", "peak_density_kg_m3", "diameter_mm", "centre_mm", "slices", "beams"]
    {
        assert!(!t[key].is_null(), "truth.json lacks {key}");
    }
    // 100 % CO₂ at the paper's lab: 1.736 kg/m³ (Table 1); the pipe's half-max diameter 22 mm.
    assert!((t["peak_density_kg_m3"].as_f64().unwrap() - 1.736).abs() < 2e-3);
    assert!((t["diameter_mm"].as_f64().unwrap() - 22.0).abs() < 0.01);
    let b = &t["beams"][0];
    assert!((b["path_length_mm"].as_f64().unwrap() - 22.0).abs() < 0.01);
    assert_eq!(t["cameras"][1]["alignment"]["rotation_deg"].as_f64().unwrap(), -0.52);
    // The scene written beside the truth simulates the same dataset again.
    let again = dir.path().join("again");
    let o = gsis()
        .args(["simulate"])
        .arg(out.join("truth/scene.toml"))
        .arg("--out")
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["left/frame_0001.png", "right/reference.png", "calibration/left.png"] {
        assert_eq!(std::fs::read(out.join(f)).unwrap(), std::fs::read(again.join(f)).unwrap(), "{f}");
    }
}

#[test]
fn failures_name_their_cause_and_leave_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let o = gsis().args(args).current_dir(dir.path()).output().unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: not one line: {err}");
        err
    };
    let e = run(&["simulate", "lab-pipes", "--out", "x"]);
    assert!(e.contains("lab-pipes") && e.contains("lab-pipe,"), "{e}");
    let e = run(&["simulate", "lab-pipe", "--out", "x", "--bits", "12"]);
    assert!(e.contains("--bits"), "{e}");
    let e = run(&["simulate", "lab-pipe", "--out", "x", "--noise", "3"]);
    assert!(e.contains("--noise"), "{e}");
    // An --out below a plain file cannot be created.
    std::fs::write(dir.path().join("file"), b"x").unwrap();
    let e = run(&["simulate", "lab-pipe", "--out", "file/ds"]);
    assert!(e.contains("file"), "{e}");
    // A non-empty folder is not overwritten without --force.
    std::fs::create_dir(dir.path().join("full")).unwrap();
    std::fs::write(dir.path().join("full/keep.txt"), b"x").unwrap();
    let e = run(&["simulate", "lab-pipe", "--out", "full"]);
    assert!(e.contains("full") && e.contains("not empty"), "{e}");
    assert!(dir.path().join("full/keep.txt").exists());
    // A scene file with a bad key names the file and the key.
    let bad = SMALL.replace("radius_mm = 11.0", "radius_mm = -11.0");
    std::fs::write(dir.path().join("bad.toml"), bad).unwrap();
    let e = run(&["simulate", "bad.toml", "--out", "y"]);
    assert!(e.contains("bad.toml") && e.contains("phantom[0].radius_mm"), "{e}");
    assert!(!dir.path().join("x").exists() && !dir.path().join("y").exists());
    no_partial_left(dir.path());
}

#[test]
fn help_lists_every_flag() {
    let o = gsis().args(["simulate", "--help"]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    for flag in
        ["--out", "--seed", "--frames", "--noise", "--bits", "--no-misalignment", "--force", "road-car"]
    {
        assert!(text.contains(flag), "--help lacks {flag}");
    }
}
