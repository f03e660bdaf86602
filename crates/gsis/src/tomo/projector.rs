//! Voxel-driven parallel-beam projector `A` (the discrete Radon transform of Sect. 2.6.1) and
//! its exact adjoint `Aᵀ`: each voxel's mass `Δρ·h²` is shared between the two nearest
//! detector bins by linear interpolation in `t`, so `A` and `Aᵀ` use the same weights.
//!
//! Units: the slice holds Δρ in kg/m³, projections hold `∫Δρ dl` with `dl` in mm
//! (kg/m³·mm = 1e-3 kg/m²); callers convert ρ* (kg/m²) by the factor 1e3.

use super::geometry::Geometry;

/// Voxels taking part in a reconstruction, as runs `[start, end)` of columns per row.
#[derive(Debug, Clone, PartialEq)]
pub struct Support {
    n: usize,
    /// `(iy, ix_start, ix_end)`.
    runs: Vec<(u32, u32, u32)>,
}

impl Support {
    /// The voxels of an `n × n` slice for which `keep(iy, ix)` holds.
    pub fn from_fn(n: usize, mut keep: impl FnMut(usize, usize) -> bool) -> Self {
        let mut runs = Vec::new();
        for iy in 0..n {
            let mut ix = 0;
            while ix < n {
                if keep(iy, ix) {
                    let start = ix;
                    while ix < n && keep(iy, ix) {
                        ix += 1;
                    }
                    runs.push((iy as u32, start as u32, ix as u32));
                } else {
                    ix += 1;
                }
            }
        }
        Support { n, runs }
    }

    /// The voxels of `mask` (row-major, of `within`'s side) that also belong to `within`.
    pub(crate) fn from_mask_within(mask: &[bool], within: &Support) -> Self {
        let n = within.n;
        let mut runs = Vec::new();
        for &(iy, a, b) in &within.runs {
            let row = &mask[iy as usize * n..][..n];
            let mut ix = a as usize;
            while ix < b as usize {
                if row[ix] {
                    let start = ix;
                    while ix < b as usize && row[ix] {
                        ix += 1;
                    }
                    runs.push((iy, start as u32, ix as u32));
                } else {
                    ix += 1;
                }
            }
        }
        Support { n, runs }
    }

    /// Side of the slice.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of voxels in the support.
    pub fn len(&self) -> usize {
        self.runs.iter().map(|&(_, a, b)| (b - a) as usize).sum()
    }

    /// Whether the support is empty.
    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// Row runs `(iy, ix_start, ix_end)`.
    pub fn runs(&self) -> &[(u32, u32, u32)] {
        &self.runs
    }

    /// Calls `f(flat_index)` for every voxel of the support.
    pub(crate) fn for_each(&self, mut f: impl FnMut(usize)) {
        for &(iy, a, b) in &self.runs {
            let row = iy as usize * self.n;
            for ix in a as usize..b as usize {
                f(row + ix);
            }
        }
    }

    /// Rows `r0..r1` and columns `c0..c1` of the support's bounding box grown by `margin`
    /// voxels within the slice; `None` for an empty support.
    pub(crate) fn bounds_grown(&self, margin: usize) -> Option<(usize, usize, usize, usize)> {
        let (mut r0, mut r1, mut c0, mut c1) = (self.n, 0, self.n, 0);
        for &(iy, a, b) in &self.runs {
            r0 = r0.min(iy as usize);
            r1 = r1.max(iy as usize + 1);
            c0 = c0.min(a as usize);
            c1 = c1.max(b as usize);
        }
        let n = self.n;
        (r0 < r1).then(|| {
            (r0.saturating_sub(margin), (r1 + margin).min(n), c0.saturating_sub(margin), (c1 + margin).min(n))
        })
    }

    /// Boolean mask, row-major `n × n`.
    pub fn mask(&self) -> Vec<bool> {
        let mut m = vec![false; self.n * self.n];
        self.for_each(|p| m[p] = true);
        m
    }
}

