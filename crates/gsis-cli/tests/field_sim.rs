//! `gsis simulate` with field conditions (docs/dataset.md section 8): a scene's `[field]` table,
//! `--field FILE`, the quick random flags, knocks and swaps, each written to
//! `truth/field.json` with the values applied, references untouched.

use std::path::Path;
use std::process::Command;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

#[path = "common/small_scene.rs"]
mod small_scene;
use small_scene::SMALL;

const FIELD: &str = r#"
[field.all]
gain = 0.9

[field.left]
motion_px = [0.5, -0.25]
roll_deg = 0.12
gain = 0.85
occluded = [0.8, 0.4]
"#;

fn simulate(dir: &Path, name: &str, scene: &str, extra: &[&str]) -> std::path::PathBuf {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, scene).unwrap();
    let out = dir.join(name);
    let o = gsis().arg("simulate").arg(&file).arg("--out").arg(&out).args(extra).output().unwrap();
    assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn png(ds: &Path, f: &str) -> Vec<u8> {
    std::fs::read(ds.join(f)).unwrap()
}

#[test]
fn a_scene_field_table_is_applied_and_written_to_field_json() {
    let dir = tempfile::tempdir().unwrap();
    let plain = simulate(dir.path(), "plain", SMALL, &[]);
    assert!(!plain.join("truth/field.json").exists(), "no [field], no field.json");
    let field = simulate(dir.path(), "field", &format!("{SMALL}{FIELD}"), &[]);
    let f = json(&field.join("truth/field.json"));
    assert!(f["conventions"].as_str().unwrap().starts_with("docs/dataset.md section 8"));
    let left = &f["applied"]["left"];
    assert_eq!(left["motion_px"], serde_json::json!([0.5, -0.25]));
    assert_eq!(left["roll_deg"], 0.12);
    assert_eq!(left["gain"], 0.85);
    assert_eq!(left["occluded"], serde_json::json!([0.8, 0.4]));
    let right = &f["applied"]["right"];
    assert_eq!((right["gain"].as_f64(), right["roll_deg"].as_f64()), (Some(0.9), Some(0.0)));
    assert!(right.get("occluded").is_none());
    // References stay ideal; frames change.
    for cam in ["left", "right"] {
        assert_eq!(
            png(&plain, &format!("{cam}/reference.png")),
            png(&field, &format!("{cam}/reference.png"))
        );
        assert_ne!(
            png(&plain, &format!("{cam}/frame_0001.png")),
            png(&field, &format!("{cam}/frame_0001.png"))
        );
    }
    // The right camera has only a gain: its frame is the plain one × 0.9 (to the count).
    let a = gsis::io::image::read_luminance(&plain.join("right/frame_0001.png")).unwrap();
    let b = gsis::io::image::read_luminance(&field.join("right/frame_0001.png")).unwrap();
    // (Saturated pixels of the plain frame hold less than the light that reached them.)
    let worst = a
        .iter()
        .zip(&b)
        .filter(|(x, _)| **x < 65535.0)
        .map(|(x, y)| (0.9 * x - y).abs())
        .fold(0.0f32, f32::max);
    // Both rounded to the count: |0.9·round(x) − round(0.9·x)| ≤ 0.9·½ + ½.
    assert!(worst <= 0.95 + 1e-3, "{worst} counts");
    // The occluded corner of the left frame is dark and flat.
    let l = gsis::io::image::read_luminance(&field.join("left/frame_0001.png")).unwrap();
    for v in 96..120 {
        for u in 0..64 {
            assert_eq!(l[[v, u]], (0.85f64 * 0.03 * 65535.0).round() as f32, "({u}, {v})");
        }
    }
    assert_ne!(l[[95, 10]], l[[96, 10]]);
    // truth/scene.toml carries the table: simulating it again gives the same frames.
    let again = dir.path().join("again");
    let o =
        gsis().arg("simulate").arg(field.join("truth/scene.toml")).arg("--out").arg(&again).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(png(&field, "left/frame_0001.png"), png(&again, "left/frame_0001.png"));
    assert_eq!(json(&again.join("truth/field.json")), f);
}

#[test]
fn a_neutral_field_leaves_every_file_of_the_dataset_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let plain = simulate(dir.path(), "plain", SMALL, &[]);
    let neutral =
        simulate(dir.path(), "neutral", &format!("{SMALL}\n[field.all]\ngain = 1.0\nroll_deg = 0.0\n"), &[]);
    for f in ["left/reference.png", "left/frame_0001.png", "right/frame_0001.png"] {
        assert_eq!(png(&plain, f), png(&neutral, f), "{f}");
    }
    let f = json(&neutral.join("truth/field.json"));
    assert_eq!(f["applied"]["left"]["gain"], 1.0);
}

