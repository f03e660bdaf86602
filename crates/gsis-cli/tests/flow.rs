//! End-to-end tests of `gsis flow` on rendered random-dot pairs with analytic truth.

use std::path::Path;
use std::process::Command;

use gsis::simulate::background::DotPattern;
use gsis::simulate::flow_cases::{errors, render_pair, Field};
use ndarray::{Array2, Array3};

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

fn write_pair(dir: &Path, field: Field) -> gsis::simulate::flow_cases::Pair {
    let pair = render_pair(field, 160, 120, &DotPattern::default(), 21);
    gsis::io::image::write_png16(&dir.join("ref.png"), &pair.reference).unwrap();
    gsis::io::image::write_png16(&dir.join("flow.png"), &pair.flow).unwrap();
    pair
}

fn read3(path: &Path) -> Array3<f32> {
    gsis::io::npy::read_npy(path).unwrap().into_dimensionality().unwrap()
}

#[test]
fn flow_writes_w_and_w_ray_of_a_translation() {
    let dir = tempfile::tempdir().unwrap();
    let pair = write_pair(dir.path(), Field::Translation { du_px: 0.7, dv_px: -1.2 });
    let out = gsis()
        .current_dir(dir.path())
        .args(["flow", "ref.png", "flow.png", "--out", "w.npy", "--ray-out", "wr.npy", "--preview", "w.png"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let w = read3(&dir.path().join("w.npy"));
    assert_eq!(w.dim(), (120, 160, 2));
    let e = errors(w.view(), pair.w.view(), 24, 0.1);
    assert!(e.mean_rel_mag < 3e-3, "{e:?}");
    let wr = read3(&dir.path().join("wr.npy"));
    assert!(errors(wr.view(), pair.w_ray.view(), 24, 0.1).mean_rel_mag < 3e-3);
    // The preview is a colour picture of |w| with axes and a colour bar around the field.
    let prev = gsis::io::image::read_rgb(&dir.path().join("w.png")).unwrap();
    let (_, h, w) = prev.dim();
    assert!(h > 120 && w > 160, "{h}×{w}");
    let coloured = (0..h * w).any(|i| {
        let (y, x) = (i / w, i % w);
        (prev[[0, y, x]] - prev[[2, y, x]]).abs() > 0.2
    });
    assert!(coloured, "the preview has no colour map");
}

#[test]
fn ray_out_is_the_refined_estimate_of_a_plume() {
    // A BOS jet: w_ray is a gradient field, which the pixel-scale refinement that `gsis run`
    // integrates recovers more closely than the inverted windowed flow.
    let dir = tempfile::tempdir().unwrap();
    let pair = write_pair(dir.path(), Field::Jet { peak_px: 2.0, sigma_px: 14.0 });
    let run = |extra: &[&str], out: &str| {
        let o = gsis()
            .current_dir(dir.path())
            .args(["flow", "ref.png", "flow.png", "--out", "w.npy", "--ray-out", out])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        errors(read3(&dir.path().join(out)).view(), pair.w_ray.view(), 24, 0.1).rms_epe_px
    };
    let refined = run(&[], "refined.npy");
    let inverted = run(&["--no-refine"], "inverted.npy");
    eprintln!("jet w_ray RMS endpoint error: refined {refined:.4} px, inverted {inverted:.4} px");
    assert!(refined < 0.02 && refined < inverted, "refined {refined}, inverted {inverted}");
}

#[test]
fn flow_dic_method_runs() {
    let dir = tempfile::tempdir().unwrap();
    let pair = write_pair(dir.path(), Field::Translation { du_px: 1.4, dv_px: 0.6 });
    let out = gsis()
        .current_dir(dir.path())
        .args(["flow", "ref.png", "flow.png", "--out", "w.npy", "--method", "dic"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let e = errors(read3(&dir.path().join("w.npy")).view(), pair.w.view(), 24, 0.1);
    assert!(e.mean_rel_mag < 1e-2, "{e:?}");
}

#[test]
fn flow_errors_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_pair(d, Field::Translation { du_px: 0.5, dv_px: 0.5 });
    gsis::io::image::write_png16(&d.join("small.png"), &Array2::from_elem((100, 160), 7.0)).unwrap();
    gsis::io::image::write_png16(&d.join("flat.png"), &Array2::from_elem((120, 160), 300.0)).unwrap();
    std::fs::write(d.join("junk.png"), b"not a png").unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["flow", "ref.png", "small.png", "--out", "w.npy"], "small.png"),
        (&["flow", "ref.png", "flat.png", "--out", "w.npy"], "flat"),
        (&["flow", "ref.png", "junk.png", "--out", "w.npy"], "junk.png"),
        (&["flow", "ref.png", "missing.png", "--out", "w.npy"], "missing.png"),
        (&["flow", "ref.png", "flow.png", "--out", "w.npy", "--method", "lucas"], "--method"),
    ];
    for (args, needle) in cases {
        let out = gsis().current_dir(d).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(needle), "{args:?}: {err}");
        assert!(!d.join("w.npy").exists(), "{args:?} left an output behind");
    }
}
