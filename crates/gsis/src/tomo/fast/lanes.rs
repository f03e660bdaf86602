//! Several slices solved in lockstep, one per lane: every array holds `LANES` slices
//! interleaved (index `q·LANES + l`), so that the projector finds a voxel's bins and weights
//! once per view for all of them (the geometry is the same for every Z) and moves the lanes'
//! values with one vector load and store.
//!
//! Each lane computes exactly what [`crate::tomo::pdhg::pdhg`] computes for its slice alone: the
//! same operations in the same order, on a support that is the union of the lanes'. A voxel
//! outside a lane's own support holds 0 there and keeps it (its step `τ` is 0), adds nothing
//! to the lane's projections, and its TV dual stays 0 (the gradient of a zero slice is 0).
//! So the results are the single-slice results to the last bit, which a test checks.

use crate::simd::avx2_fn;
use crate::tomo::pdhg::Work;
use crate::tomo::projector::{row_start, split, Layout, Projector, Support, View, GROUP};
use crate::tomo::regularised::TvParams;

/// Slices per lockstep batch: four f64 fill one AVX2 register.
pub(crate) const LANES: usize = 4;

/// Scratch length of [`forward_interleaved`] over [`LANES`] slices and of [`adjoint_lanes`].
fn scratch_len(lay: &Layout) -> usize {
    2 * lay.views.len() * lay.buf_len * LANES
}

/// `sino = A·x` for `L` interleaved slices over `support` (`x`: `n·n·L`, `sino`:
/// `views·bins·L`) by the views `views` of the projector `lay`; `scratch`: `2·views·buf_len·L`.
/// With `L = 1` this is [`Projector::forward`] itself (voxels no wider than bins), so every
/// lane computes what the single slice does: groups of up to five views per pass over the
/// voxels, the shares of the lower and upper bins in two buffers.
#[inline(always)]
pub(in crate::tomo) fn forward_interleaved<const L: usize>(
    lay: &Layout,
    views: &[View],
    x: &[f32],
    support: &Support,
    sino: &mut [f32],
    scratch: &mut [f64],
) {
    let (n, bins, len, nv) = (lay.n, lay.bins, lay.buf_len, views.len());
    let w = len * L;
    let (lo, hi) = scratch[..2 * nv * w].split_at_mut(nv * w);
    lo.fill(0.0);
    hi.fill(0.0);
    for ((vg, lg), hg) in views.chunks(GROUP).zip(lo.chunks_mut(GROUP * w)).zip(hi.chunks_mut(GROUP * w)) {
        match vg.len() {
            5 => scatter_lanes::<5, L>(vg, lg, hg, len, x, n, support),
            4 => scatter_lanes::<4, L>(vg, lg, hg, len, x, n, support),
            3 => scatter_lanes::<3, L>(vg, lg, hg, len, x, n, support),
            2 => scatter_lanes::<2, L>(vg, lg, hg, len, x, n, support),
            _ => scatter_lanes::<1, L>(vg, lg, hg, len, x, n, support),
        }
    }
    let o = lay.offset;
    for k in 0..nv {
        let l = &lo[(k * len + o) * L..][..bins * L];
        let h = &hi[(k * len + o - 1) * L..][..bins * L];
        for ((s, &a), &b) in sino[k * bins * L..][..bins * L].iter_mut().zip(l).zip(h) {
            *s = ((a + b) * lay.weight) as f32;
        }
    }
}

/// The lanes' values of bin `i` of a view's buffer (`len` bins of `L` lanes), `i ≤ len − 2`
/// as [`split`] returns it.
#[inline(always)]
fn bin<const L: usize>(buf: &mut [f64], i: usize) -> &mut [f64; L] {
    assert!(buf.len() >= L);
    debug_assert!(i * L + L <= buf.len());
    // SAFETY: `split` clamps i to `len − 2`, so `i·L + L ≤ (len − 1)·L ≤ buf.len()`; the
    // checked slice here cost 15 % of the projector.
    unsafe { &mut *(buf.as_mut_ptr().add(i * L) as *mut [f64; L]) }
}

/// [`bin`], to read bins `i` and `i + 1`.
#[inline(always)]
fn bin_pair<const L: usize>(buf: &[f64], i: usize) -> (&[f64; L], &[f64; L]) {
    assert!(buf.len() >= 2 * L);
    debug_assert!(i * L + 2 * L <= buf.len());
    // SAFETY: as in `bin`, `i + 1 ≤ len − 1`.
    unsafe {
        let p = buf.as_ptr().add(i * L);
        (&*(p as *const [f64; L]), &*(p.add(L) as *const [f64; L]))
    }
}