/// Per-view constants of the projector.
#[derive(Debug, Clone)]
pub(super) struct View {
    /// Change of the fractional buffer position per voxel step in X.
    pub(super) df_dx: f64,
    /// Change per voxel step in Y.
    pub(super) df_dy: f64,
    /// Fractional buffer position of voxel [0, 0] (sub-sample offsets added separately).
    pub(super) f00: f64,
}

/// What the slice-interleaved kernels of [`super::lanes`] need of a [`Projector`].
pub(super) struct Layout<'a> {
    pub(super) views: &'a [View],
    /// Side of the slice.
    pub(super) n: usize,
    /// Detector bins of a view.
    pub(super) bins: usize,
    /// Bin of the detector's first bin inside a view's work buffer.
    pub(super) offset: usize,
    /// Length of one view's work buffer.
    pub(super) buf_len: usize,
    /// Weight of one voxel: `h²/Δt`.
    pub(super) weight: f64,
}

/// The matched projector pair of one [`Geometry`], set up once and shared by all slices.
#[derive(Debug, Clone)]
pub struct Projector {
    geom: Geometry,
    views: Vec<View>,
    /// Sub-samples per voxel side (more than 1 only when voxels are wider than bins).
    sub: usize,
    /// Bin of the detector's first bin inside the padded work buffer.
    offset: usize,
    /// Length of the padded work buffer of one view.
    buf_len: usize,
    /// Weight of one sub-sample: `h²/(sub²·Δt)`, so that a bin holds a line integral.
    weight: f64,
    disc: Support,
    /// Column sums of `A` over the disc (the same for every support), computed when first
    /// needed.
    col_sums: std::sync::OnceLock<Vec<f32>>,
    /// The projector of the half-resolution geometry, built when first needed.
    coarse: std::sync::OnceLock<Option<Box<Projector>>>,
    /// The projector with the missing wedge filled for the gap (degrees) first asked for.
    filled: std::sync::OnceLock<(f64, Option<Box<Projector>>)>,
}

impl Projector {
    /// Sets up the projector of `geom`.
    pub fn new(geom: &Geometry) -> Self {
        let h = geom.voxel_mm;
        let dt = geom.pixel_mm;
        let sub = (h / dt - 1e-9).ceil().max(1.0) as usize;
        // The buffer covers the detector and every voxel of the disc with a margin of two
        // bins, so that scattering never needs a bounds check; what falls off the detector
        // is dropped (those rays are not measured), which keeps A and Aᵀ exact transposes.
        let reach = 0.5 * geom.diameter_mm + h + 2.0 * dt;
        let det_lo = geom.bin_t_mm(0);
        let det_hi = geom.bin_t_mm(geom.bins - 1);
        let t_lo = det_lo.min(-reach) - 2.0 * dt;
        let t_hi = det_hi.max(reach) + 2.0 * dt;
        let offset = ((det_lo - t_lo) / dt).round() as usize;
        let t_buf0 = det_lo - offset as f64 * dt;
        let buf_len = ((t_hi - t_buf0) / dt).ceil() as usize + 2;
        let c0 = -(geom.n as f64 - 1.0) / 2.0 * h;
        let views = geom
            .angles_deg
            .iter()
            .map(|a| {
                let (s, c) = a.to_radians().sin_cos();
                View { df_dx: -s * h / dt, df_dy: c * h / dt, f00: (-c0 * s + c0 * c - t_buf0) / dt }
            })
            .collect();
        let disc = Support::from_fn(geom.n, |iy, ix| geom.in_disc(iy, ix));
        let weight = h * h / ((sub * sub) as f64 * dt);
        Projector {
            geom: geom.clone(),
            views,
            sub,
            offset,
            buf_len,
            weight,
            disc,
            col_sums: Default::default(),
            coarse: Default::default(),
            filled: Default::default(),
        }
    }

