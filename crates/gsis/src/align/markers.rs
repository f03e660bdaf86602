//! Marker centroids in a calibration image (Sect. 2.5 of the paper, docs/dataset.md section 5):
//! background suppression, thresholding of the marker colour, connected components and
//! intensity-weighted sub-pixel centroids.

use ndarray::{Array2, ArrayView2, ArrayView3};

use crate::align::{Error, Result};
use crate::geometry::{AlignmentSpec, MarkerColor};

/// Radius of the box that estimates the local background of dark/bright markers, pixels.
const BACKGROUND_RADIUS_PX: usize = 24;
/// Radius of the box that smooths the signal for detection (suppresses texture and noise).
const DETECT_RADIUS_PX: usize = 2;
/// Detection threshold as a fraction of the strongest smoothed signal.
const THRESHOLD: f32 = 0.4;
/// Smallest blob kept, pixels.
const MIN_AREA_PX: usize = 6;

/// Marker centroids `(u, v)` in pixels, in order of increasing u, from an RGB calibration image
/// `(3, H, W)` in 0..1 (as `io::image::read_rgb` gives). Exactly `spec.markers` blobs are
/// returned (the largest); fewer is an error.
pub fn find_markers(calibration: ArrayView3<f32>, spec: &AlignmentSpec) -> Result<Vec<[f64; 2]>> {
    find_markers_with_reference(calibration, None, spec)
}

/// As [`find_markers`], with the camera's reference image (luminance `(H, W)`, any scale: it is
/// matched to the calibration image's median) as the background to remove, the paper's
/// background suppression. Dark and bright markers on a textured background need it for
/// sub-pixel centroids: without it the local box mean stands in and the texture under the
/// marker's rim biases the centroid by some 0.1 px. Green markers do not use it (their chroma
/// is free of the grey texture).
pub fn find_markers_with_reference(
    calibration: ArrayView3<f32>,
    reference: Option<ArrayView2<f32>>,
    spec: &AlignmentSpec,
) -> Result<Vec<[f64; 2]>> {
    let (ch, h, w) = calibration.dim();
    if let Some(r) = &reference {
        if r.dim() != (h, w) {
            return Err(Error::Shape {
                what: "reference image".into(),
                expected: vec![h, w],
                found: r.shape().to_vec(),
            });
        }
    }
    if ch != 3 {
        return Err(Error::Shape {
            what: "calibration image".into(),
            expected: vec![3, h, w],
            found: vec![ch, h, w],
        });
    }
    if h < 8 || w < 8 {
        return Err(Error::stage("align", format!("calibration image of {w}×{h} px is too small")));
    }
    if spec.markers < 2 {
        return Err(Error::param(
            "alignment.markers",
            format!("{} markers cannot fix a similarity", spec.markers),
        ));
    }
    let (signal, contrast) = marker_signal(calibration, reference, spec.marker_color);
    let smooth = box_mean(&signal, DETECT_RADIUS_PX);
    let peak = smooth.iter().fold(0.0f32, |m, &x| m.max(x));
    if !(peak > 0.0) {
        return Err(Error::stage(
            "align",
            format!("no {:?} marker signal in the calibration image", spec.marker_color),
        ));
    }
    let mut blobs = components(&smooth, THRESHOLD * peak);
    blobs.retain(|b| b.area >= MIN_AREA_PX);
    if blobs.len() < spec.markers {
        return Err(Error::stage(
            "align",
            format!("found {} marker blobs in the calibration image, expected {}", blobs.len(), spec.markers),
        ));
    }
    blobs.sort_by_key(|b| std::cmp::Reverse(b.area));
    blobs.truncate(spec.markers);
    let low = 0.05 * THRESHOLD * peak;
    let mut out: Vec<[f64; 2]> = blobs
        .iter()
        .map(|b| match &contrast {
            Some(c) => centroid(&coverage(&signal, c, &smooth, b), &smooth, b, low),
            None => centroid(&signal, &smooth, b, low),
        })
        .collect();
    out.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(out)
}

