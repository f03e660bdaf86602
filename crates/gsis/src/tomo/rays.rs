//! A ray-driven projector over a whole volume, for rays that cross slices (the `pinhole`
//! model of docs/dataset.md section 9): `(A x)_i = ∫ x dl` along ray `i`, the volume read by
//! trilinear interpolation between voxel centres at evenly spaced points of the ray's chord
//! through the reconstruction cylinder, and `Aᵀ` the same weights scattered back, so the pair
//! is matched exactly (`⟨A x, y⟩ = ⟨x, Aᵀ y⟩` to rounding).
//!
//! The volume is `(nz, n, n)` on a [`Grid`] (index `[iz, iy, ix]`, row-major): zero outside
//! the `n × n` square in X and Y, and taken as constant beyond its first and last slice in Z
//! (a ray that leaves the slab near its ends still reads the nearest slice, as the
//! slice-by-slice tomography lets each slice stand for its neighbourhood).
//!
//! Units: the volume in any unit `U`, lengths in mm, so `A x` is in `U·mm`.

use std::ops::Range;

use rayon::prelude::*;

use crate::geometry::Grid;
use crate::tomo::{Error, Result};

mod sparse;
pub use sparse::SparseRays;

/// A matched pair `A`, `Aᵀ` over rays grouped in views and a volume `(nz, n, n)` on a
/// [`Grid`]: what SART needs of a projector, so that one loop runs on the plain
/// [`RayProjector`] and on its stored-matrix form [`SparseRays`].
pub trait RayOperator: Sync {
    /// The volume grid.
    fn grid(&self) -> &Grid;
    /// Number of views.
    fn views(&self) -> usize;
    /// The rays (rows of `A`) of view `k`; the views' rays follow one another in order.
    fn view_rays(&self, k: usize) -> Range<usize>;
    /// Number of rays (rows of `A`).
    fn rays(&self) -> usize;
    /// Number of voxels (columns of `A`).
    fn voxels(&self) -> usize {
        let g = self.grid();
        g.nz * g.n * g.n
    }
    /// `A x` over the rays of `views` (`out` holds those rays, in order).
    fn forward_views(&self, views: Range<usize>, x: &[f64], out: &mut [f64]);
    /// `Aᵀ y` of the rays of view `k` alone, into `out` (overwritten).
    fn adjoint_view(&self, k: usize, y: &[f64], out: &mut [f64]);
    /// `A x` over every ray.
    fn forward(&self, x: &[f64], out: &mut [f64]) {
        self.forward_views(0..self.views(), x, out)
    }
    /// `Aᵀ y` over every ray: the views' back projections summed in view order (the same bits
    /// on any number of threads).
    fn adjoint(&self, y: &[f64], out: &mut [f64]) {
        assert_eq!(y.len(), self.rays(), "rays");
        out.iter_mut().for_each(|v| *v = 0.0);
        let mut one = vec![0.0; self.voxels()];
        for k in 0..self.views() {
            self.adjoint_view(k, &y[self.view_rays(k)], &mut one);
            out.iter_mut().zip(&one).for_each(|(o, a)| *o += a);
        }
    }
}

/// A straight ray in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// A point of the ray, mm.
    pub origin_mm: [f64; 3],
    /// Its direction (need not be unit).
    pub direction: [f64; 3],
}

/// One ray's samples: `count` points from `start` by `step`, in voxel-index coordinates
/// (`[fx, fy, fz]`), each standing for `dl_mm` of the ray.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Samples {
    start: [f64; 3],
    step: [f64; 3],
    count: u32,
    dl_mm: f64,
    /// Distance of the first sample from the ray's origin, mm.
    l0_mm: f64,
}

/// The matched pair `A`, `Aᵀ` of a set of rays grouped in views, over a volume grid.
#[derive(Debug, Clone)]
pub struct RayProjector {
    grid: Grid,
    views: Vec<Range<usize>>,
    samples: Vec<Samples>,
}

/// Sample spacing along a ray, in voxels of the X or Y axis the ray runs closer to (Joseph
/// 1982): one sample per voxel column it crosses, so the linear weights of that axis sum to
/// the same for every voxel column whatever the ray's offset (the hat functions at unit
/// spacing add to one), and the other axis, read at most once per voxel, is interpolated.
const STEP_VOXELS: f64 = 1.0;