    /// The geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geom
    }

    /// The disc's voxels.
    pub fn disc(&self) -> &Support {
        &self.disc
    }

    /// Column sums of `A` (`Aᵀ·1`, row-major `n × n`, 0 off the disc): what each voxel adds to
    /// all bins together. A column does not depend on which other voxels take part, so one
    /// computation serves every support of every slice.
    pub(crate) fn column_sums(&self) -> &[f32] {
        self.col_sums.get_or_init(|| {
            let n = self.geom.n;
            let ones = vec![1.0f32; self.views.len() * self.geom.bins];
            let mut out = vec![0.0f32; n * n];
            let mut scratch = vec![0.0f64; self.scratch_len()];
            self.adjoint(&ones, &self.disc, &mut out, &mut scratch);
            out
        })
    }

    /// The projector of this geometry with the views that [`super::wedge::fill_geometry`]
    /// adds for gaps over `max_gap_deg` (`Some(None)`: none to add), set up once for the first
    /// gap asked for; `None` when `max_gap_deg` is another gap than that one.
    pub(crate) fn filled_cached(&self, max_gap_deg: f64) -> Option<Option<&Projector>> {
        let (gap, p) = self.filled.get_or_init(|| {
            let g = super::wedge::fill_geometry(&self.geom, max_gap_deg).ok().flatten();
            (max_gap_deg, g.map(|g| Box::new(Projector::new(&g))))
        });
        (gap.to_bits() == max_gap_deg.to_bits()).then_some(p.as_deref())
    }

    /// The projector of the same views on the grid of half the voxels per side (`n/2`, each
    /// voxel `D/(n/2)`) and half the bins (`⌈bins/2⌉`, twice as wide), set up once; `None`
    /// when the grid cannot be halved.
    pub fn coarse(&self) -> Option<&Projector> {
        self.coarse
            .get_or_init(|| {
                let g = &self.geom;
                let nc = g.n / 2;
                if nc == 0 || g.bins < 4 {
                    return None;
                }
                Geometry::new(
                    g.angles_deg.clone(),
                    g.bins.div_ceil(2),
                    2.0 * g.pixel_mm,
                    nc,
                    g.voxel_mm * g.n as f64 / nc as f64,
                    g.diameter_mm,
                )
                .ok()
                .map(|gc| Box::new(Projector::new(&gc)))
            })
            .as_deref()
    }

    /// The layout of the voxel-per-bin-or-less projector (`None` where voxels are wider than
    /// bins and are sub-sampled).
    pub(super) fn layout(&self) -> Option<Layout<'_>> {
        (self.sub == 1).then_some(Layout {
            views: &self.views,
            n: self.geom.n,
            bins: self.geom.bins,
            offset: self.offset,
            buf_len: self.buf_len,
            weight: self.weight,
        })
    }

    /// Length of the scratch buffer that [`Projector::forward`] and [`Projector::adjoint`] need.
    pub fn scratch_len(&self) -> usize {
        // Two buffers per view (lower and upper bin shares) and a row of accumulators.
        2 * self.buf_len * self.views.len() + self.geom.n
    }

    /// Sub-sample offsets along one voxel side, in voxel units.
    fn sub_offsets(&self) -> impl Iterator<Item = f64> + '_ {
        let k = self.sub as f64;
        (0..self.sub).map(move |i| (i as f64 + 0.5) / k - 0.5)
    }

    /// `sino = A·x` over the voxels of `support`: `x` is the row-major `n × n` slice (Δρ,
    /// kg/m³), `sino` the row-major `(views, bins)` projections (kg/m³·mm); `scratch` has
    /// [`Projector::scratch_len`] elements.
    pub fn forward(&self, x: &[f32], support: &Support, sino: &mut [f32], scratch: &mut [f64]) {
        self.forward_views(0..self.views.len(), x, support, sino, scratch)
    }

    /// [`Projector::forward`] for the views `range` only: `sino` holds `range.len()` rows.
    pub fn forward_views(
        &self,
        range: std::ops::Range<usize>,
        x: &[f32],
        support: &Support,
        sino: &mut [f32],
        scratch: &mut [f64],
    ) {
        let (n, bins, len) = (self.geom.n, self.geom.bins, self.buf_len);
        let views = &self.views[range];
        let nv = views.len();
        debug_assert_eq!(x.len(), n * n);
        debug_assert_eq!(sino.len(), nv * bins);
        if let Some(lay) = self.layout() {
            return super::lanes::forward_interleaved::<1>(&lay, views, x, support, sino, scratch);
        }
        let buf = &mut scratch[..nv * len];
        buf.fill(0.0);
        // Each voxel is read once and scattered to every view (independent bins, so the adds
        // of different views overlap in the pipeline).
        let mut fr = vec![0.0f64; nv];
        for oy in self.sub_offsets() {
            for ox in self.sub_offsets() {
                for &(iy, a, b) in support.runs() {
                    let row = &x[iy as usize * n..][..n];
                    for (k, v) in views.iter().enumerate() {
                        fr[k] = v.f00 + ox * v.df_dx + (oy + iy as f64) * v.df_dy + (k * len) as f64;
                    }
                    for (ix, &val) in row.iter().enumerate().take(b as usize).skip(a as usize) {
                        let m = val as f64;
                        if m == 0.0 {
                            continue;
                        }
                        for (k, v) in views.iter().enumerate() {
                            let f = fr[k] + ix as f64 * v.df_dx;
                            let i = f as i32 as usize;
                            let w1 = f - i as f64;
                            buf[i] += (1.0 - w1) * m;
                            buf[i + 1] += w1 * m;
                        }
                    }
                }
            }
        }
        for k in 0..nv {
            for (s, &bv) in sino[k * bins..][..bins].iter_mut().zip(&buf[k * len + self.offset..]) {
                *s = (bv * self.weight) as f32;
            }
        }
    }

    /// `x = Aᵀ·sino` on the voxels of `support` (other voxels of `x` are left untouched).
    pub fn adjoint(&self, sino: &[f32], support: &Support, x: &mut [f32], scratch: &mut [f64]) {
        self.adjoint_views(0..self.views.len(), sino, support, x, scratch)
    }

    /// [`Projector::adjoint`] of the views `range` only: `sino` holds `range.len()` rows.
    pub fn adjoint_views(
        &self,
        range: std::ops::Range<usize>,
        sino: &[f32],
        support: &Support,
        x: &mut [f32],
        scratch: &mut [f64],
    ) {
        let (n, bins, len) = (self.geom.n, self.geom.bins, self.buf_len);
        let views = &self.views[range];
        let nv = views.len();
        debug_assert_eq!(x.len(), n * n);
        {
            let buf = &mut scratch[..nv * len];
            buf.fill(0.0);
            for k in 0..nv {
                for (b, &s) in buf[k * len + self.offset..].iter_mut().zip(&sino[k * bins..][..bins]) {
                    *b = s as f64 * self.weight;
                }
            }
        }
        support.for_each(|p| x[p] = 0.0);
        if self.sub == 1 {
            let (buf, acc) = scratch.split_at_mut(nv * len);
            gather_dispatch(views, buf, len, x, n, support, &mut acc[..n]);
            return;
        }
        let buf = &scratch[..nv * len];
        let mut fr = vec![0.0f64; nv];
        for oy in self.sub_offsets() {
            for ox in self.sub_offsets() {
                for &(iy, a, b) in support.runs() {
                    let row = &mut x[iy as usize * n..][..n];
                    for (k, v) in views.iter().enumerate() {
                        fr[k] = v.f00 + ox * v.df_dx + (oy + iy as f64) * v.df_dy + (k * len) as f64;
                    }
                    for (ix, out) in row.iter_mut().enumerate().take(b as usize).skip(a as usize) {
                        // All views summed in a register, one store per voxel.
                        let mut acc = 0.0f64;
                        for (k, v) in views.iter().enumerate() {
                            let f = fr[k] + ix as f64 * v.df_dx;
                            let i = f as i32 as usize;
                            let w1 = f - i as f64;
                            acc += (1.0 - w1) * buf[i] + w1 * buf[i + 1];
                        }
                        *out += acc as f32;
                    }
                }
            }
        }
    }

    /// Convenience: `A·x` of a whole slice over the disc, as a new `(views, bins)` array.
    pub fn project(&self, x: ndarray::ArrayView2<f32>) -> ndarray::Array2<f32> {
        let x = x.as_standard_layout();
        let mut out = ndarray::Array2::zeros((self.views.len(), self.geom.bins));
        let mut scratch = vec![0.0; self.scratch_len()];
        self.forward(
            x.as_slice().expect("standard"),
            &self.disc,
            out.as_slice_mut().expect("own"),
            &mut scratch,
        );
        out
    }

    /// Convenience: `Aᵀ·sino` over the disc, as a new `(n, n)` array.
    pub fn back_project(&self, sino: ndarray::ArrayView2<f32>) -> ndarray::Array2<f32> {
        let s = sino.as_standard_layout();
        let n = self.geom.n;
        let mut out = ndarray::Array2::zeros((n, n));
        let mut scratch = vec![0.0; self.scratch_len()];
        self.adjoint(
            s.as_slice().expect("standard"),
            &self.disc,
            out.as_slice_mut().expect("own"),
            &mut scratch,
        );
        out
    }
}

