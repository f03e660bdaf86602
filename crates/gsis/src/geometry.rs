//! The rig and its derived optics: camera pose, object pixel `s`, BOS lever `K`, the Poisson
//! constant `c`, and the reconstruction grid (docs/dataset.md sections 1, 2 and 4).
//!
//! Array conventions, stated once for the whole crate: images are `(H, W)` row-major, index
//! `[v, u]` (row `v` along `e_t`, column `u` along +Z); displacement fields are `(H, W, 2)` with
//! `[.., 0] = w_u`, `[.., 1] = w_v` in pixels; cross-sections are `(n, n)` index `[iy, ix]`;
//! volumes `(nz, n, n)` index `[iz, iy, ix]`; sinograms `(cameras, bins)`.

use serde::{Deserialize, Serialize};

pub mod pinhole;

/// Ray model of the rig (docs/dataset.md sections 1 and 9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RayModel {
    /// Every pixel sees a ray parallel to the camera's viewing direction (section 1).
    #[default]
    Parallel,
    /// Every pixel sees the ray from the camera's entrance pupil through it (section 9).
    Pinhole,
}

/// Ambient state (`[ambient]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ambient {
    /// Air temperature, °C (default 20).
    #[serde(default = "default_temperature_c")]
    pub temperature_c: f64,
    /// Absolute pressure, Pa (default 101325).
    #[serde(default = "default_pressure_pa")]
    pub pressure_pa: f64,
    /// Relative humidity as a fraction 0..1 (default 0.5).
    #[serde(default = "default_rh")]
    pub relative_humidity: f64,
}

fn default_temperature_c() -> f64 {
    20.0
}
fn default_pressure_pa() -> f64 {
    101_325.0
}
fn default_rh() -> f64 {
    0.5
}
fn default_wavelength_nm() -> f64 {
    550.0
}

impl Default for Ambient {
    fn default() -> Self {
        Ambient {
            temperature_c: default_temperature_c(),
            pressure_pa: default_pressure_pa(),
            relative_humidity: default_rh(),
        }
    }
}

/// The gas of the plume, used for the Gladstone–Dale constant when it is not given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Gas {
    /// Heated (or cooled) ambient air: G of air.
    Air,
    /// CO₂ mixed into ambient air: the effective G of section 2.
    #[default]
    Co2,
}

/// `[plume]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlumeSpec {
    /// Effective Gladstone–Dale constant, m³/kg; when absent it follows from `gas`.
    pub gladstone_dale_m3_per_kg: Option<f64>,
    /// The plume's gas (default `co2`).
    #[serde(default)]
    pub gas: Gas,
}

/// `[reconstruction]`: every key optional; see [`Rig::grid`] for the defaults.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ReconstructionSpec {
    /// Diameter of the reconstruction disc, mm.
    pub diameter_mm: Option<f64>,
    /// Voxel size `h`, mm.
    pub voxel_mm: Option<f64>,
    /// First and last reconstructed Z, mm.
    pub z_range_mm: Option<[f64; 2]>,
    /// Slice spacing `Δz`, mm (default `h`).
    pub dz_mm: Option<f64>,
}

/// Colour of the calibration markers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum MarkerColor {
    /// Green markers (the paper's pipe).
    #[default]
    Green,
    /// Markers darker than their surroundings.
    Dark,
    /// Markers brighter than their surroundings.
    Bright,
}

/// `[alignment]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AlignmentSpec {
    /// Number of marker blobs along the axis (default 5).
    #[serde(default = "default_markers")]
    pub markers: usize,
    /// Centre-to-centre spacing of the markers, mm (default 50).
    #[serde(default = "default_marker_spacing")]
    pub marker_spacing_mm: f64,
    /// Colour of the markers (default green).
    #[serde(default)]
    pub marker_color: MarkerColor,
}

fn default_markers() -> usize {
    5
}
fn default_marker_spacing() -> f64 {
    50.0
}

/// Where +Z runs in a camera's stored images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ZAxis {
    /// +Z to the right (canonical).
    #[default]
    Right,
    /// +Z downward.
    Down,
    /// +Z to the left.
    Left,
    /// +Z upward.
    Up,
}

