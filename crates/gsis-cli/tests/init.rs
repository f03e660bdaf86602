//! `gsis init`: the template parses as the contract's rig.toml with no unknown key, names
//! every key of docs/dataset.md section 4, a run of the dataset it starts fails only for the
//! missing images, and nothing that exists is ever replaced.

use std::path::Path;
use std::process::Command;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

/// Every key of rig.toml in docs/dataset.md section 4 (read by hand from the contract).
const CONTRACT_KEYS: &[&str] = &[
    "model",
    "wavelength_nm",
    "temperature_c",
    "pressure_pa",
    "relative_humidity",
    "gladstone_dale_m3_per_kg",
    "gas",
    "diameter_mm",
    "voxel_mm",
    "z_range_mm",
    "markers",
    "marker_spacing_mm",
    "marker_color",
    "name",
    "angle_deg",
    "focal_length_mm",
    "pixel_pitch_um",
    "distance_to_axis_mm",
    "axis_to_background_mm",
    "principal_point_px",
    "object_pixel_mm",
    "z_axis_in_image",
    "address",
    "origin_mm",
    "direction",
];

#[test]
fn template_parses_names_every_key_and_a_run_wants_only_images() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("my-rig");
    let o = gsis().arg("init").arg(&ds).args(["--cameras", "4", "-q"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "-q prints nothing");
    for k in 0..4 {
        assert!(ds.join(format!("cam{k}")).is_dir(), "cam{k}/");
    }
    let text = std::fs::read_to_string(ds.join("rig.toml")).unwrap();
    let loaded = gsis::io::rig::load_rig(&ds.join("rig.toml")).unwrap();
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    assert_eq!(loaded.rig.cameras.len(), 4);
    let angles: Vec<f64> = loaded.rig.cameras.iter().map(|c| c.angle_deg).collect();
    assert_eq!(angles, vec![0.0, 45.0, 90.0, 135.0]);
    // The defaults it states are the ones the reader applies.
    assert_eq!(loaded.rig.ambient.temperature_c, 20.0);
    assert_eq!(loaded.rig.ambient.pressure_pa, 101_325.0);
    for key in CONTRACT_KEYS {
        assert!(
            text.lines().any(|l| l.trim_start_matches(['#', ' ']).starts_with(&format!("{key} ="))),
            "rig.toml template lacks `{key}`"
        );
    }
    // Every commented-out key, uncommented, still parses without unknown keys.
    let uncommented: String = text
        .lines()
        .map(|l| {
            let t = l.trim_start_matches("# ");
            if t.starts_with('[') || t.contains(" = ") {
                t.to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let all = gsis::io::rig::parse_rig(&uncommented, Path::new("uncommented.toml")).unwrap();
    assert!(all.warnings.is_empty(), "{:?}", all.warnings);
    assert!(all.rig.alignment.is_some() && all.rig.beams.len() == 1);

    // A run fails for the missing images only, naming a camera folder, not a key of rig.toml.
    let o = gsis().arg("run").arg(&ds).arg("-q").output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("cam0") && e.contains("reference"), "{e}");
    assert!(!e.contains("rig.toml"), "the template itself is at fault: {e}");
}

#[test]
fn init_never_replaces_a_file() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    std::fs::create_dir_all(ds.join("cam0")).unwrap();
    std::fs::write(ds.join("rig.toml"), "# mine\n").unwrap();
    std::fs::write(ds.join("cam0/reference.png"), b"not touched").unwrap();
    let o = gsis().arg("init").arg(&ds).output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("rig.toml") && e.contains("already exists"), "{e}");
    assert_eq!(std::fs::read_to_string(ds.join("rig.toml")).unwrap(), "# mine\n");
    assert_eq!(std::fs::read(ds.join("cam0/reference.png")).unwrap(), b"not touched");
    assert!(!ds.join("cam1").exists(), "nothing is made when rig.toml is refused");
    // A folder of images without rig.toml is started, its files kept.
    std::fs::remove_file(ds.join("rig.toml")).unwrap();
    let o = gsis().arg("init").arg(&ds).args(["--cameras", "2", "-q"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(ds.join("cam0/reference.png")).unwrap(), b"not touched");
    assert!(ds.join("cam1").is_dir());
}
