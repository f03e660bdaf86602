//! The validator behind the summary.json schema test (`tests/report.rs` validates real runs'
//! summaries with it): the schema itself is whole, and documents that break it in one way
//! each are refused, naming where.

use std::path::Path;

#[path = "common/schema.rs"]
mod schema;

fn schema_doc() -> serde_json::Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/summary.schema.json");
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// A minimal summary written by hand from docs/summary.md (not by gsis).
fn minimal() -> serde_json::Value {
    serde_json::json!({
        "schema_version": 1, "gsis_version": "0.1.0", "dataset": "/data/lab", "started_at": "2026-12-22T10:40:00Z",
        "options": {"threshold": 0.5, "binning": 1, "pictures": true, "figure_format": "svg", "refine": "full",
            "intervals": false, "flow": {"method": "farneback", "params": {}}, "tomo": {"method": "tv", "params": {}},
            "refine_params": null,
            "field_params": {"enabled": true, "block_px": 16, "border_px": 16, "min_ncc": 0.4, "min_contrast": 0.3, "dilate_px": 8,
                "min_motion_px": 0.005, "min_gain_change": 0.003, "max_motion_px": 10.0, "max_roll_deg": 1.0,
                "max_masked_fraction": 0.5, "max_masked_in_plume": 0.02,
                "blur_tolerance": 0.02, "min_blur_px": 0.2, "init_margin_px": 24}},
        "ambient": {"density_kg_m3": 1.136, "refractive_index": 1.00026, "temperature_c": 20.0,
            "pressure_pa": 96000.0, "relative_humidity": 0.5},
        "gladstone_dale_m3_per_kg": 2.29e-4,
        "grid": {"voxel_mm": 0.5, "n": 120, "z0_mm": -10.0, "dz_mm": 0.5, "nz": 41, "diameter_mm": 60.0},
        "alignment": [],
        "frames": [{"frame": "f1", "peak_delta_density_kg_m3": null, "peak_density_kg_m3": null, "slices": [],
            "beams": [{"name": "b", "path_length_mm": 0.0, "entry_mm": null, "exit_mm": null,
                "column_density_kg_m2": 0.0, "equivalent_path_length_mm": null, "mean_delta_density_kg_m3": null,
                "peak_delta_density_kg_m3": null, "volume_length_mm": 60.0, "valid": false, "flags": ["misses_plume"]}],
            "cameras": []}],
        "timing_s": {"total": 1.5},
        "methods": {"flow": "farneback", "tomo": "tv"},
        "cameras": [],
        "warnings": [{"frame": "f1", "camera": null, "code": "no_plume", "message": "no slice has a plume"}]
    })
}

#[test]
fn a_hand_written_summary_passes() {
    let errors = schema::validate(&schema_doc(), &minimal());
    assert!(errors.is_empty(), "{errors:#?}");
}

#[test]
fn each_kind_of_break_is_refused_where_it_is() {
    let s = schema_doc();
    type Break = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Break)> = vec![
        (
            "/: required key `started_at`",
            Box::new(|v| {
                v.as_object_mut().unwrap().remove("started_at");
            }),
        ),
        ("/started_at: `22/12/2026` is not an RFC 3339", Box::new(|v| v["started_at"] = "22/12/2026".into())),
        ("/undocumented_key: key not in the schema", Box::new(|v| v["undocumented_key"] = 1.into())),
        ("/grid/n: 1.5 is not of type", Box::new(|v| v["grid"]["n"] = 1.5.into())),
        (
            "/frames/0/beams/0/entry_mm: [1.0,2.0] matches 0",
            Box::new(|v| v["frames"][0]["beams"][0]["entry_mm"] = serde_json::json!([1.0, 2.0])),
        ),
        (
            "/frames/0/beams/0/flags/0: \"lost\" is not one of",
            Box::new(|v| v["frames"][0]["beams"][0]["flags"] = serde_json::json!(["lost"])),
        ),
        ("/options/threshold: 1.5 > maximum", Box::new(|v| v["options"]["threshold"] = 1.5.into())),
        (
            "/ambient/pressure_pa: 0 ≤ exclusive minimum",
            Box::new(|v| v["ambient"]["pressure_pa"] = 0.0.into()),
        ),
        ("/schema_version: 2 is not one of", Box::new(|v| v["schema_version"] = 2.into())),
        ("/warnings/0/code: `` is shorter", Box::new(|v| v["warnings"][0]["code"] = "".into())),
        ("/timing_s/flow: -1 < minimum", Box::new(|v| v["timing_s"]["flow"] = (-1.0).into())),
    ];
    for (want, break_it) in cases {
        let mut v = minimal();
        break_it(&mut v);
        let errors = schema::validate(&s, &v);
        assert!(errors.iter().any(|e| e.starts_with(want)), "want `{want}`, got {errors:#?}");
    }
}

#[test]
fn rfc3339_forms() {
    for ok in ["2026-12-22T10:40:00Z", "2026-12-22T10:40:00.123Z", "2026-12-22t10:40:00+01:00"] {
        assert!(schema::is_rfc3339(ok), "{ok}");
    }
    for bad in
        ["2026-12-22 10:40:00Z", "2026-13-22T10:40:00Z", "2026-12-22T10:40:00", "2026-12-22T10:40Z", "x"]
    {
        assert!(!schema::is_rfc3339(bad), "{bad}");
    }
}
