//! Accuracy of the displacement estimators against the analytic truth of rendered random-dot
//! pairs (small images here; the 640×480 figures are in `BENCHMARKS.md`, Displacement).

use ndarray::Array2;

use super::cases::{errors, render_pair, Field, Pair};
use super::*;
use crate::simulate::background::DotPattern;

const W: usize = 192;
const H: usize = 144;

fn pair(field: Field, pattern: &DotPattern, seed: u64) -> Pair {
    render_pair(field, W, H, pattern, seed)
}

/// 8-bit images with 2 counts rms noise (issue 3's noisy case).
fn noisy_eight_bit() -> DotPattern {
    DotPattern { bits: 8, noise_rms_counts: 2.0, ..Default::default() }
}

fn run(p: &Pair, m: &Method) -> Array3<f32> {
    displacement(p.reference.view(), p.flow.view(), m).expect("flow")
}

#[test]
fn oblique_subpixel_translation() {
    let p = pair(Field::Translation { du_px: 1.3, dv_px: -0.7 }, &DotPattern::default(), 11);
    let e = errors(run(&p, &Method::default()).view(), p.w.view(), 24, 0.1);
    // 640×480 benchmark: 0.06 %.
    assert!(e.mean_rel_mag < 3e-3 && e.rms_epe_px < 0.006, "{e:?}");
}

#[test]
fn larger_translation_through_the_pyramid() {
    let p = pair(Field::Translation { du_px: -4.1, dv_px: 2.3 }, &DotPattern::default(), 12);
    let e = errors(run(&p, &Method::default()).view(), p.w.view(), 24, 0.1);
    assert!(e.mean_rel_mag < 2e-3, "{e:?}");
}

#[test]
fn rotation_half_degree() {
    let p = pair(Field::Rotation { deg: 0.5 }, &DotPattern::default(), 13);
    let e = errors(run(&p, &Method::default()).view(), p.w.view(), 24, 0.1);
    assert!(e.mean_rel_mag < 5e-3, "{e:?}");
}

#[test]
fn plume_jet_and_its_ray_displacement() {
    let p = pair(Field::Jet { peak_px: 2.0, sigma_px: 20.0 }, &DotPattern::default(), 14);
    let m = Method::default();
    let w = run(&p, &m);
    let e = errors(w.view(), p.w.view(), 24, 0.1);
    // 640×480, σ = 24 px: 0.003 px; here (192×144, the jet covers the frame) 0.0094 px.
    assert!(e.rms_epe_px < 0.01, "w: {e:?}");
    // w and w_ray differ by up to ~0.3 px here: the ray field must match its own truth.
    let gap = errors(p.w.view(), p.w_ray.view(), 24, 0.1);
    assert!(gap.max_epe_px > 0.1, "test field too gentle: {gap:?}");
    let r = ray_from_measured(&w);
    let e = errors(r.view(), p.w_ray.view(), 24, 0.1);
    // 0.0095 px.
    assert!(e.rms_epe_px < 0.01, "w_ray: {e:?}");
    let direct = ray_displacement(p.reference.view(), p.flow.view(), &m).unwrap();
    assert_eq!(direct, r);
}

#[test]
fn noisy_eight_bit_pair() {
    let pat = noisy_eight_bit();
    let p = pair(Field::Translation { du_px: 0.8, dv_px: 0.45 }, &pat, 15);
    let e = errors(run(&p, &Method::default()).view(), p.w.view(), 24, 0.1);
    // 0.0034 px here (0.0022 px on the 640×480 benchmark's (1.3, −0.7) px pair); the issue's
    // figure for noisy pairs is 0.008 px.
    assert!(e.rms_epe_px < 0.008, "{e:?}");
}

/// Issue 3's figure at its own size: a 640×480 BOS jet (peak 2 px) on 8-bit images with 2 counts
/// rms noise, RMS endpoint error ≤ 0.008 px: the noise left after the windowed fit is what the
/// smoothing along the plume's axis and the RMS gate take out.
#[test]
fn noisy_jet_full_size() {
    let pat = noisy_eight_bit();
    let p = render_pair(Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, 640, 480, &pat, 111);
    let e = errors(run(&p, &Method::default()).view(), p.w.view(), 32, 0.1);
    assert!(e.rms_epe_px <= 0.008, "{e:?}");
}

#[test]
fn opencv_setting_is_accurate_too() {
    let p = pair(Field::Translation { du_px: 0.6, dv_px: 0.35 }, &DotPattern::default(), 16);
    let m = Method::Farneback(FarnebackParams { levels: 2, ..FarnebackParams::opencv() });
    let e = errors(run(&p, &m).view(), p.w.view(), 32, 0.1);
    assert!(e.mean_rel_mag < 1e-2, "{e:?}");
    // Bilinear look-up (OpenCV's) is measurably more biased than the B-spline one.
    let lin =
        Method::Farneback(FarnebackParams { levels: 2, interp: Interp::Linear, ..FarnebackParams::opencv() });
    let el = errors(run(&p, &lin).view(), p.w.view(), 32, 0.1);
    assert!(el.rel_mean_mag > 2.0 * e.rel_mean_mag, "linear {el:?} vs spline {e:?}");
}

#[test]
fn truth_of_a_rotation_is_analytic() {
    // The fixed point w(q) = w_ray(q + w(q)) must be R(θ)(q − c) + c − q.
    let f = Field::Rotation { deg: 0.8 };
    let (s, c) = 0.8f64.to_radians().sin_cos();
    for (u, v) in [(0.0, 0.0), (150.0, 20.0), (37.5, 140.0)] {
        let (x, y) = (u - (W as f64 - 1.0) / 2.0, v - (H as f64 - 1.0) / 2.0);
        let want = [c * x - s * y - x, s * x + c * y - y];
        let got = f.w(u, v, W, H);
        assert!((got[0] - want[0]).abs() < 1e-10 && (got[1] - want[1]).abs() < 1e-10);
    }
}

