//! Tests of the frame and beam figures against analytic chords and the independent truth of
//! `data/lab-pipe-independent`.

use ndarray::{Array3, Ix3};

use super::*;

fn grid(n: usize, h: f64, z0: f64, dz: f64, nz: usize) -> Grid {
    Grid { voxel_mm: h, n, diameter_mm: n as f64 * h, z0_mm: z0, dz_mm: dz, nz }
}

/// Partial-volume (area fraction by 8×8 supersampling) top-hat cylinder along Z, radii
/// `r_in..r_out` around `(x0, y0)`, the same in every slice.
fn cylinder(g: &Grid, x0: f64, y0: f64, r_in: f64, r_out: f64, amp: f32) -> Array3<f32> {
    let s = 8;
    let slice = ndarray::Array2::from_shape_fn((g.n, g.n), |(iy, ix)| {
        let mut k = 0;
        for a in 0..s {
            for b in 0..s {
                let x = g.coord_mm(ix) + ((a as f64 + 0.5) / s as f64 - 0.5) * g.voxel_mm - x0;
                let y = g.coord_mm(iy) + ((b as f64 + 0.5) / s as f64 - 0.5) * g.voxel_mm - y0;
                let r2 = x * x + y * y;
                if r2 <= r_out * r_out && r2 >= r_in * r_in {
                    k += 1;
                }
            }
        }
        amp * k as f32 / (s * s) as f32
    });
    Array3::from_shape_fn((g.nz, g.n, g.n), |(_, iy, ix)| slice[[iy, ix]])
}

