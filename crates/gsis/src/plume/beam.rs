//! A laser beam through the reconstructed volume: path length inside the plume, entry and
//! exit, column density `∫Δρ dl` and the equivalent path length (docs/dataset.md section 6; the
//! absorption path length of the paper's Sect. 3.3).

use ndarray::ArrayView3;
use serde::{Deserialize, Serialize};

use super::slice::SliceFigures;
use crate::geometry::{Beam, Grid};

/// Samples per voxel along the beam (before the threshold crossings are refined).
const SAMPLES_PER_VOXEL: f64 = 20.0;

/// Bisection steps for a crossing that linear interpolation cannot place (hole boundaries).
const BISECTIONS: usize = 40;

/// One beam's figures; the field names are the summary.json keys of docs/dataset.md section 6.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeamFigures {
    /// The beam's name from rig.toml.
    pub name: String,
    /// Total length of the beam inside the plume, mm (0 when it misses).
    pub path_length_mm: f64,
    /// First entry into the plume, world mm (`null` when it misses).
    pub entry_mm: Option<[f64; 3]>,
    /// Last exit from the plume, world mm (`null` when it misses).
    pub exit_mm: Option<[f64; 3]>,
    /// `∫Δρ dl` over the part of the beam inside the volume, kg/m².
    pub column_density_kg_m2: f64,
    /// Column over the signed Δρ of largest magnitude met along the beam, mm (`null` when the
    /// beam meets no Δρ ≠ 0).
    pub equivalent_path_length_mm: Option<f64>,
    /// Column over the path length, kg/m³ (`null` when the path length is 0).
    pub mean_delta_density_kg_m3: Option<f64>,
    /// Extra key: the signed Δρ of largest magnitude met along the beam, kg/m³.
    pub peak_delta_density_kg_m3: Option<f64>,
    /// Extra key: length of the beam inside the volume (disc × Z range), mm.
    pub volume_length_mm: f64,
    /// 95 % interval of the path length, mm (docs/dataset.md section 8; left out without intervals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_length_ci95_mm: Option<[f64; 2]>,
    /// 95 % interval of the column density, kg/m² (left out without intervals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub column_density_ci95_kg_m2: Option<[f64; 2]>,
    /// Whether the figure may be used (section 8): false with any flag but `camera_excluded`.
    #[serde(default = "super::confidence::valid_default")]
    pub valid: bool,
    /// Why not (section 8's list; empty when nothing is wrong).
    #[serde(default)]
    pub flags: Vec<String>,
}

/// The volume, its slices' figures and the threshold: everything a point test needs.
pub(crate) struct Field<'a> {
    pub volume: ArrayView3<'a, f32>,
    pub grid: &'a Grid,
    pub slices: &'a [SliceFigures],
    /// Indices of the plume slices, increasing.
    pub plume: Vec<usize>,
    pub frac: f64,
}

