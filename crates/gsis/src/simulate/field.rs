//! Field conditions: flow frames as an outdoor camera takes them, minutes after its reference
//! (docs/dataset.md section 8). The camera moves and rolls a little, auto-exposure and daylight
//! change the brightness, a vehicle body covers part of the view, a camera gets knocked or
//! cabled to the wrong port. References stay ideal; only the frames change.
//!
//! A frame of the ideal simulation (the background seen through the plume, intensity as a
//! fraction of full scale, raw camera frame) is turned into the field frame in the order
//! the light takes:
//!
//! 1. **Camera motion** (shift `motion_px`, roll `roll_deg` about `(u_c, v_c)`, both in the
//!    aligned frame like `w`): content at `q` in the reference is found at
//!    `p = R(roll)·(q − c) + c + motion_px` in the frame, `R` turning +u toward +v. The whole
//!    picture moves, plume included, so the ideal frame is resampled at `q(p)` by quintic
//!    B-spline interpolation (exact on polynomials to degree 5, so blobs keep their centroid;
//!    on the dot texture its error is far below the sensor noise). Where `q(p)` falls outside
//!    the ideal frame the picture is mirrored: new content entering the view does not match
//!    the reference either.
//! 2. **Occluder**: a body in front of the background (flat or textured, dark by default)
//!    over a rectangle of the frame, e.g. `occluded = [row_frac, col_frac]`: rows
//!    `v ≥ row_frac·H` and columns `u < col_frac·W` (the convention of
//!    `examples/lab-pipe-field/truth/field.json`).
//! 3. **Photometry**: `I ← gain·L(u, v)·I + offset`, `L` a smooth illumination field (a linear
//!    ramp from `from` to `to` across the image along `angle_deg`); the body is lit and
//!    exposed like the rest.
//! 4. **Blur** (optics, after the light reached the lens): the discrete Gaussian kernel
//!    `e^{−t}·I_n(t)`, `t = σ²` (Lindeberg 1990), whose variance is exactly `σ²` even for
//!    σ below a pixel, where a sampled Gaussian would blur far less than asked.
//! 5. **Noise**: extra Gaussian noise of `noise_sigma` (fraction of full scale, seeded, fresh
//!    each frame) on top of the scene's sensor noise; then the sensor's quantisation
//!    (section 3's `to_counts`), then an optional coarser `bit_depth` (8-bit levels stored
//!    in the dataset's full scale) and an optional JPEG round trip at `jpeg_quality`.
//!
//! `knocked = true` adds [`KNOCK_MOTION_PX`] and [`KNOCK_ROLL_DEG`] to the motion (a camera
//! bumped after its reference); `swap_with = "camX"` exchanges the two cameras' frame files
//! (the "cabled to the wrong port" case). `truth/field.json` (`Field::truth_json`) lists
//! what was applied, in the format of the shared example.

use std::collections::BTreeMap;

use ndarray::Array2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use super::background::{to_counts, DotPattern};
use super::rng::Rng;
use super::scene::Misalignment;
use crate::error::{Error, Result};

/// Motion a knocked camera adds, px (25 px).
pub const KNOCK_MOTION_PX: [f64; 2] = [20.0, -15.0];
/// Roll a knocked camera adds, degrees.
pub const KNOCK_ROLL_DEG: f64 = 2.0;

/// The conventions written to `truth/field.json`: the shared example's sentence, then the
/// extra keys this simulator writes.
pub const FIELD_CONVENTIONS: &str = "docs/dataset.md section 8: content at q in the reference is found at R(roll)(q - c) + c + motion_px in the frame, c = the image centre, roll positive from +u toward +v; then brightness x gain; occluded: a dark body over rows >= the first fraction of H and columns < the second fraction of W. Extra keys (gsis simulate): c = (u_c, v_c) of the camera (the image centre unless the rig sets it), motion_px and roll_deg in the aligned frame and including a knock; occluder_rect: [u0, v0, u1, v1] fractions of W and H, body over u0*W <= u < u1*W and v0*H <= v < v1*H; brightness: I <- gain * L(u, v) * I + offset (fraction of full scale), illumination L = from + (to - from) * s, s from 0 to 1 across the image along angle_deg (0 = +u, 90 = +v); blur_sigma_px: Gaussian optics blur after the photometry; noise_sigma: extra Gaussian noise (fraction of full scale) after the blur; bit_depth, jpeg_quality: requantisation of the stored frame; knocked: the camera was bumped (motion and roll include it); swapped_with: this camera's frame files hold the other camera's frames (values listed under the camera that took them); references are ideal";

/// A smooth multiplicative illumination field: a linear ramp across the image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Illumination {
    /// Factor at the image's first extreme along the ramp.
    pub from: f64,
    /// Factor at the opposite extreme.
    pub to: f64,
    /// Direction of the ramp in the image, degrees: 0 along +u, 90 along +v.
    #[serde(default)]
    pub angle_deg: f64,
}

impl Illumination {
    /// The factor at pixel `(u, v)` of a `width × height` image: `from` at the corner that lies
    /// furthest back along the ramp's direction, `to` at the furthest forward.
    pub fn factor(&self, u: f64, v: f64, width: usize, height: usize) -> f64 {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let proj = |x: f64, y: f64| x * c + y * s;
        let (w1, h1) = ((width - 1) as f64, (height - 1) as f64);
        let corners = [proj(0.0, 0.0), proj(w1, 0.0), proj(0.0, h1), proj(w1, h1)];
        let lo = corners.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = corners.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let t = if hi > lo { (proj(u, v) - lo) / (hi - lo) } else { 0.0 };
        self.from + (self.to - self.from) * t
    }
}

/// A body in front of the background over a rectangle of the frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Occluder {
    /// `[u0, v0, u1, v1]`, fractions of W and H: pixels with `u0·W ≤ u < u1·W` and
    /// `v0·H ≤ v < v1·H` are covered.
    pub rect: [f64; 4],
    /// The body's brightness, fraction of full scale.
    pub level: f64,
    /// RMS of the body's own smooth texture (no match to the reference), fraction of full scale.
    pub texture: f64,
}

impl Occluder {
    /// Whether pixel `(u, v)` of a `width × height` frame is covered.
    pub fn covers(&self, u: usize, v: usize, width: usize, height: usize) -> bool {
        let (u, v, w, h) = (u as f64, v as f64, width as f64, height as f64);
        u >= self.rect[0] * w && u < self.rect[2] * w && v >= self.rect[1] * h && v < self.rect[3] * h
    }
}

/// Default brightness of an occluding body: a dark vehicle, fraction of full scale.
pub const OCCLUDER_LEVEL: f64 = 0.03;

/// The field conditions of one camera's frames, as written in a scene's `[field.CAM]` or
/// `[field.all]` table. Every key is optional; a missing key is neutral (no motion, gain 1,
/// no body...), and a camera's own table overrides `[field.all]` key by key.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConditions {
    /// Camera shift of the frame against its reference, px `(u, v)`, aligned frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_px: Option<[f64; 2]>,
    /// Camera roll about `(u_c, v_c)`, degrees, positive from +u toward +v.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roll_deg: Option<f64>,
    /// Exposure factor of the frame (auto-exposure, daylight), > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// Brightness offset added after the gain, fraction of full scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// Smooth illumination field multiplying the frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub illumination: Option<Illumination>,
    /// Gaussian optics blur of the frame, σ in px.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blur_sigma_px: Option<f64>,
    /// Extra Gaussian noise on the frame, rms as a fraction of full scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_sigma: Option<f64>,
    /// A body over rows `≥ row_frac·H` and columns `< col_frac·W`: `[row_frac, col_frac]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occluded: Option<[f64; 2]>,
    /// A body over a general rectangle `[u0, v0, u1, v1]` (fractions of W and H).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occluder_rect: Option<[f64; 4]>,
    /// The body's brightness, fraction of full scale (default [`OCCLUDER_LEVEL`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occluder_level: Option<f64>,
    /// RMS of the body's own texture, fraction of full scale (default 0: flat).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occluder_texture: Option<f64>,
    /// Requantise the stored frame to 8 (or 16) bits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bit_depth: Option<u32>,
    /// Pass the frame through an 8-bit JPEG of this quality (1..100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jpeg_quality: Option<u8>,
    /// The camera was knocked after its reference: adds [`KNOCK_MOTION_PX`], [`KNOCK_ROLL_DEG`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub knocked: Option<bool>,
    /// This camera's frame files are exchanged with this other camera's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub swap_with: Option<String>,
}

