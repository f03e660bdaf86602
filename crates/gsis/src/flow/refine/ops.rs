//! The linear operators of the refinement's normal equations on flat row-major `(h, w)` fields
//! (f64 for the potential, f32 for the conjugate-gradient vectors): the central-difference gradient `D` (one-sided on the first and last row/column),
//! its exact adjoint `Dᵀ`, the 5-point Neumann Laplacian `L`, and the fused Gauss–Newton
//! operator `A = Dᵀ G D + λ L W L` (`G` the per-pixel 2×2 texture tensor, `W` the prior weight).

use rayon::prelude::*;
use rustfft::num_traits::Float;

/// The element types: f32 (CG vectors) and f64 (the potential).
pub(crate) trait Real: Float + Send + Sync + std::iter::Sum + 'static {
    /// ½.
    const HALF: Self;
    /// 4.
    const FOUR: Self;
}
impl Real for f32 {
    const HALF: Self = 0.5;
    const FOUR: Self = 4.0;
}
impl Real for f64 {
    const HALF: Self = 0.5;
    const FOUR: Self = 4.0;
}

/// Rows per parallel task: small images stay on one thread.
const MIN_ROWS: usize = 16;

/// `D` along one line at index `i` of `n`: `(x[i+1] − x[i−1])/2` inside, one-sided at the ends.
#[inline(always)]
fn diff<T: Real>(x: &[T], i: usize, n: usize) -> T {
    if i == 0 {
        x[1] - x[0]
    } else if i == n - 1 {
        x[n - 1] - x[n - 2]
    } else {
        T::HALF * (x[i + 1] - x[i - 1])
    }
}

/// Gradient `(d/du, d/dv)` of `x` at `(v, u)`.
#[inline(always)]
pub(crate) fn grad_at<T: Real>(x: &[T], w: usize, h: usize, v: usize, u: usize) -> (T, T) {
    let row = &x[v * w..(v + 1) * w];
    let du = diff(row, u, w);
    let dv = if v == 0 {
        x[w + u] - x[u]
    } else if v == h - 1 {
        x[v * w + u] - x[(v - 1) * w + u]
    } else {
        T::HALF * (x[(v + 1) * w + u] - x[(v - 1) * w + u])
    };
    (du, dv)
}

/// The rows `(up, cur, down)` of `x` and the factor `s` with which row `v` of `d/dv` is
/// `s·(down − up)`, as [`grad_at`] takes it: central inside (`s = ½`), one-sided on the first
/// and last row (`s = 1`, which leaves the difference's bits as they are).
#[inline(always)]
pub(crate) fn dv_rows<T: Real>(x: &[T], w: usize, h: usize, v: usize) -> (&[T], &[T], &[T], T) {
    let row = |r: usize| &x[r * w..(r + 1) * w];
    if v == 0 {
        (row(0), row(0), row(1), T::one())
    } else if v == h - 1 {
        (row(h - 2), row(h - 1), row(h - 1), T::one())
    } else {
        (row(v - 1), row(v), row(v + 1), T::HALF)
    }
}

/// Coefficients of `Dᵀ` along a line of `n ≥ 4`: `(Dᵀ a)[i] = c₋·a[i−1] + c₀·a[i] + c₊·a[i+1]`.
/// Row `s` of `D` is `(−½, 0, ½)` inside, `(−1, 1)` at `s = 0` and `(−1, 1)` at `s = n−1`.
#[inline(always)]
fn dt_coeffs<T: Real>(i: usize, n: usize) -> (T, T, T) {
    let c = |x: f64| T::from(x).expect("small constant");
    // From a[i−1] (row i−1 reaches forward to i), a[i] (the one-sided rows), a[i+1].
    let cm = if i == 0 {
        0.0
    } else if i == 1 {
        1.0
    } else {
        0.5
    };
    let c0 = if i == 0 {
        -1.0
    } else if i == n - 1 {
        1.0
    } else {
        0.0
    };
    let cp = if i == n - 1 {
        0.0
    } else if i == n - 2 {
        -1.0
    } else {
        -0.5
    };
    (c(cm), c(c0), c(cp))
}

