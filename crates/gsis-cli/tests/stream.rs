//! `gsis run --stream` on a short sequence built from the independent example: a row per frame
//! as it completes, a failing frame reported and skipped without stopping the stream, a cut
//! stream resumed where it stopped, and `--follow` picking up a frame written while it runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}

/// The example's rig and references, with `frames` copies of its one frame.
fn sequence(tmp: &Path, frames: &[&str]) -> PathBuf {
    let ds = tmp.join("ds");
    std::fs::create_dir_all(&ds).unwrap();
    std::fs::copy(example().join("rig.toml"), ds.join("rig.toml")).unwrap();
    for k in 0..6 {
        let cam = ds.join(format!("cam{k}"));
        std::fs::create_dir_all(&cam).unwrap();
        let src = example().join(format!("cam{k}"));
        std::fs::copy(src.join("reference.png"), cam.join("reference.png")).unwrap();
        for f in frames {
            std::fs::copy(src.join("frame_0001.png"), cam.join(format!("{f}.png"))).unwrap();
        }
    }
    ds
}

fn stream(ds: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
        .arg("run")
        .arg(ds)
        .arg("--out")
        .arg(out)
        .args(["--stream", "--no-pictures"])
        .args(extra)
        .output()
        .unwrap()
}

fn rows(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("frames.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn truth() -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(example().join("truth/truth.json")).unwrap()).unwrap()
}

#[test]
fn stream_writes_rows_skips_a_bad_frame_resumes_and_follows() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = sequence(tmp.path(), &["frame_0001", "frame_0002", "frame_0003"]);
    let out = tmp.path().join("out");
    // frame_0003 of cam4 is cut in half: that frame fails, the others go on.
    let bad = ds.join("cam4/frame_0003.png");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let o = stream(&ds, &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a failed frame must give a non-zero exit");
    assert!(err.contains("frame_0003") && err.contains("cam4"), "{err}");
    let r = rows(&out);
    assert_eq!(r.len(), 2);
    assert_eq!(r[0]["frame"], "frame_0001");
    assert_eq!(r[1]["frame"], "frame_0002");
    assert!(out.join("frame_0002/cam5/line_integral.npy").is_file());
    assert!(!out.join("frame_0003").exists(), "a failed frame left a folder");
    // Same images, same figures; and they are right (the independent truth).
    assert_eq!(r[0]["beams"], r[1]["beams"]);
    let t = truth();
    let peak = r[0]["peak_density_kg_m3"].as_f64().unwrap();
    let true_peak = t["peak_density_kg_m3"].as_f64().unwrap();
    assert!((peak / true_peak - 1.0).abs() < 0.02, "peak {peak} vs {true_peak}");
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["frames"].as_array().unwrap().len(), 2);
    assert!(s["warnings"].to_string().contains("frame_0003"));

    // The frame repaired: a second stream resumes, does only frame_0003.
    std::fs::copy(example().join("cam4/frame_0001.png"), &bad).unwrap();
    let o = stream(&ds, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("1 frame(s) processed (2 resumed, 0 failed)"), "{said}");
    assert_eq!(rows(&out).len(), 3);

    // --follow: a frame that appears while the stream waits is processed.
    let ds2 = ds.clone();
    let writer = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(700));
        for k in 0..6 {
            let cam = ds2.join(format!("cam{k}"));
            // Written under a hidden name and renamed, as `gsis capture` does.
            let tmp = cam.join(".frame_0004.png");
            std::fs::copy(example().join(format!("cam{k}/frame_0001.png")), &tmp).unwrap();
            std::fs::rename(&tmp, cam.join("frame_0004.png")).unwrap();
        }
    });
    let o = stream(&ds, &out, &["--follow", "--idle-exit-s", "3"]);
    writer.join().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = rows(&out);
    assert_eq!(r.len(), 4);
    assert_eq!(r[3]["frame"], "frame_0004");
    assert_eq!(r[3]["beams"], r[0]["beams"]);
}

#[test]
fn stream_refuses_an_unrelated_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = sequence(tmp.path(), &["frame_0001"]);
    let out = tmp.path().join("notes");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("thesis.tex"), "precious").unwrap();
    let o = stream(&ds, &out, &[]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("frames.jsonl"));
    assert_eq!(std::fs::read_to_string(out.join("thesis.tex")).unwrap(), "precious");
}
