//! Field conditions at the limits of issue 23, simulated and run end to end against the scene's
//! truth (truth/truth.json) and the conditions applied (truth/field.json): a body over a quarter
//! of the view, optics blur, a moved camera with a body, and knocks by a shift or a roll alone.
//! The scene is `data/scenes/pipe-offcentre.toml` (an off-centre CO₂ pipe, six cameras).

use std::path::{Path, PathBuf};
use std::process::Command;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

fn scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenes/pipe-offcentre.toml")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Simulates the scene with `flags`, runs it, returns (summary, truth, field.json).
fn simulate_and_run(
    dir: &Path,
    name: &str,
    flags: &[&str],
) -> (serde_json::Value, serde_json::Value, serde_json::Value) {
    let ds = dir.join(name);
    let o = gsis().arg("simulate").arg(scene()).arg("--out").arg(&ds).args(flags).output().unwrap();
    assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
    let out = dir.join(format!("{name}-out"));
    let o = gsis().arg("run").arg(&ds).arg("--out").arg(&out).arg("--no-pictures").output().unwrap();
    assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
    let field = ds.join("truth/field.json");
    let field = if field.exists() { json(&field) } else { serde_json::Value::Null };
    (json(&out.join("summary.json")), json(&ds.join("truth/truth.json")), field)
}

/// (peak, mean diameter, worst beam path) relative errors against truth.
fn errors(s: &serde_json::Value, t: &serde_json::Value) -> (f64, f64, f64) {
    let f = &s["frames"][0];
    let peak = f["peak_delta_density_kg_m3"].as_f64().unwrap_or(f64::NAN);
    let slices = f["slices"].as_array().unwrap();
    let dia =
        slices.iter().map(|x| x["diameter_mm"].as_f64().unwrap()).sum::<f64>() / slices.len().max(1) as f64;
    let mut worst = 0.0f64;
    for b in f["beams"].as_array().unwrap() {
        let tb = t["beams"].as_array().unwrap().iter().find(|x| x["name"] == b["name"]).unwrap();
        let e = (b["path_length_mm"].as_f64().unwrap() / tb["path_length_mm"].as_f64().unwrap() - 1.0).abs();
        worst = worst.max(if e.is_finite() { e } else { 1.0 });
    }
    (
        peak / t["peak_delta_density_kg_m3"].as_f64().unwrap() - 1.0,
        dia / t["diameter_mm"].as_f64().unwrap() - 1.0,
        worst,
    )
}

fn codes(s: &serde_json::Value) -> Vec<(String, String)> {
    s["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| (w["code"].as_str().unwrap().to_string(), w["camera"].as_str().unwrap_or("").to_string()))
        .collect()
}

/// Figures within the bounds of truth (path 2 %, diameter 1.5 %), the peak within 3 % of
/// the ideal frames' own (`clean_peak`: the peak of a few-view reconstruction of a sharp-edged
/// pipe is off truth by itself, +6.3 % on this scene, which field conditions must not worsen),
/// nothing refused, and every used camera's motion, roll and gain within 0.05 px / 0.01° / 1 %
/// of field.json.
fn assert_corrected(
    name: &str,
    s: &serde_json::Value,
    t: &serde_json::Value,
    field: &serde_json::Value,
    clean_peak: f64,
) {
    assert!(codes(s).is_empty(), "{name}: warnings {:?}", codes(s));
    let (peak, dia, path) = errors(s, t);
    assert!(
        path <= 0.02 && dia.abs() <= 0.015 && (peak - clean_peak).abs() <= 0.03,
        "{name}: peak {peak:+.4} (ideal frames {clean_peak:+.4}) dia {dia:+.4} path {path:.4}"
    );
    for c in s["frames"][0]["cameras"].as_array().unwrap() {
        let cam = c["camera"].as_str().unwrap();
        let a = &field["applied"][cam];
        let want_m = a["motion_px"]
            .as_array()
            .map(|m| [m[0].as_f64().unwrap(), m[1].as_f64().unwrap()])
            .unwrap_or([0.0; 2]);
        for i in 0..2 {
            let got = c["motion_px"][i].as_f64().unwrap();
            assert!((got - want_m[i]).abs() < 0.05, "{name} {cam} motion_px[{i}] {got} for {}", want_m[i]);
        }
        let roll = c["roll_deg"].as_f64().unwrap();
        let want_r = a["roll_deg"].as_f64().unwrap_or(0.0);
        assert!((roll - want_r).abs() < 0.01, "{name} {cam} roll {roll} for {want_r}");
        let gain = c["gain"].as_f64().unwrap();
        let want_g = a["gain"].as_f64().unwrap_or(1.0);
        assert!((gain / want_g - 1.0).abs() < 0.01, "{name} {cam} gain {gain} for {want_g}");
    }
}

/// A dark body over up to a quarter of every view and optics blur up to σ 0.7 px: corrected.
/// Shifts and rolls at their limits under such a body are left out: the masked part of a moved
/// view still carries a few per cent into the paths (bench/field/mustshow.sh, family `all`).
#[test]
fn ideal_and_a_body_and_blur_at_the_limits_are_corrected() {
    let dir = tempfile::tempdir().unwrap();
    let (s, t, _) = simulate_and_run(dir.path(), "ideal", &[]);
    assert!(codes(&s).is_empty(), "ideal frames: warnings {:?}", codes(&s));
    let clean_peak = errors(&s, &t).0;
    let (s, t, f) = simulate_and_run(dir.path(), "body", &["--occluder-frac", "0.25", "--field-seed", "10"]);
    assert_corrected("body", &s, &t, &f, clean_peak);
    let (s, t, f) = simulate_and_run(dir.path(), "blur", &["--blur-px", "0.7", "--field-seed", "10"]);
    assert_corrected("blur", &s, &t, &f, clean_peak);
    // The blur reported is the blur applied (σ, px), where it is above the dead band.
    for c in s["frames"][0]["cameras"].as_array().unwrap() {
        let cam = c["camera"].as_str().unwrap();
        let applied = f["applied"][cam]["blur_sigma_px"].as_f64().unwrap_or(0.0);
        let got = c["blur_px"].as_f64().unwrap();
        if applied >= 0.3 {
            assert!((got - applied).abs() < 0.06, "{cam}: blur_px {got} for {applied}");
        }
    }
}

/// Knocks at the thresholds, a shift alone (10 px) and a roll alone (1°), are named
/// `camera_moved` with `camera_excluded`, and the frame is reconstructed from the other five.
#[test]
fn knocks_by_a_shift_or_a_roll_alone_are_named() {
    let dir = tempfile::tempdir().unwrap();
    for (name, table) in [("shift10", "motion_px = [10.0, 0.0]"), ("roll1", "roll_deg = 1.0")] {
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, format!("[field.cam3]\n{table}\n")).unwrap();
        let (s, t, _) = simulate_and_run(dir.path(), name, &["--field", file.to_str().unwrap()]);
        let c = codes(&s);
        assert!(c.contains(&("camera_moved".into(), "cam3".into())), "{name}: {c:?}");
        assert!(c.contains(&("camera_excluded".into(), "cam3".into())), "{name}: {c:?}");
        assert!(c.iter().all(|(_, cam)| cam == "cam3"), "{name}: {c:?}");
        let (_, dia, path) = errors(&s, &t);
        assert!(path <= 0.03 && dia.abs() <= 0.02, "{name}: five views: dia {dia:+.4} path {path:.4}");
    }
}