fn beam(origin: [f64; 3], dir: [f64; 3]) -> Beam {
    Beam { name: "b".into(), origin_mm: origin, direction: dir }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn beam_chords_through_a_top_hat_cylinder() {
    let g = grid(100, 0.5, -2.0, 1.0, 5);
    let (r, amp) = (11.0, 0.6f32);
    let v = cylinder(&g, 0.0, 0.0, 0.0, r, amp);
    let beams: Vec<Beam> = [0.0, 3.0, 7.0].iter().map(|&b| beam([-500.0, b, 0.3], [2.0, 0.0, 0.0])).collect();
    let f = frame_figures(v.view(), &g, &beams, 0.5, 1.1359).unwrap();
    assert_eq!(f.slices.len(), 5);
    assert!((f.peak_density_kg_m3.unwrap() - 1.7359).abs() < 1e-6);
    for (bf, b) in f.beams.iter().zip([0.0, 3.0, 7.0f64]) {
        let chord = 2.0 * (r * r - b * b).sqrt();
        assert!(rel(bf.path_length_mm, chord) < 0.005, "b {b}: path {} vs {chord}", bf.path_length_mm);
        let col = amp as f64 * chord * 1e-3;
        assert!(rel(bf.column_density_kg_m2, col) < 0.005, "b {b}: column {}", bf.column_density_kg_m2);
        let half = 0.5 * chord;
        let (e, x) = (bf.entry_mm.unwrap(), bf.exit_mm.unwrap());
        assert!((e[0] + half).abs() < 0.05 && (x[0] - half).abs() < 0.05, "{e:?} {x:?}");
        assert!((e[1] - b).abs() < 1e-9 && (e[2] - 0.3).abs() < 1e-9);
        assert!(rel(bf.equivalent_path_length_mm.unwrap(), chord) < 0.005);
        assert!(rel(bf.mean_delta_density_kg_m3.unwrap(), amp as f64) < 0.005);
        assert!((bf.volume_length_mm - 50.0 * (1.0 - (b / 25.0).powi(2)).sqrt()).abs() < 1e-9);
    }
}

#[test]
fn oblique_and_axial_beams() {
    let g = grid(80, 0.5, -10.0, 1.0, 21);
    let (r, amp) = (8.0, 0.4f32);
    let v = cylinder(&g, 0.0, 0.0, 0.0, r, amp);
    let a = 30f64.to_radians();
    let beams = vec![
        beam([-100.0 * a.cos(), 0.0, -100.0 * a.sin()], [a.cos(), 0.0, a.sin()]),
        // Oblique in the XY plane too: the chord of a tilted line through the axis.
        beam([0.0, 0.0, 0.0], [a.cos() * 0.6, a.cos() * 0.8, a.sin()]),
        beam([0.0, 0.0, -100.0], [0.0, 0.0, 1.0]),
    ];
    let f = frame_figures(v.view(), &g, &beams, 0.5, 1.2).unwrap();
    let chord = 2.0 * r / a.cos();
    let b0 = &f.beams[0];
    assert!(rel(b0.path_length_mm, chord) < 0.005, "{}", b0.path_length_mm);
    assert!(rel(b0.column_density_kg_m2, amp as f64 * chord * 1e-3) < 0.005);
    // From the origin on the axis only the outgoing half counts.
    let b1 = &f.beams[1];
    assert!(rel(b1.path_length_mm, 0.5 * chord) < 0.005, "{}", b1.path_length_mm);
    assert_eq!(b1.entry_mm.unwrap(), [0.0, 0.0, 0.0]);
    // Along the axis: inside over the whole Z range of the plume slices.
    let b2 = &f.beams[2];
    assert!((b2.path_length_mm - 20.0).abs() < 1e-9, "{}", b2.path_length_mm);
    assert!(rel(b2.column_density_kg_m2, amp as f64 * 20.0e-3) < 1e-6);
    assert!((b2.entry_mm.unwrap()[2] + 10.0).abs() < 1e-9);
}

#[test]
fn ring_beam_crosses_the_filled_hole() {
    let g = grid(100, 0.5, 0.0, 1.0, 3);
    let amp = 0.5f32;
    let v = cylinder(&g, 0.0, 0.0, 5.0, 10.0, amp);
    let f = frame_figures(v.view(), &g, &[beam([-40.0, 0.0, 1.0], [1.0, 0.0, 0.0])], 0.5, 1.0).unwrap();
    let b = &f.beams[0];
    // The hole is part of the plume: one segment of 20 mm, the gas only in 2 × 5 mm.
    assert!((b.path_length_mm - 20.0).abs() < 0.1, "{}", b.path_length_mm);
    assert!(rel(b.column_density_kg_m2, amp as f64 * 10.0e-3) < 0.005);
    assert!(rel(b.mean_delta_density_kg_m3.unwrap(), amp as f64 * 0.5) < 0.01);
}

#[test]
fn negative_plume_off_centre() {
    let g = grid(100, 0.5, 0.0, 1.0, 3);
    let (r, amp) = (6.0, -0.3f32);
    let v = cylinder(&g, 5.0, -4.0, 0.0, r, amp);
    let f = frame_figures(v.view(), &g, &[beam([5.0, -40.0, 1.0], [0.0, 1.0, 0.0])], 0.5, 1.1).unwrap();
    assert!(f.peak_delta_density_kg_m3.unwrap() < 0.0);
    let s = &f.slices[0];
    assert!((s.centre_mm[0] - 5.0).abs() < 0.05 && (s.centre_mm[1] + 4.0).abs() < 0.05);
    assert!((s.diameter_mm - 12.0).abs() < 0.12);
    let b = &f.beams[0];
    assert!(rel(b.path_length_mm, 12.0) < 0.005, "{}", b.path_length_mm);
    assert!(b.column_density_kg_m2 < 0.0);
    assert!(rel(b.equivalent_path_length_mm.unwrap(), 12.0) < 0.005);
}

#[test]
fn missing_beams_are_reported_not_errors() {
    let g = grid(100, 0.5, 0.0, 1.0, 3);
    let v = cylinder(&g, 0.0, 0.0, 0.0, 8.0, 0.5);
    let beams = vec![
        beam([-500.0, 40.0, 1.0], [1.0, 0.0, 0.0]), // outside the disc
        beam([-500.0, 15.0, 1.0], [1.0, 0.0, 0.0]), // through the volume, beside the plume
        beam([-500.0, 0.0, 1.0], [-1.0, 0.0, 0.0]), // pointing away
        beam([-500.0, 0.0, 50.0], [1.0, 0.0, 0.0]), // above the Z range
        beam([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),     // no direction
    ];
    let f = frame_figures(v.view(), &g, &beams, 0.5, 1.0).unwrap();
    for b in &f.beams {
        assert_eq!(b.path_length_mm, 0.0);
        assert!(b.entry_mm.is_none() && b.exit_mm.is_none() && b.mean_delta_density_kg_m3.is_none());
    }
    assert!(f.beams[1].volume_length_mm > 0.0);
    assert!(f.beams[1].column_density_kg_m2.abs() < 1e-12);
    let json = serde_json::to_value(&f).unwrap();
    assert!(json["beams"][0]["entry_mm"].is_null());
    assert!(json.get("frame").is_none());
}

#[test]
fn no_plume_anywhere() {
    let g = grid(40, 1.0, 0.0, 1.0, 2);
    let v = Array3::<f32>::zeros((2, 40, 40));
    let f = frame_figures(v.view(), &g, &[beam([-50.0, 0.0, 0.5], [1.0, 0.0, 0.0])], 0.5, 1.0).unwrap();
    assert!(f.slices.is_empty() && f.peak_delta_density_kg_m3.is_none());
    assert_eq!(f.beams[0].path_length_mm, 0.0);
    assert!(f.beams[0].equivalent_path_length_mm.is_none());
}

#[test]
fn bad_input_is_an_error() {
    let g = grid(40, 1.0, 0.0, 1.0, 2);
    let v = Array3::<f32>::zeros((3, 40, 40));
    assert!(matches!(frame_figures(v.view(), &g, &[], 0.5, 1.0), Err(Error::Shape { .. })));
    let v = Array3::<f32>::zeros((2, 40, 40));
    assert!(matches!(frame_figures(v.view(), &g, &[], 0.0, 1.0), Err(Error::Param { .. })));
    assert!(matches!(frame_figures(v.view(), &g, &[], f64::NAN, 1.0), Err(Error::Param { .. })));
}

/// The figures of `truth/truth.json`, computed by an independent implementation from the same
/// Δρ field, are reproduced from `truth/frame_0001/delta_density.npy`.
#[test]
fn reproduces_the_independent_truth() {
    let root = crate::example_dataset().join("truth");
    let gj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("grid.json")).unwrap()).unwrap();
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("truth.json")).unwrap()).unwrap();
    let n = gj["n"].as_u64().unwrap() as usize;
    let h = gj["voxel_mm"].as_f64().unwrap();
    let z: Vec<f64> = gj["z_mm"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let g = Grid { voxel_mm: h, n, diameter_mm: n as f64 * h, z0_mm: z[0], dz_mm: z[1] - z[0], nz: z.len() };
    let vol = crate::io::npy::read_npy(&root.join("frame_0001/delta_density.npy"))
        .unwrap()
        .into_dimensionality::<Ix3>()
        .unwrap();
    let rig = crate::io::rig::load_rig(&crate::example_dataset().join("rig.toml")).unwrap();
    let rho0 = truth["ambient"]["density_kg_m3"].as_f64().unwrap();
    let f = frame_figures(vol.view(), &g, &rig.rig.beams, DEFAULT_FRAC, rho0).unwrap();

    let tb = &truth["beams"][0];
    let b = &f.beams[0];
    eprintln!("beam {}\nslice {:?}", serde_json::to_string(b).unwrap(), f.slices[0]);
    assert_eq!(b.name, "res-horizontal");
    let close = |a: f64, key: &str, tol: f64| {
        let t = tb[key].as_f64().unwrap();
        assert!(rel(a, t) < tol, "{key}: {a} vs truth {t}");
    };
    close(b.path_length_mm, "path_length_mm", 0.002);
    close(b.column_density_kg_m2, "column_density_kg_m2", 0.002);
    close(b.equivalent_path_length_mm.unwrap(), "equivalent_path_length_mm", 0.002);
    close(b.mean_delta_density_kg_m3.unwrap(), "mean_delta_density_kg_m3", 0.002);
    assert!((b.entry_mm.unwrap()[0] + 11.0).abs() < 0.03 && (b.exit_mm.unwrap()[0] - 11.0).abs() < 0.03);

    let tp = truth["peak_delta_density_kg_m3"].as_f64().unwrap();
    assert!(rel(f.peak_delta_density_kg_m3.unwrap(), tp) < 1e-5);
    assert!(rel(f.peak_density_kg_m3.unwrap(), truth["peak_density_kg_m3"].as_f64().unwrap()) < 1e-6);
    assert_eq!(f.slices.len(), g.nz, "every slice holds the pipe");
    let td = truth["diameter_mm"].as_f64().unwrap();
    for s in &f.slices {
        // N_mask·h² of the voxel mask against the truth's area: within 0.5 %.
        assert!(rel(s.diameter_mm, td) < 0.005, "z {}: {} vs {td}", s.z_mm, s.diameter_mm);
        assert!(s.centre_mm[0].abs() < 0.01 && s.centre_mm[1].abs() < 0.01);
    }
}