/// Luminance and background of dark/bright markers with a reference: the signal
/// `±(background − L)` is coverage × the local contrast `±(background − L_marker)`, which the
/// texture modulates; [`coverage`] divides it out.
struct Contrast {
    lum: Array2<f32>,
    bg: Array2<f32>,
    sign: f32,
}

/// Per-pixel marker signal, ≈ 0 on the background and growing with marker coverage (linear in
/// it for green markers).
fn marker_signal(
    img: ArrayView3<f32>,
    reference: Option<ArrayView2<f32>>,
    color: MarkerColor,
) -> (Array2<f32>, Option<Contrast>) {
    let (_, h, w) = img.dim();
    let mut s = Array2::<f32>::zeros((h, w));
    match color {
        MarkerColor::Green => {
            // Chroma toward green: 0 for any grey (the random-dot background), linear in the
            // coverage of a green marker.
            for v in 0..h {
                for u in 0..w {
                    s[[v, u]] = img[[1, v, u]] - img[[0, v, u]].max(img[[2, v, u]]);
                }
            }
        }
        MarkerColor::Dark | MarkerColor::Bright => {
            let mut lum = Array2::<f32>::zeros((h, w));
            for v in 0..h {
                for u in 0..w {
                    lum[[v, u]] = 0.2126 * img[[0, v, u]] + 0.7152 * img[[1, v, u]] + 0.0722 * img[[2, v, u]];
                }
            }
            let bg = match &reference {
                Some(r) => {
                    let k = median(lum.iter().copied().collect()) / median(r.iter().copied().collect());
                    let k = if k.is_finite() && k > 0.0 { k } else { 1.0 };
                    r.mapv(|x| x * k)
                }
                None => box_mean(&lum, BACKGROUND_RADIUS_PX),
            };
            let sign = if color == MarkerColor::Dark { -1.0 } else { 1.0 };
            s.zip_mut_with(&lum, |x, &l| *x = l);
            s.zip_mut_with(&bg, |x, &b| *x = sign * (*x - b));
            if reference.is_some() {
                return (s, Some(Contrast { lum, bg, sign }));
            }
        }
    }
    // Background suppression: the image-wide median level is the background.
    let m = median(s.iter().copied().collect());
    s.mapv_inplace(|x| x - m);
    (s, None)
}

/// Coverage `α = (L − bg)/(L_marker − bg)` around a blob, `L_marker` the median luminance of
/// the blob's core (smoothed signal over 80 % of its maximum); 0 elsewhere.
fn coverage(signal: &Array2<f32>, c: &Contrast, smooth: &Array2<f32>, b: &Blob) -> Array2<f32> {
    let (h, w) = signal.dim();
    let pad = DETECT_RADIUS_PX + 2;
    let (v0, v1) = (b.v0.saturating_sub(pad), (b.v1 + pad).min(h));
    let (u0, u1) = (b.u0.saturating_sub(pad), (b.u1 + pad).min(w));
    let top =
        (v0..v1).flat_map(|v| (u0..u1).map(move |u| (v, u))).fold(0.0f32, |m, (v, u)| m.max(smooth[[v, u]]));
    let core: Vec<f32> = (v0..v1)
        .flat_map(|v| (u0..u1).map(move |u| (v, u)))
        .filter(|&(v, u)| smooth[[v, u]] > 0.8 * top)
        .map(|(v, u)| c.lum[[v, u]])
        .collect();
    let mut out = Array2::<f32>::zeros((h, w));
    if core.is_empty() {
        return out;
    }
    let lm = median(core);
    for v in v0..v1 {
        for u in u0..u1 {
            let contrast = c.sign * (lm - c.bg[[v, u]]);
            if contrast > 0.0 {
                out[[v, u]] = c.sign * (c.lum[[v, u]] - c.bg[[v, u]]) / contrast;
            }
        }
    }
    out
}

