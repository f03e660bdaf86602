//! `index.html` of a run's output folder: the report a person reads. It opens with each
//! frame's figures read from summary.json itself (beams with their intervals and validity,
//! the diameter and centre along Z, the warnings, each camera's quality figures), then the
//! pictures, then every file of the frame linked; a stream (several frames) adds a frame
//! selector and each beam's path length over the frames.
//!
//! The page is self-contained and works offline: no external resource, one inline script
//! of ours (the frame selector, and a console error for any picture that fails to load, so a
//! browser test sees it). Every number shown carries the JSON pointer of the summary value
//! it shows (`data-key`) and the value itself (`data-value`), so a test can check each one.

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::picture::{line_figure_svg, write_line_figure_png, LineFigure, Panel, Series, SERIES_COLOURS};
use crate::volume::{Error, Result};

/// One entry of the index page: a file written by the run, with a title.
#[derive(Debug, Clone, PartialEq)]
pub struct IndexEntry {
    /// Heading of the entry.
    pub title: String,
    /// Path of the file relative to the folder of `index.html` (forward slashes).
    pub file: String,
    /// A line of explanation under the heading (may be empty).
    pub caption: String,
}

/// Which files the report's line plots are written as (`--figure-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FigureFormat {
    /// SVG only (the default: sharp at any zoom, text selectable).
    #[default]
    Svg,
    /// PNG only.
    Png,
    /// Both; the page shows the SVG and links the PNG.
    Both,
}

impl FigureFormat {
    /// `svg`, `png` or `both`.
    pub fn name(self) -> &'static str {
        match self {
            FigureFormat::Svg => "svg",
            FigureFormat::Png => "png",
            FigureFormat::Both => "both",
        }
    }

    /// Whether SVG files are written.
    pub fn svg(self) -> bool {
        self != FigureFormat::Png
    }

    /// Whether PNG files are written.
    pub fn png(self) -> bool {
        self != FigureFormat::Svg
    }

    /// Writes `fig` as `dir/stem.svg` and/or `dir/stem.png`; returns the file names written,
    /// the one the page shows first.
    pub fn write(self, dir: &Path, stem: &str, fig: &LineFigure) -> Result<Vec<String>> {
        let mut out = Vec::new();
        if self.svg() {
            let svg = line_figure_svg(fig)?;
            crate::io::atomic_write(&dir.join(format!("{stem}.svg")), svg.as_bytes())?;
            out.push(format!("{stem}.svg"));
        }
        if self.png() {
            write_line_figure_png(&dir.join(format!("{stem}.png")), fig)?;
            out.push(format!("{stem}.png"));
        }
        Ok(out)
    }
}

impl std::str::FromStr for FigureFormat {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "svg" => Ok(FigureFormat::Svg),
            "png" => Ok(FigureFormat::Png),
            "both" => Ok(FigureFormat::Both),
            other => Err(Error::param("figure_format", format!("`{other}` is not one of svg, png, both"))),
        }
    }
}

/// Significant digits of the numbers the report shows.
pub const SIGNIFICANT_DIGITS: usize = 4;

/// Escapes text for HTML (also inside double-quoted attributes).
pub(crate) fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// Percent-encodes what a relative URL cannot hold as is (spaces, `#`, `?`, `%`, non-ASCII).
pub fn href(path: &str) -> String {
    let mut o = String::new();
    for b in path.bytes() {
        if b.is_ascii_alphanumeric() || b"/-_.~".contains(&b) {
            o.push(b as char);
        } else {
            o.push_str(&format!("%{b:02X}"));
        }
    }
    o
}

/// `v` to [`SIGNIFICANT_DIGITS`] significant digits, with the typographic minus (U+2212);
/// plain decimals from 10⁻³ to 10⁶, else `1.234e−5`.
pub(crate) fn format_number(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let e = v.abs().log10().floor() as i32;
    let s = if (-3..6).contains(&e) {
        let decimals = (SIGNIFICANT_DIGITS as i32 - 1 - e).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.*e}", SIGNIFICANT_DIGITS - 1)
    };
    s.replace('-', "\u{2212}")
}

