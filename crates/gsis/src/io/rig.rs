//! Reading and validating rig.toml (DATASET.md section 4).

use std::path::Path;

use crate::error::{Error, Result};
use crate::geometry::Rig;

/// A parsed rig with the warnings that parsing raised (unknown keys and the like).
#[derive(Debug, Clone)]
pub struct LoadedRig {
    /// The rig.
    pub rig: Rig,
    /// Human-readable warnings, one per line, each naming the key.
    pub warnings: Vec<String>,
}

/// Reads `path` and validates it; unknown keys become warnings, invalid values errors.
pub fn load_rig(path: &Path) -> Result<LoadedRig> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_rig(&text, path)
}

/// Parses rig.toml text; `path` only names the file in messages.
pub fn parse_rig(text: &str, path: &Path) -> Result<LoadedRig> {
    let de =
        toml::Deserializer::parse(text).map_err(|e| Error::config(path, "(syntax)", e.to_string().trim()))?;
    let mut warnings = Vec::new();
    let rig: Rig = serde_ignored::deserialize(de, |p| {
        warnings.push(format!("{}: unknown key `{}` ignored", path.display(), p))
    })
    .map_err(|e| Error::config(path, "(value)", e.to_string().trim()))?;
    validate_rig(&rig, path)?;
    Ok(LoadedRig { rig, warnings })
}

