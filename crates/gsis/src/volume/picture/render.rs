//! A shaded view of the iso-surface (the paper's rendered plumes, Figs. 14–17): orthographic
//! projection, z-buffer, Gouraud-interpolated Lambert shading, beams drawn as segments (their
//! hidden parts paler), an axis triad and a title.

use std::path::Path;

use plotters::prelude::*;

use super::{canvas_error, ensure_font, FONT_FAMILY};
use crate::volume::mesh::Mesh;
use crate::volume::Result;

/// Where the view looks from and what it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshView {
    /// Azimuth of the viewer around +Z from +X, degrees.
    pub azimuth_deg: f64,
    /// Elevation of the viewer above the XY plane, degrees.
    pub elevation_deg: f64,
    /// Picture width, pixels.
    pub width_px: u32,
    /// Picture height, pixels.
    pub height_px: u32,
    /// Title drawn at the top.
    pub title: String,
    /// Surface colour (lit).
    pub colour: [u8; 3],
}

impl Default for MeshView {
    fn default() -> Self {
        MeshView {
            azimuth_deg: -60.0,
            elevation_deg: 25.0,
            width_px: 800,
            height_px: 600,
            title: String::new(),
            colour: [70, 140, 210],
        }
    }
}

/// A line drawn over the surface (a laser beam), world mm.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Start, mm.
    pub from_mm: [f64; 3],
    /// End, mm.
    pub to_mm: [f64; 3],
    /// Colour where visible (hidden parts are drawn paler).
    pub colour: [u8; 3],
}

struct Camera {
    right: [f64; 3],
    up: [f64; 3],
    toward: [f64; 3],
    centre: [f64; 2],
    scale: f64,
    w: f64,
    h: f64,
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Camera {
    /// Screen x, y (pixels, y down) and depth (larger is nearer the viewer).
    fn project(&self, p: [f64; 3]) -> [f64; 3] {
        [
            0.5 * self.w + (dot(p, self.right) - self.centre[0]) * self.scale,
            0.5 * self.h - (dot(p, self.up) - self.centre[1]) * self.scale,
            dot(p, self.toward),
        ]
    }
}

/// The orthographic camera that fits every vertex and segment end of the view into 85 % of
/// the picture: its `scale` is picture pixels per mm (the same everywhere, which is what lets
/// [`write_mesh_png`] draw a scale bar).
fn fit_camera(mesh: &Mesh, view: &MeshView, segments: &[Segment]) -> Camera {
    let (w, h) = (view.width_px.clamp(64, 8000), view.height_px.clamp(64, 8000));
    let (az, el) = (view.azimuth_deg.to_radians(), view.elevation_deg.to_radians());
    let toward = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
    let right = [-az.sin(), az.cos(), 0.0];
    let up = [
        toward[1] * right[2] - toward[2] * right[1],
        toward[2] * right[0] - toward[0] * right[2],
        toward[0] * right[1] - toward[1] * right[0],
    ];
    let pts = mesh
        .vertices
        .iter()
        .map(|v| [v[0] as f64, v[1] as f64, v[2] as f64])
        .chain(segments.iter().flat_map(|s| [s.from_mm, s.to_mm]));
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in pts {
        let q = [dot(p, right), dot(p, up)];
        for k in 0..2 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    if !(hi[0] >= lo[0]) {
        (lo, hi) = ([-1.0; 2], [1.0; 2]);
    }
    let span = [(hi[0] - lo[0]).max(1e-9), (hi[1] - lo[1]).max(1e-9)];
    let scale = (0.85 * w as f64 / span[0]).min(0.80 * h as f64 / span[1]);
    Camera {
        right,
        up,
        toward,
        centre: [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])],
        scale,
        w: w as f64,
        h: h as f64,
    }
}