impl CameraConditions {
    /// `self` with every key it leaves unset taken from `base`.
    pub fn over(&self, base: &CameraConditions) -> CameraConditions {
        CameraConditions {
            motion_px: self.motion_px.or(base.motion_px),
            roll_deg: self.roll_deg.or(base.roll_deg),
            gain: self.gain.or(base.gain),
            offset: self.offset.or(base.offset),
            illumination: self.illumination.or(base.illumination),
            blur_sigma_px: self.blur_sigma_px.or(base.blur_sigma_px),
            noise_sigma: self.noise_sigma.or(base.noise_sigma),
            occluded: self.occluded.or(base.occluded),
            occluder_rect: self.occluder_rect.or(base.occluder_rect),
            occluder_level: self.occluder_level.or(base.occluder_level),
            occluder_texture: self.occluder_texture.or(base.occluder_texture),
            bit_depth: self.bit_depth.or(base.bit_depth),
            jpeg_quality: self.jpeg_quality.or(base.jpeg_quality),
            knocked: self.knocked.or(base.knocked),
            swap_with: self.swap_with.clone().or_else(|| base.swap_with.clone()),
        }
    }

    /// Checks every value; `key` prefixes the names in the errors (`field.cam1`).
    pub fn validate(&self, key: &str) -> Result<()> {
        let bad = |k: &str, why: String| Err(Error::param(format!("{key}.{k}"), why));
        if let Some(m) = self.motion_px {
            if !m.iter().all(|x| x.is_finite() && x.abs() <= 1000.0) {
                return bad("motion_px", format!("{m:?} must be finite and within ±1000 px"));
            }
        }
        if let Some(r) = self.roll_deg {
            if !(r.is_finite() && r.abs() <= 30.0) {
                return bad("roll_deg", format!("{r} must be within ±30°"));
            }
        }
        if let Some(g) = self.gain {
            if !(g.is_finite() && g > 0.0 && g <= 10.0) {
                return bad("gain", format!("{g} must be in (0, 10]"));
            }
        }
        for (k, x) in [("offset", self.offset), ("occluder_level", self.occluder_level)] {
            if let Some(x) = x {
                if !(x.is_finite() && x.abs() <= 1.0) {
                    return bad(k, format!("{x} must be a fraction of full scale in -1..1"));
                }
            }
        }
        if let Some(l) = self.illumination {
            if !(l.from.is_finite()
                && l.to.is_finite()
                && l.from > 0.0
                && l.to > 0.0
                && l.angle_deg.is_finite())
            {
                return bad(
                    "illumination",
                    format!("from {} and to {} must be positive factors", l.from, l.to),
                );
            }
        }
        if let Some(s) = self.blur_sigma_px {
            if !(s.is_finite() && (0.0..=10.0).contains(&s)) {
                return bad("blur_sigma_px", format!("{s} must be in 0..10 px"));
            }
        }
        for (k, x) in [("noise_sigma", self.noise_sigma), ("occluder_texture", self.occluder_texture)] {
            if let Some(x) = x {
                if !(x.is_finite() && (0.0..0.5).contains(&x)) {
                    return bad(k, format!("{x} must be a fraction of full scale in 0..0.5"));
                }
            }
        }
        if let Some(o) = self.occluded {
            if !o.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)) {
                return bad("occluded", format!("{o:?}: both fractions must be in 0..1"));
            }
        }
        if let Some(r) = self.occluder_rect {
            if !(r.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)) && r[0] < r[2] && r[1] < r[3]) {
                return bad(
                    "occluder_rect",
                    format!("{r:?}: [u0, v0, u1, v1] in 0..1 with u0 < u1, v0 < v1"),
                );
            }
        }
        if self.occluded.is_some() && self.occluder_rect.is_some() {
            return bad("occluder_rect", "give either occluded or occluder_rect, not both".into());
        }
        if let Some(b) = self.bit_depth {
            if b != 8 && b != 16 {
                return bad("bit_depth", format!("{b} bits: only 8 or 16"));
            }
        }
        if let Some(q) = self.jpeg_quality {
            if !(1..=100).contains(&q) {
                return bad("jpeg_quality", format!("{q} is out of 1..100"));
            }
        }
        Ok(())
    }

    /// The concrete values these conditions apply (neutral where unset).
    pub fn applied(&self) -> Applied {
        let knocked = self.knocked.unwrap_or(false);
        let mut motion_px = self.motion_px.unwrap_or([0.0, 0.0]);
        let mut roll_deg = self.roll_deg.unwrap_or(0.0);
        if knocked {
            motion_px = [motion_px[0] + KNOCK_MOTION_PX[0], motion_px[1] + KNOCK_MOTION_PX[1]];
            roll_deg += KNOCK_ROLL_DEG;
        }
        let rect = match (self.occluded, self.occluder_rect) {
            (Some([row, col]), _) => Some([0.0, row, col, 1.0]),
            (None, Some(r)) => Some(r),
            (None, None) => None,
        };
        Applied {
            motion_px,
            roll_deg,
            gain: self.gain.unwrap_or(1.0),
            offset: self.offset.unwrap_or(0.0),
            illumination: self.illumination,
            blur_sigma_px: self.blur_sigma_px.unwrap_or(0.0),
            noise_sigma: self.noise_sigma.unwrap_or(0.0),
            occluder: rect.map(|rect| Occluder {
                rect,
                level: self.occluder_level.unwrap_or(OCCLUDER_LEVEL),
                texture: self.occluder_texture.unwrap_or(0.0),
            }),
            occluded: self.occluded,
            bit_depth: self.bit_depth,
            jpeg_quality: self.jpeg_quality,
            knocked,
            swap_with: self.swap_with.clone(),
        }
    }
}

/// The concrete conditions applied to one camera's frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// Total shift, px (a knock included), aligned frame.
    pub motion_px: [f64; 2],
    /// Total roll, degrees (a knock included).
    pub roll_deg: f64,
    /// Exposure factor.
    pub gain: f64,
    /// Brightness offset, fraction of full scale.
    pub offset: f64,
    /// Illumination field, if any.
    pub illumination: Option<Illumination>,
    /// Optics blur σ, px.
    pub blur_sigma_px: f64,
    /// Extra noise rms, fraction of full scale.
    pub noise_sigma: f64,
    /// The occluding body, if any.
    pub occluder: Option<Occluder>,
    /// The `occluded` pair as given (written to field.json as it is).
    pub occluded: Option<[f64; 2]>,
    /// Requantisation of the stored frame.
    pub bit_depth: Option<u32>,
    /// JPEG quality of the round trip.
    pub jpeg_quality: Option<u8>,
    /// Whether the knock is in the motion.
    pub knocked: bool,
    /// The camera whose frame files this camera's are exchanged with.
    pub swap_with: Option<String>,
}

impl Applied {
    /// Whether the frames' pixels come out exactly as without field conditions (a swap only
    /// exchanges files).
    pub(crate) fn leaves_pixels(&self) -> bool {
        self.motion_px == [0.0, 0.0]
            && self.roll_deg == 0.0
            && self.gain == 1.0
            && self.offset == 0.0
            && self.illumination.is_none()
            && self.blur_sigma_px == 0.0
            && self.noise_sigma == 0.0
            && self.occluder.is_none()
            && self.bit_depth.is_none_or(|b| b == 16)
            && self.jpeg_quality.is_none()
    }