/// Views handled together in one pass over the voxels: enough independent scatter chains to
/// hide the latency of adding into a bin that the previous voxel has just written (five: 10 %
/// faster than three on the nine views of the wedge-filled geometry, `tomo_speed proj`).
pub(super) const GROUP: usize = 5;

/// Fractional buffer positions `f = f0 + ix·df_dx` of `G` views along row `iy` (no sub-samples):
/// the same arithmetic in the scatter of [`super::lanes`] and in [`gather_row`], so `A` and
/// `Aᵀ` share weights.
#[inline(always)]
pub(super) fn row_start<const G: usize>(views: &[View], iy: u32) -> ([f64; G], [f64; G]) {
    (
        std::array::from_fn(|g| views[g].f00 + iy as f64 * views[g].df_dy),
        std::array::from_fn(|g| views[g].df_dx),
    )
}

/// Bin position of a voxel: integer part and fraction of `f` (`f` is at least 2 and below
/// `last`: the work buffer covers every voxel of the disc with a margin of two bins).
#[inline(always)]
pub(super) fn split(f: f64, last: usize) -> (usize, f64) {
    debug_assert!(f >= 0.0 && f < last as f64 + 1.0, "f = {f}");
    // SAFETY: f is finite and within [0, last + 1) (buffer set-up, `Projector::new`), so it
    // fits an i32; the min keeps every index in bounds even so.
    let i = (unsafe { f.to_int_unchecked::<i32>() } as usize).min(last);
    (i, f - i as f64)
}