/// One `[[camera]]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// The camera's folder name in the dataset.
    pub name: String,
    /// Angle θ of the camera around the axis, degrees.
    pub angle_deg: f64,
    /// Focal length `f`, mm.
    pub focal_length_mm: f64,
    /// Pixel pitch of the stored images, µm.
    pub pixel_pitch_um: f64,
    /// `Z_CM`: entrance pupil to axis, mm.
    pub distance_to_axis_mm: f64,
    /// `Z_MB`: axis to background, mm.
    pub axis_to_background_mm: f64,
    /// `(u_c, v_c)`, pixels of the (turned) stored image; default the image centre.
    pub principal_point_px: Option<[f64; 2]>,
    /// Override of the object pixel `s`, mm.
    pub object_pixel_mm: Option<f64>,
    /// Where +Z runs in the stored images (default right).
    #[serde(default)]
    pub z_axis_in_image: ZAxis,
    /// Capture node address (`host:port`).
    pub address: Option<String>,
    /// `pinhole` rigs (section 9): the entrance pupil C, mm, overriding the nominal pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_mm: Option<[f64; 3]>,
    /// `pinhole` rigs (section 9): a point of the optical axis, mm (`d ∝ look_at − C`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look_at_mm: Option<[f64; 3]>,
    /// `pinhole` rigs (section 9): rotation of the image axes about `d`, degrees,
    /// counter-clockwise seen from behind the camera (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roll_deg: Option<f64>,
}

impl Camera {
    /// Pixel size in the plane of the axis, `s = pitch·Z_CM·(Z_CM + Z_MB − f)/(f·(Z_CM + Z_MB))`, mm.
    pub fn object_pixel_mm(&self) -> f64 {
        if let Some(s) = self.object_pixel_mm {
            return s;
        }
        let f = self.focal_length_mm;
        let zcm = self.distance_to_axis_mm;
        let zcb = zcm + self.axis_to_background_mm;
        self.pixel_pitch_mm() * zcm * (zcb - f) / (f * zcb)
    }

    /// Pixel pitch in mm.
    pub fn pixel_pitch_mm(&self) -> f64 {
        self.pixel_pitch_um * 1e-3
    }

    /// BOS lever `K = f·Z_MB/(Z_CM + Z_MB − f)` of eq. (A8), mm on the sensor per radian.
    pub fn lever_mm(&self) -> f64 {
        let f = self.focal_length_mm;
        f * self.axis_to_background_mm / (self.distance_to_axis_mm + self.axis_to_background_mm - f)
    }

    /// Poisson constant `c = pitch·s·n0/(K·G)` in kg/m², such that `∇ρ* = −c·w_ray` in pixel
    /// derivatives (section 2; eq. (B11) of the paper).
    pub fn poisson_c_kg_m2(&self, n0: f64, gladstone_dale_m3_per_kg: f64) -> f64 {
        let pitch_m = self.pixel_pitch_mm() * 1e-3;
        let s_m = self.object_pixel_mm() * 1e-3;
        let k_m = self.lever_mm() * 1e-3;
        pitch_m * s_m * n0 / (k_m * gladstone_dale_m3_per_kg)
    }

    /// `(u_c, v_c)` for an image of `width × height` (after turning to canonical orientation).
    pub fn principal_point(&self, width: usize, height: usize) -> [f64; 2] {
        self.principal_point_px.unwrap_or([(width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0])
    }

    /// Viewing direction `d = −(cos θ, sin θ, 0)`.
    pub fn view_direction(&self) -> [f64; 3] {
        let a = self.angle_deg.to_radians();
        [-a.cos(), -a.sin(), 0.0]
    }

    /// Image-row axis `e_t = (−sin θ, cos θ, 0)`.
    pub fn row_axis(&self) -> [f64; 3] {
        let a = self.angle_deg.to_radians();
        [-a.sin(), a.cos(), 0.0]
    }

    /// Nominal position of the entrance pupil (section 1), mm.
    pub fn nominal_position_mm(&self) -> [f64; 3] {
        let a = self.angle_deg.to_radians();
        let r = self.distance_to_axis_mm;
        [r * a.cos(), r * a.sin(), 0.0]
    }
}

/// One `[[beam]]`: a laser beam of a remote emission sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Beam {
    /// Name reported in the summary.
    pub name: String,
    /// A point of the beam, mm.
    pub origin_mm: [f64; 3],
    /// Direction (normalised by the tool).
    pub direction: [f64; 3],
}

