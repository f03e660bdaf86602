//! Tests of stacking and of the iso-surface against a sphere's analytic volume and area.

use ndarray::{Array2, Array3};

use super::*;

#[test]
fn stack_puts_slices_in_order() {
    let g = Grid { voxel_mm: 1.0, n: 3, diameter_mm: 3.0, z0_mm: 0.0, dz_mm: 1.0, nz: 2 };
    let a = Array2::from_elem((3, 3), 1.0f32);
    let b = Array2::from_elem((3, 3), 2.0f32);
    let v = stack(&[a.view(), b.view()], &g).unwrap();
    assert_eq!(v[[0, 1, 2]], 1.0);
    assert_eq!(v[[1, 2, 0]], 2.0);
    assert!(stack(&[a.view()], &g).is_err());
    let c = Array2::from_elem((2, 3), 2.0f32);
    assert!(stack(&[a.view(), c.view()], &g).is_err());
}

/// A field linear in the distance from `c`: `Δρ = amp·(1 − r/(2R))`, so the half-amplitude
/// iso-surface is the sphere of radius `R`.
fn sphere(g: &Grid, c: [f64; 3], r0: f64, amp: f64) -> Array3<f32> {
    Array3::from_shape_fn((g.nz, g.n, g.n), |(z, y, x)| {
        let p = [g.coord_mm(x) - c[0], g.coord_mm(y) - c[1], g.z_mm(z) - c[2]];
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        (amp * (1.0 - r / (2.0 * r0))) as f32
    })
}

fn check_sphere(g: &Grid, c: [f64; 3], r0: f64, amp: f64) {
    let v = sphere(g, c, r0, amp);
    let m = iso_surface(v.view(), g, 0.5 * amp).unwrap();
    let vol = 4.0 / 3.0 * std::f64::consts::PI * r0.powi(3);
    let area = 4.0 * std::f64::consts::PI * r0 * r0;
    let (mv, ma) = (m.enclosed_volume_mm3(), m.area_mm2());
    eprintln!("sphere R {r0}: volume {mv:.2} vs {vol:.2} mm³, area {ma:.2} vs {area:.2} mm²");
    assert!((mv - vol).abs() / vol < 0.01, "volume {mv} vs {vol}");
    assert!((ma - area).abs() / area < 0.01, "area {ma} vs {area}");
    assert_closed(&m);
    // Outward normals and vertices on the sphere.
    for (p, n) in m.vertices.iter().zip(&m.normals) {
        let d = [p[0] as f64 - c[0], p[1] as f64 - c[1], p[2] as f64 - c[2]];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        assert!((r - r0).abs() < 0.02 * r0, "vertex at r {r}");
        let cosang = (d[0] * n[0] as f64 + d[1] * n[1] as f64 + d[2] * n[2] as f64) / r;
        assert!(cosang > 0.9, "normal not outward: {cosang}");
    }
}

/// Closed and consistently oriented: every directed edge once, its reverse once.
fn assert_closed(m: &Mesh) {
    let mut edges = std::collections::HashMap::new();
    for t in &m.triangles {
        for k in 0..3 {
            *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
        }
    }
    for (&(a, b), &n) in &edges {
        assert_eq!(n, 1, "directed edge {a}->{b} used {n} times");
        assert_eq!(edges.get(&(b, a)), Some(&1), "edge {a}-{b} open");
    }
}

#[test]
fn sphere_volume_and_area() {
    let g = Grid { voxel_mm: 1.0, n: 32, diameter_mm: 32.0, z0_mm: -15.5, dz_mm: 1.0, nz: 32 };
    check_sphere(&g, [0.3, -0.2, 0.1], 10.0, 0.6);
    // Anisotropic spacing, a negative (lighter than ambient) plume.
    let g = Grid { voxel_mm: 0.5, n: 56, diameter_mm: 28.0, z0_mm: -12.0, dz_mm: 0.8, nz: 31 };
    check_sphere(&g, [1.0, 0.5, 0.0], 9.0, -0.3);
}

