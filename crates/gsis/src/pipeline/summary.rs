//! summary.json of `gsis run` (docs/dataset.md section 6): exactly the contract's keys, plus a few
//! extra ones the contract allows.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::align::Alignment;
use crate::field::{CameraField, Warning};
use crate::plume::FrameFigures;

/// The ambient state the run used.
#[derive(Debug, Clone, Serialize)]
pub struct AmbientSummary {
    /// ρ0, kg/m³.
    pub density_kg_m3: f64,
    /// n0.
    pub refractive_index: f64,
    /// Temperature, °C.
    pub temperature_c: f64,
    /// Pressure, Pa.
    pub pressure_pa: f64,
    /// Relative humidity, fraction.
    pub relative_humidity: f64,
}

/// The reconstruction grid.
#[derive(Debug, Clone, Serialize)]
pub struct GridSummary {
    /// h, mm.
    pub voxel_mm: f64,
    /// Voxels per side.
    pub n: usize,
    /// Z of slice 0, mm.
    pub z0_mm: f64,
    /// Δz, mm.
    pub dz_mm: f64,
    /// Slices.
    pub nz: usize,
    /// Disc diameter, mm.
    pub diameter_mm: f64,
}

/// Per-camera facts of the run (extra key `cameras`).
#[derive(Debug, Clone, Serialize)]
pub struct CameraSummary {
    /// Camera name.
    pub camera: String,
    /// Object pixel s, mm.
    pub s_mm: f64,
    /// Lever K, mm.
    pub k_mm: f64,
    /// Poisson constant c, kg/m².
    pub c_kg_m2: f64,
    /// Image width, px.
    pub width_px: usize,
    /// Image height, px.
    pub height_px: usize,
}

/// Version of summary.json's layout (docs/summary.md, docs/summary.schema.json): raised when a
/// key is renamed, removed or changes meaning; new keys do not raise it.
pub const SCHEMA_VERSION: u32 = 1;

/// Everything `gsis run` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Version of gsis that wrote this.
    pub gsis_version: String,
    /// The dataset folder, as an absolute path where it can be resolved.
    pub dataset: String,
    /// When the run started, RFC 3339 in UTC (`2026-12-22T10:40:00Z`).
    pub started_at: String,
    /// The options the run used, each method's parameters included (`options_used`).
    pub options: serde_json::Value,
    /// Ambient state.
    pub ambient: AmbientSummary,
    /// Effective Gladstone–Dale constant of the plume, m³/kg.
    pub gladstone_dale_m3_per_kg: f64,
    /// Reconstruction grid.
    pub grid: GridSummary,
    /// Fitted alignment per camera (empty when images are taken as aligned).
    pub alignment: Vec<Alignment>,
    /// One entry per processed frame.
    pub frames: Vec<FrameSummary>,
    /// Wall time per stage and in total, s (the stages of the processing follow one another;
    /// `read` and `write` run beside them on threads of their own).
    pub timing_s: BTreeMap<String, f64>,
    /// CPU seconds of the process, every core's, while each stage of the processing ran and in
    /// total (extra key; no `read` or `write`: their CPU falls within the stages they overlap).
    pub cpu_s: BTreeMap<String, f64>,
    /// Methods used (extra key).
    pub methods: BTreeMap<String, String>,
    /// Per-camera geometry (extra key).
    pub cameras: Vec<CameraSummary>,
    /// Warnings raised during the run (docs/dataset.md section 8: code, camera, frame, message).
    pub warnings: Vec<Warning>,
}

/// One entry of `frames`: the plume figures (section 6) and the per-camera field figures
/// (section 8, `cameras`; empty for a frame adopted from an interrupted run).
#[derive(Debug, Clone, Serialize)]
pub struct FrameSummary {
    /// The plume figures.
    #[serde(flatten)]
    pub figures: FrameFigures,
    /// Per camera, in rig order: motion, roll, gain, mask, background residual.
    pub cameras: Vec<CameraField>,
}

impl std::ops::Deref for FrameSummary {
    type Target = FrameFigures;
    fn deref(&self) -> &FrameFigures {
        &self.figures
    }
}