/// Forward projection of `G` views over `L` interleaved slices: a voxel's share of bin `i`
/// goes to `lo[i]`, that of bin `i + 1` to `hi[i]` (summed as `lo[j] + hi[j − 1]` afterwards).
/// Two neighbouring voxels of a row often meet the same bin; with one buffer the add into
/// `[i, i + 1]` after a store to `[i − 1, i]` cannot be forwarded and stalls, with two the
/// loads match the stores. The bin and weights are found once per voxel and view for all lanes.
#[inline(always)]
fn scatter_lanes<const G: usize, const L: usize>(
    views: &[View],
    lo: &mut [f64],
    hi: &mut [f64],
    len: usize,
    x: &[f32],
    n: usize,
    support: &Support,
) {
    let w = len * L;
    let mut il = lo.chunks_exact_mut(w);
    let mut ih = hi.chunks_exact_mut(w);
    let bl: [&mut [f64]; G] = std::array::from_fn(|_| il.next().expect("G buffers"));
    let bh: [&mut [f64]; G] = std::array::from_fn(|_| ih.next().expect("G buffers"));
    let last = len - 2;
    for &(iy, a, e) in support.runs() {
        let row = &x[iy as usize * n * L..][..n * L];
        let (f0, df) = row_start::<G>(views, iy);
        for ix in a as usize..e as usize {
            let m: [f64; L] = std::array::from_fn(|l| row[ix * L + l] as f64);
            let xf = ix as f64;
            for g in 0..G {
                let (i, w1) = split(f0[g] + xf * df[g], last);
                // Whole lanes read and written at once (one vector each).
                let c1: [f64; L] = std::array::from_fn(|j| w1 * m[j]);
                let l = bin::<L>(bl[g], i);
                *l = std::array::from_fn(|j| l[j] + (m[j] - c1[j]));
                let h = bin::<L>(bh[g], i);
                *h = std::array::from_fn(|j| h[j] + c1[j]);
            }
        }
    }
}

/// `x = Aᵀ·sino` for `LANES` interleaved slices on `support` (other voxels untouched), the
/// arithmetic of [`Projector::adjoint`] in every lane.
#[inline(always)]
fn adjoint_lanes(lay: &Layout, sino: &[f32], support: &Support, x: &mut [f32], scratch: &mut [f64]) {
    let (n, bins, len, nv, o) = (lay.n, lay.bins, lay.buf_len, lay.views.len(), lay.offset);
    let buf = &mut scratch[..nv * len * LANES];
    buf.fill(0.0);
    for k in 0..nv {
        let dst = &mut buf[(k * len + o) * LANES..][..bins * LANES];
        for (b, &s) in dst.iter_mut().zip(&sino[k * bins * LANES..][..bins * LANES]) {
            *b = s as f64 * lay.weight;
        }
    }
    let last = len - 2;
    let mut f0s = vec![0.0f64; nv];
    for &(iy, a, e) in support.runs() {
        let row = &mut x[iy as usize * n * LANES..][..n * LANES];
        for (f0, v) in f0s.iter_mut().zip(lay.views) {
            *f0 = row_start::<1>(std::slice::from_ref(v), iy).0[0];
        }
        for ix in a as usize..e as usize {
            // Views summed in order, as the single-slice gather does (one view after another
            // into a row of accumulators).
            let mut acc = [0.0f64; LANES];
            for ((v, vb), &f0) in lay.views.iter().zip(buf.chunks_exact(len * LANES)).zip(&f0s) {
                let (i, w1) = split(f0 + ix as f64 * v.df_dx, last);
                let (p0, p1) = bin_pair::<LANES>(vb, i);
                for j in 0..LANES {
                    acc[j] += p0[j] + w1 * (p1[j] - p0[j]);
                }
            }
            for (o, &s) in row[ix * LANES..][..LANES].iter_mut().zip(&acc) {
                *o = 0.0 + s as f32;
            }
        }
    }
}

avx2_fn!(fn forward_dispatch(lay: &Layout, views: &[View], x: &[f32], support: &Support, sino: &mut [f32], scratch: &mut [f64]) => forward_interleaved::<LANES>);
avx2_fn!(fn adjoint_dispatch(lay: &Layout, sino: &[f32], support: &Support, x: &mut [f32], scratch: &mut [f64]) => adjoint_lanes);