/// Renders the mesh (and segments) to an RGB buffer `(height, width, 3)`, returning it with
/// its width and height.
pub fn render_mesh(mesh: &Mesh, view: &MeshView, segments: &[Segment]) -> (u32, u32, Vec<u8>) {
    let (w, h) = (view.width_px.clamp(64, 8000), view.height_px.clamp(64, 8000));
    let cam = fit_camera(mesh, view, segments);
    let Camera { right, up, toward, .. } = cam;
    // Light from above-right of the viewer.
    let l = {
        let v = [
            toward[0] + 0.5 * up[0] + 0.4 * right[0],
            toward[1] + 0.5 * up[1] + 0.4 * right[1],
            toward[2] + 0.5 * up[2] + 0.4 * right[2],
        ];
        let n = dot(v, v).sqrt();
        v.map(|x| x / n)
    };

    let (wi, hi_px) = (w as usize, h as usize);
    let mut rgb = vec![0u8; wi * hi_px * 3];
    for (k, px) in rgb.chunks_exact_mut(3).enumerate() {
        // A soft vertical gradient behind the plume.
        let t = (k / wi) as f64 / hi_px as f64;
        let g = (250.0 - 30.0 * t) as u8;
        px.copy_from_slice(&[g, g, g.saturating_add(3)]);
    }
    let mut depth = vec![f64::NEG_INFINITY; wi * hi_px];
    let proj: Vec<[f64; 3]> =
        mesh.vertices.iter().map(|v| cam.project([v[0] as f64, v[1] as f64, v[2] as f64])).collect();
    let shade: Vec<f64> = mesh
        .normals
        .iter()
        .map(|n| {
            let n = [n[0] as f64, n[1] as f64, n[2] as f64];
            0.22 + 0.78 * dot(n, l).max(0.0)
        })
        .collect();
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| proj[i as usize]);
        let [sa, sb, sc] = t.map(|i| shade.get(i as usize).copied().unwrap_or(1.0));
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = a[0].min(b[0]).min(c[0]).floor().max(0.0) as usize;
        let x1 = (a[0].max(b[0]).max(c[0]).ceil() as usize).min(wi.saturating_sub(1));
        let y0 = a[1].min(b[1]).min(c[1]).floor().max(0.0) as usize;
        let y1 = (a[1].max(b[1]).max(c[1]).ceil() as usize).min(hi_px.saturating_sub(1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) / area;
                let w1 = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * a[2] + w1 * b[2] + w2 * c[2];
                let k = y * wi + x;
                if z > depth[k] {
                    depth[k] = z;
                    let s = w0 * sa + w1 * sb + w2 * sc;
                    let o = 3 * k;
                    for ch in 0..3 {
                        rgb[o + ch] = (view.colour[ch] as f64 * s).min(255.0) as u8;
                    }
                }
            }
        }
    }
    for s in segments {
        let (p, q) = (cam.project(s.from_mm), cam.project(s.to_mm));
        let n = ((q[0] - p[0]).abs().max((q[1] - p[1]).abs()).ceil() as usize).max(1) * 2;
        for i in 0..=n {
            let f = i as f64 / n as f64;
            let r = [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1]), p[2] + f * (q[2] - p[2])];
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (x, y) = (r[0] as i64 + dx, r[1] as i64 + dy);
                if x < 0 || y < 0 || x as usize >= wi || y as usize >= hi_px {
                    continue;
                }
                let k = y as usize * wi + x as usize;
                let hidden = depth[k] > r[2] + 1e-6;
                let o = 3 * k;
                for ch in 0..3 {
                    let c = s.colour[ch] as f64;
                    rgb[o + ch] = if hidden { (0.6 * rgb[o + ch] as f64 + 0.4 * c) as u8 } else { c as u8 };
                }
            }
        }
    }
    (w, h, rgb)
}

/// A scale bar's length: 1, 2 or 5 × 10^k mm, the largest not over `max_mm`.
pub(crate) fn scale_bar_mm(max_mm: f64) -> f64 {
    if !(max_mm > 0.0 && max_mm.is_finite()) {
        return 1.0;
    }
    let p = 10f64.powf(max_mm.log10().floor());
    [5.0, 2.0, 1.0].into_iter().map(|m| m * p).find(|&l| l <= max_mm * (1.0 + 1e-12)).unwrap_or(p)
}

/// Renders the mesh as a PNG with a title, the X/Y/Z axis triad and a scale bar in mm (the
/// view is orthographic: one scale everywhere). Atomic.
pub fn write_mesh_png(path: &Path, mesh: &Mesh, view: &MeshView, segments: &[Segment]) -> Result<()> {
    ensure_font()?;
    let (w, h, mut rgb) = render_mesh(mesh, view, segments);
    let (az, el) = (view.azimuth_deg.to_radians(), view.elevation_deg.to_radians());
    let right = [-az.sin(), az.cos(), 0.0];
    let toward = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
    let up = [
        toward[1] * right[2] - toward[2] * right[1],
        toward[2] * right[0] - toward[0] * right[2],
        toward[0] * right[1] - toward[1] * right[0],
    ];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.draw(&Text::new(view.title.clone(), (12, 10), (FONT_FAMILY, 20).into_font()))
            .map_err(|e| canvas_error(path, e))?;
        let o = (50i32, h as i32 - 50);
        for (axis, name, colour) in
            [([1.0, 0.0, 0.0], "X", RED), ([0.0, 1.0, 0.0], "Y", GREEN), ([0.0, 0.0, 1.0], "Z", BLUE)]
        {
            let e = (o.0 + (35.0 * dot(axis, right)) as i32, o.1 - (35.0 * dot(axis, up)) as i32);
            root.draw(&PathElement::new(vec![o, e], colour.stroke_width(2)))
                .map_err(|e| canvas_error(path, e))?;
            root.draw(&Text::new(name, (e.0 + 2, e.1 - 8), (FONT_FAMILY, 14).into_font().color(&colour)))
                .map_err(|e| canvas_error(path, e))?;
        }
        // The scale bar, about a quarter of the picture wide, bottom right.
        let px_per_mm = fit_camera(mesh, view, segments).scale;
        let bar_mm = scale_bar_mm(0.25 * w as f64 / px_per_mm);
        let bar_px = (bar_mm * px_per_mm).round() as i32;
        let (x1, y) = (w as i32 - 30, h as i32 - 30);
        let black = RGBColor(20, 20, 20);
        for seg in [
            vec![(x1 - bar_px, y), (x1, y)],
            vec![(x1 - bar_px, y - 6), (x1 - bar_px, y + 6)],
            vec![(x1, y - 6), (x1, y + 6)],
        ] {
            root.draw(&PathElement::new(seg, black.stroke_width(2))).map_err(|e| canvas_error(path, e))?;
        }
        let label = format!("{} mm", super::tick_label(bar_mm, bar_mm));
        root.draw(&Text::new(label, (x1 - bar_px, y - 24), (FONT_FAMILY, 15).into_font().color(&black)))
            .map_err(|e| canvas_error(path, e))?;
        root.draw(&Text::new("world axes, mm", (o.0 - 30, o.1 + 20), (FONT_FAMILY, 12).into_font()))
            .map_err(|e| canvas_error(path, e))?;
        root.present().map_err(|e| canvas_error(path, e))?;
    }
    Ok(crate::io::image::write_png_rgb8(path, w as usize, h as usize, rgb)?)
}
