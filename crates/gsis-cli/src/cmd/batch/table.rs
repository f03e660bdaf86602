//! The campaign table: one row per dataset, frame and beam, collated from each dataset's
//! `summary.json` (docs/dataset.md sections 6 and 8), written as Parquet and CSV.
//!
//! Every column is read from the summary by name and is null where the summary has no such
//! value (a frame without beams, a run without intervals), so the table follows the summary
//! without a second definition of its figures.

use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use serde_json::Value;

/// One row of the table.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Row {
    /// Dataset id (path relative to the campaign).
    pub dataset: String,
    /// `ok` or `failed`.
    pub status: String,
    /// The failure, for `failed`.
    pub error: Option<String>,
    /// Frame name.
    pub frame: Option<String>,
    /// When the frame was taken (RFC 3339, UTC), from capture.json or the frame file's time.
    pub time: Option<String>,
    /// Beam name (null for a frame without beams).
    pub beam: Option<String>,
    /// Path length, mm.
    pub path_length_mm: Option<f64>,
    /// Its 95 % interval, mm.
    pub path_length_ci95_lo_mm: Option<f64>,
    /// Its 95 % interval, mm.
    pub path_length_ci95_hi_mm: Option<f64>,
    /// Column density, kg/m².
    pub column_density_kg_m2: Option<f64>,
    /// Its 95 % interval, kg/m².
    pub column_density_ci95_lo_kg_m2: Option<f64>,
    /// Its 95 % interval, kg/m².
    pub column_density_ci95_hi_kg_m2: Option<f64>,
    /// Mean Δρ along the path, kg/m³.
    pub mean_delta_density_kg_m3: Option<f64>,
    /// Beam validity (null when the summary gives none).
    pub valid: Option<bool>,
    /// The beam's flags, `;`-separated.
    pub flags: Option<String>,
    /// The frame's warnings as `code@camera`, `;`-separated.
    pub warnings: Option<String>,
    /// The frame's peak Δρ, kg/m³.
    pub peak_delta_density_kg_m3: Option<f64>,
    /// Mean diameter over the plume slices, mm.
    pub mean_diameter_mm: Option<f64>,
    /// Largest camera motion of the frame, px.
    pub max_motion_px: Option<f64>,
    /// Largest |roll| of the frame's cameras, degrees.
    pub max_abs_roll_deg: Option<f64>,
    /// Smallest and largest gain of the frame's cameras.
    pub min_gain: Option<f64>,
    /// Largest gain of the frame's cameras.
    pub max_gain: Option<f64>,
    /// Largest masked fraction of the frame's cameras.
    pub max_masked_fraction: Option<f64>,
    /// Largest background residual of the frame's cameras, px.
    pub max_background_residual_px: Option<f64>,
}