impl RayProjector {
    /// The projector of `views` (each a list of rays) over `grid`; rays are clipped to the
    /// cylinder of the grid's disc (one voxel wider, where interpolation still reaches a
    /// voxel inside). A ray parallel to Z is refused: it sees no cross-section.
    pub fn new(grid: &Grid, views: &[Vec<Ray>]) -> Result<Self> {
        if grid.n == 0 || grid.nz == 0 || !(grid.voxel_mm > 0.0) || !(grid.dz_mm > 0.0 || grid.nz == 1) {
            return Err(Error::param("grid", "an empty or degenerate volume grid"));
        }
        let mut ranges = Vec::with_capacity(views.len());
        let mut samples = Vec::new();
        for rays in views {
            let start = samples.len();
            for ray in rays {
                samples.push(clip(grid, ray)?);
            }
            ranges.push(start..samples.len());
        }
        Ok(RayProjector { grid: *grid, views: ranges, samples })
    }
}

impl RayOperator for RayProjector {
    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn views(&self) -> usize {
        self.views.len()
    }

    fn view_rays(&self, k: usize) -> Range<usize> {
        self.views[k].clone()
    }

    fn rays(&self) -> usize {
        self.samples.len()
    }

    fn forward_views(&self, views: Range<usize>, x: &[f64], out: &mut [f64]) {
        assert_eq!(x.len(), self.voxels(), "volume size");
        let rays = self.views[views.start].start..self.views[views.end - 1].end;
        assert_eq!(out.len(), rays.len(), "rays of the views");
        let (n, nz) = (self.grid.n, self.grid.nz);
        out.par_iter_mut().zip(self.samples[rays].par_iter()).for_each(|(o, s)| {
            let mut acc = 0.0;
            each_weight(s, n, nz, |q, w| acc += w * x[q]);
            *o = acc;
        });
    }

    fn adjoint_view(&self, k: usize, y: &[f64], out: &mut [f64]) {
        let rays = self.views[k].clone();
        assert_eq!(y.len(), rays.len(), "rays of the view");
        assert_eq!(out.len(), self.voxels(), "volume size");
        out.iter_mut().for_each(|v| *v = 0.0);
        let (n, nz) = (self.grid.n, self.grid.nz);
        for (s, &yi) in self.samples[rays].iter().zip(y) {
            if yi != 0.0 {
                each_weight(s, n, nz, |q, w| out[q] += w * yi);
            }
        }
    }

    /// The views' back projections in parallel, summed in view order.
    fn adjoint(&self, y: &[f64], out: &mut [f64]) {
        assert_eq!(y.len(), self.rays(), "rays");
        let per_view: Vec<Vec<f64>> = (0..self.views())
            .into_par_iter()
            .map(|k| {
                let mut v = vec![0.0; self.voxels()];
                self.adjoint_view(k, &y[self.views[k].clone()], &mut v);
                v
            })
            .collect();
        out.iter_mut().for_each(|v| *v = 0.0);
        for v in &per_view {
            out.iter_mut().zip(v).for_each(|(o, a)| *o += a);
        }
    }
}

/// A run of pixels of one image row whose mean ρ* is one ray's line integral: columns `u` of
/// row `v`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct PixelBin {
    pub u: Range<usize>,
    pub v: usize,
}

/// How many neighbouring image columns (along Z) one ray may stand for on `grid`, with `s_mm`
/// the pixel size at the axis. The volume is linear in Z between slices `dz` apart, so the
/// rows of `A` of rays that lie less than `dz` apart in Z are linear in their Z offset where
/// they stay between the same two slices: the mean of their line integrals is then the line
/// integral of their mean ray, and one ray through the bin's centre replaces them. Bins span
/// at most `dz` at the axis, and `dz·l/l_axis` at distance `l` from the pupil (8 % more at
/// the far side of a 480 mm cylinder seen from 3 m); a single slice, and pixels coarser than
/// the slices, take one column per ray.
pub(crate) fn column_bin(grid: &Grid, s_mm: f64) -> usize {
    if grid.nz < 2 || !(s_mm > 0.0) {
        return 1;
    }
    ((grid.dz_mm / s_mm).floor() as usize).max(1)
}

