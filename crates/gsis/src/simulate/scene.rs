//! Scenes: a rig (docs/dataset.md section 4), a phantom, a background pattern and the injected
//! camera misalignment (section 5), read from a scene TOML file or taken from the built-ins.
//!
//! A scene file is a rig.toml with four more tables (see `data/scenes/README.md`):
//! `[scene]` (name, description, image size, seed, frames, misalignment, marker size),
//! `[background]` (the [`DotPattern`]), `[[phantom]]` (one per component, `kind = "jet"` or
//! `"blob"`, see [`Phantom`]) and optional `[[misalignment]]` (one per camera).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::background::DotPattern;
use super::field::Field;
use super::phantom::Phantom;
use crate::error::{Error, Result};
use crate::geometry::Rig;
use crate::physics;

/// The raw → aligned map of section 5, `q = scale·R(a)·(x − c) + c + shift_px`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Misalignment {
    /// `a`, degrees; positive turns +u toward +v.
    #[serde(default)]
    pub rotation_deg: f64,
    /// Scale factor (default 1).
    #[serde(default = "one")]
    pub scale: f64,
    /// Shift, px.
    #[serde(default)]
    pub shift_px: [f64; 2],
}

fn one() -> f64 {
    1.0
}

impl Default for Misalignment {
    fn default() -> Self {
        Misalignment { rotation_deg: 0.0, scale: 1.0, shift_px: [0.0, 0.0] }
    }
}

impl Misalignment {
    /// Aligned position `q` of raw pixel `x`, for the axis crossing `c`.
    pub fn raw_to_aligned(&self, x: [f64; 2], c: [f64; 2]) -> [f64; 2] {
        let (sn, cs) = self.rotation_deg.to_radians().sin_cos();
        let (du, dv) = (x[0] - c[0], x[1] - c[1]);
        [
            self.scale * (cs * du - sn * dv) + c[0] + self.shift_px[0],
            self.scale * (sn * du + cs * dv) + c[1] + self.shift_px[1],
        ]
    }

    /// Raw position `x` of aligned point `q` (the inverse map).
    pub fn aligned_to_raw(&self, q: [f64; 2], c: [f64; 2]) -> [f64; 2] {
        let (sn, cs) = self.rotation_deg.to_radians().sin_cos();
        let (du, dv) =
            ((q[0] - c[0] - self.shift_px[0]) / self.scale, (q[1] - c[1] - self.shift_px[1]) / self.scale);
        [cs * du + sn * dv + c[0], -sn * du + cs * dv + c[1]]
    }

    /// A displacement in the raw frame from one in the aligned frame: `w_raw = R(−a)·w_al/scale`
    /// (section 5 carries `w_al = scale·R(a)·w_raw`).
    pub(crate) fn w_to_raw(&self, w_al: [f64; 2]) -> [f64; 2] {
        let (sn, cs) = self.rotation_deg.to_radians().sin_cos();
        [(cs * w_al[0] + sn * w_al[1]) / self.scale, (-sn * w_al[0] + cs * w_al[1]) / self.scale]
    }

    /// Whether this is the identity map.
    pub(crate) fn is_identity(&self) -> bool {
        self.rotation_deg == 0.0 && self.scale == 1.0 && self.shift_px == [0.0, 0.0]
    }

    /// The built-in small misalignment of camera `k` (≤ 0.61°, ≤ 0.7 %, ≤ 3.5 px): what a
    /// rigid truss leaves after mounting (paper, Sect. 2.5).
    pub(crate) fn default_for(k: usize) -> Self {
        const TABLE: [(f64, f64, [f64; 2]); 6] = [
            (0.35, 1.004, [2.1, -1.3]),
            (-0.52, 0.996, [-3.0, 0.8]),
            (0.18, 1.007, [1.2, 2.6]),
            (-0.27, 0.993, [-0.9, -2.2]),
            (0.61, 1.002, [3.4, 1.7]),
            (-0.44, 1.005, [-2.5, -3.1]),
        ];
        let (rotation_deg, scale, shift_px) = TABLE[k % TABLE.len()];
        Misalignment { rotation_deg, scale, shift_px }
    }
}