#[test]
fn surface_is_closed_at_the_grid_edge() {
    // A cylinder through every slice: capped half a slice beyond the first and last.
    let g = Grid { voxel_mm: 1.0, n: 24, diameter_mm: 24.0, z0_mm: 0.0, dz_mm: 1.0, nz: 10 };
    let v = Array3::from_shape_fn((10, 24, 24), |(_, y, x)| {
        let r = (g.coord_mm(x).powi(2) + g.coord_mm(y).powi(2)).sqrt();
        (1.0 - r / 16.0) as f32
    });
    let m = iso_surface(v.view(), &g, 0.5).unwrap();
    assert_closed(&m);
    // Radius 8 over the 9 mm between the end slices, plus two caps: towards the zero padding
    // one slice out, Δρ − 0.5 = (1 − s)(0.5 − r/16) − 0.5 s vanishes at s = (8 − r)/(16 − r),
    // and ∫₀⁸ s(r)·2πr dr = 45.724 mm³ (numerical quadrature).
    let want = std::f64::consts::PI * 64.0 * 9.0 + 2.0 * 45.7238;
    assert!((m.enclosed_volume_mm3() - want).abs() / want < 0.01, "{}", m.enclosed_volume_mm3());
    assert!(iso_surface(v.view(), &g, 0.0).is_err());
    assert!(iso_surface(v.view(), &Grid { nz: 3, ..g }, 0.5).is_err());
}

#[test]
fn stl_has_its_triangles() {
    let g = Grid { voxel_mm: 1.0, n: 16, diameter_mm: 16.0, z0_mm: -7.5, dz_mm: 1.0, nz: 16 };
    let m = iso_surface(sphere(&g, [0.0; 3], 5.0, 1.0).view(), &g, 0.5).unwrap();
    let dir = vtk::tests::tempfile_dir("stl");
    let p = dir.join("iso.stl");
    write_stl(&p, &m).unwrap();
    let b = std::fs::read(&p).unwrap();
    let n = u32::from_le_bytes(b[80..84].try_into().unwrap()) as usize;
    assert_eq!(n, m.triangles.len());
    assert_eq!(b.len(), 84 + 50 * n);
    // Recompute the enclosed volume from the STL bytes alone.
    let f = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap()) as f64;
    let mut vol = 0.0;
    for k in 0..n {
        let o = 84 + 50 * k + 12;
        let v: Vec<[f64; 3]> =
            (0..3).map(|j| [f(o + 12 * j), f(o + 12 * j + 4), f(o + 12 * j + 8)]).collect();
        vol += (v[0][0] * (v[1][1] * v[2][2] - v[1][2] * v[2][1])
            - v[0][1] * (v[1][0] * v[2][2] - v[1][2] * v[2][0])
            + v[0][2] * (v[1][0] * v[2][1] - v[1][1] * v[2][0]))
            / 6.0;
    }
    assert!((vol - m.enclosed_volume_mm3()).abs() < 1e-3 * vol);
    std::fs::remove_dir_all(&dir).ok();
}

/// Writes the files that `bench/volume/check_vti.py` opens with VTK (the peer reader): the
/// independent truth volume as `.vti`, its half-peak iso-surface as `.vtp` and `.stl`, and the
/// mesh's own volume and area in `mesh.json`.
#[test]
#[ignore = "writes sample files for bench/volume/check_vti.py (GSIS_VOLUME_OUT=dir)"]
fn write_samples_for_peer_check() {
    let out = std::path::PathBuf::from(std::env::var("GSIS_VOLUME_OUT").expect("GSIS_VOLUME_OUT"));
    let root = crate::example_dataset().join("truth");
    let vol = crate::io::npy::read_npy(&root.join("frame_0001/delta_density.npy"))
        .unwrap()
        .into_dimensionality::<ndarray::Ix3>()
        .unwrap();
    let g = Grid { voxel_mm: 0.5, n: 120, diameter_mm: 60.0, z0_mm: -10.0, dz_mm: 1.0, nz: 21 };
    write_vti(&out.join("density.vti"), &g, vol.view(), 1.1359226030811518).unwrap();
    let m = iso_surface(vol.view(), &g, 0.3).unwrap();
    write_vtp(&out.join("iso.vtp"), &m).unwrap();
    write_stl(&out.join("iso.stl"), &m).unwrap();
    let j = serde_json::json!({
        "vertices": m.vertices.len(), "triangles": m.triangles.len(),
        "volume_mm3": m.enclosed_volume_mm3(), "area_mm2": m.area_mm2(),
    });
    crate::io::atomic_write(&out.join("mesh.json"), j.to_string().as_bytes()).unwrap();
    write_report(&out.join("report"));

    // Pictures of the same volume, to look at.
    use picture::*;
    let xy = (g.coord_mm(0), g.coord_mm(g.n - 1));
    let cross =
        FieldPlot { title: "Δρ at Z = 0 mm".into(), x_range: xy, y_range: xy, ..FieldPlot::default() };
    write_field_png(&out.join("cross_section.png"), vol.index_axis(ndarray::Axis(0), 10), &cross).unwrap();
    let axial = FieldPlot {
        title: "Δρ at Y = −0.25 mm".into(),
        y_label: "Z (mm)".into(),
        x_range: xy,
        y_range: (g.z0_mm, g.z_mm(g.nz - 1)),
        ..FieldPlot::default()
    };
    write_field_png(&out.join("axial_section.png"), vol.index_axis(ndarray::Axis(1), 59), &axial).unwrap();
    let all: Vec<f32> = vol.iter().copied().collect();
    let plume: Vec<f32> = all.iter().copied().filter(|&v| v > 0.3).collect();
    write_histograms_png(
        &out.join("histogram.png"),
        &[
            HistogramPanel {
                title: "(a) all voxels".into(),
                values: &all,
                x_label: "Δρ (kg/m³)".into(),
                count_label: "voxels".into(),
                bins: 60,
                log_counts: true,
            },
            HistogramPanel {
                title: "(b) plume only".into(),
                values: &plume,
                x_label: "Δρ (kg/m³)".into(),
                count_label: "voxels".into(),
                bins: 60,
                log_counts: false,
            },
        ],
    )
    .unwrap();
    let beam = Segment { from_mm: [-30.0, 0.0, 0.0], to_mm: [30.0, 0.0, 0.0], colour: [220, 30, 30] };
    let view = MeshView { title: "iso-surface Δρ = 0.30 kg/m³".into(), ..MeshView::default() };
    write_mesh_png(&out.join("iso.png"), &m, &view, &[beam]).unwrap();
    write_index_html(
        &out,
        "gsis sample",
        &[
            IndexEntry { title: "Volume".into(), file: "density.vti".into(), caption: "ParaView".into() },
            IndexEntry {
                title: "Cross-section".into(),
                file: "cross_section.png".into(),
                caption: String::new(),
            },
            IndexEntry { title: "Iso-surface".into(), file: "iso.png".into(), caption: String::new() },
        ],
    )
    .unwrap();
}

