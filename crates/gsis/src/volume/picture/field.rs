//! A scalar field as a picture with axes, title and a colour bar with units (|w| and ρ* per
//! camera, Δρ cross-sections and axial sections). A camera's pictures carry a second pair of
//! axes in mm of the plane of the axis (docs/dataset.md section 1: `Z = (u − u_c)·s`,
//! `t = (v − v_c)·s`) on the top and right, beside the pixel axes on the bottom and left.

use std::path::Path;

use ndarray::ArrayView2;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::prelude::*;

use super::colour::ColourMap;
use super::{canvas_error, ensure_font, tick_label, FONT_FAMILY};
use crate::volume::{Error, Result};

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
    /// Second axes on the top and right in other units; none by default.
    pub secondary: Option<SecondaryAxes>,
}

/// A second pair of axes, affine in the first: `x₂ = (x − x_origin)·x_scale`, likewise y.
/// For a camera picture the first axes are the pixels `(u, v)` and the second the object plane's
/// `(Z, t)` in mm, with the principal point as origin and the object pixel `s` as scale.
#[derive(Debug, Clone, PartialEq)]
pub struct SecondaryAxes {
    /// Top axis label with unit, e.g. `"Z (mm)"`.
    pub x_label: String,
    /// Right axis label with unit, e.g. `"t (mm)"`.
    pub y_label: String,
    /// First-axis x where the second axis is 0 (`u_c`, px).
    pub x_origin: f64,
    /// Second-axis units per first-axis unit along x (`s`, mm/px); must be positive.
    pub x_scale: f64,
    /// First-axis y where the second axis is 0 (`v_c`, px).
    pub y_origin: f64,
    /// Second-axis units per first-axis unit along y (`s`, mm/px); must be positive.
    pub y_scale: f64,
}

/// One tick of an axis as drawn: its value, its label and its screen position.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// The value in the axis's units.
    pub value: f64,
    /// The label drawn beside the tick.
    pub label: String,
    /// Screen column (x axes) or row (y axes) of the tick in the picture, pixels.
    pub screen_px: i32,
}

/// Where a field picture put its parts, so that callers (and tests) can find them in the raster.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FieldLayout {
    /// Picture width and height, pixels.
    pub size_px: (u32, u32),
    /// The field's drawing area: screen columns `x.0..x.1` and rows `y.0..y.1`.
    pub area_px: ((i32, i32), (i32, i32)),
    /// The ticks of the top axis (the second x axis), left to right; empty without one.
    pub top_ticks: Vec<Tick>,
    /// The ticks of the right axis (the second y axis); empty without one.
    pub right_ticks: Vec<Tick>,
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
            secondary: None,
        }
    }
}

/// Colours in the look-up table of a field picture.
const LUT_STEPS: usize = 4096;