/// One lane's slice: its support, data (kg/m³·mm, plume positive, `(views, bins)` row-major),
/// its start and result (`n × n`, 0 off the support) and its TV weight λ (kg/m³·mm).
pub(crate) struct Lane<'a> {
    pub(crate) support: &'a Support,
    pub(crate) b: &'a [f32],
    pub(crate) x: &'a mut [f32],
    pub(crate) lambda: f32,
}

/// `v` resized to `len` and set to 0 everywhere, keeping its allocation.
fn zeroed(v: &mut Vec<f32>, len: usize) -> &mut [f32] {
    v.clear();
    v.resize(len, 0.0);
    v
}

/// Whether [`pdhg_lanes`] can run on `proj` (voxels no wider than bins).
pub(crate) fn available(proj: &Projector) -> bool {
    proj.layout().is_some()
}

/// [`crate::tomo::pdhg::pdhg`] with a fixed λ (no discrepancy rule: what a warm-started slice runs)
/// for up to [`LANES`] slices in lockstep, `iterations` at most, each lane stopping where it
/// alone would. `view_w`: each view's data weight.
pub(crate) fn pdhg_lanes(
    proj: &Projector,
    lanes: &mut [Lane],
    iterations: usize,
    p: &TvParams,
    view_w: &[f32],
    work: &mut Work,
) {
    assert!(lanes.len() <= LANES, "at most {LANES} lanes");
    let lay = proj.layout().expect("lanes need voxels no wider than bins");
    let g = proj.geometry();
    let (n, bins) = (g.n, g.bins);
    let m = g.views() * bins;
    let Work { union, x, xbar, b, y, zx, zy, ax, aty, tau, sigma_y, scratch, ones, zeros, .. } = work;
    scratch.resize(scratch_len(&lay).max(scratch.len()), 0.0);
    union.clear();
    union.resize(n * n, false);
    for lane in lanes.iter() {
        lane.support.for_each(|q| union[q] = true);
    }
    let support = Support::from_mask_within(union, proj.disc());
    let gamma = p.tv_scale as f32;
    let col = proj.column_sums();
    // Each lane's preconditioners from its own support: the rows of A over it (the projection
    // of its indicator) and the columns with the TV block; τ = 0 off the support.
    let indicator = zeroed(aty, n * n * LANES);
    let tau = zeroed(tau, n * n * LANES);
    let x = zeroed(x, n * n * LANES);
    let b = zeroed(b, m * LANES);
    for (l, lane) in lanes.iter().enumerate() {
        lane.support.for_each(|q| {
            indicator[q * LANES + l] = 1.0;
            tau[q * LANES + l] = 1.0 / (col[q] + 4.0 * gamma);
        });
        for (q, &v) in lane.x.iter().enumerate() {
            x[q * LANES + l] = v;
        }
        for (j, &v) in lane.b.iter().enumerate() {
            b[j * LANES + l] = v;
        }
    }
    let sigma_y = zeroed(sigma_y, m * LANES);
    forward_dispatch(&lay, lay.views, indicator, &support, sigma_y, scratch);
    sigma_y.iter_mut().for_each(|r| *r = if *r > 1e-6 { 1.0 / *r } else { 0.0 });
    let sigma_z = 1.0 / (2.0 * gamma);
    // Each lane's bound λ/γ of the dual TV field, along a row (index `ix·LANES + l`).
    let bound: [f32; LANES] = std::array::from_fn(|l| lanes.get(l).map_or(1.0, |lane| lane.lambda / gamma));
    let bound_row = zeroed(ones, n * LANES);
    for bq in bound_row.chunks_exact_mut(LANES) {
        bq.copy_from_slice(&bound);
    }
    let zeros = &*zeroed(zeros, n * LANES);
    // TV region: the union's bounding box grown by two voxels (each lane's own region lies
    // within it, and beyond its own the lane's gradient, so its dual, is 0).
    let Some((r0, r1, c0, c1)) = support.bounds_grown(2) else {
        return;
    };
    let reg = Region { n, r0, r1, c0, c1 };
    xbar.clear();
    xbar.extend_from_slice(x);
    let y = zeroed(y, m * LANES);
    let zx = zeroed(zx, n * n * LANES);
    let zy = zeroed(zy, n * n * LANES);
    let ax = zeroed(ax, m * LANES);
    let aty = zeroed(aty, n * n * LANES);
    let mut done = [false; LANES];
    let mut it = 0;
    while it < iterations && !done[..lanes.len()].iter().all(|&d| d) {
        it += 1;
        forward_dispatch(&lay, lay.views, xbar, &support, ax, scratch);
        dual_data_dispatch(y, sigma_y, ax, b, view_w, bins);
        tv_dual_dispatch(xbar, zx, zy, bound_row, reg, sigma_z * gamma);
        adjoint_dispatch(&lay, y, &support, aty, scratch);
        let check = it % 10 == 0;
        let mut f = Fields { x, xbar, zx, zy, tau, aty };
        let (change, norm) = if check {
            primal_dispatch_checked(&mut f, &support, reg, gamma, zeros)
        } else {
            primal_dispatch(&mut f, &support, reg, gamma, zeros)
        };
        if check {
            for l in 0..lanes.len() {
                if !done[l] && norm[l] > 0.0 && (change[l] / norm[l]).sqrt() < p.tolerance {
                    // This lane stops here, as its slice alone would: τ = 0 keeps it.
                    done[l] = true;
                    lanes[l].support.for_each(|q| tau[q * LANES + l] = 0.0);
                }
            }
        }
    }
    for (l, lane) in lanes.iter_mut().enumerate() {
        for (q, v) in lane.x.iter_mut().enumerate() {
            *v = x[q * LANES + l];
        }
    }
}