/// The pixels of a pinhole camera (aligned images of `width × height`) whose rays cross the
/// volume: the columns from one before the lowest slice's to one after the highest's, at the
/// pixel size of the axis (a ray at column `u` crosses the axis at `Z ≈ (u − u_c)·s`), in runs
/// of `bin` columns (the last run of a row may be shorter), and every row whose ray meets the
/// reconstruction cylinder. Returns the runs and the rays through their centres, in the same
/// order.
pub(crate) fn camera_rays(
    cam: &crate::geometry::pinhole::PinholeCamera,
    s_mm: f64,
    grid: &Grid,
    width: usize,
    height: usize,
    bin: usize,
) -> (Vec<PixelBin>, Vec<Ray>) {
    let bin = bin.max(1);
    let uc = cam.principal_px[0];
    let z_last = grid.z_mm(grid.nz - 1);
    let (z_lo, z_hi) = (grid.z0_mm.min(z_last), grid.z0_mm.max(z_last));
    let u_lo = ((uc + z_lo / s_mm).floor() - 1.0).max(0.0) as usize;
    let u_hi = ((uc + z_hi / s_mm).ceil() + 1.0).clamp(0.0, width as f64 - 1.0) as usize;
    let u_end = (u_hi + 1).min(width);
    let radius = 0.5 * grid.diameter_mm;
    let (mut pixels, mut rays) = (Vec::new(), Vec::new());
    for v in 0..height {
        for u0 in (u_lo..u_end).step_by(bin) {
            let u = u0..(u0 + bin).min(u_end);
            let centre = 0.5 * (u.start + u.end - 1) as f64;
            let r = cam.ray(centre, v as f64);
            let p = r.at(r.nearest_axis_length_mm());
            if p[0].hypot(p[1]) < radius {
                pixels.push(PixelBin { u, v });
                rays.push(Ray { origin_mm: r.origin_mm, direction: r.direction });
            }
        }
    }
    (pixels, rays)
}

/// SART (the update of [`super::sart`], Andersen and Kak 1984) on the rays of `proj`: one
/// view at a time, `x_j ← x_j + λ/C_j·Σ_i A_ij (b_i − (A x)_i)/R_i` with `R_i = Σ_j A_ij`
/// and `C_j = Σ_i A_ij` over that view's rays (for rays that cross slices `C_j` varies from
/// voxel to voxel, so it is computed rather than the parallel projector's constant), then
/// the bounds; voxels outside the grid's disc stay 0. `b_kg_m2` holds ρ* of every ray in
/// kg/m²; returns Δρ in kg/m³ `(nz, n, n)`, row-major. The slice warm start
/// ([`super::SartParams::init`]) does not apply to a volume and is refused.
pub fn sart<P: RayOperator + ?Sized>(proj: &P, b_kg_m2: &[f64], p: &super::SartParams) -> Result<Vec<f64>> {
    sart_from(proj, b_kg_m2, p, None)
}

