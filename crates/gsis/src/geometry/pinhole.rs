//! The `pinhole` ray model of docs/dataset.md section 9: each pixel sees the ray from the
//! camera's entrance pupil `C` through it, instead of section 1's parallel rays.
//!
//! Pose: the nominal one of section 1 (`C = (Z_CM cos θ, Z_CM sin θ, 0)`, optical axis
//! `d = −(cos θ, sin θ, 0)`, image right `r = +Z`, image down `e = e_t`), or a full pose from
//! `position_mm`, `look_at_mm` and `roll_deg`. Pixel `(u, v)` sees the ray from `C` along
//! `D = Z_i·d + (u − u_c)·pitch·r + (v − v_c)·pitch·e`, `Z_i = f·Z_CB/(Z_CB − f)` the
//! lens-to-sensor distance of a thin lens focused on the background, which lies in the plane
//! perpendicular to `d` at `Z_CB = Z_CM + Z_MB` from `C`. A pixel covers `pitch·Z_CB/Z_i` of
//! the background and `pitch·depth/Z_i` of a plane at `depth` along `d`.

use super::Camera;

/// Below this `|d × Z|` the optical axis is taken as parallel to the world axis: such a
/// camera sees no cross-section and is refused (section 9).
const MIN_SIN_AXIS: f64 = 1e-6;

/// One camera's pinhole optics in world coordinates (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    /// Entrance pupil `C`, mm.
    pub pupil_mm: [f64; 3],
    /// Optical axis `d` (unit).
    pub d: [f64; 3],
    /// Image right `r` (unit, ⊥ d), the direction in which `u` grows.
    pub r: [f64; 3],
    /// Image down `e = d × r` (unit), the direction in which `v` grows (after the roll).
    pub e: [f64; 3],
    /// `(u_c, v_c)`: the pixel on the optical axis, px.
    pub principal_px: [f64; 2],
    /// Pixel pitch of the stored images, mm.
    pub pitch_mm: f64,
    /// `Z_i`, lens to sensor, mm.
    pub image_distance_mm: f64,
    /// `Z_CB = Z_CM + Z_MB`, pupil to background plane along `d`, mm.
    pub background_distance_mm: f64,
}

/// The straight (undeflected) ray of one pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelRay {
    /// Where it starts: the entrance pupil `C`, mm.
    pub origin_mm: [f64; 3],
    /// Unit direction.
    pub direction: [f64; 3],
    /// `L_B`: its length from `C` to the background plane, mm.
    pub background_length_mm: f64,
}

impl PixelRay {
    /// The point at distance `l_mm` along the ray.
    pub fn at(&self, l_mm: f64) -> [f64; 3] {
        add(self.origin_mm, scale(self.direction, l_mm))
    }

    /// The distance along the ray of its point nearest the world axis (the Z axis), measured
    /// in the XY plane; 0 for a ray parallel to the axis.
    pub fn nearest_axis_length_mm(&self) -> f64 {
        let [ox, oy, _] = self.origin_mm;
        let [dx, dy, _] = self.direction;
        let dd = dx * dx + dy * dy;
        if dd > 0.0 {
            -(ox * dx + oy * dy) / dd
        } else {
            0.0
        }
    }
}

/// `a + b`.
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// `a − b`.
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `k·a`.
pub fn scale(a: [f64; 3], k: f64) -> [f64; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}
/// `a·b`.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// `a × b`.
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
/// `|a|`.
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// A camera pose: entrance pupil `C` (mm) and the unit axes `d`, `r`, `e`.
pub type Pose = ([f64; 3], [f64; 3], [f64; 3], [f64; 3]);