#[test]
fn field_file_flags_knock_and_swap() {
    let dir = tempfile::tempdir().unwrap();
    let plain = simulate(dir.path(), "plain", SMALL, &[]);
    std::fs::write(dir.path().join("f.toml"), FIELD).unwrap();
    let file = simulate(dir.path(), "file", SMALL, &["--field", dir.path().join("f.toml").to_str().unwrap()]);
    assert_eq!(json(&file.join("truth/field.json"))["applied"]["left"]["gain"], 0.85);

    // Swapped frames: each camera's frame file is the other's plain frame.
    let swapped = simulate(dir.path(), "swapped", SMALL, &["--swap", "left,right"]);
    assert_eq!(png(&swapped, "left/frame_0001.png"), png(&plain, "right/frame_0001.png"));
    assert_eq!(png(&swapped, "right/frame_0001.png"), png(&plain, "left/frame_0001.png"));
    assert_eq!(png(&swapped, "left/reference.png"), png(&plain, "left/reference.png"));
    let f = json(&swapped.join("truth/field.json"));
    assert_eq!(
        (f["applied"]["left"]["swapped_with"].as_str(), f["applied"]["right"]["swapped_with"].as_str()),
        (Some("right"), Some("left"))
    );

    // A knock: 25 px and 2 degrees, named in field.json.
    let knocked = simulate(dir.path(), "knocked", SMALL, &["--knock", "right"]);
    let r = &json(&knocked.join("truth/field.json"))["applied"]["right"];
    assert_eq!((r["knocked"].as_bool(), r["roll_deg"].as_f64()), (Some(true), Some(2.0)));
    let m: Vec<f64> = r["motion_px"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!((m[0].hypot(m[1]) - 25.0).abs() < 1e-9);

    // Quick flags: per-camera values within the bounds, the same for the same seed.
    let flags = [
        "--shift-px",
        "1.5",
        "--roll-deg",
        "0.25",
        "--gain-range",
        "0.7,1.3",
        "--illumination-ramp",
        "0.15",
        "--blur-px",
        "0.7",
        "--frame-noise",
        "0.01",
        "--occluder-frac",
        "0.25",
        "--field-seed",
        "4",
    ];
    let a = simulate(dir.path(), "flags-a", SMALL, &flags);
    let b = simulate(dir.path(), "flags-b", SMALL, &flags);
    let fa = json(&a.join("truth/field.json"));
    assert_eq!(fa, json(&b.join("truth/field.json")));
    assert_eq!(png(&a, "left/frame_0001.png"), png(&b, "left/frame_0001.png"));
    for cam in ["left", "right"] {
        let c = &fa["applied"][cam];
        let m: Vec<f64> = c["motion_px"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!(m[0].hypot(m[1]) <= 1.5 + 1e-6 && c["roll_deg"].as_f64().unwrap().abs() <= 0.25);
        let g = c["gain"].as_f64().unwrap();
        assert!((0.7..=1.3).contains(&g));
        assert!(c["blur_sigma_px"].as_f64().unwrap() <= 0.7 && c["noise_sigma"] == 0.01);
        let o: Vec<f64> = c["occluded"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!((1.0 - o[0]) * o[1] <= 0.25 + 1e-5);
        assert!(c["illumination"]["to"].as_f64().unwrap() <= 1.15 + 1e-9);
    }
}

#[test]
fn bad_field_options_name_their_cause() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.toml"), SMALL).unwrap();
    let run = |args: &[&str]| {
        let o = gsis()
            .arg("simulate")
            .arg("s.toml")
            .args(["--out", "x"])
            .args(args)
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let e = run(&["--knock", "cam7"]);
    assert!(e.contains("--knock") && e.contains("cam7"), "{e}");
    let e = run(&["--gain-range", "1.3,0.7"]);
    assert!(e.contains("--gain-range"), "{e}");
    let e = run(&["--swap", "left,left"]);
    assert!(e.contains("swap_with"), "{e}");
    std::fs::write(dir.path().join("bad.toml"), "[field.left]\ngain = 0.0\n").unwrap();
    let e = run(&["--field", "bad.toml"]);
    assert!(e.contains("bad.toml") && e.contains("field.left.gain"), "{e}");
    std::fs::write(dir.path().join("bad2.toml"), format!("{SMALL}\n[field.middle]\ngain = 1.1\n")).unwrap();
    let o = gsis().args(["simulate", "bad2.toml", "--out", "y"]).current_dir(dir.path()).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("bad2.toml") && e.contains("field.middle"), "{e}");
    assert!(!dir.path().join("x").exists() && !dir.path().join("y").exists());
}