/// A JSON pointer (RFC 6901) of `parts`.
fn pointer(parts: &[&str]) -> String {
    parts.iter().map(|p| format!("/{}", p.replace('~', "~0").replace('/', "~1"))).collect()
}

/// The number at `ptr` in `summary`, shown in a span that names it; `–` when absent or null.
fn num(summary: &Value, ptr: &str) -> String {
    match summary.pointer(ptr).and_then(Value::as_f64) {
        Some(v) => format!(
            "<span class=\"num\" data-key=\"{}\" data-value=\"{}\">{}</span>",
            escape(ptr),
            v,
            format_number(v)
        ),
        None => "–".into(),
    }
}

/// `value [low, high]` where the summary has the interval at `ci_ptr`.
fn with_interval(summary: &Value, ptr: &str, ci_ptr: &str) -> String {
    let v = num(summary, ptr);
    match summary.pointer(ci_ptr).and_then(Value::as_array) {
        Some(ci) if ci.len() == 2 => {
            format!(
                "{v} <span class=\"ci\">[{}, {}]</span>",
                num(summary, &format!("{ci_ptr}/0")),
                num(summary, &format!("{ci_ptr}/1"))
            )
        }
        _ => v,
    }
}

/// `(x, y, z)` of the array at `ptr`, each a named number; `–` for null.
fn vector(summary: &Value, ptr: &str) -> String {
    match summary.pointer(ptr).and_then(Value::as_array) {
        Some(a) => {
            let parts: Vec<String> = (0..a.len()).map(|i| num(summary, &format!("{ptr}/{i}"))).collect();
            format!("({})", parts.join(", "))
        }
        None => "–".into(),
    }
}

fn text(v: Option<&Value>) -> String {
    match v {
        Some(Value::String(s)) => escape(s),
        Some(Value::Null) | None => "–".into(),
        Some(other) => escape(&other.to_string()),
    }
}