/// `t` as RFC 3339 in UTC to the second (`1970-01-01T00:00:00Z` for times before the epoch).
pub(crate) fn rfc3339_utc(t: std::time::SystemTime) -> String {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Days since 1970-01-01 to the proleptic Gregorian date (H. Hinnant's civil_from_days).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, (rem / 60) % 60, rem % 60)
}

/// The dataset folder for summary.json: absolute where the path resolves, else as given.
pub(crate) fn dataset_path(root: &std::path::Path) -> String {
    std::fs::canonicalize(root).unwrap_or_else(|_| root.to_path_buf()).display().to_string()
}

/// summary.json's `options`: the run's choices (`RunOptions`, with the method names resolved)
/// and the parameters each stage ran with, so a run can be repeated from its summary alone.
pub(crate) fn options_used(
    opts: &super::RunOptions,
    flow_method: &crate::flow::Method,
    tomo_method: crate::tomo::Method,
    field: &crate::field::FieldParams,
) -> serde_json::Value {
    use serde_json::json;
    let flow_params = match flow_method {
        crate::flow::Method::Farneback(p) => serde_json::to_value(p),
        crate::flow::Method::Dic(p) => serde_json::to_value(p),
    }
    .unwrap_or(serde_json::Value::Null);
    let r = &opts.refinement;
    let refine_params = json!({
        "steps": r.steps,
        "cg_iterations": r.cg_iterations,
        "cg_tolerance": r.cg_tolerance,
        "smoothness": r.smoothness,
        "edge_scale": r.edge_scale,
        "spline_degree": r.spline_degree,
        "presmooth_px": r.presmooth_px,
        "prior": super::options::name_of(super::options::PRIORS, &r.prior),
        "zero_weight": r.zero_weight,
        "zero_scale_px": r.zero_scale_px,
    });
    json!({
        "threshold": opts.threshold,
        "binning": opts.binning,
        "pictures": opts.pictures,
        "figure_format": opts.figure_format.name(),
        "refine": opts.refine.to_string(),
        "intervals": opts.intervals,
        "flow": { "method": flow_method.name(), "params": flow_params },
        "tomo": { "method": tomo_method.to_string(), "params": tomo_params(&opts.tomo_params, tomo_method) },
        "refine_params": if opts.refine == super::Refine::None { serde_json::Value::Null } else { refine_params },
        "field_params": {
            "enabled": opts.field_corrections,
            "block_px": field.block_px,
            "border_px": field.border_px,
            "min_ncc": field.min_ncc,
            "min_contrast": field.min_contrast,
            "dilate_px": field.dilate_px,
            "min_motion_px": field.min_motion_px,
            "min_gain_change": field.min_gain_change,
            "max_motion_px": field.max_motion_px,
            "max_roll_deg": field.max_roll_deg,
            "max_masked_fraction": field.max_masked_fraction,
            "max_masked_in_plume": field.max_masked_in_plume,
            "blur_tolerance": field.blur_tolerance,
            "min_blur_px": field.min_blur_px,
            "init_margin_px": field.init_margin_px,
        },
    })
}

/// The parameters `method` ran with, keyed as in `[processing.<method>]`.
fn tomo_params(p: &crate::tomo::Params, method: crate::tomo::Method) -> serde_json::Value {
    use super::options::{name_of, FBP_FILTERS, FILL_MODES, SART_ORDERS};
    use crate::tomo::{sart::Bounds, Method};
    use serde_json::json;
    match method {
        Method::Tv => {
            let t = &p.tv;
            json!({
                "iterations": t.iterations,
                "tolerance": t.tolerance,
                "lambda_rel": t.lambda_rel,
                "lambda_auto": t.lambda_auto,
                "discrepancy_tau": t.discrepancy_tau,
                "hull_rel": t.hull_rel,
                "hull_margin_px": t.hull_margin_px,
                "sign": t.sign,
                "tv_scale": t.tv_scale,
                "coarse_iterations": t.coarse_iterations,
                "fine_iterations": t.fine_iterations,
                "pyramid": t.pyramid,
                "warm_iterations": t.warm_iterations,
                "warm_start_batch": t.warm_start_batch,
                "fill_gap_deg": t.fill_gap_deg,
                "filled_view_weight": t.filled_view_weight,
                "fill_mode": name_of(FILL_MODES, &t.fill_mode),
                "fill_check_rel": t.fill_check_rel,
            })
        }
        Method::Sart => {
            let s = &p.sart;
            let bounds = match s.bounds {
                Bounds::Sign => json!("sign"),
                Bounds::None => json!("none"),
                Bounds::Range(lo, hi) => json!([lo, hi]),
            };
            json!({
                "iterations": s.iterations,
                "relaxation": s.relaxation,
                "order": name_of(SART_ORDERS, &s.order),
                "bounds": bounds,
            })
        }
        Method::Paper => {
            let q = &p.paper;
            json!({
                "angles": q.angles,
                "iterations": q.iterations,
                "relaxation": q.relaxation,
                "sigma_px": q.sigma_px,
            })
        }
        Method::Fbp => json!({ "filter": name_of(FBP_FILTERS, &p.fbp.filter) }),
        Method::Abel => {
            let a = &p.abel;
            json!({ "alpha_rel": a.alpha_rel, "dr_bins": a.dr_bins, "radius_mm": a.radius_mm })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    #[test]
    fn rfc3339_dates() {
        // Known instants: the epoch, a leap day, and 2026-12-22 10:40:05 UTC (1 797 936 005 s).
        assert_eq!(rfc3339_utc(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339_utc(UNIX_EPOCH + Duration::from_secs(951_782_400)), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339_utc(UNIX_EPOCH + Duration::from_secs(1_797_936_005)), "2026-12-22T10:40:05Z");
    }
}