/// Renders `field` `[row, col]` as a PNG with axes in the units of `plot` and a colour bar.
/// Non-finite values are drawn grey. Atomic. Returns where the parts were drawn.
pub fn write_field_png(path: &Path, field: ArrayView2<f32>, plot: &FieldPlot) -> Result<FieldLayout> {
    let (rows, cols) = field.dim();
    if rows == 0 || cols == 0 {
        return Err(Error::param("field picture", format!("{}: empty field", path.display())));
    }
    if let Some(sec) = &plot.secondary {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(sec.x_scale) || !ok(sec.y_scale) || !sec.x_origin.is_finite() || !sec.y_origin.is_finite() {
            return Err(Error::param(
                "field picture",
                format!(
                    "{}: second axes need finite origins and positive scales, got {sec:?}",
                    path.display()
                ),
            ));
        }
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
    // The second axes take a label band on the top and on the right.
    let (top_px, right_px) = if plot.secondary.is_some() { (45, 70) } else { (0, 0) };
    let (w, h) = (pw + 110 + right_px + 150, ph + 110 + top_px);

    let (lo, hi) = finite_range(field.iter().copied());
    let (vlo, vhi) = plot.value_range.unwrap_or_else(|| plot.colours.range(lo, hi));
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let (area, bar_area);
    let mut layout = FieldLayout { size_px: (w, h), ..FieldLayout::default() };
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let (main, bar) = root.split_horizontally(pw + 110 + right_px);
        let (ya, yb) =
            if plot.rows_down { (ey1.max(ey0), ey0.min(ey1)) } else { (ey0.min(ey1), ey1.max(ey0)) };
        let (xl, xr) = (ex0.min(ex1), ex0.max(ex1));
        let mut chart = ChartBuilder::on(&main)
            .caption(&plot.title, (FONT_FAMILY, 20))
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .top_x_label_area_size(top_px)
            .right_y_label_area_size(right_px)
            .build_cartesian_2d(xl..xr, ya..yb)
            .map_err(|e| canvas_error(path, e))?;
        // The first axes on the bottom and left; drawn after the second axes have taken the
        // top and right label bands, else plotters draws the first axes' ticks there too.
        macro_rules! first_axes {
            ($chart:expr) => {
                $chart
                    .configure_mesh()
                    .disable_mesh()
                    .x_desc(&plot.x_label)
                    .y_desc(&plot.y_label)
                    .x_label_formatter(&|v| tick_label(*v, (ex1 - ex0).abs()))
                    .y_label_formatter(&|v| tick_label(*v, (ey1 - ey0).abs()))
                    .label_style((FONT_FAMILY, 14))
                    .draw()
                    .map_err(|e| canvas_error(path, e))?
            };
        }
        area = chart.plotting_area().get_pixel_range();
        layout.area_px = ((area.0.start, area.0.end), (area.1.start, area.1.end));
        if let Some(sec) = &plot.secondary {
            let to_x = |x: f64| (x - sec.x_origin) * sec.x_scale;
            let to_y = |y: f64| (y - sec.y_origin) * sec.y_scale;
            let (sx, sy) = ((to_x(xl), to_x(xr)), (to_y(ya), to_y(yb)));
            let (tx, ty) = (nice_ticks(sx.0, sx.1), nice_ticks(sy.0, sy.1));
            let (span_x, span_y) = ((sx.1 - sx.0).abs(), (sy.1 - sy.0).abs());
            let mut dual = chart.set_secondary_coord(
                FixedTicks { range: sx.0..sx.1, ticks: tx.clone() },
                FixedTicks { range: sy.0..sy.1, ticks: ty.clone() },
            );
            let at = |x2: f64, y2: f64| dual.borrow_secondary().backend_coord(&(x2, y2));
            layout.top_ticks = tx
                .iter()
                .map(|&v| Tick { value: v, label: tick_label(v, span_x), screen_px: at(v, sy.0).0 })
                .collect();
            layout.right_ticks = ty
                .iter()
                .map(|&v| Tick { value: v, label: tick_label(v, span_y), screen_px: at(sx.0, v).1 })
                .collect();
            first_axes!(dual);
            dual.configure_secondary_axes()
                .x_desc(&sec.x_label)
                .y_desc(&sec.y_label)
                .x_label_formatter(&|v| tick_label(*v, span_x))
                .y_label_formatter(&|v| tick_label(*v, span_y))
                .label_style((FONT_FAMILY, 14))
                .draw()
                .map_err(|e| canvas_error(path, e))?;
        } else {
            first_axes!(chart);
        }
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
    // plotters maps the axes' ends onto the first and the last pixel of the area (not onto its
    // outer edges): the raster takes the same map, so that a sample sits under its tick.
    let (aw, ah) = ((ax.end - ax.start - 1).max(1) as f64, (ay.end - ay.start - 1).max(1) as f64);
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
        .map(|px| index(left + (px - ax.start) as f64 / aw * (right - left), x0, hx, cols))
        .collect();
    for py in ay.clone() {
        let y = top + (py - ay.start) as f64 / ah * (bottom - top);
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
    crate::io::image::write_png_rgb8(path, w as usize, h as usize, buf)?;
    Ok(layout)
}

/// A linear axis whose ticks are given: the second axes' ticks sit at round values of their
/// own units, not at those plotters would choose for the first.
struct FixedTicks {
    range: std::ops::Range<f64>,
    ticks: Vec<f64>,
}

impl Ranged for FixedTicks {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        // plotters' own linear map, so that both axes put a value on the same screen pixel.
        plotters::coord::types::RangedCoordf64::from(self.range.clone()).map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, _: Hint) -> Vec<f64> {
        self.ticks.clone()
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.range.clone()
    }
}

/// Round tick values (1, 2 or 5 × 10ⁿ apart, about five of them) inside `a..b` (either order),
/// ascending.
pub(crate) fn nice_ticks(a: f64, b: f64) -> Vec<f64> {
    let (lo, hi) = (a.min(b), a.max(b));
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) {
        return Vec::new();
    }
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|&s| s >= raw).unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    // Integer multiples of the step, so that 0 is exactly 0 and no sum drifts.
    (first..=last).map(|i| i as f64 * step).collect()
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
