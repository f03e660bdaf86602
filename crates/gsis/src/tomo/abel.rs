//! Abel inversion for one or two cameras (the paper's roadside rig, Sect. 3.4, assumes an
//! axisymmetric plume): per slice the centre of symmetry is found from the projections'
//! centroids, the two sides of every view and the views are compared (asymmetry), and onion
//! peeling //! (Δρ piecewise linear in r, its Abel transform exact per segment) is fitted to every bin
//! with a curvature (Tikhonov) term whose weight generalised cross-validation picks.
// Dense small linear algebra reads clearest with index loops.
#![allow(clippy::needless_range_loop)]

use ndarray::{Array2, ArrayView2};

use super::geometry::Geometry;
use super::regularised::data_sign;
use crate::tomo::{Error, Result};

/// Parameters of [`reconstruct_two_view`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AbelParams {
    /// Smoothing weight relative to `tr(LᵀL)/tr(DᵀD)`; default: chosen per slice by
    /// generalised cross-validation.
    pub alpha_rel: Option<f64>,
    /// Radial spacing in detector bins (default 1).
    pub dr_bins: Option<usize>,
    /// Largest radius reconstructed, mm (default: where the projections fall below 1 % of
    /// their peak, plus a margin, within the disc).
    pub radius_mm: Option<f64>,
}

impl AbelParams {
    /// Checks every field's range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        Error::check(self.alpha_rel.is_none_or(|a| a.is_finite() && a > 0.0), "alpha_rel", || {
            format!("{:?} is not positive", self.alpha_rel.unwrap_or_default())
        })?;
        Error::check(self.dr_bins.is_none_or(|d| d >= 1), "dr_bins", || "must be at least 1".into())?;
        Error::check(self.radius_mm.is_none_or(|r| r.is_finite() && r > 0.0), "radius_mm", || {
            format!("{:?} is not positive", self.radius_mm.unwrap_or_default())
        })
    }
}

/// An axisymmetric reconstruction.
#[derive(Debug, Clone, PartialEq)]
pub struct AbelResult {
    /// Δρ(r) at `r = i·dr_mm`, kg/m³.
    pub profile_kg_m3: Vec<f64>,
    /// Radial spacing, mm.
    pub dr_mm: f64,
    /// Centre of symmetry (X, Y), mm; with one view only the component along its `t` axis is
    /// known and the other is 0.
    pub centre_mm: [f64; 2],
    /// How far the data is from axisymmetric: `‖p(t_c+s) − p(t_c−s)‖/‖p(t_c+s) + p(t_c−s)‖`
    /// pooled over the views, and with two views also the difference between their profiles
    /// (0 for a perfectly round plume, 1 for no symmetry at all).
    pub asymmetry: f64,
    /// Smoothing weight used, relative.
    pub alpha_rel: f64,
    /// The slice `(n, n)` of `geom`, Δρ in kg/m³, 0 outside the disc.
    pub slice: Array2<f32>,
}

/// Linear interpolation of `row` at fractional index `f`.
fn interp(row: &[f64], f: f64) -> Option<f64> {
    if f < 0.0 || f > (row.len() - 1) as f64 {
        return None;
    }
    let i = (f as usize).min(row.len() - 2);
    let a = f - i as f64;
    Some((1.0 - a) * row[i] + a * row[i + 1])
}

/// Cholesky factor (lower, in place) of the symmetric positive definite `m` (`n × n`).
fn cholesky(mut m: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if !(d > 0.0) {
            return None;
        }
        let d = d.sqrt();
        m[j * n + j] = d;
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = s / d;
        }
    }
    Some(m)
}

/// Solves `L·Lᵀ·x = rhs` with the factor of [`cholesky`].
fn cholesky_solve(l: &[f64], n: usize, rhs: &[f64]) -> Vec<f64> {
    let mut y = rhs.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    y
}

