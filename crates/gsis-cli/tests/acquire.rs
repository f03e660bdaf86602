//! `gsis node` and `gsis capture` as processes on loopback: a key made by `gsis node
//! --generate-key`, two simulated camera nodes, a reference and a burst captured into a
//! dataset that `gsis run` processes, a wrong key refused without the key in the node's log.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, Stdio};

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

const SCENE: &str = r#"
[scene]
name = "cli-acq"
width_px = 128
height_px = 96
frames = 2
misalignment = "none"

[background]
noise_rms_counts = 50.0

[plume]
gas = "co2"

[reconstruction]
diameter_mm = 60.0
voxel_mm = 1.5
z_range_mm = [-10.0, 10.0]
dz_mm = 5.0

[[camera]]
name = "cam0"
angle_deg = 45.0
focal_length_mm = 16.0
pixel_pitch_um = 19.64
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0

[[camera]]
name = "cam1"
angle_deg = 135.0
focal_length_mm = 16.0
pixel_pitch_um = 19.64
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0

[[phantom]]
kind = "jet"
profile = "tophat"
radius_mm = 11.0
edge_mm = 1.0
delta_density_kg_m3 = 0.6
"#;

/// A node process; returns it and the address it listens on (from its first log line).
fn node(dir: &Path, camera: &str) -> (Child, String, BufReader<std::process::ChildStderr>) {
    let mut child = gsis()
        .args([
            "node",
            "--listen",
            "127.0.0.1:0",
            "--backend",
            "sim",
            "--sim-frames",
            "2",
            "--camera",
            camera,
        ])
        .arg("--key")
        .arg(dir.join("rig.key"))
        .arg("--scene")
        .arg(dir.join("scene.toml"))
        .arg("--store")
        .arg(dir.join(format!("store-{camera}")))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    let addr = line
        .split("listening on ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .unwrap_or_else(|| panic!("{line}"));
    (child, addr.to_string(), err)
}

#[test]
fn nodes_and_capture_as_processes_into_a_dataset_gsis_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(d.join("scene.toml"), SCENE).unwrap();
    let ok = gsis().args(["node", "--generate-key"]).arg(d.join("rig.key")).output().unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let key_hex = std::fs::read_to_string(d.join("rig.key")).unwrap().trim().to_string();
    assert_eq!(key_hex.len(), 64);
    // The forward model's own dataset, to compare the captured bytes with.
    let sim =
        gsis().args(["simulate"]).arg(d.join("scene.toml")).arg("--out").arg(d.join("sim")).output().unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));

    let (mut n0, a0, mut e0) = node(d, "cam0");
    let (mut n1, a1, _e1) = node(d, "cam1");
    let mut rig = std::fs::read_to_string(d.join("sim/rig.toml")).unwrap();
    for (cam, a) in [("cam0", &a0), ("cam1", &a1)] {
        rig = rig.replace(&format!("name = \"{cam}\"\n"), &format!("name = \"{cam}\"\naddress = \"{a}\"\n"));
    }
    std::fs::write(d.join("rig.toml"), &rig).unwrap();
    let ds = d.join("ds");
    let capture = |extra: &[&str]| {
        gsis()
            .args(["capture", "--rig"])
            .arg(d.join("rig.toml"))
            .arg("--out")
            .arg(&ds)
            .args(["--lead-ms", "100", "--quiet"])
            .args(extra)
            .output()
            .unwrap()
    };
    let r = capture(&["--reference"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let r = capture(&["--frames", "3", "--rate", "20"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let out = String::from_utf8_lossy(&r.stdout);
    assert!(out.contains("stored 3 of 3 frame(s) from 2 cameras"), "{out}");
    assert!(out.contains("trigger spread"), "{out}");
    for cam in ["cam0", "cam1"] {
        let same = |a: &str, b: &str| {
            std::fs::read(ds.join(cam).join(a)).unwrap()
                == std::fs::read(d.join("sim").join(cam).join(b)).unwrap()
        };
        assert!(same("reference.png", "reference.png") && same("frame_0001.png", "frame_0001.png"));
        assert!(same("frame_0002.png", "frame_0002.png") && same("frame_0003.png", "frame_0001.png"));
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("capture.json")).unwrap()).unwrap();
    assert_eq!(summary["captures"][1]["frames_stored"], 3);
    assert!(summary["captures"][1]["trigger_spread_ms"]["median"].as_f64().is_some());

    // A controller with another key gets nothing, and the node's log does not show the key.
    std::fs::write(d.join("other.key"), "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff")
        .unwrap();
    let bad = gsis()
        .args(["capture", "--rig"])
        .arg(d.join("rig.toml"))
        .arg("--out")
        .arg(&ds)
        .arg("--key")
        .arg(d.join("other.key"))
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("refused"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );

    let run = gsis()
        .arg("run")
        .arg(&ds)
        .arg("--out")
        .arg(d.join("out"))
        .args(["--no-pictures", "--quiet"])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("out/summary.json")).unwrap()).unwrap();
    assert_eq!(s["frames"].as_array().unwrap().len(), 3);

    let _ = n0.kill();
    let _ = n1.kill();
    let _ = (n0.wait(), n1.wait());
    let mut log = String::new();
    e0.read_to_string(&mut log).unwrap();
    assert!(log.contains("refused GET /v1/status"), "{log}");
    assert!(!log.contains(&key_hex) && !log.contains("00112233445566778899"), "{log}");
}