/// The TV region (rows `r0..r1`, columns `c0..c1` of an `n × n` slice).
#[derive(Clone, Copy)]
struct Region {
    n: usize,
    r0: usize,
    r1: usize,
    c0: usize,
    c1: usize,
}

/// The lanes' primal and dual fields and the step's constants, `n·n·LANES` each.
struct Fields<'a> {
    x: &'a mut [f32],
    xbar: &'a mut [f32],
    zx: &'a mut [f32],
    zy: &'a mut [f32],
    tau: &'a [f32],
    aty: &'a [f32],
}

/// The dual step of the data term, view by view with its weight `view_w` (0: the view is
/// left out), as [`crate::tomo::pdhg::pdhg`] does it per slice.
#[inline(always)]
fn dual_data(y: &mut [f32], sigma_y: &[f32], ax: &[f32], b: &[f32], view_w: &[f32], bins: usize) {
    let w_rows = bins * LANES;
    for (k, &w) in view_w.iter().enumerate() {
        let rows = k * w_rows..(k + 1) * w_rows;
        let yk = &mut y[rows.clone()];
        if w > 0.0 {
            let (sk, ak, bk) = (&sigma_y[rows.clone()], &ax[rows.clone()], &b[rows]);
            for (((yj, &sj), &aj), &bj) in yk.iter_mut().zip(sk).zip(ak).zip(bk) {
                *yj = (*yj + sj * (aj - bj)) / (1.0 + sj / w);
            }
        } else {
            yk.fill(0.0);
        }
    }
}

/// The dual TV step over the region: `z ← proj_{|z| ≤ λ/γ}(z + σγ·∇x̄)`, the gradient 0 across
/// the region's last column and row (`bound_row`: λ/γ per lane along a row).
#[inline(always)]
fn tv_dual(xbar: &[f32], zx: &mut [f32], zy: &mut [f32], bound_row: &[f32], reg: Region, sg: f32) {
    let Region { n, r0, r1, c0, c1 } = reg;
    let shrink = |zxq: &mut f32, zyq: &mut f32, gx: f32, gy: f32, bound: f32| {
        let ux = *zxq + sg * gx;
        let uy = *zyq + sg * gy;
        let norm = (ux * ux + uy * uy).sqrt();
        let s = if norm > bound { bound / norm } else { 1.0 };
        *zxq = ux * s;
        *zyq = uy * s;
    };
    for iy in r0..r1 {
        let (s, e) = ((iy * n + c0) * LANES, (iy * n + c1) * LANES);
        let down = if iy + 1 < r1 { n * LANES } else { 0 };
        let (xq, xd) = (&xbar[s..e], &xbar[s + down..e + down]);
        let (zxr, zyr, br) = (&mut zx[s..e], &mut zy[s..e], &bound_row[c0 * LANES..c1 * LANES]);
        // Columns with a right neighbour in the region, then the last (no gradient across it).
        let inner = e - s - LANES;
        let xr = &xbar[s + LANES..e];
        let (zx_in, zx_last) = zxr.split_at_mut(inner);
        let (zy_in, zy_last) = zyr.split_at_mut(inner);
        for ((((zxj, zyj), (&xj, &xrj)), &xdj), &bj) in
            zx_in.iter_mut().zip(zy_in.iter_mut()).zip(xq.iter().zip(xr)).zip(xd).zip(br)
        {
            let gy = if down > 0 { xdj - xj } else { 0.0 };
            shrink(zxj, zyj, xrj - xj, gy, bj);
        }
        let tail = xq[inner..].iter().zip(&xd[inner..]).zip(&br[inner..]);
        for ((zxj, zyj), ((&xj, &xdj), &bj)) in zx_last.iter_mut().zip(zy_last.iter_mut()).zip(tail) {
            let gy = if down > 0 { xdj - xj } else { 0.0 };
            shrink(zxj, zyj, 0.0, gy, bj);
        }
    }
}

