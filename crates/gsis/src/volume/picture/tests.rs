//! Picture tests: the pixels drawn are checked against where the data must land.

use ndarray::Array2;

use super::histogram::histogram;
use super::*;
use crate::volume::mesh::iso_surface;

fn tmp(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("gsis-picture-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn read_rgb(p: &std::path::Path) -> image::RgbImage {
    image::open(p).unwrap().to_rgb8()
}

#[test]
fn field_rows_land_where_their_coordinates_say() {
    let dir = tmp("field");
    // Y > 0 (rows 20..40) holds 1, Y < 0 holds 0; X runs over 60 columns.
    let f = Array2::from_shape_fn((40, 60), |(r, _)| if r >= 20 { 1.0f32 } else { 0.0 });
    let hi = ColourMap::Sequential.at(1.0);
    let lo = ColourMap::Sequential.at(0.0);
    for rows_down in [false, true] {
        let plot = FieldPlot {
            title: "test".into(),
            x_range: (-15.0, 14.5),
            y_range: (-10.0, 9.5),
            rows_down,
            colours: ColourMap::Sequential,
            value_range: Some((0.0, 1.0)),
            ..FieldPlot::default()
        };
        let p = dir.join("f.png");
        write_field_png(&p, f.view(), &plot).unwrap();
        let img = read_rgb(&p);
        // Down a column through the field: the first field colour met tells the orientation.
        let x = 200;
        let first = (0..img.height()).map(|y| img.get_pixel(x, y).0).find(|c| *c == hi || *c == lo).unwrap();
        let want = if rows_down { lo } else { hi };
        assert_eq!(first, want, "rows_down {rows_down}");
        // Both halves are drawn, in near-equal heights (aspect 20:30 of a 560 px width).
        let n_hi = (0..img.height()).filter(|&y| img.get_pixel(x, y).0 == hi).count() as f64;
        let n_lo = (0..img.height()).filter(|&y| img.get_pixel(x, y).0 == lo).count() as f64;
        assert!((n_hi - n_lo).abs() <= 2.0 && n_hi > 150.0, "{n_hi} {n_lo}");
        // Text was drawn (dark pixels in the title band).
        let dark = (0..img.width())
            .flat_map(|x| (0..35).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0[0] < 100)
            .count();
        assert!(dark > 20, "title pixels {dark}");
    }
    assert!(write_field_png(&dir.join("e.png"), Array2::<f32>::zeros((0, 3)).view(), &FieldPlot::default())
        .is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn tick_labels() {
    assert_eq!(tick_label(-0.0001, 1.2), "0.0");
    assert_eq!(tick_label(0.25, 0.6), "0.25");
    assert_eq!(tick_label(-20.0, 60.0), "\u{2212}20");
    assert_eq!(tick_label(0.0012, 0.004), "0.0012");
}

#[test]
fn histogram_counts_and_picture() {
    let v = [0.0f32, 0.1, 0.2, 0.25, 0.9, 1.0, f32::NAN];
    let (edges, counts) = histogram(&v, 4);
    assert_eq!(edges, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
    assert_eq!(counts, vec![3, 1, 0, 2]);
    let dir = tmp("hist");
    let p = dir.join("h.png");
    let panels = [
        HistogramPanel {
            title: "(a)".into(),
            values: &v,
            x_label: "|w| (px)".into(),
            count_label: "pixels".into(),
            bins: 4,
            log_counts: true,
        },
        HistogramPanel {
            title: "(b)".into(),
            values: &v[4..],
            x_label: "|w| (px)".into(),
            count_label: "pixels".into(),
            bins: 4,
            log_counts: false,
        },
    ];
    write_histograms_png(&p, &panels).unwrap();
    assert_eq!(read_rgb(&p).dimensions(), (960, 400));
    assert!(write_histograms_png(&p, &[]).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn rendered_sphere_covers_its_disc() {
    let g =
        crate::geometry::Grid { voxel_mm: 1.0, n: 32, diameter_mm: 32.0, z0_mm: -15.5, dz_mm: 1.0, nz: 32 };
    let v = ndarray::Array3::from_shape_fn((32, 32, 32), |(z, y, x)| {
        let r = (g.coord_mm(x).powi(2) + g.coord_mm(y).powi(2) + g.z_mm(z).powi(2)).sqrt();
        (1.0 - r / 20.0) as f32
    });
    let m = iso_surface(v.view(), &g, 0.5).unwrap(); // sphere of radius 10 mm
    let view = MeshView { width_px: 400, height_px: 300, ..MeshView::default() };
    let (w, h, rgb) = render_mesh(&m, &view, &[]);
    let bg = |k: usize| {
        let p = &rgb[3 * k..3 * k + 3];
        p[0] == p[1] && (p[2] as i32 - p[1] as i32) == 3
    };
    let covered = (0..(w * h) as usize).filter(|&k| !bg(k)).count() as f64;
    // Orthographic silhouette of a sphere: a disc of radius R·scale, scale fitting 2R into
    // 80 % of the height.
    let scale = 0.8 * h as f64 / 20.0;
    let want = std::f64::consts::PI * (10.0 * scale).powi(2);
    assert!((covered - want).abs() / want < 0.03, "{covered} vs {want}");
    // The centre is lit surface, a corner is background.
    let c = (h as usize / 2) * w as usize + w as usize / 2;
    assert!(!bg(c) && bg(0));
    let dir = tmp("render");
    let seg = Segment { from_mm: [-30.0, 0.0, 0.0], to_mm: [30.0, 0.0, 0.0], colour: [220, 30, 30] };
    write_mesh_png(&dir.join("m.png"), &m, &MeshView { title: "sphere".into(), ..view }, &[seg]).unwrap();
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scale_bar_lengths_are_round() {
    use super::render::scale_bar_mm;
    assert_eq!(scale_bar_mm(37.0), 20.0);
    assert_eq!(scale_bar_mm(9.9), 5.0);
    assert_eq!(scale_bar_mm(1.0), 1.0);
    assert!((scale_bar_mm(0.3) - 0.2).abs() < 1e-12);
    assert_eq!(scale_bar_mm(120.0), 100.0);
}
