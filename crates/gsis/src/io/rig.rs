//! Reading and validating rig.toml (docs/dataset.md section 4).

use std::path::Path;

use crate::error::{Error, Result};
use crate::geometry::{RayModel, Rig};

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
    // A FIFO would block the read and a folder gives an unhelpful message: name them.
    crate::io::dataset::regular_file(path, "rig.toml must be a file (docs/dataset.md section 4)")?;
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_rig(&text, path)
}

/// Parses rig.toml text; `path` only names the file in messages.
pub fn parse_rig(text: &str, path: &Path) -> Result<LoadedRig> {
    let de = toml::Deserializer::parse(text).map_err(|e| toml_error(text, path, &e, "invalid TOML", &[]))?;
    let mut unknown = Vec::new();
    let rig: Rig = serde_ignored::deserialize(de, |p| unknown.push(p.to_string()))
        .map_err(|e| toml_error(text, path, &e, "invalid value", &unknown))?;
    validate_rig(&rig, path)?;
    let mut warnings: Vec<String> =
        unknown.iter().map(|k| format!("{}: unknown key `{k}` ignored", path.display())).collect();
    warnings.extend(pose_warnings(&rig, path));
    Ok(LoadedRig { rig, warnings })
}

/// A TOML error as the key it concerns (the table, `camera[1] (cam1)`, and the field the
/// message or the line names) and the decoder's message with its line; `unknown` keys found
/// on the way are named beside it (a misspelt key shows as one unknown and one missing).
fn toml_error(text: &str, path: &Path, e: &toml::de::Error, what: &str, unknown: &[String]) -> Error {
    let message = e.message().trim().to_string();
    let mut key = String::new();
    let mut at = String::new();
    if let Some(span) = e.span() {
        let start = span.start.min(text.len());
        let line_no = text[..start].matches('\n').count();
        let line_start = text[..start].rfind('\n').map(|i| i + 1).unwrap_or(0);
        at = format!(" (line {}, column {})", line_no + 1, text[line_start..start].chars().count() + 1);
        // The table the error sits in: the last header at or above its line.
        let lines: Vec<&str> = text.lines().collect();
        let mut header: Option<(String, usize, usize)> = None; // (name, occurrence, line)
        let mut counts: std::collections::HashMap<String, usize> = Default::default();
        for (i, l) in lines.iter().enumerate().take(line_no + 1) {
            let t = l.trim();
            if let Some(n) = t.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
                let c = counts.entry(n.trim().to_string()).or_insert(0);
                header = Some((n.trim().to_string(), *c, i));
                *c += 1;
            } else if let Some(n) = t.strip_prefix('[').and_then(|r| r.split(']').next()) {
                header = Some((n.trim().to_string(), usize::MAX, i));
            }
        }
        if let Some((name, k, line)) = &header {
            key = if *k == usize::MAX { name.clone() } else { format!("{name}[{k}]") };
            // The table's `name = "..."`, if it has one, names a camera or beam.
            let end = lines[line + 1..]
                .iter()
                .position(|l| l.trim_start().starts_with('['))
                .map(|p| line + 1 + p)
                .unwrap_or(lines.len());
            if let Some(n) = lines[line + 1..end].iter().find_map(|l| {
                let (k, v) = l.split_once('=')?;
                // The quoted value, without a trailing `# comment`.
                let v = v.trim();
                let name = match v.strip_prefix('"') {
                    Some(rest) => rest.split('"').next().unwrap_or(rest),
                    None => v.split('#').next().unwrap_or(v).trim(),
                };
                (k.trim() == "name").then(|| name.to_string())
            }) {
                key = format!("{key} ({n})");
            }
        }
        let field = message
            .strip_prefix("missing field `")
            .and_then(|r| r.split('`').next())
            .map(str::to_string)
            .or_else(|| {
                let l = lines.get(line_no)?;
                let (k, _) = l.split_once('=')?;
                let k = k.trim();
                (!k.is_empty() && !k.starts_with('[')).then(|| k.to_string())
            });
        if let Some(f) = field {
            key = if key.is_empty() { f } else { format!("{key}.{f}") };
        }
    }
    if key.is_empty() {
        key = "(top level)".into();
    }
    let beside = if unknown.is_empty() {
        String::new()
    } else {
        let list: Vec<String> = unknown.iter().map(|k| format!("`{k}`")).collect();
        format!("; unknown key {} beside it (misspelt?)", list.join(", "))
    };
    // serde's own "invalid value: ..." says what `what` would say again.
    let message = message.strip_prefix(what).and_then(|m| m.strip_prefix(": ")).unwrap_or(&message);
    Error::config(path, key, format!("{what}: {message}{at}{beside}"))
}

