//! Issue 21 through the built binary: nothing a user owns is ever deleted (OUT replaced only
//! when gsis's marker proves it is gsis's, never the dataset or a folder above it), a run
//! stopped by SIGTERM/SIGINT leaves no partial folder, a stream killed in its first frame
//! resumes, and hostile input (absurd grids, non-finite beams and cameras, huge PNG headers,
//! misnamed files and keys) is refused before any work with the key, camera and file named.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}

/// A writable copy of the example's images and rig in `tmp/ds`.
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

/// Names in `dir` that contain `partial`.
fn partials(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect()
}

/// A refused run: non-zero exit, every needle in the message, nothing at `out`, no partial.
fn assert_refused(o: &Output, out: &Path, needles: &[&str]) {
    let e = stderr(o);
    assert!(!o.status.success(), "run succeeded; stderr: {e}");
    for n in needles {
        assert!(e.contains(n), "message lacks `{n}`: {e}");
    }
    assert!(!out.exists(), "{} was created", out.display());
    assert!(partials(out.parent().unwrap()).is_empty(), "partial folders left");
}

/// The id of a process that has exited (a dead PID for stale-leftover tests).
fn dead_pid() -> u32 {
    let mut c = Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

// ---- 1: OUT is replaced only when gsis proves it wrote everything in it ----

#[test]
fn a_folder_with_a_summary_json_and_other_files_is_never_replaced() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let p = tmp.path().join("p");
    std::fs::create_dir_all(p.join("src")).unwrap();
    std::fs::write(p.join("summary.json"), "{}").unwrap();
    std::fs::write(p.join("thesis.tex"), "precious").unwrap();
    std::fs::write(p.join("src/main.c"), "int main;").unwrap();
    let o = run(&ds, &p, &[]);
    assert!(!o.status.success(), "run over a user's folder succeeded");
    let e = stderr(&o);
    assert!(e.contains("thesis.tex") && e.contains("src"), "the refusal names what is in the way: {e}");
    assert_eq!(std::fs::read_to_string(p.join("thesis.tex")).unwrap(), "precious");
    assert_eq!(std::fs::read_to_string(p.join("src/main.c")).unwrap(), "int main;");
    assert_eq!(std::fs::read_to_string(p.join("summary.json")).unwrap(), "{}");
    assert!(partials(tmp.path()).is_empty());
}

#[test]
fn the_dataset_and_the_folders_above_it_are_never_an_output() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    // A dataset holding a summary.json (as the old rule took for an earlier output).
    std::fs::write(ds.join("summary.json"), "{}").unwrap();
    for out in [ds.clone(), ds.join(".."), ds.join("cam0/../.."), tmp.path().to_path_buf()] {
        for extra in [&[][..], &["--stream"][..]] {
            let o = run(&ds, &out, extra);
            assert!(!o.status.success(), "--out {} {extra:?} succeeded", out.display());
            let e = stderr(&o);
            assert!(e.contains("dataset"), "--out {}: {e}", out.display());
        }
    }
    for k in 0..6 {
        assert!(ds.join(format!("cam{k}/frame_0001.png")).is_file());
    }
    assert!(ds.join("rig.toml").is_file() && ds.join("summary.json").is_file());
    assert!(!ds.join("gsis-out").exists());
}

