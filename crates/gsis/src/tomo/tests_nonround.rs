//! Slice-level harness on exact sinograms (issue 24): round and non-round phantoms at the lab's
//! scale, six views over 40–140°, scored against the phantoms' own values and line integrals.

use ndarray::Array2;

use super::phantom::{add_white_noise, Blob, Phantom};
use super::*;

/// The lab's slice: a 60 mm disc of 120 voxels, 160 bins of the cameras' 0.6083 mm.
pub(crate) fn lab_geometry(angles: Vec<f64>) -> Geometry {
    Geometry::new(angles, 160, 0.6083, 120, 0.5, 60.0).unwrap()
}

pub(crate) fn six_views() -> Vec<f64> {
    vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0]
}

/// Round phantoms of the lab: the 22 mm pipe off the axis and a Gaussian jet.
pub(crate) fn round() -> Vec<(&'static str, Phantom)> {
    vec![
        (
            "round-pipe",
            Phantom { blobs: vec![Blob::Disc { x_mm: 2.0, y_mm: -1.5, radius_mm: 11.0, amp_kg_m3: 0.59 }] },
        ),
        (
            "round-gauss",
            Phantom { blobs: vec![Blob::Gaussian { x_mm: -1.0, y_mm: 1.0, sigma_mm: 5.0, amp_kg_m3: 0.6 }] },
        ),
    ]
}

/// Scores of one reconstructed slice against its phantom.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Score {
    pub rel_l2: f64,
    /// Half-maximum diameter error, relative.
    pub diameter_rel: f64,
    /// Distance between the mass centroids, mm.
    pub centre_mm: f64,
    /// Path length error of the beams along X and along Y through the true centroid, relative.
    pub path_rel: [f64; 2],
}

/// Mass centroid of a slice, mm.
fn centroid(x: &Array2<f32>, g: &Geometry) -> [f64; 2] {
    let (mut m, mut mx, mut my) = (0.0, 0.0, 0.0);
    for ((iy, ix), &v) in x.indexed_iter() {
        let v = v as f64;
        m += v;
        mx += v * g.coord_mm(ix);
        my += v * g.coord_mm(iy);
    }
    [mx / m, my / m]
}

/// Length (mm) of the line `p0 + s·dir` (|s| ≤ 30 mm) where `f ≥ ½·peak`, sampled every 0.01 mm.
fn chord_mm(f: &dyn Fn(f64, f64) -> f64, peak: f64, p0: [f64; 2], dir: [f64; 2]) -> f64 {
    let ds = 0.01;
    (0..6000)
        .filter(|&i| {
            let s = -30.0 + (i as f64 + 0.5) * ds;
            f(p0[0] + s * dir[0], p0[1] + s * dir[1]) >= 0.5 * peak
        })
        .count() as f64
        * ds
}

/// Bilinear value of a slice at `(x, y)` mm.
fn bilinear(a: &Array2<f32>, g: &Geometry, x: f64, y: f64) -> f64 {
    let n = g.n;
    let half = (n as f64 - 1.0) / 2.0;
    let (fx, fy) = (x / g.voxel_mm + half, y / g.voxel_mm + half);
    if fx < 0.0 || fy < 0.0 || fx > (n - 1) as f64 || fy > (n - 1) as f64 {
        return 0.0;
    }
    let (ix, iy) = ((fx as usize).min(n - 2), (fy as usize).min(n - 2));
    let (ax, ay) = (fx - ix as f64, fy - iy as f64);
    let at = |r: usize, c: usize| a[[r, c]] as f64;
    (1.0 - ay) * ((1.0 - ax) * at(iy, ix) + ax * at(iy, ix + 1))
        + ay * ((1.0 - ax) * at(iy + 1, ix) + ax * at(iy + 1, ix + 1))
}