/// What the page of a run is made from.
#[derive(Debug, Clone)]
pub struct Report<'a> {
    /// The page title, e.g. `gsis: lab-pipe` (the dataset's folder name, never its full path).
    pub title: String,
    /// summary.json as written.
    pub summary: &'a Value,
    /// Titles and captions of the files the run wrote (pictures, volumes); files found in a
    /// frame's folder without an entry are linked by their name.
    pub entries: &'a [IndexEntry],
    /// The format of the report's own plots (path length over the frames).
    pub figure_format: FigureFormat,
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1200px;padding:0 1em;color:#222}\
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}\
table{border-collapse:collapse;margin:.6em 0}th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}\
th{background:#f2f2f2}td.n{text-align:right;font-variant-numeric:tabular-nums}\
.ci{color:#555;white-space:nowrap}.bad{color:#a00;font-weight:bold}.ok{color:#060}\
.warn{background:#fff4e0;border-left:4px solid #e69f00;padding:.3em .6em;margin:.3em 0;list-style:none}\
.gallery{display:grid;grid-template-columns:repeat(auto-fill,minmax(340px,1fr));gap:1em}\
figure{margin:0}img{max-width:100%;border:1px solid #ddd}figcaption{color:#444;font-size:.9em}\
img.plot{border:none}nav{position:sticky;top:0;background:#fff;padding:.4em 0;border-bottom:1px solid #ccc}\
ul.files{columns:2}small{color:#666}";

/// The frame selector and the report of pictures that fail to load (as console errors).
const SCRIPT: &str = r#"(function(){
window.addEventListener("error",function(e){var t=e.target;if(t&&t!==window&&(t.src||t.href)){console.error("gsis report: failed to load "+(t.src||t.href));}},true);
document.addEventListener("DOMContentLoaded",function(){
var sel=document.getElementById("frame-select");if(!sel){return;}
var frames=document.querySelectorAll("section.frame");
function show(i){for(var k=0;k<frames.length;k++){frames[k].hidden=(String(k)!==String(i));}}
sel.addEventListener("change",function(){show(sel.value);});
var h=decodeURIComponent(location.hash.slice(1));
for(var k=0;k<frames.length;k++){if(frames[k].dataset.frame===h){sel.value=String(k);}}
show(sel.value);});
})();"#;

/// Every file below `dir` (relative to `base`, `/`-separated, sorted), hidden files (markers,
/// staging) left out.
fn files_below(base: &Path, rel: &str) -> Vec<String> {
    fn walk(dir: &Path, rel: &str, out: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(dir) else { return };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') {
                continue;
            }
            let r = format!("{rel}/{name}");
            match e.file_type() {
                Ok(t) if t.is_dir() => walk(&e.path(), &r, out),
                Ok(t) if t.is_file() => out.push(r),
                _ => {}
            }
        }
    }
    let mut out = Vec::new();
    walk(&base.join(rel), rel, &mut out);
    out.sort();
    out
}

/// Writes `out_dir/index.html` from `report` (and, for several frames, the plot of each
/// beam's path length over the frames, `path_length.svg|png`); returns the names of the files
/// written, relative to `out_dir`. Atomic.
pub fn write_report(out_dir: &Path, report: &Report) -> Result<Vec<String>> {
    let s = report.summary;
    let frames = s.get("frames").and_then(Value::as_array).cloned().unwrap_or_default();
    let mut written = vec!["index.html".to_string()];
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    h.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    h.push_str(&format!("<title>{}</title>\n<style>{STYLE}</style>\n", escape(&report.title)));
    h.push_str(&format!("<script>{SCRIPT}</script>\n</head>\n<body>\n"));
    h.push_str(&format!("<h1>{}</h1>\n", escape(&report.title)));
    h.push_str(&format!(
        "<p>Dataset <code>{}</code>; started {}; gsis {}; summary schema {}. Displacement {}, \
         tomography {}; {} frame(s); {} s in total.</p>\n",
        text(s.get("dataset")),
        text(s.get("started_at")),
        text(s.get("gsis_version")),
        text(s.get("schema_version")),
        text(s.pointer("/options/flow/method")),
        text(s.pointer("/options/tomo/method")),
        frames.len(),
        num(s, "/timing_s/total"),
    ));

    // Warnings of the run as a whole.
    let warnings = s.get("warnings").and_then(Value::as_array).cloned().unwrap_or_default();
    let run_warnings: Vec<usize> =
        (0..warnings.len()).filter(|&i| warnings[i].get("frame").is_none_or(Value::is_null)).collect();
    if !run_warnings.is_empty() {
        h.push_str("<h2>Warnings of the run</h2>\n<ul class=\"warnings\">\n");
        for i in run_warnings {
            h.push_str(&warning_item(&warnings[i]));
        }
        h.push_str("</ul>\n");
    }

    if frames.len() > 1 {
        h.push_str("<nav><label>Frame <select id=\"frame-select\">");
        for (i, f) in frames.iter().enumerate() {
            h.push_str(&format!("<option value=\"{i}\">{}</option>", text(f.get("frame"))));
        }
        h.push_str("</select></label> (without scripts every frame is shown below)</nav>\n");
        let fig = path_length_figure(&frames);
        let files = report.figure_format.write(out_dir, "path_length", &fig)?;
        h.push_str("<h2>Path length over the frames</h2>\n");
        h.push_str(&plot_html(
            &files,
            "each beam's path length over the frames, 95 % band where the run has intervals",
        ));
        written.extend(files);
    }

    for (i, f) in frames.iter().enumerate() {
        h.push_str(&frame_section(out_dir, s, i, f, &warnings, report.entries));
    }

    h.push_str(&run_section(s));
    h.push_str("<h2>Files of the run</h2>\n<ul class=\"files\">\n");
    // Every file beside index.html: those of this run and any the caller writes (a stream's
    // frames.jsonl and density.pvd).
    let mut top: Vec<String> = std::fs::read_dir(out_dir)
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.starts_with('.') && n != "index.html")
                .collect()
        })
        .unwrap_or_default();
    for f in written.iter().skip(1) {
        if !top.contains(f) {
            top.push(f.clone());
        }
    }
    if !top.iter().any(|f| f == "summary.json") {
        top.push("summary.json".into());
    }
    top.sort();
    for f in &top {
        let caption = match f.as_str() {
            "summary.json" => " — every figure of the run (docs/summary.md)",
            "frames.jsonl" => " — one summary row per frame, as each completed",
            "density.pvd" => " — the frames' volumes as a ParaView time series",
            _ => "",
        };
        h.push_str(&format!("<li><a href=\"{}\">{}</a>{caption}</li>\n", href(f), escape(f)));
    }
    h.push_str("</ul>\n");
    h.push_str(&format!("<p><small>written by gsis {}</small></p>\n</body>\n</html>\n", crate::VERSION));
    crate::io::atomic_write(&out_dir.join("index.html"), h.as_bytes())?;
    Ok(written)
}