#[test]
fn an_earlier_output_is_replaced_only_while_it_holds_nothing_else() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    let o = run(&ds, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let marker: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join(".gsis-output.json")).unwrap()).unwrap();
    let listed: Vec<&str> = marker["paths"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert!(listed.contains(&"summary.json"), "{listed:?}");
    // Rerun: the marker proves it, the output is replaced.
    let o = run(&ds, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A file of the user's inside it (even deep down) stops the replacement.
    let deep = out.join("frame_0001").join("notes.txt");
    std::fs::create_dir_all(deep.parent().unwrap()).unwrap();
    std::fs::write(&deep, "mine").unwrap();
    let o = run(&ds, &out, &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("notes.txt"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&deep).unwrap(), "mine");
    assert!(out.join("summary.json").is_file());
    assert!(partials(tmp.path()).is_empty());
}

// ---- 3: SIGTERM / SIGINT remove the run's partial folders; stale ones are cleaned ----

/// Starts a run, waits for its partial folder, sends `signal`, and returns the exit code.
fn interrupted(ds: &Path, out: &Path, signal: &str) -> Option<i32> {
    let mut child = gsis()
        .arg("run")
        .arg(ds)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let partial = out.with_file_name(format!(".out.partial-{}", child.id()));
    let t0 = Instant::now();
    while !partial.exists() && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(partial.exists(), "the run never staged {}", partial.display());
    // Let it write into the partial folder a little.
    std::thread::sleep(Duration::from_millis(300));
    let k = Command::new("kill").arg(format!("-{signal}")).arg(child.id().to_string()).status().unwrap();
    assert!(k.success());
    let status = child.wait().unwrap();
    assert!(!partial.exists(), "{signal} left {}", partial.display());
    status.code()
}

#[test]
fn sigterm_and_sigint_remove_the_partial_output() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    assert_eq!(interrupted(&ds, &out, "TERM"), Some(128 + 15));
    assert_eq!(interrupted(&ds, &out, "INT"), Some(128 + 2));
    assert!(!out.exists());
    assert!(partials(tmp.path()).is_empty(), "{:?}", partials(tmp.path()));
}

#[test]
fn the_next_run_removes_stale_partials_of_its_own_naming_only() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    let dead = tmp.path().join(format!(".out.partial-{}", dead_pid()));
    let alive = tmp.path().join(format!(".out.partial-{}", std::process::id()));
    let other = tmp.path().join(format!(".other.partial-{}", dead_pid()));
    for d in [&dead, &alive, &other] {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("x.npy"), "x").unwrap();
    }
    let o = run(&ds, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!dead.exists(), "the dead run's partial folder stayed");
    assert!(alive.join("x.npy").exists(), "a live process's partial folder was removed");
    assert!(other.join("x.npy").exists(), "another output's partial folder was removed");
}

// ---- 12: a stream killed during its first frame resumes ----

#[test]
fn a_stream_killed_in_its_first_frame_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    // What a SIGKILL during the first frame leaves (old and new layout alike).
    let left = out.join(format!(".frame_0001.partial-{}", dead_pid()));
    std::fs::create_dir_all(&left).unwrap();
    std::fs::write(left.join("delta_density.npy"), "half").unwrap();
    let o = run(&ds, &out, &["--stream"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!left.exists(), "the leftover stayed");
    assert!(out.join("frame_0001").is_dir() && out.join("frames.jsonl").is_file());
    // A user's file beside leftovers still makes the stream refuse, and is kept.
    let out2 = tmp.path().join("out2");
    let left2 = out2.join(format!(".frame_0001.partial-{}", dead_pid()));
    std::fs::create_dir_all(&left2).unwrap();
    std::fs::write(out2.join("thesis.tex"), "precious").unwrap();
    let o = run(&ds, &out2, &["--stream"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("thesis.tex"), "{}", stderr(&o));
    assert!(out2.join("thesis.tex").is_file() && left2.is_dir());
}

// ---- 8: the grid is bounded by the machine's memory, before any work ----

#[test]
fn an_absurd_grid_is_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    let out = tmp.path().join("out");
    let cases = [
        rig.replace("voxel_mm = 0.5", "voxel_mm = 0.00001"),
        rig.replace("voxel_mm = 0.5", "voxel_mm = 0.5\ndz_mm = 1e-7"),
        rig.replace("diameter_mm = 60.0", "diameter_mm = 1e6"),
        rig.replace("z_range_mm = [-10.0, 10.0]", "z_range_mm = [-1e9, 1e9]"),
    ];
    for text in cases {
        std::fs::write(ds.join("rig.toml"), &text).unwrap();
        for extra in [&[][..], &["--stream"][..]] {
            let t0 = Instant::now();
            let o = run(&ds, &out, extra);
            assert_refused(&o, &out, &["voxel_mm", "dz_mm", "diameter_mm", "z_range_mm", "GiB"]);
            assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
            assert!(t0.elapsed() < Duration::from_secs(10), "refused only after {:?}", t0.elapsed());
        }
    }
}