    /// Whether the camera moved or rolled.
    pub fn moves(&self) -> bool {
        self.motion_px != [0.0, 0.0] || self.roll_deg != 0.0
    }

    /// Reference position `q` (aligned frame) of the content seen at frame position `p`:
    /// the inverse of `p = R(roll)(q − c) + c + motion_px`.
    pub(crate) fn source_of(&self, p: [f64; 2], c: [f64; 2]) -> [f64; 2] {
        let (sn, cs) = self.roll_deg.to_radians().sin_cos();
        let (du, dv) = (p[0] - c[0] - self.motion_px[0], p[1] - c[1] - self.motion_px[1]);
        [cs * du + sn * dv + c[0], -sn * du + cs * dv + c[1]]
    }

    /// Frame position `p` of reference content at `q` (aligned frame).
    pub fn moved(&self, q: [f64; 2], c: [f64; 2]) -> [f64; 2] {
        let (sn, cs) = self.roll_deg.to_radians().sin_cos();
        let (du, dv) = (q[0] - c[0], q[1] - c[1]);
        [cs * du - sn * dv + c[0] + self.motion_px[0], sn * du + cs * dv + c[1] + self.motion_px[1]]
    }

    /// This camera's entry of `truth/field.json`'s `applied`.
    pub(crate) fn truth_json(&self) -> Value {
        let mut m = serde_json::Map::new();
        m.insert("motion_px".into(), json!(self.motion_px));
        m.insert("roll_deg".into(), json!(self.roll_deg));
        m.insert("gain".into(), json!(self.gain));
        if let Some(o) = self.occluded {
            m.insert("occluded".into(), json!(o));
        } else if let Some(o) = &self.occluder {
            m.insert("occluder_rect".into(), json!(o.rect));
        }
        if let Some(o) = &self.occluder {
            m.insert("occluder_level".into(), json!(o.level));
            if o.texture > 0.0 {
                m.insert("occluder_texture".into(), json!(o.texture));
            }
        }
        if self.offset != 0.0 {
            m.insert("offset".into(), json!(self.offset));
        }
        if let Some(l) = self.illumination {
            m.insert("illumination".into(), json!({"from": l.from, "to": l.to, "angle_deg": l.angle_deg}));
        }
        if self.blur_sigma_px > 0.0 {
            m.insert("blur_sigma_px".into(), json!(self.blur_sigma_px));
        }
        if self.noise_sigma > 0.0 {
            m.insert("noise_sigma".into(), json!(self.noise_sigma));
        }
        if let Some(b) = self.bit_depth {
            m.insert("bit_depth".into(), json!(b));
        }
        if let Some(q) = self.jpeg_quality {
            m.insert("jpeg_quality".into(), json!(q));
        }
        if self.knocked {
            m.insert("knocked".into(), json!(true));
        }
        if let Some(s) = &self.swap_with {
            m.insert("swapped_with".into(), json!(s));
        }
        Value::Object(m)
    }
}

/// The `[field]` table of a scene: `[field.all]` for every camera, `[field.CAM]` per camera.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Field {
    /// Conditions of every camera.
    pub all: CameraConditions,
    /// Per camera (by name), over `all`.
    pub cameras: BTreeMap<String, CameraConditions>,
    /// Whether the scene has field conditions at all (a `[field]` table, even a neutral one):
    /// then `truth/field.json` is written.
    pub present: bool,
}

impl Field {
    /// Reads a `[field]` table; `path` names the file in errors.
    pub fn from_toml(value: toml::Value, path: &std::path::Path) -> Result<Field> {
        let toml::Value::Table(t) = value else {
            return Err(Error::config(path, "field", "must be a table: [field.all], [field.CAM]"));
        };
        let mut f = Field { present: true, ..Field::default() };
        for (k, v) in t {
            let c: CameraConditions = v
                .try_into()
                .map_err(|e: toml::de::Error| crate::io::rig::table_error(path, &format!("field.{k}"), &e))?;
            if k == "all" {
                f.all = c;
            } else {
                f.cameras.insert(k, c);
            }
        }
        Ok(f)
    }

    /// Reads a field file: a `[field]` table like a scene file's, or its `[all]` and `[CAM]`
    /// tables at the top level.
    pub fn load(path: &std::path::Path) -> Result<Field> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut t: toml::Table =
            text.parse().map_err(|e: toml::de::Error| crate::io::rig::syntax_error(&text, path, &e))?;
        let v = t.remove("field").unwrap_or(toml::Value::Table(t));
        Field::from_toml(v, path)
    }

    /// The `[field]` table as TOML (what [`Field::from_toml`] reads back).
    pub fn to_toml(&self) -> toml::Value {
        let mut t = toml::Table::new();
        if self.all != CameraConditions::default() {
            t.insert("all".into(), toml::Value::try_from(&self.all).expect("plain values"));
        }
        for (k, c) in &self.cameras {
            t.insert(k.clone(), toml::Value::try_from(c).expect("plain values"));
        }
        toml::Value::Table(t)
    }

    /// `other`'s keys over `self`'s, camera by camera and key by key.
    pub fn overridden_by(&self, other: &Field) -> Field {
        let mut out = self.clone();
        out.all = other.all.over(&self.all);
        for (k, c) in &other.cameras {
            let base = self.cameras.get(k).cloned().unwrap_or_default();
            out.cameras.insert(k.clone(), c.over(&base));
        }
        out.present |= other.present;
        out
    }

    /// The merged conditions of the camera named `camera`.
    pub fn conditions(&self, camera: &str) -> CameraConditions {
        match self.cameras.get(camera) {
            Some(c) => c.over(&self.all),
            None => self.all.clone(),
        }
    }

    /// What is applied to `camera`'s frames.
    pub fn applied(&self, camera: &str) -> Applied {
        self.conditions(camera).applied()
    }

    /// Checks the table against the rig's camera names: every key a camera (or `all`), every
    /// value in range, swaps in consistent pairs. Errors name `field.CAM.key`.
    pub fn validate(&self, names: &[String]) -> Result<()> {
        self.all.validate("field.all")?;
        if self.all.swap_with.is_some() {
            return Err(Error::param(
                "field.all.swap_with",
                "a swap names one camera: give it in [field.CAM]",
            ));
        }
        for (k, c) in &self.cameras {
            if !names.contains(k) {
                return Err(Error::param(
                    format!("field.{k}"),
                    format!("no camera named `{k}` (cameras: {})", names.join(", ")),
                ));
            }
            c.validate(&format!("field.{k}"))?;
        }
        for a in names {
            let Some(b) = self.conditions(a).swap_with else { continue };
            let key = format!("field.{a}.swap_with");
            if !names.contains(&b) {
                return Err(Error::param(key, format!("no camera named `{b}`")));
            }
            if &b == a {
                return Err(Error::param(key, "a camera cannot swap with itself"));
            }
            if let Some(back) = self.conditions(&b).swap_with {
                if &back != a {
                    return Err(Error::param(key, format!("{b} already swaps with {back}")));
                }
            }
            // Another camera swapping with `b` too makes the pairs ambiguous.
            for c in names {
                if c != a && self.conditions(c).swap_with.as_deref() == Some(b.as_str()) {
                    return Err(Error::param(key, format!("{c} swaps with {b} too")));
                }
            }
        }
        Ok(())
    }

    /// The swapped pairs `(i, j)`, `i < j`, as indices into `names`.
    pub fn swaps(&self, names: &[String]) -> Vec<(usize, usize)> {
        let mut pairs = Vec::new();
        for (i, a) in names.iter().enumerate() {
            if let Some(b) = self.conditions(a).swap_with {
                if let Some(j) = names.iter().position(|n| *n == b) {
                    let p = (i.min(j), i.max(j));
                    if !pairs.contains(&p) {
                        pairs.push(p);
                    }
                }
            }
        }
        pairs
    }

    /// `truth/field.json`: the conventions and, per camera, what was applied (a swap's partner
    /// written on both cameras).
    pub(crate) fn truth_json(&self, names: &[String]) -> Value {
        let mut applied = serde_json::Map::new();
        let swaps = self.swaps(names);
        for (k, n) in names.iter().enumerate() {
            let mut a = self.applied(n);
            for &(i, j) in &swaps {
                if i == k {
                    a.swap_with = Some(names[j].clone());
                } else if j == k {
                    a.swap_with = Some(names[i].clone());
                }
            }
            applied.insert(n.clone(), a.truth_json());
        }
        json!({"conventions": FIELD_CONVENTIONS, "applied": Value::Object(applied)})
    }
}