/// Axisymmetric reconstruction from the rows of `sino` (ρ* in kg/m², one or two views, or
/// more; all are combined) of `geom`.
pub fn reconstruct_two_view(sino: ArrayView2<f32>, geom: &Geometry, p: &AbelParams) -> Result<AbelResult> {
    let (nv, bins) = (geom.views(), geom.bins);
    if sino.dim() != (nv, bins) {
        return Err(Error::Shape {
            what: "abel sinogram".into(),
            expected: vec![nv, bins],
            found: sino.shape().to_vec(),
        });
    }
    let dt = geom.pixel_mm;
    let sign = data_sign(sino);
    let rows: Vec<Vec<f64>> =
        sino.outer_iter().map(|r| r.iter().map(|&v| v as f64 * 1e3 * sign).collect::<Vec<f64>>()).collect();
    let n = geom.n;
    let empty = |asym: f64| AbelResult {
        profile_kg_m3: vec![0.0],
        dr_mm: dt,
        centre_mm: [0.0, 0.0],
        asymmetry: asym,
        alpha_rel: 0.0,
        slice: Array2::zeros((n, n)),
    };
    if sign == 0.0 {
        return Ok(empty(0.0));
    }
    // Centre along each view's t: centroid of the part above 5 % of the peak.
    let mut tc = Vec::with_capacity(nv);
    let mut peak_all: f64 = 0.0;
    for row in &rows {
        let peak = row.iter().cloned().fold(0.0, f64::max);
        peak_all = peak_all.max(peak);
        let (mut m0, mut m1) = (0.0, 0.0);
        for (j, &v) in row.iter().enumerate() {
            if v > 0.05 * peak {
                m0 += v;
                m1 += v * geom.bin_t_mm(j);
            }
        }
        tc.push(if m0 > 0.0 { m1 / m0 } else { 0.0 });
    }
    if !(peak_all > 0.0) {
        return Ok(empty(0.0));
    }
    // Centre (X, Y) by least squares from t_c,k = −X sin θ_k + Y cos θ_k.
    let (mut a11, mut a12, mut a22, mut r1, mut r2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, &t) in tc.iter().enumerate() {
        let (s, c) = geom.angles_deg[k].to_radians().sin_cos();
        a11 += s * s;
        a12 += -s * c;
        a22 += c * c;
        r1 += -s * t;
        r2 += c * t;
    }
    let det = a11 * a22 - a12 * a12;
    let centre = if det > 1e-3 * (a11 + a22).powi(2) {
        [(a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det]
    } else {
        // One direction only: the foot point on the (mean) t axis.
        let (s, c) = geom.angles_deg[0].to_radians().sin_cos();
        [-s * tc[0], c * tc[0]]
    };
    // Radial samples s_j = j·Δr with Δr = Δt.
    let step = p.dr_bins.unwrap_or(1).max(1);
    let dr = dt * step as f64;
    let r_disc = 0.5 * geom.diameter_mm;
    let mut m = (r_disc / dr).floor() as usize + 1;
    if let Some(r) = p.radius_mm {
        m = m.min((r / dr).ceil() as usize + 1);
    }
    let mut prof = vec![0.0; m];
    let mut cnt = vec![0.0; m];
    let (mut asym_num, mut asym_den) = (0.0, 0.0);
    let mut per_view: Vec<Vec<f64>> = Vec::new();
    for (k, row) in rows.iter().enumerate() {
        let f0 = tc[k] / dt + (bins as f64 - 1.0) / 2.0;
        let mut pv = vec![f64::NAN; m];
        for j in 0..m {
            let (a, b) = (interp(row, f0 + (j * step) as f64), interp(row, f0 - (j * step) as f64));
            let v = match (a, b) {
                (Some(a), Some(b)) => {
                    asym_num += (a - b) * (a - b);
                    asym_den += (a + b) * (a + b);
                    0.5 * (a + b)
                }
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => continue,
            };
            pv[j] = v;
            prof[j] += v;
            cnt[j] += 1.0;
        }
        per_view.push(pv);
    }
    for k in 1..per_view.len() {
        for j in 0..m {
            let (a, b) = (per_view[0][j], per_view[k][j]);
            if a.is_finite() && b.is_finite() {
                asym_num += (a - b) * (a - b);
                asym_den += (a + b) * (a + b);
            }
        }
    }
    let asymmetry = if asym_den > 0.0 { (asym_num / asym_den).sqrt() } else { 0.0 };
    for j in 0..m {
        if cnt[j] > 0.0 {
            prof[j] /= cnt[j];
        }
    }
    // Radius of interest: beyond the last sample above 1 % of the peak, plus 20 % margin.
    if p.radius_mm.is_none() {
        let pk = prof.iter().cloned().fold(0.0, f64::max);
        let last = prof.iter().rposition(|&v| v > 0.01 * pk).unwrap_or(0);
        m = m.min(((last as f64 * 1.2) as usize + 4).max(8));
        prof.truncate(m);
    }
    // Δρ(r) piecewise linear between nodes r_i = i·Δr (0 from r_m on), fitted to every bin of
    // every view (not only to the symmetrised profile). A ray at distance s from the centre
    // crosses the segment [a, b] of a linear f(r) = c0 + c1·r with the Abel integral
    // c0·I0 + c1·I1, I0 = ∫2r/√(r² − s²) dr = 2√(r² − s²), I1 = ∫2r²/√(r² − s²) dr =
    // r√(r² − s²) + s²·ln(r + √(r² − s²)).
    let seg = |s: f64, a: f64, b: f64| -> (f64, f64) {
        let a = a.max(s);
        if b <= a {
            return (0.0, 0.0);
        }
        let prim = |r: f64| {
            let q = (r * r - s * s).max(0.0).sqrt();
            (2.0 * q, r * q + s * s * (r + q).ln())
        };
        let (pa, pb) = (prim(a), prim(b));
        (pb.0 - pa.0, pb.1 - pa.1)
    };
    let chord = |s: f64, i: usize| -> f64 {
        let r = i as f64 * dr;
        let mut v = 0.0;
        if i > 0 {
            let (i0, i1) = seg(s, r - dr, r);
            v += (i1 - (r - dr) * i0) / dr;
        }
        let (i0, i1) = seg(s, r, r + dr);
        v += ((r + dr) * i0 - i1) / dr;
        v
    };
    let r_max = m as f64 * dr;
    let mut ltl = vec![0.0; m * m];
    let mut ltp = vec![0.0; m];
    let mut ptp = 0.0;
    let mut data_rows = 0usize;
    let mut lrow = vec![0.0; m];
    for (k, row) in rows.iter().enumerate() {
        for (j, &pj) in row.iter().enumerate() {
            let s = (geom.bin_t_mm(j) - tc[k]).abs();
            if s >= r_max {
                continue;
            }
            data_rows += 1;
            let i0 = ((s / dr).floor() as usize).saturating_sub(1).min(m - 1);
            for i in i0..m {
                lrow[i] = chord(s, i);
            }
            for i in i0..m {
                ltp[i] += lrow[i] * pj;
                for i2 in i0..m {
                    ltl[i * m + i2] += lrow[i] * lrow[i2];
                }
            }
            ptp += pj * pj;
        }
    }
    // Second differences (curvature: unlike slopes it leaves a plume's peak and width alone),
    // mirrored at the axis (f₋₁ = f₁) and with f pulled toward 0 beyond the outer ring.
    let mut dtd = vec![0.0; m * m];
    let mut add_row = |taps: &[(usize, f64)]| {
        for &(i, a) in taps {
            for &(k, b) in taps {
                dtd[i * m + k] += a * b;
            }
        }
    };
    for i in 0..m {
        let prev = if i == 0 { 1.min(m - 1) } else { i - 1 };
        if i + 1 < m {
            if prev == i + 1 {
                add_row(&[(i, -2.0), (i + 1, 2.0)]);
            } else {
                add_row(&[(prev, 1.0), (i, -2.0), (i + 1, 1.0)]);
            }
        } else {
            add_row(&[(prev, 1.0), (i, -2.0)]);
        }
    }
    let tr_l: f64 = (0..m).map(|i| ltl[i * m + i]).sum();
    let tr_d: f64 = (0..m).map(|i| dtd[i * m + i]).sum();
    // Returns the solution, its residual and the degrees of freedom it uses,
    // tr((LᵀL + αDᵀD)⁻¹LᵀL).
    let solve = |alpha_rel: f64| -> Option<(Vec<f64>, f64, f64)> {
        let alpha = alpha_rel * tr_l / tr_d;
        let mat: Vec<f64> = ltl.iter().zip(&dtd).map(|(a, d)| a + alpha * d).collect();
        let fac = cholesky(mat, m)?;
        let f = cholesky_solve(&fac, m, &ltp);
        let mut res = ptp;
        for i in 0..m {
            let lf: f64 = (0..m).map(|i2| ltl[i * m + i2] * f[i2]).sum();
            res += f[i] * lf - 2.0 * f[i] * ltp[i];
        }
        let mut dof = 0.0;
        let mut col = vec![0.0; m];
        for i in 0..m {
            for (k, c) in col.iter_mut().enumerate() {
                *c = ltl[k * m + i];
            }
            dof += cholesky_solve(&fac, m, &col)[i];
        }
        Some((f, res.max(0.0).sqrt(), dof))
    };
    let (f, alpha_used) = match p.alpha_rel {
        Some(a) => (solve(a).ok_or_else(|| Error::stage("tomo abel", "singular system"))?.0, a),
        None => {
            // Generalised cross-validation: the weight minimising rows·‖r‖²/(rows − dof)², which
            // needs no noise level and over-smooths less than the discrepancy principle.
            let rows_f = data_rows as f64;
            let mut best: Option<(Vec<f64>, f64, f64)> = None;
            for e in 0..=24 {
                let a = 10f64.powf(-8.0 + 0.5 * e as f64);
                if let Some((f, r, dof)) = solve(a) {
                    let denom = (rows_f - dof).max(1e-9);
                    let gcv = rows_f * r * r / (denom * denom);
                    if best.as_ref().is_none_or(|b| gcv < b.2) {
                        best = Some((f, a, gcv));
                    }
                }
            }
            let (f, a, _) = best.ok_or_else(|| Error::stage("tomo abel", "singular system"))?;
            (f, a)
        }
    };
    let profile: Vec<f64> = f.iter().map(|v| v * sign).collect();
    let slice = Array2::from_shape_fn((n, n), |(iy, ix)| {
        if !geom.in_disc(iy, ix) {
            return 0.0;
        }
        let r =
            ((geom.coord_mm(ix) - centre[0]).powi(2) + (geom.coord_mm(iy) - centre[1]).powi(2)).sqrt() / dr;
        let i = r.floor() as usize;
        if i + 1 >= m {
            return if i < m { profile[i] as f32 } else { 0.0 };
        }
        let a = r - i as f64;
        ((1.0 - a) * profile[i] + a * profile[i + 1]) as f32
    });
    Ok(AbelResult {
        profile_kg_m3: profile,
        dr_mm: dr,
        centre_mm: centre,
        asymmetry,
        alpha_rel: alpha_used,
        slice,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact projection `2∫₀^L f(√(s² + l²)) dl` by Simpson's rule on a fine grid.
    fn project(f: &dyn Fn(f64) -> f64, s: f64) -> f64 {
        let (len, steps) = (40.0, 8000);
        let hl = len / steps as f64;
        let mut acc = 0.0;
        for k in 0..=steps {
            let l = k as f64 * hl;
            let w = if k == 0 || k == steps {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            acc += w * f((s * s + l * l).sqrt());
        }
        2.0 * acc * hl / 3.0
    }

    fn lcg_gauss(seed: &mut u64) -> f64 {
        let mut acc = 0.0;
        for _ in 0..12 {
            *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            acc += (*seed >> 11) as f64 / (1u64 << 53) as f64;
        }
        acc - 6.0
    }

    fn two_views(
        centre: [f64; 2],
        f: &dyn Fn(f64) -> f64,
        noise_rel: f64,
        seed: u64,
    ) -> (Geometry, Array2<f32>) {
        let g = Geometry::new(vec![40.0, 140.0], 320, 0.25, 240, 0.25, 60.0).unwrap();
        let mut sino = Array2::from_shape_fn((2, 320), |(k, j)| {
            let tc = g.t_mm(k, centre[0], centre[1]);
            (1e-3 * project(f, g.bin_t_mm(j) - tc)) as f32
        });
        let peak = sino.iter().cloned().fold(0.0, f32::max) as f64;
        let mut seed = seed;
        sino.mapv_inplace(|v| v + (noise_rel * peak * lcg_gauss(&mut seed)) as f32);
        (g, sino)
    }

    fn profile_error(r: &AbelResult, f: &dyn Fn(f64) -> f64) -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for (i, &v) in r.profile_kg_m3.iter().enumerate() {
            let t = f(i as f64 * r.dr_mm);
            num += (v - t).powi(2) * i.max(1) as f64;
            den += t * t * i.max(1) as f64;
        }
        (num / den).sqrt()
    }

    /// Radius where the profile falls to half its peak (linear between samples), doubled.
    fn half_max_diameter(r: &AbelResult) -> f64 {
        let pk = r.profile_kg_m3.iter().cloned().fold(0.0, f64::max);
        let p = &r.profile_kg_m3;
        let i = p.iter().rposition(|&v| v >= 0.5 * pk).unwrap();
        let a = (p[i] - 0.5 * pk) / (p[i] - p[i + 1]);
        2.0 * (i as f64 + a) * r.dr_mm
    }

    fn gaussian(r: f64) -> f64 {
        0.6 * (-r * r / (2.0 * 6.0 * 6.0)).exp()
    }

    fn top_hat(r: f64) -> f64 {
        0.59 * 0.5 * (1.0 - ((r - 11.0) / 0.6).tanh())
    }

    #[test]
    fn clean_profiles_within_one_percent() {
        // Area-weighted relative L2 of Δρ(r) against the analytic profile, and the centre.
        for (name, f) in [("gaussian", &gaussian as &dyn Fn(f64) -> f64), ("top-hat", &top_hat)] {
            let c = [3.0, -2.0];
            let (g, sino) = two_views(c, f, 0.0, 1);
            let r = reconstruct_two_view(sino.view(), &g, &AbelParams::default()).unwrap();
            let e = profile_error(&r, f);
            eprintln!("{name}: rel L2 {e:.4}, centre {:?}, asymmetry {:.4}", r.centre_mm, r.asymmetry);
            assert!(e < 0.01, "{name}: {e}");
            assert!(
                (r.centre_mm[0] - c[0]).abs() < 0.05 && (r.centre_mm[1] - c[1]).abs() < 0.05,
                "{:?}",
                r.centre_mm
            );
            assert!(r.asymmetry < 0.01, "{}", r.asymmetry);
        }
    }

    #[test]
    fn half_max_diameter_with_noise() {
        // 0.5 % noise (of the peak projection): half-maximum diameter within 1 %.
        let want_g = 2.0 * 6.0 * (2.0 * 2f64.ln()).sqrt();
        for (name, f, want) in
            [("gaussian", &gaussian as &dyn Fn(f64) -> f64, want_g), ("top-hat", &top_hat, 22.0)]
        {
            for seed in [11, 12, 13, 14] {
                let (g, sino) = two_views([-4.0, 5.0], f, 0.005, seed);
                let r = reconstruct_two_view(sino.view(), &g, &AbelParams::default()).unwrap();
                let d = half_max_diameter(&r);
                eprintln!("{name}: half-max diameter {d:.3} mm (want {want:.3}), alpha {:.1e}", r.alpha_rel);
                assert!((d - want).abs() < 0.01 * want, "{name} seed {seed}: {d} vs {want}");
            }
        }
    }

    #[test]
    fn asymmetry_flags_non_round_plumes() {
        // A second, off-axis blob makes the views disagree.
        let g = Geometry::new(vec![40.0, 140.0], 320, 0.25, 240, 0.25, 60.0).unwrap();
        let ph = crate::tomo::phantom::Phantom::two_blobs();
        let sino = ph.sinogram_kg_m2(&g);
        let r = reconstruct_two_view(sino.view(), &g, &AbelParams::default()).unwrap();
        assert!(r.asymmetry > 0.1, "{}", r.asymmetry);
    }
}
