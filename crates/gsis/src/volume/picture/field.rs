//! A scalar field as a picture with axes, title and a colour bar with units (|w| and ρ* per
//! camera, Δρ cross-sections and axial sections).

use std::path::Path;

use ndarray::ArrayView2;
use plotters::prelude::*;

use super::colour::ColourMap;
use super::{canvas_error, ensure_font, tick_label, FONT_FAMILY};
use crate::error::{Error, Result};

/// How to draw a field.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldPlot {
    /// Title above the picture.
    pub title: String,
    /// Horizontal axis label with unit, e.g. `"X (mm)"`.
    pub x_label: String,
    /// Vertical axis label with unit.
    pub y_label: String,
    /// Colour-bar label with unit, e.g. `"Δρ (kg/m³)"`.
    pub unit: String,
    /// Coordinates of the first and last column's centres.
    pub x_range: (f64, f64),
    /// Coordinates of the first and last row's centres.
    pub y_range: (f64, f64),
    /// Draw row 0 at the top (camera images) instead of at the bottom (Y up).
    pub rows_down: bool,
    /// Colour map.
    pub colours: ColourMap,
    /// Value range of the colour bar; default the data's range (symmetric for diverging).
    pub value_range: Option<(f64, f64)>,
    /// Width of the field's drawing area, pixels (the height follows the aspect ratio).
    pub width_px: u32,
}

impl Default for FieldPlot {
    fn default() -> Self {
        FieldPlot {
            title: String::new(),
            x_label: "X (mm)".into(),
            y_label: "Y (mm)".into(),
            unit: "Δρ (kg/m³)".into(),
            x_range: (0.0, 1.0),
            y_range: (0.0, 1.0),
            rows_down: false,
            colours: ColourMap::Diverging,
            value_range: None,
            width_px: 560,
        }
    }
}

/// Colours in the look-up table of a field picture.
const LUT_STEPS: usize = 4096;

