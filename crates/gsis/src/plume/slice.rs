//! One cross-section's plume figures: signed peak, robust noise σ, half-maximum mask with holes
//! filled, diameter and centre (docs/dataset.md section 6; the paper's threshold-and-fill mask of
//! Sect. 2.7 and the diameter of Sect. 3.3.1).

use ndarray::{Array2, ArrayView2};

use crate::geometry::Grid;

/// A slice has a plume when its peak is at least this many robust σ above the noise.
pub const PLUME_SIGMA: f64 = 5.0;

/// Scale from the median absolute deviation to the σ of a normal distribution.
const MAD_TO_SIGMA: f64 = 1.4826;

/// Figures of one cross-section, with the mask kept for beams and pictures.
#[derive(Debug, Clone, PartialEq)]
pub struct SliceFigures {
    /// Disc voxel of largest |Δρ|, signed, kg/m³ (0 for an empty slice).
    pub peak_delta_density_kg_m3: f64,
    /// Robust noise `σ = 1.4826·median|Δρ − median Δρ|` over the disc voxels, kg/m³.
    pub sigma_kg_m3: f64,
    /// Whether `|peak| ≥ 5σ` (and the peak is not 0).
    pub plume: bool,
    /// Voxels in the (filled) mask.
    pub n_mask: usize,
    /// Mask area `N_mask·h²`, mm².
    pub area_mm2: f64,
    /// `2·√(N_mask·h²/π)`, mm (0 for an empty mask).
    pub diameter_mm: f64,
    /// Mean (X, Y) of the mask voxels, mm (`None` for an empty mask).
    pub centre_mm: Option<[f64; 2]>,
    /// `(n, n)` `[iy, ix]`: disc voxels with `sign(peak)·Δρ ≥ frac·|peak|`, holes filled.
    pub mask: Array2<bool>,
    /// `(n, n)` `[iy, ix]`: the voxels the hole filling added (in `mask`, below threshold).
    pub holes: Array2<bool>,
}

/// The integer whose order is [`f64::total_cmp`]'s order of `x` (negative values have all
/// but the sign bit flipped); the map is its own inverse on the bits. Selecting on these keys
/// compares integers, not floats re-ordered at each comparison.
#[inline]
fn order_key(x: f64) -> i64 {
    flip_negative(x.to_bits() as i64)
}

/// The value of an [`order_key`].
#[inline]
fn from_key(k: i64) -> f64 {
    f64::from_bits(flip_negative(k) as u64)
}

/// `b` with all but the sign bit flipped when the sign bit is set.
#[inline]
fn flip_negative(b: i64) -> i64 {
    b ^ ((((b >> 63) as u64) >> 1) as i64)
}

