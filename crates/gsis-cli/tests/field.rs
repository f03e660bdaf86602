//! Field conditions (issue 23, docs/dataset.md section 8) end to end: the shared `lab-pipe-field`
//! example against the motion, roll and gain its independent generator applied
//! (`truth/field.json`), and frames refused: a knocked camera, two cameras' frames swapped.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

/// `lab-pipe-independent`, in the repository.
fn independent() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}

/// The shared example beside the repository (`../shared/examples/lab-pipe-field`, as CI
/// places `shared/` next to the clone). Absent, the test fails and says where it looked.
fn field_example() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/examples/lab-pipe-field");
    assert!(
        p.join("rig.toml").is_file(),
        "the shared example lab-pipe-field is missing at {} (shared/ must lie beside the repository)",
        p.display()
    );
    p
}

fn run(ds: &Path, out: &Path) -> Output {
    gsis().arg("run").arg(ds).arg("--out").arg(out).arg("--no-pictures").output().unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Mean slice diameter, beam path length and column of frame 0.
fn figures(s: &serde_json::Value) -> (f64, f64, f64) {
    let f = &s["frames"][0];
    let slices = f["slices"].as_array().unwrap();
    let dia = slices.iter().map(|x| x["diameter_mm"].as_f64().unwrap()).sum::<f64>() / slices.len() as f64;
    let b = &f["beams"][0];
    (dia, b["path_length_mm"].as_f64().unwrap(), b["column_density_kg_m2"].as_f64().unwrap())
}

/// A writable copy of lab-pipe-independent's images and rig.
fn copy_independent(tmp: &Path) -> PathBuf {
    let ds = tmp.join("ds");
    std::fs::create_dir_all(&ds).unwrap();
    std::fs::copy(independent().join("rig.toml"), ds.join("rig.toml")).unwrap();
    for k in 0..6 {
        let cam = format!("cam{k}");
        std::fs::create_dir_all(ds.join(&cam)).unwrap();
        for f in ["reference.png", "frame_0001.png"] {
            std::fs::copy(independent().join(&cam).join(f), ds.join(&cam).join(f)).unwrap();
        }
    }
    ds
}

/// The motion, roll and gain that gsis reports for each camera of lab-pipe-field match the
/// values its generator applied (field.json), sign for sign, within 0.05 px / 0.01° / 1 %; the
/// occluded camera reports a mask; nothing is refused; the plume's figures are those of truth.
#[test]
fn lab_pipe_field_reports_the_applied_corrections() {
    let ex = field_example();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = run(&ex, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = json(&out.join("summary.json"));
    let applied = json(&ex.join("truth/field.json"))["applied"].clone();
    let cams = s["frames"][0]["cameras"].as_array().unwrap();
    assert_eq!(cams.len(), 6);
    for c in cams {
        let name = c["camera"].as_str().unwrap();
        let a = &applied[name];
        for i in 0..2 {
            let (got, want) = (c["motion_px"][i].as_f64().unwrap(), a["motion_px"][i].as_f64().unwrap());
            assert!((got - want).abs() < 0.05, "{name} motion_px[{i}]: {got} against {want}");
        }
        let (got, want) = (c["roll_deg"].as_f64().unwrap(), a["roll_deg"].as_f64().unwrap());
        assert!((got - want).abs() < 0.01, "{name} roll_deg: {got} against {want}");
        let (got, want) = (c["gain"].as_f64().unwrap(), a["gain"].as_f64().unwrap());
        assert!((got / want - 1.0).abs() < 0.01, "{name} gain: {got} against {want}");
        assert!(c["background_residual_px"].as_f64().unwrap() < 0.01, "{name}: {c}");
        let masked = c["masked_fraction"].as_f64().unwrap();
        if a.get("occluded").is_some() {
            // The body covers rows ≥ 0.8 H and columns < 0.4 W: 8 % of the image, plus the
            // mask's widening by a block's edge.
            let share = (1.0 - a["occluded"][0].as_f64().unwrap()) * a["occluded"][1].as_f64().unwrap();
            assert!(masked >= share && masked < share + 0.03, "{name}: masked {masked} for {share}");
        } else {
            assert_eq!(masked, 0.0, "{name}");
        }
        assert_eq!(c["used"], true, "{name}");
    }
    assert_eq!(s["warnings"].as_array().unwrap().len(), 0, "{}", s["warnings"]);
    // Against the plume's truth, with the bounds of issue 23 for perturbed frames.
    let truth = json(&ex.join("truth/truth.json"));
    let (dia, path, _) = figures(&s);
    let t_dia = truth["diameter_mm"].as_f64().unwrap();
    assert!((dia / t_dia - 1.0).abs() < 0.015, "diameter {dia} against {t_dia}");
    let t_path = truth["beams"][0]["path_length_mm"].as_f64().unwrap();
    assert!((path / t_path - 1.0).abs() < 0.02, "path {path} against {t_path}");
}

/// A camera knocked by 24 px (frame shifted, texture intact) is named `camera_moved`, left out
/// with `camera_excluded`, and the frame is reconstructed from the other five; two cameras'
/// frames swapped are each named `frames_swapped`. The untouched dataset raises nothing.
#[test]
fn knocked_and_swapped_cameras_are_named_and_left_out() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_independent(tmp.path());
    let clean_out = tmp.path().join("clean");
    let o = run(&ds, &clean_out);
    assert!(o.status.success(), "{}", stderr(&o));
    let clean = json(&clean_out.join("summary.json"));
    assert_eq!(clean["warnings"].as_array().unwrap().len(), 0, "{}", clean["warnings"]);
    let clean_fig = figures(&clean);

    // cam2 knocked: content at q is found at q + (24, 8) (edges replicated).
    let path = ds.join("cam2/frame_0001.png");
    let img = gsis::io::image::read_luminance(&path).unwrap();
    let (h, w) = img.dim();
    let moved = ndarray::Array2::from_shape_fn((h, w), |(v, u)| {
        img[[v.saturating_sub(8).min(h - 1), u.saturating_sub(24).min(w - 1)]]
    });
    gsis::io::image::write_png16(&path, &moved).unwrap();
    let out = tmp.path().join("knocked");
    let o = run(&ds, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = json(&out.join("summary.json"));
    let warnings = s["warnings"].as_array().unwrap();
    let has = |code: &str, cam: &str| warnings.iter().any(|w| w["code"] == code && w["camera"] == cam);
    assert!(has("camera_moved", "cam2") && has("camera_excluded", "cam2"), "{}", s["warnings"]);
    assert!(
        warnings.iter().all(|w| w["camera"] == "cam2" && w["frame"] == "frame_0001"),
        "{}",
        s["warnings"]
    );
    assert!(stderr(&o).contains("camera_moved") && stderr(&o).contains("cam2"), "{}", stderr(&o));
    let cams = s["frames"][0]["cameras"].as_array().unwrap();
    assert!(cams.iter().all(|c| (c["camera"] == "cam2") != (c["used"] == true)), "{cams:?}");
    // Five views of a round pipe: the figures stay close to the six views'.
    let (dia, p, _) = figures(&s);
    assert!(
        (dia / clean_fig.0 - 1.0).abs() < 0.02 && (p / clean_fig.1 - 1.0).abs() < 0.02,
        "{dia} {p} {clean_fig:?}"
    );

    // cam1 and cam4 swapped (cam2 restored).
    std::fs::copy(independent().join("cam2/frame_0001.png"), &path).unwrap();
    let (f1, f4) = (ds.join("cam1/frame_0001.png"), ds.join("cam4/frame_0001.png"));
    let t = tmp.path().join("swap.png");
    std::fs::rename(&f1, &t).unwrap();
    std::fs::rename(&f4, &f1).unwrap();
    std::fs::rename(&t, &f4).unwrap();
    let out = tmp.path().join("swapped");
    let o = run(&ds, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = json(&out.join("summary.json"));
    let warnings = s["warnings"].as_array().unwrap();
    let has = |code: &str, cam: &str| warnings.iter().any(|w| w["code"] == code && w["camera"] == cam);
    for cam in ["cam1", "cam4"] {
        assert!(has("frames_swapped", cam) && has("camera_excluded", cam), "{cam}: {}", s["warnings"]);
    }
    assert!(!s["frames"][0]["slices"].as_array().unwrap().is_empty());
}