pub(crate) fn score(rec: &Array2<f32>, ph: &Phantom, g: &Geometry) -> Score {
    let truth = ph.sample(g, 4);
    let rel_l2 = super::tests::rel_l2(rec, &truth);
    let d_true = super::tests::half_max_diameter_mm(&truth, g.voxel_mm);
    let d_rec = super::tests::half_max_diameter_mm(rec, g.voxel_mm);
    let (ct, cr) = (centroid(&truth, g), centroid(rec, g));
    let peak_true = truth.iter().fold(0.0f32, |a, &b| a.max(b)) as f64;
    let peak_rec = rec.iter().fold(0.0f32, |a, &b| a.max(b)) as f64;
    let ftrue = |x: f64, y: f64| ph.value(x, y);
    let frec = |x: f64, y: f64| bilinear(rec, g, x, y);
    let mut path_rel = [0.0; 2];
    for (i, dir) in [[1.0, 0.0], [0.0, 1.0]].into_iter().enumerate() {
        let lt = chord_mm(&ftrue, peak_true, ct, dir);
        let lr = chord_mm(&frec, peak_rec, ct, dir);
        // A beam through the centroid of two blobs may miss both: no relative error then.
        path_rel[i] = if lt > 1.0 { lr / lt - 1.0 } else { 0.0 };
    }
    Score {
        rel_l2,
        diameter_rel: d_rec / d_true - 1.0,
        centre_mm: ((ct[0] - cr[0]).powi(2) + (ct[1] - cr[1]).powi(2)).sqrt(),
        path_rel,
    }
}

pub(crate) fn sinogram(ph: &Phantom, g: &Geometry, noise: f64, seed: u64) -> Array2<f32> {
    let mut s = ph.sinogram_kg_m2(g);
    if noise > 0.0 {
        add_white_noise(&mut s, noise, seed);
    }
    s
}

fn all_phantoms() -> Vec<(&'static str, Phantom)> {
    let mut v = round();
    v.extend(Phantom::non_round());
    v
}

#[test]
#[ignore = "prints the table of issue 24's slice harness"]
fn slice_harness_table() {
    let g = lab_geometry(six_views());
    let configs: Vec<(&str, Params)> = {
        let mut nofill = Params::default();
        nofill.tv.fill_gap_deg = 0.0;
        let mut linear = Params::default();
        linear.tv.fill_mode = FillMode::Linear;
        linear.tv.fill_check_rel = 0.0;
        let mut stretch = auto();
        stretch.tv.fill_check_rel = 0.0;
        let mut long = nofill.clone();
        long.tv.coarse_iterations = 300;
        long.tv.fine_iterations = 40;
        let mut low = nofill.clone();
        low.tv.lambda_rel = 0.005;
        let mut high = nofill.clone();
        high.tv.lambda_rel = 0.05;
        vec![
            ("nofill", nofill),
            ("long", long),
            ("lowlam", low),
            ("highlam", high),
            ("stretch", stretch),
            ("linear", linear),
            ("auto", auto()),
        ]
    };
    for noise in [0.0, 0.01] {
        for (name, ph) in all_phantoms() {
            let s = sinogram(&ph, &g, noise, 7);
            let st = s.view().insert_axis(ndarray::Axis(0));
            let cl = check_fill(st, &g, &TvParams { fill_mode: FillMode::Linear, ..TvParams::default() });
            let cs = check_fill(st, &g, &TvParams::auto_fill());
            let mut line = format!(
                "noise {noise:.2} {name:14} holdout lin {:.3} str {:.3} (noise {:.3}) |",
                cl.holdout_error_rel, cs.holdout_error_rel, cs.noise_rel
            );
            for (cname, p) in &configs {
                let rec = reconstruct(s.view(), &g, Method::Tv, p).unwrap();
                let sc = score(&rec, &ph, &g);
                line += &format!(
                    " {cname}: L2 {:.3} d {:+.3} c {:.2} p {:+.3}/{:+.3} |",
                    sc.rel_l2, sc.diameter_rel, sc.centre_mm, sc.path_rel[0], sc.path_rel[1]
                );
            }
            eprintln!("{line}");
        }
    }
}

fn phantom(name: &str) -> Phantom {
    all_phantoms().into_iter().find(|p| p.0 == name).unwrap().1
}