/// Back projection of one view (`buf`: its `len` values) along the voxels `a..e` of a row,
/// added into `acc` (indexed by column): one independent gather per voxel, which vectorises.
#[inline(always)]
fn gather_row(buf: &[f64], f0: f64, df: f64, a: usize, e: usize, acc: &mut [f64]) {
    let last = buf.len() - 2;
    let acc = &mut acc[a..e];
    for (j, out) in acc.iter_mut().enumerate() {
        let (i, w1) = split(f0 + (a + j) as f64 * df, last);
        let (p0, p1) = (buf[i], buf[i + 1]);
        *out += p0 + w1 * (p1 - p0);
    }
}

/// Adds the back projection of `views` (`bufs`: one run of `len` per view) into the support of
/// `x`, row by row (`acc`: a row of f64 accumulators, at least `n` long), each view's row by
/// `row_kernel` ([`gather_row`] or its AVX2 twin).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather_rows_by(
    views: &[View],
    bufs: &[f64],
    len: usize,
    x: &mut [f32],
    n: usize,
    support: &Support,
    acc: &mut [f64],
    row_kernel: impl Fn(&[f64], f64, f64, usize, usize, &mut [f64]),
) {
    for &(iy, a, e) in support.runs() {
        let (a, e) = (a as usize, e as usize);
        acc[a..e].fill(0.0);
        for (v, buf) in views.iter().zip(bufs.chunks_exact(len)) {
            let (f0, df) = row_start::<1>(std::slice::from_ref(v), iy);
            row_kernel(buf, f0[0], df[0], a, e, acc);
        }
        let row = &mut x[iy as usize * n..][..n];
        for (o, &s) in row[a..e].iter_mut().zip(&acc[a..e]) {
            *o += s as f32;
        }
    }
}