/// Issue 21, point 2: `gsis node` never deletes what it did not write. A store that is the
/// replayed recording (or lies inside it, or holds it), or a folder holding someone's files,
/// is refused with the file named, and every file is left as it was.
#[test]
fn node_refuses_a_store_it_did_not_write_and_deletes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let ok = gsis().args(["node", "--generate-key"]).arg(d.join("rig.key")).output().unwrap();
    assert!(ok.status.success());
    let rec = d.join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    for n in ["a.png", "b.png", "notes.txt"] {
        std::fs::write(rec.join(n), n).unwrap();
    }
    let user = d.join("mine");
    std::fs::create_dir_all(user.join("src")).unwrap();
    std::fs::write(user.join("thesis.tex"), "thesis").unwrap();
    std::fs::write(user.join("src/main.rs"), "fn main() {}").unwrap();
    let node = |store: &Path| {
        gsis()
            .args(["node", "--listen", "127.0.0.1:0", "--backend", "dir", "--camera", "cam0"])
            .arg("--key")
            .arg(d.join("rig.key"))
            .arg("--replay")
            .arg(&rec)
            .arg("--store")
            .arg(store)
            .output()
            .unwrap()
    };
    for (store, says) in [
        (rec.clone(), "is the folder the backend reads"),
        (rec.join("store"), "inside the folder the backend reads"),
        (d.to_path_buf(), "holds the folder the backend reads"),
        (user.clone(), "mine/src: store: was not written by a gsis node"),
    ] {
        let r = node(&store);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{} was accepted as a store: {err}", store.display());
        assert!(err.contains(says), "{err}");
    }
    for n in ["a.png", "b.png", "notes.txt"] {
        assert_eq!(std::fs::read(rec.join(n)).unwrap(), n.as_bytes());
    }
    assert!(!rec.join("store").exists());
    assert_eq!(std::fs::read(user.join("thesis.tex")).unwrap(), b"thesis");
    assert_eq!(std::fs::read(user.join("src/main.rs")).unwrap(), b"fn main() {}");
}

/// Issue 21, point 6: `gsis capture --frames 2 --rate 0.00000001` (an interval of 3.2 years)
/// is refused at once, naming the option, and creates nothing.
#[test]
fn capture_refuses_a_rate_that_would_hold_the_rig_for_years() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let ok = gsis().args(["node", "--generate-key"]).arg(d.join("rig.key")).output().unwrap();
    assert!(ok.status.success());
    std::fs::write(d.join("rig.toml"), "").unwrap();
    for (args, says) in [
        (&["--frames", "2", "--rate", "0.00000001"][..], "rate"),
        (&["--frames", "100000", "--rate", "1"][..], "over the 3600 s"),
        (&["--frames", "2", "--rate", "1e12"][..], "rate"),
    ] {
        let t = std::time::Instant::now();
        let r = gsis()
            .args(["capture", "--rig"])
            .arg(d.join("rig.toml"))
            .arg("--out")
            .arg(d.join("ds"))
            .args(args)
            .arg("--quiet")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && err.contains(says), "{args:?}: {err}");
        assert!(t.elapsed() < std::time::Duration::from_secs(5));
        assert!(!d.join("ds").exists());
    }
}
