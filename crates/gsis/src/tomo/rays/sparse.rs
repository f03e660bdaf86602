//! [`RayProjector`]'s operator stored once as a sparse matrix, for the solvers that apply it
//! tens of times: each ray's trilinear weights summed per voxel (at Joseph spacing each voxel
//! a ray crosses is read by two consecutive samples) into one row of compressed rows (`u32`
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
    /// Row `i` is entries `row_start[i]..row_start[i + 1]` of `rows`: (voxel, weight in mm).
    row_start: Vec<usize>,
    rows: Vec<Entry>,
    /// Per view, its block of entries transposed: voxel `q` holds entries
    /// `t_start[k][q]..t_start[k][q + 1]` of `cols` (the ray's index within the view, weight
    /// in mm), counted from the view's first entry.
    t_start: Vec<Vec<u32>>,
    cols: Vec<Entry>,
}

/// One stored entry: a voxel (or a ray of a view) and its weight, mm.
type Entry = (u32, f32);

/// Rays handled together by one task of the forward projection.
const RAYS_PER_TASK: usize = 64;
/// Voxels handled together by one task of the back projection.
const VOXELS_PER_TASK: usize = 4096;

/// One ray's row: its samples' trilinear weights in the order the ray reaches them (so the
/// gathers follow the ray), a voxel read by the sample before summed into that sample's
/// entry. At Joseph spacing a voxel column is read by two consecutive samples, so that merges
/// nearly every repeat; one left over (a sample landing within rounding of a voxel boundary)
/// stays a second entry of the same voxel, which the sums of `A x` and `Aᵀ y` take as it is.
fn row(s: &super::Samples, n: usize, nz: usize, out: &mut Vec<(u32, f64)>) {
    out.clear();
    let mut prev = 0..0;
    for i in 0..s.count {
        let one = super::Samples { start: super::at(s, i), step: [0.0; 3], count: 1, ..*s };
        let here = out.len();
        each_weight(&one, n, nz, |q, w| {
            let q = q as u32;
            match out[prev.clone()].iter().position(|e| e.0 == q) {
                Some(j) => out[prev.start + j].1 += w,
                None => out.push((q, w)),
            }
        });
        prev = here..out.len();
    }
}

impl SparseRays {
    /// The matrix of `proj`.
    pub fn new(proj: &RayProjector) -> Result<Self> {
        let g = proj.grid;
        let voxels = proj.voxels();
        if voxels > u32::MAX as usize {
            return Err(Error::param("grid", format!("{voxels} voxels do not fit 32-bit indices")));
        }
        let (n, nz) = (g.n, g.nz);
        let tasks = 4 * rayon::current_num_threads();
        let per_task = proj.samples.len().div_ceil(tasks).max(1);
        let parts: Vec<(Vec<usize>, Vec<Entry>)> = proj
            .samples
            .par_chunks(per_task)
            .map(|chunk| {
                let (mut len, mut entries, mut one) =
                    (Vec::with_capacity(chunk.len()), Vec::new(), Vec::new());
                for s in chunk {
                    row(s, n, nz, &mut one);
                    let before = entries.len();
                    entries.extend(one.iter().filter(|e| e.1 != 0.0).map(|&(q, w)| (q, w as f32)));
                    len.push(entries.len() - before);
                }
                (len, entries)
            })
            .collect();
        let mut row_start = Vec::with_capacity(proj.samples.len() + 1);
        row_start.push(0usize);
        for (len, _) in &parts {
            for l in len {
                row_start.push(row_start.last().unwrap() + l);
            }
        }
        let entries = *row_start.last().unwrap();
        let mut rows = Vec::with_capacity(entries);
        for (_, e) in parts {
            rows.extend_from_slice(&e);
        }
        let views = proj.views.clone();
        for r in &views {
            if row_start[r.end] - row_start[r.start] > u32::MAX as usize || r.len() > u32::MAX as usize {
                return Err(Error::param("rays", "a view's matrix does not fit 32-bit indices"));
            }
        }
        // Each view's block by voxel (a counting sort, rays ascending within a voxel).
        let blocks: Vec<(Vec<u32>, Vec<Entry>)> = views
            .par_iter()
            .map(|r| {
                let (e0, e1) = (row_start[r.start], row_start[r.end]);
                let mut start = vec![0u32; voxels + 1];
                for &(q, _) in &rows[e0..e1] {
                    start[q as usize + 1] += 1;
                }
                for q in 0..voxels {
                    start[q + 1] += start[q];
                }
                let mut fill = start.clone();
                let mut col = vec![(0u32, 0f32); e1 - e0];
                for (j, i) in r.clone().enumerate() {
                    for &(q, w) in &rows[row_start[i]..row_start[i + 1]] {
                        let slot = &mut fill[q as usize];
                        col[*slot as usize] = (j as u32, w);
                        *slot += 1;
                    }
                }
                (start, col)
            })
            .collect();
        let mut t_start = Vec::with_capacity(views.len());
        let mut cols = Vec::with_capacity(entries);
        for (s, c) in blocks {
            t_start.push(s);
            cols.extend_from_slice(&c);
        }
        Ok(SparseRays { grid: g, views, row_start, rows, t_start, cols })
    }

    /// Stored entries (non-zeros of `A`).
    pub fn entries(&self) -> usize {
        self.rows.len()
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
                *o = dot(&self.rows[e], x);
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
                *o = self.cols[e].iter().map(|&(i, w)| w as f64 * y[i as usize]).sum();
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
                    sum += self.cols[e].iter().map(|&(i, w)| w as f64 * yk[i as usize]).sum::<f64>();
                }
                *o = sum;
            }
        });
    }
}

/// `Σ w_e·x[q_e]` in four interleaved partial sums, so that consecutive gathers do not wait
/// on one another's additions.
#[inline]
fn dot(e: &[Entry], x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let chunks = e.chunks_exact(4);
    let mut tail = 0.0;
    for &(q, w) in chunks.remainder() {
        tail += w as f64 * x[q as usize];
    }
    for c in chunks {
        for l in 0..4 {
            acc[l] += c[l].1 as f64 * x[c[l].0 as usize];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}