fn warning_item(w: &Value) -> String {
    let mut where_ = Vec::new();
    if let Some(c) = w.get("camera").and_then(Value::as_str) {
        where_.push(format!("camera {}", escape(c)));
    }
    format!(
        "<li class=\"warn\"><code>{}</code>{} {}</li>\n",
        text(w.get("code")),
        if where_.is_empty() { String::new() } else { format!(" ({})", where_.join(", ")) },
        text(w.get("message"))
    )
}

/// An `<img>` of the first file, links to all.
fn plot_html(files: &[String], caption: &str) -> String {
    let Some(first) = files.first() else { return String::new() };
    let links: Vec<String> = files
        .iter()
        .map(|f| format!("<a href=\"{}\">{}</a>", href(f), escape(f.rsplit('/').next().unwrap_or(f))))
        .collect();
    format!(
        "<figure><img class=\"plot\" src=\"{}\" alt=\"{}\"><figcaption>{} ({})</figcaption></figure>\n",
        href(first),
        escape(caption),
        escape(caption),
        links.join(", ")
    )
}

fn path_length_figure(frames: &[Value]) -> LineFigure {
    let mut names: Vec<String> = Vec::new();
    for f in frames {
        for b in f.get("beams").and_then(Value::as_array).into_iter().flatten() {
            if let Some(n) = b.get("name").and_then(Value::as_str) {
                if !names.iter().any(|x| x == n) {
                    names.push(n.to_string());
                }
            }
        }
    }
    let series =
        names
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let mut points = Vec::new();
                let mut band = Vec::new();
                for (i, f) in frames.iter().enumerate() {
                    let Some(b) = f.get("beams").and_then(Value::as_array).and_then(|bs| {
                        bs.iter().find(|b| b.get("name").and_then(Value::as_str) == Some(name))
                    }) else {
                        continue;
                    };
                    if let Some(p) = b.get("path_length_mm").and_then(Value::as_f64) {
                        points.push((i as f64, p));
                    }
                    if let Some(ci) = b.get("path_length_ci95_mm").and_then(Value::as_array) {
                        if let (Some(lo), Some(hi)) =
                            (ci.first().and_then(Value::as_f64), ci.get(1).and_then(Value::as_f64))
                        {
                            band.push((i as f64, lo, hi));
                        }
                    }
                }
                Series { label: name.clone(), colour: SERIES_COLOURS[k % SERIES_COLOURS.len()], points, band }
            })
            .collect();
    LineFigure {
        panels: vec![Panel {
            title: "Path length of each beam over the frames".into(),
            x_label: "frame".into(),
            y_label: "path length (mm)".into(),
            series,
            x_names: frames
                .iter()
                .map(|f| f.get("frame").and_then(Value::as_str).unwrap_or("").to_string())
                .collect(),
        }],
        panel_px: (900, 380),
    }
}

