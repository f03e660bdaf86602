//! `gsis run` end to end: the independent example dataset against its truth, and every kind
//! of bad input of issue 6 (an error naming the file or key, a non-zero exit, no partial OUT).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}

/// A writable copy of the example's images and rig (no truth) in a fresh temporary folder.
fn copy_example(tmp: &Path) -> PathBuf {
    let ds = tmp.join("ds");
    std::fs::create_dir_all(&ds).unwrap();
    std::fs::copy(example().join("rig.toml"), ds.join("rig.toml")).unwrap();
    for k in 0..6 {
        let cam = format!("cam{k}");
        std::fs::create_dir_all(ds.join(&cam)).unwrap();
        for f in ["reference.png", "frame_0001.png"] {
            std::fs::copy(example().join(&cam).join(f), ds.join(&cam).join(f)).unwrap();
        }
    }
    ds
}

/// `frame_0002.png`, a copy of `frame_0001.png`, for the cameras `cams`.
fn second_frame(ds: &Path, cams: std::ops::Range<usize>) {
    for k in cams {
        std::fs::copy(ds.join(format!("cam{k}/frame_0001.png")), ds.join(format!("cam{k}/frame_0002.png")))
            .unwrap();
    }
}

fn run(ds: &Path, out: &Path, extra: &[&str]) -> Output {
    gsis()
        .arg("run")
        .arg(ds)
        .arg("--out")
        .arg(out)
        .args(["--no-pictures", "--quiet"])
        .args(extra)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// Asserts a failed run: non-zero exit, every `needles` in the message, no OUT left behind.
fn assert_fails(o: &Output, out: &Path, needles: &[&str]) {
    let e = stderr(o);
    assert!(!o.status.success(), "run succeeded; stderr: {e}");
    for n in needles {
        assert!(e.contains(n), "message lacks `{n}`: {e}");
    }
    assert!(!out.exists(), "a partial OUT was left at {}", out.display());
    let parent = out.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(parent)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "staging folders left: {leftovers:?}");
}

#[test]
fn missing_rig_toml_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    std::fs::remove_file(ds.join("rig.toml")).unwrap();
    let out = tmp.path().join("out");
    assert_fails(&run(&ds, &out, &[]), &out, &["rig.toml"]);
}

#[test]
fn missing_camera_folder_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    std::fs::remove_dir_all(ds.join("cam3")).unwrap();
    let out = tmp.path().join("out");
    assert_fails(&run(&ds, &out, &[]), &out, &["cam3"]);
}

#[test]
fn camera_without_reference_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    std::fs::remove_file(ds.join("cam2/reference.png")).unwrap();
    let out = tmp.path().join("out");
    assert_fails(&run(&ds, &out, &[]), &out, &["cam2", "reference"]);
}

#[test]
fn image_of_another_size_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    // A valid PNG of the wrong size as cam1's frame.
    let small = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(320, 240, image::Luma([1000]));
    small.save(ds.join("cam1/frame_0001.png")).unwrap();
    let out = tmp.path().join("out");
    assert_fails(&run(&ds, &out, &[]), &out, &["cam1", "frame_0001.png", "320"]);
}

#[test]
fn truncated_image_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let p = ds.join("cam4/frame_0001.png");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    let out = tmp.path().join("out");
    assert_fails(&run(&ds, &out, &[]), &out, &["cam4", "frame_0001.png"]);
}

#[test]
fn non_positive_magnification_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    std::fs::write(
        ds.join("rig.toml"),
        rig.replacen("distance_to_axis_mm = 1000.0", "distance_to_axis_mm = 8.0", 1),
    )
    .unwrap();
    let out = tmp.path().join("out");
    assert_fails(&run(&ds, &out, &[]), &out, &["rig.toml", "distance_to_axis_mm"]);
}

#[test]
fn two_cameras_at_one_angle_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    std::fs::write(ds.join("rig.toml"), rig.replacen("angle_deg = 60.0", "angle_deg = 40.0", 1)).unwrap();
    let out = tmp.path().join("out");
    assert_fails(&run(&ds, &out, &[]), &out, &["rig.toml", "angle_deg", "cam0"]);
}

#[test]
fn frame_missing_in_one_camera_is_skipped_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    // A second frame that cam5 lacks, and a beam that misses the volume.
    second_frame(&ds, 0..5);
    let mut rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    rig.push_str(
        "\n[[beam]]\nname = \"misses\"\norigin_mm = [-500.0, 0.0, 200.0]\ndirection = [1.0, 0.0, 0.0]\n",
    );
    std::fs::write(ds.join("rig.toml"), rig).unwrap();
    let out = tmp.path().join("out");
    let o = gsis().arg("run").arg(&ds).arg("--out").arg(&out).arg("--no-pictures").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("frame_0002") && e.contains("cam5"), "no warning naming the frame and camera: {e}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["frames"].as_array().unwrap().len(), 1);
    let missed = &s["frames"][0]["beams"][1];
    assert_eq!(missed["name"], "misses");
    assert_eq!(missed["path_length_mm"].as_f64(), Some(0.0));
    assert!(missed["entry_mm"].is_null());
    assert!(!out.join("frame_0002").exists());
}