impl Field<'_> {
    fn z_last(&self) -> f64 {
        self.grid.z_mm(self.grid.nz.saturating_sub(1))
    }

    /// Δρ at a world point: trilinear between voxel centres, 0 outside the disc and the Z
    /// range (voxels beyond the array's edge count as 0).
    fn delta_density(&self, p: [f64; 3]) -> f64 {
        let g = self.grid;
        let r = 0.5 * g.diameter_mm;
        if p[0] * p[0] + p[1] * p[1] > r * r || p[2] < g.z0_mm || p[2] > self.z_last() {
            return 0.0;
        }
        let (nz, ny, nx) = self.volume.dim();
        let h = g.voxel_mm;
        let fx = p[0] / h + (nx as f64 - 1.0) / 2.0;
        let fy = p[1] / h + (ny as f64 - 1.0) / 2.0;
        let fz = if g.dz_mm > 0.0 { (p[2] - g.z0_mm) / g.dz_mm } else { 0.0 };
        let (x0, y0) = (fx.floor(), fy.floor());
        let (wx, wy) = (fx - x0, fy - y0);
        // In Z the point lies within the range: keep the lower index inside the array.
        let z0 = (fz.floor() as isize).clamp(0, nz as isize - 1);
        let z1 = (z0 + 1).min(nz as isize - 1);
        let wz = (fz - z0 as f64).clamp(0.0, 1.0);
        let at = |iz: isize, iy: f64, ix: f64| -> f64 {
            if iy < 0.0 || ix < 0.0 || iy >= ny as f64 || ix >= nx as f64 {
                return 0.0;
            }
            let v = self.volume[[iz as usize, iy as usize, ix as usize]];
            if v.is_finite() {
                v as f64
            } else {
                0.0
            }
        };
        let plane = |iz: isize| {
            let a = at(iz, y0, x0) * (1.0 - wx) + at(iz, y0, x0 + 1.0) * wx;
            let b = at(iz, y0 + 1.0, x0) * (1.0 - wx) + at(iz, y0 + 1.0, x0 + 1.0) * wx;
            a * (1.0 - wy) + b * wy
        };
        let lo = plane(z0);
        if wz == 0.0 || z1 == z0 {
            lo
        } else {
            lo * (1.0 - wz) + plane(z1) * wz
        }
    }

    /// The slice peak at `z`, linear between neighbouring plume slices and held at the first
    /// (last) plume slice's peak below (above) them; 0 without plume slices.
    fn peak_at(&self, z: f64) -> f64 {
        let peak = |i: usize| self.slices[self.plume[i]].peak_delta_density_kg_m3;
        let zi = |i: usize| self.grid.z_mm(self.plume[i]);
        let m = self.plume.len();
        if m == 0 {
            return 0.0;
        }
        if z <= zi(0) {
            return peak(0);
        }
        if z >= zi(m - 1) {
            return peak(m - 1);
        }
        let k = self.plume.partition_point(|&iz| self.grid.z_mm(iz) <= z);
        let (za, zb) = (zi(k - 1), zi(k));
        let w = (z - za) / (zb - za);
        peak(k - 1) * (1.0 - w) + peak(k) * w
    }

    /// Whether a point lies in a filled hole of the mask of its (nearest) slice, when that
    /// slice has a plume.
    fn in_hole(&self, p: [f64; 3]) -> bool {
        let g = self.grid;
        if p[2] < g.z0_mm || p[2] > self.z_last() {
            return false;
        }
        let iz = if g.dz_mm > 0.0 { ((p[2] - g.z0_mm) / g.dz_mm).round() as usize } else { 0 };
        let Some(s) = self.slices.get(iz.min(g.nz.saturating_sub(1))) else { return false };
        if !s.plume {
            return false;
        }
        let (ny, nx) = s.holes.dim();
        let ix = (p[0] / g.voxel_mm + (nx as f64 - 1.0) / 2.0).round();
        let iy = (p[1] / g.voxel_mm + (ny as f64 - 1.0) / 2.0).round();
        ix >= 0.0
            && iy >= 0.0
            && (ix as usize) < nx
            && (iy as usize) < ny
            && s.holes[[iy as usize, ix as usize]]
    }

    /// `(sign(p_Z)·Δρ − frac·|p_Z|, in hole, Δρ)` at a point.
    fn classify(&self, p: [f64; 3]) -> (f64, bool, f64) {
        let d = self.delta_density(p);
        let pz = self.peak_at(p[2]);
        let f = if pz == 0.0 { f64::NEG_INFINITY } else { pz.signum() * d - self.frac * pz.abs() };
        (f, self.in_hole(p), d)
    }

    fn inside(&self, p: [f64; 3]) -> bool {
        let (f, hole, _) = self.classify(p);
        f >= 0.0 || hole
    }
}

fn point(o: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]
}

/// The parameter interval `[t0, t1]` (t ≥ 0) of the ray `o + t·d` inside the cylinder of the
/// disc and the Z range, or `None`.
fn volume_interval(o: [f64; 3], d: [f64; 3], grid: &Grid) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    let r = 0.5 * grid.diameter_mm;
    let a = d[0] * d[0] + d[1] * d[1];
    let b = 2.0 * (o[0] * d[0] + o[1] * d[1]);
    let c = o[0] * o[0] + o[1] * o[1] - r * r;
    if a < 1e-24 {
        if c > 0.0 {
            return None;
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return None;
        }
        let q = disc.sqrt();
        t0 = t0.max((-b - q) / (2.0 * a));
        t1 = t1.min((-b + q) / (2.0 * a));
    }
    let (z0, z1) = (grid.z0_mm, grid.z_mm(grid.nz.saturating_sub(1)));
    if d[2].abs() < 1e-12 {
        if o[2] < z0 || o[2] > z1 {
            return None;
        }
    } else {
        let (ta, tb) = ((z0 - o[2]) / d[2], (z1 - o[2]) / d[2]);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    (t1 > t0 && t1.is_finite()).then_some((t0, t1))
}

