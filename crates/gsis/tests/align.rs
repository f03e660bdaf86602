//! Marker alignment against synthetic calibration images with known injected rotation, shift and
//! scale: anti-aliased marker discs on a random-dot background (docs/dataset.md section 5).

use gsis::align::{align_camera, apply_to_displacement, apply_to_displacements, fit, Alignment};
use gsis::geometry::{AlignmentSpec, Camera, MarkerColor};
use ndarray::{Array2, Array3, Axis};

const W: usize = 640;
const H: usize = 480;

fn camera() -> Camera {
    Camera {
        name: "cam3".into(),
        angle_deg: 100.0,
        focal_length_mm: 16.0,
        pixel_pitch_um: 9.82,
        distance_to_axis_mm: 1000.0,
        axis_to_background_mm: 800.0,
        principal_point_px: None,
        object_pixel_mm: None,
        z_axis_in_image: Default::default(),
        address: None,
        position_mm: None,
        look_at_mm: None,
        roll_deg: None,
    }
}

fn spec(color: MarkerColor) -> AlignmentSpec {
    AlignmentSpec { markers: 5, marker_spacing_mm: 50.0, marker_color: color }
}

/// xorshift in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The injected raw → aligned map as an [`Alignment`].
fn injected(rotation_deg: f64, scale: f64, shift_px: [f64; 2]) -> Alignment {
    let mut a = Alignment::identity(&camera(), W, H);
    a.rotation_deg = rotation_deg;
    a.scale = scale;
    a.shift_px = shift_px;
    a
}

/// Renders a calibration image: random grey dots, then `markers` discs of radius 8 px (edges
/// anti-aliased by a one-pixel coverage ramp) at the raw positions of the aligned targets.
/// `skip` leaves one marker out; `nudge` moves marker 2 by that many pixels in v.
/// Returns the image and the reference (background alone, its own noise).
fn render(
    truth: &Alignment,
    color: MarkerColor,
    seed: u64,
    skip: Option<usize>,
    nudge: f64,
) -> (Array3<f32>, Array2<f32>) {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let mut lum = ndarray::Array2::<f64>::from_elem((H, W), 0.45);
    for _ in 0..(W * H / 18) {
        let (cu, cv, a) = (rng.next() * W as f64, rng.next() * H as f64, rng.next() - 0.5);
        let (u0, v0) = (cu as i64 - 3, cv as i64 - 3);
        for v in v0.max(0)..(v0 + 7).min(H as i64) {
            for u in u0.max(0)..(u0 + 7).min(W as i64) {
                let d2 = (u as f64 - cu).powi(2) + (v as f64 - cv).powi(2);
                lum[[v as usize, u as usize]] += 0.5 * a * (-d2 / 2.0).exp();
            }
        }
    }
    let s = camera().object_pixel_mm();
    let spacing_px = 50.0 / s;
    let [uc, vc] = truth.centre_px;
    let marker_rgb: [f64; 3] = match color {
        MarkerColor::Green => [0.15, 0.65, 0.2],
        MarkerColor::Dark => [0.03, 0.03, 0.03],
        MarkerColor::Bright => [0.98, 0.98, 0.98],
    };
    let mut img = Array3::<f32>::zeros((3, H, W));
    let mut reference = Array2::<f32>::zeros((H, W));
    let centres: Vec<[f64; 2]> = (0..5)
        .filter(|&i| Some(i) != skip)
        .map(|i| {
            let mut q = [uc + (i as f64 - 2.0) * spacing_px, vc];
            if i == 2 {
                q[1] += nudge;
            }
            truth.aligned_to_raw(q)
        })
        .collect();
    let r = 8.0 * truth.scale.recip();
    for v in 0..H {
        for u in 0..W {
            let l = lum[[v, u]].clamp(0.0, 1.0);
            let mut alpha: f64 = 0.0;
            for c in &centres {
                let d = (u as f64 - c[0]).hypot(v as f64 - c[1]);
                alpha = alpha.max((r + 0.5 - d).clamp(0.0, 1.0));
            }
            for k in 0..3 {
                let noise = 0.004 * (rng.next() - 0.5);
                img[[k, v, u]] = ((1.0 - alpha) * l + alpha * marker_rgb[k] + noise) as f32;
            }
            reference[[v, u]] = (l + 0.004 * (rng.next() - 0.5)) as f32;
        }
    }
    (img, reference)
}