/// [`gather_row`] with AVX2 gathers, four voxels at a time: the same arithmetic in the same
/// order (a product then a sum, truncation to the bin), so the same result to the last bit.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gather_row_avx2(buf: &[f64], f0: f64, df: f64, a: usize, e: usize, acc: &mut [f64]) {
    use std::arch::x86_64::*;
    debug_assert!(e <= acc.len() && buf.len() >= 2 && buf.len() < i32::MAX as usize);
    let last = buf.len() - 2;
    let (vf0, vdf) = (_mm256_set1_pd(f0), _mm256_set1_pd(df));
    let step = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
    let vlast = _mm_set1_epi32(last as i32);
    let mut j = a;
    while j + 4 <= e {
        let xf = _mm256_add_pd(_mm256_set1_pd(j as f64), step);
        let f = _mm256_add_pd(vf0, _mm256_mul_pd(xf, vdf));
        // f ≥ 0 (buffer set-up): truncation is the floor of `split`.
        let i = _mm_min_epi32(_mm256_cvttpd_epi32(f), vlast);
        let w1 = _mm256_sub_pd(f, _mm256_cvtepi32_pd(i));
        // SAFETY: 0 ≤ i ≤ last, so i and i + 1 index `buf`; j + 3 < e ≤ acc.len().
        let p0 = _mm256_i32gather_pd::<8>(buf.as_ptr(), i);
        let p1 = _mm256_i32gather_pd::<8>(buf.as_ptr().add(1), i);
        let v = _mm256_add_pd(p0, _mm256_mul_pd(w1, _mm256_sub_pd(p1, p0)));
        let o = acc.as_mut_ptr().add(j);
        _mm256_storeu_pd(o, _mm256_add_pd(_mm256_loadu_pd(o), v));
        j += 4;
    }
    gather_row(buf, f0, df, j, e, acc);
}

/// [`gather_rows_by`] with [`gather_row_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gather_rows_avx2(
    views: &[View],
    bufs: &[f64],
    len: usize,
    x: &mut [f32],
    n: usize,
    support: &Support,
    acc: &mut [f64],
) {
    gather_rows_by(views, bufs, len, x, n, support, acc, |buf, f0, df, a, e, acc| {
        // SAFETY: AVX2 is enabled on this function, which only runs where it was detected.
        unsafe { gather_row_avx2(buf, f0, df, a, e, acc) }
    })
}

