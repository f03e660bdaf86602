//! The expected plume figures of docs/dataset.md section 6 computed from the exact (continuous)
//! phantom: per-slice peak, half-maximum diameter and centre, and each beam's path length,
//! entry, exit, column density, equivalent path length and mean Δρ; and the exact Δρ grid.

use ndarray::Array3;
use rayon::prelude::*;
use serde::Serialize;

use super::phantom::{field_value, Phantom};
use crate::geometry::{Beam, Grid};

/// Figures of one slice (section 6), from the exact field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SliceTruth {
    /// Z of the slice, mm.
    pub z_mm: f64,
    /// Signed Δρ of largest magnitude in the disc, kg/m³.
    pub peak_delta_density_kg_m3: f64,
    /// Area of the half-maximum mask (holes filled), mm².
    pub area_mm2: f64,
    /// `2·√(area/π)`, mm.
    pub diameter_mm: f64,
    /// Mean (X, Y) of the mask, mm.
    pub centre_mm: [f64; 2],
}

/// Figures of one beam (section 6), from the exact field.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BeamTruth {
    /// The beam's name.
    pub name: String,
    /// A point of the beam, mm.
    pub origin_mm: [f64; 3],
    /// Its (normalised) direction.
    pub direction: [f64; 3],
    /// Length inside the plume, mm.
    pub path_length_mm: f64,
    /// First entry into the plume, mm (None if it misses).
    pub entry_mm: Option<[f64; 3]>,
    /// Last exit, mm.
    pub exit_mm: Option<[f64; 3]>,
    /// `∫Δρ dl` over the part inside the volume, kg/m².
    pub column_density_kg_m2: f64,
    /// Signed Δρ of largest magnitude met along the beam, kg/m³.
    pub peak_delta_density_kg_m3: f64,
    /// Column over that peak, mm.
    pub equivalent_path_length_mm: f64,
    /// Column over the path length, kg/m³.
    pub mean_delta_density_kg_m3: f64,
}

/// The exact Δρ at the voxel centres of `grid`, 0 outside its disc, `(nz, n, n)` float32.
pub fn truth_volume(phantoms: &[Phantom], grid: &Grid) -> Array3<f32> {
    let n = grid.n;
    let mut out = Array3::<f32>::zeros((grid.nz, n, n));
    out.as_slice_mut().expect("contiguous").par_chunks_mut(n * n).enumerate().for_each(|(iz, sl)| {
        let z = grid.z_mm(iz);
        for iy in 0..n {
            for ix in 0..n {
                if grid.in_disc(iy, ix) {
                    sl[iy * n + ix] = field_value(phantoms, [grid.coord_mm(ix), grid.coord_mm(iy), z]) as f32;
                }
            }
        }
    });
    out
}

/// Sampling step of the slice figures: a quarter voxel, at most 600 samples across the disc.
pub fn slice_step_mm(grid: &Grid) -> f64 {
    (0.25 * grid.voxel_mm).max(grid.diameter_mm / 600.0)
}

