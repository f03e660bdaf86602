//! Discrete harmonic corrections that pin ρ* = 0 on plume-free image edges after the
//! measured-flux solve (the 5-point problem of eq. (2)/(B10), docs/dataset.md section 2, boundary
//! data): subtracting the harmonic function that carries the solution's values on an edge turns
//! that edge's flux condition into ρ* = 0 and leaves every other equation as it was.

use ndarray::Array2;
use rustdct::DctPlanner;

/// `sinh(μx)/sinh(μL)` for `0 ≤ x ≤ L`, written with decaying exponentials (`x/L` at `μ = 0`);
/// `den` is [`sinh_denominator`]`(μ, L)`, the same for every x.
fn sinh_ratio(mu: f64, x: f64, l: f64, den: f64) -> f64 {
    if mu == 0.0 {
        return x / l;
    }
    (-mu * (l - x)).exp() * (1.0 - (-2.0 * mu * x).exp()) / den
}

/// The denominator `1 − e^{−2μL}` of [`sinh_ratio`].
fn sinh_denominator(mu: f64, l: f64) -> f64 {
    1.0 - (-2.0 * mu * l).exp()
}

/// Turns a measured-flux solution into the solution with ρ* = 0 on rows 0 and `H−1` (the
/// nodes of [`super::AxisBc::Dirichlet`]) and the same column data: subtracts the function that
/// is harmonic on rows `1..H−2` under the cell-centred Neumann column stencil and equals `rho`
/// on the two rows. By DCT-II modes `cos(πk(u+½)/W)` along u, each a `sinh` profile in v with
/// `2 cosh μ − 2 = 4 sin²(πk/2W)`; one DCT per edge row and one inverse per row, O(N log N).
pub(crate) fn pin_rows(rho: &mut Array2<f32>) {
    let (h, w) = rho.dim();
    if h < 3 {
        return;
    }
    let plan = DctPlanner::new().plan_dct2(w);
    // Coefficients x_k with e(u) = x_0/2 + Σ_{k≥1} x_k cos(πk(u+½)/W) (rustdct's DCT-III form).
    let coeffs = |v: usize| {
        let mut e: Vec<f64> = rho.row(v).iter().map(|&x| x as f64).collect();
        plan.process_dct2(&mut e);
        e.iter_mut().for_each(|x| *x *= 2.0 / w as f64);
        e
    };
    let (top, bottom) = (coeffs(0), coeffs(h - 1));
    let mu: Vec<f64> = (0..w)
        .map(|k| (1.0 + 2.0 * (std::f64::consts::PI * k as f64 / (2.0 * w as f64)).sin().powi(2)).acosh())
        .collect();
    let l = (h - 1) as f64;
    // A mode's profile falls below e⁻¹⁸ (1.5e-8 of its edge value) beyond 18/μ rows from its
    // edge: skipped there, so only the low modes are evaluated over the whole height.
    let reach: Vec<f64> = mu.iter().map(|&m| if m > 0.0 { 18.0 / m } else { f64::INFINITY }).collect();
    let den: Vec<f64> = mu.iter().map(|&m| sinh_denominator(m, l)).collect();
    let (mut line, mut scratch) = (vec![0.0f64; w], vec![0.0f64; plan.get_scratch_len()]);
    for v in 0..h {
        let x = v as f64;
        for k in 0..w {
            let from_top = if x < reach[k] { top[k] * sinh_ratio(mu[k], l - x, l, den[k]) } else { 0.0 };
            let from_bottom =
                if l - x < reach[k] { bottom[k] * sinh_ratio(mu[k], x, l, den[k]) } else { 0.0 };
            line[k] = from_top + from_bottom;
        }
        plan.process_dct3_with_scratch(&mut line, &mut scratch);
        rho.row_mut(v).iter_mut().zip(&line).for_each(|(r, d)| *r -= *d as f32);
    }
}