/// Renders `field` `[row, col]` as a PNG with axes in the units of `plot` and a colour bar.
/// Non-finite values are drawn grey. Atomic.
pub fn write_field_png(path: &Path, field: ArrayView2<f32>, plot: &FieldPlot) -> Result<()> {
    let (rows, cols) = field.dim();
    if rows == 0 || cols == 0 {
        return Err(Error::param("field picture", format!("{}: empty field", path.display())));
    }
    ensure_font()?;
    let (x0, x1) = plot.x_range;
    let (y0, y1) = plot.y_range;
    // Pixel edges lie half a sample beyond the first and last centres.
    let hx = if cols > 1 { (x1 - x0) / (cols - 1) as f64 } else { 1.0 };
    let hy = if rows > 1 { (y1 - y0) / (rows - 1) as f64 } else { 1.0 };
    let (ex0, ex1) = (x0 - 0.5 * hx, x1 + 0.5 * hx);
    let (ey0, ey1) = (y0 - 0.5 * hy, y1 + 0.5 * hy);
    let aspect = ((ey1 - ey0).abs() / (ex1 - ex0).abs()).clamp(0.2, 3.0);
    let pw = plot.width_px.clamp(120, 4000);
    let ph = ((pw as f64 * aspect).round() as u32).max(60);
    let (w, h) = (pw + 110 + 150, ph + 110);

    let (lo, hi) = finite_range(field.iter().copied());
    let (vlo, vhi) = plot.value_range.unwrap_or_else(|| plot.colours.range(lo, hi));
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let (area, bar_area);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let (main, bar) = root.split_horizontally(pw + 110);
        let (ya, yb) =
            if plot.rows_down { (ey1.max(ey0), ey0.min(ey1)) } else { (ey0.min(ey1), ey1.max(ey0)) };
        let mut chart = ChartBuilder::on(&main)
            .caption(&plot.title, (FONT_FAMILY, 20))
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(ex0.min(ex1)..ex0.max(ex1), ya..yb)
            .map_err(|e| canvas_error(path, e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(&plot.x_label)
            .y_desc(&plot.y_label)
            .x_label_formatter(&|v| tick_label(*v, (ex1 - ex0).abs()))
            .y_label_formatter(&|v| tick_label(*v, (ey1 - ey0).abs()))
            .label_style((FONT_FAMILY, 14))
            .draw()
            .map_err(|e| canvas_error(path, e))?;
        area = chart.plotting_area().get_pixel_range();
        let mut cbar = ChartBuilder::on(&bar)
            .margin_top(40)
            .margin_bottom(55)
            .margin_right(10)
            .set_label_area_size(LabelAreaPosition::Right, 85)
            .build_cartesian_2d(0.0..1.0, vlo..vhi)
            .map_err(|e| canvas_error(path, e))?;
        cbar.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc(&plot.unit)
            .y_label_formatter(&|v| tick_label(*v, vhi - vlo))
            .label_style((FONT_FAMILY, 14))
            .draw()
            .map_err(|e| canvas_error(path, e))?;
        bar_area = cbar.plotting_area().get_pixel_range();
        root.present().map_err(|e| canvas_error(path, e))?;
    }

    // The raster itself: nearest sample per screen pixel.
    let put = |buf: &mut [u8], px: i32, py: i32, c: [u8; 3]| {
        if px >= 0 && py >= 0 && (px as u32) < w && (py as u32) < h {
            let o = ((py as u32 * w + px as u32) * 3) as usize;
            buf[o..o + 3].copy_from_slice(&c);
        }
    };
    let (ax, ay) = area;
    let (aw, ah) = ((ax.end - ax.start).max(1) as f64, (ay.end - ay.start).max(1) as f64);
    // World y at the top and bottom of the drawing area, as the axis was built.
    let (top, bottom) =
        if plot.rows_down { (ey0.min(ey1), ey0.max(ey1)) } else { (ey0.max(ey1), ey0.min(ey1)) };
    let (left, right) = (ex0.min(ex1), ex0.max(ex1));
    let index =
        |c: f64, c0: f64, step: f64, n: usize| ((c - c0) / step).round().clamp(0.0, (n - 1) as f64) as usize;
    // A picture is ~10⁵ screen pixels: the colour of each comes from a table of LUT_STEPS
    // colours (steps of 1/4095 of the range, below what 8-bit colour shows) and each
    // column's sample index is found once.
    let lut = plot.colours.table(LUT_STEPS);
    let scale = (LUT_STEPS - 1) as f64 / (vhi - vlo);
    let columns: Vec<usize> = ax
        .clone()
        .map(|px| index(left + ((px - ax.start) as f64 + 0.5) / aw * (right - left), x0, hx, cols))
        .collect();
    for py in ay.clone() {
        let y = top + ((py - ay.start) as f64 + 0.5) / ah * (bottom - top);
        let samples = field.row(index(y, y0, hy, rows));
        for (px, &col) in ax.clone().zip(&columns) {
            let v = samples[col];
            let c = if v.is_finite() {
                lut[((v as f64 - vlo) * scale).round().clamp(0.0, (LUT_STEPS - 1) as f64) as usize]
            } else {
                [160, 160, 160]
            };
            put(&mut buf, px, py, c);
        }
    }
    let (bx, by) = bar_area;
    let bh = (by.end - by.start).max(1) as f64;
    for py in by.clone() {
        let t = 1.0 - (py - by.start) as f64 / bh;
        let c = plot.colours.at(t);
        for px in bx.clone() {
            put(&mut buf, px, py, c);
        }
    }
    crate::io::image::write_png_rgb8(path, w as usize, h as usize, buf)
}

/// The smallest and largest finite value (0, 0 when there is none).
pub(crate) fn finite_range(values: impl Iterator<Item = f32>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        if v.is_finite() {
            lo = lo.min(v as f64);
            hi = hi.max(v as f64);
        }
    }
    if lo > hi {
        (0.0, 0.0)
    } else {
        (lo, hi)
    }
}