/// The primal step on the union of the supports, `x ← max(0, x − τ(Aᵀy − γ·div z))` where
/// `τ > 0` (a lane's own support; elsewhere the voxel keeps its value), `x̄ = 2x − x_old`, with
/// `−div z` summed in the single-slice order. With `CHECK`, each lane's `‖Δx‖²` and `‖x‖²`.
#[inline(always)]
fn primal<const CHECK: bool>(
    f: &mut Fields,
    support: &Support,
    reg: Region,
    gamma: f32,
    zeros: &[f32],
) -> ([f64; LANES], [f64; LANES]) {
    let n = reg.n;
    let mut change = [0.0f64; LANES];
    let mut norm = [0.0f64; LANES];
    for &(iy, a, bb) in support.runs() {
        let (iy, a, bb) = (iy as usize, a as usize, bb as usize);
        let (s, e) = ((iy * n + a) * LANES, (iy * n + bb) * LANES);
        let len = e - s;
        let (x, xbar) = (&mut f.x[s..e], &mut f.xbar[s..e]);
        let (tau, aty, zx, zy) = (&f.tau[s..e], &f.aty[s..e], &f.zx[s..e], &f.zy[s..e]);
        // The row above's dual field (0 above the region's first row), and the left
        // neighbour's (none at the grid's edge: the single-slice sum then lacks that term).
        let up = if iy > reg.r0 { &f.zy[s - n * LANES..e - n * LANES] } else { &zeros[..len] };
        let first = if a == 0 { LANES } else { 0 };
        let left = &f.zx[s + first - LANES..e - LANES];
        let step = |j: usize, div: f32, x: &mut [f32], xbar: &mut [f32]| {
            let (t, old) = (tau[j], x[j]);
            let new = (old - t * (aty[j] - gamma * div)).max(0.0);
            let on = t > 0.0;
            x[j] = if on { new } else { old };
            xbar[j] = if on { 2.0 * new - old } else { xbar[j] };
            old
        };
        for j in 0..first {
            let old = step(j, zx[j] + zy[j] - up[j], x, xbar);
            if CHECK {
                change[j] += ((x[j] - old) as f64).powi(2);
                norm[j] += (x[j] as f64).powi(2);
            }
        }
        let (x, xbar) = (&mut x[..len], &mut xbar[..len]);
        let (zx, zy, up, left) = (&zx[..len], &zy[..len], &up[..len], &left[..len - first]);
        for j in first..len {
            let old = step(j, zx[j] - left[j - first] + zy[j] - up[j], x, xbar);
            if CHECK {
                // Off the support new = old = 0: the sums gain exact zeros.
                change[j % LANES] += ((x[j] - old) as f64).powi(2);
                norm[j % LANES] += (x[j] as f64).powi(2);
            }
        }
    }
    (change, norm)
}

avx2_fn!(fn dual_data_dispatch(y: &mut [f32], sigma_y: &[f32], ax: &[f32], b: &[f32], view_w: &[f32], bins: usize) => dual_data);
avx2_fn!(fn tv_dual_dispatch(xbar: &[f32], zx: &mut [f32], zy: &mut [f32], bound_row: &[f32], reg: Region, sg: f32) => tv_dual);
avx2_fn!(fn primal_dispatch(f: &mut Fields, support: &Support, reg: Region, gamma: f32, zeros: &[f32]) -> ([f64; LANES], [f64; LANES]) => primal::<false>);
avx2_fn!(fn primal_dispatch_checked(f: &mut Fields, support: &Support, reg: Region, gamma: f32, zeros: &[f32]) -> ([f64; LANES], [f64; LANES]) => primal::<true>);
