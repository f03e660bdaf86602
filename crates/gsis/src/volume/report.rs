//! One-call picture sets for `gsis run`: per frame the cross-section at the plume centre, an
//! axial section, the iso-surface (files and view), and per camera |w|, ρ* and the paper's
//! Fig. 11 histograms; each returns the [`IndexEntry`]s for `index.html`.

use std::path::Path;

use ndarray::{ArrayView2, ArrayView3, Axis};

use super::html::IndexEntry;
use super::mesh::{iso_surface, write_stl};
use super::picture::{
    write_field_png, write_histograms_png, write_mesh_png, ColourMap, FieldPlot, HistogramPanel, MeshView,
    SecondaryAxes, Segment,
};
use super::vtk::write_vtp;
use crate::geometry::{Beam, Camera, Grid};
use crate::plume::{volume_chord, FrameFigures};
use crate::volume::{Error, Result};

/// Pixels count as the plume's in the histogram's panel (b) where `|ρ*|` reaches this
/// fraction of its largest magnitude: the rays that cross the plume.
pub const PLUME_PIXEL_FRAC: f64 = 0.1;

fn entry(dir_rel: &str, file: &str, title: String, caption: &str) -> IndexEntry {
    let file = if dir_rel.is_empty() { file.to_string() } else { format!("{dir_rel}/{file}") };
    IndexEntry { title, file, caption: caption.into() }
}

/// Writes into `dir` (whose path relative to `index.html` is `dir_rel`): `cross_section.png`
/// (Δρ at the Z of the plume's peak), `axial_section.png` (the XZ plane through the plume
/// centre), and, at the iso level `frac·peak`, `iso.vtp`, `iso.stl` and `iso.png` with the
/// beams drawn through the volume. Without a plume only the sections at the grid centre are
/// drawn.
pub fn write_frame_pictures(
    dir: &Path,
    dir_rel: &str,
    volume: ArrayView3<f32>,
    grid: &Grid,
    figures: &FrameFigures,
    beams: &[Beam],
    frac: f64,
) -> Result<Vec<IndexEntry>> {
    if volume.shape() != [grid.nz, grid.n, grid.n] {
        return Err(Error::Shape {
            what: "volume for pictures".into(),
            expected: vec![grid.nz, grid.n, grid.n],
            found: volume.shape().to_vec(),
        });
    }
    let mut out = Vec::new();
    let [iz, iy] = peak_section(volume, grid, figures);
    let xy = (grid.coord_mm(0), grid.coord_mm(grid.n - 1));
    let range = {
        let m = volume.iter().filter(|v| v.is_finite()).fold(0.0f64, |m, &v| m.max((v as f64).abs()));
        if m > 0.0 {
            Some((-m, m))
        } else {
            None
        }
    };
    let cross = FieldPlot {
        title: format!("Δρ at Z = {} mm", super::picture::minus_sign(format!("{:.2}", grid.z_mm(iz)))),
        x_range: xy,
        y_range: xy,
        value_range: range,
        ..FieldPlot::default()
    };
    write_field_png(&dir.join("cross_section.png"), volume.index_axis(Axis(0), iz), &cross)?;
    out.push(entry(
        dir_rel,
        "cross_section.png",
        cross.title.clone(),
        "cross-section through the voxel of largest |Δρ|",
    ));
    let axial = FieldPlot {
        title: format!("Δρ at Y = {} mm", super::picture::minus_sign(format!("{:.2}", grid.coord_mm(iy)))),
        y_label: "Z (mm)".into(),
        x_range: xy,
        y_range: (grid.z0_mm, grid.z_mm(grid.nz - 1)),
        value_range: range,
        ..FieldPlot::default()
    };
    write_field_png(&dir.join("axial_section.png"), volume.index_axis(Axis(1), iy), &axial)?;
    out.push(entry(
        dir_rel,
        "axial_section.png",
        axial.title.clone(),
        "axial section through the plume centre at that Z",
    ));

    if let Some(peak) = figures.peak_delta_density_kg_m3 {
        let level = frac * peak;
        let mesh = iso_surface(volume, grid, level)?;
        write_vtp(&dir.join("iso.vtp"), &mesh)?;
        write_stl(&dir.join("iso.stl"), &mesh)?;
        let segments: Vec<Segment> = beams
            .iter()
            .filter_map(|b| volume_chord(b, grid))
            .map(|(a, b)| Segment { from_mm: a, to_mm: b, colour: [220, 30, 30] })
            .collect();
        let view = MeshView {
            title: format!("iso-surface Δρ = {level:.3} kg/m³, beams in red"),
            ..MeshView::default()
        };
        write_mesh_png(&dir.join("iso.png"), &mesh, &view, &segments)?;
        out.push(entry(dir_rel, "iso.png", view.title.clone(), "rendered iso-surface at the mask threshold"));
        out.push(entry(dir_rel, "iso.vtp", "Iso-surface (VTK PolyData)".into(), "for ParaView"));
        out.push(entry(dir_rel, "iso.stl", "Iso-surface (STL)".into(), "binary STL, mm"));
    }
    Ok(out)
}