// ---- 9, 10: every beam and camera value is checked up front, named ----

#[test]
fn non_finite_beams_are_refused_by_name_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    let out = tmp.path().join("out");
    let cases = [
        ("origin_mm = [-500.0, 0.0, 0.0]", "origin_mm = [nan, 0.0, 0.0]", "origin_mm[0]"),
        ("origin_mm = [-500.0, 0.0, 0.0]", "origin_mm = [-500.0, inf, 0.0]", "origin_mm[1]"),
        ("direction = [1.0, 0.0, 0.0]", "direction = [nan, 0.0, 0.0]", "direction[0]"),
        ("direction = [1.0, 0.0, 0.0]", "direction = [1.0, 0.0, -inf]", "direction[2]"),
        ("direction = [1.0, 0.0, 0.0]", "direction = [0.0, 0.0, 0.0]", "direction"),
    ];
    for (from, to, key) in cases {
        std::fs::write(ds.join("rig.toml"), rig.replace(from, to)).unwrap();
        let o = run(&ds, &out, &[]);
        assert_refused(&o, &out, &["rig.toml", "beam[0] (res-horizontal)", key]);
    }
}

#[test]
fn absurd_camera_values_are_refused_naming_key_and_camera() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    let out = tmp.path().join("out");
    // Each change goes into camera cam2 (the third table).
    let cam2 = |from: &str, to: &str| {
        let i = rig.find("name = \"cam2\"").unwrap();
        let j = i + rig[i..].find(from).unwrap();
        format!("{}{}{}", &rig[..j], to, &rig[j + from.len()..])
    };
    let cases = [
        (cam2("axis_to_background_mm = 800.0", "axis_to_background_mm = inf"), "axis_to_background_mm"),
        (cam2("axis_to_background_mm = 800.0", "axis_to_background_mm = 1e-300"), "axis_to_background_mm"),
        (cam2("distance_to_axis_mm = 1000.0", "distance_to_axis_mm = 1e300"), "distance_to_axis_mm"),
        (cam2("pixel_pitch_um = 9.82", "pixel_pitch_um = 1e300"), "pixel_pitch_um"),
        (cam2("pixel_pitch_um = 9.82", "pixel_pitch_um = 1e-300"), "pixel_pitch_um"),
        (cam2("focal_length_mm = 16.0", "focal_length_mm = nan"), "focal_length_mm"),
        (cam2("pixel_pitch_um = 9.82", "pixel_pitch_um = 9.82\nobject_pixel_mm = 1e-300"), "object_pixel_mm"),
        (cam2("pixel_pitch_um = 9.82", "pixel_pitch_um = 9.82\nobject_pixel_mm = inf"), "object_pixel_mm"),
        (
            cam2("pixel_pitch_um = 9.82", "pixel_pitch_um = 9.82\nprincipal_point_px = [319.5, inf]"),
            "principal_point_px[1]",
        ),
    ];
    for (text, key) in cases {
        std::fs::write(ds.join("rig.toml"), &text).unwrap();
        let o = run(&ds, &out, &[]);
        assert_refused(&o, &out, &["rig.toml", "camera[2] (cam2)", key]);
    }
    let with = |extra: &str| format!("{extra}\n{rig}");
    for (text, key) in [
        (with("[alignment]\nmarker_spacing_mm = 1e300"), "alignment.marker_spacing_mm"),
        (with("[alignment]\nmarker_spacing_mm = 1e-300"), "alignment.marker_spacing_mm"),
        (rig.replace("wavelength_nm = 550.0", "wavelength_nm = inf"), "rig.wavelength_nm"),
        (rig.replace("pressure_pa = 96800.0", "pressure_pa = nan"), "ambient.pressure_pa"),
        (rig.replace("temperature_c = 22.0", "temperature_c = 1e300"), "ambient.temperature_c"),
    ] {
        std::fs::write(ds.join("rig.toml"), &text).unwrap();
        let o = run(&ds, &out, &[]);
        assert_refused(&o, &out, &["rig.toml", key]);
    }
}