/// `[rig]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigSection {
    /// Ray model (default parallel).
    #[serde(default)]
    pub model: RayModel,
    /// Wavelength of the illumination, nm (default 550).
    #[serde(default = "default_wavelength_nm")]
    pub wavelength_nm: f64,
}

impl Default for RigSection {
    fn default() -> Self {
        RigSection { model: RayModel::Parallel, wavelength_nm: default_wavelength_nm() }
    }
}

/// A whole rig.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    /// `[rig]`.
    #[serde(default)]
    pub rig: RigSection,
    /// `[ambient]`.
    #[serde(default)]
    pub ambient: Ambient,
    /// `[plume]`.
    #[serde(default)]
    pub plume: PlumeSpec,
    /// `[reconstruction]`.
    #[serde(default)]
    pub reconstruction: ReconstructionSpec,
    /// `[alignment]`, absent when images are taken as aligned.
    #[serde(default)]
    pub alignment: Option<AlignmentSpec>,
    /// `[[camera]]` tables, in file order.
    #[serde(default, rename = "camera")]
    pub cameras: Vec<Camera>,
    /// `[[beam]]` tables.
    #[serde(default, rename = "beam")]
    pub beams: Vec<Beam>,
    /// `[processing]`: stage choices and parameters, free-form (read by `gsis run`).
    #[serde(default)]
    pub processing: Option<toml::Table>,
}

/// The reconstruction grid: `n × n` voxels of size `h` and `nz` slices from `z0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Voxel size `h`, mm.
    pub voxel_mm: f64,
    /// Voxels per side of a slice.
    pub n: usize,
    /// Diameter of the disc, mm (voxels outside hold 0).
    pub diameter_mm: f64,
    /// Z of slice 0, mm.
    pub z0_mm: f64,
    /// Slice spacing, mm.
    pub dz_mm: f64,
    /// Number of slices.
    pub nz: usize,
}

impl Grid {
    /// World X (or Y) of voxel index `i`: `(i − (n−1)/2)·h`.
    pub fn coord_mm(&self, i: usize) -> f64 {
        (i as f64 - (self.n as f64 - 1.0) / 2.0) * self.voxel_mm
    }
    /// Z of slice `iz`.
    pub fn z_mm(&self, iz: usize) -> f64 {
        self.z0_mm + iz as f64 * self.dz_mm
    }
    /// Whether voxel `[iy, ix]` lies inside the disc (centre within `diameter/2`).
    pub fn in_disc(&self, iy: usize, ix: usize) -> bool {
        let (x, y) = (self.coord_mm(ix), self.coord_mm(iy));
        let r = 0.5 * self.diameter_mm;
        x * x + y * y <= r * r
    }
}

impl Rig {
    /// The grid of section 2 with the defaults of section 4, for cameras whose (turned) images
    /// are `sizes[k] = (width, height)`.
    pub fn grid(&self, sizes: &[(usize, usize)]) -> Grid {
        let s0 = self.cameras.first().map(|c| c.object_pixel_mm()).unwrap_or(1.0);
        let voxel_mm = self.reconstruction.voxel_mm.unwrap_or(s0);
        let mut fov = f64::INFINITY;
        let mut z_lo = f64::NEG_INFINITY;
        let mut z_hi = f64::INFINITY;
        for (cam, &(w, h)) in self.cameras.iter().zip(sizes) {
            let s = cam.object_pixel_mm();
            let [uc, vc] = cam.principal_point(w, h);
            fov = fov.min(2.0 * s * (vc + 0.5).min(h as f64 - 0.5 - vc));
            z_lo = z_lo.max(-uc * s);
            z_hi = z_hi.min((w as f64 - 1.0 - uc) * s);
        }
        let diameter_mm =
            self.reconstruction.diameter_mm.unwrap_or(if fov.is_finite() { fov } else { 100.0 });
        let n = ((diameter_mm / voxel_mm).round() as usize).max(1);
        let [z0, z1] = self.reconstruction.z_range_mm.unwrap_or([
            if z_lo.is_finite() { z_lo } else { 0.0 },
            if z_hi.is_finite() { z_hi } else { 0.0 },
        ]);
        let dz_mm = self.reconstruction.dz_mm.unwrap_or(voxel_mm);
        let nz = (((z1 - z0) / dz_mm + 1e-9).floor() as usize) + 1;
        Grid { voxel_mm, n, diameter_mm, z0_mm: z0, dz_mm, nz }
    }

