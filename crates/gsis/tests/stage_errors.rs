//! A stage's typed error reaches the caller of the pipeline whole: its variant can be matched
//! (or downcast) under the file and camera the pipeline names, and it prints as the stage wrote
//! it.

use std::path::{Path, PathBuf};

use gsis::io::dataset::open_dataset;
use gsis::pipeline::{run, RunOptions, Silent};
use gsis::{flow, Error};

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}

/// Width and height of a PNG from its IHDR chunk (bytes 16..24, big-endian), read without the
/// library's decoder.
fn png_size(path: &Path) -> (usize, usize) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[12..16], b"IHDR", "{}", path.display());
    let be = |s: &[u8]| u32::from_be_bytes([s[0], s[1], s[2], s[3]]) as usize;
    (be(&b[16..20]), be(&b[20..24]))
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let dest = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &dest);
        } else {
            std::fs::copy(entry.path(), dest).unwrap();
        }
    }
}

/// The example dataset with `processing` appended to its rig.toml, in a folder of its own.
fn with_processing(processing: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    copy_tree(&example(), dir.path());
    let rig = dir.path().join("rig.toml");
    let text = std::fs::read_to_string(&rig).unwrap();
    std::fs::write(&rig, format!("{text}\n{processing}\n")).unwrap();
    dir
}

#[test]
fn a_flow_parameter_the_images_refuse_is_the_flow_stages_error_under_the_reference_it_concerns() {
    // Windows are checked against the image only when a reference is read (the run's checks
    // before any image cannot know its size): 4096 px is larger than any camera's image here.
    let ds_dir =
        with_processing("[processing]\nflow_method = \"dic\"\n\n[processing.dic]\nwindows_px = [4096]");
    let ds = open_dataset(ds_dir.path()).unwrap();
    let opts = RunOptions::from_processing(ds.rig.rig.processing.as_ref(), &ds.rig_path).unwrap();
    let out = tempfile::tempdir().unwrap();
    let e = run(&ds, &out.path().join("out"), &opts, &Silent).unwrap_err();

    assert!(
        matches!(e.innermost(), Error::Flow(flow::Error::Param { name, .. }) if name == "windows_px"),
        "{e:?}"
    );
    let typed = e.stage_error().and_then(|s| s.downcast_ref::<flow::Error>());
    assert!(matches!(typed, Some(flow::Error::Param { .. })), "{e:?}");

    // The text: the stage with the camera and the first frame, then the stage's own words.
    let text = e.to_string();
    let expected: Vec<String> = (0..6)
        .map(|k| {
            let (w, h) = png_size(&ds_dir.path().join(format!("cam{k}/reference.png")));
            format!(
                "flow (cam{k}, frame_0001): invalid parameter windows_px: pass 0: 4096 px is not in 8..={}",
                w.min(h)
            )
        })
        .collect();
    assert!(expected.contains(&text), "{text}\nnot one of\n{expected:#?}");

    // Through a caller's own boxed error, as an application holds it.
    let boxed: Box<dyn std::error::Error + Send + Sync> = Box::new(e);
    let back = boxed.downcast_ref::<Error>().expect("the library's error");
    assert!(matches!(back.innermost(), Error::Flow(_)));
}

#[test]
fn a_stage_parameter_out_of_range_in_rig_toml_is_refused_before_any_image_under_its_dotted_key() {
    let ds_dir = with_processing("[processing.farneback]\npyr_scale = 1.5");
    let ds = open_dataset(ds_dir.path()).unwrap();
    // The flow stage's own check (0 < pyr_scale < 1), read back as rig.toml's key.
    let e = RunOptions::from_processing(ds.rig.rig.processing.as_ref(), &ds.rig_path).unwrap_err();
    assert!(matches!(&e, Error::Config { key, .. } if key == "processing.farneback.pyr_scale"), "{e:?}");
    assert_eq!(
        e.to_string(),
        format!("{}: processing.farneback.pyr_scale: 1.5 is not in (0, 1)", ds.rig_path.display())
    );
}