/// Figures of the slice at `z_mm` from the field sampled every `step_mm` over the disc of
/// `diameter_mm`; None when the slice holds no plume by section 6's 5σ rule (or is empty).
pub fn slice_truth(phantoms: &[Phantom], diameter_mm: f64, z_mm: f64, step_mm: f64) -> Option<SliceTruth> {
    let m = (diameter_mm / step_mm).ceil() as usize + 1;
    let coord = |i: usize| (i as f64 - (m as f64 - 1.0) / 2.0) * step_mm;
    let r2 = 0.25 * diameter_mm * diameter_mm;
    let mut vals = vec![f64::NAN; m * m]; // NaN: outside the disc
    for iy in 0..m {
        for ix in 0..m {
            let (x, y) = (coord(ix), coord(iy));
            if x * x + y * y <= r2 {
                vals[iy * m + ix] = field_value(phantoms, [x, y, z_mm]);
            }
        }
    }
    let mut peak =
        vals.iter().filter(|v| !v.is_nan()).fold(0.0f64, |p, &v| if v.abs() > p.abs() { v } else { p });
    // The samples may straddle a narrow maximum: also look at each component's centre.
    for c in phantoms {
        if let Some(s) = c.support(z_mm) {
            let [x, y] = s.centre_mm;
            if x * x + y * y <= r2 {
                let v = field_value(phantoms, [x, y, z_mm]);
                if v.abs() > peak.abs() {
                    peak = v;
                }
            }
        }
    }
    let mut inside: Vec<f64> = vals.iter().copied().filter(|v| !v.is_nan()).collect();
    let med = median(&mut inside);
    let mut dev: Vec<f64> = inside.iter().map(|v| (v - med).abs()).collect();
    let sigma = 1.4826 * median(&mut dev);
    if !(peak.abs() > 0.0 && peak.abs() >= 5.0 * sigma) {
        return None;
    }
    let sign = peak.signum();
    let above = |x: f64, y: f64| {
        x * x + y * y <= r2 && sign * field_value(phantoms, [x, y, z_mm]) >= 0.5 * peak.abs()
    };
    let raw: Vec<bool> = vals.iter().map(|&v| !v.is_nan() && sign * v >= 0.5 * peak.abs()).collect();
    let mut mask = raw.clone();
    fill_holes(&mut mask, m);
    // Each sample stands for its cell; cells on the mask's border are split 4×4 so the area
    // does not carry the lattice's staircase (~0.01 mm on a 22 mm pipe otherwise).
    let (mut weight, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for iy in 0..m {
        for ix in 0..m {
            let idx = iy * m + ix;
            let border = (ix > 0 && mask[idx - 1] != mask[idx])
                || (ix + 1 < m && mask[idx + 1] != mask[idx])
                || (iy > 0 && mask[idx - m] != mask[idx])
                || (iy + 1 < m && mask[idx + m] != mask[idx]);
            let filled = mask[idx] && !raw[idx];
            let (x, y) = (coord(ix), coord(iy));
            if border && !filled {
                let (mut n, mut nx, mut ny) = (0.0, 0.0, 0.0);
                for a in 0..4 {
                    for b in 0..4 {
                        let (px, py) = (
                            x + ((a as f64 + 0.5) / 4.0 - 0.5) * step_mm,
                            y + ((b as f64 + 0.5) / 4.0 - 0.5) * step_mm,
                        );
                        if above(px, py) {
                            n += 1.0 / 16.0;
                            nx += px / 16.0;
                            ny += py / 16.0;
                        }
                    }
                }
                weight += n;
                sx += nx;
                sy += ny;
            } else if mask[idx] {
                weight += 1.0;
                sx += x;
                sy += y;
            }
        }
    }
    let count = weight;
    let area_mm2 = weight * step_mm * step_mm;
    Some(SliceTruth {
        z_mm,
        peak_delta_density_kg_m3: peak,
        area_mm2,
        diameter_mm: 2.0 * (area_mm2 / std::f64::consts::PI).sqrt(),
        centre_mm: if count > 0.0 { [sx / count, sy / count] } else { [0.0, 0.0] },
    })
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = v.len() / 2;
    v.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    v[k]
}

/// Fills the holes of a square mask: cells outside it that cannot reach the border through
/// other outside cells (4-connected).
fn fill_holes(mask: &mut [bool], m: usize) {
    let mut reach = vec![false; m * m];
    let mut stack: Vec<usize> = Vec::new();
    for i in 0..m {
        for idx in [i, (m - 1) * m + i, i * m, i * m + m - 1] {
            if !mask[idx] && !reach[idx] {
                reach[idx] = true;
                stack.push(idx);
            }
        }
    }
    while let Some(idx) = stack.pop() {
        let (iy, ix) = (idx / m, idx % m);
        let mut push = |j: usize| {
            if !mask[j] && !reach[j] {
                reach[j] = true;
                stack.push(j);
            }
        };
        if ix > 0 {
            push(idx - 1);
        }
        if ix + 1 < m {
            push(idx + 1);
        }
        if iy > 0 {
            push(idx - m);
        }
        if iy + 1 < m {
            push(idx + m);
        }
    }
    for (cell, r) in mask.iter_mut().zip(reach) {
        if !r {
            *cell = true;
        }
    }
}

/// Figures of `beam` through the field clipped to the volume of `grid` (disc × Z range),
/// the plume threshold at each point taken from the plume slices' peaks `slices`
/// interpolated linearly in Z (section 6), sampled every `step_mm` along the beam.
pub fn beam_truth(
    phantoms: &[Phantom],
    grid: &Grid,
    slices: &[SliceTruth],
    beam: &Beam,
    step_mm: f64,
) -> BeamTruth {
    let norm = beam.direction.iter().map(|x| x * x).sum::<f64>().sqrt();
    let d = beam.direction.map(|x| x / norm);
    let o = beam.origin_mm;
    let miss = BeamTruth {
        name: beam.name.clone(),
        origin_mm: o,
        direction: d,
        path_length_mm: 0.0,
        entry_mm: None,
        exit_mm: None,
        column_density_kg_m2: 0.0,
        peak_delta_density_kg_m3: 0.0,
        equivalent_path_length_mm: 0.0,
        mean_delta_density_kg_m3: 0.0,
    };
    // Clip to the cylinder |XY| ≤ D/2 and z0 ≤ Z ≤ z_last.
    let r = 0.5 * grid.diameter_mm;
    let (mut l0, mut l1) = (f64::NEG_INFINITY, f64::INFINITY);
    let a = d[0] * d[0] + d[1] * d[1];
    let b = o[0] * d[0] + o[1] * d[1];
    let cc = o[0] * o[0] + o[1] * o[1] - r * r;
    if a > 1e-15 {
        let disc = b * b - a * cc;
        if disc <= 0.0 {
            return miss;
        }
        l0 = (-b - disc.sqrt()) / a;
        l1 = (-b + disc.sqrt()) / a;
    } else if cc > 0.0 {
        return miss;
    }
    let (z0, z1) = (grid.z0_mm, grid.z_mm(grid.nz.saturating_sub(1)));
    if d[2].abs() > 1e-15 {
        let (ta, tb) = ((z0 - o[2]) / d[2], (z1 - o[2]) / d[2]);
        l0 = l0.max(ta.min(tb));
        l1 = l1.min(ta.max(tb));
    } else if o[2] < z0 || o[2] > z1 {
        return miss;
    }
    if !(l1 > l0) || !l0.is_finite() || !l1.is_finite() {
        return miss;
    }
    let n = ((l1 - l0) / step_mm).ceil().max(2.0) as usize;
    let dl = (l1 - l0) / n as f64;
    let at = |l: f64| [o[0] + l * d[0], o[1] + l * d[1], o[2] + l * d[2]];
    let peak_at = |z: f64| -> Option<f64> {
        let first = slices.first()?;
        let last = slices.last()?;
        if z <= first.z_mm {
            return Some(first.peak_delta_density_kg_m3);
        }
        if z >= last.z_mm {
            return Some(last.peak_delta_density_kg_m3);
        }
        let j = slices.partition_point(|s| s.z_mm <= z);
        let (s0, s1) = (&slices[j - 1], &slices[j]);
        let f = (z - s0.z_mm) / (s1.z_mm - s0.z_mm);
        Some(s0.peak_delta_density_kg_m3 + f * (s1.peak_delta_density_kg_m3 - s0.peak_delta_density_kg_m3))
    };
    let nodes: Vec<(f64, f64)> = (0..=n)
        .into_par_iter()
        .map(|j| {
            let l = l0 + j as f64 * dl;
            let p = at(l);
            let v = field_value(phantoms, p);
            // Signed distance above the plume threshold (≥ 0 inside).
            let f =
                peak_at(p[2])
                    .map_or(-1.0, |pz| if pz == 0.0 { -1.0 } else { pz.signum() * v - 0.5 * pz.abs() });
            (v, f)
        })
        .collect();
    // Column by the trapezoid rule (the phantom is smooth on the scale of step_mm).
    let mut column = 0.0;
    let mut peak: f64 = 0.0;
    let (mut path, mut entry, mut exit) = (0.0, None, None);
    for j in 0..n {
        let (v0, f0) = nodes[j];
        let (v1, f1) = nodes[j + 1];
        column += 0.5 * (v0 + v1) * dl;
        if v0.abs() > peak.abs() {
            peak = v0;
        }
        let la = l0 + j as f64 * dl;
        let (a_in, b_in) = (f0 >= 0.0, f1 >= 0.0);
        let (seg_lo, seg_hi) = match (a_in, b_in) {
            (true, true) => (Some(la), Some(la + dl)),
            (false, false) => (None, None),
            (true, false) => (Some(la), Some(la + dl * f0 / (f0 - f1))),
            (false, true) => (Some(la + dl * f0 / (f0 - f1)), Some(la + dl)),
        };
        if let (Some(lo), Some(hi)) = (seg_lo, seg_hi) {
            path += hi - lo;
            if entry.is_none() {
                entry = Some(lo);
            }
            exit = Some(hi);
        }
    }
    if nodes[n].0.abs() > peak.abs() {
        peak = nodes[n].0;
    }
    let column_kg_m2 = column * 1e-3;
    BeamTruth {
        name: beam.name.clone(),
        origin_mm: o,
        direction: d,
        path_length_mm: path,
        entry_mm: entry.map(at),
        exit_mm: exit.map(at),
        column_density_kg_m2: column_kg_m2,
        peak_delta_density_kg_m3: peak,
        equivalent_path_length_mm: if peak != 0.0 { column_kg_m2 / peak * 1e3 } else { 0.0 },
        mean_delta_density_kg_m3: if path > 0.0 { column_kg_m2 / (path * 1e-3) } else { 0.0 },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::phantom::{Jet, Profile};

    fn pipe(delta: f64, radius: f64, centre: [f64; 2]) -> Phantom {
        Phantom::Jet(Jet {
            profile: Profile::Tophat,
            delta_density_kg_m3: delta,
            radius_mm: radius,
            edge_mm: 0.5,
            centre_mm: centre,
            z_ref_mm: 0.0,
            spread: 0.0,
            decay_exponent: 1.0,
            drift: [0.0, 0.0],
            nozzle_z_mm: None,
            nozzle_edge_mm: 2.0,
            co2_fraction: None,
            temperature_c: None,
        })
    }

    #[test]
    fn pipe_figures_are_its_geometry() {
        // A top-hat of half height at R: half-max diameter 2R, a beam through its centre
        // crosses 2R, and its column is A·2R (the erfc edge is antisymmetric about R).
        let grid = Grid { voxel_mm: 0.5, n: 120, diameter_mm: 60.0, z0_mm: -10.0, dz_mm: 0.5, nz: 41 };
        let ph = [pipe(0.6, 11.0, [2.0, -1.0])];
        let s = slice_truth(&ph, grid.diameter_mm, 0.0, slice_step_mm(&grid)).unwrap();
        assert!((s.diameter_mm - 22.0).abs() < 0.003, "{s:?}");
        assert!((s.centre_mm[0] - 2.0).abs() < 1e-3 && (s.centre_mm[1] + 1.0).abs() < 1e-3);
        assert!((s.peak_delta_density_kg_m3 - 0.6).abs() < 1e-9);
        let beam = Beam { name: "b".into(), origin_mm: [-500.0, -1.0, 0.0], direction: [2.0, 0.0, 0.0] };
        let b = beam_truth(&ph, &grid, &[s], &beam, 0.01);
        assert!((b.path_length_mm - 22.0).abs() < 1e-3, "{b:?}");
        assert!((b.column_density_kg_m2 - 0.6 * 0.022).abs() < 1e-7, "{b:?}");
        assert!((b.entry_mm.unwrap()[0] + 9.0).abs() < 1e-3 && (b.exit_mm.unwrap()[0] - 13.0).abs() < 1e-3);
        assert!((b.equivalent_path_length_mm - 22.0).abs() < 1e-3);
        // A beam past the plume misses it.
        let far = Beam { name: "f".into(), origin_mm: [-500.0, 25.0, 0.0], direction: [1.0, 0.0, 0.0] };
        let m = beam_truth(&ph, &grid, &[s], &far, 0.01);
        assert_eq!(m.path_length_mm, 0.0);
        assert!(m.entry_mm.is_none());
    }

    #[test]
    fn gaussian_half_max_diameter_is_twice_its_radius() {
        let mut ph = pipe(0.3, 7.0, [-3.0, 4.0]);
        if let Phantom::Jet(j) = &mut ph {
            j.profile = Profile::Gaussian;
        }
        let s = slice_truth(&[ph], 60.0, 5.0, 0.125).unwrap();
        assert!((s.diameter_mm - 14.0).abs() < 0.003, "{s:?}");
        assert!((s.centre_mm[0] + 3.0).abs() < 1e-3 && (s.centre_mm[1] - 4.0).abs() < 1e-3);
    }

    #[test]
    fn ring_hole_is_filled_and_lighter_plume_masks_its_low_side() {
        // A hot (negative) ring: a wide pipe minus a narrower one of the same depth leaves a
        // hole of ambient air; section 6 fills it.
        let ph = [pipe(-0.4, 10.0, [0.0, 0.0]), pipe(0.4, 5.0, [0.0, 0.0])];
        let s = slice_truth(&ph, 40.0, 0.0, 0.05).unwrap();
        assert!(s.peak_delta_density_kg_m3 < 0.0);
        assert!((s.diameter_mm - 20.0).abs() < 0.02, "{s:?}");
    }
}
