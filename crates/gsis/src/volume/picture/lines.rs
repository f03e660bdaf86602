//! Line plots of the report (diameter and centre along Z, each beam's path length over the
//! frames): one drawing for both SVG (inline in index.html) and PNG, with 95 % bands where the
//! run has intervals.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{canvas_error, ensure_font, tick_label, FONT_FAMILY};
use crate::volume::{Error, Result};

/// One curve of a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Line colour, RGB.
    pub colour: [u8; 3],
    /// `(x, y)` in the axes' units; non-finite points are left out.
    pub points: Vec<(f64, f64)>,
    /// `(x, low, high)` of the 95 % band, drawn shaded under the curve (empty: none).
    pub band: Vec<(f64, f64, f64)>,
}

/// One panel: axes with units and its curves.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// Horizontal axis label with unit.
    pub x_label: String,
    /// Vertical axis label with unit.
    pub y_label: String,
    /// The curves.
    pub series: Vec<Series>,
    /// Names of the integer x positions 0, 1, … (frames); empty: numeric ticks.
    pub x_names: Vec<String>,
}

/// Panels side by side, each `panel_px` = (width, height) pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFigure {
    /// The panels, left to right.
    pub panels: Vec<Panel>,
    /// Size of one panel, pixels.
    pub panel_px: (u32, u32),
}

/// Colours of successive curves (Okabe–Ito, told apart with colour-blind sight too).
pub const SERIES_COLOURS: [[u8; 3]; 6] =
    [[0, 114, 178], [213, 94, 0], [0, 158, 115], [204, 121, 167], [230, 159, 0], [86, 180, 233]];

/// A tick label with the typographic minus sign (U+2212), as figures are printed.
pub fn minus_sign(s: String) -> String {
    match s.strip_prefix('-') {
        Some(rest) => format!("\u{2212}{rest}"),
        None => s,
    }
}

fn bounds(p: &Panel) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in &p.series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
        }
        for &(x, lo, hi) in &s.band {
            if x.is_finite() && lo.is_finite() && hi.is_finite() {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(lo), y1.max(hi));
            }
        }
    }
    if x0 > x1 {
        (x0, x1) = (0.0, 1.0);
    }
    if y0 > y1 {
        (y0, y1) = (0.0, 1.0);
    }
    if x1 - x0 <= 0.0 {
        (x0, x1) = (x0 - 0.5, x1 + 0.5);
    }
    let pad = if y1 > y0 { 0.08 * (y1 - y0) } else { 0.05 * y0.abs().max(1.0) };
    ((x0, x1), (y0 - pad, y1 + pad))
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &LineFigure,
) -> std::result::Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((1, fig.panels.len().max(1)));
    for (area, p) in areas.iter().zip(&fig.panels) {
        let ((mut x0, mut x1), (y0, y1)) = bounds(p);
        if !p.x_names.is_empty() {
            // Room for the first and last names, centred on their ticks.
            (x0, x1) = (x0 - 0.3, x1 + 0.3);
        }
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, (FONT_FAMILY, 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        let names = p.x_names.clone();
        let x_fmt = move |v: &f64| {
            if names.is_empty() {
                tick_label(*v, x1 - x0)
            } else {
                let i = v.round();
                if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                    names[i as usize].clone()
                } else {
                    String::new()
                }
            }
        };
        let y_fmt = |v: &f64| tick_label(*v, y1 - y0);
        let mut mesh = chart.configure_mesh();
        mesh.light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(215, 215, 215))
            .x_desc(&p.x_label)
            .y_desc(&p.y_label)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .label_style((FONT_FAMILY, 13));
        if !p.x_names.is_empty() {
            mesh.x_labels(p.x_names.len().clamp(2, 12));
        }
        mesh.draw().map_err(|e| e.to_string())?;
        for s in &p.series {
            let c = RGBColor(s.colour[0], s.colour[1], s.colour[2]);
            let band: Vec<&(f64, f64, f64)> =
                s.band.iter().filter(|b| b.0.is_finite() && b.1.is_finite() && b.2.is_finite()).collect();
            if band.len() >= 2 {
                let mut poly: Vec<(f64, f64)> = band.iter().map(|b| (b.0, b.2)).collect();
                poly.extend(band.iter().rev().map(|b| (b.0, b.1)));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2))))
                    .map_err(|e| e.to_string())?;
            } else {
                for b in band {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(b.0, b.1), (b.0, b.2)],
                            c.stroke_width(1),
                        )))
                        .map_err(|e| e.to_string())?;
                }
            }
            let pts: Vec<(f64, f64)> =
                s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(&s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
            if pts.len() <= 40 {
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
                    .map_err(|e| e.to_string())?;
            }
        }
        if p.series.iter().any(|s| !s.label.is_empty()) {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font((FONT_FAMILY, 13))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

fn size(fig: &LineFigure) -> Result<(u32, u32)> {
    if fig.panels.is_empty() {
        return Err(Error::param("line figure", "no panel to draw"));
    }
    let (w, h) = (fig.panel_px.0.clamp(200, 2000), fig.panel_px.1.clamp(150, 2000));
    Ok((w * fig.panels.len() as u32, h))
}

/// The figure as an SVG document (text as `<text>` in the page's sans-serif font).
pub fn line_figure_svg(fig: &LineFigure) -> Result<String> {
    let (w, h) = size(fig)?;
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (w, h)).into_drawing_area();
        draw(&root, fig).map_err(|e| Error::stage("picture", format!("line figure: {e}")))?;
    }
    Ok(s)
}

/// The figure as a PNG at `path` (embedded DejaVu Sans). Atomic.
pub fn write_line_figure_png(path: &Path, fig: &LineFigure) -> Result<()> {
    ensure_font()?;
    let (w, h) = size(fig)?;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root, fig).map_err(|e| canvas_error(path, e))?;
    }
    Ok(crate::io::image::write_png_rgb8(path, w as usize, h as usize, buf)?)
}
