//! What cannot be used. Where the frame still shows the reference's background, the measured
//! displacement carries one onto the other: `I_frame(q + w(q)) ≈ I_ref(q)` (docs/dataset.md section
//! 2), so their normalised cross-correlation over a block is close to 1 whatever the plume,
//! the camera's motion or the exposure did. A vehicle body, a shadow edge, a saturated or dark
//! patch break that match: such blocks, and those whose contrast collapsed
//! ([`super::photometry`]), are masked. The mask is widened by the flow's reach, and the line
//! integral treats masked pixels as unknowns ([`crate::poisson`]'s masked solve fills them
//! harmonically from the valid surroundings).

use ndarray::{Array2, ArrayView2, ArrayView3};

use super::{Blocks, FieldParams};

/// Per block, the normalised cross-correlation of `reference(q)` and `frame(q + w(q))`
/// (bilinear look-up; `frame` brought to the reference's brightness). A block without
/// contrast in either image gets 0.
pub(crate) fn flow_ncc(
    reference: ArrayView2<f32>,
    frame: ArrayView2<f32>,
    w: ArrayView3<f32>,
    blocks: &Blocks,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(blocks.len());
    for iv in 0..blocks.nv {
        for iu in 0..blocks.nu {
            out.push(window_match(reference, frame, w, blocks.range(iu, iv)).0);
        }
    }
    out
}