/// The plane of the axis as one camera's aligned pixels see it (docs/dataset.md section 1):
/// pixel `(u, v)` looks at `Z = (u − u_c)·s`, `t = (v − v_c)·s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectPlane {
    /// The object pixel `s`, mm per px.
    pub s_mm: f64,
    /// `(u_c, v_c)`, px.
    pub centre_px: [f64; 2],
}

impl ObjectPlane {
    /// The plane of `camera` for images of `width × height` px.
    pub fn of(camera: &Camera, width: usize, height: usize) -> Self {
        ObjectPlane { s_mm: camera.object_pixel_mm(), centre_px: camera.principal_point(width, height) }
    }

    /// The mm axes of a camera picture: Z along u on the top, t along v on the right.
    pub fn axes(&self) -> SecondaryAxes {
        SecondaryAxes {
            x_label: "Z (mm)".into(),
            y_label: "t (mm)".into(),
            x_origin: self.centre_px[0],
            x_scale: self.s_mm,
            y_origin: self.centre_px[1],
            y_scale: self.s_mm,
        }
    }
}

/// Writes into `dir` (relative path `dir_rel`) the pictures of one camera: `w_magnitude.png`
/// (|w| in px over the aligned image), `line_integral.png` (ρ* in kg/m²) and `histogram.png`
/// (the paper's Fig. 11: |w| of every pixel, and of the pixels whose |ρ*| reaches
/// [`PLUME_PIXEL_FRAC`] of its maximum). `displacement` is `(H, W, 2)`, `line_integral`
/// `(H, W)`, `camera` names the pictures. With the camera's `plane`, the two field pictures
/// have axes in mm (Z on the top, t on the right) beside those in pixels.
pub fn write_camera_pictures(
    dir: &Path,
    dir_rel: &str,
    camera: &str,
    displacement: ArrayView3<f32>,
    line_integral: ArrayView2<f32>,
    plane: Option<ObjectPlane>,
) -> Result<Vec<IndexEntry>> {
    let (h, w, c) = displacement.dim();
    if c != 2 || line_integral.dim() != (h, w) {
        return Err(Error::Shape {
            what: format!("camera {camera}: displacement (H, W, 2) and line integral (H, W)"),
            expected: vec![h, w, 2],
            found: vec![line_integral.nrows(), line_integral.ncols(), c],
        });
    }
    let mag = ndarray::Array2::from_shape_fn((h, w), |(v, u)| {
        let (a, b) = (displacement[[v, u, 0]], displacement[[v, u, 1]]);
        (a * a + b * b).sqrt()
    });
    let px = |title: String, unit: &str, colours| FieldPlot {
        title,
        x_label: "u (px)".into(),
        y_label: "v (px)".into(),
        unit: unit.into(),
        x_range: (0.0, w.saturating_sub(1) as f64),
        y_range: (0.0, h.saturating_sub(1) as f64),
        rows_down: true,
        colours,
        secondary: plane.map(|p| p.axes()),
        ..FieldPlot::default()
    };
    let mut out = Vec::new();
    let p = px(format!("{camera}: |w|"), "|w| (px)", ColourMap::Sequential);
    write_field_png(&dir.join("w_magnitude.png"), mag.view(), &p)?;
    out.push(entry(dir_rel, "w_magnitude.png", p.title.clone(), "measured background displacement"));
    let p = px(format!("{camera}: ρ*"), "ρ* (kg/m²)", ColourMap::Diverging);
    write_field_png(&dir.join("line_integral.png"), line_integral, &p)?;
    out.push(entry(dir_rel, "line_integral.png", p.title.clone(), "line-integrated density"));

    let rmax = line_integral.iter().filter(|v| v.is_finite()).fold(0.0f64, |m, &v| m.max((v as f64).abs()));
    let all: Vec<f32> = mag.iter().copied().collect();
    let plume: Vec<f32> = mag
        .iter()
        .zip(line_integral.iter())
        .filter(|(_, &r)| rmax > 0.0 && (r as f64).abs() >= PLUME_PIXEL_FRAC * rmax)
        .map(|(&m, _)| m)
        .collect();
    let panel = |title: &str, values, log_counts| HistogramPanel {
        title: title.into(),
        values,
        x_label: "|w| (px)".into(),
        count_label: "pixels".into(),
        bins: 60,
        log_counts,
    };
    write_histograms_png(
        &dir.join("histogram.png"),
        &[panel("(a) full field", &all, true), panel("(b) plume only", &plume, false)],
    )?;
    out.push(entry(
        dir_rel,
        "histogram.png",
        format!("{camera}: displacement histogram"),
        "as the paper's Fig. 11",
    ));
    Ok(out)
}