/// Where the ray of `beam` (from its origin along its normalised direction) enters and
/// leaves the volume of `grid` (the disc × the Z range), world mm; `None` when it misses.
pub fn volume_chord(beam: &Beam, grid: &Grid) -> Option<([f64; 3], [f64; 3])> {
    let norm = beam.direction.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(norm > 0.0) || !norm.is_finite() || beam.origin_mm.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let d = beam.direction.map(|x| x / norm);
    let (t0, t1) = volume_interval(beam.origin_mm, d, grid)?;
    Some((point(beam.origin_mm, d, t0), point(beam.origin_mm, d, t1)))
}

/// Places the crossing between `ta` (inside = `ia`) and `tb` (the other state).
fn crossing(field: &Field, o: [f64; 3], d: [f64; 3], ta: f64, tb: f64, ia: bool) -> f64 {
    let (fa, ha, _) = field.classify(point(o, d, ta));
    let (fb, hb, _) = field.classify(point(o, d, tb));
    if !ha && !hb && fa.is_finite() && fb.is_finite() && (fa >= 0.0) != (fb >= 0.0) {
        // The threshold function is smooth on a sub-voxel step: its linear root.
        return ta + (tb - ta) * fa / (fa - fb);
    }
    let (mut lo, mut hi) = (ta, tb);
    for _ in 0..BISECTIONS {
        let mid = 0.5 * (lo + hi);
        if field.inside(point(o, d, mid)) == ia {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Figures of one beam through `field`.
pub(crate) fn beam_figures(field: &Field, beam: &Beam) -> BeamFigures {
    let mut out = BeamFigures {
        name: beam.name.clone(),
        path_length_mm: 0.0,
        entry_mm: None,
        exit_mm: None,
        column_density_kg_m2: 0.0,
        equivalent_path_length_mm: None,
        mean_delta_density_kg_m3: None,
        peak_delta_density_kg_m3: None,
        volume_length_mm: 0.0,
        path_length_ci95_mm: None,
        column_density_ci95_kg_m2: None,
        valid: true,
        flags: Vec::new(),
    };
    let norm = beam.direction.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(norm > 0.0) || !norm.is_finite() || beam.origin_mm.iter().any(|x| !x.is_finite()) {
        return out;
    }
    let d = beam.direction.map(|x| x / norm);
    let o = beam.origin_mm;
    let Some((t0, t1)) = volume_interval(o, d, field.grid) else { return out };
    out.volume_length_mm = t1 - t0;

    let step_target =
        field.grid.voxel_mm.min(if field.grid.dz_mm > 0.0 { field.grid.dz_mm } else { f64::INFINITY })
            / SAMPLES_PER_VOXEL;
    let steps = ((t1 - t0) / step_target).ceil().max(1.0) as usize;
    let step = (t1 - t0) / steps as f64;

    let mut column_mm = 0.0; // ∫Δρ dl in kg/m³·mm
    let (mut entry, mut exit): (Option<f64>, Option<f64>) = (None, None);
    let mut path = 0.0;
    let mut prev_t = t0;
    let (f, hole, mut prev_d) = field.classify(point(o, d, t0));
    let mut prev_in = f >= 0.0 || hole;
    let mut seg_start = prev_in.then_some(t0);
    let mut peak = prev_d;
    for k in 1..=steps {
        let t = t0 + k as f64 * step;
        let (f, hole, dd) = field.classify(point(o, d, t));
        let is_in = f >= 0.0 || hole;
        column_mm += 0.5 * (prev_d + dd) * step;
        if dd.abs() > peak.abs() {
            peak = dd;
        }
        if is_in != prev_in {
            let tc = crossing(field, o, d, prev_t, t, prev_in);
            if is_in {
                seg_start = Some(tc);
            } else if let Some(s) = seg_start.take() {
                path += tc - s;
                entry.get_or_insert(s);
                exit = Some(tc);
            }
        }
        prev_t = t;
        prev_d = dd;
        prev_in = is_in;
    }
    if let Some(s) = seg_start {
        path += t1 - s;
        entry.get_or_insert(s);
        exit = Some(t1);
    }
    out.column_density_kg_m2 = column_mm * 1e-3;
    out.path_length_mm = path;
    out.entry_mm = entry.map(|t| point(o, d, t));
    out.exit_mm = exit.map(|t| point(o, d, t));
    if peak != 0.0 {
        out.peak_delta_density_kg_m3 = Some(peak);
        out.equivalent_path_length_mm = Some(column_mm / peak);
    }
    if path > 0.0 {
        out.mean_delta_density_kg_m3 = Some(column_mm / path);
    }
    out
}