/// `o += Dᵀ a_u` on one row: `a` holds the row's `a_u` values.
#[inline(always)]
fn add_dt_u<T: Real>(a: &[T], o: &mut [T]) {
    let n = a.len();
    for i in [0, 1, n - 2, n - 1] {
        let (cm, c0, cp) = dt_coeffs::<T>(i, n);
        let am = if i > 0 { a[i - 1] } else { T::zero() };
        let ap = if i + 1 < n { a[i + 1] } else { T::zero() };
        o[i] = o[i] + cm * am + c0 * a[i] + cp * ap;
    }
    for i in 2..n - 2 {
        o[i] = o[i] + T::HALF * (a[i - 1] - a[i + 1]);
    }
}

/// `out = Dᵀ a` for `a_u`, `a_v` fields (each `(h, w)`).
pub(crate) fn grad_t<T: Real>(au: &[T], av: &[T], out: &mut [T], w: usize, h: usize) {
    out.par_chunks_mut(w).enumerate().with_min_len(MIN_ROWS).for_each(|(v, o)| {
        o.fill(T::zero());
        add_dt_u(&au[v * w..(v + 1) * w], o);
        add_dt_v(av, o, v, w, h);
    });
}

/// `o += Dᵀ a_v` on row `v`.
#[inline(always)]
fn add_dt_v<T: Real>(av: &[T], o: &mut [T], v: usize, w: usize, h: usize) {
    let row = |r: usize| &av[r * w..(r + 1) * w];
    add_dt_v_rows(o, v, h, row(v.saturating_sub(1)), row(v), row((v + 1).min(h - 1)));
}

/// `o += Dᵀ a_v` on row `v` of `h` from the rows `v − 1`, `v`, `v + 1` of `a_v` (those off the
/// grid are not read).
#[inline(always)]
fn add_dt_v_rows<T: Real>(o: &mut [T], v: usize, h: usize, prev: &[T], cur: &[T], next: &[T]) {
    let (cm, c0, cp) = dt_coeffs::<T>(v, h);
    let n = o.len();
    if v > 0 && cm != T::zero() {
        for (x, &a) in o.iter_mut().zip(&prev[..n]) {
            *x = *x + cm * a;
        }
    }
    if c0 != T::zero() {
        for (x, &a) in o.iter_mut().zip(&cur[..n]) {
            *x = *x + c0 * a;
        }
    }
    if v + 1 < h && cp != T::zero() {
        for (x, &a) in o.iter_mut().zip(&next[..n]) {
            *x = *x + cp * a;
        }
    }
}

/// Row `v` of the Neumann 5-point Laplacian of `x` (mirror ghosts: the boundary value repeated).
#[inline(always)]
fn lap_row<T: Real>(x: &[T], o: &mut [T], v: usize, w: usize, h: usize) {
    let row = |r: usize| &x[r * w..(r + 1) * w];
    lap_rows(row(v.saturating_sub(1)), row(v), row((v + 1).min(h - 1)), o);
}

/// One row of the Neumann 5-point Laplacian from the rows above, at and below it (the row
/// itself above the first row and below the last).
#[inline(always)]
fn lap_rows<T: Real>(up: &[T], cur: &[T], down: &[T], o: &mut [T]) {
    let w = o.len();
    let edge = |u: usize, l: T, r: T| l + r + up[u] + down[u] - T::FOUR * cur[u];
    o[0] = edge(0, cur[0], cur[1]);
    o[w - 1] = edge(w - 1, cur[w - 2], cur[w - 1]);
    // Equal-length slices: no bounds checks, so the loop vectorises.
    let m = w - 2;
    let (l, c, r) = (&cur[..m], &cur[1..m + 1], &cur[2..m + 2]);
    let (up, down, o) = (&up[1..m + 1], &down[1..m + 1], &mut o[1..m + 1]);
    for i in 0..m {
        o[i] = l[i] + r[i] + up[i] + down[i] - T::FOUR * c[i];
    }
}

/// `out = L x` (Neumann 5-point Laplacian).
pub(crate) fn laplacian<T: Real>(x: &[T], out: &mut [T], w: usize, h: usize) {
    out.par_chunks_mut(w).enumerate().with_min_len(MIN_ROWS).for_each(|(v, o)| lap_row(x, o, v, w, h));
}

/// The Gauss–Newton operator with its per-step data.
pub(crate) struct Normal<'a> {
    pub w: usize,
    pub h: usize,
    /// Texture tensor per pixel `(g_u², g_u g_v, g_v²)`, three planes of `h·w` one after the other.
    pub gg: &'a [f32],
    /// Prior weight per pixel (Charbonnier of `Δφ`).
    pub weight: &'a [f32],
    /// λ, the prior's strength.
    pub lambda: f64,
}