#[test]
fn elliptic_line_integrals_match_a_quadrature_of_the_values() {
    // The ellipse's exact chords and Gaussian projections against a sum of its own values
    // along each ray (0.005 mm steps).
    for name in ["sharp-ellipse", "elongated", "kidney"] {
        let ph = phantom(name);
        for (theta, t) in [(40.0, 1.0), (100.0, -4.0), (140.0, 6.5)] {
            let (s, c) = f64::to_radians(theta).sin_cos();
            let ds = 0.005;
            let sum: f64 = (0..16000)
                .map(|i| {
                    let l = -40.0 + (i as f64 + 0.5) * ds;
                    // Point at projection t, distance l along the ray direction −(cos, sin).
                    ph.value(-t * s - l * c, t * c - l * s) * ds
                })
                .sum();
            let exact = ph.line_integral(theta, t);
            assert!(
                (sum - exact).abs() <= 2e-3 * exact.abs().max(1e-3),
                "{name} θ {theta} t {t}: {sum} vs {exact}"
            );
        }
    }
}

#[test]
fn stretched_fill_predicts_round_and_elliptic_views_and_not_two_blobs() {
    // Exact sinograms: the hold-out test of the wedge fill (each view bounding the wedge
    // predicted from the rest) is at the level of interpolation error for round and elliptic
    // slices with the stretched fill, far above it for two blobs and puffs; the linear fill
    // of the paper fails on ellipses too.
    let g = lab_geometry(six_views());
    let check = |name: &str, mode: FillMode| {
        let s = phantom(name).sinogram_kg_m2(&g);
        let p = TvParams { fill_mode: mode, ..TvParams::auto_fill() };
        check_fill(s.view().insert_axis(ndarray::Axis(0)), &g, &p).holdout_error_rel
    };
    for name in ["round-pipe", "round-gauss", "sharp-ellipse", "elongated"] {
        let e = check(name, FillMode::Stretch);
        assert!(e < 0.02, "{name}: stretched hold-out error {e}");
    }
    for name in ["sharp-ellipse", "elongated"] {
        let e = check(name, FillMode::Linear);
        assert!(e > 0.2, "{name}: linear hold-out error {e}");
    }
    for name in ["two-tailpipes", "two-blobs", "puffs"] {
        let e = check(name, FillMode::Stretch);
        assert!(e > 0.1, "{name}: stretched hold-out error {e}");
    }
}

/// Tomography parameters with the data-decided wedge fill ([`TvParams::auto_fill`]).
fn auto() -> Params {
    Params { tv: TvParams::auto_fill(), ..Params::default() }
}

#[test]
fn auto_fill_holds_for_round_and_non_round_slices() {
    // Issue 24 on exact sinograms, six views over 40–140°: the round slices keep today's
    // accuracy (the linear fill's: 0.076 for the sharp pipe, 0.022 for the Gaussian), the
    // non-round ones reach a relative L2 of 0.15 at most and two blobs keep their centre of
    // mass within 1 mm.
    let g = lab_geometry(six_views());
    let today = { Params::default() };
    for (name, ph) in round() {
        let s = ph.sinogram_kg_m2(&g);
        let now = score(&reconstruct(s.view(), &g, Method::Tv, &auto()).unwrap(), &ph, &g);
        let before = score(&reconstruct(s.view(), &g, Method::Tv, &today).unwrap(), &ph, &g);
        assert!(now.rel_l2 <= before.rel_l2 + 1e-3, "{name}: {} against {}", now.rel_l2, before.rel_l2);
        assert!(now.path_rel.iter().all(|p| p.abs() < 0.015), "{name}: {:?}", now.path_rel);
    }
    for name in ["sharp-ellipse", "elongated", "two-blobs", "kidney", "puffs"] {
        let ph = phantom(name);
        let s = ph.sinogram_kg_m2(&g);
        let sc = score(&reconstruct(s.view(), &g, Method::Tv, &auto()).unwrap(), &ph, &g);
        assert!(sc.rel_l2 <= 0.15, "{name}: relative L2 {}", sc.rel_l2);
        if name == "two-blobs" {
            assert!(sc.centre_mm <= 1.0, "two blobs: centre {} mm off", sc.centre_mm);
        }
    }
}