fn median(mut vals: Vec<f32>) -> f32 {
    let mid = vals.len() / 2;
    let (_, m, _) = vals.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

/// Mean over a `(2r+1)²` box, clamped at the edges (summed-area table).
fn box_mean(a: &Array2<f32>, r: usize) -> Array2<f32> {
    let (h, w) = a.dim();
    let mut sat = vec![0.0f64; (h + 1) * (w + 1)];
    for v in 0..h {
        let mut row = 0.0f64;
        for u in 0..w {
            row += a[[v, u]] as f64;
            sat[(v + 1) * (w + 1) + u + 1] = sat[v * (w + 1) + u + 1] + row;
        }
    }
    let mut out = Array2::<f32>::zeros((h, w));
    for v in 0..h {
        let (v0, v1) = (v.saturating_sub(r), (v + r + 1).min(h));
        for u in 0..w {
            let (u0, u1) = (u.saturating_sub(r), (u + r + 1).min(w));
            let s = sat[v1 * (w + 1) + u1] - sat[v0 * (w + 1) + u1] - sat[v1 * (w + 1) + u0]
                + sat[v0 * (w + 1) + u0];
            out[[v, u]] = (s / ((v1 - v0) * (u1 - u0)) as f64) as f32;
        }
    }
    out
}

/// A connected blob above the threshold: its area and bounding box `[v0, v1) × [u0, u1)`.
struct Blob {
    area: usize,
    v0: usize,
    v1: usize,
    u0: usize,
    u1: usize,
}

/// 8-connected components of `a > t`.
fn components(a: &Array2<f32>, t: f32) -> Vec<Blob> {
    let (h, w) = a.dim();
    let mut seen = vec![false; h * w];
    let mut blobs = Vec::new();
    let mut stack = Vec::new();
    for start in 0..h * w {
        if seen[start] || !(a[[start / w, start % w]] > t) {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut b = Blob { area: 0, v0: h, v1: 0, u0: w, u1: 0 };
        while let Some(i) = stack.pop() {
            let (v, u) = (i / w, i % w);
            b.area += 1;
            b.v0 = b.v0.min(v);
            b.v1 = b.v1.max(v + 1);
            b.u0 = b.u0.min(u);
            b.u1 = b.u1.max(u + 1);
            for dv in -1i64..=1 {
                for du in -1i64..=1 {
                    let (nv, nu) = (v as i64 + dv, u as i64 + du);
                    if nv < 0 || nu < 0 || nv >= h as i64 || nu >= w as i64 {
                        continue;
                    }
                    let j = nv as usize * w + nu as usize;
                    if !seen[j] && a[[nv as usize, nu as usize]] > t {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        blobs.push(b);
    }
    blobs
}

/// Intensity-weighted centroid of a blob: the raw signal (clipped at 0) over the pixels of its
/// padded box where the smoothed signal exceeds `low`, which takes in the anti-aliased rim
/// that the detection threshold cut off, so a symmetric marker's centroid is unbiased.
fn centroid(signal: &Array2<f32>, smooth: &Array2<f32>, b: &Blob, low: f32) -> [f64; 2] {
    let (h, w) = signal.dim();
    let pad = DETECT_RADIUS_PX + 2;
    let (v0, v1) = (b.v0.saturating_sub(pad), (b.v1 + pad).min(h));
    let (u0, u1) = (b.u0.saturating_sub(pad), (b.u1 + pad).min(w));
    let (mut sw, mut su, mut sv) = (0.0f64, 0.0f64, 0.0f64);
    for v in v0..v1 {
        for u in u0..u1 {
            if smooth[[v, u]] > low {
                let x = signal[[v, u]].max(0.0) as f64;
                sw += x;
                su += x * u as f64;
                sv += x * v as f64;
            }
        }
    }
    [su / sw, sv / sw]
}