/// The truth volume, grid, figures and cam0 truth arrays of `data/lab-pipe-independent`.
fn truth_frame() -> (ndarray::Array3<f32>, Grid, crate::plume::FrameFigures, Vec<crate::geometry::Beam>) {
    let root = crate::example_dataset().join("truth");
    let vol = crate::io::npy::read_npy(&root.join("frame_0001/delta_density.npy"))
        .unwrap()
        .into_dimensionality::<ndarray::Ix3>()
        .unwrap();
    let g = Grid { voxel_mm: 0.5, n: 120, diameter_mm: 60.0, z0_mm: -10.0, dz_mm: 1.0, nz: 21 };
    let beams = crate::io::rig::load_rig(&crate::example_dataset().join("rig.toml")).unwrap().rig.beams;
    let f = crate::plume::frame_figures(vol.view(), &g, &beams, 0.5, 1.1359).unwrap();
    (vol, g, f, beams)
}

fn write_report(out: &std::path::Path) -> Vec<IndexEntry> {
    let (vol, g, f, beams) = truth_frame();
    let mut entries =
        write_frame_pictures(&out.join("frame_0001"), "frame_0001", vol.view(), &g, &f, &beams, 0.5).unwrap();
    let cam = crate::example_dataset().join("truth/frame_0001/cam0");
    let w = crate::io::npy::read_npy(&cam.join("displacement.npy"))
        .unwrap()
        .into_dimensionality::<ndarray::Ix3>()
        .unwrap();
    let r = crate::io::npy::read_npy(&cam.join("line_integral.npy"))
        .unwrap()
        .into_dimensionality::<ndarray::Ix2>()
        .unwrap();
    let rig = crate::io::rig::load_rig(&crate::example_dataset().join("rig.toml")).unwrap().rig;
    let plane = super::ObjectPlane::of(rig.camera("cam0").unwrap(), r.ncols(), r.nrows());
    entries.extend(
        write_camera_pictures(
            &out.join("frame_0001/cam0"),
            "frame_0001/cam0",
            "cam0",
            w.view(),
            r.view(),
            Some(plane),
        )
        .unwrap(),
    );
    write_index_html(out, "gsis: lab-pipe-independent truth", &entries).unwrap();
    entries
}