/// Bounds for per-camera conditions drawn at random (seeded): `gsis simulate`'s quick flags.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RandomBounds {
    /// Shift magnitude uniform in `0..max`, direction uniform, px.
    pub shift_px: Option<f64>,
    /// Roll uniform in `−max..max`, degrees.
    pub roll_deg: Option<f64>,
    /// Gain uniform in `a..b`.
    pub gain_range: Option<[f64; 2]>,
    /// Illumination ramp from `1 − a` to `1 + a`, `a` uniform in `0..max`, direction uniform.
    pub illumination_ramp: Option<f64>,
    /// Blur σ uniform in `0..max`, px.
    pub blur_px: Option<f64>,
    /// Extra noise (the same on every camera), fraction of full scale.
    pub noise: Option<f64>,
    /// A body over the lower left, area uniform in `0..max` of the view, shape random.
    pub occluder_frac: Option<f64>,
}

impl RandomBounds {
    /// Whether no bound is set.
    pub fn is_empty(&self) -> bool {
        *self == RandomBounds::default()
    }

    /// Per-camera conditions drawn within the bounds. Each quantity of each camera has its own
    /// stream, so adding a flag does not change the values the others draw.
    pub fn draw(&self, names: &[String], seed: u64) -> Field {
        let mut f = Field { present: true, ..Field::default() };
        for (k, n) in names.iter().enumerate() {
            let rng = |q: u64| {
                Rng::new(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ ((k as u64 + 1) << 32) ^ (q << 56))
            };
            let mut c = CameraConditions::default();
            if let Some(m) = self.shift_px {
                let mut r = rng(1);
                let (mag, phi) = (m * r.uniform(), 2.0 * std::f64::consts::PI * r.uniform());
                c.motion_px = Some([round6(mag * phi.cos()), round6(mag * phi.sin())]);
            }
            if let Some(m) = self.roll_deg {
                c.roll_deg = Some(round6(m * (2.0 * rng(2).uniform() - 1.0)));
            }
            if let Some([a, b]) = self.gain_range {
                c.gain = Some(round6(a + (b - a) * rng(3).uniform()));
            }
            if let Some(m) = self.illumination_ramp {
                let mut r = rng(4);
                let a = m * r.uniform();
                c.illumination = Some(Illumination {
                    from: round6(1.0 - a),
                    to: round6(1.0 + a),
                    angle_deg: round6(360.0 * r.uniform()),
                });
            }
            if let Some(m) = self.blur_px {
                c.blur_sigma_px = Some(round6(m * rng(5).uniform()));
            }
            if let Some(m) = self.noise {
                c.noise_sigma = Some(m);
            }
            if let Some(m) = self.occluder_frac {
                let mut r = rng(6);
                let area = m * r.uniform();
                // Width fraction around √area (aspect within e^±0.5), both sides within the view.
                let width = (area.sqrt() * (r.uniform() - 0.5).exp()).clamp(area, 1.0);
                let height = if width > 0.0 { (area / width).min(1.0) } else { 0.0 };
                c.occluded = Some([round6(1.0 - height), round6(width)]);
            }
            f.cameras.insert(n.clone(), c);
        }
        f
    }
}

/// Rounds to 6 decimals, so drawn values read back from field.json and scene.toml exactly.
fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// Where the frame's pixels come from: the axis crossing and the camera's raw → aligned map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameGeometry {
    /// `(u_c, v_c)`, px.
    pub centre_px: [f64; 2],
    /// The raw → aligned map of the stored images (identity for aligned images).
    pub misalignment: Misalignment,
}

impl FrameGeometry {
    /// The raw position in the ideal frame whose content appears at raw pixel `x` of the moved
    /// frame: the motion is defined in the aligned frame, so `x → A(x) → q → A⁻¹(q)`.
    pub(crate) fn source_raw(&self, a: &Applied, x: [f64; 2]) -> [f64; 2] {
        let m = &self.misalignment;
        if m.is_identity() {
            a.source_of(x, self.centre_px)
        } else {
            m.aligned_to_raw(a.source_of(m.raw_to_aligned(x, self.centre_px), self.centre_px), self.centre_px)
        }
    }
}

impl FrameGeometry {
    /// The shift `d` at raw pixel `x` of the moved frame for the background renderer, which
    /// shows the background at `x − d`: the frame shows what the ideal frame shows at
    /// `s = source_raw(x)`, the background at `s − w_raw(s)`, so `d = x − s + w_raw(s)`.
    /// `w_raw` is the plume's displacement at a raw position (traced there, not interpolated).
    pub(crate) fn background_shift(
        &self,
        a: &Applied,
        x: [f64; 2],
        w_raw: impl Fn([f64; 2]) -> [f64; 2],
    ) -> [f64; 2] {
        let s = self.source_raw(a, x);
        let d = w_raw(s);
        [x[0] - s[0] + d[0], x[1] - s[1] + d[1]]
    }
}

/// Poles of the quintic B-spline's interpolation prefilter (Unser, Aldroubi and Eden, IEEE
/// Trans. Signal Process. 41, 1993; values as in Thévenaz, Blu and Unser, IEEE Trans. Med.
/// Imaging 19, 2000).
const QUINTIC_POLES: [f64; 2] = [-0.430_575_347_099_973_8, -0.043_096_288_203_264_65];

/// Turns samples into quintic B-spline coefficients in place (mirror boundaries), so that
/// `Σ c_k β⁵(n − k)` gives the samples back: causal then anti-causal recursion per pole.
fn bspline_prefilter(line: &mut [f64]) {
    let n = line.len();
    if n < 2 {
        return;
    }
    let gain: f64 = QUINTIC_POLES.iter().map(|&z| (1.0 - z) * (1.0 - 1.0 / z)).product();
    for x in line.iter_mut() {
        *x *= gain;
    }
    for &z in &QUINTIC_POLES {
        // Causal start: Σ z^k c_k over the horizon where z^k stays above 1e-16 (mirror beyond).
        let horizon = ((1e-16f64).ln() / z.abs().ln()).ceil() as usize;
        let mut sum = 0.0;
        let mut zk = 1.0;
        for k in 0..horizon.min(2 * n - 2) {
            let idx = if k < n { k } else { 2 * n - 2 - k };
            sum += zk * line[idx];
            zk *= z;
        }
        line[0] = sum;
        for k in 1..n {
            line[k] += z * line[k - 1];
        }
        line[n - 1] = (z / (z * z - 1.0)) * (z * line[n - 2] + line[n - 1]);
        for k in (0..n - 1).rev() {
            line[k] = z * (line[k + 1] - line[k]);
        }
    }
}

/// The centred quintic B-spline `β⁵(x) = (1/120)·Σ_k (−1)^k C(6,k)·(x + 3 − k)₊⁵`.
fn beta5(x: f64) -> f64 {
    const C6: [f64; 7] = [1.0, -6.0, 15.0, -20.0, 15.0, -6.0, 1.0];
    let x = x.abs();
    if x >= 3.0 {
        return 0.0;
    }
    // The symmetric form needs only the terms whose knots lie right of −x: (3 − k − x)₊ with x ≥ 0.
    let mut acc = 0.0;
    for (k, c) in C6.iter().enumerate() {
        let t = 3.0 - k as f64 - x;
        if t > 0.0 {
            acc += c * t.powi(5);
        }
    }
    acc / 120.0
}