fn frame_section(
    out_dir: &Path,
    s: &Value,
    i: usize,
    f: &Value,
    warnings: &[Value],
    entries: &[IndexEntry],
) -> String {
    let name = f.get("frame").and_then(Value::as_str).unwrap_or("");
    let fp = |k: &str| format!("/frames/{i}/{k}");
    let mut h = format!("<section class=\"frame\" id=\"frame-{i}\" data-frame=\"{}\">\n", escape(name));
    h.push_str(&format!("<h2>Frame {}</h2>\n", escape(name)));
    let nslices = f.get("slices").and_then(Value::as_array).map(Vec::len).unwrap_or(0);
    h.push_str("<table class=\"figures\">\n");
    h.push_str(&format!(
        "<tr><th>peak Δρ (kg/m³)</th><td class=\"n\">{}</td></tr>\n",
        num(s, &fp("peak_delta_density_kg_m3"))
    ));
    h.push_str(&format!(
        "<tr><th>peak ρ (kg/m³)</th><td class=\"n\">{}</td></tr>\n",
        num(s, &fp("peak_density_kg_m3"))
    ));
    h.push_str(&format!("<tr><th>plume slices</th><td class=\"n\">{nslices}</td></tr>\n"));
    if let Some(wf) = f.get("wedge_fill") {
        h.push_str(&format!(
            "<tr><th>wedge fill hold-out error (fraction)</th><td class=\"n\">{} ({})</td></tr>\n",
            num(s, &fp("wedge_fill/holdout_error_rel")),
            if wf.get("filled").and_then(Value::as_bool) == Some(true) { "filled" } else { "not filled" }
        ));
    }
    h.push_str("</table>\n");

    // Beams.
    h.push_str(
        "<h3>Beams</h3>\n<table class=\"beams\">\n<tr><th>beam</th><th>path length (mm) [95 %]</th>\
        <th>column density (kg/m²) [95 %]</th><th>equivalent path (mm)</th><th>mean Δρ (kg/m³)</th>\
        <th>entry (mm)</th><th>exit (mm)</th><th>valid</th><th>flags</th></tr>\n",
    );
    for (j, b) in f.get("beams").and_then(Value::as_array).into_iter().flatten().enumerate() {
        let bp = |k: &str| format!("/frames/{i}/beams/{j}/{k}");
        let valid = b.get("valid").and_then(Value::as_bool);
        let flags: Vec<String> = b
            .get("flags")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(Value::as_str)
            .map(|x| format!("<code>{}</code>", escape(x)))
            .collect();
        h.push_str(&format!(
            "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>\
             <td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td><td>{}</td></tr>\n",
            text(b.get("name")),
            with_interval(s, &bp("path_length_mm"), &bp("path_length_ci95_mm")),
            with_interval(s, &bp("column_density_kg_m2"), &bp("column_density_ci95_kg_m2")),
            num(s, &bp("equivalent_path_length_mm")),
            num(s, &bp("mean_delta_density_kg_m3")),
            vector(s, &bp("entry_mm")),
            vector(s, &bp("exit_mm")),
            match valid {
                Some(true) => "<span class=\"ok\">yes</span>",
                Some(false) => "<span class=\"bad\">no</span>",
                None => "–",
            },
            flags.join(" ")
        ));
    }
    h.push_str("</table>\n");

    // Diameter and centre along Z.
    let profile: Vec<&IndexEntry> = entries
        .iter()
        .filter(|e| e.file == format!("{name}/profile.svg") || e.file == format!("{name}/profile.png"))
        .collect();
    h.push_str("<h3>Diameter and centre along Z</h3>\n");
    if profile.is_empty() {
        h.push_str("<p>No plot (no plume slice, or a frame adopted from an earlier run).</p>\n");
    } else {
        let files: Vec<String> = profile.iter().map(|e| e.file.clone()).collect();
        h.push_str(&plot_html(
            &files,
            "plume diameter (95 % band where the run has intervals) and centre X, Y along Z",
        ));
    }

    // Warnings of this frame.
    let mine: Vec<&Value> =
        warnings.iter().filter(|w| w.get("frame").and_then(Value::as_str) == Some(name)).collect();
    h.push_str("<h3>Warnings</h3>\n");
    if mine.is_empty() {
        h.push_str("<p class=\"ok\">none</p>\n");
    } else {
        h.push_str("<ul class=\"warnings\">\n");
        for w in mine {
            h.push_str(&warning_item(w));
        }
        h.push_str("</ul>\n");
    }

    // Each camera's quality figures (docs/dataset.md section 8).
    let cams = f.get("cameras").and_then(Value::as_array).cloned().unwrap_or_default();
    if !cams.is_empty() {
        h.push_str("<h3>Cameras</h3>\n<table class=\"cameras\">\n<tr><th>camera</th><th>motion (u, v) (px)</th>\
            <th>roll (°)</th><th>gain</th><th>masked fraction</th><th>background residual (px)</th><th>used</th></tr>\n");
        for (k, c) in cams.iter().enumerate() {
            let cp = |key: &str| format!("/frames/{i}/cameras/{k}/{key}");
            h.push_str(&format!(
                "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>\
                 <td class=\"n\">{}</td><td>{}</td></tr>\n",
                text(c.get("camera")),
                vector(s, &cp("motion_px")),
                num(s, &cp("roll_deg")),
                num(s, &cp("gain")),
                num(s, &cp("masked_fraction")),
                num(s, &cp("background_residual_px")),
                match c.get("used").and_then(Value::as_bool) {
                    Some(true) => "<span class=\"ok\">yes</span>",
                    Some(false) => "<span class=\"bad\">no</span>",
                    None => "–",
                }
            ));
        }
        h.push_str("</table>\n");
    }

    // Pictures, then every file of the frame.
    let files = files_below(out_dir, name);
    let title_of = |file: &str| entries.iter().find(|e| e.file == file);
    // The run's own order (the volume's pictures, then each camera's), then any other.
    let is_picture = |f: &String| f.ends_with(".png") && !f.ends_with("/profile.png");
    let mut pngs: Vec<&String> = entries
        .iter()
        .filter_map(|e| files.iter().find(|f| **f == e.file))
        .filter(|f| is_picture(f))
        .collect();
    let known: Vec<String> = pngs.iter().map(|f| f.to_string()).collect();
    pngs.extend(files.iter().filter(|f| is_picture(f) && !known.contains(f)));
    if !pngs.is_empty() {
        h.push_str("<h3>Pictures</h3>\n<div class=\"gallery\">\n");
        for f in pngs {
            let (title, caption) = match title_of(f) {
                Some(e) => (e.title.clone(), e.caption.clone()),
                None => (f.clone(), String::new()),
            };
            h.push_str(&format!(
                "<figure><a href=\"{u}\"><img src=\"{u}\" alt=\"{t}\"></a><figcaption><b>{t}</b>{c}</figcaption></figure>\n",
                u = href(f),
                t = escape(&title),
                c = if caption.is_empty() { String::new() } else { format!(" — {}", escape(&caption)) }
            ));
        }
        h.push_str("</div>\n");
    }
    h.push_str("<h3>Files</h3>\n<ul class=\"files\">\n");
    for f in &files {
        let caption = title_of(f).map(|e| format!(" — {}", escape(&e.title))).unwrap_or_default();
        h.push_str(&format!("<li><a href=\"{}\">{}</a>{caption}</li>\n", href(f), escape(f)));
    }
    h.push_str("</ul>\n</section>\n");
    h
}