/// A decoding error of a table taken out of its file (no position in the text left): the key
/// the decoder names (its closing "in `key`") joined to `table`, the message on one line.
pub(crate) fn table_error(path: &Path, table: &str, e: &toml::de::Error) -> Error {
    let full = e.to_string();
    let mut lines: Vec<&str> = full.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let inner = lines
        .last()
        .and_then(|l| l.strip_prefix("in `"))
        .and_then(|r| r.strip_suffix('`'))
        .map(str::to_string);
    if inner.is_some() {
        lines.pop();
    }
    let key = match inner {
        Some(k) if table.is_empty() => k,
        Some(k) => format!("{table}.{k}"),
        None if table.is_empty() => "(top level)".to_string(),
        None => table.to_string(),
    };
    Error::config(path, key, format!("invalid value: {}", lines.join(" ")))
}

/// A syntax error of a TOML file's `text`, named by the table and key at its position and
/// with its line and column (as rig.toml's).
pub(crate) fn syntax_error(text: &str, path: &Path, e: &toml::de::Error) -> Error {
    toml_error(text, path, e, "invalid TOML", &[])
}

/// `v` must be finite and within `lo..=hi`; the message gives the unit.
fn within(v: f64, lo: f64, hi: f64, unit: &str) -> std::result::Result<(), String> {
    if !v.is_finite() {
        Err(format!("{v} is not a finite number"))
    } else if v < lo || v > hi {
        Err(format!("{v} {unit} is outside the plausible range {lo:e}..{hi:e} {unit}"))
    } else {
        Ok(())
    }
}

/// The pose keys of a `pinhole` camera (docs/dataset.md section 9): finite, and a pose that
/// sees a cross-section (a camera looking along the world axis is refused).
fn validate_pose(rig: &Rig, i: usize, c: &crate::geometry::Camera, path: &Path) -> Result<()> {
    let key = |k: &str| format!("camera[{i}] ({}).{k}", c.name);
    for (k, v) in [("position_mm", c.position_mm), ("look_at_mm", c.look_at_mm)] {
        for (j, x) in v.iter().flatten().enumerate() {
            if let Err(why) = within(*x, -1e9, 1e9, "mm") {
                return Err(Error::config(path, key(&format!("{k}[{j}]")), why));
            }
        }
    }
    if let Some(roll) = c.roll_deg {
        if !roll.is_finite() || roll.abs() > 360.0 {
            return Err(Error::config(path, key("roll_deg"), format!("{roll} is not an angle in degrees")));
        }
    }
    if rig.rig.model == RayModel::Pinhole {
        crate::geometry::pinhole::pose(c).map_err(|(k, why)| Error::config(path, key(k), why))?;
    }
    Ok(())
}