/// Mirror index of `i` into `0..n` (the prefilter's boundary convention).
fn mirror(i: i64, n: usize) -> usize {
    let n = n as i64;
    if n == 1 {
        return 0;
    }
    let period = 2 * n - 2;
    let mut k = i.rem_euclid(period);
    if k >= n {
        k = period - k;
    }
    k as usize
}

/// Samples `image` at `src(u, v)` for every output pixel by quintic B-spline interpolation:
/// it reproduces polynomials up to degree 5 exactly (so a shifted ramp or blob keeps its
/// centroid) and passes the dot texture's band nearly flat, where a truncated windowed sinc
/// shifts a blob's centroid by ~0.01 px. Beyond the image the picture is mirrored.
pub fn resample(image: &Array2<f64>, src: impl Fn(usize, usize) -> [f64; 2] + Sync) -> Array2<f64> {
    let (h, w) = image.dim();
    let mut coef = image.clone();
    coef.as_slice_mut().expect("contiguous").par_chunks_mut(w).for_each(bspline_prefilter);
    let mut cols = coef.t().as_standard_layout().into_owned();
    cols.as_slice_mut().expect("contiguous").par_chunks_mut(h).for_each(bspline_prefilter);
    let coef = cols.t().as_standard_layout().into_owned();
    let c = coef.as_slice().expect("contiguous");
    let mut out = Array2::<f64>::zeros((h, w));
    out.as_slice_mut().expect("contiguous").par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, px) in row.iter_mut().enumerate() {
            let [x, y] = src(u, v);
            let (x, y) = (x.clamp(-1e6, 1e6), y.clamp(-1e6, 1e6));
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let (x0, y0) = (x0 as i64, y0 as i64);
            // Taps at floor − 2 ..= floor + 3.
            let wx: [f64; 6] = std::array::from_fn(|k| beta5(fx - (k as f64 - 2.0)));
            let wy: [f64; 6] = std::array::from_fn(|k| beta5(fy - (k as f64 - 2.0)));
            let mut acc = 0.0;
            for (ty, &wyt) in wy.iter().enumerate() {
                let line = &c[mirror(y0 + ty as i64 - 2, h) * w..][..w];
                let mut racc = 0.0;
                for (tx, &wxt) in wx.iter().enumerate() {
                    racc += wxt * line[mirror(x0 + tx as i64 - 2, w)];
                }
                acc += wyt * racc;
            }
            *px = acc;
        }
    });
    out
}

/// The discrete Gaussian kernel `T(n) = e^{−t}·I_n(t)`, `t = σ²`, for `n = −r..=r`,
/// normalised over the taps kept (beyond r = ⌈6σ⌉ + 4 the tail is below 1e-9).
pub(crate) fn discrete_gaussian(sigma_px: f64) -> Vec<f64> {
    let t = sigma_px * sigma_px;
    let r = (6.0 * sigma_px).ceil() as usize + 4;
    // I_n(t)·e^{−t} = Σ_k exp((2k+n)·ln(t/2) − ln k! − ln (k+n)! − t), summed in log space.
    let ln_half_t = (0.5 * t).ln();
    let mut ln_fact = vec![0.0f64; 400 + 2 * r];
    for i in 1..ln_fact.len() {
        ln_fact[i] = ln_fact[i - 1] + (i as f64).ln();
    }
    let one_side: Vec<f64> = (0..=r)
        .map(|n| {
            let mut acc = 0.0;
            for k in 0..400 {
                let term = ((2 * k + n) as f64 * ln_half_t - ln_fact[k] - ln_fact[k + n] - t).exp();
                acc += term;
                if k as f64 > t && term < 1e-18 * acc {
                    break;
                }
            }
            acc
        })
        .collect();
    let mut k: Vec<f64> =
        (0..2 * r + 1).map(|i| one_side[(i as i64 - r as i64).unsigned_abs() as usize]).collect();
    let sum: f64 = k.iter().sum();
    for x in &mut k {
        *x /= sum;
    }
    k
}

/// Separable blur of `image` by the discrete Gaussian of σ `sigma_px`; the edge repeats.
pub fn blur(image: &Array2<f64>, sigma_px: f64) -> Array2<f64> {
    if sigma_px <= 0.0 {
        return image.clone();
    }
    let k = discrete_gaussian(sigma_px);
    let r = (k.len() / 2) as i64;
    let (h, w) = image.dim();
    let src = image.as_slice().expect("contiguous");
    let mut tmp = vec![0.0f64; h * w];
    tmp.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let line = &src[v * w..(v + 1) * w];
        for (u, px) in row.iter_mut().enumerate() {
            *px = k
                .iter()
                .enumerate()
                .map(|(i, &kv)| kv * line[(u as i64 + i as i64 - r).clamp(0, w as i64 - 1) as usize])
                .sum();
        }
    });
    let mut out = Array2::<f64>::zeros((h, w));
    out.as_slice_mut().expect("contiguous").par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        for (u, px) in row.iter_mut().enumerate() {
            *px = k
                .iter()
                .enumerate()
                .map(|(i, &kv)| kv * tmp[(v as i64 + i as i64 - r).clamp(0, h as i64 - 1) as usize * w + u])
                .sum();
        }
    });
    out
}

/// The occluding body's brightness at `(u, v)`: its level plus, when textured, a smooth random
/// pattern (Gaussian values on a 6 px lattice, bilinear) of rms about `texture`.
fn body_value(o: &Occluder, lattice: &[f64], cols: usize, u: usize, v: usize) -> f64 {
    if o.texture <= 0.0 {
        return o.level;
    }
    const CELL: f64 = 6.0;
    let (x, y) = (u as f64 / CELL, v as f64 / CELL);
    let (i, j) = (x.floor() as usize, y.floor() as usize);
    let (fx, fy) = (x - i as f64, y - j as f64);
    let at = |a: usize, b: usize| lattice[b * cols + a];
    let z = (1.0 - fx) * (1.0 - fy) * at(i, j)
        + fx * (1.0 - fy) * at(i + 1, j)
        + (1.0 - fx) * fy * at(i, j + 1)
        + fx * fy * at(i + 1, j + 1);
    // Bilinear mixing of unit normals lowers the rms (to 2/3 on average): scale it back.
    (o.level + o.texture * 1.5 * z).max(0.0)
}

/// Applies the motion, occluder, photometry, blur and extra noise of `a` to an image `ideal`
/// (intensity, fraction of full scale, raw frame), the motion by [`resample`]. Simulated
/// frames take the motion exactly instead (the background evaluated at the moved positions,
/// `FrameGeometry::background_shift`) and the rest from `apply_after_motion`. `seed`
/// gives the noise (one per frame); `body_seed` the body's texture (one per camera).
pub fn apply_intensity(
    ideal: &Array2<f64>,
    a: &Applied,
    geometry: &FrameGeometry,
    seed: u64,
    body_seed: u64,
) -> Array2<f64> {
    let moved = if a.moves() {
        resample(ideal, |u, v| geometry.source_raw(a, [u as f64, v as f64]))
    } else {
        ideal.clone()
    };
    apply_after_motion(moved, a, seed, body_seed)
}

/// The occluder, photometry, blur and extra noise of `a` (steps 2–5 of the module's list) on a
/// frame that already holds the camera motion.
pub(crate) fn apply_after_motion(moved: Array2<f64>, a: &Applied, seed: u64, body_seed: u64) -> Array2<f64> {
    let (h, w) = moved.dim();
    let mut img = moved;
    if let Some(o) = &a.occluder {
        const CELL: usize = 6;
        let cols = w / CELL + 2;
        let mut r = Rng::new(body_seed ^ 0xB0D7_0CC1_0DE5);
        let lattice: Vec<f64> = (0..cols * (h / CELL + 2)).map(|_| r.normal()).collect();
        for ((v, u), px) in img.indexed_iter_mut() {
            if o.covers(u, v, w, h) {
                *px = body_value(o, &lattice, cols, u, v);
            }
        }
    }
    if a.gain != 1.0 || a.offset != 0.0 || a.illumination.is_some() {
        for ((v, u), px) in img.indexed_iter_mut() {
            let l = a.illumination.map_or(1.0, |l| l.factor(u as f64, v as f64, w, h));
            *px = a.gain * l * *px + a.offset;
        }
    }
    if a.blur_sigma_px > 0.0 {
        img = blur(&img, a.blur_sigma_px);
    }
    if a.noise_sigma > 0.0 {
        let mut r = Rng::new(seed ^ 0x0F1E_7D00_5E11);
        img.mapv_inplace(|x| x + a.noise_sigma * r.normal());
    }
    img
}