/// Over the pixels `[u0, u1) × [v0, v1)`: the normalised cross-correlation of `reference(q)`
/// and `frame(q + w(q))` (bilinear look-up; 0 without contrast in either), and the frame's
/// contrast there over the reference's (standard deviations; 0 without reference contrast).
fn window_match(
    reference: ArrayView2<f32>,
    frame: ArrayView2<f32>,
    w: ArrayView3<f32>,
    (u0, u1, v0, v1): (usize, usize, usize, usize),
) -> (f64, f64) {
    let (h, wd) = reference.dim();
    let sample = |x: f64, y: f64| -> f64 {
        let x = x.clamp(0.0, (wd - 1) as f64);
        let y = y.clamp(0.0, (h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(wd - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let a = frame[[y0, x0]] as f64 * (1.0 - fx) + frame[[y0, x1]] as f64 * fx;
        let b = frame[[y1, x0]] as f64 * (1.0 - fx) + frame[[y1, x1]] as f64 * fx;
        a * (1.0 - fy) + b * fy
    };
    let (mut sr, mut sf, mut srr, mut sff, mut srf, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0f64);
    for v in v0..v1 {
        for u in u0..u1 {
            let (du, dv) = (w[[v, u, 0]] as f64, w[[v, u, 1]] as f64);
            if !(du.is_finite() && dv.is_finite()) {
                continue;
            }
            let r = reference[[v, u]] as f64;
            let f = sample(u as f64 + du, v as f64 + dv);
            sr += r;
            sf += f;
            srr += r * r;
            sff += f * f;
            srf += r * f;
            n += 1.0;
        }
    }
    if n < 2.0 {
        return (0.0, 0.0);
    }
    let vr = srr - sr * sr / n;
    let vf = sff - sf * sf / n;
    let cov = srf - sr * sf / n;
    let ncc = if vr > 0.0 && vf > 0.0 { cov / (vr * vf).sqrt() } else { 0.0 };
    let contrast = if vr > 0.0 { (vf.max(0.0) / vr).sqrt() } else { 0.0 };
    (ncc, contrast)
}

/// The cells (half a block a side, pixel ranges) of the usable blocks next to an unusable one
/// that fail the block tests at that finer scale: the frame's contrast collapsed against the
/// reference's (`params.min_contrast`; `frame` is at the reference's brightness) or the
/// compensated correlation fell under `params.min_ncc`. A body's edge that crosses a block
/// leaves it with the step's contrast and enough matching texture to pass as a whole, while
/// the displacement over the body's part is meaningless; the cells find that part, and the
/// mask then widens it like a whole block. `informative[i]`: block `i` of the reference has
/// contrast (a cell without it in the reference is not tested).
pub(crate) fn edge_cells(
    reference: ArrayView2<f32>,
    frame: ArrayView2<f32>,
    w: ArrayView3<f32>,
    blocks: &Blocks,
    unusable: &[bool],
    informative: &[bool],
    params: &FieldParams,
) -> Vec<(usize, usize, usize, usize)> {
    let (nu, nv) = (blocks.nu, blocks.nv);
    let mut out = Vec::new();
    for iv in 0..nv {
        for iu in 0..nu {
            let i = iv * nu + iu;
            if unusable[i] || !informative[i] {
                continue;
            }
            let near_unusable = (iv.saturating_sub(1)..(iv + 2).min(nv))
                .any(|jv| (iu.saturating_sub(1)..(iu + 2).min(nu)).any(|ju| unusable[jv * nu + ju]));
            if !near_unusable {
                continue;
            }
            let (u0, u1, v0, v1) = blocks.range(iu, iv);
            let (um, vm) = ((u0 + u1) / 2, (v0 + v1) / 2);
            for (a, b) in [(v0, vm), (vm, v1)] {
                for (c, d) in [(u0, um), (um, u1)] {
                    let cell = (c, d, a, b);
                    let (ncc, contrast) = window_match(reference, frame, w, cell);
                    if contrast < params.min_contrast || ncc < params.min_ncc {
                        out.push(cell);
                    }
                }
            }
        }
    }
    out
}

/// The pixel mask of usable pixels (`true`) from the unusable blocks, each widened by
/// `params.dilate_px`; `None` when every block is usable.
#[cfg(test)]
pub(crate) fn pixel_mask(blocks: &Blocks, unusable: &[bool], params: &FieldParams) -> Option<Array2<bool>> {
    pixel_mask_with_cells(blocks, unusable, &[], params)
}

/// [`pixel_mask`] with the unusable `cells` of [`edge_cells`] masked and widened too.
pub(crate) fn pixel_mask_with_cells(
    blocks: &Blocks,
    unusable: &[bool],
    cells: &[(usize, usize, usize, usize)],
    params: &FieldParams,
) -> Option<Array2<bool>> {
    if !unusable.iter().any(|&x| x) && cells.is_empty() {
        return None;
    }
    let (w, h) = (blocks.w, blocks.h);
    let d = params.dilate_px;
    let mut valid = Array2::from_elem((h, w), true);
    let whole = unusable
        .iter()
        .enumerate()
        .filter(|(_, &x)| x)
        .map(|(i, _)| blocks.range(i % blocks.nu, i / blocks.nu));
    for (u0, u1, v0, v1) in whole.chain(cells.iter().copied()) {
        for v in v0.saturating_sub(d)..(v1 + d).min(h) {
            for u in u0.saturating_sub(d)..(u1 + d).min(w) {
                valid[[v, u]] = false;
            }
        }
    }
    Some(valid)
}

/// The raw mask carried to the aligned frame (section 5): an aligned pixel is usable when the
/// raw pixel nearest its raw position is (outside the raw image: usable, as the displacement
/// there takes the nearest edge value).
pub(crate) fn aligned_mask(valid: &Array2<bool>, al: &crate::align::Alignment) -> Array2<bool> {
    let (h, w) = valid.dim();
    Array2::from_shape_fn((h, w), |(v, u)| {
        let x = al.aligned_to_raw([u as f64, v as f64]);
        let (iu, iv) = (x[0].round(), x[1].round());
        if iu < 0.0 || iv < 0.0 || iu >= w as f64 || iv >= h as f64 {
            return true;
        }
        valid[[iv as usize, iu as usize]]
    })
}

/// Share of `false` in `valid` over `[u0, u1) × [v0, v1)` (0 for an empty window).
pub(crate) fn masked_share(valid: &Array2<bool>, u: (usize, usize), v: (usize, usize)) -> f64 {
    let (h, w) = valid.dim();
    let (u0, u1) = (u.0.min(w), u.1.min(w));
    let (v0, v1) = (v.0.min(h), v.1.min(h));
    if u1 <= u0 || v1 <= v0 {
        return 0.0;
    }
    let bad = (v0..v1).map(|r| (u0..u1).filter(|&c| !valid[[r, c]]).count()).sum::<usize>();
    bad as f64 / ((u1 - u0) * (v1 - v0)) as f64
}

/// `w` set to zero where `valid` is false and within `margin_px` of such pixels: the start
/// of the pixel-scale refinement over a frame whose masked part was replaced by the
/// reference (so the image equation there holds at `w = 0`). The windowed estimate over an
/// occluder, and as far as its window reaches beyond it, is meaningless, often many pixels;
/// started from it, the Gauss–Newton fit of the curl-free potential locks onto a far minimum
/// of the dot pattern and the potential carries that error into valid pixels. Started from
/// 0 instead, the fit converges wherever the true displacement lies within its basin (a
/// pixel or so), which a plume's is.
pub(crate) fn zero_where_masked(
    w: &mut ndarray::Array3<f32>,
    valid: Option<&Array2<bool>>,
    margin_px: usize,
) {
    let Some(valid) = valid else { return };
    let invalid = dilate_invalid(valid, margin_px);
    for ((v, u), &bad) in invalid.indexed_iter() {
        if bad {
            w[[v, u, 0]] = 0.0;
            w[[v, u, 1]] = 0.0;
        }
    }
}

/// The invalid pixels of `valid` widened by `r` pixels (a square of side 2r + 1), by running
/// counts along rows and then columns.
pub(crate) fn dilate_invalid(valid: &Array2<bool>, r: usize) -> Array2<bool> {
    let (h, w) = valid.dim();
    let widen = |line: &[bool]| -> Vec<bool> {
        let n = line.len();
        let mut prefix = vec![0usize; n + 1];
        for (i, &b) in line.iter().enumerate() {
            prefix[i + 1] = prefix[i] + b as usize;
        }
        (0..n).map(|i| prefix[(i + r + 1).min(n)] > prefix[i.saturating_sub(r)]).collect()
    };
    let mut rows = Array2::from_elem((h, w), false);
    for v in 0..h {
        let line: Vec<bool> = (0..w).map(|u| !valid[[v, u]]).collect();
        for (u, b) in widen(&line).into_iter().enumerate() {
            rows[[v, u]] = b;
        }
    }
    let mut out = Array2::from_elem((h, w), false);
    for u in 0..w {
        let line: Vec<bool> = (0..h).map(|v| rows[[v, u]]).collect();
        for (v, b) in widen(&line).into_iter().enumerate() {
            out[[v, u]] = b;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::photometry::tests::texture;
    use super::*;
    use ndarray::Array3;

    /// A frame that is the reference moved by a known field, with a textured occluder of
    /// another pattern over one corner: the compensated correlation stays high everywhere but
    /// under the occluder, which is masked (widened), and nothing else is.
    #[test]
    fn an_occluder_is_masked_and_a_moved_background_is_not() {
        let (w, h) = (256, 192);
        let r = texture(w, h);
        let shift = [0.6f64, -0.4f64];
        // frame(x) = r(x − shift): content at q is at q + shift; bilinear look-up of r.
        let look = |x: f64, y: f64| {
            let (x0, y0) = (
                x.floor().clamp(0.0, (w - 2) as f64) as usize,
                y.floor().clamp(0.0, (h - 2) as f64) as usize,
            );
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            let g = |a: usize, b: usize| r[[b, a]] as f64;
            (g(x0, y0) * (1.0 - fx) + g(x0 + 1, y0) * fx) * (1.0 - fy)
                + (g(x0, y0 + 1) * (1.0 - fx) + g(x0 + 1, y0 + 1) * fx) * fy
        };
        let mut f =
            Array2::from_shape_fn((h, w), |(v, u)| look(u as f64 - shift[0], v as f64 - shift[1]) as f32);
        let other = texture(w + 37, h + 11);
        for v in 0..64 {
            for u in 192..w {
                f[[v, u]] = other[[v + 5, u + 30]];
            }
        }
        let wf = Array3::from_shape_fn((h, w, 2), |(_, _, k)| shift[k] as f32);
        let blocks = Blocks::new(w, h, 16);
        let ncc = flow_ncc(r.view(), f.view(), wf.view(), &blocks);
        let p = FieldParams::default();
        let bad: Vec<bool> = ncc.iter().map(|&c| c < p.min_ncc).collect();
        for (i, &c) in ncc.iter().enumerate() {
            let q = blocks.centre(i % blocks.nu, i / blocks.nu);
            let under = q[0] > 192.0 && q[1] < 64.0;
            assert_eq!(bad[i], under, "block at {q:?}: ncc {c}");
        }
        let valid = pixel_mask(&blocks, &bad, &p).unwrap();
        assert!(!valid[[10, 200]] && !valid[[70, 200]] && !valid[[10, 186]]);
        assert!(valid[[100, 100]] && valid[[10, 180]]);
        let share = masked_share(&valid, (0, w), (0, h));
        let expect = ((64 + 8) * (64 + 8)) as f64 / (w * h) as f64;
        assert!((share - expect).abs() < 1e-9, "{share} {expect}");
        assert!(pixel_mask(&blocks, &vec![false; blocks.len()], &p).is_none());
    }

    /// A dark body whose edge runs through a row of blocks, 10 of their 16 rows: those blocks
    /// keep part of the reference's texture and the edge's step, and where they pass the block
    /// test as a whole (as the windowed estimate's smeared values over a body make such
    /// a block do in practice; set so here) the blocks
    /// alone leave the body's rows above the widened body blocks usable. The cells of half a
    /// block find them: every body pixel ends up masked, and nothing beyond the cells'
    /// widening (`dilate_px` past the body's 8-px cells) is.
    #[test]
    fn a_body_edge_inside_a_block_is_masked_to_its_pixels() {
        let (w, h) = (256, 192);
        let r = texture(w, h);
        let (top, right) = (102usize, 128usize); // body: rows >= 102 (block 96..112), columns < 128
        let mut f = r.clone();
        for v in top..h {
            for u in 0..right {
                f[[v, u]] = 0.03;
            }
        }
        let wf = Array3::<f32>::zeros((h, w, 2));
        let blocks = Blocks::new(w, h, 16);
        let p = FieldParams::default();
        let ncc = flow_ncc(r.view(), f.view(), wf.view(), &blocks);
        let sd: Vec<(f64, f64)> = super::super::block_stats(r.view(), &blocks);
        let informative: Vec<bool> = sd.iter().map(|&(m, s)| m > 0.0 && s > 0.0).collect();
        // The edge row of blocks (96..112) passed, as it does under the windowed estimate's
        // smeared values; the rest as the block test finds it.
        let unusable: Vec<bool> =
            ncc.iter().enumerate().map(|(i, &c)| i / blocks.nu != 6 && c < p.min_ncc).collect();
        // The blocks alone: the edge row of blocks passes, and rows 102..104 of the body stay usable.
        let blocks_only = pixel_mask(&blocks, &unusable, &p).unwrap();
        assert!(
            blocks_only[[102, 88]],
            "the block test alone masks the edge row: the case is not the one meant"
        );
        let cells = edge_cells(r.view(), f.view(), wf.view(), &blocks, &unusable, &informative, &p);
        let valid = pixel_mask_with_cells(&blocks, &unusable, &cells, &p).unwrap();
        for v in top..h {
            for u in 0..right {
                assert!(!valid[[v, u]], "body pixel ({u}, {v}) left usable");
            }
        }
        // Nothing is masked further than dilate_px beyond the body's 8-px cells.
        let reach = 8 + p.dilate_px;
        for ((v, u), &ok) in valid.indexed_iter() {
            if v + reach < top || u >= right + reach {
                assert!(ok, "({u}, {v}) masked far from the body");
            }
        }
    }

    /// One invalid pixel widens to the square of side 2r + 1 around it, clipped at the border.
    #[test]
    fn dilation_is_the_square_around_each_invalid_pixel() {
        let mut valid = Array2::from_elem((20, 30), true);
        valid[[5, 3]] = false;
        let d = dilate_invalid(&valid, 4);
        for ((v, u), &b) in d.indexed_iter() {
            let inside = (v as i64 - 5).abs() <= 4 && (u as i64 - 3).abs() <= 4;
            assert_eq!(b, inside, "({v}, {u})");
        }
        assert_eq!(dilate_invalid(&valid, 0).iter().filter(|&&b| b).count(), 1);
    }
}