/// A complete scene: everything `gsis simulate` needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Short name (a built-in's name, or `[scene] name`).
    pub name: String,
    /// One line on what it shows.
    pub description: String,
    /// The rig written to `rig.toml`.
    pub rig: Rig,
    /// Stored image width, px.
    pub width_px: usize,
    /// Stored image height, px.
    pub height_px: usize,
    /// The random-dot background and sensor.
    pub pattern: DotPattern,
    /// The phantom's components, amplitudes resolved to kg/m³.
    pub phantoms: Vec<Phantom>,
    /// Raw → aligned map of each camera (same order as `rig.cameras`).
    pub misalignment: Vec<Misalignment>,
    /// Diameter of the calibration markers, mm.
    pub marker_diameter_mm: f64,
    /// Seed of the dot pattern and the noise.
    pub seed: u64,
    /// Number of flow frames (same plume, fresh sensor noise each).
    pub frames: usize,
    /// Field conditions of the frames (`[field]`, see [`super::field`]); references stay ideal.
    pub field: Field,
}

/// `[scene]` of a scene file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneSection {
    name: Option<String>,
    #[serde(default)]
    description: String,
    #[serde(default = "default_width")]
    width_px: usize,
    #[serde(default = "default_height")]
    height_px: usize,
    #[serde(default = "default_seed")]
    seed: u64,
    #[serde(default = "default_frames")]
    frames: usize,
    /// "default" (small built-in misalignment) or "none".
    #[serde(default = "default_mis")]
    misalignment: String,
    #[serde(default = "default_marker")]
    marker_diameter_mm: f64,
}

fn default_width() -> usize {
    640
}
fn default_height() -> usize {
    480
}
fn default_seed() -> u64 {
    1
}
fn default_frames() -> usize {
    1
}
fn default_mis() -> String {
    "default".into()
}
fn default_marker() -> f64 {
    10.0
}

/// `[[misalignment]]` of a scene file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct MisalignmentEntry {
    camera: String,
    #[serde(default)]
    rotation_deg: f64,
    #[serde(default = "one")]
    scale: f64,
    #[serde(default)]
    shift_px: [f64; 2],
}