/// Checks every constraint the contract implies; the error names the key.
pub fn validate_rig(rig: &Rig, path: &Path) -> Result<()> {
    let bad = |key: String, reason: String| Err(Error::config(path, key, reason));
    if !(rig.rig.wavelength_nm > 100.0 && rig.rig.wavelength_nm < 20_000.0) {
        return bad(
            "rig.wavelength_nm".into(),
            format!("{} nm is not a plausible wavelength", rig.rig.wavelength_nm),
        );
    }
    let a = &rig.ambient;
    if !(a.temperature_c > -100.0 && a.temperature_c < 1500.0) {
        return bad("ambient.temperature_c".into(), format!("{} °C is out of range", a.temperature_c));
    }
    if !(a.pressure_pa > 1000.0 && a.pressure_pa < 1.0e7) {
        return bad(
            "ambient.pressure_pa".into(),
            format!("{} Pa is out of range (Pa, not bar or hPa?)", a.pressure_pa),
        );
    }
    if !(0.0..=1.0).contains(&a.relative_humidity) {
        return bad(
            "ambient.relative_humidity".into(),
            format!("{} is not a fraction in 0..1 (per cent given?)", a.relative_humidity),
        );
    }
    if let Some(g) = rig.plume.gladstone_dale_m3_per_kg {
        if !(g > 0.0 && g < 1e-2) {
            return bad("plume.gladstone_dale_m3_per_kg".into(), format!("{g} m³/kg is out of range"));
        }
    }
    let r = &rig.reconstruction;
    for (key, v) in [("diameter_mm", r.diameter_mm), ("voxel_mm", r.voxel_mm), ("dz_mm", r.dz_mm)] {
        if let Some(v) = v {
            if !(v > 0.0 && v.is_finite()) {
                return bad(format!("reconstruction.{key}"), format!("{v} must be positive"));
            }
        }
    }
    if let Some([z0, z1]) = r.z_range_mm {
        if !(z1 >= z0) {
            return bad("reconstruction.z_range_mm".into(), format!("[{z0}, {z1}] is empty"));
        }
    }
    if let Some(al) = &rig.alignment {
        if al.markers < 2 {
            return bad(
                "alignment.markers".into(),
                format!("{} markers cannot fix a scale; need at least 2", al.markers),
            );
        }
        if !(al.marker_spacing_mm > 0.0) {
            return bad("alignment.marker_spacing_mm".into(), "must be positive".into());
        }
    }
    if rig.cameras.is_empty() {
        return bad("camera".into(), "no [[camera]] table".into());
    }
    for (i, c) in rig.cameras.iter().enumerate() {
        let key = |k: &str| format!("camera[{i}] ({}).{k}", c.name);
        if c.name.is_empty() || c.name.contains(['/', '\\']) || c.name.starts_with('.') {
            return bad(key("name"), format!("`{}` is not a valid folder name", c.name));
        }
        if !c.angle_deg.is_finite() || c.angle_deg.abs() > 360.0 {
            return bad(key("angle_deg"), format!("{} is not an angle in degrees", c.angle_deg));
        }
        if !(c.focal_length_mm > 0.0) {
            return bad(key("focal_length_mm"), format!("{} must be positive", c.focal_length_mm));
        }
        if !(c.pixel_pitch_um > 0.0) {
            return bad(key("pixel_pitch_um"), format!("{} must be positive", c.pixel_pitch_um));
        }
        if !(c.distance_to_axis_mm > c.focal_length_mm) {
            return bad(
                key("distance_to_axis_mm"),
                format!("{} mm must exceed the focal length {} mm", c.distance_to_axis_mm, c.focal_length_mm),
            );
        }
        if !(c.axis_to_background_mm > 0.0) {
            return bad(
                key("axis_to_background_mm"),
                format!("{} must be positive", c.axis_to_background_mm),
            );
        }
        if let Some(s) = c.object_pixel_mm {
            if !(s > 0.0) {
                return bad(key("object_pixel_mm"), format!("{s} must be positive"));
            }
        }
        if !(c.object_pixel_mm() > 0.0 && c.lever_mm() > 0.0) {
            return bad(key("focal_length_mm"), "the geometry gives a non-positive magnification".into());
        }
        for (j, d) in rig.cameras.iter().enumerate().take(i) {
            if d.name == c.name {
                return bad(key("name"), format!("duplicate camera name `{}` (also camera[{j}])", c.name));
            }
            let diff = (c.angle_deg - d.angle_deg).rem_euclid(180.0);
            if diff < 1e-6 || 180.0 - diff < 1e-6 {
                return bad(
                    key("angle_deg"),
                    format!(
                        "{}° sees the same lines as camera `{}` at {}°",
                        c.angle_deg, d.name, d.angle_deg
                    ),
                );
            }
        }
    }
    for (i, b) in rig.beams.iter().enumerate() {
        let n = b.direction.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !(n > 0.0 && n.is_finite()) {
            return bad(format!("beam[{i}] ({}).direction", b.name), "must be a non-zero vector".into());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[[camera]]
name = "cam0"
angle_deg = 40.0
focal_length_mm = 16.0
pixel_pitch_um = 9.82
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0
"#;

    #[test]
    fn example_rig_parses_with_spec_geometry() {
        let p = &crate::example_dataset().join("rig.toml");
        if !p.exists() {
            return;
        }
        let r = load_rig(p).unwrap();
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
        assert_eq!(r.rig.cameras.len(), 6);
        // truth.json of the independent example: s = 0.6082944 mm, K = 7.1748879 mm.
        let c = &r.rig.cameras[0];
        assert!((c.object_pixel_mm() - 0.6082944444444445).abs() < 1e-12);
        assert!((c.lever_mm() - 7.174887892376682).abs() < 1e-12);
        let g = r.rig.grid(&[(640, 480); 6]);
        assert_eq!(g.n, 120);
        assert_eq!(g.z0_mm, -10.0);
    }

    #[test]
    fn unknown_keys_warn_and_defaults_apply() {
        let text = format!("[ambient]\nfoo = 1\n{MINIMAL}");
        let r = parse_rig(&text, Path::new("rig.toml")).unwrap();
        assert_eq!(r.warnings.len(), 1);
        assert!(r.warnings[0].contains("ambient.foo"), "{}", r.warnings[0]);
        assert_eq!(r.rig.rig.wavelength_nm, 550.0);
        assert_eq!(r.rig.ambient.pressure_pa, 101_325.0);
    }

    #[test]
    fn invalid_values_name_their_key() {
        let cases = [
            (MINIMAL.replace("1000.0", "10.0"), "distance_to_axis_mm"),
            (MINIMAL.replace("9.82", "0.0"), "pixel_pitch_um"),
            (format!("{MINIMAL}{}", MINIMAL.replace("40.0", "220.0")), "name"),
            (format!("{MINIMAL}{}", MINIMAL.replace("cam0", "cam1").replace("40.0", "220.0")), "angle_deg"),
            (format!("[ambient]\nrelative_humidity = 56\n{MINIMAL}"), "relative_humidity"),
            ("[rig]\nmodel = \"pinhole\"\n".to_string() + MINIMAL, "(value)"),
            ("[[camera]]\nname = \"c\"\n".to_string(), "(value)"),
        ];
        for (text, key) in cases {
            let e = parse_rig(&text, Path::new("rig.toml")).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("rig.toml"), "{key}: {e}");
        }
    }
}