#[test]
fn unknown_processing_key_and_bad_threshold_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    let o = run(&ds, &out, &["--threshold", "1.5"]);
    assert_fails(&o, &out, &["threshold"]);
    let mut rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    rig.push_str("\n[processing]\nflow_metod = \"dic\"\n");
    std::fs::write(ds.join("rig.toml"), rig).unwrap();
    assert_fails(&run(&ds, &out, &[]), &out, &["processing.flow_metod"]);
}

/// A stage's parameter out of range in rig.toml is named (file, dotted key, problem) before any
/// image is read: the truncated reference beside it is never reached.
#[test]
fn bad_stage_parameter_is_named_before_any_image_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let p = ds.join("cam0/reference.png");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    let out = tmp.path().join("out");
    let rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    for (table, expected) in [
        ("[processing.refinement]\nspline_degree = 4", ["processing.refinement.spline_degree", "not 3 or 5"]),
        ("[processing.field]\nmax_roll_deg = -1.0", ["processing.field.max_roll_deg", "not positive"]),
        ("[processing.field]\nmax_masked_in_plume = 2.0", ["processing.field.max_masked_in_plume", "[0, 1]"]),
        ("[processing.tv]\nfill_mode = \"wide\"", ["processing.tv.fill_mode", "linear, stretch"]),
        ("[processing.tv]\nsign = 0.5", ["processing.tv.sign", "not 1 (dense) or -1"]),
        ("[processing.sart]\norder = \"random\"", ["processing.sart.order", "spread, sequential"]),
        ("[processing.sart]\nrelaxation = 2.5", ["processing.sart.relaxation", "outside (0, 2)"]),
        ("[processing.fbp]\nfilter = \"hann\"", ["processing.fbp.filter", "shepp-logan, ram-lak"]),
    ] {
        std::fs::write(ds.join("rig.toml"), format!("{rig}\n{table}\n")).unwrap();
        let o = run(&ds, &out, &[]);
        assert_fails(&o, &out, &["rig.toml", expected[0], expected[1]]);
        assert!(!stderr(&o).contains("reference.png"), "{table}: {}", stderr(&o));
    }
}

#[test]
fn an_unrelated_non_empty_out_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("precious");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("thesis.tex"), "do not delete").unwrap();
    let o = run(&example(), &out, &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("precious"), "{}", stderr(&o));
    assert!(out.join("thesis.tex").is_file());
}

/// A run writes its last frame while computing it (`pipeline::schedule`'s `EarlyWriter`) and the frames
/// before it on a thread of their own behind the next frame: two frames of the same images must
/// come out the same, file for file and byte for byte, pictures included.
#[test]
fn last_frame_written_early_matches_a_frame_written_behind_the_next() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    second_frame(&ds, 0..6);
    let out = tmp.path().join("out");
    let o = gsis().arg("run").arg(&ds).arg("--out").arg(&out).arg("--quiet").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let files = |dir: &Path| {
        let mut v: Vec<PathBuf> =
            walk(dir).into_iter().map(|p| p.strip_prefix(dir).unwrap().to_path_buf()).collect();
        v.sort();
        v
    };
    let (a, b) = (out.join("frame_0001"), out.join("frame_0002"));
    let listed = files(&a);
    assert_eq!(listed, files(&b));
    for must in ["delta_density.npy", "density.vti", "cam0/displacement.npy", "cam5/line_integral.npy"] {
        assert!(listed.contains(&PathBuf::from(must)), "{must} missing: {listed:?}");
    }
    assert!(listed.iter().any(|p| p.extension().is_some_and(|e| e == "png")), "no pictures: {listed:?}");
    for f in &listed {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{} differs",
            f.display()
        );
    }
    let s = json(&out.join("summary.json"));
    let frames = s["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 2);
    let strip = |f: &serde_json::Value| {
        let mut f = f.clone();
        f.as_object_mut().unwrap().remove("frame");
        f
    };
    assert_eq!(strip(&frames[0]), strip(&frames[1]));
    let index = std::fs::read_to_string(out.join("index.html")).unwrap();
    for f in ["frame_0001/density.vti", "frame_0002/density.vti", "frame_0002/cam5/"] {
        assert!(index.contains(f), "index.html does not list {f}");
    }
}

/// Every file under `dir`, recursively.
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}