fn run_section(s: &Value) -> String {
    let mut h = String::from("<h2>The run</h2>\n<table class=\"run\">\n");
    let rows: [(&str, &str); 11] = [
        ("ambient density ρ0 (kg/m³)", "/ambient/density_kg_m3"),
        ("ambient refractive index n0", "/ambient/refractive_index"),
        ("temperature (°C)", "/ambient/temperature_c"),
        ("pressure (Pa)", "/ambient/pressure_pa"),
        ("relative humidity (fraction)", "/ambient/relative_humidity"),
        ("Gladstone–Dale constant of the plume (m³/kg)", "/gladstone_dale_m3_per_kg"),
        ("voxel h (mm)", "/grid/voxel_mm"),
        ("voxels per side", "/grid/n"),
        ("slices", "/grid/nz"),
        ("slice spacing Δz (mm)", "/grid/dz_mm"),
        ("mask threshold (fraction of slice peak)", "/options/threshold"),
    ];
    for (label, ptr) in rows {
        h.push_str(&format!("<tr><th>{}</th><td class=\"n\">{}</td></tr>\n", escape(label), num(s, ptr)));
    }
    h.push_str("</table>\n");
    if let Some(cams) = s.get("cameras").and_then(Value::as_array) {
        h.push_str("<h3>Camera geometry</h3>\n<table class=\"geometry\">\n<tr><th>camera</th>\
            <th>object pixel s (mm)</th><th>lever K (mm)</th><th>Poisson constant c (kg/m²)</th><th>image (px)</th></tr>\n");
        for (k, c) in cams.iter().enumerate() {
            let cp = |key: &str| format!("/cameras/{k}/{key}");
            h.push_str(&format!(
                "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}×{}</td></tr>\n",
                text(c.get("camera")),
                num(s, &cp("s_mm")),
                num(s, &cp("k_mm")),
                num(s, &cp("c_kg_m2")),
                num(s, &cp("width_px")),
                num(s, &cp("height_px")),
            ));
        }
        h.push_str("</table>\n");
    }
    if let Some(t) = s.get("timing_s").and_then(Value::as_object) {
        h.push_str("<h3>Timing (s)</h3>\n<table class=\"timing\">\n");
        for k in t.keys() {
            h.push_str(&format!(
                "<tr><th>{}</th><td class=\"n\">{}</td></tr>\n",
                escape(k),
                num(s, &pointer(&["timing_s", k]))
            ));
        }
        h.push_str("</table>\n");
    }
    if let Some(o) = s.get("options") {
        h.push_str(&format!(
            "<h3>Options used</h3>\n<pre class=\"options\">{}</pre>\n",
            escape(&serde_json::to_string_pretty(o).unwrap_or_default())
        ));
    }
    h
}

