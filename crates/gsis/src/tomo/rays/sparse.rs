//! [`RayProjector`]'s operator stored once as a sparse matrix, for the solvers that apply it
//! tens of times: each ray's trilinear weights summed per voxel (a ray sampled every half
//! voxel reads most voxels from several samples) into one row of compressed rows (`u32`
//! voxel, `f32` weight in mm), and each view's rows also transposed (compressed columns), so
//! that `A x` gathers along rays and `Aᵀ y` gathers over the rays that cross each voxel, both
//! in parallel without writes that collide and with the same bits on any number of threads.
//! `f32` weights change each entry by at most 2⁻²⁴ of itself: a line integral by at most
//! 2⁻²⁴ of `∫|x| dl`, far below the data's noise.

use std::ops::Range;

use rayon::prelude::*;

use super::{each_weight, RayOperator, RayProjector};
use crate::error::{Error, Result};
use crate::geometry::Grid;

/// The matched pair `A`, `Aᵀ` of a [`RayProjector`], held as its matrix.
#[derive(Debug, Clone)]
pub struct SparseRays {
    grid: Grid,
    views: Vec<Range<usize>>,
    /// Row `i` is entries `row_start[i]..row_start[i + 1]`.
    row_start: Vec<usize>,
    voxel: Vec<u32>,
    weight_mm: Vec<f32>,
    /// Per view, its block of entries transposed: voxel `q` holds entries
    /// `t_start[k][q]..t_start[k][q + 1]` of `t_ray` (the ray's index within the view) and
    /// `t_weight_mm`, counted from the view's first entry.
    t_start: Vec<Vec<u32>>,
    t_ray: Vec<u32>,
    t_weight_mm: Vec<f32>,
}

/// Rays handled together by one task of the forward projection.
const RAYS_PER_TASK: usize = 64;
/// Voxels handled together by one task of the back projection.
const VOXELS_PER_TASK: usize = 4096;

impl SparseRays {
    /// The matrix of `proj`.
    pub fn new(proj: &RayProjector) -> Result<Self> {
        let g = proj.grid;
        let voxels = proj.voxels();
        if voxels > u32::MAX as usize {
            return Err(Error::param("grid", format!("{voxels} voxels do not fit 32-bit indices")));
        }
        let (n, nz) = (g.n, g.nz);
        // Per task: each voxel's weight so far, and the voxels the current ray reached in the
        // order it reached them (which follows the ray, so the gathers stay local). A few
        // tasks per thread, each with its own scratch over the volume.
        let tasks = 4 * rayon::current_num_threads();
        let per_task = proj.samples.len().div_ceil(tasks).max(1);
        let rows: Vec<(Vec<usize>, Vec<u32>, Vec<f32>)> = proj
            .samples
            .par_chunks(per_task)
            .map(|chunk| {
                // Weights are positive: a voxel not yet reached holds 0 (one whose weight was
                // exactly 0 is listed again when reached, and read once, as 0, afterwards).
                let (mut acc, mut order) = (vec![0.0f64; voxels], Vec::new());
                let (mut len, mut voxel, mut weight) =
                    (Vec::with_capacity(chunk.len()), Vec::new(), Vec::new());
                for s in chunk {
                    each_weight(s, n, nz, |q, w| {
                        if acc[q] == 0.0 {
                            order.push(q as u32);
                        }
                        acc[q] += w;
                    });
                    let before = voxel.len();
                    for &q in &order {
                        let w = acc[q as usize];
                        if w != 0.0 {
                            voxel.push(q);
                            weight.push(w as f32);
                        }
                        acc[q as usize] = 0.0;
                    }
                    order.clear();
                    len.push(voxel.len() - before);
                }
                (len, voxel, weight)
            })
            .collect();
        let mut row_start = Vec::with_capacity(proj.samples.len() + 1);
        row_start.push(0usize);
        for (len, _, _) in &rows {
            for l in len {
                row_start.push(row_start.last().unwrap() + l);
            }
        }
        let entries = *row_start.last().unwrap();
        let (mut voxel, mut weight_mm) = (Vec::with_capacity(entries), Vec::with_capacity(entries));
        for (_, v, w) in rows {
            voxel.extend_from_slice(&v);
            weight_mm.extend_from_slice(&w);
        }
        let views = proj.views.clone();
        for r in &views {
            if row_start[r.end] - row_start[r.start] > u32::MAX as usize || r.len() > u32::MAX as usize {
                return Err(Error::param("rays", "a view's matrix does not fit 32-bit indices"));
            }
        }
        // Each view's block by voxel (a counting sort, rays ascending within a voxel).
        let blocks: Vec<(Vec<u32>, Vec<u32>, Vec<f32>)> = views
            .par_iter()
            .map(|r| {
                let (e0, e1) = (row_start[r.start], row_start[r.end]);
                let mut start = vec![0u32; voxels + 1];
                for &q in &voxel[e0..e1] {
                    start[q as usize + 1] += 1;
                }
                for q in 0..voxels {
                    start[q + 1] += start[q];
                }
                let mut fill = start.clone();
                let mut ray = vec![0u32; e1 - e0];
                let mut w = vec![0f32; e1 - e0];
                for (j, i) in r.clone().enumerate() {
                    for e in row_start[i]..row_start[i + 1] {
                        let slot = &mut fill[voxel[e] as usize];
                        ray[*slot as usize] = j as u32;
                        w[*slot as usize] = weight_mm[e];
                        *slot += 1;
                    }
                }
                (start, ray, w)
            })
            .collect();
        let mut t_start = Vec::with_capacity(views.len());
        let (mut t_ray, mut t_weight_mm) = (Vec::with_capacity(entries), Vec::with_capacity(entries));
        for (s, r, w) in blocks {
            t_start.push(s);
            t_ray.extend_from_slice(&r);
            t_weight_mm.extend_from_slice(&w);
        }
        Ok(SparseRays { grid: g, views, row_start, voxel, weight_mm, t_start, t_ray, t_weight_mm })
    }