/// Warnings about keys that a valid rig.toml holds but that do not act: pose keys under the
/// parallel model, and a moved pinhole camera whose `distance_to_axis_mm` is not the distance
/// from its pupil to the point of its optical axis nearest the world axis (section 9).
fn pose_warnings(rig: &Rig, path: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for (i, c) in rig.cameras.iter().enumerate() {
        let key = |k: &str| format!("{}: camera[{i}] ({}).{k}", path.display(), c.name);
        let posed = c.position_mm.is_some() || c.look_at_mm.is_some() || c.roll_deg.is_some();
        if rig.rig.model == RayModel::Parallel && posed {
            out.push(format!(
                "{}: pose keys are read by `[rig] model = \"pinhole\"` only; ignored by the parallel model",
                key("position_mm/look_at_mm/roll_deg")
            ));
        }
        if rig.rig.model == RayModel::Pinhole && posed {
            if let Ok(p) = crate::geometry::pinhole::PinholeCamera::new(c, 1, 1) {
                if let Some(zcm) = p.axis_distance_mm() {
                    if (zcm - c.distance_to_axis_mm).abs() > 0.01 * c.distance_to_axis_mm {
                        out.push(format!(
                            "{}: {} mm, but the pose puts the optical axis's point nearest the world axis \
                             {zcm:.1} mm from the pupil (Z_CB = distance_to_axis_mm + axis_to_background_mm is used)",
                            key("distance_to_axis_mm"),
                            c.distance_to_axis_mm
                        ));
                    }
                }
            }
        }
    }
    out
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
            if v > 1e6 {
                return bad(format!("reconstruction.{key}"), format!("{v} mm is beyond 1 km: a typo?"));
            }
        }
    }
    if let Some([z0, z1]) = r.z_range_mm {
        if !(z0.is_finite() && z1.is_finite()) {
            return bad("reconstruction.z_range_mm".into(), format!("[{z0}, {z1}] is not finite"));
        }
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
        if al.markers > 1000 {
            return bad("alignment.markers".into(), format!("{} markers: at most 1000", al.markers));
        }
        if let Err(why) = within(al.marker_spacing_mm, 1e-3, 1e6, "mm") {
            return bad("alignment.marker_spacing_mm".into(), why);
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
        // Physical bounds: a lens of 1 µm..100 m, pixels of 1 nm..10 mm, distances up to
        // 1000 km; outside them the numbers are typos (or units confused), not a rig.
        for (k, v, lo, hi, unit) in [
            ("focal_length_mm", c.focal_length_mm, 1e-3, 1e5, "mm"),
            ("pixel_pitch_um", c.pixel_pitch_um, 1e-3, 1e4, "µm"),
            ("distance_to_axis_mm", c.distance_to_axis_mm, 1e-3, 1e9, "mm"),
            ("axis_to_background_mm", c.axis_to_background_mm, 1e-3, 1e9, "mm"),
        ] {
            if let Err(why) = within(v, lo, hi, unit) {
                return bad(key(k), why);
            }
        }
        if !(c.distance_to_axis_mm > c.focal_length_mm) {
            return bad(
                key("distance_to_axis_mm"),
                format!("{} mm must exceed the focal length {} mm", c.distance_to_axis_mm, c.focal_length_mm),
            );
        }
        if let Some(s) = c.object_pixel_mm {
            if let Err(why) = within(s, 1e-6, 1e4, "mm") {
                return bad(key("object_pixel_mm"), why);
            }
        }
        if let Some(pp) = c.principal_point_px {
            for (j, v) in pp.iter().enumerate() {
                if let Err(why) = within(*v, -1e7, 1e7, "px") {
                    return bad(key(&format!("principal_point_px[{j}]")), why);
                }
            }
        }
        validate_pose(rig, i, c, path)?;
        let (s, lever) = (c.object_pixel_mm(), c.lever_mm());
        if !(s > 0.0 && s.is_finite() && lever > 0.0 && lever.is_finite()) {
            return bad(
                key("focal_length_mm"),
                format!("the geometry gives an object pixel of {s} mm and a lever of {lever} mm"),
            );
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
        let key = |k: &str| format!("beam[{i}] ({}).{k}", b.name);
        if b.name.trim().is_empty() {
            return bad(key("name"), "must not be empty".into());
        }
        if let Some(j) = rig.beams[..i].iter().position(|d| d.name == b.name) {
            return bad(key("name"), format!("duplicate beam name `{}` (also beam[{j}])", b.name));
        }
        for (j, v) in b.origin_mm.iter().enumerate() {
            if let Err(why) = within(*v, -1e9, 1e9, "mm") {
                return bad(key(&format!("origin_mm[{j}]")), why);
            }
        }
        for (j, v) in b.direction.iter().enumerate() {
            if !v.is_finite() {
                return bad(key(&format!("direction[{j}]")), format!("{v} is not a finite number"));
            }
        }
        // The length relative to the largest component, so huge components do not overflow.
        let m = b.direction.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if !(m > 0.0) || !(b.direction.iter().map(|x| (x / m).powi(2)).sum::<f64>().sqrt() > 0.0) {
            return bad(key("direction"), "must be a non-zero vector".into());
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

    /// The message of `text` as a rig file `rigs/bad.toml`, checked for what every TOML error
    /// must give: the file, then the key, on one line, with no placeholder key such as
    /// "(value)" or "(syntax)" and no phrase said twice.
    fn rig_error(text: &str) -> String {
        let e = parse_rig(text, Path::new("rigs/bad.toml")).unwrap_err().to_string();
        assert!(e.starts_with("rigs/bad.toml: "), "{e}");
        assert!(!e.contains('\n'), "{e}");
        for stray in ["(value)", "(syntax)", "invalid value: invalid value", "invalid TOML: invalid TOML"] {
            assert!(!e.contains(stray), "`{stray}` in: {e}");
        }
        e
    }

    #[test]
    fn toml_errors_name_the_file_and_the_key_without_a_placeholder() {
        // MINIMAL's `pixel_pitch_um = 9.82` is its line 6; the value starts at column 18.
        let pitch = |v: &str| MINIMAL.replace("pixel_pitch_um = 9.82", &format!("pixel_pitch_um = {v}"));
        for (text, key, at) in [
            (pitch("\"abc\""), "camera[0] (cam0).pixel_pitch_um: invalid value: ", "(line 6, column 18)"),
            (pitch("[1.0]"), "camera[0] (cam0).pixel_pitch_um: invalid value: ", "(line 6, column 18)"),
            (pitch("9.82.1"), "camera[0] (cam0).pixel_pitch_um: invalid TOML: ", "(line 6, column 22)"),
            (
                format!("{MINIMAL}[alignment]\nmarkers = -5\n"),
                "alignment.markers: invalid value: ",
                "(line 10, column 11)",
            ),
            (format!("{MINIMAL}[ambient\n"), "ambient: invalid TOML: ", "(line 9, column 9)"),
        ] {
            let e = rig_error(&text);
            assert!(e.starts_with(&format!("rigs/bad.toml: {key}")), "{e}");
            assert!(e.contains(at), "{e}");
        }
        // A key given twice is named at its second line.
        let e = rig_error(
            &MINIMAL.replace("pixel_pitch_um = 9.82", "pixel_pitch_um = 9.82\npixel_pitch_um = 9.82"),
        );
        assert!(
            e.starts_with("rigs/bad.toml: camera[0] (cam0).pixel_pitch_um: invalid TOML: duplicate key"),
            "{e}"
        );
        assert!(e.contains("(line 7,"), "{e}");
    }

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
    fn pinhole_rigs_parse_with_their_poses() {
        let text = format!(
            "[rig]\nmodel = \"pinhole\"\n{MINIMAL}position_mm = [990.0, 150.0, 20.0]\nroll_deg = -2.0\n"
        );
        let r = parse_rig(&text, Path::new("rig.toml")).unwrap();
        assert_eq!(r.rig.rig.model, RayModel::Pinhole);
        assert_eq!(r.rig.cameras[0].position_mm, Some([990.0, 150.0, 20.0]));
        assert_eq!(r.rig.cameras[0].roll_deg, Some(-2.0));
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
        // A pose 20 % nearer than distance_to_axis_mm says, and pose keys under `parallel`, warn.
        let near = format!("[rig]\nmodel = \"pinhole\"\n{MINIMAL}position_mm = [800.0, 0.0, 0.0]\n");
        let w = parse_rig(&near, Path::new("rig.toml")).unwrap().warnings;
        assert!(w.len() == 1 && w[0].contains("camera[0] (cam0).distance_to_axis_mm"), "{w:?}");
        let par = format!("{MINIMAL}roll_deg = 3.0\n");
        let w = parse_rig(&par, Path::new("rig.toml")).unwrap().warnings;
        assert!(w.len() == 1 && w[0].contains("ignored by the parallel model"), "{w:?}");
    }

    #[test]
    fn invalid_values_name_their_key() {
        let cases = [
            (MINIMAL.replace("1000.0", "10.0"), "distance_to_axis_mm"),
            (MINIMAL.replace("9.82", "0.0"), "pixel_pitch_um"),
            (format!("{MINIMAL}{}", MINIMAL.replace("40.0", "220.0")), "name"),
            (format!("{MINIMAL}{}", MINIMAL.replace("cam0", "cam1").replace("40.0", "220.0")), "angle_deg"),
            (format!("[ambient]\nrelative_humidity = 56\n{MINIMAL}"), "relative_humidity"),
            ("[rig]\nmodel = \"fisheye\"\n".to_string() + MINIMAL, "rig.model"),
            (format!("[rig]\nmodel = \"pinhole\"\n{MINIMAL}roll_deg = 1e400\n"), "roll_deg"),
            (format!("[rig]\nmodel = \"pinhole\"\n{MINIMAL}roll_deg = 400.0\n"), "camera[0] (cam0).roll_deg"),
            (
                format!("[rig]\nmodel = \"pinhole\"\n{MINIMAL}position_mm = [1.0, 2.0, 1e12]\n"),
                "camera[0] (cam0).position_mm[2]",
            ),
            (
                format!("[rig]\nmodel = \"pinhole\"\n{MINIMAL}position_mm = [0.0, 0.0, 5.0]\n"),
                "camera[0] (cam0).position_mm",
            ),
            (
                format!("[rig]\nmodel = \"pinhole\"\n{MINIMAL}position_mm = [0.0, 0.0, -100.0]\nlook_at_mm = [0.0, 0.0, 100.0]\n"),
                "camera[0] (cam0).look_at_mm",
            ),
            ("[[camera]]\nname = \"c\"\n".to_string(), "camera[0] (c).angle_deg"),
        ];
        for (text, key) in cases {
            let e = parse_rig(&text, Path::new("rig.toml")).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("rig.toml"), "{key}: {e}");
        }
    }
}