/// Writes a plain `out_dir/index.html` titled `title`: `.png` entries shown inline, every
/// entry linked (for folders without a summary, e.g. `gsis simulate`'s). Atomic.
pub fn write_index_html(out_dir: &Path, title: &str, entries: &[IndexEntry]) -> Result<()> {
    let mut s = String::new();
    s.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    s.push_str(&format!("<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n", escape(title)));
    s.push_str(&format!("<h1>{}</h1>\n", escape(title)));
    let files: Vec<&IndexEntry> =
        entries.iter().filter(|e| !e.file.to_ascii_lowercase().ends_with(".png")).collect();
    if !files.is_empty() {
        s.push_str("<h2>Files</h2>\n<ul>\n");
        for e in &files {
            s.push_str(&format!("<li><a href=\"{}\">{}</a>", href(&e.file), escape(&e.title)));
            if !e.caption.is_empty() {
                s.push_str(&format!(" — {}", escape(&e.caption)));
            }
            s.push_str("</li>\n");
        }
        s.push_str("</ul>\n");
    }
    for e in entries.iter().filter(|e| e.file.to_ascii_lowercase().ends_with(".png")) {
        s.push_str(&format!(
            "<figure>\n<h2>{t}</h2>\n<a href=\"{h}\"><img src=\"{h}\" alt=\"{t}\"></a>\n",
            t = escape(&e.title),
            h = href(&e.file)
        ));
        if !e.caption.is_empty() {
            s.push_str(&format!("<figcaption>{}</figcaption>\n", escape(&e.caption)));
        }
        s.push_str("</figure>\n");
    }
    s.push_str(&format!("<p><small>gsis {}</small></p>\n</body>\n</html>\n", crate::VERSION));
    Ok(crate::io::atomic_write(&out_dir.join("index.html"), s.as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_links() {
        let dir = std::env::temp_dir().join(format!("gsis-html-{}", std::process::id()));
        let entries = vec![
            IndexEntry {
                title: "Δρ <section>".into(),
                file: "frame 1/slice.png".into(),
                caption: "a & b".into(),
            },
            IndexEntry {
                title: "Volume".into(),
                file: "frame_0001/density.vti".into(),
                caption: String::new(),
            },
        ];
        write_index_html(&dir, "Run \"x\"", &entries).unwrap();
        let s = std::fs::read_to_string(dir.join("index.html")).unwrap();
        assert!(s.contains("<title>Run &quot;x&quot;</title>"));
        assert!(s.contains("<img src=\"frame%201/slice.png\""));
        assert!(s.contains("Δρ &lt;section&gt;"));
        assert!(s.contains("a &amp; b"));
        assert!(s.contains("<a href=\"frame_0001/density.vti\">Volume</a>"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn numbers_to_four_significant_digits_with_a_minus_sign() {
        assert_eq!(format_number(21.901691358793414), "21.90");
        assert_eq!(format_number(0.013288003798574222), "0.01329");
        assert_eq!(format_number(-0.0270360), "\u{2212}0.02704");
        assert_eq!(format_number(101325.0), "101325");
        assert_eq!(format_number(2.7e-4), "2.700e\u{2212}4");
        assert_eq!(format_number(0.0), "0");
        assert_eq!(format_number(f64::NAN), "–");
    }

    #[test]
    fn report_names_every_number_by_its_pointer() {
        let dir = std::env::temp_dir().join(format!("gsis-report-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("f1")).unwrap();
        std::fs::write(dir.join("f1/delta_density.npy"), b"x").unwrap();
        let summary = serde_json::json!({
            "schema_version": 1, "dataset": "/data/x", "started_at": "2026-12-22T10:40:00Z",
            "frames": [{"frame": "f1", "peak_delta_density_kg_m3": 0.6, "peak_density_kg_m3": 1.8,
                "slices": [], "cameras": [],
                "beams": [{"name": "b/1", "path_length_mm": 21.9, "path_length_ci95_mm": [21.5, 22.25],
                    "column_density_kg_m2": 0.0133, "entry_mm": [-11.0, 0.0, 0.0], "exit_mm": null,
                    "valid": false, "flags": ["low_confidence"]}]}],
            "warnings": [{"frame": "f1", "camera": "cam0", "code": "camera_moved", "message": "moved <3 px>"}],
        });
        write_report(
            &dir,
            &Report {
                title: "gsis: x".into(),
                summary: &summary,
                entries: &[],
                figure_format: FigureFormat::Svg,
            },
        )
        .unwrap();
        let h = std::fs::read_to_string(dir.join("index.html")).unwrap();
        assert!(
            h.contains("data-key=\"/frames/0/beams/0/path_length_mm\" data-value=\"21.9\">21.90</span>"),
            "{h}"
        );
        assert!(h.contains(
            "data-key=\"/frames/0/beams/0/path_length_ci95_mm/1\" data-value=\"22.25\">22.25</span>"
        ));
        assert!(
            h.contains("data-key=\"/frames/0/beams/0/entry_mm/0\" data-value=\"-11\">\u{2212}11.00</span>")
        );
        assert!(h.contains("<code>camera_moved</code> (camera cam0) moved &lt;3 px&gt;"));
        assert!(h.contains("<a href=\"f1/delta_density.npy\">f1/delta_density.npy</a>"));
        assert!(h.contains("<span class=\"bad\">no</span>") && h.contains("<code>low_confidence</code>"));
        assert!(!h.contains("http://") && !h.contains("https://"), "no external resource");
        // One frame: no selector and no plot over the frames.
        assert!(!h.contains("id=\"frame-select\"") && !dir.join("path_length.svg").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}