// ---- 11: an image's header size is checked before it is decoded ----

/// A PNG whose header claims `w × h` 8-bit grey pixels, followed by a short, valid-looking
/// IDAT: the file is a few hundred bytes whatever the size it claims.
fn png_claiming(w: u32, h: u32) -> Vec<u8> {
    fn chunk(out: &mut Vec<u8>, kind: &[u8], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let start = out.len();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        out.extend_from_slice(&crc32(&out[start..]).to_be_bytes());
    }
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    // zlib header and an empty stored block: the decoder runs out of data at once.
    chunk(&mut out, b"IDAT", &[0x78, 0x01, 0x01, 0x00, 0x00, 0xff, 0xff, 0, 0, 0, 1]);
    chunk(&mut out, b"IEND", &[]);
    out
}

#[test]
fn a_frame_larger_than_its_reference_is_refused_from_its_header() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    let frame = ds.join("cam3/frame_0001.png");
    std::fs::write(&frame, png_claiming(20000, 20000)).unwrap();
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["cam3", "frame_0001.png", "20000×20000", "640×480", "not decoded"]);
    // A reference beyond the global pixel limit is refused too, before the run starts.
    std::fs::copy(example().join("cam3/frame_0001.png"), &frame).unwrap();
    std::fs::write(ds.join("cam1/reference.png"), png_claiming(30000, 30000)).unwrap();
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["cam1", "reference.png", "30000×30000", "not decoded"]);
}

// ---- 13: messages name the camera, the file, the key ----

#[test]
fn a_frame_missing_in_one_camera_names_the_camera_and_file() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    std::fs::remove_file(ds.join("cam3/frame_0001.png")).unwrap();
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["frame_0001", "cam3"]);
    let o = run(&ds, &out, &["--stream"]);
    assert_refused(&o, &out, &["frame_0001", "cam3"]);
    // A frame that is a folder (or a broken link) in one camera is named as such.
    std::fs::create_dir(ds.join("cam3/frame_0001.png")).unwrap();
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["cam3", "frame_0001.png", "is a folder"]);
}

#[test]
fn a_rig_toml_that_is_not_a_file_is_named_as_such() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    let rig = ds.join("rig.toml");
    std::fs::remove_file(&rig).unwrap();
    std::fs::create_dir(&rig).unwrap();
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["rig.toml", "is a folder"]);
    assert!(!stderr(&o).contains("missing"), "{}", stderr(&o));
    std::fs::remove_dir(&rig).unwrap();
    assert!(Command::new("mkfifo").arg(&rig).status().unwrap().success());
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["rig.toml", "FIFO"]);
    std::fs::remove_file(&rig).unwrap();
    std::os::unix::fs::symlink("rig.toml", &rig).unwrap();
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["rig.toml", "symbolic link loop"]);
}

#[test]
fn a_misspelt_key_is_named_beside_the_missing_one() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path());
    let out = tmp.path().join("out");
    let rig = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    std::fs::write(ds.join("rig.toml"), rig.replacen("pixel_pitch_um = 9.82", "pixel_pitch = 9.82", 1))
        .unwrap();
    let o = run(&ds, &out, &[]);
    assert_refused(&o, &out, &["camera[0] (cam0).pixel_pitch_um", "pixel_pitch`", "misspelt"]);
    assert!(!stderr(&o).contains("(value)"), "{}", stderr(&o));
}