#[test]
fn bad_pairs_are_errors() {
    let a = Array2::<f32>::from_shape_fn((40, 50), |(v, u)| ((u * 7 + v * 13) % 11) as f32);
    let b = Array2::<f32>::zeros((40, 51));
    let m = Method::default();
    assert!(matches!(displacement(a.view(), b.view(), &m), Err(Error::Shape { .. })));
    let flat = Array2::<f32>::from_elem((40, 50), 100.0);
    assert!(matches!(displacement(a.view(), flat.view(), &m), Err(Error::Param { .. })));
    let mut nan = a.clone();
    nan[[3, 3]] = f32::NAN;
    assert!(matches!(displacement(nan.view(), a.view(), &m), Err(Error::Param { .. })));
    let tiny = Array2::<f32>::zeros((8, 8));
    assert!(matches!(displacement(tiny.view(), tiny.view(), &m), Err(Error::Shape { .. })));
    let even = Method::Farneback(FarnebackParams { winsize: 20, ..Default::default() });
    assert!(
        matches!(displacement(a.view(), a.view(), &even), Err(Error::Param { name, .. }) if name == "winsize")
    );
}

#[test]
fn method_names() {
    assert_eq!("farneback".parse::<Method>().unwrap().name(), "farneback");
    assert_eq!("DIC".parse::<Method>().unwrap().name(), "dic");
    assert!("lucas".parse::<Method>().is_err());
    assert_eq!(Method::default().name(), "farneback");
}

#[test]
fn dic_translation_rotation_and_quality() {
    let dic = Method::Dic(DicParams { windows_px: vec![32, 16, 16], ..Default::default() });
    let p = pair(Field::Translation { du_px: 1.3, dv_px: -0.7 }, &DotPattern::default(), 17);
    let e = errors(run(&p, &dic).view(), p.w.view(), 24, 0.1);
    // 640×480 benchmark: 0.14 % (the paper's DIC: 1.9 %).
    assert!(e.mean_rel_mag < 5e-3, "{e:?}");
    let p = pair(Field::Rotation { deg: 1.0 }, &DotPattern::default(), 18);
    let e = errors(run(&p, &dic).view(), p.w.view(), 24, 0.1);
    assert!(e.mean_rel_mag < 1e-2, "{e:?}");
    // A textured pair correlates with a clear single peak.
    let (a, b) = super::prepare(p.reference.view(), p.flow.view()).unwrap();
    let r = dic::dic(&a, &b, &DicParams::default()).unwrap();
    let mut q = r.quality.data.clone();
    q.sort_by(f32::total_cmp);
    assert!(q[q.len() / 2] > 1.5, "median peak ratio {}", q[q.len() / 2]);
}

#[test]
fn dic_rejects_bad_windows() {
    let p = pair(Field::Translation { du_px: 0.5, dv_px: 0.5 }, &DotPattern::default(), 19);
    for windows_px in [vec![], vec![4], vec![16, 32], vec![400]] {
        let m = Method::Dic(DicParams { windows_px, ..Default::default() });
        assert!(matches!(run_err(&p, &m), Error::Param { .. }));
    }
}

fn run_err(p: &Pair, m: &Method) -> Error {
    displacement(p.reference.view(), p.flow.view(), m).unwrap_err()
}

#[test]
fn tiny_and_odd_sizes_run() {
    // Windows larger than the image, no coarse level, odd sizes, smoothing grids of 2–3 px:
    // results, not panics.
    for (w, h) in [(16, 16), (23, 17), (17, 23), (40, 16), (70, 33)] {
        let p = render_pair(Field::Translation { du_px: 0.4, dv_px: 0.3 }, w, h, &DotPattern::default(), 20);
        let f = run(&p, &Method::default());
        assert_eq!(f.dim(), (h, w, 2));
        assert!(f.iter().all(|x| x.is_finite()));
        let d = displacement(p.reference.view(), p.flow.view(), &Method::Dic(DicParams::default()));
        assert!(matches!(d, Err(Error::Param { .. })) || h >= 64);
    }
}

#[test]
fn reused_working_planes_do_not_change_results() {
    // Calls reuse the working planes of earlier ones (a pool): alternating flow images, a
    // clone of the prepared reference, other sizes in between and concurrent calls give the
    // bits a fresh call gives.
    let a = pair(Field::Translation { du_px: 0.7, dv_px: -0.4 }, &DotPattern::default(), 31);
    let b = pair(Field::Jet { peak_px: 1.5, sigma_px: 12.0 }, &DotPattern::default(), 31);
    let m = Method::default();
    let r = Reference::new(a.reference.view(), &m).expect("reference");
    let (fa, fb) = (run(&a, &m), displacement(a.reference.view(), b.flow.view(), &m).expect("flow"));
    for _ in 0..2 {
        assert_eq!(r.displacement(a.flow.view()).expect("flow"), fa);
        assert_eq!(r.displacement(b.flow.view()).expect("flow"), fb);
    }
    assert_eq!(r.clone().displacement(b.flow.view()).expect("flow"), fb);
    let small =
        render_pair(Field::Translation { du_px: 0.3, dv_px: 0.2 }, 70, 50, &DotPattern::default(), 32);
    run(&small, &m);
    assert_eq!(r.displacement(a.flow.view()).expect("flow"), fa);
    // Concurrent calls on one reference (one finds the planes taken and grows its own).
    let (x, y) = rayon::join(|| r.displacement(a.flow.view()), || r.displacement(b.flow.view()));
    assert_eq!((x.expect("flow"), y.expect("flow")), (fa, fb));
}