/// Requantises stored counts to `a.bit_depth` levels and passes them through a JPEG of
/// `a.jpeg_quality` (8-bit, decoded back to the dataset's full scale `full`).
pub(crate) fn requantise(counts: Array2<f32>, a: &Applied, full: f64) -> Array2<f32> {
    let (h, w) = counts.dim();
    let mut counts = counts;
    let to8 = |x: f32| ((x as f64 / full) * 255.0).round().clamp(0.0, 255.0);
    if a.bit_depth == Some(8) && full > 255.0 {
        counts.mapv_inplace(|x| (to8(x) / 255.0 * full) as f32);
    }
    if let Some(q) = a.jpeg_quality {
        let bytes: Vec<u8> = counts.iter().map(|&x| to8(x) as u8).collect();
        let mut buf = Vec::new();
        let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, q);
        enc.encode(&bytes, w as u32, h as u32, image::ExtendedColorType::L8)
            .expect("an in-memory 8-bit grey JPEG of a whole image encodes");
        let back = image::load_from_memory_with_format(&buf, image::ImageFormat::Jpeg)
            .expect("the JPEG just encoded decodes")
            .into_luma8();
        for (px, &b) in counts.iter_mut().zip(back.as_raw()) {
            *px = (b as f64 / 255.0 * full).round() as f32;
        }
    }
    counts
}