#[test]
fn report_pictures_of_the_truth_frame() {
    let (_, g, f, _) = truth_frame();
    // All slices tie: the first; the centre (0, 0) lies between voxels 59 and 60.
    let c = f.centre_voxel(&g).unwrap();
    assert_eq!(c[0], 0);
    assert!((59..=60).contains(&c[1]) && (59..=60).contains(&c[2]));
    let dir = vtk::tests::tempfile_dir("report");
    let entries = write_report(&dir);
    assert_eq!(entries.len(), 8);
    for e in &entries {
        let p = dir.join(&e.file);
        assert!(std::fs::metadata(&p).map(|m| m.len() > 100).unwrap_or(false), "{}", p.display());
    }
    let html = std::fs::read_to_string(dir.join("index.html")).unwrap();
    assert!(html.contains("frame_0001/cam0/histogram.png"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The cross-section is drawn through the volume's largest |Δρ|, not the first of many near-equal
/// plume slices: a pipe of 0.5 kg/m³ along Z with a bump to 0.8 at slice 11 (row 20) gives slice
/// 11, and the axial section's row is that slice's mask centre.
#[test]
fn peak_section_is_the_volume_peak() {
    let g = Grid { voxel_mm: 1.0, n: 32, diameter_mm: 32.0, z0_mm: 0.0, dz_mm: 1.0, nz: 16 };
    let mut v = Array3::<f32>::zeros((16, 32, 32));
    for ((iz, iy, ix), x) in v.indexed_iter_mut() {
        let (dx, dy) = (ix as f64 - 15.5, iy as f64 - 20.0);
        if dx * dx + dy * dy <= 16.0 {
            *x = if iz == 11 && dx.abs() < 1.0 && dy == 0.0 { 0.8 } else { 0.5 };
        }
    }
    let f = crate::plume::frame_figures(v.view(), &g, &[], 0.5, 1.2).unwrap();
    let [iz, iy] = peak_section(v.view(), &g, &f);
    assert_eq!(iz, 11);
    assert_eq!(iy, 20);
    assert_eq!(peak_section(Array3::<f32>::zeros((16, 32, 32)).view(), &g, &f), [8, 16]);
}

/// A camera of known geometry (pitch 6 µm, f = 50 mm, Z_CM = 1000 mm, Z_MB = 500 mm) and a
/// principal point off the image centre.
fn mm_axes_camera() -> crate::geometry::Camera {
    crate::geometry::Camera {
        name: "cam0".into(),
        angle_deg: 0.0,
        focal_length_mm: 50.0,
        pixel_pitch_um: 6.0,
        distance_to_axis_mm: 1000.0,
        axis_to_background_mm: 500.0,
        principal_point_px: Some([37.0, 22.0]),
        object_pixel_mm: None,
        z_axis_in_image: Default::default(),
        address: None,
        position_mm: None,
        look_at_mm: None,
        roll_deg: None,
    }
}

/// Screen centres of the runs of `hit` along a line of the raster.
fn runs(n: u32, hit: impl Fn(u32) -> bool) -> Vec<f64> {
    let mut out = Vec::new();
    let mut start = None;
    for i in 0..=n {
        match (i < n && hit(i), start) {
            (true, None) => start = Some(i),
            (false, Some(a)) => {
                out.push((a + i - 1) as f64 / 2.0);
                start = None;
            }
            _ => {}
        }
    }
    out
}

#[test]
fn camera_picture_mm_ticks_sit_where_the_rig_geometry_puts_them() {
    use super::picture::{write_field_png, ColourMap, FieldPlot};
    let cam = mm_axes_camera();
    // docs/dataset.md section 1, by hand: Z_CB = 1500 mm,
    // s = pitch·Z_CM·(Z_CB − f)/(f·Z_CB) = 0.006·1000·1450/(50·1500) = 0.116 mm.
    let s_mm = 0.116;
    let [uc, vc] = [37.0, 22.0];
    let (h, w) = (60usize, 80usize);
    // Bright marker columns and rows at known pixels, so the raster itself gives the pixel →
    // screen mapping without trusting the drawing code's.
    let (u_marks, v_marks) = ([8usize, 71], [6usize, 53]);
    let field = Array2::from_shape_fn((h, w), |(v, u)| {
        if u_marks.contains(&u) || v_marks.contains(&v) {
            1.0f32
        } else {
            0.0
        }
    });
    let plane = ObjectPlane::of(&cam, w, h);
    let plot = FieldPlot {
        title: "cam0: |w|".into(),
        x_label: "u (px)".into(),
        y_label: "v (px)".into(),
        unit: "|w| (px)".into(),
        x_range: (0.0, (w - 1) as f64),
        y_range: (0.0, (h - 1) as f64),
        rows_down: true,
        colours: ColourMap::Sequential,
        value_range: Some((0.0, 1.0)),
        secondary: Some(plane.axes()),
        ..FieldPlot::default()
    };
    let dir = std::env::temp_dir().join(format!("gsis-mm-axes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("w_magnitude.png");
    let layout = write_field_png(&path, field.view(), &plot).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    let hi = ColourMap::Sequential.at(1.0);
    let ((x0, x1), (y0, y1)) = layout.area_px;
    // A row and a column of the field between the marker rows and columns.
    let (row, col) = ((y0 + y1) as u32 / 2, (x0 + x1) as u32 / 2);
    let xs = runs(img.width(), |x| x as i32 >= x0 && (x as i32) < x1 && img.get_pixel(x, row).0 == hi);
    let ys = runs(img.height(), |y| y as i32 >= y0 && (y as i32) < y1 && img.get_pixel(col, y).0 == hi);
    assert_eq!((xs.len(), ys.len()), (2, 2), "marker runs {xs:?} {ys:?}");
    let screen = |p: f64, marks: [usize; 2], at: &[f64]| {
        at[0] + (p - marks[0] as f64) * (at[1] - at[0]) / (marks[1] - marks[0]) as f64
    };
    let dark = |x: u32, y: u32| img.get_pixel(x, y).0.iter().all(|&c| c < 90);
    // A marker run's middle is known to half a screen pixel and plotters floors a tick's
    // position: 1.5 screen px (0.2 image px, 0.024 mm at 62.5 px/mm). Using the pixel pitch
    // for s, or the image centre for (u_c, v_c), moves the ticks by 8 px and more.
    let tol_px = 1.5;
    // Z ticks on the top: each at u = u_c + Z/s, a tick mark drawn there above the field, and
    // labelled with its value in mm (U+2212 for the negative ones).
    assert!(layout.top_ticks.len() >= 3, "{:?}", layout.top_ticks);
    for t in &layout.top_ticks {
        let want = screen(uc + t.value / s_mm, u_marks, &xs);
        assert!(
            (t.screen_px as f64 - want).abs() <= tol_px,
            "Z {} mm at x {} want {want:.1}",
            t.value,
            t.screen_px
        );
        let mark = (t.screen_px - 1..=t.screen_px + 1).any(|x| dark(x as u32, (y0 - 3) as u32));
        assert!(mark, "no tick mark drawn at Z {} mm", t.value);
        assert_eq!(t.label.replace('\u{2212}', "-").parse::<f64>().unwrap(), t.value, "{t:?}");
        assert_eq!(t.label.starts_with('\u{2212}'), t.value < 0.0, "{t:?}");
    }
    // The tick marks above the field are those listed, no others.
    let marks = runs(img.width(), |x| x as i32 >= x0 && (x as i32) < x1 && dark(x, (y0 - 3) as u32));
    assert_eq!(marks.len(), layout.top_ticks.len(), "{marks:?}");
    // The span of Z shown is the image's: (−0.5 − u_c)·s .. (W − 0.5 − u_c)·s.
    let (zlo, zhi) = ((-0.5 - uc) * s_mm, (w as f64 - 0.5 - uc) * s_mm);
    assert!(layout.top_ticks.iter().all(|t| t.value >= zlo - 1e-9 && t.value <= zhi + 1e-9));
    assert!(layout.top_ticks.iter().any(|t| t.value == 0.0));
    // t ticks on the right, v growing down the picture: each at v = v_c + t/s.
    assert!(layout.right_ticks.len() >= 3, "{:?}", layout.right_ticks);
    for t in &layout.right_ticks {
        let want = screen(vc + t.value / s_mm, v_marks, &ys);
        assert!(
            (t.screen_px as f64 - want).abs() <= tol_px,
            "t {} mm at y {} want {want:.1}",
            t.value,
            t.screen_px
        );
        let mark = (t.screen_px - 1..=t.screen_px + 1).any(|y| dark((x1 + 2) as u32, y as u32));
        assert!(mark, "no tick mark drawn at t {} mm", t.value);
    }
    // Without the geometry there are no second axes.
    let plain =
        write_field_png(&dir.join("plain.png"), field.view(), &FieldPlot { secondary: None, ..plot.clone() })
            .unwrap();
    assert!(plain.top_ticks.is_empty() && plain.right_ticks.is_empty());
    assert!(plain.size_px.0 < layout.size_px.0 && plain.size_px.1 < layout.size_px.1);
    // GSIS_KEEP_PICTURES keeps the picture for a look.
    if std::env::var_os("GSIS_KEEP_PICTURES").is_none() {
        std::fs::remove_dir_all(&dir).ok();
    }
}