/// After [`pin_rows`]: subtracts the function that is harmonic inside, zero on rows 0 and
/// `H−1`, equals `rho` on the first (`left`) or last column and has zero flux through the
/// opposite column (cell-centred mirror), so that column becomes ρ* = 0 too. By sine modes
/// `sin(πkv/(H−1))` in v, each decaying along u as `cosh(μ(W − ½ − x))/cosh(μ(W − ½))` with
/// `2 cosh μ − 2 = 4 sin²(πk/(2(H−1)))`; terms below 1e-7 of their column value are skipped.
pub(crate) fn pin_column(rho: &mut Array2<f32>, left: bool) {
    let (h, w) = rho.dim();
    if h < 3 {
        return;
    }
    let col = if left { 0 } else { w - 1 };
    let l = (h - 1) as f64;
    let modes = h - 2;
    // Sine basis table, row k−1 holds mode k at v = 0..h.
    let basis: Vec<f64> = (1..=modes)
        .flat_map(|k| (0..h).map(move |v| (std::f64::consts::PI * k as f64 * v as f64 / l).sin()))
        .collect();
    let e: Vec<f64> = rho.column(col).iter().map(|&x| x as f64).collect();
    let span = w as f64 - 0.5;
    // Correction by distance x from the pinned column, (w, h) with v contiguous.
    let mut corr = vec![0.0f64; w * h];
    for k in 1..=modes {
        let b = &basis[(k - 1) * h..k * h];
        let a: f64 = 2.0 / l * b.iter().zip(&e).map(|(p, q)| p * q).sum::<f64>();
        let lam = 4.0 * (std::f64::consts::PI * k as f64 / (2.0 * l)).sin().powi(2);
        let mu = (1.0 + 0.5 * lam).acosh();
        for x in 0..w {
            let xf = x as f64;
            let prof =
                ((-mu * xf).exp() + (-mu * (2.0 * span - xf)).exp()) / (1.0 + (-2.0 * mu * span).exp());
            if prof < 1e-7 {
                break;
            }
            let c = a * prof;
            corr[x * h..(x + 1) * h].iter_mut().zip(b).for_each(|(o, p)| *o += c * p);
        }
    }
    for x in 0..w {
        let u = if left { x } else { w - 1 - x };
        for v in 0..h {
            rho[[v, u]] -= corr[x * h + v] as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poisson::{line_integral, BoundaryMode, PoissonParams};
    use ndarray::Array3;

    /// A field whose rows carry data: pinning the rows of the measured-flux solution gives the
    /// fast solver's own Dirichlet-rows solution; pinning a column then zeroes that column.
    #[test]
    fn pinned_rows_are_the_dirichlet_rows_solve() {
        let (h, w) = (37, 53);
        let w_ray = Array3::from_shape_fn((h, w, 2), |(v, u, c)| {
            let (x, y) = (u as f32 * 0.21, v as f32 * 0.17);
            if c == 0 {
                (x + 0.3 * y).sin() + 0.1
            } else {
                (1.3 * y - x).cos() - 0.2
            }
        });
        let solve = |boundary| {
            line_integral(w_ray.view(), 1.0, &PoissonParams { boundary, ..Default::default() }).unwrap()
        };
        let mut pinned = solve(BoundaryMode::MeasuredFlux);
        let dirichlet = solve(BoundaryMode::DirichletRowsMeasuredColumns);
        pin_rows(&mut pinned);
        let scale = dirichlet.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        let diff = pinned.iter().zip(dirichlet.iter()).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(diff < 1e-5 * scale, "pinned rows vs Dirichlet solve: {diff} of {scale}");
        for left in [true, false] {
            let mut p = pinned.clone();
            pin_column(&mut p, left);
            let col = if left { 0 } else { w - 1 };
            let worst = p.column(col).iter().fold(0.0f32, |m, x| m.max(x.abs()));
            assert!(worst < 1e-5 * scale, "pinned column holds {worst}");
            // Still zero on the rows; the correction is harmonic at every node off the pinned
            // column and the rows, the far column with its mirror ghost (zero flux: that
            // column's measured data is kept).
            assert!(p.row(0).iter().chain(p.row(h - 1).iter()).all(|x| x.abs() < 1e-5 * scale));
            let d = &pinned - &p;
            let at = |v: usize, u: isize| d[[v, u.clamp(0, w as isize - 1) as usize]];
            for v in 1..h - 1 {
                for u in 0..w {
                    if u == col {
                        continue;
                    }
                    let ui = u as isize;
                    let lap = at(v, ui - 1) + at(v, ui + 1) + d[[v - 1, u]] + d[[v + 1, u]] - 4.0 * d[[v, u]];
                    assert!(lap.abs() < 1e-5 * scale, "correction not harmonic at ({v}, {u}): {lap}");
                }
            }
        }
    }
}
