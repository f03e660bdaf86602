//! `gsis run` against truths it did not produce: the independent lab-pipe dataset (another
//! implementation of the contract) and the simulator's road-car scene, at the scale CI
//! allows. The full-size figures of every scene are in BENCHMARKS.md.

use std::path::{Path, PathBuf};
use std::process::Command;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn f64_at(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("`{key}` missing in {v}"))
}

fn run_ok(ds: &Path, out: &Path) -> serde_json::Value {
    let o = gsis().arg("run").arg(ds).arg("--out").arg(out).args(["--no-pictures", "-q"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    json(&out.join("summary.json"))
}

/// The independent dataset catches what a simulator and a pipeline written together can share:
/// a sign (ρ* of the wrong sign), a frame (rows and columns swapped, angles mirrored) or a
/// scale (G, n0, pitch, mm against m) mistake each moves these figures by tens of per cent or
/// more. Measured (BENCHMARKS.md): peak density +1.1 %, mean diameter −0.4 %, path −1.0 %,
/// column −1.6 %; the bounds leave a margin over those.
#[test]
fn independent_lab_pipe_agrees_with_its_truth() {
    let example = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent");
    let tmp = tempfile::tempdir().unwrap();
    let s = run_ok(&example, &tmp.path().join("out"));
    let truth = json(&example.join("truth/truth.json"));
    let f = &s["frames"][0];
    let rel = |a: f64, b: f64| a / b - 1.0;
    let amb = rel(f64_at(&s["ambient"], "density_kg_m3"), f64_at(&truth["ambient"], "density_kg_m3"));
    assert!(amb.abs() < 1e-4, "ambient density off by {amb}");
    let peak = rel(f64_at(f, "peak_delta_density_kg_m3"), f64_at(&truth, "peak_delta_density_kg_m3"));
    assert!(peak.abs() < 0.08, "peak Δρ off by {:+.1} %", 100.0 * peak);
    let beam = &f["beams"][0];
    let tb = &truth["beams"][0];
    let col = rel(f64_at(beam, "column_density_kg_m2"), f64_at(tb, "column_density_kg_m2"));
    assert!(col.abs() < 0.03, "column density off by {:+.1} %", 100.0 * col);
    let path = rel(f64_at(beam, "path_length_mm"), f64_at(tb, "path_length_mm"));
    assert!(path.abs() < 0.02, "path length off by {:+.1} %", 100.0 * path);
    // Entry and exit on the beam's line (Y = Z = 0), on either side of the axis.
    let entry: Vec<f64> = beam["entry_mm"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let exit: Vec<f64> = beam["exit_mm"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(entry[0] < -9.0 && exit[0] > 9.0, "entry {entry:?} exit {exit:?}");
    assert!(entry[1].abs() < 1e-9 && exit[2].abs() < 1e-9);
    // Every slice's centre within 1 mm of the axis; the mean diameter within 2 % of 22 mm.
    let slices = f["slices"].as_array().unwrap();
    assert_eq!(slices.len(), f64_at(&s["grid"], "nz") as usize, "every slice holds the pipe");
    for sl in slices {
        let c = sl["centre_mm"].as_array().unwrap();
        let (x, y) = (c[0].as_f64().unwrap(), c[1].as_f64().unwrap());
        assert!(x.hypot(y) < 0.5, "centre ({x}, {y}) at Z = {}", sl["z_mm"]);
    }
    let mean = slices.iter().map(|x| f64_at(x, "diameter_mm")).sum::<f64>() / slices.len() as f64;
    assert!(rel(mean, 22.0).abs() < 0.02, "mean diameter {mean:.2} mm");
}

/// Issue 6: the two-camera roadside rig (Abel inversion) gets the 90 mm exhaust plume's
/// diameter within 3 %.
#[test]
fn road_car_two_cameras_diameter_within_3_percent() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("road-car");
    let o = gsis().args(["simulate", "road-car", "--out"]).arg(&ds).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = run_ok(&ds, &tmp.path().join("out"));
    assert_eq!(s["methods"]["tomo"], "abel");
    let truth = json(&ds.join("truth/truth.json"));
    let want = f64_at(&truth, "diameter_mm");
    let slices = s["frames"][0]["slices"].as_array().unwrap();
    assert!(!slices.is_empty());
    let mean = slices.iter().map(|x| f64_at(x, "diameter_mm")).sum::<f64>() / slices.len() as f64;
    assert!((mean / want - 1.0).abs() < 0.03, "diameter {mean:.2} mm, true {want:.2} mm");
    // The plume is lighter than the air (hot exhaust): the peak is negative.
    assert!(f64_at(&s["frames"][0], "peak_delta_density_kg_m3") < 0.0);
}

/// Simulates `scene` into a temporary folder and runs the pipeline on it.
fn simulate_and_run(scene: &str) -> (serde_json::Value, serde_json::Value, tempfile::TempDir) {
    simulate_and_run_with(scene, &[])
}

/// [`simulate_and_run`] with `extra` options of `gsis run`.
fn simulate_and_run_with(
    scene: &str,
    extra: &[&str],
) -> (serde_json::Value, serde_json::Value, tempfile::TempDir) {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join(scene);
    let o = gsis().args(["simulate", scene, "--out"]).arg(&ds).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = tmp.path().join("out");
    let o =
        gsis().arg("run").arg(&ds).arg("--out").arg(&out).args(["--no-pictures", "-q"]).args(extra).output();
    let o = o.unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = json(&out.join("summary.json"));
    let truth = json(&ds.join("truth/truth.json"));
    (s, truth, tmp)
}

/// Issue 6: the lab pipe's horizontal and vertical beams' path lengths within 1 % of 22 mm
/// (the paper: 21.25 mm, −3.4 %), with misaligned cameras fixed by the markers.
#[test]
fn lab_pipe_beam_path_lengths_within_1_percent() {
    let (s, truth, _tmp) = simulate_and_run("lab-pipe");
    assert_eq!(s["alignment"].as_array().unwrap().len(), 6, "every camera aligned from its markers");
    for b in s["frames"][0]["beams"].as_array().unwrap() {
        let tb = truth["beams"].as_array().unwrap().iter().find(|t| t["name"] == b["name"]).unwrap();
        let (got, want) = (f64_at(b, "path_length_mm"), f64_at(tb, "path_length_mm"));
        assert!((want - 22.0).abs() < 0.01);
        assert!((got / want - 1.0).abs() < 0.01, "{}: {got:.3} mm against {want:.3}", b["name"]);
    }
}

/// Issue 6: 100 % CO₂ jet's peak density within 1 % of 1.736 kg/m³ (the paper's Table 1:
/// 1.69, −2.6 %); hot air's within 2 % of 0.761 kg/m³ (Table 2: 0.730, −4.1 %).
#[test]
fn co2_and_hot_air_peak_densities_within_target() {
    for (scene, tol) in [("lab-co2-100", 0.01), ("hot-air", 0.02)] {
        let (s, truth, _tmp) = simulate_and_run(scene);
        let got = f64_at(&s["frames"][0], "peak_density_kg_m3");
        let want = f64_at(&truth, "peak_density_kg_m3");
        assert!((got / want - 1.0).abs() < tol, "{scene}: {got:.4} against {want:.4} kg/m³");
    }
}

/// Issue 24: on the independent lab pipe every beam's column interval holds the truth, its
/// path interval is no wider than 3 % of the path and the beam is valid. (The path interval,
/// 21.66–21.94 mm when measured, misses the true 22.00 mm: the −0.9 % that the flow chain
/// leaves in every camera alike is no spread over the cameras, which is all the jackknife sees.)
#[test]
fn independent_lab_pipe_intervals_stay_narrow_and_hold_the_column() {
    let example = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = gsis()
        .arg("run")
        .arg(&example)
        .arg("--out")
        .arg(&out)
        .args(["--no-pictures", "-q", "--intervals"])
        .output();
    let o = o.unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = json(&out.join("summary.json"));
    let truth = json(&example.join("truth/truth.json"));
    let pair = |v: &serde_json::Value| [v[0].as_f64().unwrap(), v[1].as_f64().unwrap()];
    for (b, tb) in s["frames"][0]["beams"].as_array().unwrap().iter().zip(truth["beams"].as_array().unwrap())
    {
        let (lt, ct) = (f64_at(tb, "path_length_mm"), f64_at(tb, "column_density_kg_m2"));
        let ci = pair(&b["path_length_ci95_mm"]);
        let cc = pair(&b["column_density_ci95_kg_m2"]);
        assert!(cc[0] <= ct && ct <= cc[1], "{}: column {ct} outside {cc:?}", b["name"]);
        assert!(ci[1] - ci[0] <= 0.03 * lt, "{}: path interval {ci:?} wider than 3 %", b["name"]);
        assert_eq!(b["valid"], true, "{}: {}", b["name"], b["flags"]);
    }
    for sl in s["frames"][0]["slices"].as_array().unwrap() {
        let d = pair(&sl["diameter_ci95_mm"]);
        assert!(d[0] <= d[1] && d[1] - d[0] < 0.05 * f64_at(sl, "diameter_mm"), "{d:?}");
    }
}

/// Issue 24: a non-round plume on the two-camera roadside rig (Abel inversion assumes a round
/// one): every beam that crosses the plume is flagged `low_confidence` or its interval holds
/// the truth.
#[test]
fn road_kidney_two_cameras_is_flagged_or_bracketed() {
    let (s, truth, _tmp) = simulate_and_run_with("road-kidney", &["--intervals"]);
    assert_eq!(s["methods"]["tomo"], "abel");
    for (b, tb) in s["frames"][0]["beams"].as_array().unwrap().iter().zip(truth["beams"].as_array().unwrap())
    {
        let lt = f64_at(tb, "path_length_mm");
        let flags: Vec<&str> = b["flags"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
        let ci =
            [b["path_length_ci95_mm"][0].as_f64().unwrap(), b["path_length_ci95_mm"][1].as_f64().unwrap()];
        let holds = ci[0] <= lt && lt <= ci[1];
        assert!(
            flags.contains(&"low_confidence") || holds,
            "{}: path {lt}, interval {ci:?}, flags {flags:?}",
            b["name"]
        );
        if flags.contains(&"low_confidence") {
            assert_eq!(b["valid"], false);
        }
    }
}

/// Issue 28: the 8-camera road rig at 3 m (docs/dataset.md section 9's pinhole rays, a hot
/// round plume of σ 45 mm 72 mm off the axis) with `model = "pinhole"`: both beams' path
/// lengths and the mean diameter within 2 % of the truth, the goal. A coarser grid
/// and a shorter Z range than `data/scenes/road-round-8.toml` keep it to CI's scale
/// (BENCHMARKS.md has the full-size figures).
#[test]
fn road_pinhole_eight_cameras_path_and_diameter_within_2_percent() {
    let scenes = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/scenes");
    let text = std::fs::read_to_string(scenes.join("road-round-8.toml")).unwrap();
    let small = text
        .replace("voxel_mm = 2.0", "voxel_mm = 4.0")
        .replace("z_range_mm = [-40.0, 40.0]", "z_range_mm = [-10.0, 10.0]");
    assert_ne!(small, text, "the scene's grid keys as this test expects them");
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("road-round-small.toml");
    std::fs::write(&scene, small).unwrap();
    let ds = tmp.path().join("ds");
    let o = gsis().arg("simulate").arg(&scene).arg("--out").arg(&ds).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = run_ok(&ds, &tmp.path().join("out"));
    assert_eq!(s["methods"]["tomo"], "sart");
    let truth = json(&ds.join("truth/truth.json"));
    let f = &s["frames"][0];
    assert!(f64_at(f, "peak_delta_density_kg_m3") < 0.0, "hot exhaust is lighter than the air");
    for b in f["beams"].as_array().unwrap() {
        let tb = truth["beams"].as_array().unwrap().iter().find(|t| t["name"] == b["name"]).unwrap();
        let (got, want) = (f64_at(b, "path_length_mm"), f64_at(tb, "path_length_mm"));
        assert!((got / want - 1.0).abs() < 0.02, "{}: path {got:.2} mm against {want:.2}", b["name"]);
    }
    let slices = f["slices"].as_array().unwrap();
    assert!(!slices.is_empty());
    let mean = slices.iter().map(|x| f64_at(x, "diameter_mm")).sum::<f64>() / slices.len() as f64;
    let want = f64_at(&truth, "diameter_mm");
    assert!((mean / want - 1.0).abs() < 0.02, "diameter {mean:.2} mm, true {want:.2} mm");
}