/// [`gather_rows_by`] on the best instruction set this processor has.
fn gather_dispatch(
    views: &[View],
    bufs: &[f64],
    len: usize,
    x: &mut [f32],
    n: usize,
    support: &Support,
    acc: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the features were detected on this processor.
        return unsafe { gather_rows_avx2(views, bufs, len, x, n, support, acc) };
    }
    gather_rows_by(views, bufs, len, x, n, support, acc, gather_row)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tomo::phantom::{Blob, Phantom};

    fn six_views(n: usize, bins: usize, d: f64) -> Geometry {
        let angles = vec![40.0, 60.0, 80.0, 100.0, 120.0, 140.0];
        Geometry::new(angles, bins, d / bins as f64, n, d / n as f64, d).unwrap()
    }

    /// Tiny deterministic generator for test data.
    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) as f32
    }

    #[test]
    fn adjoint_matches_forward() {
        // ⟨Ax, y⟩ = ⟨x, Aᵀy⟩ for voxels narrower, equal and wider than bins (sub-sampling).
        for (n, bins) in [(64, 80), (80, 80), (96, 40)] {
            let g = six_views(n, bins, 60.0);
            let p = Projector::new(&g);
            let mut seed = 7;
            let x: Vec<f32> =
                (0..n * n).map(|i| if g.in_disc(i / n, i % n) { lcg(&mut seed) } else { 0.0 }).collect();
            let y: Vec<f32> = (0..g.views() * bins).map(|_| lcg(&mut seed)).collect();
            let mut ax = vec![0.0; y.len()];
            let mut aty = vec![0.0; x.len()];
            let mut s = vec![0.0; p.scratch_len()];
            p.forward(&x, p.disc(), &mut ax, &mut s);
            p.adjoint(&y, p.disc(), &mut aty, &mut s);
            let lhs: f64 = ax.iter().zip(&y).map(|(a, b)| *a as f64 * *b as f64).sum();
            let rhs: f64 = x.iter().zip(&aty).map(|(a, b)| *a as f64 * *b as f64).sum();
            let scale: f64 = ax.iter().map(|a| (*a as f64).abs()).sum::<f64>() * 0.5;
            assert!((lhs - rhs).abs() <= 1e-6 * lhs.abs().max(scale), "n={n} bins={bins}: {lhs} vs {rhs}");
        }
    }

    #[test]
    fn vector_adjoint_equals_scalar_adjoint() {
        // The AVX2 back projection (where the processor has it) and the portable loop give the
        // same bits, on rows of every length (vector body and scalar tail).
        let g = six_views(75, 75, 60.0);
        let p = Projector::new(&g);
        let len = p.buf_len;
        let mut seed = 3;
        let bufs: Vec<f64> = (0..g.views() * len).map(|_| lcg(&mut seed) as f64).collect();
        let (mut a, mut b) = (vec![0.0f32; 75 * 75], vec![0.0f32; 75 * 75]);
        let mut acc = vec![0.0f64; 75];
        gather_rows_by(&p.views, &bufs, len, &mut a, 75, p.disc(), &mut acc, gather_row);
        gather_dispatch(&p.views, &bufs, len, &mut b, 75, p.disc(), &mut acc);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a.iter().any(|&v| v != 0.0));
    }

    fn rel_l2(a: &ndarray::Array2<f32>, b: &ndarray::Array2<f32>) -> f64 {
        let num: f64 = a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum();
        let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
        (num / den).sqrt()
    }

    #[test]
    fn projections_match_exact_line_integrals() {
        // A disc (area-fraction voxels) and a Gaussian, both off-centre, against their exact
        // chords and Gaussian integrals: within 0.5 % relative L2 per sinogram. The disc's
        // rim (a square-root edge) costs any voxel grid about 0.3·h/R, so R/h = 60 here; voxels
        // equal to and wider than the bins (sub-sampled).
        for bins in [200, 240] {
            let g = six_views(200, bins, 100.0);
            let p = Projector::new(&g);
            for ph in [
                Phantom {
                    blobs: vec![Blob::Disc { x_mm: 6.0, y_mm: -4.0, radius_mm: 30.0, amp_kg_m3: 1.0 }],
                },
                Phantom {
                    blobs: vec![Blob::Gaussian { x_mm: -7.0, y_mm: 4.0, sigma_mm: 6.0, amp_kg_m3: 1.0 }],
                },
            ] {
                let x = ph.sample(&g, 8);
                let got = p.project(x.view()) * 1e-3;
                let want = ph.sinogram_kg_m2(&g);
                let e = rel_l2(&got, &want);
                eprintln!("{ph:?}: relative L2 {e:.2e}");
                assert!(e < 5e-3, "{ph:?}: relative L2 {e}");
            }
        }
    }

    #[test]
    fn projection_of_uniform_disc_is_its_chord() {
        // The whole disc at 1 kg/m³ projects to 2·√(R² − t²) (mm), to within one voxel's
        // area-quantisation at the rim.
        let g = six_views(160, 160, 80.0);
        let p = Projector::new(&g);
        let ph =
            Phantom { blobs: vec![Blob::Disc { x_mm: 0.0, y_mm: 0.0, radius_mm: 30.0, amp_kg_m3: 1.0 }] };
        let got = p.project(ph.sample(&g, 8).view()) * 1e-3;
        let e = rel_l2(&got, &ph.sinogram_kg_m2(&g));
        assert!(e < 5e-3, "{e}");
    }
}
