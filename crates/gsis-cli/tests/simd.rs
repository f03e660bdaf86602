//! The portable and the vector copies of the hot loops agree on a real dataset (the independent
//! example): `gsis run` under `GSIS_SIMD=portable` against `GSIS_SIMD=native` in the same test,
//! so the claim of `gsis::simd` is checked whichever way the suite itself runs.

use std::path::{Path, PathBuf};
use std::process::Command;

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}

/// `gsis run` of the example into `out` with `GSIS_SIMD=simd` and the extra arguments.
fn run(simd: &str, out: &Path, extra: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_gsis"))
        .env("GSIS_SIMD", simd)
        .arg("run")
        .arg(example())
        .arg("--out")
        .arg(out)
        .args(["--no-pictures", "--quiet"])
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "GSIS_SIMD={simd}: {}", String::from_utf8_lossy(&o.stderr));
}

/// Every file under `dir`, relative to it, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v);
    v.sort();
    v
}

/// summary.json without its wall and CPU times (which differ from run to run).
fn summary(out: &Path) -> serde_json::Value {
    let mut s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    s.as_object_mut().unwrap().remove("timing_s");
    s.as_object_mut().unwrap().remove("cpu_s");
    s.as_object_mut().unwrap().remove("started_at");
    s
}

/// The values of a little-endian f32 `.npy` file (format 1.0, as gsis writes them).
fn npy_f32(path: &Path) -> Vec<f32> {
    let b = std::fs::read(path).unwrap();
    assert!(b.starts_with(b"\x93NUMPY\x01\x00"), "{}: not npy 1.0", path.display());
    let len = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = std::str::from_utf8(&b[10..10 + len]).unwrap();
    assert!(header.contains("'<f4'"), "{}: {header}", path.display());
    b[10 + len..].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
}

/// Without the pixel-scale refinement no copy uses fused multiply-adds: every output file is
/// the same to the last byte, and summary.json the same but for its timings.
#[test]
fn portable_simd_is_bit_identical_without_the_refinement() {
    let tmp = tempfile::tempdir().unwrap();
    let (native, portable) = (tmp.path().join("native"), tmp.path().join("portable"));
    run("native", &native, &["--refine", "none"]);
    run("portable", &portable, &["--refine", "none"]);
    let listed = files(&native);
    assert_eq!(listed, files(&portable));
    assert!(listed.len() >= 14, "{listed:?}");
    // summary.json (timings) and the output markers (the run's PID and time) differ by design.
    for f in listed.iter().filter(|f| !f.ends_with("summary.json") && !f.ends_with(".gsis-output.json")) {
        assert!(
            std::fs::read(native.join(f)).unwrap() == std::fs::read(portable.join(f)).unwrap(),
            "{} differs",
            f.display()
        );
    }
    assert_eq!(summary(&native), summary(&portable));
}

/// With the refinement (the default run), the only fused multiply-adds (its B-spline look-up)
/// move every array by at most `REFINE_FMA_REL` of its largest magnitude.
#[test]
fn portable_simd_matches_native_within_the_fma_tolerance() {
    let tmp = tempfile::tempdir().unwrap();
    let (native, portable) = (tmp.path().join("native"), tmp.path().join("portable"));
    run("native", &native, &[]);
    run("portable", &portable, &[]);
    let listed = files(&native);
    assert_eq!(listed, files(&portable));
    let arrays: Vec<&PathBuf> = listed.iter().filter(|f| f.extension().is_some_and(|e| e == "npy")).collect();
    assert!(arrays.len() >= 13, "{listed:?}");
    for f in arrays {
        let (a, b) = (npy_f32(&native.join(f)), npy_f32(&portable.join(f)));
        assert_eq!(a.len(), b.len(), "{}", f.display());
        let peak = a.iter().fold(0.0f64, |m, &x| m.max((x as f64).abs()));
        let diff = a.iter().zip(&b).fold(0.0f64, |m, (&x, &y)| m.max((x as f64 - y as f64).abs()));
        eprintln!("{}: max |native − portable| = {:.3e} of peak {:.3e}", f.display(), diff / peak, peak);
        assert!(diff <= gsis::simd::REFINE_FMA_REL * peak, "{}: {diff:e} of peak {peak:e}", f.display());
    }
}

/// A value of `GSIS_SIMD` other than portable or native is refused before any work, naming it.
#[test]
fn unknown_simd_value_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_gsis"))
        .env("GSIS_SIMD", "avx9")
        .arg("run")
        .arg(example())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("GSIS_SIMD") && e.contains("avx9"), "{e}");
    assert!(!out.exists());
}