/// Why a camera has no pose: the key at fault and the problem.
pub type PoseError = (&'static str, String);

/// A camera's pose `(C, d, r, e)` per section 9, or why it has none: the message names the
/// key at fault (without the camera, which the caller names).
pub fn pose(cam: &Camera) -> Result<Pose, PoseError> {
    let c = cam.position_mm.unwrap_or_else(|| cam.nominal_position_mm());
    // Without `look_at_mm` the camera looks at the world axis, horizontally from where it stands
    // (the nominal direction when it stands at its nominal place).
    let (d, key) = match cam.look_at_mm {
        Some(target) => (sub(target, c), "look_at_mm"),
        None if cam.position_mm.is_some() => ([-c[0], -c[1], 0.0], "position_mm"),
        None => (cam.view_direction(), "angle_deg"),
    };
    let len = norm(d);
    if !(len > 0.0 && len.is_finite()) {
        return Err((key, "the optical axis has no direction (look_at_mm equals the position?)".into()));
    }
    let d = scale(d, 1.0 / len);
    // r: +Z projected on the image plane; refused where +Z runs along d (section 9).
    let zp = sub([0.0, 0.0, 1.0], scale(d, d[2]));
    let zl = norm(zp);
    if !(zl > MIN_SIN_AXIS) {
        return Err((key, "the camera looks along the world axis (+Z ∥ d): it sees no cross-section".into()));
    }
    let r0 = scale(zp, 1.0 / zl);
    let e0 = cross(d, r0);
    // Roll φ, counter-clockwise seen from behind the camera (looking along +d): a
    // right-handed turn about −d, so r → r cos φ − e sin φ and e → e cos φ + r sin φ.
    let phi = cam.roll_deg.unwrap_or(0.0).to_radians();
    let (sn, cs) = phi.sin_cos();
    let r = add(scale(r0, cs), scale(e0, -sn));
    let e = add(scale(e0, cs), scale(r0, sn));
    Ok((c, d, r, e))
}

impl PinholeCamera {
    /// The optics of `cam` for (turned) images of `width × height`; an error names the key.
    pub fn new(cam: &Camera, width: usize, height: usize) -> Result<Self, PoseError> {
        let (pupil_mm, d, r, e) = pose(cam)?;
        let f = cam.focal_length_mm;
        let zcb = cam.distance_to_axis_mm + cam.axis_to_background_mm;
        if !(zcb > f) {
            return Err((
                "distance_to_axis_mm",
                format!("the background at {zcb} mm lies within the focal length"),
            ));
        }
        Ok(PinholeCamera {
            pupil_mm,
            d,
            r,
            e,
            principal_px: cam.principal_point(width, height),
            pitch_mm: cam.pixel_pitch_mm(),
            image_distance_mm: f * zcb / (zcb - f),
            background_distance_mm: zcb,
        })
    }

    /// The unnormalised ray vector `D = Z_i·d + (u − u_c)·pitch·r + (v − v_c)·pitch·e` of
    /// pixel `(u, v)` (sub-pixel positions allowed), mm on the sensor side.
    pub fn ray_vector(&self, u: f64, v: f64) -> [f64; 3] {
        let a = (u - self.principal_px[0]) * self.pitch_mm;
        let b = (v - self.principal_px[1]) * self.pitch_mm;
        add(add(scale(self.d, self.image_distance_mm), scale(self.r, a)), scale(self.e, b))
    }

    /// The straight ray of pixel `(u, v)`.
    pub fn ray(&self, u: f64, v: f64) -> PixelRay {
        let dv = self.ray_vector(u, v);
        let len = norm(dv);
        PixelRay {
            origin_mm: self.pupil_mm,
            direction: scale(dv, 1.0 / len),
            // The plane at depth Z_CB along d: depth grows by Z_i per |D| of length.
            background_length_mm: self.background_distance_mm * len / self.image_distance_mm,
        }
    }

    /// The background's pixel size `pitch·Z_CB/Z_i`, mm (section 9).
    pub fn background_pixel_mm(&self) -> f64 {
        self.pitch_mm * self.background_distance_mm / self.image_distance_mm
    }

    /// The pixel size in the plane perpendicular to `d` at `depth_mm` from the pupil,
    /// `pitch·depth/Z_i`, mm.
    pub fn pixel_at_depth_mm(&self, depth_mm: f64) -> f64 {
        self.pitch_mm * depth_mm / self.image_distance_mm
    }

    /// The pixel `(u, v)` that sees world point `p` (mm), None behind the pupil.
    pub fn pixel_of(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        let q = sub(p, self.pupil_mm);
        let depth = dot(q, self.d);
        if !(depth > 0.0) {
            return None;
        }
        let k = self.image_distance_mm / (depth * self.pitch_mm);
        Some([self.principal_px[0] + dot(q, self.r) * k, self.principal_px[1] + dot(q, self.e) * k])
    }

    /// `Z_CM` as section 9 defines it for a moved camera: the distance from `C` to the point of
    /// its optical axis nearest the world axis, mm (None for an axis parallel to the XY plane's
    /// normal, which [`pose`] refuses).
    pub fn axis_distance_mm(&self) -> Option<f64> {
        let [dx, dy, _] = self.d;
        let dd = dx * dx + dy * dy;
        (dd > 0.0).then(|| {
            let l = -(self.pupil_mm[0] * dx + self.pupil_mm[1] * dy) / dd;
            l.abs()
        })
    }
}

#[cfg(test)]
mod tests;