#[test]
fn a_line_gives_the_same_figures_from_either_end() {
    let g = grid(80, 0.5, -5.0, 1.0, 11);
    let v = cylinder(&g, 2.0, -1.0, 3.0, 9.0, 0.45);
    let d = [0.8, 0.5, 0.2];
    let p = [-1.0, 0.5, 0.0];
    let fwd = beam([p[0] - 100.0 * d[0], p[1] - 100.0 * d[1], p[2] - 100.0 * d[2]], d);
    let back = beam([p[0] + 100.0 * d[0], p[1] + 100.0 * d[1], p[2] + 100.0 * d[2]], d.map(|x| -x));
    let f = frame_figures(v.view(), &g, &[fwd, back], 0.5, 1.0).unwrap();
    let (a, b) = (&f.beams[0], &f.beams[1]);
    assert!(a.path_length_mm > 10.0);
    assert!((a.path_length_mm - b.path_length_mm).abs() < 1e-3, "{} {}", a.path_length_mm, b.path_length_mm);
    assert!(rel(a.column_density_kg_m2, b.column_density_kg_m2) < 1e-4);
    // The first entry of one is the last exit of the other.
    let (e, x) = (a.entry_mm.unwrap(), b.exit_mm.unwrap());
    assert!((0..3).all(|k| (e[k] - x[k]).abs() < 1e-3), "{e:?} {x:?}");
}