/// Rows per block of [`Normal::apply`]: a block recomputes the `G D x` and `W L x` rows just
/// outside it (2 of 32), and its ring of rows stays in the first-level cache.
const BLOCK_ROWS: usize = 32;

/// Scratch of the refinement: `a_u`, `a_v` planes (the data term's `g r` before `Dᵀ`) and
/// per block of [`Normal::apply`] a ring of three rows each of `G D x` (u and v) and `W L x`.
pub(crate) struct ApplyScratch {
    pub au: Vec<f32>,
    pub av: Vec<f32>,
    ring: Vec<f32>,
}

impl ApplyScratch {
    pub(crate) fn new(w: usize, h: usize) -> Self {
        let n = w * h;
        ApplyScratch { au: vec![0.0; n], av: vec![0.0; n], ring: vec![0.0; 9 * w * h.div_ceil(BLOCK_ROWS)] }
    }
}

crate::simd::avx2_fn!(
    /// [`Normal::block`] in AVX2 lanes where the CPU has them (the same bits).
    fn normal_block(op: &Normal, x: &[f32], out: &mut [f32], ring: &mut [f32], v0: usize) -> f64 => Normal::block
);

impl Normal<'_> {
    /// `y = A x` and returns `⟨x, A x⟩`, in one sweep: each block of rows computes the rows
    /// of `G D x` and `W L x` as the output rows `Dᵀ(G D x) + λ L (W L x)` come to need them
    /// (a ring of three), so the intermediate fields never leave the cache. Runs with AVX2
    /// where the CPU has it (same arithmetic, wider lanes: the same bits).
    pub(crate) fn apply(&self, x: &[f32], y: &mut [f32], s: &mut ApplyScratch) -> f64 {
        let w = self.w;
        assert!(s.ring.len() >= 9 * w * self.h.div_ceil(BLOCK_ROWS), "scratch for {w}×{}", self.h);
        y.par_chunks_mut(w * BLOCK_ROWS)
            .zip(s.ring.par_chunks_mut(9 * w))
            .enumerate()
            .map(|(b, (out, ring))| normal_block(self, x, out, ring, b * BLOCK_ROWS))
            .sum()
    }

    /// Output rows `v0..` (as many as `out` holds) of [`Self::apply`]; returns their part of
    /// `⟨x, A x⟩`.
    #[inline(always)]
    fn block(&self, x: &[f32], out: &mut [f32], ring: &mut [f32], v0: usize) -> f64 {
        let (w, h) = (self.w, self.h);
        let lambda = self.lambda as f32;
        let (au, rest) = ring.split_at_mut(3 * w);
        let (av, t) = rest.split_at_mut(3 * w);
        let slot = |r: usize| (r % 3) * w..(r % 3 + 1) * w;
        let mut next = v0.saturating_sub(1);
        let mut total = 0.0f64;
        for (i, o) in out.chunks_mut(w).enumerate() {
            let v = v0 + i;
            let (lo, hi) = (v.saturating_sub(1), (v + 1).min(h - 1));
            while next <= hi {
                let k = slot(next);
                self.first_row(x, next, &mut au[k.clone()], &mut av[k.clone()], &mut t[k]);
                next += 1;
            }
            // λ L t first (into o), then Dᵀ a added.
            lap_rows(&t[slot(lo)], &t[slot(v)], &t[slot(hi)], o);
            o.iter_mut().for_each(|x| *x *= lambda);
            add_dt_u(&au[slot(v)], o);
            add_dt_v_rows(o, v, h, &av[slot(lo)], &av[slot(v)], &av[slot(hi)]);
            total += dot_serial(o, &x[v * w..(v + 1) * w]);
        }
        total
    }

    /// Row `v` of `G D x` (`au`, `av`) and of `W L x` (`t`).
    #[inline(always)]
    fn first_row(&self, x: &[f32], v: usize, au: &mut [f32], av: &mut [f32], t: &mut [f32]) {
        let (w, h) = (self.w, self.h);
        let n = w * h;
        let at = |k: usize| &self.gg[k * n + v * w..k * n + (v + 1) * w];
        let (g00, g01, g11) = (at(0), at(1), at(2));
        let (up, cur, down, sv) = dv_rows(x, w, h, v);
        // The two end pixels (one-sided u differences) written out, not through a closure: a
        // closure is compiled apart from this AVX2 caller (without its features) and called,
        // not inlined.
        for (u, du) in [(0, cur[1] - cur[0]), (w - 1, cur[w - 1] - cur[w - 2])] {
            let dv = sv * (down[u] - up[u]);
            au[u] = g00[u] * du + g01[u] * dv;
            av[u] = g01[u] * du + g11[u] * dv;
        }
        {
            // Equal-length slices: no bounds checks, so the loop vectorises.
            let m = w - 2;
            let (l, r) = (&cur[..m], &cur[2..m + 2]);
            let (dn, upr) = (&down[1..m + 1], &up[1..m + 1]);
            let (g00, g01, g11) = (&g00[1..m + 1], &g01[1..m + 1], &g11[1..m + 1]);
            let (au, av) = (&mut au[1..m + 1], &mut av[1..m + 1]);
            for i in 0..m {
                let du = 0.5 * (r[i] - l[i]);
                let dv = sv * (dn[i] - upr[i]);
                au[i] = g00[i] * du + g01[i] * dv;
                av[i] = g01[i] * du + g11[i] * dv;
            }
        }
        lap_row(x, t, v, w, h);
        for (ti, &wi) in t.iter_mut().zip(&self.weight[v * w..(v + 1) * w]) {
            *ti *= wi;
        }
    }
}