fn f(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

fn interval(v: &Value, key: &str) -> (Option<f64>, Option<f64>) {
    match v.get(key).and_then(Value::as_array) {
        Some(a) if a.len() == 2 => (a[0].as_f64(), a[1].as_f64()),
        _ => (None, None),
    }
}

fn fold(
    cams: &[Value],
    key: &str,
    pick: impl Fn(f64, f64) -> f64,
    map: impl Fn(&Value) -> Option<f64>,
) -> Option<f64> {
    let _ = key;
    cams.iter().filter_map(map).reduce(pick)
}

/// The warnings of `frame` in `summary`: objects `{frame, camera, code}` of docs/dataset.md
/// section 8 (a warning without a frame belongs to every frame), or plain strings.
fn frame_warnings(summary: &Value, frame: &str) -> Option<String> {
    let list = summary.get("warnings")?.as_array()?;
    let mut out = Vec::new();
    for w in list {
        match w {
            Value::String(s) if s.contains(&format!("`{frame}`")) || !s.contains("frame `") => {
                out.push(s.replace(';', ","));
            }
            Value::Object(o) => {
                let wf = o.get("frame").and_then(Value::as_str);
                if wf.is_none() || wf == Some(frame) {
                    let code = o.get("code").and_then(Value::as_str).unwrap_or("warning");
                    match o.get("camera").and_then(Value::as_str) {
                        Some(c) => out.push(format!("{code}@{c}")),
                        None => out.push(code.to_string()),
                    }
                }
            }
            _ => {}
        }
    }
    if out.is_empty() {
        None
    } else {
        Some(out.join(";"))
    }
}

/// The rows of one dataset's summary; `time_of(frame)` gives each frame's time.
pub fn rows_of_summary(dataset: &str, summary: &Value, time_of: &dyn Fn(&str) -> Option<String>) -> Vec<Row> {
    let mut rows = Vec::new();
    let frames = summary.get("frames").and_then(Value::as_array).cloned().unwrap_or_default();
    for fr in &frames {
        let name = fr.get("frame").and_then(Value::as_str).unwrap_or_default().to_string();
        let slices = fr.get("slices").and_then(Value::as_array).cloned().unwrap_or_default();
        let dias: Vec<f64> = slices.iter().filter_map(|s| f(s, "diameter_mm")).collect();
        let cams = fr.get("cameras").and_then(Value::as_array).cloned().unwrap_or_default();
        let motion = |c: &Value| {
            let m = c.get("motion_px")?.as_array()?;
            Some(m.first()?.as_f64()?.hypot(m.get(1)?.as_f64()?))
        };
        let base = Row {
            dataset: dataset.to_string(),
            status: "ok".into(),
            frame: Some(name.clone()),
            time: time_of(&name),
            warnings: frame_warnings(summary, &name),
            peak_delta_density_kg_m3: f(fr, "peak_delta_density_kg_m3"),
            mean_diameter_mm: if dias.is_empty() {
                None
            } else {
                Some(dias.iter().sum::<f64>() / dias.len() as f64)
            },
            max_motion_px: fold(&cams, "motion_px", f64::max, motion),
            max_abs_roll_deg: fold(&cams, "roll_deg", f64::max, |c| f(c, "roll_deg").map(f64::abs)),
            min_gain: fold(&cams, "gain", f64::min, |c| f(c, "gain")),
            max_gain: fold(&cams, "gain", f64::max, |c| f(c, "gain")),
            max_masked_fraction: fold(&cams, "masked_fraction", f64::max, |c| f(c, "masked_fraction")),
            max_background_residual_px: fold(&cams, "background_residual_px", f64::max, |c| {
                f(c, "background_residual_px")
            }),
            ..Default::default()
        };
        let beams = fr.get("beams").and_then(Value::as_array).cloned().unwrap_or_default();
        if beams.is_empty() {
            rows.push(base.clone());
        }
        for b in &beams {
            let (pl, ph) = interval(b, "path_length_ci95_mm");
            let (cl, ch) = interval(b, "column_density_ci95_kg_m2");
            let flags = b
                .get("flags")
                .and_then(Value::as_array)
                .map(|a| a.iter().filter_map(Value::as_str).collect::<Vec<_>>().join(";"));
            rows.push(Row {
                beam: b.get("name").and_then(Value::as_str).map(str::to_string),
                path_length_mm: f(b, "path_length_mm"),
                path_length_ci95_lo_mm: pl,
                path_length_ci95_hi_mm: ph,
                column_density_kg_m2: f(b, "column_density_kg_m2"),
                column_density_ci95_lo_kg_m2: cl,
                column_density_ci95_hi_kg_m2: ch,
                mean_delta_density_kg_m3: f(b, "mean_delta_density_kg_m3"),
                valid: b.get("valid").and_then(Value::as_bool),
                flags,
                ..base.clone()
            });
        }
    }
    rows
}

/// The row of a dataset whose run failed.
pub fn failed_row(dataset: &str, error: &str) -> Row {
    Row { dataset: dataset.into(), status: "failed".into(), error: Some(error.into()), ..Default::default() }
}

/// Column names, in order, as in both files.
pub const COLUMNS: [&str; 25] = [
    "dataset",
    "status",
    "error",
    "frame",
    "time",
    "beam",
    "path_length_mm",
    "path_length_ci95_lo_mm",
    "path_length_ci95_hi_mm",
    "column_density_kg_m2",
    "column_density_ci95_lo_kg_m2",
    "column_density_ci95_hi_kg_m2",
    "mean_delta_density_kg_m3",
    "valid",
    "flags",
    "warnings",
    "peak_delta_density_kg_m3",
    "mean_diameter_mm",
    "max_motion_px",
    "max_abs_roll_deg",
    "min_gain",
    "max_gain",
    "max_masked_fraction",
    "max_background_residual_px",
    "gsis_table_version",
];

enum Col {
    S(Vec<Option<String>>),
    F(Vec<Option<f64>>),
    B(Vec<Option<bool>>),
}

fn columns(rows: &[Row]) -> Vec<Col> {
    let s = |g: &dyn Fn(&Row) -> Option<String>| Col::S(rows.iter().map(g).collect());
    let x = |g: &dyn Fn(&Row) -> Option<f64>| Col::F(rows.iter().map(g).collect());
    vec![
        s(&|r| Some(r.dataset.clone())),
        s(&|r| Some(r.status.clone())),
        s(&|r| r.error.clone()),
        s(&|r| r.frame.clone()),
        s(&|r| r.time.clone()),
        s(&|r| r.beam.clone()),
        x(&|r| r.path_length_mm),
        x(&|r| r.path_length_ci95_lo_mm),
        x(&|r| r.path_length_ci95_hi_mm),
        x(&|r| r.column_density_kg_m2),
        x(&|r| r.column_density_ci95_lo_kg_m2),
        x(&|r| r.column_density_ci95_hi_kg_m2),
        x(&|r| r.mean_delta_density_kg_m3),
        Col::B(rows.iter().map(|r| r.valid).collect()),
        s(&|r| r.flags.clone()),
        s(&|r| r.warnings.clone()),
        x(&|r| r.peak_delta_density_kg_m3),
        x(&|r| r.mean_diameter_mm),
        x(&|r| r.max_motion_px),
        x(&|r| r.max_abs_roll_deg),
        x(&|r| r.min_gain),
        x(&|r| r.max_gain),
        x(&|r| r.max_masked_fraction),
        x(&|r| r.max_background_residual_px),
        x(&|_| Some(TABLE_VERSION)),
    ]
}

/// Version of the table's layout, a column of its own so readers can tell.
pub const TABLE_VERSION: f64 = 1.0;

/// Writes `rows` to `path` as Parquet (written under a temporary name, renamed when whole).
pub fn write_parquet(path: &Path, rows: &[Row]) -> anyhow::Result<()> {
    let cols = columns(rows);
    let mut fields = Vec::new();
    let mut arrays: Vec<ArrayRef> = Vec::new();
    for (name, col) in COLUMNS.iter().zip(cols) {
        match col {
            Col::S(v) => {
                fields.push(Field::new(*name, DataType::Utf8, true));
                arrays.push(Arc::new(StringArray::from(v)));
            }
            Col::F(v) => {
                fields.push(Field::new(*name, DataType::Float64, true));
                arrays.push(Arc::new(Float64Array::from(v)));
            }
            Col::B(v) => {
                fields.push(Field::new(*name, DataType::Boolean, true));
                arrays.push(Arc::new(BooleanArray::from(v)));
            }
        }
    }
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), arrays).context("building the campaign table")?;
    gsis::io::atomic_write_with(path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|e| gsis::Error::io(tmp, e))?;
        let props = parquet::file::properties::WriterProperties::builder()
            .set_compression(parquet::basic::Compression::SNAPPY)
            .build();
        let mut w = parquet::arrow::ArrowWriter::try_new(file, schema, Some(props))
            .map_err(|e| gsis::Error::stage("parquet", e.to_string()))?;
        w.write(&batch).map_err(|e| gsis::Error::stage("parquet", e.to_string()))?;
        w.close().map_err(|e| gsis::Error::stage("parquet", e.to_string()))?;
        Ok(())
    })
    .with_context(|| format!("writing {}", path.display()))
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The table as CSV text (RFC 4180; empty fields for nulls; numbers in Rust's shortest
/// round-trip form, so a CSV reader gets the same f64 as the Parquet file holds).
pub fn to_csv(rows: &[Row]) -> String {
    let cols = columns(rows);
    let mut out = COLUMNS.join(",");
    out.push('\n');
    for i in 0..rows.len() {
        let cells: Vec<String> = cols
            .iter()
            .map(|c| match c {
                Col::S(v) => v[i].as_deref().map(csv_field).unwrap_or_default(),
                Col::F(v) => v[i].map(|x| format!("{x:?}")).unwrap_or_default(),
                Col::B(v) => v[i].map(|b| b.to_string()).unwrap_or_default(),
            })
            .collect();
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_the_summary_keys() {
        let s: Value = serde_json::json!({
            "frames": [{
                "frame": "frame_0001",
                "peak_delta_density_kg_m3": 0.6,
                "slices": [{"diameter_mm": 20.0}, {"diameter_mm": 22.0}],
                "cameras": [{"camera": "cam0", "motion_px": [3.0, 4.0], "roll_deg": -0.2, "gain": 0.9},
                            {"camera": "cam1", "motion_px": [0.0, 1.0], "roll_deg": 0.1, "gain": 1.2}],
                "beams": [{"name": "h", "path_length_mm": 21.0, "path_length_ci95_mm": [20.5, 21.5],
                           "column_density_kg_m2": 0.013, "valid": false, "flags": ["low_confidence", "camera_excluded"]},
                          {"name": "v", "path_length_mm": 0.0, "column_density_kg_m2": 0.0}]
            }],
            "warnings": [{"frame": "frame_0001", "camera": "cam1", "code": "camera_moved", "message": "m"},
                         {"frame": "frame_0002", "camera": "cam0", "code": "texture_lost", "message": "m"}]
        });
        let rows = rows_of_summary("site/p1", &s, &|_| Some("2026-12-22T07:00:00Z".into()));
        assert_eq!(rows.len(), 2);
        let r = &rows[0];
        assert_eq!(r.beam.as_deref(), Some("h"));
        assert_eq!((r.path_length_ci95_lo_mm, r.path_length_ci95_hi_mm), (Some(20.5), Some(21.5)));
        assert_eq!(r.valid, Some(false));
        assert_eq!(r.flags.as_deref(), Some("low_confidence;camera_excluded"));
        assert_eq!(r.warnings.as_deref(), Some("camera_moved@cam1"));
        assert_eq!(r.mean_diameter_mm, Some(21.0));
        assert_eq!(r.max_motion_px, Some(5.0));
        assert_eq!(r.max_abs_roll_deg, Some(0.2));
        assert_eq!((r.min_gain, r.max_gain), (Some(0.9), Some(1.2)));
        assert_eq!(rows[1].valid, None);
        assert_eq!(rows[1].path_length_ci95_lo_mm, None);
    }

    #[test]
    fn csv_quotes_and_nulls() {
        let rows = vec![failed_row("a,b", "rig.toml: \"x\" is wrong\nline 2")];
        let csv = to_csv(&rows);
        let mut lines = csv.splitn(2, '\n');
        assert_eq!(lines.next().unwrap().split(',').count(), COLUMNS.len());
        let body = lines.next().unwrap();
        assert!(body.starts_with("\"a,b\",failed,\"rig.toml: \"\"x\"\" is wrong\nline 2\",,"), "{body}");
    }
}