/// The stored field frame from a frame `moved` that already holds the camera motion:
/// [`apply_after_motion`], the sensor's noise and quantisation of `pattern` ([`to_counts`]
/// with the frame's `seed`), then [`requantise`].
pub(crate) fn render_frame(
    moved: Array2<f64>,
    a: &Applied,
    pattern: &DotPattern,
    seed: u64,
    body_seed: u64,
) -> Array2<f32> {
    let img = apply_after_motion(moved, a, seed, body_seed);
    requantise(to_counts(&img, pattern, seed), a, pattern.full_scale())
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 96;
    const H: usize = 72;

    /// A smooth pattern with content in both directions and a bump, analytic everywhere.
    fn pattern(u: f64, v: f64) -> f64 {
        0.4 + 0.1 * (2.0 * std::f64::consts::PI * (u / 13.0 + v / 29.0)).sin()
            + 0.07 * (2.0 * std::f64::consts::PI * (v / 11.0 - u / 37.0)).cos()
            + 0.2 * (-((u - 40.0).powi(2) + (v - 30.0).powi(2)) / 18.0).exp()
    }

    fn sampled(f: impl Fn(f64, f64) -> f64) -> Array2<f64> {
        Array2::from_shape_fn((H, W), |(v, u)| f(u as f64, v as f64))
    }

    fn centre() -> [f64; 2] {
        [(W - 1) as f64 / 2.0, (H - 1) as f64 / 2.0]
    }

    fn moved(m: [f64; 2], roll: f64) -> Applied {
        CameraConditions { motion_px: Some(m), roll_deg: Some(roll), ..Default::default() }.applied()
    }

    /// Max error of the moved frame against the analytic pattern at its source, over pixels
    /// more than `border` from the edge.
    fn warp_error(a: &Applied, geometry: &FrameGeometry, border: usize) -> f64 {
        let ideal = sampled(pattern);
        let out = apply_intensity(&ideal, a, geometry, 1, 1);
        let mut worst = 0.0f64;
        for v in border..H - border {
            for u in border..W - border {
                let q = geometry.source_raw(a, [u as f64, v as f64]);
                worst = worst.max((out[[v, u]] - pattern(q[0], q[1])).abs());
            }
        }
        worst
    }

    #[test]
    fn shift_and_roll_move_a_smooth_pattern_exactly() {
        let g = FrameGeometry { centre_px: centre(), misalignment: Misalignment::default() };
        for (m, roll) in [([0.37, -0.81], 0.0), ([0.0, 0.0], 0.2), ([0.37, -0.81], 0.2), ([-1.5, 1.2], -0.25)]
        {
            let e = warp_error(&moved(m, roll), &g, 8);
            // Pattern amplitude ~0.5, periods ≥ 11 px: the quintic spline is exact to 1e-4.
            assert!(e < 1e-4, "{m:?} {roll}: {e}");
        }
        // Zero motion leaves the frame bit-identical; integer shifts move pixels exactly.
        let ideal = sampled(pattern);
        assert_eq!(apply_intensity(&ideal, &moved([0.0, 0.0], 0.0), &g, 1, 1), ideal);
        let out = resample(&ideal, |u, v| [u as f64 - 2.0, v as f64 + 1.0]);
        assert!((out[[30, 40]] - ideal[[31, 38]]).abs() < 1e-12);
        // A linear ramp moves exactly (degree-5 reproduction), up to the mirrored border.
        let ramp = sampled(|u, v| 0.01 * u - 0.02 * v);
        let out = resample(&ramp, |u, v| [u as f64 - 0.37, v as f64 + 0.81]);
        assert!((out[[30, 40]] - (0.01 * 39.63 - 0.02 * 30.81)).abs() < 1e-12);
    }

    #[test]
    fn moved_frames_show_the_background_and_plume_at_the_moved_rays() {
        // Truth by a separate route: pixel p of the moved frame shows the background at
        // s − w_ray(s), s = R(−roll)(p − c − m) + c, the plume traced at s (aligned images).
        use super::super::background::DotBackground;
        use super::super::raytrace::{w_ray, CameraView};
        use super::super::render::{render_camera, seed};
        let mut scene = small_scene();
        let (m, roll) = ([0.37, -0.81], 0.2);
        scene.field.cameras.insert(
            "cam0".into(),
            CameraConditions { motion_px: Some(m), roll_deg: Some(roll), ..Default::default() },
        );
        scene.field.present = true;
        let frame = &render_camera(&scene, 0).frames[0];
        let (w, h) = (scene.width_px, scene.height_px);
        let bg = DotBackground::new(w, h, 8.0, &scene.pattern, seed(scene.seed, 0, 0));
        let (n0, g) = scene.optics();
        let view = CameraView::new(&scene.rig.cameras[0], w, h, n0, g);
        let c = view.centre_px;
        let (sn, cs) = roll.to_radians().sin_cos();
        let full = scene.pattern.full_scale();
        let mut plume_px = 0;
        for v in 0..h {
            for u in 0..w {
                let (du, dv) = (u as f64 - c[0] - m[0], v as f64 - c[1] - m[1]);
                let s = [cs * du + sn * dv + c[0], -sn * du + cs * dv + c[1]];
                let wr = w_ray(&view, &scene.phantoms, s[0], s[1]);
                plume_px += (wr[0].hypot(wr[1]) > 0.01) as usize;
                let want = (bg.pixel_value(s[0] - wr[0], s[1] - wr[1]) * full).round().clamp(0.0, full);
                assert!(
                    (frame[[v, u]] as f64 - want).abs() <= 1.0,
                    "({u}, {v}): {} vs {want}",
                    frame[[v, u]]
                );
            }
        }
        assert!(plume_px > 500, "the plume is in the view: {plume_px} px");
    }

    #[test]
    fn motion_follows_the_field_json_convention_sign_for_sign() {
        // A bump at q in the reference is found at R(roll)(q − c) + c + motion_px in the frame.
        let c = centre();
        let q = [70.0, 20.0];
        let bump = |u: f64, v: f64| (-((u - q[0]).powi(2) + (v - q[1]).powi(2)) / 8.0).exp();
        let ideal = sampled(bump);
        for (m, roll) in [([0.6, -0.4], 0.0), ([0.0, 0.0], 3.0), ([1.1, 0.5], -2.0)] {
            let a = moved(m, roll);
            let out = apply_intensity(
                &ideal,
                &a,
                &FrameGeometry { centre_px: c, misalignment: Misalignment::default() },
                1,
                1,
            );
            let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
            for ((v, u), &x) in out.indexed_iter() {
                s += x;
                su += x * u as f64;
                sv += x * v as f64;
            }
            let r = roll.to_radians();
            let (du, dv) = (q[0] - c[0], q[1] - c[1]);
            let want = [r.cos() * du - r.sin() * dv + c[0] + m[0], r.sin() * du + r.cos() * dv + c[1] + m[1]];
            let got = [su / s, sv / s];
            assert!(
                (got[0] - want[0]).abs() < 1e-4 && (got[1] - want[1]).abs() < 1e-4,
                "{got:?} vs {want:?}"
            );
            // Positive roll moves content right of the centre toward +v.
            if roll > 0.0 {
                assert!(got[1] > q[1]);
            }
            assert_eq!(
                a.moved(a.source_of(want, c), c).map(|x| (x * 1e9).round()),
                want.map(|x| (x * 1e9).round())
            );
        }
    }

    #[test]
    fn motion_is_applied_in_the_aligned_frame_of_misaligned_images() {
        // Raw images, raw → aligned map A: a bump at aligned q must reach aligned M(q).
        let mis = Misalignment { rotation_deg: 0.6, scale: 1.004, shift_px: [2.0, -1.5] };
        let c = centre();
        let q_al = [60.0, 25.0];
        let q_raw = mis.aligned_to_raw(q_al, c);
        let bump = |u: f64, v: f64| (-((u - q_raw[0]).powi(2) + (v - q_raw[1]).powi(2)) / 8.0).exp();
        let a = moved([0.9, -0.7], 0.25);
        let out =
            apply_intensity(&sampled(bump), &a, &FrameGeometry { centre_px: c, misalignment: mis }, 1, 1);
        let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
        for ((v, u), &x) in out.indexed_iter() {
            s += x;
            su += x * u as f64;
            sv += x * v as f64;
        }
        let got_al = mis.raw_to_aligned([su / s, sv / s], c);
        let want = a.moved(q_al, c);
        assert!(
            (got_al[0] - want[0]).abs() < 1e-4 && (got_al[1] - want[1]).abs() < 1e-4,
            "{got_al:?} vs {want:?}"
        );
    }

    #[test]
    fn photometry_is_exact_on_the_background() {
        let flat = Array2::from_elem((H, W), 0.25);
        let g = FrameGeometry { centre_px: centre(), misalignment: Misalignment::default() };
        let illum = Illumination { from: 0.85, to: 1.15, angle_deg: 0.0 };
        let a = CameraConditions {
            gain: Some(1.2),
            offset: Some(0.01),
            illumination: Some(illum),
            motion_px: Some([0.4, -0.3]),
            roll_deg: Some(0.1),
            ..Default::default()
        }
        .applied();
        let out = apply_intensity(&flat, &a, &g, 1, 1);
        for ((v, u), &x) in out.indexed_iter() {
            let l = 0.85 + 0.3 * u as f64 / (W - 1) as f64;
            assert!((x - (1.2 * l * 0.25 + 0.01)).abs() < 1e-12, "({u}, {v}): {x}");
        }
        // The ramp along +v at 90°, and along the diagonal from corner to corner.
        let v_ramp = Illumination { from: 0.9, to: 1.1, angle_deg: 90.0 };
        assert!((v_ramp.factor(5.0, 0.0, W, H) - 0.9).abs() < 1e-12);
        assert!((v_ramp.factor(5.0, (H - 1) as f64, W, H) - 1.1).abs() < 1e-12);
        let diag = Illumination { from: 1.0, to: 2.0, angle_deg: 180.0 };
        assert!((diag.factor((W - 1) as f64, 3.0, W, H) - 1.0).abs() < 1e-12);
        assert!((diag.factor(0.0, 3.0, W, H) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn occluder_covers_the_stated_rows_and_columns() {
        let flat = Array2::from_elem((H, W), 0.25);
        let g = FrameGeometry { centre_px: centre(), misalignment: Misalignment::default() };
        let a = CameraConditions { occluded: Some([0.75, 0.25]), gain: Some(2.0), ..Default::default() }
            .applied();
        let out = apply_intensity(&flat, &a, &g, 1, 1);
        for ((v, u), &x) in out.indexed_iter() {
            // rows ≥ 0.75·72 = 54, columns < 0.25·96 = 24; the body is exposed like the rest.
            let want = if v >= 54 && u < 24 { 2.0 * OCCLUDER_LEVEL } else { 0.5 };
            assert!((x - want).abs() < 1e-12, "({u}, {v}): {x}");
        }
        // A general rectangle, textured: only its pixels change, and they vary.
        let a = CameraConditions {
            occluder_rect: Some([0.5, 0.0, 1.0, 0.5]),
            occluder_level: Some(0.2),
            occluder_texture: Some(0.05),
            ..Default::default()
        }
        .applied();
        let out = apply_intensity(&flat, &a, &g, 1, 7);
        let inside: Vec<f64> =
            out.indexed_iter().filter(|((v, u), _)| *u >= 48 && *v < 36).map(|(_, &x)| x).collect();
        assert_eq!(inside.len(), 48 * 36);
        assert!(out.indexed_iter().filter(|((v, u), _)| !(*u >= 48 && *v < 36)).all(|(_, &x)| x == 0.25));
        let mean = inside.iter().sum::<f64>() / inside.len() as f64;
        let rms = (inside.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / inside.len() as f64).sqrt();
        assert!((mean - 0.2).abs() < 0.02 && rms > 0.02 && rms < 0.08, "mean {mean}, rms {rms}");
    }

    #[test]
    fn noise_has_the_stated_sigma_and_its_seed() {
        let flat = Array2::from_elem((240, 320), 0.3);
        let g = FrameGeometry { centre_px: [159.5, 119.5], misalignment: Misalignment::default() };
        let a = CameraConditions { noise_sigma: Some(0.01), ..Default::default() }.applied();
        let out = apply_intensity(&flat, &a, &g, 42, 1);
        let n = out.len() as f64;
        let mean = out.iter().sum::<f64>() / n;
        let sd = (out.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 0.3).abs() < 1e-4 && (sd / 0.01 - 1.0).abs() < 0.02, "mean {mean}, sd {sd}");
        assert_eq!(apply_intensity(&flat, &a, &g, 42, 1), out);
        assert_ne!(apply_intensity(&flat, &a, &g, 43, 1), out);
    }

    #[test]
    fn blur_is_a_gaussian_of_the_stated_sigma() {
        for sigma in [0.3, 0.7, 2.0] {
            let k = discrete_gaussian(sigma);
            let r = (k.len() / 2) as f64;
            let var: f64 = k.iter().enumerate().map(|(i, x)| x * (i as f64 - r).powi(2)).sum();
            assert!((var / (sigma * sigma) - 1.0).abs() < 1e-6, "σ {sigma}: variance {var}");
            // A cosine along u is attenuated by exp(σ²(cos ω − 1)), the kernel's transform.
            let omega = 2.0 * std::f64::consts::PI / 7.0;
            let img = sampled(|u, _| (omega * u).cos());
            let out = blur(&img, sigma);
            let gain = (sigma * sigma * (omega.cos() - 1.0)).exp();
            for u in 20..70 {
                assert!((out[[30, u]] - gain * (omega * u as f64).cos()).abs() < 1e-7, "σ {sigma}, u {u}");
            }
        }
    }

    #[test]
    fn eight_bits_and_jpeg_requantise_the_frame() {
        let img =
            Array2::from_shape_fn((48, 64), |(v, u)| (1000.0 + 300.0 * u as f64 + 100.0 * v as f64) as f32);
        let a = CameraConditions { bit_depth: Some(8), ..Default::default() }.applied();
        let out = requantise(img.clone(), &a, 65535.0);
        for (&o, &i) in out.iter().zip(&img) {
            let level = (o as f64 / 65535.0 * 255.0).round();
            assert!((o as f64 - level * 65535.0 / 255.0).abs() < 1e-2 && (o - i).abs() <= 129.0);
        }
        let a = CameraConditions { jpeg_quality: Some(75), ..Default::default() }.applied();
        let out = requantise(img.clone(), &a, 65535.0);
        let err = out.iter().zip(&img).map(|(&o, &i)| (o - i).abs()).fold(0.0f32, f32::max);
        assert!(err > 0.0 && err < 0.03 * 65535.0, "{err}");
    }

    /// A small lab-pipe scene (aligned images, no sensor noise) for whole-camera renders.
    fn small_scene() -> super::super::Scene {
        let mut scene = crate::simulate::builtin_scene("lab-pipe").unwrap().without_misalignment();
        scene.width_px = 128;
        scene.height_px = 96;
        scene.pattern.noise_rms_counts = 0.0;
        scene
    }

    #[test]
    fn neutral_conditions_leave_rendered_frames_bit_identical() {
        use super::super::render::render_camera;
        let mut scene = crate::simulate::builtin_scene("lab-pipe").unwrap();
        scene.width_px = 128;
        scene.height_px = 96;
        let plain = render_camera(&scene, 2);
        scene.field = Field {
            all: CameraConditions {
                gain: Some(1.0),
                motion_px: Some([0.0, 0.0]),
                bit_depth: Some(16),
                ..Default::default()
            },
            present: true,
            ..Default::default()
        };
        let neutral = render_camera(&scene, 2);
        assert_eq!(plain.frames, neutral.frames);
        assert_eq!(plain.reference, neutral.reference);
    }

    #[test]
    fn a_whole_pixel_motion_moves_the_rendered_frame_plume_and_all() {
        // Content at q in the reference is found at q + (2, −1): the plume's displacement too.
        use super::super::render::render_camera;
        let mut scene = small_scene();
        let plain = render_camera(&scene, 1);
        scene
            .field
            .cameras
            .insert("cam1".into(), CameraConditions { motion_px: Some([2.0, -1.0]), ..Default::default() });
        scene.field.present = true;
        let moved = render_camera(&scene, 1);
        assert_eq!(plain.reference, moved.reference, "references stay ideal");
        let (a, b) = (&plain.frames[0], &moved.frames[0]);
        for v in 10..80 {
            for u in 10..110 {
                assert!((b[[v - 1, u + 2]] - a[[v, u]]).abs() <= 1.0, "({u}, {v})");
            }
        }
        assert!(a != b);
    }

    #[test]
    fn cameras_override_all_key_by_key_and_knocks_add() {
        let text = r#"
            all = { gain = 0.9, roll_deg = 0.1 }
            cam1 = { gain = 1.2, motion_px = [0.5, -0.25] }
            cam2 = { knocked = true, motion_px = [1.0, 0.0], swap_with = "cam0" }
            cam0 = { swap_with = "cam2" }
        "#;
        let f = Field::from_toml(toml::Value::Table(text.parse().unwrap()), std::path::Path::new("s.toml"))
            .unwrap();
        let names: Vec<String> = ["cam0", "cam1", "cam2"].map(String::from).to_vec();
        f.validate(&names).unwrap();
        let a1 = f.applied("cam1");
        assert_eq!((a1.gain, a1.roll_deg, a1.motion_px), (1.2, 0.1, [0.5, -0.25]));
        let a2 = f.applied("cam2");
        assert_eq!(a2.motion_px, [1.0 + KNOCK_MOTION_PX[0], KNOCK_MOTION_PX[1]]);
        assert_eq!(a2.roll_deg, 0.1 + KNOCK_ROLL_DEG);
        assert_eq!(f.swaps(&names), vec![(0, 2)]);
        let t = f.truth_json(&names);
        assert_eq!(t["applied"]["cam0"]["swapped_with"], "cam2");
        assert_eq!(t["applied"]["cam2"]["knocked"], true);
        assert_eq!(t["applied"]["cam1"]["motion_px"], json!([0.5, -0.25]));
        // Round trip through TOML.
        let back = Field::from_toml(f.to_toml(), std::path::Path::new("s.toml")).unwrap();
        assert_eq!(back, f);
        // Errors name the key.
        for (bad, key) in [
            ("cam9 = { gain = 1.0 }", "field.cam9"),
            ("cam1 = { gain = -1.0 }", "field.cam1.gain"),
            ("cam1 = { swap_with = \"cam1\" }", "field.cam1.swap_with"),
            ("all = { occluded = [0.5, 1.5] }", "field.all.occluded"),
            ("cam0 = { swap_with = \"cam1\" }\ncam2 = { swap_with = \"cam1\" }", "swap_with"),
        ] {
            let f =
                Field::from_toml(toml::Value::Table(bad.parse().unwrap()), std::path::Path::new("s.toml"))
                    .unwrap();
            let e = f.validate(&names).unwrap_err().to_string();
            assert!(e.contains(key), "{bad}: {e}");
        }
        let e = Field::from_toml(
            toml::Value::Table("cam1 = { gian = 1.0 }".parse().unwrap()),
            std::path::Path::new("s.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("s.toml") && e.contains("field.cam1") && e.contains("gian"), "{e}");
    }

    #[test]
    fn the_ready_made_field_scenes_read_and_apply_what_they_say() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenes");
        for name in ["shift-roll", "exposure", "occluder", "all", "knocked", "swapped"] {
            let path = dir.join(format!("field-{name}.toml"));
            let (scene, warnings) = super::super::Scene::load(&path).unwrap();
            assert!(warnings.is_empty(), "{name}: {warnings:?}");
            assert!(scene.field.present && scene.rig.cameras.len() == 6, "{name}");
            let names: Vec<String> = scene.rig.cameras.iter().map(|c| c.name.clone()).collect();
            let t = scene.field.truth_json(&names);
            match name {
                "knocked" => assert_eq!(t["applied"]["cam2"]["knocked"], true),
                "swapped" => assert_eq!(scene.field.swaps(&names), vec![(1, 4)]),
                _ => assert!(names.iter().any(|n| !scene.field.applied(n).leaves_pixels()), "{name}"),
            }
        }
    }

    #[test]
    fn random_draws_stay_within_their_bounds_and_repeat() {
        let names: Vec<String> = (0..6).map(|k| format!("cam{k}")).collect();
        let b = RandomBounds {
            shift_px: Some(1.5),
            roll_deg: Some(0.25),
            gain_range: Some([0.7, 1.3]),
            illumination_ramp: Some(0.15),
            blur_px: Some(0.7),
            noise: Some(0.01),
            occluder_frac: Some(0.25),
        };
        let f = b.draw(&names, 5);
        assert_eq!(f, b.draw(&names, 5));
        assert_ne!(f, b.draw(&names, 6));
        f.validate(&names).unwrap();
        for n in &names {
            let a = f.applied(n);
            assert!(a.motion_px[0].hypot(a.motion_px[1]) <= 1.5 + 1e-6);
            assert!(a.roll_deg.abs() <= 0.25 && (0.7..=1.3).contains(&a.gain));
            let l = a.illumination.unwrap();
            assert!((l.from + l.to - 2.0).abs() < 1e-9 && (l.to - 1.0) <= 0.15 + 1e-6);
            assert!((0.0..=0.7).contains(&a.blur_sigma_px) && a.noise_sigma == 0.01);
            let [row, col] = a.occluded.unwrap();
            assert!((1.0 - row) * col <= 0.25 + 1e-5 && row <= 1.0 && col <= 1.0);
        }
        // A flag's draws do not depend on which other flags are set.
        let only = RandomBounds { gain_range: Some([0.7, 1.3]), ..Default::default() }.draw(&names, 5);
        assert_eq!(only.applied("cam3").gain, f.applied("cam3").gain);
    }
}