/// [`sart`] from the volume `x0` (Δρ, kg/m³, `(nz, n, n)` row-major) instead of zeros.
pub(crate) fn sart_from<P: RayOperator + ?Sized>(
    proj: &P,
    b_kg_m2: &[f64],
    p: &super::SartParams,
    x0: Option<&[f64]>,
) -> Result<Vec<f64>> {
    use super::sart::{view_order, Bounds};
    if !(p.relaxation > 0.0 && p.relaxation < 2.0) {
        return Err(Error::param("sart.relaxation", format!("{} is outside (0, 2)", p.relaxation)));
    }
    if p.init.is_some() {
        return Err(Error::param(
            "sart.init",
            "a slice warm start does not apply to a volume of crossing rays",
        ));
    }
    if b_kg_m2.len() != proj.rays() {
        return Err(Error::Shape {
            what: "rays' line integrals".into(),
            expected: vec![proj.rays()],
            found: vec![b_kg_m2.len()],
        });
    }
    let g = *proj.grid();
    let (n, nv) = (g.n, proj.views());
    let plane: Vec<bool> = (0..n * n).map(|q| g.in_disc(q / n, q % n)).collect();
    let inside = |q: usize| plane[q % (n * n)];
    let b: Vec<f64> = b_kg_m2.iter().map(|v| v * 1e3).collect();
    let (lo, hi) = match p.bounds {
        Bounds::None => (f64::NEG_INFINITY, f64::INFINITY),
        Bounds::Sign => {
            // The sign of the view sum largest in magnitude, as for a sinogram.
            let best = (0..nv)
                .map(|k| b[proj.view_rays(k)].iter().sum::<f64>())
                .max_by(|a, b| a.abs().total_cmp(&b.abs()))
                .unwrap_or(0.0);
            if best < 0.0 {
                (f64::NEG_INFINITY, 0.0)
            } else {
                (0.0, f64::INFINITY)
            }
        }
        Bounds::Range(a, b) => (a, b),
    };
    let voxels = proj.voxels();
    let ones: Vec<f64> = (0..voxels).map(|q| if inside(q) { 1.0 } else { 0.0 }).collect();
    let mut row_sum = vec![0.0; proj.rays()];
    proj.forward(&ones, &mut row_sum);
    // Per view, λ/C_j where the view reaches voxel j inside the disc, 0 elsewhere (left as is).
    let step: Vec<Vec<f64>> = (0..nv)
        .into_par_iter()
        .map(|k| {
            let mut c = vec![0.0; voxels];
            proj.adjoint_view(k, &vec![1.0; proj.view_rays(k).len()], &mut c);
            c.iter_mut().enumerate().for_each(|(q, c)| {
                *c = if *c > 1e-9 && inside(q) { p.relaxation / *c } else { 0.0 };
            });
            c
        })
        .collect();
    let mut x = match x0 {
        Some(x0) if x0.len() == voxels => {
            x0.iter().enumerate().map(|(q, &v)| if inside(q) { v.clamp(lo, hi) } else { 0.0 }).collect()
        }
        Some(x0) => {
            return Err(Error::Shape {
                what: "sart start volume".into(),
                expected: vec![voxels],
                found: vec![x0.len()],
            })
        }
        None => vec![0.0f64; voxels],
    };
    let mut upd = vec![0.0f64; voxels];
    let order = view_order(nv, p.order);
    for _ in 0..p.iterations {
        for &k in &order {
            let rays = proj.view_rays(k);
            let mut r = vec![0.0; rays.len()];
            proj.forward_views(k..k + 1, &x, &mut r);
            for (j, i) in rays.clone().enumerate() {
                let rs = row_sum[i];
                r[j] = if rs > 1e-6 { (b[i] - r[j]) / rs } else { 0.0 };
            }
            proj.adjoint_view(k, &r, &mut upd);
            x.par_iter_mut().zip(&upd).zip(&step[k]).for_each(|((xq, u), &s)| {
                if s != 0.0 {
                    *xq = (*xq + s * u).clamp(lo, hi);
                }
            });
        }
    }
    Ok(x)
}

impl RayProjector {
    /// Per ray, `(∫|x| dl, ∫|x|·l dl)` with `l` the distance from the ray's origin (mm): their
    /// ratio is where along the ray the volume's content lies, on average.
    pub(crate) fn depth_moments(&self, x: &[f64]) -> Vec<(f64, f64)> {
        assert_eq!(x.len(), self.voxels(), "volume size");
        let (n, nz) = (self.grid.n, self.grid.nz);
        self.samples
            .par_iter()
            .map(|s| {
                let (mut m0, mut m1) = (0.0, 0.0);
                for i in 0..s.count {
                    let one = Samples { start: at(s, i), step: [0.0; 3], count: 1, ..*s };
                    let mut v = 0.0;
                    each_weight(&one, n, nz, |q, w| v += w * x[q]);
                    let l = s.l0_mm + i as f64 * s.dl_mm;
                    m0 += v.abs();
                    m1 += v.abs() * l;
                }
                (m0, m1)
            })
            .collect()
    }
}

/// Sample `i` of `s`, in voxel-index coordinates.
fn at(s: &Samples, i: u32) -> [f64; 3] {
    let t = i as f64;
    [s.start[0] + t * s.step[0], s.start[1] + t * s.step[1], s.start[2] + t * s.step[2]]
}