/// Elements per parallel task of the conjugate-gradient vector updates.
const CG_CHUNK: usize = 4096;

/// The conjugate-gradient step `x += α q`, `r −= α A q` in one sweep; returns `⟨r, r⟩`.
pub(crate) fn cg_update(x: &mut [f32], r: &mut [f32], q: &[f32], aq: &[f32], alpha: f32) -> f64 {
    x.par_chunks_mut(CG_CHUNK)
        .zip(r.par_chunks_mut(CG_CHUNK))
        .zip(q.par_chunks(CG_CHUNK).zip(aq.par_chunks(CG_CHUNK)))
        .map(|((x, r), (q, aq))| update_chunk_lanes(x, r, q, aq, alpha))
        .sum()
}

crate::simd::avx2_fn!(
    /// [`update_chunk`] in AVX2 lanes where the CPU has them (the same bits).
    fn update_chunk_lanes(x: &mut [f32], r: &mut [f32], q: &[f32], aq: &[f32], alpha: f32) -> f64 => update_chunk
);

crate::simd::avx2_fn!(
    /// [`direction_chunk`] in AVX2 lanes where the CPU has them (the same bits).
    fn direction_chunk_lanes(q: &mut [f32], z: &[f32], beta: f32) => direction_chunk
);

/// The update and `⟨r, r⟩` in the same blocks of 256 and eight lanes as [`dot_serial`] (the
/// same sums, so the same bits), interleaved so that the sum's latency hides behind the update.
#[inline(always)]
fn update_chunk(x: &mut [f32], r: &mut [f32], q: &[f32], aq: &[f32], alpha: f32) -> f64 {
    let mut total = 0.0f64;
    let blocks = x.chunks_mut(256).zip(r.chunks_mut(256)).zip(q.chunks(256).zip(aq.chunks(256)));
    for ((xb, rb), (qb, ab)) in blocks {
        let mut lanes = [0.0f32; 8];
        let m = xb.len() / 8 * 8;
        let (xh, xt) = xb.split_at_mut(m);
        let (rh, rt) = rb.split_at_mut(m);
        let eights = xh.chunks_exact_mut(8).zip(rh.chunks_exact_mut(8));
        for ((xe, re), (qe, ae)) in eights.zip(qb[..m].chunks_exact(8).zip(ab[..m].chunks_exact(8))) {
            for i in 0..8 {
                xe[i] += alpha * qe[i];
                re[i] -= alpha * ae[i];
                lanes[i] += re[i] * re[i];
            }
        }
        for (i, (xi, ri)) in xt.iter_mut().zip(rt.iter_mut()).enumerate() {
            *xi += alpha * qb[m + i];
            *ri -= alpha * ab[m + i];
        }
        let tail: f32 = rt.iter().map(|v| v * v).sum();
        total += lanes.iter().map(|&l| l as f64).sum::<f64>() + tail as f64;
    }
    total
}

/// The new conjugate-gradient direction `q ← z + β q`.
pub(crate) fn cg_direction(q: &mut [f32], z: &[f32], beta: f32) {
    q.par_chunks_mut(CG_CHUNK)
        .zip(z.par_chunks(CG_CHUNK))
        .for_each(|(q, z)| direction_chunk_lanes(q, z, beta));
}

