//! End-to-end tests of `gsis tomo` (docs/dataset.md section 7).

use std::process::Command;

use gsis::simulate::slice_phantom::Phantom;
use gsis::tomo::Geometry;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

const ANGLES: &str = "40,60,80,100,120,140";

#[test]
fn tomo_reconstructs_a_pipe_from_six_views() {
    let dir = tempfile::tempdir().unwrap();
    let angles: Vec<f64> = ANGLES.split(',').map(|a| a.parse().unwrap()).collect();
    // 120 bins of 0.5 mm: D = 60 mm and N = 120 by default.
    let g = Geometry::new(angles, 120, 0.5, 120, 0.5, 60.0).unwrap();
    let ph = Phantom::pipe();
    let sino_path = dir.path().join("sino.npy");
    gsis::io::npy::write_npy(&sino_path, &ph.sinogram_kg_m2(&g)).unwrap();
    let out = dir.path().join("slice.npy");
    let run = gsis()
        .args(["tomo", sino_path.to_str().unwrap(), "--angles-deg", ANGLES, "--pixel-mm", "0.5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let slice = gsis::io::npy::read_npy(&out).unwrap();
    assert_eq!(slice.shape(), &[120, 120]);
    let truth = ph.sample(&g, 4);
    let num: f64 = slice.iter().zip(truth.iter()).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum();
    let den: f64 = truth.iter().map(|b| (*b as f64).powi(2)).sum();
    assert!((num / den).sqrt() < 0.15, "relative L2 {}", (num / den).sqrt());

    // --n and --diameter-mm set the grid; other methods by name.
    let out2 = dir.path().join("slice2.npy");
    let run = gsis()
        .args(["tomo", sino_path.to_str().unwrap(), "--angles-deg", ANGLES, "--pixel-mm", "0.5"])
        .args(["--diameter-mm", "50", "--n", "80", "--method", "sart", "--out"])
        .arg(&out2)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert_eq!(gsis::io::npy::read_npy(&out2).unwrap().shape(), &[80, 80]);
}

#[test]
fn tomo_errors_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let sino = dir.path().join("sino.npy");
    gsis::io::npy::write_npy(&sino, &ndarray::Array2::<f32>::zeros((5, 40))).unwrap();
    let cube = dir.path().join("cube.npy");
    gsis::io::npy::write_npy(&cube, &ndarray::Array3::<f32>::zeros((2, 6, 40))).unwrap();
    let out = dir.path().join("out.npy");
    let cases: [(&std::path::Path, &[&str], &str); 4] = [
        (&sino, &["--angles-deg", ANGLES, "--pixel-mm", "0.5"], "--angles-deg"),
        (&cube, &["--angles-deg", ANGLES, "--pixel-mm", "0.5"], "cube.npy"),
        (&sino, &["--angles-deg", "1,2,3,4,5", "--pixel-mm", "0.5", "--method", "magic"], "--method"),
        (&sino, &["--angles-deg", "1,2,3,4,5", "--pixel-mm", "-1"], "--pixel-mm"),
    ];
    for (file, args, needle) in cases {
        let run = gsis().arg("tomo").arg(file).args(args).arg("--out").arg(&out).output().unwrap();
        assert!(!run.status.success());
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(err.contains(needle), "expected {needle:?} in: {err}");
        assert!(!out.exists(), "no output on failure");
    }
    let missing = gsis()
        .args(["tomo", "nope.npy", "--angles-deg", ANGLES, "--pixel-mm", "1", "--out"])
        .arg(&out)
        .output();
    let missing = missing.unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.npy"));
}