    /// Stored entries (non-zeros of `A`).
    pub fn entries(&self) -> usize {
        self.voxel.len()
    }
}

impl RayOperator for SparseRays {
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
        self.row_start.len() - 1
    }

    fn forward_views(&self, views: Range<usize>, x: &[f64], out: &mut [f64]) {
        assert_eq!(x.len(), self.voxels(), "volume size");
        let r0 = self.views[views.start].start;
        let rays = r0..self.views[views.end - 1].end;
        assert_eq!(out.len(), rays.len(), "rays of the views");
        out.par_chunks_mut(RAYS_PER_TASK).enumerate().for_each(|(c, chunk)| {
            for (j, o) in chunk.iter_mut().enumerate() {
                let i = r0 + c * RAYS_PER_TASK + j;
                let e = self.row_start[i]..self.row_start[i + 1];
                *o = dot(&self.voxel[e.clone()], &self.weight_mm[e], x);
            }
        });
    }

    fn adjoint_view(&self, k: usize, y: &[f64], out: &mut [f64]) {
        let rays = self.views[k].clone();
        assert_eq!(y.len(), rays.len(), "rays of the view");
        assert_eq!(out.len(), self.voxels(), "volume size");
        let base = self.row_start[rays.start];
        let start = &self.t_start[k];
        out.par_chunks_mut(VOXELS_PER_TASK).enumerate().for_each(|(c, chunk)| {
            for (j, o) in chunk.iter_mut().enumerate() {
                let q = c * VOXELS_PER_TASK + j;
                let e = base + start[q] as usize..base + start[q + 1] as usize;
                let mut acc = 0.0;
                for (&i, &w) in self.t_ray[e.clone()].iter().zip(&self.t_weight_mm[e]) {
                    acc += w as f64 * y[i as usize];
                }
                *o = acc;
            }
        });
    }

    /// The views' back projections in parallel over voxels, each voxel summing its views in
    /// order.
    fn adjoint(&self, y: &[f64], out: &mut [f64]) {
        assert_eq!(y.len(), self.rays(), "rays");
        assert_eq!(out.len(), self.voxels(), "volume size");
        out.par_chunks_mut(VOXELS_PER_TASK).enumerate().for_each(|(c, chunk)| {
            for (j, o) in chunk.iter_mut().enumerate() {
                let q = c * VOXELS_PER_TASK + j;
                let mut sum = 0.0;
                for (k, rays) in self.views.iter().enumerate() {
                    let base = self.row_start[rays.start];
                    let e = base + self.t_start[k][q] as usize..base + self.t_start[k][q + 1] as usize;
                    let yk = &y[rays.clone()];
                    let mut acc = 0.0;
                    for (&i, &w) in self.t_ray[e.clone()].iter().zip(&self.t_weight_mm[e]) {
                        acc += w as f64 * yk[i as usize];
                    }
                    sum += acc;
                }
                *o = sum;
            }
        });
    }
}

/// `Σ w_e·x[q_e]` in four interleaved partial sums, so that consecutive gathers do not wait
/// on one another's additions.
#[inline]
fn dot(q: &[u32], w: &[f32], x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (qc, wc) = (q.chunks_exact(4), w.chunks_exact(4));
    let (qr, wr) = (qc.remainder(), wc.remainder());
    for (q4, w4) in qc.zip(wc) {
        for l in 0..4 {
            acc[l] += w4[l] as f64 * x[q4[l] as usize];
        }
    }
    let mut tail = 0.0;
    for (&qi, &wi) in qr.iter().zip(wr) {
        tail += wi as f64 * x[qi as usize];
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}