#[test]
fn beams_are_flagged_where_they_miss_leave_or_lie_outside_a_view() {
    // A 22 mm cylinder on the axis and one touching the rim of a 50 mm disc.
    let g = grid(100, 0.5, -2.0, 1.0, 5);
    let mut v = cylinder(&g, 0.0, 0.0, 0.0, 11.0, 0.6);
    v += &cylinder(&g, 0.0, 21.0, 0.0, 5.0, 0.6);
    let beams = vec![
        Beam { name: "through".into(), origin_mm: [-500.0, 0.0, 0.0], direction: [1.0, 0.0, 0.0] },
        Beam { name: "misses".into(), origin_mm: [-500.0, -15.0, 0.0], direction: [1.0, 0.0, 0.0] },
        Beam { name: "rim".into(), origin_mm: [0.0, -500.0, 0.3], direction: [0.0, 1.0, 0.0] },
    ];
    let mut f = frame_figures(v.view(), &g, &beams, 0.5, 1.0).unwrap();
    // A camera at 90° whose rows cover t = −X in [−20, 20] mm and Z in [−3, 3] mm: it sees the
    // whole first beam's crossing; a second camera at 0° (t = Y) covering Y in [−30, 12] mm
    // misses the top of the rim beam's plume part (Y up to 25.9 mm).
    let wide = confidence::ViewExtent { angle_deg: 45.0, t_range_mm: [-40.0, 40.0], z_range_mm: [-3.0, 3.0] };
    let views = [
        confidence::ViewExtent { angle_deg: 90.0, t_range_mm: [-20.0, 20.0], z_range_mm: [-3.0, 3.0] },
        confidence::ViewExtent { angle_deg: 0.0, t_range_mm: [-30.0, 12.0], z_range_mm: [-3.0, 3.0] },
        wide,
    ];
    confidence::set_validity(&mut f, &g, &views, &[]);
    assert!(f.beams[0].valid && f.beams[0].flags.is_empty(), "{:?}", f.beams[0].flags);
    assert_eq!(f.beams[1].flags, vec![confidence::MISSES_PLUME.to_string()]);
    assert!(!f.beams[1].valid);
    let rim = &f.beams[2].flags;
    assert!(rim.contains(&confidence::LEAVES_VOLUME.to_string()), "{rim:?}");
    assert!(rim.contains(&confidence::OUTSIDE_VIEW.to_string()), "{rim:?}");
    // An interval wider than 10 % of the path is low confidence; an excluded camera is said.
    f.beams[0].path_length_ci95_mm = Some([20.0, 24.5]);
    confidence::set_validity(&mut f, &g, &views, &["cam2".to_string()]);
    assert_eq!(
        f.beams[0].flags,
        vec![confidence::LOW_CONFIDENCE.to_string(), confidence::CAMERA_EXCLUDED.to_string()]
    );
    assert!(!f.beams[0].valid);
    // Two cameras cannot test the shape: every beam through the plume is low confidence.
    f.beams[0].path_length_ci95_mm = Some([21.9, 22.1]);
    confidence::set_validity(&mut f, &g, &views[..2], &[]);
    assert_eq!(f.beams[0].flags, vec![confidence::LOW_CONFIDENCE.to_string()]);
    assert_eq!(f.beams[1].flags, vec![confidence::MISSES_PLUME.to_string()]);
}