impl Scene {
    /// Reads a scene file; returns the scene and the rig part's warnings (unknown keys).
    pub fn load(path: &Path) -> Result<(Scene, Vec<String>)> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Scene::parse(&text, path)
    }

    /// Parses scene-file text; `path` only names the file in messages.
    pub fn parse(text: &str, path: &Path) -> Result<(Scene, Vec<String>)> {
        let mut table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| crate::io::rig::syntax_error(text, path, &e))?;
        let section: SceneSection = match table.remove("scene") {
            Some(v) => {
                v.try_into().map_err(|e: toml::de::Error| crate::io::rig::table_error(path, "scene", &e))?
            }
            None => return Err(Error::config(path, "scene", "no [scene] table: not a scene file")),
        };
        let pattern: DotPattern = match table.remove("background") {
            Some(v) => v
                .try_into()
                .map_err(|e: toml::de::Error| crate::io::rig::table_error(path, "background", &e))?,
            None => DotPattern::default(),
        };
        let phantoms: Vec<Phantom> = match table.remove("phantom") {
            Some(toml::Value::Array(items)) => items
                .into_iter()
                .enumerate()
                .map(|(i, v)| {
                    v.try_into().map_err(|e: toml::de::Error| {
                        crate::io::rig::table_error(path, &format!("phantom[{i}]"), &e)
                    })
                })
                .collect::<Result<_>>()?,
            Some(_) => return Err(Error::config(path, "phantom", "must be an array of tables [[phantom]]")),
            None => return Err(Error::config(path, "phantom", "no [[phantom]] table: nothing to image")),
        };
        let entries: Vec<MisalignmentEntry> = match table.remove("misalignment") {
            Some(toml::Value::Array(items)) => items
                .into_iter()
                .enumerate()
                .map(|(i, v)| {
                    v.try_into().map_err(|e: toml::de::Error| {
                        crate::io::rig::table_error(path, &format!("misalignment[{i}]"), &e)
                    })
                })
                .collect::<Result<_>>()?,
            Some(_) => return Err(Error::config(path, "misalignment", "must be an array of tables")),
            None => Vec::new(),
        };
        let field = match table.remove("field") {
            Some(v) => Field::from_toml(v, path)?,
            None => Field::default(),
        };
        let rig_text = toml::to_string(&table).map_err(|e| Error::config(path, "rig", e.to_string()))?;
        let loaded = crate::io::rig::parse_rig(&rig_text, path)?;
        let rig = loaded.rig;
        let mut warnings = loaded.warnings;
        if rig.alignment.is_none() && !entries.is_empty() {
            warnings.push(format!(
                "{}: [[misalignment]] ignored: without [alignment] the images are taken as aligned",
                path.display()
            ));
        }
        let mut misalignment = match section.misalignment.as_str() {
            "default" if rig.alignment.is_some() => {
                (0..rig.cameras.len()).map(Misalignment::default_for).collect()
            }
            "default" | "none" => vec![Misalignment::default(); rig.cameras.len()],
            other => {
                return Err(Error::config(
                    path,
                    "scene.misalignment",
                    format!("`{other}` is neither \"default\" nor \"none\""),
                ))
            }
        };
        for (i, e) in entries.iter().enumerate() {
            let Some(k) = rig.cameras.iter().position(|c| c.name == e.camera) else {
                return Err(Error::config(
                    path,
                    format!("misalignment[{i}].camera"),
                    format!("no camera named `{}`", e.camera),
                ));
            };
            misalignment[k] =
                Misalignment { rotation_deg: e.rotation_deg, scale: e.scale, shift_px: e.shift_px };
        }
        let name = section.name.unwrap_or_else(|| {
            path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
        });
        let scene = Scene {
            name,
            description: section.description,
            rig,
            width_px: section.width_px,
            height_px: section.height_px,
            pattern,
            phantoms,
            misalignment,
            marker_diameter_mm: section.marker_diameter_mm,
            seed: section.seed,
            frames: section.frames,
            field,
        };
        let scene = scene.finish().map_err(|e| match e.into_param() {
            Ok((name, reason)) => Error::config(path, name, reason),
            Err(other) => other,
        })?;
        Ok((scene, warnings))
    }

    /// Resolves the phantom's amplitudes and checks the scene as a whole.
    pub fn finish(mut self) -> Result<Scene> {
        let amb = self.rig.ambient;
        for (i, p) in self.phantoms.iter_mut().enumerate() {
            p.resolve(&format!("phantom[{i}]"), &amb)?;
        }
        if self.phantoms.is_empty() {
            return Err(Error::param("phantom", "no component"));
        }
        if !(16..=8192).contains(&self.width_px) || !(16..=8192).contains(&self.height_px) {
            return Err(Error::param(
                "scene.width_px",
                format!("{}×{} px is out of 16..8192", self.width_px, self.height_px),
            ));
        }
        if !(1..=10_000).contains(&self.frames) {
            return Err(Error::param("scene.frames", format!("{} is out of 1..10000", self.frames)));
        }
        if self.pattern.bits != 8 && self.pattern.bits != 16 {
            return Err(Error::param("background.bits", format!("{} bits: only 8 or 16", self.pattern.bits)));
        }
        let p = &self.pattern;
        for (k, x) in [
            ("density_per_px2", p.density_per_px2),
            ("dot_sigma_px", p.dot_sigma_px),
            ("contrast", p.contrast),
        ] {
            if !(x > 0.0 && x.is_finite()) {
                return Err(Error::param(format!("background.{k}"), format!("{x} must be positive")));
            }
        }
        if !(p.background >= 0.0 && p.blur_px >= 0.0 && p.noise_rms_counts >= 0.0) {
            return Err(Error::param("background", "background, blur_px and noise_rms_counts must be ≥ 0"));
        }
        if !(self.marker_diameter_mm > 0.0) {
            return Err(Error::param("scene.marker_diameter_mm", "must be positive"));
        }
        if self.rig.alignment.is_none() {
            // Without [alignment] the tool takes the images as aligned: so must we.
            self.misalignment = vec![Misalignment::default(); self.rig.cameras.len()];
        }
        for (k, m) in self.misalignment.iter().enumerate() {
            if !(m.rotation_deg.abs() < 45.0
                && (m.scale - 1.0).abs() < 0.05
                && m.shift_px.iter().all(|x| x.is_finite()))
            {
                return Err(Error::param(
                    format!("misalignment of camera {k}"),
                    "rotation must be under 45° and scale within 5 % (section 5)",
                ));
            }
        }
        let names: Vec<String> = self.rig.cameras.iter().map(|c| c.name.clone()).collect();
        self.field.validate(&names)?;
        Ok(self)
    }

    /// Plume Gladstone–Dale constant and ambient index of the scene.
    pub fn optics(&self) -> (f64, f64) {
        let r = &self.rig;
        let g = physics::plume_gladstone_dale(&r.plume, &r.ambient, r.rig.wavelength_nm);
        (physics::ambient_refractive_index(&r.ambient, r.rig.wavelength_nm), g)
    }

    /// The scene as a scene file that [`Scene::parse`] reads back to the same scene (the
    /// phantom with its resolved amplitudes, the misalignment per camera).
    pub fn to_toml(&self) -> Result<String> {
        let err = |e: String| Error::stage("simulate", format!("scene to TOML: {e}"));
        let mut t = toml::Table::try_from(&self.rig).map_err(|e| err(e.to_string()))?;
        let mut sc = toml::Table::new();
        sc.insert("name".into(), self.name.clone().into());
        sc.insert("description".into(), self.description.clone().into());
        sc.insert("width_px".into(), (self.width_px as i64).into());
        sc.insert("height_px".into(), (self.height_px as i64).into());
        sc.insert("seed".into(), (self.seed as i64).into());
        sc.insert("frames".into(), (self.frames as i64).into());
        sc.insert("misalignment".into(), "none".into());
        sc.insert("marker_diameter_mm".into(), self.marker_diameter_mm.into());
        t.insert("scene".into(), sc.into());
        t.insert("background".into(), toml::Value::try_from(&self.pattern).map_err(|e| err(e.to_string()))?);
        t.insert("phantom".into(), toml::Value::try_from(&self.phantoms).map_err(|e| err(e.to_string()))?);
        let mis: Vec<toml::Value> = self
            .misalignment
            .iter()
            .zip(&self.rig.cameras)
            .filter(|(m, _)| !m.is_identity())
            .map(|(m, c)| {
                let mut e = toml::Table::try_from(m).expect("plain numbers");
                e.insert("camera".into(), c.name.clone().into());
                e.into()
            })
            .collect();
        if !mis.is_empty() {
            t.insert("misalignment".into(), mis.into());
        }
        if self.field.present {
            t.insert("field".into(), self.field.to_toml());
        }
        toml::to_string(&t).map_err(|e| err(e.to_string()))
    }

    /// Sets every camera's misalignment to the identity (the images come out aligned).
    pub fn without_misalignment(mut self) -> Scene {
        self.misalignment = vec![Misalignment::default(); self.rig.cameras.len()];
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misalignment_maps_invert_and_carry_displacements() {
        let m = Misalignment { rotation_deg: 0.7, scale: 1.01, shift_px: [2.0, -3.5] };
        let c = [319.5, 239.5];
        for x in [[0.0, 0.0], [600.0, 30.0], [123.4, 456.7]] {
            let q = m.raw_to_aligned(x, c);
            let back = m.aligned_to_raw(q, c);
            assert!((back[0] - x[0]).abs() < 1e-9 && (back[1] - x[1]).abs() < 1e-9);
            // A small raw displacement maps to w_al = scale·R(a)·w_raw (section 5).
            let w_raw = [0.3, -0.2];
            let q2 = m.raw_to_aligned([x[0] + w_raw[0], x[1] + w_raw[1]], c);
            let w_al = [q2[0] - q[0], q2[1] - q[1]];
            let w_back = m.w_to_raw(w_al);
            assert!((w_back[0] - w_raw[0]).abs() < 1e-9 && (w_back[1] - w_raw[1]).abs() < 1e-9);
        }
        // Positive rotation turns +u toward +v.
        let r = Misalignment { rotation_deg: 10.0, ..Default::default() };
        let q = r.raw_to_aligned([c[0] + 100.0, c[1]], c);
        assert!(q[1] > c[1]);
    }

    #[test]
    fn scene_file_errors_name_the_file_and_the_key_on_one_line() {
        let good = crate::simulate::builtin_scene("lab-pipe").unwrap().to_toml().unwrap();
        let path = Path::new("scenes/bad.toml");
        let error = |text: &str| {
            let e = Scene::parse(text, path).map(|_| ()).unwrap_err().to_string();
            assert!(e.starts_with("scenes/bad.toml: "), "{e}");
            assert!(!e.contains('\n') && !e.contains("(syntax)") && !e.contains("(value)"), "{e}");
            e
        };
        for (from, to, key) in [
            (
                "frames = 1\n",
                "frames = \"one\"\n",
                "scene.frames: invalid value: invalid type: string \"one\"",
            ),
            ("dot_sigma_px = 0.9\n", "dot_sigma_px = \"x\"\n", "background.dot_sigma_px: invalid value: "),
            ("kind = \"jet\"\n", "kind = \"jot\"\n", "phantom[0].kind: invalid value: unknown variant `jot`"),
        ] {
            assert!(good.contains(from), "{from}");
            let e = error(&good.replacen(from, to, 1));
            assert!(e.starts_with(&format!("scenes/bad.toml: {key}")), "{e}");
        }
        // A syntax error: its table and line, as in rig.toml.
        let e = error(&good.replacen("[scene]", "[scene", 1));
        let line = good.lines().position(|l| l == "[scene]").unwrap() + 1;
        // The table named by its `name`, as a camera is.
        assert!(e.starts_with("scenes/bad.toml: scene (lab-pipe): invalid TOML: "), "{e}");
        assert!(e.contains(&format!("(line {line}, column 7)")), "{e}");
    }

    #[test]
    fn builtin_scenes_round_trip_through_scene_files() {
        for name in crate::simulate::BUILTIN_SCENES {
            let scene = crate::simulate::builtin_scene(name).unwrap();
            let text = scene.to_toml().unwrap();
            let (back, warnings) = Scene::parse(&text, Path::new("x.toml")).unwrap();
            assert!(warnings.is_empty(), "{name}: {warnings:?}");
            assert_eq!(back, scene, "{name}");
        }
    }

    #[test]
    fn scene_file_errors_name_file_and_key() {
        let base = crate::simulate::builtin_scene("lab-pipe").unwrap().to_toml().unwrap();
        let cases = [
            (base.replace("radius_mm = 11.0", "radius_mm = -1.0"), "phantom[0].radius_mm"),
            (base.replace("[scene]", "[scene]\nwidth = 3"), "scene"),
            (base.replace("kind = \"jet\"", "kind = \"cone\""), "phantom[0]"),
            (base.replace("pressure_pa = 96800.0", "pressure_pa = 0.968"), "ambient.pressure_pa"),
            (format!("{base}\n[[misalignment]]\ncamera = \"cam9\"\n"), "misalignment[6].camera"),
        ];
        for (text, key) in cases {
            let e = Scene::parse(&text, Path::new("my.toml")).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("my.toml"), "{key}: {e}");
        }
    }
}