fn check_recovery(
    color: MarkerColor,
    with_reference: bool,
    cases: &[(f64, f64, [f64; 2])],
    tol: (f64, f64, f64),
) {
    for (k, &(rot, scale, shift)) in cases.iter().enumerate() {
        let truth = injected(rot, scale, shift);
        let (img, reference) = render(&truth, color, 11 + k as u64, None, 0.0);
        let reference = with_reference.then(|| reference.view());
        let got = align_camera(img.view(), reference, &camera(), &spec(color)).unwrap();
        let (dr, ds) = (got.rotation_deg - rot, got.scale / scale - 1.0);
        let dt = [got.shift_px[0] - shift[0], got.shift_px[1] - shift[1]];
        eprintln!(
            "{color:?} rot {rot:+.2}° scale {scale:.3} shift {shift:?}: Δrot {dr:+.4}° Δscale {:+.4} % Δshift [{:+.4}, {:+.4}] px, residual {:.4} px",
            ds * 100.0,
            dt[0],
            dt[1],
            got.marker_residual_px
        );
        assert!(dr.abs() <= tol.0, "case {k}: rotation error {dr}°");
        assert!(dt[0].abs() <= tol.1 && dt[1].abs() <= tol.1, "case {k}: shift error {dt:?} px");
        assert!(ds.abs() <= tol.2, "case {k}: scale error {ds}");
    }
}

/// The extremes of the ranges (±2°, ±10 px, ±3 %) and mixtures in between.
const CASES: [(f64, f64, [f64; 2]); 8] = [
    (0.0, 1.0, [0.0, 0.0]),
    (2.0, 1.03, [10.0, -10.0]),
    (-2.0, 0.97, [-10.0, 10.0]),
    (2.0, 0.97, [-10.0, -10.0]),
    (-2.0, 1.03, [10.0, 10.0]),
    (0.73, 1.012, [3.3, -6.7]),
    (-1.41, 0.988, [-7.9, 0.4]),
    (1.1, 1.0, [0.25, 9.6]),
];

#[test]
fn green_markers_recover_injected_similarity() {
    check_recovery(MarkerColor::Green, false, &CASES, (0.02, 0.05, 2e-4));
}

#[test]
fn dark_markers_with_reference_recover_injected_similarity() {
    check_recovery(MarkerColor::Dark, true, &CASES[..4], (0.02, 0.05, 2e-4));
}

#[test]
fn bright_markers_without_reference_are_found_less_precisely() {
    // The texture under the rim biases single-image centroids of grey markers: ~0.1 px.
    check_recovery(MarkerColor::Bright, false, &CASES[..2], (0.05, 0.3, 2e-3));
}