    /// Finds a camera by name.
    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }
}

/// The memory a run of a rig needs, estimated from its grid and image sizes before any work.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryEstimate {
    /// Voxels per side of a slice (as a real number: absurd rigs give more than `usize` holds).
    pub n: f64,
    /// Number of slices.
    pub nz: f64,
    /// Bytes, all stages together.
    pub bytes: f64,
}

/// `f32` copies of the volume a frame holds at once: the reconstruction's primal, its
/// previous iterate and three dual gradient components (PDHG), Δρ and ρ for the outputs, one
/// copy in flight to the writer.
const VOLUME_COPIES: f64 = 8.0;
/// `f32` planes of a camera's image size held at once: reference, frame and the next frame
/// read ahead, five polynomial-expansion coefficients of each image of the flow pair, the
/// displacement and `w_ray` (two components each), the Poisson right-hand side, solution and
/// work planes, the line integral.
const CAMERA_PLANES: f64 = 24.0;

impl Rig {
    /// The memory a run needs for cameras of canonical image sizes `sizes[k] = (width,
    /// height)`: the volumes of the grid ([`Rig::grid`] computed in real numbers, so an
    /// absurd key gives a huge figure instead of an overflow), its sinograms and the
    /// per-camera planes.
    pub fn memory_estimate(&self, sizes: &[(usize, usize)]) -> MemoryEstimate {
        let s0 = self.cameras.first().map(|c| c.object_pixel_mm()).unwrap_or(1.0);
        let voxel_mm = self.reconstruction.voxel_mm.unwrap_or(s0);
        let g = self.grid(sizes);
        let n = (g.diameter_mm / voxel_mm).round().max(1.0);
        let [z0, z1] =
            self.reconstruction.z_range_mm.unwrap_or([g.z0_mm, g.z0_mm + (g.nz as f64 - 1.0) * g.dz_mm]);
        let dz_mm = self.reconstruction.dz_mm.unwrap_or(voxel_mm);
        let nz = ((z1 - z0) / dz_mm + 1e-9).floor().max(0.0) + 1.0;
        let cams = self.cameras.len().max(1) as f64;
        let voxels = n * n * nz;
        // Sinograms: a bin per voxel diagonal per camera and slice, measured and projected.
        let sinograms = 2.0 * cams * (n * std::f64::consts::SQRT_2).ceil() * nz;
        let pixels: f64 = sizes.iter().map(|&(w, h)| w as f64 * h as f64).sum();
        let bytes = 4.0 * (VOLUME_COPIES * voxels + sinograms + CAMERA_PLANES * pixels);
        MemoryEstimate { n, nz, bytes: if bytes.is_nan() { f64::INFINITY } else { bytes } }
    }
}

/// Memory the machine can give a run, bytes, and where the figure comes from: `MemAvailable`
/// of `/proc/meminfo`, else a fixed 16 GiB.
pub(crate) fn available_memory_bytes() -> (u64, &'static str) {
    let from_proc = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        t.lines()
            .find_map(|l| l.strip_prefix("MemAvailable:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|kb| kb.saturating_mul(1024))
    });
    match from_proc {
        Some(b) => (b, "the memory available (MemAvailable of /proc/meminfo)"),
        None => (16 << 30, "the fixed bound used where /proc/meminfo is unreadable"),
    }
}
