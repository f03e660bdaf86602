//! Histograms side by side, e.g. the paper's Fig. 11: (a) every pixel's displacement
//! magnitude, (b) the plume's pixels only.

use std::path::Path;

use plotters::prelude::*;

use super::field::finite_range;
use super::{canvas_error, ensure_font, tick_label, FONT_FAMILY};
use crate::volume::{Error, Result};

/// One panel of [`write_histograms_png`].
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramPanel<'a> {
    /// Panel title, e.g. `"(a) full field"`.
    pub title: String,
    /// The values (non-finite ones are left out).
    pub values: &'a [f32],
    /// Axis label with unit, e.g. `"|w| (px)"`.
    pub x_label: String,
    /// Count axis label, e.g. `"pixels"`.
    pub count_label: String,
    /// Number of bins (at least 1).
    pub bins: usize,
    /// Logarithmic count axis (the background dominates the full field).
    pub log_counts: bool,
}

/// Bin edges (`bins + 1`, from the smallest to the largest finite value) and counts; the
/// largest value falls in the last bin.
pub(crate) fn histogram(values: &[f32], bins: usize) -> (Vec<f64>, Vec<u64>) {
    let bins = bins.max(1);
    let (lo, mut hi) = finite_range(values.iter().copied());
    if !(hi > lo) {
        hi = lo + 1.0;
    }
    let width = (hi - lo) / bins as f64;
    let edges = (0..=bins).map(|k| lo + k as f64 * width).collect();
    let mut counts = vec![0u64; bins];
    for &v in values {
        if v.is_finite() {
            let k = (((v as f64 - lo) / width) as usize).min(bins - 1);
            counts[k] += 1;
        }
    }
    (edges, counts)
}

/// Draws the panels side by side as one PNG. Atomic.
pub fn write_histograms_png(path: &Path, panels: &[HistogramPanel]) -> Result<()> {
    if panels.is_empty() {
        return Err(Error::param("histogram picture", format!("{}: no panels", path.display())));
    }
    ensure_font()?;
    let (pw, h) = (480u32, 400u32);
    let w = pw * panels.len() as u32;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let areas = root.split_evenly((1, panels.len()));
        for (panel, area) in panels.iter().zip(&areas) {
            let (edges, counts) = histogram(panel.values, panel.bins);
            let (x0, x1) = (edges[0], edges[edges.len() - 1]);
            let cmax = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
            let mut b = ChartBuilder::on(area);
            b.caption(&panel.title, (FONT_FAMILY, 18)).margin(12).x_label_area_size(45).y_label_area_size(65);
            let colour = RGBColor(40, 90, 160);
            let bars = counts.iter().enumerate().filter(|(_, &c)| c > 0);
            if panel.log_counts {
                let mut chart = b
                    .build_cartesian_2d(x0..x1, (0.5..cmax * 2.0).log_scale())
                    .map_err(|e| canvas_error(path, e))?;
                chart
                    .configure_mesh()
                    .x_desc(&panel.x_label)
                    .y_desc(&panel.count_label)
                    .x_label_formatter(&|v| tick_label(*v, x1 - x0))
                    .y_label_formatter(&|v| format!("{v:.0}"))
                    .label_style((FONT_FAMILY, 13))
                    .draw()
                    .map_err(|e| canvas_error(path, e))?;
                chart
                    .draw_series(bars.map(|(k, &c)| {
                        Rectangle::new([(edges[k], 0.5), (edges[k + 1], c as f64)], colour.filled())
                    }))
                    .map_err(|e| canvas_error(path, e))?;
            } else {
                let mut chart =
                    b.build_cartesian_2d(x0..x1, 0.0..cmax * 1.05).map_err(|e| canvas_error(path, e))?;
                chart
                    .configure_mesh()
                    .x_desc(&panel.x_label)
                    .y_desc(&panel.count_label)
                    .x_label_formatter(&|v| tick_label(*v, x1 - x0))
                    .y_label_formatter(&|v| format!("{v:.0}"))
                    .label_style((FONT_FAMILY, 13))
                    .draw()
                    .map_err(|e| canvas_error(path, e))?;
                chart
                    .draw_series(bars.map(|(k, &c)| {
                        Rectangle::new([(edges[k], 0.0), (edges[k + 1], c as f64)], colour.filled())
                    }))
                    .map_err(|e| canvas_error(path, e))?;
            }
        }
        root.present().map_err(|e| canvas_error(path, e))?;
    }
    Ok(crate::io::image::write_png_rgb8(path, w as usize, h as usize, buf)?)
}