/// The chord of `ray` through the grid's cylinder (radius one voxel beyond the disc), as
/// evenly spaced samples in voxel-index coordinates.
fn clip(grid: &Grid, ray: &Ray) -> Result<Samples> {
    let [dx, dy, dz] = ray.direction;
    let len = (dx * dx + dy * dy + dz * dz).sqrt();
    if !(len > 0.0 && len.is_finite()) {
        return Err(Error::param("ray", "a ray without a direction"));
    }
    let a = [dx / len, dy / len, dz / len];
    let axy = a[0] * a[0] + a[1] * a[1];
    if !(axy > 1e-12) {
        return Err(Error::param("ray", "a ray parallel to the reconstruction axis sees no cross-section"));
    }
    let o = ray.origin_mm;
    let radius = 0.5 * grid.diameter_mm + grid.voxel_mm;
    // |o_xy + l·a_xy|² = radius²: l = lc ± half.
    let lc = -(o[0] * a[0] + o[1] * a[1]) / axy;
    let off2 = (o[0] + lc * a[0]).powi(2) + (o[1] + lc * a[1]).powi(2);
    let empty = Samples { start: [0.0; 3], step: [0.0; 3], count: 0, dl_mm: 0.0, l0_mm: 0.0 };
    if off2 >= radius * radius {
        return Ok(empty);
    }
    let half = ((radius * radius - off2) / axy).sqrt();
    // Samples `dl` apart along the dominant axis' unit spacing, centred on the chord (the
    // first and last half step may reach past the cylinder, where the volume is zero).
    let dl = STEP_VOXELS * grid.voxel_mm / a[0].abs().max(a[1].abs());
    let count = (2.0 * half / dl).ceil().max(1.0);
    let l0 = lc - 0.5 * count * dl;
    let c = (grid.n as f64 - 1.0) / 2.0;
    let zscale = if grid.nz > 1 { 1.0 / grid.dz_mm } else { 0.0 };
    let index =
        |p: [f64; 3]| [p[0] / grid.voxel_mm + c, p[1] / grid.voxel_mm + c, (p[2] - grid.z0_mm) * zscale];
    let first = l0 + 0.5 * dl;
    let p0 = [o[0] + first * a[0], o[1] + first * a[1], o[2] + first * a[2]];
    let start = index(p0);
    let step = [dl * a[0] / grid.voxel_mm, dl * a[1] / grid.voxel_mm, dl * a[2] * zscale];
    Ok(Samples { start, step, count: count as u32, dl_mm: dl, l0_mm: first })
}

/// Calls `f(voxel, weight)` for every trilinear weight of every sample of `s` (weights in mm:
/// the interpolation weight times the sample's length).
#[inline]
fn each_weight(s: &Samples, n: usize, nz: usize, mut f: impl FnMut(usize, f64)) {
    let top = (nz - 1) as f64;
    for i in 0..s.count {
        let t = i as f64;
        let fx = s.start[0] + t * s.step[0];
        let fy = s.start[1] + t * s.step[1];
        let fz = (s.start[2] + t * s.step[2]).clamp(0.0, top);
        let (x0, y0) = (fx.floor(), fy.floor());
        let (wx, wy) = (fx - x0, fy - y0);
        let z0 = fz.floor().min((nz as f64 - 2.0).max(0.0));
        let wz = if nz > 1 { fz - z0 } else { 0.0 };
        let (ix, iy, iz) = (x0 as i64, y0 as i64, z0 as usize);
        for (jy, vy) in [(iy, 1.0 - wy), (iy + 1, wy)] {
            if jy < 0 || jy >= n as i64 || vy == 0.0 {
                continue;
            }
            for (jx, vx) in [(ix, 1.0 - wx), (ix + 1, wx)] {
                if jx < 0 || jx >= n as i64 || vx == 0.0 {
                    continue;
                }
                let w = s.dl_mm * vx * vy;
                let q = (jy as usize) * n + jx as usize;
                f(iz * n * n + q, w * (1.0 - wz));
                if nz > 1 && wz != 0.0 {
                    f((iz + 1) * n * n + q, w * wz);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
