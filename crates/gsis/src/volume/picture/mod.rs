//! PNG pictures of the results: scalar fields with colour bars, displacement histograms (the
//! paper's Fig. 11) and a shaded view of the iso-surface (its Figs. 14–17), drawn with
//! plotters and an embedded DejaVu Sans font (licence in `DejaVuSans-LICENSE.txt`).

mod colour;
mod field;
mod histogram;
mod lines;
mod render;

pub use colour::ColourMap;
pub use field::{write_field_png, FieldLayout, FieldPlot, SecondaryAxes, Tick};
pub use histogram::{write_histograms_png, HistogramPanel};
pub use lines::{
    line_figure_svg, minus_sign, write_line_figure_png, LineFigure, Panel, Series, SERIES_COLOURS,
};
pub use render::{render_mesh, write_mesh_png, MeshView, Segment};

use std::path::Path;
use std::sync::OnceLock;

use crate::volume::{Error, Result};

/// The font family name the pictures register and use.
pub(crate) const FONT_FAMILY: &str = "sans-serif";

/// DejaVu Sans, so pictures need no system fonts.
static FONT: &[u8] = include_bytes!("DejaVuSans.ttf");

/// Registers the embedded font with plotters once.
pub(crate) fn ensure_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, plotters::style::FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(Error::stage("picture", "the embedded font could not be loaded"))
    }
}

/// A tick label for an axis spanning `span`: enough decimals to tell ticks apart, no "-0",
/// and the typographic minus sign (U+2212) of printed figures instead of a hyphen.
pub(crate) fn tick_label(v: f64, span: f64) -> String {
    lines::minus_sign(tick_label_ascii(v, span))
}

fn tick_label_ascii(v: f64, span: f64) -> String {
    let decimals = if span > 0.0 && span.is_finite() {
        (1.0 - span.log10().floor()).clamp(0.0, 6.0) as usize
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// A drawing failure of plotters, naming the picture.
pub(crate) fn canvas_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::stage("picture", format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests;