#[test]
fn missing_or_misplaced_markers_and_gross_misalignment_are_errors_naming_the_camera() {
    let spec = spec(MarkerColor::Green);
    let cam = camera();
    let truth = injected(0.5, 1.0, [2.0, 1.0]);
    let four = render(&truth, MarkerColor::Green, 3, Some(4), 0.0).0;
    let e = align_camera(four.view(), None, &cam, &spec).unwrap_err().to_string();
    assert!(e.contains("cam3") && e.contains("expected 5"), "{e}");
    let off_line = render(&truth, MarkerColor::Green, 4, None, 3.0).0;
    let e = align_camera(off_line.view(), None, &cam, &spec).unwrap_err().to_string();
    assert!(e.contains("cam3") && e.contains("residual"), "{e}");
    let tilted = render(&injected(50.0, 1.0, [0.0, 0.0]), MarkerColor::Green, 5, None, 0.0).0;
    let e = align_camera(tilted.view(), None, &cam, &spec).unwrap_err().to_string();
    assert!(e.contains("cam3") && e.contains("45"), "{e}");
    let scaled = render(&injected(0.0, 1.08, [0.0, 0.0]), MarkerColor::Green, 6, None, 0.0).0;
    let e = align_camera(scaled.view(), None, &cam, &spec).unwrap_err().to_string();
    assert!(e.contains("cam3") && e.contains("scale"), "{e}");
    let e = fit(&[[1.0, 2.0]; 4], &cam, W, H, &spec).unwrap_err().to_string();
    assert!(e.contains("cam3"), "{e}");
    let blank = Array3::<f32>::from_elem((3, H, W), 0.5);
    let e = align_camera(blank.view(), None, &cam, &spec).unwrap_err().to_string();
    assert!(e.contains("cam3"), "{e}");
}

#[test]
fn displacement_is_resampled_and_turned() {
    // An aligned field w_al(q) known analytically; the raw field follows from the section-5
    // relation w_al(q) = scale·R(a)·w_raw(x), q the aligned position of x.
    let truth = injected(1.7, 1.025, [-6.3, 4.1]);
    let w_al = |q: [f64; 2]| -> [f64; 2] {
        let (u, v) = (q[0] / 90.0, q[1] / 70.0);
        [0.6 * (u).sin() * (v).cos() + 0.1, -0.4 * (u * 0.7).cos() * (v * 1.3).sin()]
    };
    let (s, c) = truth.rotation_deg.to_radians().sin_cos();
    let mut raw = Array3::<f32>::zeros((H, W, 2));
    for v in 0..H {
        for u in 0..W {
            let q = truth.raw_to_aligned([u as f64, v as f64]);
            let [a, b] = w_al(q);
            // w_raw = R(−a)·w_al/scale
            raw[[v, u, 0]] = ((c * a + s * b) / truth.scale) as f32;
            raw[[v, u, 1]] = ((-s * a + c * b) / truth.scale) as f32;
        }
    }
    let out = apply_to_displacement(raw.view(), &truth).unwrap();
    let mut worst: f64 = 0.0;
    for v in 20..H - 20 {
        for u in 20..W - 20 {
            let [a, b] = w_al([u as f64, v as f64]);
            worst = worst.max((out[[v, u, 0]] as f64 - a).abs()).max((out[[v, u, 1]] as f64 - b).abs());
        }
    }
    // Bilinear interpolation error of this field: ≤ h²/8·max|w''| ≈ 1e-5 px.
    assert!(worst < 1e-4, "worst aligned-displacement error {worst} px");
    assert!(apply_to_displacement(raw.index_axis(Axis(2), 0).insert_axis(Axis(2)).view(), &truth).is_err());
    // Two fields in one pass: each as if alone; a second field of another size is refused.
    let doubled = raw.mapv(|x| 2.0 * x);
    let both = apply_to_displacements(&[raw.view(), doubled.view()], &truth).unwrap();
    assert_eq!(both[0], out);
    assert_eq!(both[1], apply_to_displacement(doubled.view(), &truth).unwrap());
    let smaller = raw.slice(ndarray::s![1.., .., ..]).to_owned();
    assert!(apply_to_displacements(&[raw.view(), smaller.view()], &truth).is_err());
}

#[test]
fn alignment_serialises_with_the_contract_keys() {
    let a = injected(0.1, 1.0, [0.2, -1.0]);
    let json = serde_json::to_value(&a).unwrap();
    for key in ["camera", "rotation_deg", "scale", "shift_px", "marker_residual_px"] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    assert_eq!(json["camera"], "cam3");
}