/// The slice `iz` holding the volume's voxel of largest |Δρ| (the first of equal ones), and
/// the row `iy` of the plume's mask centre in that slice (else of that voxel); the grid's
/// middle for an all-zero volume.
pub fn peak_section(volume: ArrayView3<f32>, grid: &Grid, figures: &FrameFigures) -> [usize; 2] {
    let mut best: Option<([usize; 3], f32)> = None;
    for ((iz, iy, ix), &v) in volume.indexed_iter() {
        if v.is_finite() && v != 0.0 && best.is_none_or(|(_, b)| v.abs() > b) {
            best = Some(([iz, iy, ix], v.abs()));
        }
    }
    let Some(([iz, iy, _], _)) = best else { return [grid.nz / 2, grid.n / 2] };
    let row = figures.slice_figures.get(iz).filter(|s| s.plume).and_then(|s| s.centre_mm).map(|c| {
        (c[1] / grid.voxel_mm + (grid.n as f64 - 1.0) / 2.0).round().clamp(0.0, grid.n as f64 - 1.0) as usize
    });
    [iz, row.unwrap_or(iy)]
}

/// Writes `profile.svg` and/or `profile.png` (as `format` says) into `dir`: the plume's
/// diameter along Z with its 95 % band where the run has intervals, and the mask centre's X
/// and Y along Z. Nothing without plume slices.
pub fn write_profile(
    dir: &Path,
    dir_rel: &str,
    figures: &FrameFigures,
    format: super::html::FigureFormat,
) -> Result<Vec<IndexEntry>> {
    use super::picture::{LineFigure, Panel, Series, SERIES_COLOURS};
    if figures.slices.is_empty() {
        return Ok(Vec::new());
    }
    let z: Vec<f64> = figures.slices.iter().map(|s| s.z_mm).collect();
    let diameter = Series {
        label: "diameter".into(),
        colour: SERIES_COLOURS[0],
        points: figures.slices.iter().map(|s| (s.z_mm, s.diameter_mm)).collect(),
        band: figures
            .slices
            .iter()
            .filter_map(|s| s.diameter_ci95_mm.map(|[lo, hi]| (s.z_mm, lo, hi)))
            .collect(),
    };
    let centre = |k: usize, label: &str| Series {
        label: label.into(),
        colour: SERIES_COLOURS[k + 1],
        points: figures.slices.iter().zip(&z).map(|(s, &z)| (z, s.centre_mm[k])).collect(),
        band: Vec::new(),
    };
    let fig = LineFigure {
        panels: vec![
            Panel {
                title: "Plume diameter along Z".into(),
                x_label: "Z (mm)".into(),
                y_label: "diameter (mm)".into(),
                series: vec![diameter],
                x_names: Vec::new(),
            },
            Panel {
                title: "Plume centre along Z".into(),
                x_label: "Z (mm)".into(),
                y_label: "centre (mm)".into(),
                series: vec![centre(0, "X"), centre(1, "Y")],
                x_names: Vec::new(),
            },
        ],
        panel_px: (520, 340),
    };
    let files = format.write(dir, "profile", &fig)?;
    Ok(files
        .iter()
        .map(|f| {
            entry(
                dir_rel,
                f,
                "diameter and centre along Z".into(),
                "plume diameter (95 % band with intervals) and mask centre per slice",
            )
        })
        .collect())
}