/// Median of the values whose [`order_key`]s are `keys` (mean of the two middle values for an
/// even count); `keys` is reordered.
fn median_of_keys(keys: &mut [i64]) -> f64 {
    let n = keys.len();
    if n == 0 {
        return 0.0;
    }
    let (_, &mut hi, _) = keys.select_nth_unstable(n / 2);
    let hi = from_key(hi);
    if n % 2 == 1 {
        hi
    } else {
        // The lower middle value is the largest of the lower half.
        let lo = keys[..n / 2].iter().map(|&k| from_key(k)).fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

/// Median of `v` (mean of the two middle values for an even count).
#[cfg(test)]
fn median(v: &[f64]) -> f64 {
    median_of_keys(&mut v.iter().map(|&x| order_key(x)).collect::<Vec<_>>())
}

/// Robust σ `1.4826·median|x − median x|` of the values whose [`order_key`]s are `keys`
/// (finite values; `keys` is overwritten).
fn robust_sigma_of_keys(keys: &mut [i64]) -> f64 {
    let m = median_of_keys(keys);
    for k in keys.iter_mut() {
        // A value ≥ 0 is its own key.
        *k = (from_key(*k) - m).abs().to_bits() as i64;
    }
    MAD_TO_SIGMA * median_of_keys(keys)
}

/// Robust σ of the disc voxels: `1.4826·median|x − median x|`.
#[cfg(test)]
fn robust_sigma(values: &[f64]) -> f64 {
    robust_sigma_of_keys(&mut values.iter().map(|&x| order_key(x)).collect::<Vec<_>>())
}

/// Fills the 2-D holes of `mask`: every non-mask voxel that the slice border cannot reach
/// through 4-connected non-mask voxels (so a diagonal chain of mask voxels already closes a
/// ring, as in scipy's `binary_fill_holes`). Returns the voxels added.
///
/// Only the mask's bounding box, grown by one voxel, is searched: every voxel beyond it is
/// outside (a straight line away from the box reaches the border), so the grown box's own edge
/// voxels that are not in the mask are outside too, and any path from the border into the box
/// passes through them. A plume's box is a small part of the slice.
pub fn fill_holes(mask: &mut Array2<bool>) -> Array2<bool> {
    let (ny, nx) = mask.dim();
    let mut holes = Array2::from_elem((ny, nx), false);
    let Some((y0, y1, x0, x1)) = bounding_box(mask.view()) else { return holes };
    // The grown box, clipped to the slice (where it meets the border, the border seeds).
    let (y0, y1, x0, x1) =
        (y0.saturating_sub(1), (y1 + 1).min(ny - 1), x0.saturating_sub(1), (x1 + 1).min(nx - 1));
    let (h, w) = (y1 - y0 + 1, x1 - x0 + 1);
    let inside = |y: usize, x: usize| mask[[y0 + y, x0 + x]];
    let mut outside = vec![false; h * w];
    let mut stack: Vec<(usize, usize)> = Vec::new();
    let mut seed = |y: usize, x: usize, outside: &mut Vec<bool>| {
        if !inside(y, x) && !outside[y * w + x] {
            outside[y * w + x] = true;
            stack.push((y, x));
        }
    };
    for x in 0..w {
        seed(0, x, &mut outside);
        seed(h - 1, x, &mut outside);
    }
    for y in 0..h {
        seed(y, 0, &mut outside);
        seed(y, w - 1, &mut outside);
    }
    while let Some((y, x)) = stack.pop() {
        let mut visit = |y: usize, x: usize| {
            if !inside(y, x) && !outside[y * w + x] {
                outside[y * w + x] = true;
                stack.push((y, x));
            }
        };
        if y > 0 {
            visit(y - 1, x);
        }
        if y + 1 < h {
            visit(y + 1, x);
        }
        if x > 0 {
            visit(y, x - 1);
        }
        if x + 1 < w {
            visit(y, x + 1);
        }
    }
    for y in 0..h {
        for x in 0..w {
            holes[[y0 + y, x0 + x]] = !inside(y, x) && !outside[y * w + x];
        }
    }
    mask.zip_mut_with(&holes, |m, &hole| *m |= hole);
    holes
}

/// Rows `y0..=y1` and columns `x0..=x1` that hold every voxel of `mask` (`None`: none set).
fn bounding_box(mask: ArrayView2<bool>) -> Option<(usize, usize, usize, usize)> {
    let mut b: Option<(usize, usize, usize, usize)> = None;
    for (iy, row) in mask.outer_iter().enumerate() {
        let (Some(first), Some(last)) = (row.iter().position(|&m| m), row.iter().rposition(|&m| m)) else {
            continue;
        };
        b = Some(match b {
            None => (iy, iy, first, last),
            Some((y0, _, x0, x1)) => (y0, iy, x0.min(first), x1.max(last)),
        });
    }
    b
}

/// The plume figures of one Δρ cross-section `(n, n)` `[iy, ix]` (kg/m³) on `grid`, with the
/// mask threshold `frac` of the peak (docs/dataset.md section 6; `frac` = 0.5 by default).
///
/// Voxels outside the disc and non-finite values are ignored. A slice of a shape other than
/// `(n, n)` is read on its own shape with the grid's voxel size.
pub fn slice_figures(slice: ArrayView2<f32>, grid: &Grid, frac: f64) -> SliceFigures {
    let (ny, nx) = slice.dim();
    slice_figures_in(slice, grid, frac, &disc_mask(ny, nx, grid))
}

/// Row-major membership of the `(ny, nx)` voxels in the grid's reconstruction disc, each
/// voxel's test evaluated once (shared by every slice of a volume).
pub(super) fn disc_mask(ny: usize, nx: usize, grid: &Grid) -> Vec<bool> {
    let h = grid.voxel_mm;
    let (cx, cy) = ((nx as f64 - 1.0) / 2.0, (ny as f64 - 1.0) / 2.0);
    let r2 = (0.5 * grid.diameter_mm).powi(2);
    (0..ny)
        .flat_map(|iy| {
            let y = (iy as f64 - cy) * h;
            (0..nx).map(move |ix| {
                let x = (ix as f64 - cx) * h;
                x * x + y * y <= r2
            })
        })
        .collect()
}

/// [`slice_figures`] with the slice's [`disc_mask`] given.
pub(super) fn slice_figures_in(
    slice: ArrayView2<f32>,
    grid: &Grid,
    frac: f64,
    disc: &[bool],
) -> SliceFigures {
    let (ny, nx) = slice.dim();
    debug_assert_eq!(disc.len(), ny * nx);
    let h = grid.voxel_mm;
    let cx = (nx as f64 - 1.0) / 2.0;
    let cy = (ny as f64 - 1.0) / 2.0;
    let values = slice.as_standard_layout();
    let values = values.as_slice().expect("standard layout");

    let mut disc_keys = Vec::with_capacity(nx * ny);
    let mut peak = 0.0f64;
    for (&v, &d) in values.iter().zip(disc) {
        if d && v.is_finite() {
            let v = v as f64;
            disc_keys.push(order_key(v));
            if v.abs() > peak.abs() {
                peak = v;
            }
        }
    }
    let sigma = robust_sigma_of_keys(&mut disc_keys);
    let plume = peak != 0.0 && peak.abs() >= PLUME_SIGMA * sigma;

    let mut mask = vec![false; nx * ny];
    if peak != 0.0 {
        let sign = peak.signum();
        let level = frac * peak.abs();
        for ((m, &v), &d) in mask.iter_mut().zip(values).zip(disc) {
            *m = v.is_finite() && d && sign * v as f64 >= level;
        }
    }
    let mut mask = Array2::from_shape_vec((ny, nx), mask).expect("ny·nx voxels");
    let holes = fill_holes(&mut mask);

    let (mut n_mask, mut sx, mut sy) = (0usize, 0.0f64, 0.0f64);
    for (iy, row) in mask.outer_iter().enumerate() {
        for (ix, _) in row.iter().enumerate().filter(|(_, &m)| m) {
            n_mask += 1;
            sx += (ix as f64 - cx) * h;
            sy += (iy as f64 - cy) * h;
        }
    }
    let area_mm2 = n_mask as f64 * h * h;
    SliceFigures {
        peak_delta_density_kg_m3: peak,
        sigma_kg_m3: sigma,
        plume,
        n_mask,
        area_mm2,
        diameter_mm: 2.0 * (area_mm2 / std::f64::consts::PI).sqrt(),
        centre_mm: (n_mask > 0).then(|| [sx / n_mask as f64, sy / n_mask as f64]),
        mask,
        holes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn grid(n: usize, h: f64) -> Grid {
        Grid { voxel_mm: h, n, diameter_mm: n as f64 * h, z0_mm: 0.0, dz_mm: h, nz: 1 }
    }

    /// Area-fraction (partial volume) image of a disc of radius `r` at `(x0, y0)`, by 8×8
    /// supersampling: the exact area inside is `π r²` up to the sampling error.
    fn disc(g: &Grid, x0: f64, y0: f64, r: f64, amp: f32) -> Array2<f32> {
        let s = 8;
        Array2::from_shape_fn((g.n, g.n), |(iy, ix)| {
            let mut k = 0;
            for a in 0..s {
                for b in 0..s {
                    let x = g.coord_mm(ix) + ((a as f64 + 0.5) / s as f64 - 0.5) * g.voxel_mm;
                    let y = g.coord_mm(iy) + ((b as f64 + 0.5) / s as f64 - 0.5) * g.voxel_mm;
                    if (x - x0).powi(2) + (y - y0).powi(2) <= r * r {
                        k += 1;
                    }
                }
            }
            amp * k as f32 / (s * s) as f32
        })
    }

    proptest! {
        /// The median selected on order keys is the median of the sorted values, for values of
        /// either sign (negative keys flip their bits) and of any count.
        #[test]
        fn key_median_is_the_sorted_median(v in proptest::collection::vec(-1e6f64..1e6, 1..200)) {
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len();
            let want = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
            prop_assert_eq!(median(&v), want);
            for &x in &v {
                prop_assert_eq!(from_key(order_key(x)).to_bits(), x.to_bits());
            }
        }
    }

    #[test]
    fn median_and_sigma_of_known_values() {
        assert_eq!(median(&[-3.0, -1.0, -2.0]), -2.0);
        assert_eq!(median(&[-0.5, 7.0, -9.0, 0.25]), -0.125);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        // |x - 3| = 2,1,0,1,2 -> median 1.
        assert!((robust_sigma(&[1.0, 2.0, 3.0, 4.0, 5.0]) - 1.4826).abs() < 1e-12);
    }

    #[test]
    fn disc_area_gives_its_diameter() {
        let g = grid(120, 0.5);
        for r in [5.0, 11.0, 20.0] {
            let f = slice_figures(disc(&g, 0.0, 0.0, r, 0.6).view(), &g, 0.5);
            assert!(f.plume);
            assert!((f.peak_delta_density_kg_m3 - 0.6).abs() < 1e-6);
            // The half-area contour of a partial-volume disc is the disc itself, so the
            // voxel count estimates π r² to about a voxel's share of the perimeter.
            let rel = (f.diameter_mm - 2.0 * r).abs() / (2.0 * r);
            assert!(rel < 0.01, "r {r}: diameter {} mm", f.diameter_mm);
            let c = f.centre_mm.unwrap();
            assert!(c[0].abs() < 1e-9 && c[1].abs() < 1e-9, "{c:?}");
            assert!(!f.holes.iter().any(|&h| h));
        }
    }

    #[test]
    fn off_centre_disc_has_its_centre() {
        let g = grid(100, 0.5);
        let f = slice_figures(disc(&g, 7.3, -4.1, 6.0, -0.2).view(), &g, 0.5);
        assert!(f.plume);
        assert!(f.peak_delta_density_kg_m3 < 0.0, "negative plume keeps its sign");
        let c = f.centre_mm.unwrap();
        assert!((c[0] - 7.3).abs() < 0.05 && (c[1] + 4.1).abs() < 0.05, "{c:?}");
        assert!((f.diameter_mm - 12.0).abs() < 0.12, "{}", f.diameter_mm);
    }

    /// Holes by their definition: a flood fill of the non-mask voxels from the whole border of
    /// the slice; what it does not reach, and is not in the mask, is a hole.
    fn holes_by_definition(mask: &Array2<bool>) -> Array2<bool> {
        let (ny, nx) = mask.dim();
        let mut outside = Array2::from_elem((ny, nx), false);
        let mut todo: Vec<(usize, usize)> = (0..ny)
            .flat_map(|y| (0..nx).map(move |x| (y, x)))
            .filter(|&(y, x)| y == 0 || x == 0 || y == ny - 1 || x == nx - 1)
            .collect();
        while let Some((y, x)) = todo.pop() {
            if mask[[y, x]] || outside[[y, x]] {
                continue;
            }
            outside[[y, x]] = true;
            let near = [(y.wrapping_sub(1), x), (y + 1, x), (y, x.wrapping_sub(1)), (y, x + 1)];
            todo.extend(near.into_iter().filter(|&(a, b)| a < ny && b < nx));
        }
        Array2::from_shape_fn((ny, nx), |(y, x)| !mask[[y, x]] && !outside[[y, x]])
    }

    proptest::proptest! {
        /// The bounding-box search finds the same holes as the whole-slice fill, on random
        /// masks of every density (rings, masks touching the border, empty and full ones).
        #[test]
        fn box_search_finds_the_holes_of_the_definition(
            (ny, nx, bits) in (1usize..18, 1usize..18, 0.0f64..1.0).prop_flat_map(|(ny, nx, p)| {
                (Just(ny), Just(nx), proptest::collection::vec(proptest::bool::weighted(p), ny * nx))
            })
        ) {
            let mask = Array2::from_shape_vec((ny, nx), bits).unwrap();
            let want = holes_by_definition(&mask);
            let mut filled = mask.clone();
            let holes = fill_holes(&mut filled);
            prop_assert_eq!(&holes, &want);
            let union = Array2::from_shape_fn((ny, nx), |(y, x)| mask[[y, x]] || want[[y, x]]);
            prop_assert_eq!(filled, union);
        }
    }

    #[test]
    fn ring_hole_is_filled() {
        let g = grid(100, 0.5);
        let outer = disc(&g, 0.0, 0.0, 10.0, 1.0);
        let inner = disc(&g, 0.0, 0.0, 5.0, 1.0);
        let ring = &outer - &inner;
        let f = slice_figures(ring.view(), &g, 0.5);
        assert!(f.plume);
        // Filled: the outer disc's diameter, not the ring's area.
        assert!((f.diameter_mm - 20.0).abs() < 0.2, "{}", f.diameter_mm);
        let n_holes = f.holes.iter().filter(|&&h| h).count() as f64;
        let hole_area = n_holes * 0.25;
        assert!((hole_area - std::f64::consts::PI * 25.0).abs() < 2.0, "{hole_area}");
        // The centre voxel region is a hole, not above threshold.
        assert!(f.holes[[50, 50]] && f.mask[[50, 50]]);
    }

    #[test]
    fn two_parts_both_count() {
        let g = grid(100, 0.5);
        let left = disc(&g, -10.0, 0.0, 6.0, 1.0);
        let right = disc(&g, 10.0, 0.0, 6.0, 1.0);
        let (nl, nr) =
            (slice_figures(left.view(), &g, 0.5).n_mask, slice_figures(right.view(), &g, 0.5).n_mask);
        let f = slice_figures((&left + &right).view(), &g, 0.5);
        // All connected parts count: the mask is the union of both discs' masks.
        assert_eq!(f.n_mask, nl + nr);
        let want = 2.0 * ((nl + nr) as f64 * 0.25 / std::f64::consts::PI).sqrt();
        assert!((f.diameter_mm - want).abs() < 1e-12);
        assert!((f.diameter_mm - 2.0 * 72.0f64.sqrt()).abs() < 0.15, "{}", f.diameter_mm);
        assert!(f.centre_mm.unwrap()[0].abs() < 1e-9);
    }

    /// Deterministic pseudo-normal noise (sum of 12 uniforms, Irwin–Hall).
    fn noise(n: usize, sigma: f32, seed: u64) -> Array2<f32> {
        let mut s = seed;
        let mut uni = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        Array2::from_shape_fn((n, n), |_| {
            let z: f64 = (0..12).map(|_| uni()).sum::<f64>() - 6.0;
            sigma * z as f32
        })
    }

    #[test]
    fn noise_alone_has_no_plume_and_sigma_is_measured() {
        let g = grid(100, 0.5);
        for seed in 1..4 {
            let f = slice_figures(noise(100, 0.01, seed).view(), &g, 0.5);
            assert!(!f.plume, "seed {seed}: peak {} σ {}", f.peak_delta_density_kg_m3, f.sigma_kg_m3);
            assert!((f.sigma_kg_m3 - 0.01).abs() < 0.0006, "σ {}", f.sigma_kg_m3);
        }
        // The same noise with a plume 20σ high is found.
        let with = noise(100, 0.01, 1) + disc(&g, 0.0, 0.0, 8.0, 0.2);
        assert!(slice_figures(with.view(), &g, 0.5).plume);
    }

    #[test]
    fn empty_and_outside_disc_are_ignored() {
        let mut g = grid(40, 1.0);
        let z = Array2::<f32>::zeros((40, 40));
        let f = slice_figures(z.view(), &g, 0.5);
        assert!(!f.plume && f.n_mask == 0 && f.diameter_mm == 0.0 && f.centre_mm.is_none());
        // A spike in the corner, outside a disc of diameter 20, does not count.
        g.diameter_mm = 20.0;
        let mut a = Array2::<f32>::zeros((40, 40));
        a[[0, 0]] = 5.0;
        a[[20, 20]] = f32::NAN;
        let f = slice_figures(a.view(), &g, 0.5);
        assert_eq!(f.peak_delta_density_kg_m3, 0.0);
        assert!(!f.plume);
    }
}