#[inline(always)]
fn direction_chunk(q: &mut [f32], z: &[f32], beta: f32) {
    for (qi, &zi) in q.iter_mut().zip(z) {
        *qi = zi + beta * *qi;
    }
}

/// `⟨a, b⟩` of f32 vectors, accumulated in f64.
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.par_chunks(4096).zip(b.par_chunks(4096)).map(|(x, y)| dot_serial(x, y)).sum()
}

pub(crate) use crate::poisson::fast::neumann32::dot_f32 as dot_serial;

#[cfg(test)]
mod tests {
    use super::*;

    fn field32(n: usize, seed: usize) -> Vec<f32> {
        field(n, seed).into_iter().map(|x| x as f32).collect()
    }

    fn field(n: usize, seed: usize) -> Vec<f64> {
        (0..n).map(|i| (((i * 7919 + seed * 104729) % 1009) as f64 - 504.0) / 97.0).collect()
    }

    /// CG needs the exact adjoint: ⟨D x, a⟩ = ⟨x, Dᵀ a⟩ for arbitrary fields.
    #[test]
    fn gradient_adjoint_is_exact() {
        let (w, h) = (9, 7);
        let x = field(w * h, 1);
        let (au, av) = (field(w * h, 2), field(w * h, 3));
        let mut lhs = 0.0;
        for v in 0..h {
            for u in 0..w {
                let (du, dv) = grad_at(&x, w, h, v, u);
                lhs += du * au[v * w + u] + dv * av[v * w + u];
            }
        }
        let mut y = vec![0.0; w * h];
        grad_t(&au, &av, &mut y, w, h);
        let rhs: f64 = x.iter().zip(&y).map(|(a, b)| a * b).sum();
        assert!((lhs - rhs).abs() < 1e-9 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
    }

    /// The fused operator equals its definition `Dᵀ G D x + λ L W L x` assembled from the
    /// separate pieces, is symmetric (⟨y, A x⟩ = ⟨x, A y⟩), and returns ⟨x, A x⟩.
    #[test]
    fn fused_operator_matches_its_definition() {
        let (w, h) = (11, 8);
        let n = w * h;
        let pairs: Vec<(f32, f32)> =
            (0..n).map(|i| (((i * 13) % 7) as f32 - 3.0, ((i * 5) % 11) as f32 - 5.0)).collect();
        let gg: Vec<f32> = [0usize, 1, 2]
            .iter()
            .flat_map(|&k| pairs.iter().map(move |&(a, b)| [a * a, a * b, b * b][k]))
            .collect();
        let weight: Vec<f32> = (0..n).map(|i| 0.2 + ((i * 3) % 5) as f32 * 0.2).collect();
        let op = Normal { w, h, gg: &gg, weight: &weight, lambda: 0.7 };
        let (x, z) = (field32(n, 4), field32(n, 5));
        let mut s = ApplyScratch::new(w, h);
        let mut ax = vec![0.0; n];
        let xax = op.apply(&x, &mut ax, &mut s);
        // Reference assembly.
        let (mut au, mut av) = (vec![0.0; n], vec![0.0; n]);
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let (du, dv) = grad_at(&x, w, h, v, u);
                let (a, b, c) = (gg[i], gg[n + i], gg[2 * n + i]);
                au[i] = a * du + b * dv;
                av[i] = b * du + c * dv;
            }
        }
        let mut want = vec![0.0; n];
        grad_t(&au, &av, &mut want, w, h);
        let mut l = vec![0.0; n];
        laplacian(&x, &mut l, w, h);
        l.iter_mut().zip(&weight).for_each(|(a, &b)| *a *= b);
        let mut ll = vec![0.0; n];
        laplacian(&l, &mut ll, w, h);
        for i in 0..n {
            let expect = want[i] + 0.7 * ll[i];
            assert!((ax[i] - expect).abs() < 1e-5 * expect.abs().max(1.0), "{i}: {} vs {expect}", ax[i]);
        }
        let d: f64 = x.iter().zip(&ax).map(|(&a, &b)| a as f64 * b as f64).sum();
        assert!((d - xax).abs() < 1e-5 * d.abs().max(1.0));
        let mut az = vec![0.0; n];
        op.apply(&z, &mut az, &mut s);
        let (p, q) = (dot(&z, &ax), dot(&x, &az));
        assert!((p - q).abs() < 1e-5 * p.abs().max(1.0), "{p} vs {q}");
    }
}
